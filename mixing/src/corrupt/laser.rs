//! Bijelic's laser-parameter estimate, shared by wet ground and snow: from a scan's ground
//! points alone, guess the sensor's output power and the noise floor below which a return is
//! lost, both as straight lines in range (Robo3D `estimate_laser_parameters`, linear mode).
//!
//! Inputs are per ground point: range `d` and normalised intensity `n = i / cos θ` (θ the
//! flat-earth incidence angle). The power line is `15 · (a d + b)` with `(a, b)` the
//! least-squares fit of `n` on `d`. The noise line comes from a 50 × 2555 histogram of
//! (d ∈ [10, 70] m, n ∈ [lower, max n]) whose empty bins are set to the ground count: per range
//! row, the least-populated bin's lower edge is the row's minimum intensity; rows whose edge
//! exceeds 5 are fitted by least squares (more than three needed, else the power fit is
//! reused), and the threshold is `noise_floor · (a' d + b')`.
//!
//! Robo3D's row minimum is `argpartition(hist, 2)[:, 0]`; for kth < 3 numpy selects by
//! scanning for the first minimum, so position 0 is the least-populated bin of lowest
//! intensity, which is what we take. Deviations: where numpy would raise (max n ≤ lower) the
//! noise line reuses the power fit, as with too few rows; a degenerate power fit (under three
//! points, no spread in range) gives `None` and the caller leaves the scan unchanged.

/// The fitted lines: `power(d)` and `noise(d)` as `slope · d + intercept`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct LaserFit {
    pub power: (f64, f64),
    pub noise: (f64, f64),
    pub noise_floor: f64,
}

const POWER_FACTOR: f64 = 15.0;
const DIST_BINS: usize = 50;
const INTENSITY_BINS: usize = 2555;
const DIST_RANGE: (f64, f64) = (10.0, 70.0);

impl LaserFit {
    /// Relative output power at range `d`.
    pub fn power(&self, d: f64) -> f64 {
        POWER_FACTOR * (self.power.0 * d + self.power.1)
    }

    /// Adaptive noise threshold (in normalised-intensity units) at range `d`.
    pub fn noise(&self, d: f64) -> f64 {
        self.noise_floor * (self.noise.0 * d + self.noise.1)
    }
}

/// scipy's `linregress` slope and intercept; `None` for fewer than two points or no spread.
pub(super) fn linregress(x: &[f64], y: &[f64]) -> Option<(f64, f64)> {
    let n = x.len() as f64;
    if x.len() < 2 {
        return None;
    }
    let (mx, my) = (x.iter().sum::<f64>() / n, y.iter().sum::<f64>() / n);
    let (mut sxx, mut sxy) = (0.0, 0.0);
    for (&a, &b) in x.iter().zip(y) {
        sxx += (a - mx) * (a - mx);
        sxy += (a - mx) * (b - my);
    }
    if sxx.is_nan() || sxx <= 0.0 || !sxy.is_finite() {
        return None;
    }
    let slope = sxy / sxx;
    Some((slope, my - slope * mx))
}

/// `np.polyfit(x, y, 2)`: least-squares `[c2, c1, c0]`, on centred x for conditioning.
pub(super) fn quadratic_fit(x: &[f64], y: &[f64]) -> Option<[f64; 3]> {
    if x.len() < 3 {
        return None;
    }
    let n = x.len() as f64;
    let m = x.iter().sum::<f64>() / n;
    // Normal equations in u = x − m: [Σu⁴ Σu³ Σu²; Σu³ Σu² Σu; Σu² Σu n] · [p2 p1 p0] = [Σu²y Σuy Σy].
    let mut s = [0.0f64; 5];
    let mut t = [0.0f64; 3];
    for (&xi, &yi) in x.iter().zip(y) {
        let u = xi - m;
        let mut p = 1.0;
        for (k, sk) in s.iter_mut().enumerate() {
            *sk += p;
            if k < 3 {
                t[k] += p * yi;
            }
            p *= u;
        }
    }
    let a = [[s[4], s[3], s[2]], [s[3], s[2], s[1]], [s[2], s[1], s[0]]];
    let b = [t[2], t[1], t[0]];
    let [p2, p1, p0] = solve3(a, b)?;
    // Back from u = x − m: p2 (x − m)² + p1 (x − m) + p0.
    Some([p2, p1 - 2.0 * p2 * m, p2 * m * m - p1 * m + p0])
}

/// Gaussian elimination with partial pivoting; `None` if singular.
fn solve3(mut a: [[f64; 3]; 3], mut b: [f64; 3]) -> Option<[f64; 3]> {
    for c in 0..3 {
        let p = (c..3).max_by(|&i, &j| a[i][c].abs().total_cmp(&a[j][c].abs()))?;
        if a[p][c].is_nan() || a[p][c].abs() <= 1e-300 {
            return None;
        }
        a.swap(c, p);
        b.swap(c, p);
        let pivot = a[c];
        for r in c + 1..3 {
            let f = a[r][c] / pivot[c];
            for (x, &y) in a[r].iter_mut().zip(&pivot).skip(c) {
                *x -= f * y;
            }
            b[r] -= f * b[c];
        }
    }
    let mut x = [0.0; 3];
    for r in (0..3).rev() {
        let s: f64 = (r + 1..3).map(|k| a[r][k] * x[k]).sum();
        x[r] = (b[r] - s) / a[r][r];
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
}

/// The estimate from ground ranges `dist` and normalised intensities `n`; `lower` is the
/// histogram's lowest intensity (5 on SemanticKITTI, 0 in Robo3D's nuScenes wet ground).
pub(super) fn estimate(dist: &[f64], n: &[f64], lower: f64, noise_floor: f64) -> Option<LaserFit> {
    if n.len() < 3 {
        return None;
    }
    let power = linregress(dist, n)?;
    let upper = n.iter().copied().fold(f64::NEG_INFINITY, f64::max).abs();
    let noise = if upper > lower {
        let mut hist = vec![0u32; DIST_BINS * INTENSITY_BINS];
        let bin = |v: f64, (lo, hi): (f64, f64), bins: usize| -> Option<usize> {
            // numpy: half-open bins, the last one closed on the right.
            if !(lo..=hi).contains(&v) {
                return None;
            }
            Some((((v - lo) / (hi - lo) * bins as f64) as usize).min(bins - 1))
        };
        for (&d, &v) in dist.iter().zip(n) {
            if let (Some(i), Some(j)) =
                (bin(d, DIST_RANGE, DIST_BINS), bin(v, (lower, upper), INTENSITY_BINS))
            {
                hist[i * INTENSITY_BINS + j] += 1;
            }
        }
        let empty = n.len() as u32;
        let width = (upper - lower) / INTENSITY_BINS as f64;
        let dwidth = (DIST_RANGE.1 - DIST_RANGE.0) / DIST_BINS as f64;
        let (mut xs, mut edges) = (Vec::new(), Vec::new());
        for i in 0..DIST_BINS {
            let row = &hist[i * INTENSITY_BINS..(i + 1) * INTENSITY_BINS];
            let count = |j: usize| if row[j] == 0 { empty } else { row[j] };
            let j = (0..INTENSITY_BINS).min_by_key(|&j| (count(j), j)).unwrap_or(0);
            let edge = lower + j as f64 * width;
            if edge > 5.0 {
                xs.push(DIST_RANGE.0 + (i as f64 + 0.5) * dwidth);
                edges.push(edge);
            }
        }
        if xs.len() > 3 {
            linregress(&xs, &edges).unwrap_or(power)
        } else {
            power
        }
    } else {
        power
    };
    Some(LaserFit { power, noise, noise_floor })
}

/// Flat-earth incidence: `cos θ = −z / ‖p‖` (the beam against the upward normal).
pub(super) fn cos_incidence(p: &[f32; 4]) -> (f64, f64) {
    let d = ((p[0] * p[0] + p[1] * p[1] + p[2] * p[2]) as f64).sqrt();
    let c = if d > 0.0 { -(p[2] as f64) / d } else { 0.0 };
    (d, c)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fits_recover_known_lines_and_parabolas() {
        let x: Vec<f64> = (0..50).map(|i| i as f64 * 1.3 + 2.0).collect();
        let y: Vec<f64> = x.iter().map(|v| 0.25 * v - 3.0).collect();
        let (a, b) = linregress(&x, &y).unwrap();
        assert!((a - 0.25).abs() < 1e-12 && (b + 3.0).abs() < 1e-10, "{a} {b}");
        let q: Vec<f64> = x.iter().map(|v| 0.01 * v * v - 0.5 * v + 7.0).collect();
        let p = quadratic_fit(&x, &q).unwrap();
        for (got, want) in p.iter().zip([0.01, -0.5, 7.0]) {
            assert!((got - want).abs() < 1e-8, "{p:?}");
        }
        assert_eq!(linregress(&[1.0, 1.0], &[2.0, 3.0]), None);
    }

    #[test]
    fn noise_line_follows_each_ranges_lowest_return_and_falls_back_without_rows() {
        // Each range row holds single returns from 10 + 0.5 d upwards, 0.1 apart (wider than a
        // bin): its least-populated bins hold one point, the first of them at the row's floor.
        let (mut dist, mut n) = (Vec::new(), Vec::new());
        for i in 0..50 {
            let d = 10.6 + 1.2 * i as f64;
            for k in 0..400 {
                dist.push(d);
                n.push(10.0 + 0.5 * d + k as f64 * 0.1);
            }
        }
        let fit = estimate(&dist, &n, 5.0, 0.7).unwrap();
        let width = (n.iter().copied().fold(0.0, f64::max) - 5.0) / 2555.0;
        assert!(
            (fit.noise.0 - 0.5).abs() < 1e-3 && (fit.noise.1 - 10.0).abs() < 2.0 * width,
            "{:?}",
            fit.noise
        );
        assert!((fit.noise(20.0) - 0.7 * (fit.noise.0 * 20.0 + fit.noise.1)).abs() < 1e-12);
        // Every return under the histogram's bottom: all rows empty, each row's first bin (edge
        // 5) wins and the `> 5` rule drops it, so the noise line reuses the power fit.
        let dim: Vec<f64> = dist.iter().map(|d| 4.9 - d * 0.05).collect();
        let (mut d2, mut n2) = (dist.clone(), dim);
        d2.push(5.0);
        n2.push(100.0);
        let fit = estimate(&d2, &n2, 5.0, 0.7).unwrap();
        assert_eq!(fit.noise, fit.power);
    }

    #[test]
    fn a_filled_histogram_row_gives_its_sparsest_bin() {
        // Every intensity bin of every row gets 3 points except one bin per row with 1 point,
        // at the edge 20 + 0.25 d: the noise line is that edge's line.
        let (lower, upper) = (5.0, 5.0 + 2555.0 * 0.04);
        let width = (upper - lower) / 2555.0;
        let (mut dist, mut n) = (Vec::new(), Vec::new());
        for i in 0..50 {
            let d = 10.6 + 1.2 * i as f64;
            let sparse = ((20.0 + 0.25 * d - lower) / width) as usize;
            for j in 0..2555 {
                let reps = if j == sparse { 1 } else { 3 };
                for _ in 0..reps {
                    dist.push(d);
                    n.push(lower + (j as f64 + 0.5) * width);
                }
            }
        }
        dist.push(40.0);
        n.push(upper);
        let fit = estimate(&dist, &n, lower, 1.0).unwrap();
        assert!((fit.noise.0 - 0.25).abs() < 0.01 && (fit.noise.1 - 20.0).abs() < 0.3, "{:?}", fit.noise);
    }
}
