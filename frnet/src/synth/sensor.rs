//! The simulated spinning LiDARs: per-beam elevation layout with calibration offsets, the
//! counter-based per-ray noise, and the return model (range noise, dropouts, intensity).
//!
//! Return power is `ρ·cos θ / r²` (reflectivity, incidence, range); below a threshold the beam
//! gets no echo, so dark paint, glass, far and grazing surfaces thin out as on a real sensor.
//! Remission is `ρ·(k + (1−k)·cos θ)` with noise, clamped to [0, 1] and quantised to 0.01 like
//! KITTI's; retro-reflective plates (signs, lane paint) stay bright at any incidence.

use super::Profile;

/// splitmix64's finaliser (Steele et al.), the counter-based hash behind all per-ray noise.
#[inline]
pub fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Hash of a key extended by one more value.
#[inline]
pub fn hash2(key: u64, v: u64) -> u64 {
    splitmix64(key ^ splitmix64(v))
}

/// A tiny counter-based generator: a ray's noise depends only on its key, never on the order
/// or the thread in which rays are cast.
#[derive(Debug, Clone, Copy)]
pub struct RayRng(u64);

impl RayRng {
    pub fn new(key: u64) -> Self {
        Self(key)
    }

    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        splitmix64(self.0)
    }

    /// Uniform in [0, 1).
    #[inline]
    pub fn uniform(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 * (1.0 / (1u64 << 24) as f32)
    }

    /// Standard normal (Box–Muller).
    #[inline]
    pub fn normal(&mut self) -> f32 {
        let u1 = (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64);
        let u2 = self.uniform() as f64;
        ((-2.0 * (1.0 - u1).ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32
    }
}

/// One laser: elevation and azimuth offset in radians, with the derived direction terms.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Beam {
    pub elevation: f32,
    pub azimuth_offset: f32,
    pub cos_el: f32,
    pub sin_el: f32,
    /// tan(elevation): the ray's dz per horizontal metre, compared with primitive bounds.
    pub slope: f32,
    /// Height of this laser's optical centre above the sensor origin (m). The HDL-64E's
    /// blocks sit ~0.2 / 0.15 m above its frame origin, so near points of a beam appear at a
    /// higher pitch than far ones and rows of the range image interleave as in real scans.
    pub z_offset: f32,
}

/// A spinning LiDAR: beams top-first, azimuth steps per revolution and the return model.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorModel {
    pub beams: Vec<Beam>,
    pub azimuth_steps: usize,
    /// Height of the optical centre above the road (m).
    pub height: f32,
    pub min_range: f32,
    pub max_range: f32,
    /// Gaussian range noise σ (m).
    pub range_sigma: f32,
    /// Probability that a beam returns nothing regardless of the target.
    pub dropout: f32,
    /// Smallest detectable `ρ·cos θ / r²`.
    pub power_min: f32,
    /// Remission noise σ (absolute).
    pub intensity_sigma: f32,
}

impl SensorModel {
    /// The sensor of a profile. Calibration offsets are fixed per profile (one physical
    /// sensor per benchmark), not drawn from the dataset seed.
    pub fn new(profile: Profile) -> Self {
        let elev_deg: Vec<f32> = match profile {
            // HDL-64E: two blocks of 32 lasers, the upper one about 1/3° apart, the lower 1/2°.
            Profile::Kitti64 => {
                let mut e = linspace(2.4, -8.3, 32);
                e.extend(linspace(-8.8, -24.6, 32));
                e
            }
            // HDL-32E: 32 lasers evenly 1.26° apart inside the configured +10° / −30° window.
            Profile::Nuscenes32 => linspace(9.6, -29.6, 32),
            // Pandora / Pandar40: 1° spacing outside, 1/3° in the dense band around the horizon.
            Profile::Poss40 => {
                let mut e = linspace(7.0, 2.0, 6);
                e.extend(linspace(5.0 / 3.0, -6.0, 24));
                e.extend(linspace(-7.0, -15.8, 10));
                e
            }
        };
        let sensor = profile.sensor();
        debug_assert_eq!(elev_deg.len(), sensor.beams);
        let calib = splitmix64(0x5EED_F5E4 ^ profile as u64);
        let block_offset = |b: usize| match profile {
            Profile::Kitti64 if b < 32 => 0.20,
            Profile::Kitti64 => 0.15,
            _ => 0.0,
        };
        let beams = elev_deg
            .iter()
            .enumerate()
            .map(|(b, &deg)| {
                let mut r = RayRng::new(hash2(calib, b as u64));
                let elevation = (deg + 0.06 * (2.0 * r.uniform() - 1.0)).to_radians();
                let azimuth_offset = (0.12 * (2.0 * r.uniform() - 1.0)).to_radians();
                let (sin_el, cos_el) = elevation.sin_cos();
                Beam {
                    elevation,
                    azimuth_offset,
                    cos_el,
                    sin_el,
                    slope: sin_el / cos_el,
                    z_offset: block_offset(b),
                }
            })
            .collect();
        Self {
            beams,
            azimuth_steps: profile.azimuth_steps(),
            height: profile.sensor_height(),
            min_range: 1.0,
            max_range: profile.max_range(),
            range_sigma: 0.02,
            dropout: 0.02,
            power_min: 4e-6,
            intensity_sigma: 0.02,
        }
    }

    /// The echo of a hit at distance `t` with incidence cosine `cos_i` on a surface of
    /// reflectivity `refl`: `Some((measured range, remission))`, or `None` for no return.
    #[inline]
    pub fn echo(&self, rng: &mut RayRng, t: f32, cos_i: f32, refl: f32, retro: bool) -> Option<(f32, f32)> {
        if rng.uniform() < self.dropout || t < self.min_range {
            return None;
        }
        let cos_i = cos_i.clamp(0.0, 1.0);
        let gain = if retro { 0.9 + 0.1 * cos_i } else { cos_i };
        // Log-normal jitter of the detection threshold softens the dark / far / grazing edge.
        let power = refl * gain / (t * t) * (0.35 * rng.normal()).exp();
        if power < self.power_min || cos_i < 0.005 {
            return None;
        }
        let range = t + self.range_sigma * rng.normal();
        if range >= self.max_range || range < self.min_range {
            return None;
        }
        let shade = if retro { gain } else { 0.4 + 0.6 * cos_i };
        let i = refl * shade * (1.0 + 0.08 * rng.normal()) + self.intensity_sigma * rng.normal();
        Some((range, (i.clamp(0.0, 1.0) * 100.0).round() / 100.0))
    }
}

/// `n` values from `a` to `b` inclusive.
fn linspace(a: f32, b: f32, n: usize) -> Vec<f32> {
    (0..n).map(|i| a + (b - a) * i as f32 / (n - 1) as f32).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn beams_are_top_first_inside_the_fov() {
        for p in Profile::ALL {
            let m = SensorModel::new(p);
            let s = p.sensor();
            assert_eq!(m.beams.len(), s.beams);
            for w in m.beams.windows(2) {
                assert!(w[0].elevation > w[1].elevation, "{p:?}");
            }
            let (top, bottom) =
                (m.beams[0].elevation.to_degrees(), m.beams[s.beams - 1].elevation.to_degrees());
            assert!(top <= s.fov_up_deg && bottom >= s.fov_down_deg, "{p:?} {top} {bottom}");
        }
        // The HDL-64E's upper block is denser than its lower block.
        let k = SensorModel::new(Profile::Kitti64);
        let gap = |i: usize| (k.beams[i].elevation - k.beams[i + 1].elevation).to_degrees();
        assert!(gap(10) < 0.4 && gap(50) > 0.45, "{} {}", gap(10), gap(50));
    }

    #[test]
    fn noise_is_counter_based_and_normal() {
        let mut a = RayRng::new(hash2(1, 2));
        let mut b = RayRng::new(hash2(1, 2));
        assert_eq!(a.next_u64(), b.next_u64());
        let mut r = RayRng::new(7);
        let xs: Vec<f32> = (0..20000).map(|_| r.normal()).collect();
        let mean = xs.iter().sum::<f32>() / xs.len() as f32;
        let var = xs.iter().map(|x| (x - mean) * (x - mean)).sum::<f32>() / xs.len() as f32;
        assert!(mean.abs() < 0.03 && (var - 1.0).abs() < 0.05, "{mean} {var}");
    }

    #[test]
    fn echoes_fade_with_range_darkness_and_grazing() {
        let m = SensorModel::new(Profile::Kitti64);
        let rate = |t: f32, cos: f32, refl: f32| {
            let mut r = RayRng::new(99);
            (0..2000).filter(|_| m.echo(&mut r, t, cos, refl, false).is_some()).count() as f32 / 2000.0
        };
        assert!(rate(10.0, 0.9, 0.5) > 0.95);
        assert!(rate(100.0, 0.05, 0.3) < 0.05, "far grazing asphalt is lost");
        assert!(rate(100.0, 0.9, 0.02) < 0.3, "far dark glass is mostly lost");
        let mut r = RayRng::new(5);
        for _ in 0..1000 {
            if let Some((range, i)) = m.echo(&mut r, 20.0, 0.7, 0.6, false) {
                assert!((range - 20.0).abs() < 0.15 && (0.0..=1.0).contains(&i));
            }
        }
    }
}
