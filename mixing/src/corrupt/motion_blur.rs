//! Motion blur: the ego vehicle moves during the sweep, so the scan is shifted and smeared.
//! Robo3D adds one global N(0, σ) offset per axis to every point, then per-point jitter
//! N(0, σ/10) in x and y and N(0, σ/20) in z, each clipped to ±3σ; labels are unchanged.

use rand::Rng;
use rand_distr::{Distribution, Normal, StandardNormal};

use super::CorruptPlan;
use crate::error::{Error, Result};
use crate::pipeline::sample_rng;
use crate::scan::Scan;

pub(super) fn sample<R: Rng + ?Sized>(rng: &mut R, sigma: f32) -> CorruptPlan {
    let mut axis = || sigma * <StandardNormal as Distribution<f32>>::sample(&StandardNormal, &mut *rng);
    let offset = [axis(), axis(), axis()];
    CorruptPlan::MotionBlur { offset, seed: rng.random(), sigma }
}

pub(super) fn apply(scan: &Scan, offset: [f32; 3], seed: u64, sigma: f32) -> Result<Scan> {
    if !(sigma.is_finite() && sigma >= 0.0) || offset.iter().any(|o| !o.is_finite()) {
        return Err(Error::Invalid {
            key: "motion_blur.sigma",
            value: format!("{sigma} (offset {offset:?})"),
            reason: "must be finite and >= 0",
        });
    }
    let mut rng = sample_rng(seed, 0);
    let jitter =
        [sigma * 0.1, sigma * 0.1, sigma * 0.05].map(|s| Normal::new(0.0f32, s).expect("finite std"));
    let clip = 3.0 * sigma;
    let mut out = scan.clone();
    // One axis at a time, as Robo3D draws the x, y and z jitter as three arrays.
    for (c, normal) in jitter.iter().enumerate() {
        for p in out.xyzi.iter_mut() {
            p[c] = (p[c] + offset[c]) + normal.sample(&mut rng).clamp(-clip, clip);
        }
    }
    Ok(out)
}
