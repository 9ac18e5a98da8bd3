//! Fog: Hahner et al.'s LiDAR fog simulation (ICCV 2021) as Robo3D runs it. Each point's return
//! is split into a hard-target part, attenuated by `exp(−2αr)`, and the fog's own soft-target
//! backscatter; where the backscatter is the stronger echo, the sensor reports the fog instead:
//! the point moves to the fog's peak range (with Robo3D's ±10 m noise) and is labelled ignore.
//!
//! The soft response of a pulse of half-power width τ_h (`sin²` shape, 20 ns) at range R is
//! `∫₀^{2τ_h} sin²(πt/2τ_h) · e^{−2α(R − ct/2)} · ξ(R − ct/2) / (R − ct/2)² dt` (in s/m²; the
//! system constants cancel), with the bistatic crossover ξ rising linearly from 0 at 0.9 m to
//! 1 at 1.0 m and the integrand 0 below 0.9 m. Hahner's table stores, per hard-target range
//! r0 (0.1 m steps to 200 m), the peak of that response over R ≤ r0 (the fog in front of the
//! target) and where it is. For R < r0 the integrand does not depend on r0, so one response
//! curve per α gives every entry as a running maximum; we build it here from the equation
//! (2000 R samples, 2000 t samples, scipy's old `simps(even='avg')`), deterministically,
//! instead of reading Robo3D's pickles.
//!
//! Robo3D's settings: α drawn per scan from {0, 0.005, 0.01, 0.02, 0.03, 0.06}, β = 0.008 /
//! 0.05 / 0.2 for light / moderate / heavy, β₀ = 10⁻⁶/π, fog response
//! `i_fog = integral · i · r0² · β/β₀` (no clip), noise variant v1 (range ·= r0/U(r0−10, r0+10)).
//! Simplification: Robo3D's quirk for r0 < 10 m, where U(r0−10, r0+10) can be ≈ 0 and the
//! factor explodes, is kept but |u| is floored at 1 mm so every point stays finite.

use std::sync::OnceLock;

use rand::Rng;

use crate::error::{Error, Result};
use crate::pipeline::sample_rng;
use crate::scan::Scan;

/// The extinction coefficients Robo3D draws from, 1/m.
pub const ALPHAS: [f64; 6] = [0.0, 0.005, 0.01, 0.02, 0.03, 0.06];
/// Backscattering coefficient per level, 1/(m·sr).
pub const BETAS: [f64; 3] = [0.008, 0.05, 0.2];
/// Differential reflectivity of the hard target, Γ/π with Γ = 10⁻⁶.
pub const BETA0: f64 = 1e-6 / std::f64::consts::PI;
/// Half-power pulse width, s.
const TAU_H: f64 = 20e-9;
/// Bistatic crossover: no overlap below R1, full above R2, m.
const R1: f64 = 0.9;
const R2: f64 = 1.0;
const C: f64 = 299_792_458.0;
/// Table extent and sample counts (Robo3D's `r_range = 200`, `n = 10 · 200`).
const R_MAX: f64 = 200.0;
const SAMPLES: usize = 2000;
/// Robo3D's range noise, m (variant v1).
pub const NOISE_M: f32 = 10.0;

/// Per hard-target range key `k` (r0 = k / 10 m): the fog's peak range and its integral.
pub struct FogTable {
    pub distance: Vec<f64>,
    pub integral: Vec<f64>,
}

fn crossover(r: f64) -> f64 {
    ((r - R1) / (R2 - R1)).clamp(0.0, 1.0)
}

/// The soft-target response at range `r` for extinction `alpha`, s/m².
pub fn soft_response(alpha: f64, r: f64) -> f64 {
    let dt = 2.0 * TAU_H / (SAMPLES - 1) as f64;
    let g: Vec<f64> = (0..SAMPLES)
        .map(|k| {
            let t = k as f64 * dt;
            let rr = r - C * t / 2.0;
            // Robo3D's guard `t < 2(R − R1)/c`: no echo from inside the crossover.
            if t >= 2.0 * (r - R1) / C {
                return 0.0;
            }
            let s = (std::f64::consts::PI * t / (2.0 * TAU_H)).sin();
            s * s * (-2.0 * alpha * rr).exp() * crossover(rr) / (rr * rr)
        })
        .collect();
    simpson_avg(&g, dt)
}

/// scipy's `simps(y, dx=h, even='avg')`: for an odd number of intervals, the mean of Simpson on
/// the first n−1 intervals plus a trapezoid on the last, and a trapezoid on the first plus
/// Simpson on the rest.
pub fn simpson_avg(y: &[f64], h: f64) -> f64 {
    fn simpson(y: &[f64], h: f64) -> f64 {
        // y.len() odd: an even number of intervals.
        let n = y.len() - 1;
        let inner: f64 = (1..n).map(|i| if i % 2 == 1 { 4.0 * y[i] } else { 2.0 * y[i] }).sum();
        h / 3.0 * (y[0] + inner + y[n])
    }
    let n = y.len();
    if n < 2 {
        return 0.0;
    }
    if n % 2 == 1 {
        return simpson(y, h);
    }
    let trap = |a: f64, b: f64| h * (a + b) / 2.0;
    let first = if n > 2 { simpson(&y[..n - 1], h) } else { 0.0 } + trap(y[n - 2], y[n - 1]);
    let last = trap(y[0], y[1]) + if n > 2 { simpson(&y[1..], h) } else { 0.0 };
    (first + last) / 2.0
}

impl FogTable {
    /// Hahner's lookup table for one α, from the response equation.
    pub fn build(alpha: f64) -> Self {
        let rs: Vec<f64> = (0..SAMPLES).map(|j| R_MAX * j as f64 / (SAMPLES - 1) as f64).collect();
        let response: Vec<f64> = rs.iter().map(|&r| soft_response(alpha, r)).collect();
        let keys = (R_MAX * 10.0) as usize + 1;
        let (mut distance, mut integral) = (Vec::with_capacity(keys), Vec::with_capacity(keys));
        let (mut best, mut next) = (0usize, 1usize);
        for k in 0..keys {
            let r0 = k as f64 / 10.0;
            // np.argmax over R ≤ r0 (the response is 0 beyond the target): the first peak.
            while next < SAMPLES && rs[next] <= r0 {
                if response[next] > response[best] {
                    best = next;
                }
                next += 1;
            }
            distance.push(rs[best]);
            integral.push(response[best]);
        }
        Self { distance, integral }
    }

    /// The cached table of α = `ALPHAS[i]`.
    pub fn cached(i: usize) -> &'static FogTable {
        static TABLES: [OnceLock<FogTable>; 6] = [
            OnceLock::new(),
            OnceLock::new(),
            OnceLock::new(),
            OnceLock::new(),
            OnceLock::new(),
            OnceLock::new(),
        ];
        TABLES[i].get_or_init(|| FogTable::build(ALPHAS[i]))
    }

    /// The entry of a hard target at `r0` m (rounded to 0.1 m, capped at 200 m).
    pub fn lookup(&self, r0: f64) -> (f64, f64) {
        let k = ((r0 * 10.0).round() as usize).min(self.distance.len() - 1);
        (self.distance[k], self.integral[k])
    }
}

/// The index in [`ALPHAS`] nearest to `alpha`, as Robo3D picks its table.
fn nearest_alpha(alpha: f64) -> usize {
    (0..ALPHAS.len())
        .min_by(|&a, &b| (ALPHAS[a] - alpha).abs().total_cmp(&(ALPHAS[b] - alpha).abs()))
        .unwrap_or(0)
}

pub(super) fn sample_alpha<R: Rng + ?Sized>(rng: &mut R) -> f64 {
    ALPHAS[rng.random_range(0..ALPHAS.len())]
}

pub(super) fn apply(scan: &Scan, alpha: f64, beta: f64, seed: u64, label: u32, round: bool) -> Result<Scan> {
    if !(alpha.is_finite() && alpha >= 0.0 && beta.is_finite() && beta > 0.0) {
        return Err(Error::Invalid {
            key: "fog.alpha/beta",
            value: format!("{alpha}/{beta}"),
            reason: "alpha must be >= 0 and beta > 0, both finite",
        });
    }
    let table = FogTable::cached(nearest_alpha(alpha));
    let mut rng = sample_rng(seed, 0);
    let mut out = scan.clone();
    let mut semantic = out.semantic.take();
    for (i, p) in out.xyzi.iter_mut().enumerate() {
        let r0 = ((p[0] * p[0] + p[1] * p[1] + p[2] * p[2]) as f64).sqrt();
        let intensity = p[3] as f64;
        let mut hard = intensity * (-2.0 * alpha * r0).exp();
        if round {
            hard = hard.round();
        }
        let (distance, integral) = table.lookup(r0);
        let fog = integral * intensity * r0 * r0 * beta / BETA0;
        if r0 > 0.0 && fog > hard {
            let u = rng.random_range((r0 as f32 - NOISE_M)..(r0 as f32 + NOISE_M));
            let u = if u.abs() < 1e-3 { 1e-3f32.copysign(u) } else { u };
            let scale = (distance / r0) as f32 * (r0 as f32 / u);
            for c in p.iter_mut().take(3) {
                *c *= scale;
            }
            p[3] = fog as f32;
            if let Some(s) = semantic.as_mut() {
                s[i] = label;
            }
        } else {
            p[3] = hard as f32;
        }
    }
    out.semantic = semantic;
    Ok(out)
}
