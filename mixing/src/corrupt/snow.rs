//! Snow: Hahner et al.'s LiDAR snowfall simulation (CVPR 2022) as Robo3D runs it
//! (`snow/simulation.py`, `sampling.py`). Snowflakes are opaque discs in the plane of each
//! beam; a beam (full opening 3 mrad) whose cone is partly blocked by flakes in front of its
//! target receives the sum of `sin²`-shaped echoes from each flake and from the target,
//! weighted by the share of the cone each one occupies. The strongest echo wins: near the
//! target the point stays and takes the echo's intensity, elsewhere the point moves to the
//! flake and is labelled snow (ignore). Points below an adaptive noise floor estimated from
//! the ground ([`super::laser`], `noise_floor = 0.7`) are then deleted, unless they are snow.
//!
//! The flakes ([`SnowField`]) are built here from the model's equations, deterministically
//! from a seed, instead of read from Robo3D's `npy/gunn_*` files: per channel file (64) a 2-D
//! disc of radius 80 m is filled by dart throwing until the flakes cover the occupancy ratio
//! `s / (3.6·10⁶ · ρ_s · v)` of it (snow density 0.1 g/cm³); diameters follow Gunn and
//! Marshall's exponential law `Λ = 25.5 R^−0.48` cm⁻¹ of the rain-equivalent rate
//! `R = (s / (487 ρ_s · 3 mm · v))^{3/2}` (redrawn above 20 mm); each flake is cut by the beam
//! plane at a uniform height, radius `√((D/2)² − h²)`; no flake covers the sensor or touches
//! another. Levels: (snowfall mm/h, terminal velocity m/s) = (0.5, 2.0), (1.0, 1.6),
//! (2.5, 1.6). A scan draws which file each channel reads (Robo3D's shuffled `order`).
//!
//! Robo3D's code, kept as written: every echo of a blocked beam — the target's included —
//! is computed with the flake's 90 %-reflectivity power `0.9 · max_intensity` (its variable is
//! overwritten inside the loop and never restored), so a blocked beam's intensity does not
//! depend on the target's own; intensities are on 0..255 (SemanticKITTI × 255, back after);
//! max intensity 230 on channels 53, 55, 56, 58 (elevation rows on KITTI), 255 elsewhere;
//! channels are the elevation row of a 64 × (+3°/−25°) projection on KITTI, the ring on nuScenes.
//! Deviations: no per-laser focal-distance intensity correction (Robo3D reads a Velodyne
//! HDL-64E S3 calibration file, which we do not ship; on KITTI it is indexed by elevation row,
//! not laser id, anyway); a target beyond the 123 m echo buffer adds no echo (Robo3D indexes
//! past its buffer there); a scan without a usable ground fit keeps every point instead of
//! failing; flake files are independent ChaCha8 streams, not numpy's PCG64 forked per worker.

use std::f64::consts::PI;
use std::sync::{Arc, Mutex, OnceLock};

use crate::error::{Error, Result};
use crate::pipeline::sample_rng;
use crate::scan::Scan;

use super::beams::BeamRule;
use super::laser::{cos_incidence, estimate, quadratic_fit};

/// (snowfall rate mm/h, terminal velocity m/s) per level.
pub const RATES: [(f64, f64); 3] = [(0.5, 2.0), (1.0, 1.6), (2.5, 1.6)];
/// Noise floor of the threshold, every level.
pub const NOISE_FLOOR: f64 = 0.7;
/// Robo3D's particle seed (`default_rng(42)` in `sampling.py`).
pub const PARTICLE_SEED: u64 = 42;
/// Full beam opening angle, rad.
pub const BEAM_DIVERGENCE: f64 = 0.003;
/// Radius of the flake disc per channel, m.
pub const DISC_RADIUS: f64 = 80.0;
/// Channel files per level.
pub const FILES: usize = 64;
const SNOW_DENSITY: f64 = 0.1;
const C: f64 = 299_792_458.0;
/// HDL-64's half-power pulse width, s, and the echo buffer: 10 bins a metre to 120 m + cτ.
const TAU_H: f64 = 1e-8;
const LIDAR_RANGE: f64 = 120.0;
const BINS_PER_M: f64 = 10.0;
/// Angular bins of the flake index per channel.
const AZ_BINS: usize = 4096;

/// Robo3D's occupancy ratio: the share of the beam plane flakes cover.
pub fn occupancy(rate: f64, velocity: f64) -> f64 {
    rate / (3.6e6 * SNOW_DENSITY * velocity)
}

/// The rain-equivalent rate of a snowfall, mm/h.
pub fn rain_rate(rate: f64, velocity: f64) -> f64 {
    (rate / (487.0 * SNOW_DENSITY * 0.003 * velocity)).powf(1.5)
}

/// Gunn–Marshall's slope Λ, cm⁻¹: diameters are exponential with mean 1/Λ cm.
pub fn gunn_lambda(rate: f64, velocity: f64) -> f64 {
    25.5 * rain_rate(rate, velocity).powf(-0.48)
}

/// The flakes of one channel file, indexed by azimuth.
pub struct Particles {
    /// Centre distance from the sensor, m; centre azimuth in [0, 2π); half the angle the
    /// disc subtends from the sensor, `asin(ρ / r)`; disc radius ρ, m.
    pub range: Vec<f64>,
    pub azimuth: Vec<f64>,
    pub half_angle: Vec<f64>,
    pub radius: Vec<f64>,
    /// Flakes whose angular interval touches bin `b`: `members[offsets[b]..offsets[b + 1]]`.
    offsets: Vec<u32>,
    members: Vec<u32>,
}

/// The 64 channel files of one snowfall.
pub struct SnowField {
    pub files: Vec<Particles>,
}

impl Particles {
    /// Dart throwing in the 80 m disc until the covered area reaches `occupancy · π R0²`.
    pub fn sample(rate: f64, velocity: f64, seed: u64, file: usize) -> Self {
        use rand::Rng;
        let mut rng = sample_rng(seed, file as u64);
        let target = occupancy(rate, velocity) * DISC_RADIUS * DISC_RADIUS; // Σρ² ≥ occ·R0²
        let mean_mm = 10.0 / gunn_lambda(rate, velocity);
        let cell = 0.025; // ≥ the largest flake's diameter (20 mm), so neighbours suffice
        let key = |x: f64, y: f64| ((x / cell).floor() as i64, (y / cell).floor() as i64);
        let mut grid: std::collections::HashMap<(i64, i64), Vec<u32>> = Default::default();
        let (mut xs, mut ys, mut rs) = (Vec::<f64>::new(), Vec::<f64>::new(), Vec::<f64>::new());
        let mut covered = 0.0;
        while covered < target {
            let r = rng.random_range(0.0..DISC_RADIUS * DISC_RADIUS).sqrt();
            let a = rng.random_range(0.0..2.0) * PI;
            let d = loop {
                let u: f64 = rng.random();
                let d_mm = -mean_mm * (1.0 - u).ln();
                if d_mm <= 20.0 {
                    break d_mm / 1000.0;
                }
            };
            let h = rng.random_range(-d / 2.0..d / 2.0);
            let rho = ((d / 2.0) * (d / 2.0) - h * h).max(0.0).sqrt();
            let (x, y) = (r * a.cos(), r * a.sin());
            if r <= rho {
                continue; // covers the sensor
            }
            let (kx, ky) = key(x, y);
            let touches = (-1..=1).any(|i| {
                (-1..=1).any(|j| {
                    grid.get(&(kx + i, ky + j)).is_some_and(|v| {
                        v.iter().any(|&p| {
                            let p = p as usize;
                            ((xs[p] - x).powi(2) + (ys[p] - y).powi(2)).sqrt() <= rs[p] + rho
                        })
                    })
                })
            });
            if touches {
                continue;
            }
            grid.entry((kx, ky)).or_default().push(xs.len() as u32);
            xs.push(x);
            ys.push(y);
            rs.push(rho);
            covered += rho * rho;
        }
        Self::index(&xs, &ys, rs)
    }

    fn index(xs: &[f64], ys: &[f64], radius: Vec<f64>) -> Self {
        let n = xs.len();
        let range: Vec<f64> = (0..n).map(|i| xs[i].hypot(ys[i])).collect();
        let azimuth: Vec<f64> = (0..n).map(|i| ys[i].atan2(xs[i]).rem_euclid(2.0 * PI)).collect();
        let half_angle: Vec<f64> = (0..n).map(|i| (radius[i] / range[i]).min(1.0).asin()).collect();
        let bw = 2.0 * PI / AZ_BINS as f64;
        let span = |i: usize| -> (i64, i64) {
            let lo = ((azimuth[i] - half_angle[i]) / bw).floor() as i64;
            let hi = ((azimuth[i] + half_angle[i]) / bw).floor() as i64;
            (lo, hi.min(lo + AZ_BINS as i64 - 1))
        };
        let mut counts = vec![0u32; AZ_BINS + 1];
        for i in 0..n {
            let (lo, hi) = span(i);
            for b in lo..=hi {
                counts[b.rem_euclid(AZ_BINS as i64) as usize + 1] += 1;
            }
        }
        for b in 0..AZ_BINS {
            counts[b + 1] += counts[b];
        }
        let mut fill = counts.clone();
        let mut members = vec![0u32; counts[AZ_BINS] as usize];
        for i in 0..n {
            let (lo, hi) = span(i);
            for b in lo..=hi {
                let b = b.rem_euclid(AZ_BINS as i64) as usize;
                members[fill[b] as usize] = i as u32;
                fill[b] += 1;
            }
        }
        Self { range, azimuth, half_angle, radius, offsets: counts, members }
    }

    /// The beam of azimuth `phi` to a target at `d` m: each flake in front that blocks part
    /// of the cone, nearest first, with the share it blocks (nearer flakes shadow farther
    /// ones), then the target's unblocked share. Empty if no flake blocks anything.
    pub fn occlusion(&self, phi: f64, d: f64) -> Vec<(f64, f64)> {
        let delta = BEAM_DIVERGENCE / 2.0;
        let bw = 2.0 * PI / AZ_BINS as f64;
        let (b0, b1) = (((phi - delta) / bw).floor() as i64, ((phi + delta) / bw).floor() as i64);
        let mut hits: Vec<(f64, u32, f64, f64)> = Vec::new();
        for b in b0..=b1 {
            let b = b.rem_euclid(AZ_BINS as i64) as usize;
            for &p in &self.members[self.offsets[b] as usize..self.offsets[b + 1] as usize] {
                let i = p as usize;
                if self.range[i] >= d || hits.iter().any(|h| h.1 == p) {
                    continue;
                }
                let rel = (self.azimuth[i] - phi + PI).rem_euclid(2.0 * PI) - PI;
                let (lo, hi) =
                    ((rel - self.half_angle[i]).max(-delta), (rel + self.half_angle[i]).min(delta));
                if lo < hi {
                    hits.push((self.range[i], p, lo, hi));
                }
            }
        }
        if hits.is_empty() {
            return Vec::new();
        }
        hits.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let mut ends: Vec<f64> = vec![-delta, delta];
        for h in &hits {
            ends.extend([h.2, h.3]);
        }
        ends.sort_by(f64::total_cmp);
        ends.dedup();
        let mut claimed = vec![0.0; hits.len()];
        let mut free = 0.0;
        for w in ends.windows(2) {
            let mid = 0.5 * (w[0] + w[1]);
            match hits.iter().position(|h| h.2 <= mid && mid <= h.3) {
                Some(j) => claimed[j] += w[1] - w[0],
                None => free += w[1] - w[0],
            }
        }
        let mut out: Vec<(f64, f64)> = hits
            .iter()
            .zip(&claimed)
            .filter(|(_, &c)| c > 0.0)
            .map(|(h, &c)| (h.0, (c / BEAM_DIVERGENCE).clamp(0.0, 1.0)))
            .collect();
        if out.is_empty() {
            return out;
        }
        out.push((d, (free / BEAM_DIVERGENCE).clamp(0.0, 1.0)));
        out
    }
}

impl SnowField {
    pub fn build(rate: f64, velocity: f64, seed: u64) -> Self {
        Self { files: (0..FILES).map(|f| Particles::sample(rate, velocity, seed, f)).collect() }
    }

    /// The field of a snowfall, built once per process.
    pub fn cached(rate: f64, velocity: f64, seed: u64) -> Arc<SnowField> {
        type Cache = Mutex<Vec<((u64, u64, u64), Arc<SnowField>)>>;
        static CACHE: OnceLock<Cache> = OnceLock::new();
        let key = (rate.to_bits(), velocity.to_bits(), seed);
        let cache = CACHE.get_or_init(Default::default);
        let mut c = cache.lock().unwrap_or_else(|e| e.into_inner());
        if let Some((_, f)) = c.iter().find(|(k, _)| *k == key) {
            return f.clone();
        }
        let f = Arc::new(SnowField::build(rate, velocity, seed));
        c.push((key, f.clone()));
        f
    }
}

fn crossover(r: f64) -> f64 {
    ((r - 0.9) / (1.0 - 0.9)).clamp(0.0, 1.0)
}

/// What the beam sees: the strongest echo's bin intensity and range (Robo3D's 10 cm buffer).
pub fn strongest_echo(entries: &[(f64, f64)], max_intensity: f64) -> (f64, f64) {
    let ctau = C * TAU_H;
    let m = (LIDAR_RANGE * BINS_PER_M + ctau * BINS_PER_M).ceil() as usize;
    let extent = LIDAR_RANGE + ctau;
    let mut power = vec![0.0f64; m];
    // Robo3D's C_A·P0 of a flake, kept for the target too (see the module doc).
    let cap = 0.9 * max_intensity;
    for &(r, ratio) in entries {
        let start = (r * BINS_PER_M).ceil().max(0.0) as usize;
        let end = (((r + ctau) * BINS_PER_M).floor() as usize + 1).min(m);
        let w = cap * ratio * crossover(r) / (r * r);
        for (k, p) in power.iter_mut().enumerate().take(end).skip(start) {
            let rk = (extent * k as f64 / (m - 1) as f64 * 100.0).round() / 100.0;
            let s = (PI * (rk - r) / ctau).sin();
            *p += w * s * s;
        }
    }
    let (mut best, mut k_best) = (power[0], 0);
    for (k, &p) in power.iter().enumerate() {
        if p > best {
            (best, k_best) = (p, k);
        }
    }
    (best.clamp(0.0, max_intensity), k_best as f64 / BINS_PER_M - ctau / 2.0)
}

/// The snow plan's replay.
#[allow(clippy::too_many_arguments)]
pub(super) fn apply(
    scan: &Scan,
    rate: f64,
    velocity: f64,
    particle_seed: u64,
    order: &[u32],
    rule: &BeamRule,
    ground: &[u32],
    label: u32,
    intensity_max: f32,
) -> Result<Scan> {
    if !(rate > 0.0 && rate.is_finite() && velocity > 0.0 && velocity.is_finite() && intensity_max > 0.0) {
        return Err(Error::Invalid {
            key: "snow",
            value: format!("rate {rate} mm/h, velocity {velocity} m/s, intensity max {intensity_max}"),
            reason: "snowfall rate, terminal velocity and intensity max must be finite and > 0",
        });
    }
    let mut sorted: Vec<u32> = order.to_vec();
    sorted.sort_unstable();
    if sorted != (0..FILES as u32).collect::<Vec<_>>() {
        return Err(Error::Invalid {
            key: "snow.order",
            value: format!("{order:?}"),
            reason: "must be a permutation of 0..64",
        });
    }
    let semantic =
        super::labels(scan, "snow", "needs semantic labels to find the ground for the noise floor")?;
    let to255 = 255.0 / intensity_max as f64;
    let channels = rule.beam_ids(scan)?;
    let field = SnowField::cached(rate, velocity, particle_seed);
    let mut out = scan.clone();
    let mut new_labels = semantic.to_vec();
    let mut scattered = vec![false; scan.len()];
    let mut value = vec![0.0f64; scan.len()];
    // Each point's range and incidence on the clean scan: the beam's target and the ground fit.
    let geo: Vec<(f64, f64)> = scan.xyzi.iter().map(cos_incidence).collect();
    for (i, p) in out.xyzi.iter_mut().enumerate() {
        let d = geo[i].0;
        value[i] = p[3] as f64 * to255;
        let c = channels[i] as usize;
        let phi = (p[1] as f64).atan2(p[0] as f64).rem_euclid(2.0 * PI);
        let entries = field.files[order[c % FILES] as usize].occlusion(phi, d);
        if entries.is_empty() || d <= 0.0 {
            continue;
        }
        let max_i = if [53, 55, 56, 58].contains(&c) { 230.0 } else { 255.0 };
        let (i_max, d_max) = strongest_echo(&entries, max_i);
        let v = i_max.trunc();
        if (d_max - d).abs() >= 2.0 / BINS_PER_M {
            let s = (d_max / d) as f32;
            for x in p.iter_mut().take(3) {
                *x *= s;
            }
            new_labels[i] = label;
            scattered[i] = true;
        }
        value[i] = v;
        p[3] = (v / to255) as f32;
    }
    // The noise floor from the clean scan's ground, as a quadratic in range.
    let (mut gd, mut gn, mut gc) = (Vec::new(), Vec::new(), Vec::new());
    for (i, p) in scan.xyzi.iter().enumerate() {
        let (d, c) = geo[i];
        if ground.contains(&semantic[i]) && c > 0.0 {
            gd.push(d);
            gn.push(p[3] as f64 * to255 / c);
            gc.push(c);
        }
    }
    let threshold = estimate(&gd, &gn, 5.0, NOISE_FLOOR).and_then(|fit| {
        let t: Vec<f64> = gd.iter().zip(&gc).map(|(&d, &c)| fit.noise(d) * c).collect();
        quadratic_fit(&gd, &t)
    });
    out.semantic = Some(new_labels);
    let Some([a, b, c0]) = threshold else {
        return Ok(out);
    };
    let kept: Vec<usize> = (0..scan.len())
        .filter(|&i| {
            let d = geo[i].0;
            scattered[i] || value[i] > a * d * d + b * d + c0
        })
        .collect();
    Ok(out.select(&kept))
}
