//! Classifying points by pitch or yaw region without `asin` / `atan2`.
//!
//! FrustumMix, LaserMix and PolarMix each split a scan by angle regions; projecting every
//! point with [`FrustumGrid::row`](crate::FrustumGrid::row) / `col` costs an `asin` or
//! `atan2` a point. [`Split`] classifies by a cheap monotone key (sin pitch, a pseudo-yaw) and a
//! bucket table, falling back to the exact classifier near thresholds, so its result is exactly
//! the projection's.

use crate::scan::Scan;

/// Classifies points by one angle (pitch or yaw) without computing the angle: a cheap key that
/// grows with it (sin pitch = z/d, or a pseudo-yaw from one division) is looked up in a table
/// of key buckets; buckets near a threshold where the exact classifier changes, and keys near
/// one, go to the exact classifier. So the result equals the exact classifier's for every
/// point, at a fraction of the cost of its `asin` / `atan2` (~15 ns a point).
///
/// Thresholds are found by bisecting the exact classifier on synthetic unit points, so they
/// follow whatever rounding the projection does. The guard band is 1e-5 rad in angle (and at
/// least 1e-6 in key), far above the few-ulp noise of `f32` trigonometry.
pub(crate) struct Split {
    /// Keys of the angle range's ends and of the cuts, non-decreasing.
    keys: Vec<f32>,
    margins: Vec<f32>,
    /// Class of each interval between keys (`keys.len() + 1` entries).
    classes: Vec<bool>,
    /// Set when the synthetic keys were unusable: every point goes to the exact classifier.
    exact_only: bool,
    /// Per key bucket: 0 / 1 the class of every key in it, 2 undecided.
    table: Vec<u8>,
    /// Bucket of key k: `(k − origin) · scale`.
    origin: f32,
    scale: f32,
}

/// Guard band in angle around every threshold.
const GUARD_RAD: f64 = 1e-5;
/// More cuts than this (a plan with hundreds of regions) and the exact classifier is cheaper.
const MAX_CUTS: usize = 256;
/// Key buckets (4 KiB of table, in L1).
const BUCKETS: usize = 4096;

impl Split {
    /// `cuts`: increasing angles strictly inside `(lo, hi)` where `exact(point(angle))`
    /// changes, `None` if one could not be found (then every point goes to `exact`); `point`
    /// makes a synthetic point at an angle, `key` the key of a point.
    pub(crate) fn new(
        lo: f64,
        hi: f64,
        cuts: Option<&[f64]>,
        point: impl Fn(f64) -> [f32; 3],
        key: impl Fn([f32; 3]) -> f32,
        exact: impl Fn([f32; 3]) -> bool,
    ) -> Self {
        let cuts = match cuts {
            Some(c) if c.len() <= MAX_CUTS => c,
            _ => {
                let (keys, margins, classes, table) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
                return Split { keys, margins, classes, exact_only: true, table, origin: 0.0, scale: 0.0 };
            }
        };
        let at = |a: f64| key(point(a));
        let angles: Vec<f64> =
            std::iter::once(lo).chain(cuts.iter().copied()).chain(std::iter::once(hi)).collect();
        let keys: Vec<f32> = angles.iter().map(|&a| at(a)).collect();
        let margins: Vec<f32> = angles
            .iter()
            .zip(&keys)
            .map(|(&a, &k)| {
                let below = if a > lo { (k - at((a - GUARD_RAD).max(lo))).abs() } else { 0.0 };
                let above = if a < hi { (at((a + GUARD_RAD).min(hi)) - k).abs() } else { 0.0 };
                below.max(above).max(1e-6 * k.abs().max(1.0))
            })
            .collect();
        let mut classes = Vec::with_capacity(keys.len() + 1);
        classes.push(exact(point(lo)));
        classes.extend(angles.windows(2).map(|w| exact(point(0.5 * (w[0] + w[1])))));
        classes.push(exact(point(hi)));
        let usable = keys.iter().chain(&margins).all(|v| v.is_finite())
            && keys.windows(2).all(|w| w[0] <= w[1])
            && keys[0] < keys[keys.len() - 1];
        let mut split = Split {
            keys,
            margins,
            classes,
            exact_only: !usable,
            table: vec![2; BUCKETS],
            origin: 0.0,
            scale: 0.0,
        };
        if usable {
            split.fill_table();
        }
        split
    }

    /// Decides every bucket that lies, with some slack for rounding, between two guard bands.
    fn fill_table(&mut self) {
        let (first, last) = (self.keys[0] as f64, self.keys[self.keys.len() - 1] as f64);
        let width = (last - first) / BUCKETS as f64;
        self.origin = first as f32;
        self.scale = (1.0 / width) as f32;
        // Buckets touched by a guard band, widened by 1 % of a bucket for the rounding of
        // `bucket`, stay undecided.
        let index = |k: f64| ((k - first) / width).floor().clamp(0.0, (BUCKETS - 1) as f64) as usize;
        let mut guarded = vec![false; BUCKETS];
        for (&k, &m) in self.keys.iter().zip(&self.margins) {
            let (k, m) = (k as f64, m as f64 + 0.01 * width);
            guarded[index(k - m)..=index(k + m)].fill(true);
        }
        let mut below = 0;
        for (b, code) in self.table.iter_mut().enumerate() {
            let mid = (first + (b as f64 + 0.5) * width) as f32;
            while below < self.keys.len() && self.keys[below] < mid {
                below += 1;
            }
            *code = if guarded[b] { 2 } else { self.classes[below] as u8 };
        }
    }

    /// The class of a key, or `None` where the exact classifier must decide.
    #[inline]
    pub(crate) fn classify(&self, k: f32) -> Option<bool> {
        if self.exact_only || !k.is_finite() {
            return None;
        }
        let code = self.table[self.bucket(k)];
        if code < 2 {
            return Some(code == 1);
        }
        let below = self.keys.partition_point(|&c| c < k);
        let near = |i: usize| (k - self.keys[i]).abs() <= self.margins[i];
        if (below > 0 && near(below - 1)) || (below < self.keys.len() && near(below)) {
            return None;
        }
        Some(self.classes[below])
    }

    /// The table bucket of a key; NaN and keys outside the range land in the end buckets,
    /// which hold the range's guards and so are never decided.
    #[inline]
    fn bucket(&self, k: f32) -> usize {
        (((k - self.origin) * self.scale) as i32).clamp(0, BUCKETS as i32 - 1) as usize
    }

    /// Classes of every point of a scan: the fast key where it decides, `exact` elsewhere.
    ///
    /// Passes that vectorise (keys, then table codes) and a last one for the few points
    /// the table leaves undecided.
    pub(crate) fn classify_scan(
        &self,
        scan: &Scan,
        key: impl Fn([f32; 3]) -> f32,
        exact: impl Fn([f32; 3]) -> bool,
    ) -> Vec<bool> {
        if self.exact_only {
            return scan.xyzi.iter().map(|p| exact([p[0], p[1], p[2]])).collect();
        }
        let keys: Vec<f32> = scan.xyzi.iter().map(|p| key([p[0], p[1], p[2]])).collect();
        let codes: Vec<u8> = keys.iter().map(|&k| self.table[self.bucket(k)]).collect();
        codes
            .iter()
            .zip(&keys)
            .zip(&scan.xyzi)
            .map(|((&c, &k), p)| match c {
                0 => false,
                1 => true,
                _ => self.classify(k).unwrap_or_else(|| exact([p[0], p[1], p[2]])),
            })
            .collect()
    }
}

/// The angle in `[lo, hi]` where `pred` turns true, if `pred(lo)` is false and `pred(hi)` true.
pub(crate) fn bisect(lo: f64, hi: f64, pred: impl Fn(f64) -> bool) -> Option<f64> {
    if pred(lo) || !pred(hi) {
        return None;
    }
    let (mut a, mut b) = (lo, hi);
    loop {
        let m = 0.5 * (a + b);
        if m <= a || m >= b {
            return Some(m);
        }
        if pred(m) {
            b = m;
        } else {
            a = m;
        }
    }
}

/// A unit point at pitch `a` (radians) in the x-z plane.
pub(crate) fn at_pitch(a: f64) -> [f32; 3] {
    [a.cos() as f32, 0.0, a.sin() as f32]
}

/// A unit point at yaw `a` = −atan2(y, x) (radians) in the x-y plane.
pub(crate) fn at_yaw(a: f64) -> [f32; 3] {
    [a.cos() as f32, -(a.sin() as f32), 0.0]
}

/// A pseudo-angle of yaw = −atan2(y, x): increasing with yaw on (−π, π), in [−2, 2], from
/// one division and no branch (the "diamond angle" of (x, −y)). NaN at the origin.
#[inline]
pub(crate) fn pseudo_yaw([x, y, _]: [f32; 3]) -> f32 {
    let (px, py) = (x, -y);
    (1.0 - px / (px.abs() + py.abs())).copysign(py)
}

/// sin(pitch) = z/d, the key of [`FrustumGrid::row`](crate::FrustumGrid::row); NaN at the origin, and may exceed ±1
/// by rounding (those keys fall in the range's guard band).
#[inline]
pub(crate) fn sin_pitch([x, y, z]: [f32; 3]) -> f32 {
    z / (x * x + y * y + z * z).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pseudo_yaw_is_monotone_in_yaw() {
        let mut last = f32::NEG_INFINITY;
        for k in 1..20_000 {
            let yaw = -std::f64::consts::PI + k as f64 * (2.0 * std::f64::consts::PI / 20_000.0);
            let q = pseudo_yaw(at_yaw(yaw));
            assert!(q >= last && (-2.0..=2.0).contains(&q), "yaw {yaw}: {q} after {last}");
            last = q;
        }
        assert!(pseudo_yaw([0.0, 0.0, 1.0]).is_nan());
    }
}
