//! Global transforms: flip, rotate, scale, translate (the authors' `RandomFlip3D` and
//! `GlobalRotScaleTrans`, split into one operation each) and per-point jitter.
//!
//! Geometry is computed in `f64` and stored back as `f32`; labels, intensity and extra
//! channels are untouched and no point is added or removed.
//!
//! # Example
//!
//! ```
//! use mixing::{Flip, FlipPlan, Rotate, Scan, Transform};
//! use rand::SeedableRng;
//!
//! let scan = Scan::from_xyzi(vec![[3.0, 4.0, -1.0, 0.5]]).with_labels(vec![10], None)?;
//! // A given plan: mirror x.
//! let flipped = Flip::default().apply(&FlipPlan { x: true, y: false }, &scan)?;
//! assert_eq!(flipped.xyzi[0], [-3.0, 4.0, -1.0, 0.5]);
//! // A drawn rotation about z: range from the sensor, height, intensity and labels stay.
//! let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
//! let (plan, rotated) = Rotate::default().run(&mut rng, &flipped)?;
//! assert!((-std::f64::consts::PI..std::f64::consts::PI).contains(&plan.angle));
//! assert!((rotated.range(0) - scan.range(0)).abs() < 1e-5);
//! assert_eq!(rotated.xyzi[0][2..], [-1.0, 0.5]);
//! assert_eq!(rotated.semantic, scan.semantic);
//! # Ok::<(), mixing::Error>(())
//! ```

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::op::{check_probability, Transform};
use crate::scan::Scan;

/// Mirror the scene: negate x and/or y, each with its own probability (authors: 0.5 / 0.5;
/// they call negating y "horizontal" and negating x "vertical").
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Flip {
    pub p_x: f64,
    pub p_y: f64,
}

impl Default for Flip {
    fn default() -> Self {
        Self { p_x: 0.5, p_y: 0.5 }
    }
}

impl Flip {
    /// Checks the config without a scan (pipelines validate every step up front).
    pub fn validate(&self) -> Result<()> {
        check_probability("flip.p_x", self.p_x)?;
        check_probability("flip.p_y", self.p_y)
    }
}

/// Which axes a flip negates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FlipPlan {
    pub x: bool,
    pub y: bool,
}

impl Transform for Flip {
    type Plan = FlipPlan;
    fn sample<R: Rng + ?Sized>(&self, rng: &mut R, scan: &Scan) -> Result<FlipPlan> {
        scan.check_input("scan")?;
        self.validate()?;
        // The authors draw the y ("horizontal") flip first.
        let y = rng.random_bool(self.p_y);
        let x = rng.random_bool(self.p_x);
        Ok(FlipPlan { x, y })
    }
    fn apply(&self, plan: &FlipPlan, scan: &Scan) -> Result<Scan> {
        scan.check_input("scan")?;
        let mut out = scan.clone();
        for p in &mut out.xyzi {
            if plan.x {
                p[0] = -p[0];
            }
            if plan.y {
                p[1] = -p[1];
            }
        }
        Ok(out)
    }
}

/// Rotate about z by θ ~ U[min, max) radians (authors: [−π, π]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Rotate {
    pub range: [f64; 2],
}

impl Default for Rotate {
    fn default() -> Self {
        Self { range: [-std::f64::consts::PI, std::f64::consts::PI] }
    }
}

impl Rotate {
    pub fn validate(&self) -> Result<()> {
        check_range("rotate.range", self.range)
    }
}

/// Rotation angle in radians, counter-clockwise seen from above (+x towards +y).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RotatePlan {
    pub angle: f64,
}

impl Transform for Rotate {
    type Plan = RotatePlan;
    fn sample<R: Rng + ?Sized>(&self, rng: &mut R, scan: &Scan) -> Result<RotatePlan> {
        scan.check_input("scan")?;
        Ok(RotatePlan { angle: uniform(rng, "rotate.range", self.range)? })
    }
    fn apply(&self, plan: &RotatePlan, scan: &Scan) -> Result<Scan> {
        scan.check_input("scan")?;
        finite("rotate.angle", plan.angle)?;
        let mut out = scan.clone();
        rotate_z(&mut out.xyzi, plan.angle);
        Ok(out)
    }
}

/// Rotates points counter-clockwise about z (x' = x cos θ − y sin θ, y' = x sin θ + y cos θ).
pub fn rotate_z(points: &mut [[f32; 4]], angle: f64) {
    let (s, c) = angle.sin_cos();
    for p in points {
        let (x, y) = (p[0] as f64, p[1] as f64);
        p[0] = (x * c - y * s) as f32;
        p[1] = (x * s + y * c) as f32;
    }
}

/// Scale x, y, z by s ~ U[min, max) (authors: [0.95, 1.05]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Scale {
    pub range: [f64; 2],
}

impl Default for Scale {
    fn default() -> Self {
        Self { range: [0.95, 1.05] }
    }
}

impl Scale {
    pub fn validate(&self) -> Result<()> {
        check_range("scale.range", self.range)
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScalePlan {
    pub factor: f64,
}

impl Transform for Scale {
    type Plan = ScalePlan;
    fn sample<R: Rng + ?Sized>(&self, rng: &mut R, scan: &Scan) -> Result<ScalePlan> {
        scan.check_input("scan")?;
        Ok(ScalePlan { factor: uniform(rng, "scale.range", self.range)? })
    }
    fn apply(&self, plan: &ScalePlan, scan: &Scan) -> Result<Scan> {
        scan.check_input("scan")?;
        finite("scale.factor", plan.factor)?;
        let mut out = scan.clone();
        for p in &mut out.xyzi {
            for v in &mut p[..3] {
                *v = (*v as f64 * plan.factor) as f32;
            }
        }
        Ok(out)
    }
}

/// Translate by t ~ N(0, σ²) per axis (authors: σ = 0.1 m on x, y and z).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Translate {
    pub std: [f64; 3],
}

impl Default for Translate {
    fn default() -> Self {
        Self { std: [0.1; 3] }
    }
}

impl Translate {
    pub fn validate(&self) -> Result<()> {
        self.std.iter().try_for_each(|&s| normal("translate.std", s).map(|_| ()))
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TranslatePlan {
    pub offset: [f64; 3],
}

impl Transform for Translate {
    type Plan = TranslatePlan;
    fn sample<R: Rng + ?Sized>(&self, rng: &mut R, scan: &Scan) -> Result<TranslatePlan> {
        scan.check_input("scan")?;
        let mut offset = [0.0; 3];
        for (o, &s) in offset.iter_mut().zip(&self.std) {
            *o = normal("translate.std", s)?.sample(rng);
        }
        Ok(TranslatePlan { offset })
    }
    fn apply(&self, plan: &TranslatePlan, scan: &Scan) -> Result<Scan> {
        scan.check_input("scan")?;
        for &o in &plan.offset {
            finite("translate.offset", o)?;
        }
        let mut out = scan.clone();
        for p in &mut out.xyzi {
            for (v, &o) in p[..3].iter_mut().zip(&plan.offset) {
                *v = (*v as f64 + o) as f32;
            }
        }
        Ok(out)
    }
}

/// Per-point noise on x, y, z: N(0, σ²) per axis, clipped to `clip` (mmdet3d's
/// `RandomJitterPoints` defaults: σ = 0.01 m, clip ±0.05 m). Not in the authors' FRNet pipeline.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Jitter {
    pub std: [f64; 3],
    pub clip: [f64; 2],
}

impl Default for Jitter {
    fn default() -> Self {
        Self { std: [0.01; 3], clip: [-0.05, 0.05] }
    }
}

impl Jitter {
    pub fn validate(&self) -> Result<()> {
        check_jitter(&JitterPlan { seed: 0, std: self.std, clip: self.clip }).map(|_| ())
    }
}

/// The noise is regenerated from `seed` (ChaCha8), so the plan stays small and replays exactly.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JitterPlan {
    pub seed: u64,
    pub std: [f64; 3],
    pub clip: [f64; 2],
}

impl Transform for Jitter {
    type Plan = JitterPlan;
    fn sample<R: Rng + ?Sized>(&self, rng: &mut R, scan: &Scan) -> Result<JitterPlan> {
        scan.check_input("scan")?;
        let plan = JitterPlan { seed: rng.random(), std: self.std, clip: self.clip };
        check_jitter(&plan)?;
        Ok(plan)
    }
    fn apply(&self, plan: &JitterPlan, scan: &Scan) -> Result<Scan> {
        scan.check_input("scan")?;
        let dists = check_jitter(plan)?;
        let mut rng = ChaCha8Rng::seed_from_u64(plan.seed);
        let mut out = scan.clone();
        for p in &mut out.xyzi {
            for (v, d) in p[..3].iter_mut().zip(&dists) {
                let n = d.sample(&mut rng).clamp(plan.clip[0], plan.clip[1]);
                *v = (*v as f64 + n) as f32;
            }
        }
        Ok(out)
    }
}

fn check_jitter(plan: &JitterPlan) -> Result<[Normal<f64>; 3]> {
    check_range("jitter.clip", plan.clip)?;
    Ok([
        normal("jitter.std", plan.std[0])?,
        normal("jitter.std", plan.std[1])?,
        normal("jitter.std", plan.std[2])?,
    ])
}

fn uniform<R: Rng + ?Sized>(rng: &mut R, key: &'static str, range: [f64; 2]) -> Result<f64> {
    check_range(key, range)?;
    let [lo, hi] = range;
    Ok(if lo == hi { lo } else { rng.random_range(lo..hi) })
}

fn check_range(key: &'static str, [lo, hi]: [f64; 2]) -> Result<()> {
    if lo.is_finite() && hi.is_finite() && lo <= hi {
        Ok(())
    } else {
        Err(Error::Invalid { key, value: format!("[{lo}, {hi}]"), reason: "must be finite with min <= max" })
    }
}

fn normal(key: &'static str, std: f64) -> Result<Normal<f64>> {
    if !(std.is_finite() && std >= 0.0) {
        return Err(Error::Invalid { key, value: std.to_string(), reason: "must be finite and >= 0" });
    }
    Ok(Normal::new(0.0, std).expect("finite, non-negative std"))
}

fn finite(key: &'static str, v: f64) -> Result<()> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(Error::Invalid { key, value: v.to_string(), reason: "must be finite" })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scan() -> Scan {
        Scan::from_xyzi(vec![[1.0, 2.0, 3.0, 0.5], [-4.0, 0.5, -1.0, 0.25]])
            .with_labels(vec![10, 40], Some(vec![7, 0]))
            .unwrap()
    }

    #[test]
    fn known_answers() {
        let s = scan();
        let f = Flip::default().apply(&FlipPlan { x: true, y: false }, &s).unwrap();
        assert_eq!(f.xyzi[0], [-1.0, 2.0, 3.0, 0.5]);
        let r = Rotate::default().apply(&RotatePlan { angle: std::f64::consts::FRAC_PI_2 }, &s).unwrap();
        assert!((r.xyzi[0][0] + 2.0).abs() < 1e-6 && (r.xyzi[0][1] - 1.0).abs() < 1e-6);
        let k = Scale::default().apply(&ScalePlan { factor: 2.0 }, &s).unwrap();
        assert_eq!(k.xyzi[1], [-8.0, 1.0, -2.0, 0.25]);
        let t = Translate::default().apply(&TranslatePlan { offset: [1.0, 0.0, -1.0] }, &s).unwrap();
        assert_eq!(t.xyzi[0], [2.0, 2.0, 2.0, 0.5]);
        for out in [f, r, k, t] {
            assert_eq!(out.semantic, s.semantic);
            assert_eq!(out.instance, s.instance);
        }
    }

    #[test]
    fn jitter_replays_and_clips() {
        let s = Scan::from_xyzi(vec![[0.0; 4]; 1000]);
        let j = Jitter { std: [1.0; 3], clip: [-0.05, 0.05] };
        let (plan, a) = j.run(&mut ChaCha8Rng::seed_from_u64(1), &s).unwrap();
        let b = Jitter::default().apply(&plan, &s).unwrap();
        assert_eq!(a, b);
        assert!(a.xyzi.iter().all(|p| p[..3].iter().all(|v| v.abs() <= 0.05)));
        assert!(a.xyzi.iter().any(|p| p[0] != 0.0));
    }

    #[test]
    fn sampling_respects_ranges() {
        let s = scan();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..200 {
            let a = Rotate::default().sample(&mut rng, &s).unwrap().angle;
            assert!((-std::f64::consts::PI..std::f64::consts::PI).contains(&a));
            let f = Scale::default().sample(&mut rng, &s).unwrap().factor;
            assert!((0.95..1.05).contains(&f));
        }
    }

    #[test]
    fn bad_config_is_an_error() {
        let s = scan();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        assert!(Flip { p_x: 1.5, p_y: 0.5 }.sample(&mut rng, &s).is_err());
        assert!(Scale { range: [1.1, 0.9] }.sample(&mut rng, &s).is_err());
        assert!(Translate { std: [-1.0, 0.1, 0.1] }.sample(&mut rng, &s).is_err());
        assert!(Rotate::default().apply(&RotatePlan { angle: f64::NAN }, &s).is_err());
        assert!(Flip::default().sample(&mut rng, &Scan::default()).is_err());
    }
}
