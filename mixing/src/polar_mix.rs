//! PolarMix (Xiao et al., NeurIPS 2022; xiaoaoran/polarmix): scene-level azimuth swap and
//! instance rotate-paste.
//!
//! The swap replaces scan A's points in a 180° azimuth sector with scan B's; the paste appends
//! B's points of chosen classes, once unrotated and rotated by two random angles about z.
//! Draws and set operations follow the authors and mmdet3d's `PolarMix` transform (the FRNet
//! paper compares against it in §2 and its semi-supervised benchmark); yaw is the frustum
//! columns' angle of design doc `frnet-architecture.md` §1.

use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::angle_split::{at_yaw, pseudo_yaw, Split};
use crate::error::{Error, Result};
use crate::global::rotate_z;
use crate::op::{check_probability, Mixer};
use crate::scan::{class_indices, gather, where_eq, Scan};

/// PolarMix sampling ranges (defaults: mmdet3d's SemanticKITTI config).
///
/// # Example
///
/// Swap the right-hand half (yaw in (0, π), i.e. y < 0) and paste B's class-1 points twice:
/// unrotated and turned a quarter counter-clockwise.
///
/// ```
/// use std::f64::consts::FRAC_PI_2;
/// use mixing::{Mixer, Paste, PolarMix, PolarMixPlan, Scan, Sector};
///
/// let a = Scan::from_xyzi(vec![[1.0, 0.0, 0.0, 0.1], [0.0, -1.0, 0.0, 0.2]]).with_labels(vec![9, 9], None)?;
/// let b = Scan::from_xyzi(vec![[0.0, -2.0, 0.0, 0.3], [2.0, 0.0, 0.0, 0.4]]).with_labels(vec![9, 1], None)?;
/// let plan = PolarMixPlan {
///     swap: Some(Sector { start: 0.0, end: std::f32::consts::PI }),
///     paste: Some(Paste { classes: vec![1], angles: vec![0.0, FRAC_PI_2] }),
/// };
/// let out = PolarMix::default().apply(&plan, &a, &b)?;
/// // A's left-hand point, B's right-hand point, then the two pasted copies.
/// assert_eq!(out.xyzi[..3], [a.xyzi[0], b.xyzi[0], b.xyzi[1]]);
/// assert_eq!(out.semantic, Some(vec![9, 9, 1, 1]));
/// assert_eq!(out.created_count(), 2);
/// let [x, y, ..] = out.xyzi[3];
/// assert!(x.abs() < 1e-6 && (y - 2.0).abs() < 1e-6); // (2, 0) turned to (0, 2)
/// # Ok::<(), mixing::Error>(())
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PolarMix {
    /// Probability of the scene-level sector swap (0.5).
    pub swap_p: f64,
    /// Probability of the instance-level rotate-paste (1.0).
    pub paste_p: f64,
    /// Training ids whose points are rotate-pasted (KITTI: 0..=7, car … motorcyclist).
    pub classes: Vec<u32>,
}

impl Default for PolarMix {
    fn default() -> Self {
        Self { swap_p: 0.5, paste_p: 1.0, classes: (0..=7).collect() }
    }
}

/// An azimuth sector in yaw = −atan2(y, x) radians (the frustum columns' angle):
/// the points with `start < yaw < end`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sector {
    pub start: f32,
    pub end: f32,
}

/// B's points of `classes`, rotated counter-clockwise about z by each of `angles` (radians)
/// and appended to A; the authors' list starts with 0 (the unrotated copy).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Paste {
    pub classes: Vec<u32>,
    pub angles: Vec<f64>,
}

/// One PolarMix: an optional sector swap, then an optional rotate-paste.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolarMixPlan {
    pub swap: Option<Sector>,
    pub paste: Option<Paste>,
}

impl Sector {
    /// Whether a point lies strictly inside the sector (the authors' open interval).
    #[inline]
    pub fn contains(&self, x: f32, y: f32) -> bool {
        let yaw = -y.atan2(x);
        self.start < yaw && yaw < self.end
    }

    /// Per point of `a` and of `b`: whether it lies in the sector, as
    /// [`contains`](Self::contains) decides, by the shared key-table classifier (no `atan2`
    /// away from the sector's edges).
    fn masks(&self, a: &Scan, b: &Scan) -> (Vec<bool>, Vec<bool>) {
        let (lo, hi) = (-std::f64::consts::PI, std::f64::consts::PI);
        let exact = |[x, y, _]: [f32; 3]| self.contains(x, y);
        let mut cuts: Vec<f64> =
            [self.start as f64, self.end as f64].into_iter().filter(|&c| lo < c && c < hi).collect();
        cuts.sort_by(f64::total_cmp);
        let split = Split::new(lo, hi, Some(&cuts), at_yaw, pseudo_yaw, exact);
        (split.classify_scan(a, pseudo_yaw, exact), split.classify_scan(b, pseudo_yaw, exact))
    }
}

impl PolarMixPlan {
    /// Checks that every angle is finite (an empty sector, `start >= end`, is allowed and
    /// swaps nothing).
    pub fn validate(&self) -> Result<()> {
        if let Some(s) = &self.swap {
            if !(s.start.is_finite() && s.end.is_finite()) {
                return Err(Error::Invalid {
                    key: "polar_mix.swap",
                    value: format!("({}, {})", s.start, s.end),
                    reason: "sector angles must be finite",
                });
            }
        }
        if let Some(p) = &self.paste {
            if let Some(a) = p.angles.iter().find(|a| !a.is_finite()) {
                return Err(Error::Invalid {
                    key: "polar_mix.paste.angles",
                    value: a.to_string(),
                    reason: "rotation angles must be finite",
                });
            }
        }
        Ok(())
    }
}

impl Mixer for PolarMix {
    type Plan = PolarMixPlan;

    /// Draws in mmdet3d's order: the swap coin, the sector start `(U − 1)·π` (end = start + π),
    /// the paste coin, then the two angles `U·2π/3` and `(U' + 1)·2π/3`. (The authors' own
    /// loader draws sector and angles first, then the coins; the distribution is the same.)
    fn sample<R: Rng + ?Sized>(&self, rng: &mut R, a: &Scan, b: &Scan) -> Result<PolarMixPlan> {
        Scan::check_pair(a, b)?;
        check_probability("polar_mix.swap_p", self.swap_p)?;
        check_probability("polar_mix.paste_p", self.paste_p)?;
        let swap = rng.random_bool(self.swap_p).then(|| {
            let start = (rng.random::<f64>() - 1.0) * std::f64::consts::PI;
            Sector { start: start as f32, end: (start + std::f64::consts::PI) as f32 }
        });
        let paste = rng.random_bool(self.paste_p).then(|| {
            let third = 2.0 * std::f64::consts::PI / 3.0;
            let u1 = rng.random::<f64>();
            let u2 = rng.random::<f64>();
            Paste { classes: self.classes.clone(), angles: vec![0.0, u1 * third, (u2 + 1.0) * third] }
        });
        let plan = PolarMixPlan { swap, paste };
        plan.validate()?;
        if plan.paste.is_some() && b.semantic.is_none() {
            return Err(no_labels());
        }
        Ok(plan)
    }

    /// A's points outside the sector, then B's inside it (both in point order), then for each
    /// angle a rotated copy of B's pasted points, marked created. The paste reads the original
    /// B, not the swapped scan, as the authors do. Pasted copies keep B's instance ids, which
    /// may coincide with ids of A's own instances (the authors carry no instance ids).
    fn apply(&self, plan: &PolarMixPlan, a: &Scan, b: &Scan) -> Result<Scan> {
        Scan::check_pair(a, b)?;
        plan.validate()?;
        let pasted = match &plan.paste {
            Some(p) => {
                let semantic = b.semantic.as_deref().ok_or_else(no_labels)?;
                Some((class_indices(semantic, &p.classes), &p.angles))
            }
            None => None,
        };
        let paste_len = pasted.as_ref().map_or(0, |(idx, angles)| idx.len() * angles.len());
        let mut out = match &plan.swap {
            Some(sector) => {
                let (ia, ib) = sector.masks(a, b);
                gather(a, &where_eq(&ia, false), b, &where_eq(&ib, true))
            }
            None => a.clone(),
        };
        if let Some((idx, angles)) = pasted {
            reserve(&mut out, paste_len);
            let base = b.select(&idx).mark_created();
            for &angle in angles {
                let mut copy = base.clone();
                rotate_z(&mut copy.xyzi, angle);
                out.append(&copy)?;
            }
        }
        Ok(out)
    }
}

fn no_labels() -> Error {
    Error::Invalid {
        key: "labels",
        value: "none".into(),
        reason: "PolarMix's rotate-paste needs scan B's semantic labels",
    }
}

/// Reserves room for `n` more points in every per-point array.
fn reserve(s: &mut Scan, n: usize) {
    let d = s.extra_dim();
    s.xyzi.reserve(n);
    s.extra.reserve(n * d);
    for v in [&mut s.semantic, &mut s.instance].into_iter().flatten() {
        v.reserve(n);
    }
    if let Some(c) = &mut s.created {
        c.reserve(n);
    }
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    use super::*;
    use crate::test_util::{edge_points, real_pair, row_key, rows_bits, scan_of, split_sources, synthetic};

    fn yaw_f64(p: &[f32; 4]) -> f64 {
        -(p[1] as f64).atan2(p[0] as f64)
    }

    /// Checks one PolarMix output against an independent reading of the plan.
    fn check(plan: &PolarMixPlan, a: &Scan, b: &Scan) {
        let out = PolarMix::default().apply(plan, a, b).unwrap();
        out.check_lengths().unwrap();
        let pasted = plan.paste.as_ref().map_or(Vec::new(), |p| {
            let sem = b.semantic.as_ref().unwrap();
            p.classes.iter().flat_map(|&c| (0..b.len()).filter(move |&i| sem[i] == c)).collect::<Vec<_>>()
        });
        let copies = plan.paste.as_ref().map_or(0, |p| p.angles.len());
        let head = out.len() - pasted.len() * copies;
        // The measured part: A's kept points then B's swapped-in ones, with their sources.
        let mut measured = out.select(&(0..head).collect::<Vec<_>>());
        assert_eq!(measured.created_count(), 0);
        measured.created = a.created.clone();
        let sources = split_sources(&measured, a, b);
        let inside = |p: &[f32; 4], s: &Sector| {
            let y = yaw_f64(p);
            (s.start as f64) < y && y < s.end as f64
        };
        match &plan.swap {
            None => assert!(measured == *a, "without a swap the measured part is A"),
            Some(s) => {
                let far = |p: &[f32; 4]| {
                    let y = yaw_f64(p);
                    (y - s.start as f64).abs() > 1e-5 && (y - s.end as f64).abs() > 1e-5
                };
                for (p, &src) in measured.xyzi.iter().zip(&sources) {
                    if far(p) {
                        assert_eq!(inside(p, s), src == 1, "{p:?} from scan {src}");
                    }
                }
                let ka = a.xyzi.iter().filter(|p| far(p) && !inside(p, s)).count();
                let kb = b.xyzi.iter().filter(|p| far(p) && inside(p, s)).count();
                let slack = a.xyzi.iter().chain(&b.xyzi).filter(|p| !far(p)).count();
                assert!(ka > 0 && kb > 0);
                assert!(head >= ka + kb && head <= ka + kb + slack);
            }
        }
        // The pasted part: for each angle, rotated copies of B's class points in class order.
        let p = plan.paste.as_ref();
        for (k, &angle) in p.map_or(&[][..], |p| &p.angles[..]).iter().enumerate() {
            for (j, &i) in pasted.iter().enumerate() {
                let o = head + k * pasted.len() + j;
                let mut want = b.xyzi[i..=i].to_vec();
                rotate_z(&mut want, angle);
                assert_eq!(out.xyzi[o].map(f32::to_bits), want[0].map(f32::to_bits));
                let (_, sem, inst, created) = row_key(&out, o);
                assert_eq!(
                    (sem, inst, created),
                    (Some(b.semantic.as_ref().unwrap()[i]), Some(b.instance.as_ref().unwrap()[i]), true)
                );
                assert_eq!(out.extra_row(o), b.extra_row(i));
            }
        }
        assert_eq!(out.created_count(), pasted.len() * copies);
    }

    #[test]
    fn swap_and_paste_by_the_plan() {
        let (a, b) = (synthetic(21, 2000), synthetic(22, 1800));
        let paste = Paste { classes: vec![3, 0, 7], angles: vec![0.0, 1.0, 3.5] };
        for swap in [None, Some(Sector { start: -1.0, end: 2.15 }), Some(Sector { start: -3.1, end: 0.04 })] {
            check(&PolarMixPlan { swap, paste: None }, &a, &b);
            check(&PolarMixPlan { swap, paste: Some(paste.clone()) }, &a, &b);
        }
        // A class listed twice is pasted twice, as the authors' concatenation does.
        let twice = Paste { classes: vec![5, 5], angles: vec![0.0] };
        let out =
            PolarMix::default().apply(&PolarMixPlan { swap: None, paste: Some(twice) }, &a, &b).unwrap();
        let fives = b.semantic.as_ref().unwrap().iter().filter(|&&s| s == 5).count();
        assert_eq!(out.len(), a.len() + 2 * fives);
    }

    #[test]
    fn fast_path_equals_the_exact_sector_at_every_edge() {
        let pi = std::f32::consts::PI;
        for (start, end) in
            [(-pi, 0.0), (-1.0, 2.15), (0.0, pi), (-pi + 4e-6, 1.3e-6), (1.0, 0.5), (-0.0, 3.0), (-4.0, 4.0)]
        {
            let sector = Sector { start, end };
            let plan = PolarMixPlan { swap: Some(sector), paste: None };
            let yaws = [start as f64, end as f64, std::f64::consts::PI, -std::f64::consts::PI, 0.0];
            let pts = edge_points(&[0.0, 0.3], &yaws);
            let (a, b) = (scan_of(pts.clone(), 0.0), scan_of(pts, 1.0));
            let inside = |p: &[f32; 4]| sector.contains(p[0], p[1]);
            let mut naive = a.select(&(0..a.len()).filter(|&i| !inside(&a.xyzi[i])).collect::<Vec<_>>());
            naive
                .append(&b.select(&(0..b.len()).filter(|&i| inside(&b.xyzi[i])).collect::<Vec<_>>()))
                .unwrap();
            let out = PolarMix::default().apply(&plan, &a, &b).unwrap();
            assert!(rows_bits(&out) == rows_bits(&naive), "{sector:?}");
        }
    }

    #[test]
    fn known_answer() {
        let a = Scan::from_xyzi(vec![[1.0, 0.0, 0.0, 0.1], [-1.0, 0.0, 0.0, 0.2], [0.0, -1.0, 0.0, 0.3]])
            .with_labels(vec![9, 9, 9], None)
            .unwrap();
        let b = Scan::from_xyzi(vec![[2.0, 0.0, 0.0, 0.4], [0.0, 2.0, 0.0, 0.5], [0.0, -2.0, 0.0, 0.6]])
            .with_labels(vec![1, 9, 2], None)
            .unwrap();
        // Sector (0, π): yaw = −atan2(y, x) is positive for y < 0 (the right-hand side).
        let plan = PolarMixPlan {
            swap: Some(Sector { start: 0.0, end: std::f32::consts::PI }),
            paste: Some(Paste { classes: vec![2, 1], angles: vec![0.0, std::f64::consts::FRAC_PI_2] }),
        };
        let out = PolarMix::default().apply(&plan, &a, &b).unwrap();
        // A keeps yaw 0 (not > 0) and yaw π (not < π); B gives (0, −2); then pasted 2, 1.
        assert_eq!(out.semantic.as_deref(), Some(&[9, 9, 2, 2, 1, 2, 1][..]));
        assert_eq!(out.xyzi[2], [0.0, -2.0, 0.0, 0.6]);
        assert_eq!(out.xyzi[3], [0.0, -2.0, 0.0, 0.6]);
        assert!((out.xyzi[5][0] - 2.0).abs() < 1e-6 && out.xyzi[5][1].abs() < 1e-6);
        assert!(out.xyzi[6][0].abs() < 1e-6 && (out.xyzi[6][1] - 2.0).abs() < 1e-6);
        assert_eq!(out.created.as_deref(), Some(&[false, false, false, true, true, true, true][..]));
    }

    #[test]
    fn sampling_ranges_order_and_seeds() {
        let (a, b) = (synthetic(23, 500), synthetic(24, 500));
        let mix = PolarMix::default();
        let mut swaps = 0;
        for seed in 0..40 {
            let (plan, out) = mix.run(&mut ChaCha8Rng::seed_from_u64(seed), &a, &b).unwrap();
            assert_eq!(plan, mix.sample(&mut ChaCha8Rng::seed_from_u64(seed), &a, &b).unwrap());
            if let Some(s) = plan.swap {
                swaps += 1;
                assert!((-std::f32::consts::PI..=0.0).contains(&s.start));
                assert!((s.end - s.start - std::f32::consts::PI).abs() < 1e-6);
            }
            let p = plan.paste.as_ref().expect("paste_p = 1");
            assert_eq!(p.classes, mix.classes);
            let third = 2.0 * std::f64::consts::PI / 3.0;
            assert!(p.angles[0] == 0.0 && (0.0..third).contains(&p.angles[1]));
            assert!((third..2.0 * third).contains(&p.angles[2]));
            let back: PolarMixPlan = serde_json::from_str(&serde_json::to_string(&plan).unwrap()).unwrap();
            let replay = PolarMix::default().apply(&back, &a, &b).unwrap();
            assert_eq!(serde_json::to_vec(&replay).unwrap(), serde_json::to_vec(&out).unwrap());
        }
        assert!((10..=30).contains(&swaps), "{swaps} swaps in 40 draws at p = 0.5");
        // Draw order: swap coin, start, paste coin, U, U'.
        let mut rng = ChaCha8Rng::seed_from_u64(77);
        let plan = PolarMix { swap_p: 1.0, ..Default::default() }.sample(&mut rng, &a, &b).unwrap();
        let mut r = ChaCha8Rng::seed_from_u64(77);
        assert!(r.random_bool(1.0));
        let start = (r.random::<f64>() - 1.0) * std::f64::consts::PI;
        assert!(r.random_bool(1.0));
        let (u1, u2) = (r.random::<f64>(), r.random::<f64>());
        assert_eq!(plan.swap.unwrap().start, start as f32);
        let third = 2.0 * std::f64::consts::PI / 3.0;
        assert_eq!(plan.paste.unwrap().angles, vec![0.0, u1 * third, (u2 + 1.0) * third]);
    }

    #[test]
    fn errors_name_the_key() {
        let (a, b) = (synthetic(1, 20), synthetic(2, 20));
        let mix = PolarMix::default();
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let (mut ua, mut ub) = (a.clone(), b.clone());
        ua.semantic = None;
        ub.semantic = None;
        let paste = PolarMixPlan { swap: None, paste: Some(Paste { classes: vec![1], angles: vec![0.0] }) };
        assert!(mix.apply(&paste, &ua, &ub).unwrap_err().to_string().contains("invalid labels"));
        assert!(mix.sample(&mut rng, &ua, &ub).unwrap_err().to_string().contains("invalid labels"));
        // Without labels a swap alone is fine.
        let swap = PolarMixPlan { swap: Some(Sector { start: -1.0, end: 1.0 }), paste: None };
        assert!(mix.apply(&swap, &ua, &ub).is_ok());
        assert!(mix.apply(&paste, &a, &ub).unwrap_err().to_string().contains("labels"));
        let nan = PolarMixPlan { swap: Some(Sector { start: f32::NAN, end: 1.0 }), paste: None };
        assert!(mix.apply(&nan, &a, &b).unwrap_err().to_string().contains("polar_mix.swap"));
        let inf =
            PolarMixPlan { swap: None, paste: Some(Paste { classes: vec![1], angles: vec![f64::INFINITY] }) };
        assert!(mix.apply(&inf, &a, &b).unwrap_err().to_string().contains("polar_mix.paste.angles"));
        assert!(mix.apply(&swap, &Scan::default(), &b).is_err());
        let p = PolarMix { swap_p: -0.1, ..Default::default() };
        assert!(p.sample(&mut rng, &a, &b).unwrap_err().to_string().contains("polar_mix.swap_p"));
        let p = PolarMix { paste_p: 2.0, ..Default::default() };
        assert!(p.sample(&mut rng, &a, &b).unwrap_err().to_string().contains("polar_mix.paste_p"));
    }

    #[test]
    fn real_scan_pair() {
        let Some((a, b)) = real_pair() else { return };
        // Raw SemanticKITTI ids: 10 car, 30 person.
        let plan = PolarMixPlan {
            swap: Some(Sector { start: -2.0, end: 1.15 }),
            paste: Some(Paste { classes: vec![10, 30], angles: vec![0.0, 1.2, 3.0] }),
        };
        check(&plan, &a, &b);
    }
}
