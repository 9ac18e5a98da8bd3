//! LaserMix (Kong et al., CVPR 2023; ldkong1205/LaserMix): swap inclination bands between two
//! scans.
//!
//! The pitch range is cut into `n` equal-angle bands; even bands keep scan A's points, odd
//! bands take scan B's. The mean-teacher loop builds both mixes of a (labelled, unlabelled)
//! pair with [`LaserMix::apply_both`] (design doc `frnet-architecture.md` §11).
//!
//! mmdet3d's `LaserMix` transform counts bands from the top of the FOV (band 0 = the top,
//! from the first scan). Here band 0 is the lowest. For odd n the two are identical; for even
//! n the two outputs swap roles, and the mean-teacher loop uses both, so the pair of mixed
//! scans is the same. Also unlike mmdet3d: bands are `[lo, hi)` by `floor` (mmdet3d's are
//! `(lo, hi]`, which differs only for points exactly on a boundary), and the output holds A's
//! points then B's, each in point order, rather than band after band.

use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::angle_split::{at_pitch, bisect, sin_pitch, Split};
use crate::error::{Error, Result};
use crate::op::{choose, Mixer};
use crate::scan::{gather, where_eq, Scan};

/// LaserMix sampling ranges (defaults: KITTI pitch range, the MinkUNet config's {3, 4, 5, 6}).
///
/// # Example
///
/// Two 14° bands over +3°/−25°: band 0 (−25°..−11°) keeps the first scan's points, band 1
/// (−11°..+3°) takes the second's. [`apply_both`](LaserMix::apply_both) builds both mixes.
///
/// ```
/// use mixing::{LaserMix, LaserMixPlan, Scan};
///
/// // Each scan: one point on the horizon, one about 20° below it.
/// let a = Scan::from_xyzi(vec![[10.0, 0.0, 0.0, 0.1], [10.0, 0.0, -3.6, 0.1]])
///     .with_labels(vec![1, 2], None)?;
/// let b = Scan::from_xyzi(vec![[0.0, 9.0, 0.0, 0.9], [0.0, 9.0, -3.2, 0.9]])
///     .with_labels(vec![3, 4], None)?;
/// let plan = LaserMixPlan { fov_up_deg: 3.0, fov_down_deg: -25.0, areas: 2 };
/// assert_eq!((plan.band(10.0, 0.0, 0.0), plan.band(10.0, 0.0, -3.6)), (1, 0));
/// let (ab, ba) = LaserMix::default().apply_both(&plan, &a, &b)?;
/// assert_eq!(ab.semantic, Some(vec![2, 3])); // A's low point, B's horizon point
/// assert_eq!(ba.semantic, Some(vec![4, 1])); // B's low point, A's horizon point
/// assert_eq!(ab.len() + ba.len(), a.len() + b.len());
/// # Ok::<(), mixing::Error>(())
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LaserMix {
    pub fov_up_deg: f32,
    pub fov_down_deg: f32,
    /// Choices of the number of bands.
    pub areas: Vec<usize>,
}

impl Default for LaserMix {
    fn default() -> Self {
        Self { fov_up_deg: 3.0, fov_down_deg: -25.0, areas: vec![3, 4, 5, 6] }
    }
}

/// One LaserMix: the pitch range and the number of equal-angle bands.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LaserMixPlan {
    pub fov_up_deg: f32,
    pub fov_down_deg: f32,
    pub areas: usize,
}

/// A checked plan in the units the per-point loop needs.
#[derive(Debug, Clone, Copy)]
struct Bands {
    down: f32,
    span: f32,
    n: usize,
}

impl Bands {
    /// `floor((pitch − down) / (up − down) · n)` clamped to `[0, n − 1]`, pitch =
    /// `atan2(z, ρ)` in `f32`. Points outside the range fall in the outer bands (mmdet3d
    /// clamps pitch likewise); NaN goes to band 0.
    #[inline]
    fn band(&self, x: f32, y: f32, z: f32) -> usize {
        let pitch = z.atan2((x * x + y * y).sqrt());
        let t = ((pitch - self.down) / self.span * self.n as f32).floor();
        if t.is_nan() || t < 0.0 {
            0
        } else if t >= (self.n - 1) as f32 {
            self.n - 1
        } else {
            t as usize
        }
    }
}

fn check_fov(key: &'static str, up: f32, down: f32) -> Result<()> {
    if !(up.is_finite() && down.is_finite() && up > down && up <= 90.0 && down >= -90.0) {
        return Err(Error::Invalid {
            key,
            value: format!("{up}/{down}"),
            reason: "needs finite -90 <= fov_down < fov_up <= 90 (degrees)",
        });
    }
    Ok(())
}

impl LaserMixPlan {
    /// Checks the pitch range and the number of bands.
    pub fn validate(&self) -> Result<()> {
        self.bands().map(|_| ())
    }

    fn bands(&self) -> Result<Bands> {
        check_fov("laser_mix.fov", self.fov_up_deg, self.fov_down_deg)?;
        if self.areas == 0 {
            return Err(Error::Invalid {
                key: "laser_mix.areas",
                value: "0".into(),
                reason: "needs at least one band",
            });
        }
        let (up, down) = (self.fov_up_deg.to_radians(), self.fov_down_deg.to_radians());
        Ok(Bands { down, span: up - down, n: self.areas })
    }

    /// The band (0 = lowest; even = scan A, odd = scan B) of a point, as `apply` assigns it.
    /// For an invalid plan (see [`validate`](Self::validate)) the answer is some band in
    /// `0..areas.max(1)` without meaning; it never panics.
    pub fn band(&self, x: f32, y: f32, z: f32) -> usize {
        let (up, down) = (self.fov_up_deg.to_radians(), self.fov_down_deg.to_radians());
        Bands { down, span: up - down, n: self.areas.max(1) }.band(x, y, z)
    }
}

impl Bands {
    /// Whether a point lies in an odd band (takes scan B's point).
    #[inline]
    fn odd(&self, [x, y, z]: [f32; 3]) -> bool {
        self.band(x, y, z) % 2 == 1
    }

    /// Per point of `a` and of `b`: whether it lies in an odd band, as [`odd`](Self::odd)
    /// decides, by the shared key-table classifier (no `atan2` away from the band edges).
    fn odd_masks(&self, a: &Scan, b: &Scan) -> (Vec<bool>, Vec<bool>) {
        let (lo, hi) = (-std::f64::consts::FRAC_PI_2, std::f64::consts::FRAC_PI_2);
        let exact = |p: [f32; 3]| self.odd(p);
        let cuts: Option<Vec<f64>> = (1..self.n)
            .map(|k| {
                bisect(lo, hi, |angle| {
                    let [x, y, z] = at_pitch(angle);
                    self.band(x, y, z) >= k
                })
            })
            .collect();
        let split = Split::new(lo, hi, cuts.as_deref(), at_pitch, sin_pitch, exact);
        (split.classify_scan(a, sin_pitch, exact), split.classify_scan(b, sin_pitch, exact))
    }
}

impl LaserMix {
    /// Both mixes of a pair: `(apply(plan, a, b), apply(plan, b, a))`, projecting each scan
    /// once. The second has B's points in even bands and A's in odd ones.
    pub fn apply_both(&self, plan: &LaserMixPlan, a: &Scan, b: &Scan) -> Result<(Scan, Scan)> {
        Scan::check_pair(a, b)?;
        let bands = plan.bands()?;
        let (ma, mb) = bands.odd_masks(a, b);
        let first = gather(a, &where_eq(&ma, false), b, &where_eq(&mb, true));
        let second = gather(b, &where_eq(&mb, false), a, &where_eq(&ma, true));
        Ok((first, second))
    }
}

impl Mixer for LaserMix {
    type Plan = LaserMixPlan;

    /// Draws the number of bands from `areas`; the pitch range is copied from the config.
    fn sample<R: Rng + ?Sized>(&self, rng: &mut R, a: &Scan, b: &Scan) -> Result<LaserMixPlan> {
        Scan::check_pair(a, b)?;
        check_fov("laser_mix.fov", self.fov_up_deg, self.fov_down_deg)?;
        let areas = choose(rng, "laser_mix.areas", &self.areas)?;
        let plan = LaserMixPlan { fov_up_deg: self.fov_up_deg, fov_down_deg: self.fov_down_deg, areas };
        plan.validate()?;
        Ok(plan)
    }

    /// A's points in even bands, in order, then B's points in odd bands, in order.
    fn apply(&self, plan: &LaserMixPlan, a: &Scan, b: &Scan) -> Result<Scan> {
        Scan::check_pair(a, b)?;
        let bands = plan.bands()?;
        let (ma, mb) = bands.odd_masks(a, b);
        Ok(gather(a, &where_eq(&ma, false), b, &where_eq(&mb, true)))
    }
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    use super::*;
    use crate::test_util::{
        edge_points, multiset, real_pair, row_key, rows_bits, scan_of, split_sources, synthetic,
    };

    /// The band computed in the test, in f64 from the point's elevation, or `None` within
    /// 1e-4 band widths of a cut (where f32 rounding may legitimately decide either way).
    fn band_f64(plan: &LaserMixPlan, p: &[f32; 4]) -> Option<usize> {
        let (x, y, z) = (p[0] as f64, p[1] as f64, p[2] as f64);
        let pitch = (z / (x * x + y * y + z * z).sqrt()).asin().to_degrees();
        let (up, down) = (plan.fov_up_deg as f64, plan.fov_down_deg as f64);
        let t = (pitch - down) / (up - down) * plan.areas as f64;
        let near_cut = (t - t.round()).abs() < 1e-4 && t > 1e-4 && t < plan.areas as f64 - 1e-4;
        (!near_cut).then(|| (t.floor().max(0.0) as usize).min(plan.areas - 1))
    }

    /// The points of `s` the test can place in a band unambiguously.
    fn placeable(plan: &LaserMixPlan, s: &Scan) -> Scan {
        s.select(&(0..s.len()).filter(|&i| band_f64(plan, &s.xyzi[i]).is_some()).collect::<Vec<_>>())
    }

    fn check_membership(plan: &LaserMixPlan, a: &Scan, b: &Scan) {
        let (a, b) = (&placeable(plan, a), &placeable(plan, b));
        let out = LaserMix::default().apply(plan, a, b).unwrap();
        out.check_lengths().unwrap();
        let sources = split_sources(&out, a, b);
        for (p, &src) in out.xyzi.iter().zip(&sources) {
            let k = band_f64(plan, p).unwrap();
            assert_eq!(k % 2, src, "point {p:?} in band {k} came from scan {src}");
            assert_eq!(plan.band(p[0], p[1], p[2]), k);
        }
        // The count: A's points in even bands plus B's in odd bands.
        let count = |s: &Scan, parity: usize| {
            s.xyzi.iter().filter(|p| band_f64(plan, p).unwrap() % 2 == parity).count()
        };
        assert!(count(a, 0) > 0 && count(b, 1) > 0, "test scans must exercise both sources");
        assert_eq!(out.len(), count(a, 0) + count(b, 1));
    }

    #[test]
    fn membership_and_conservation() {
        let (a, b) = (synthetic(11, 3000), synthetic(12, 2500));
        for areas in [1, 2, 3, 4, 5, 6, 7] {
            let plan = LaserMixPlan { fov_up_deg: 3.0, fov_down_deg: -25.0, areas };
            if areas == 1 {
                assert_eq!(LaserMix::default().apply(&plan, &a, &b).unwrap(), a);
                continue;
            }
            check_membership(&plan, &a, &b);
        }
        // nuScenes range.
        check_membership(&LaserMixPlan { fov_up_deg: 10.0, fov_down_deg: -30.0, areas: 4 }, &a, &b);
    }

    #[test]
    fn fast_path_equals_the_exact_band_at_every_edge() {
        let mix = LaserMix::default();
        for (up, down) in [(3.0f32, -25.0f32), (10.0, -30.0), (90.0, -90.0), (-5.0, -25.0), (2.0, 1.0)] {
            for areas in [1, 2, 3, 4, 5, 6, 7, 8, 9, 64] {
                let plan = LaserMixPlan { fov_up_deg: up, fov_down_deg: down, areas };
                let (u, d) = (up.to_radians() as f64, down.to_radians() as f64);
                let pitches: Vec<f64> = (0..=areas).map(|k| d + k as f64 * (u - d) / areas as f64).collect();
                let pts = edge_points(&pitches, &[0.0]);
                let (a, b) = (scan_of(pts.clone(), 0.0), scan_of(pts, 1.0));
                let odd = |p: &[f32; 4]| plan.band(p[0], p[1], p[2]) % 2 == 1;
                let naive = |a: &Scan, b: &Scan| {
                    let mut out = a.select(&(0..a.len()).filter(|&i| !odd(&a.xyzi[i])).collect::<Vec<_>>());
                    out.append(&b.select(&(0..b.len()).filter(|&i| odd(&b.xyzi[i])).collect::<Vec<_>>()))
                        .unwrap();
                    out
                };
                let (first, second) = mix.apply_both(&plan, &a, &b).unwrap();
                assert!(rows_bits(&first) == rows_bits(&naive(&a, &b)), "{plan:?}");
                assert!(rows_bits(&second) == rows_bits(&naive(&b, &a)), "{plan:?}");
            }
        }
    }

    #[test]
    fn bands_by_hand() {
        let plan = LaserMixPlan { fov_up_deg: 3.0, fov_down_deg: -25.0, areas: 4 };
        let at = |deg: f32| plan.band(10.0, 0.0, 10.0 * deg.to_radians().tan());
        // Bands of 7°: [-25, -18), [-18, -11), [-11, -4), [-4, 3); outside clamps.
        assert_eq!(
            [at(-40.0), at(-24.0), at(-17.0), at(-10.0), at(-3.0), at(2.9), at(30.0)],
            [0, 0, 1, 2, 3, 3, 3]
        );
    }

    #[test]
    fn apply_both_is_both_orders() {
        let (a, b) = (synthetic(13, 1500), synthetic(14, 1500));
        let mix = LaserMix::default();
        for areas in [3, 4] {
            let plan = LaserMixPlan { fov_up_deg: 3.0, fov_down_deg: -25.0, areas };
            let (first, second) = mix.apply_both(&plan, &a, &b).unwrap();
            assert_eq!(first, mix.apply(&plan, &a, &b).unwrap());
            assert_eq!(second, mix.apply(&plan, &b, &a).unwrap());
            // Together they hold every input point once.
            let mut all = first.clone();
            all.append(&second).unwrap();
            let mut inputs = a.clone();
            inputs.append(&b).unwrap();
            assert_eq!(
                multiset((0..all.len()).map(|i| row_key(&all, i))),
                multiset((0..inputs.len()).map(|i| row_key(&inputs, i)))
            );
        }
    }

    #[test]
    fn plan_replays_and_seeds_determine_plans() {
        let (a, b) = (synthetic(15, 1000), synthetic(16, 1000));
        let mix = LaserMix { areas: vec![2, 3, 4, 5, 6, 7, 8], ..Default::default() };
        let mut drawn = std::collections::BTreeSet::new();
        for seed in 0..30 {
            let (plan, out) = mix.run(&mut ChaCha8Rng::seed_from_u64(seed), &a, &b).unwrap();
            assert_eq!(plan, mix.sample(&mut ChaCha8Rng::seed_from_u64(seed), &a, &b).unwrap());
            drawn.insert(plan.areas);
            let back: LaserMixPlan = serde_json::from_str(&serde_json::to_string(&plan).unwrap()).unwrap();
            let replay = LaserMix::default().apply(&back, &a, &b).unwrap();
            assert_eq!(serde_json::to_vec(&replay).unwrap(), serde_json::to_vec(&out).unwrap());
        }
        assert!(drawn.len() >= 4 && drawn.iter().all(|n| mix.areas.contains(n)), "{drawn:?}");
    }

    #[test]
    fn bad_plans_and_inputs_are_errors() {
        let (a, b) = (synthetic(1, 20), synthetic(2, 20));
        let mix = LaserMix::default();
        let ok = LaserMixPlan { fov_up_deg: 3.0, fov_down_deg: -25.0, areas: 3 };
        let err = |p: LaserMixPlan| mix.apply(&p, &a, &b).unwrap_err().to_string();
        assert!(err(LaserMixPlan { areas: 0, ..ok.clone() }).contains("laser_mix.areas"));
        assert!(err(LaserMixPlan { fov_up_deg: -25.0, ..ok.clone() }).contains("laser_mix.fov"));
        assert!(err(LaserMixPlan { fov_down_deg: -95.0, ..ok.clone() }).contains("laser_mix.fov"));
        assert!(err(LaserMixPlan { fov_up_deg: f32::NAN, ..ok.clone() }).contains("laser_mix.fov"));
        assert!(mix.apply_both(&LaserMixPlan { areas: 0, ..ok.clone() }, &a, &b).is_err());
        assert!(mix.apply(&ok, &a, &Scan::default()).unwrap_err().to_string().contains("scan B"));
        let mut unlabelled = b.clone();
        unlabelled.instance = None;
        assert!(mix.apply(&ok, &a, &unlabelled).unwrap_err().to_string().contains("labels"));
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let empty = LaserMix { areas: vec![], ..Default::default() };
        assert!(empty.sample(&mut rng, &a, &b).unwrap_err().to_string().contains("laser_mix.areas"));
        let zero = LaserMix { areas: vec![0], ..Default::default() };
        assert!(zero.sample(&mut rng, &a, &b).unwrap_err().to_string().contains("laser_mix.areas"));
        let flipped = LaserMix { fov_up_deg: -30.0, ..Default::default() };
        assert!(flipped.sample(&mut rng, &a, &b).unwrap_err().to_string().contains("laser_mix.fov"));
    }

    #[test]
    fn real_scan_pair() {
        let Some((a, b)) = real_pair() else { return };
        check_membership(&LaserMixPlan { fov_up_deg: 3.0, fov_down_deg: -25.0, areas: 5 }, &a, &b);
    }
}
