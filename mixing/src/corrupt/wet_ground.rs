//! Wet ground: a water film on the road mirrors the beam away, so ground returns darken and the
//! faint ones drop under the noise floor. Bijelic's model as Robo3D runs it
//! (`wet_ground/augmentation.py`, `phy_equations.py`), on ground classes only:
//!
//! - incidence by flat earth, `cos θ = −z/‖p‖`; output power and noise floor from the ground
//!   itself ([`super::laser`]); ground reflectivity `ρ = i / cos θ / power(d)`;
//! - Fresnel power coefficients air → water at θ and water → air at the refracted angle, and the
//!   multiple-reflection sum `T = T_a ρ_c T_w / (1 − ρ_c R_w)` with `ρ_c = clip(ρ, 0.05, 1)`,
//!   `t = max(T_s, T_p)`;
//! - the film covers a share `f = clip(h / 1.2 mm, 0, 1)` of the pavement texture:
//!   `t_w = (1 − f) ρ + f t / θ` (Robo3D divides by the angle in radians, not its cosine; kept);
//! - `i' = clip(power · cos θ · t_w, 0, i)` (wetting only darkens); ground points with
//!   `i' ≤ noise(d) · cos θ` are deleted. Output: the non-ground points, then the kept ground
//!   points, each in scan order. No points are created and no random draw is made.
//!
//! SemanticKITTI works on its [0, 1] remission as stored; nuScenes divides by 255 first and
//! multiplies back. Fewer than 1000 ground points leave the scan unchanged, as in Robo3D.
//! Deviation: ground points at or above the sensor's height (`cos θ ≤ 0`, where numpy would
//! divide by zero or by a negative cosine) are left out of the fit and kept unchanged.

use crate::error::{Error, Result};
use crate::scan::Scan;

use super::laser::{cos_incidence, estimate};

/// Water film height per level, m, and the pavement texture depth it fills.
pub const WATER_M: [f64; 3] = [0.0002, 0.0010, 0.0012];
pub const PAVEMENT_DEPTH_M: f64 = 0.0012;
const N_AIR: f64 = 1.0003;
const N_WATER: f64 = 1.33;
/// Robo3D skips scans with fewer ground points than this.
pub const MIN_GROUND: usize = 1000;

/// Fresnel power coefficients `(R_s, T_s, R_p, T_p, θ_t)` at incidence `theta` from index `n1`
/// into `n2` (Snell's sine clipped to 1, as Robo3D does).
pub fn fresnel_power(theta: f64, n1: f64, n2: f64) -> (f64, f64, f64, f64, f64) {
    let out = (theta.sin() * n1 / n2).clamp(-1.0, 1.0).asin();
    let (ci, co) = (theta.cos(), out.cos());
    let rs = (n1 * ci - n2 * co) / (n1 * ci + n2 * co);
    let ts = 2.0 * n1 * ci / (n1 * ci + n2 * co);
    let rp = (n2 * ci - n1 * co) / (n2 * ci + n1 * co);
    let tp = 2.0 * n1 * ci / (n2 * ci + n1 * co);
    let fraction = ci * n1 / n2 / co;
    (rs * rs, ts * ts / fraction, rp * rp, tp * tp / fraction, out)
}

/// The larger of the s and p transmittances through the film to ground of reflectivity `rho`
/// and back, with every multiple reflection between ground and surface.
pub fn ground_transmittance(theta: f64, rho: f64) -> f64 {
    let (_, tas, _, tap, out) = fresnel_power(theta, N_AIR, N_WATER);
    let (rws, tws, rwp, twp, _) = fresnel_power(out, N_WATER, N_AIR);
    let ts = tas * rho * tws / (1.0 - rho * rws);
    let tp = tap * rho * twp / (1.0 - rho * rwp);
    ts.max(tp)
}

pub(super) fn apply(
    scan: &Scan,
    water_m: f64,
    noise_floor: f64,
    ground: &[u32],
    intensity_max: f32,
    hist_lower: f64,
) -> Result<Scan> {
    let valid = water_m.is_finite() && water_m >= 0.0 && noise_floor.is_finite() && noise_floor >= 0.0;
    if !valid || intensity_max.is_nan() || intensity_max <= 0.0 {
        return Err(Error::Invalid {
            key: "wet_ground",
            value: format!("water {water_m} m, noise floor {noise_floor}, intensity max {intensity_max}"),
            reason: "water height and noise floor must be finite and >= 0, intensity max > 0",
        });
    }
    let semantic = super::labels(scan, "wet_ground", "needs semantic labels to find the ground")?;
    let is_ground: Vec<bool> = semantic.iter().map(|l| ground.contains(l)).collect();
    let idx: Vec<usize> = (0..scan.len()).filter(|&i| is_ground[i]).collect();
    if idx.len() < MIN_GROUND {
        return Ok(scan.clone());
    }
    let scale = intensity_max as f64;
    let geo: Vec<(f64, f64)> = idx.iter().map(|&i| cos_incidence(&scan.xyzi[i])).collect();
    let fit_pts: Vec<usize> = (0..idx.len()).filter(|&k| geo[k].1 > 0.0).collect();
    let dist: Vec<f64> = fit_pts.iter().map(|&k| geo[k].0).collect();
    let n: Vec<f64> = fit_pts.iter().map(|&k| scan.xyzi[idx[k]][3] as f64 / scale / geo[k].1).collect();
    let Some(fit) = estimate(&dist, &n, hist_lower, noise_floor) else {
        return Ok(scan.clone());
    };
    let f = (water_m / PAVEMENT_DEPTH_M).clamp(0.0, 1.0);
    let mut order: Vec<usize> = (0..scan.len()).filter(|&i| !is_ground[i]).collect();
    let mut new_i = Vec::with_capacity(idx.len());
    for (k, &i) in idx.iter().enumerate() {
        let (d, c) = geo[k];
        let orig = scan.xyzi[i][3] as f64 / scale;
        if c.is_nan() || c <= 0.0 {
            order.push(i);
            new_i.push(scan.xyzi[i][3]);
            continue;
        }
        let theta = c.acos();
        let power = fit.power(d);
        let rho = orig / c / power;
        let t = ground_transmittance(theta, rho.clamp(0.05, 1.0));
        let tw = (1.0 - f) * rho + f * t / theta;
        let wet = (power * c * tw).clamp(0.0, orig.max(0.0));
        if wet > fit.noise(d) * c {
            order.push(i);
            new_i.push((wet * scale) as f32);
        }
    }
    let non_ground = order.len() - new_i.len();
    let mut out = scan.select(&order);
    for (p, v) in out.xyzi[non_ground..].iter_mut().zip(new_i) {
        p[3] = v;
    }
    Ok(out)
}
