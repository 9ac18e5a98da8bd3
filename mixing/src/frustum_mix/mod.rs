//! FrustumMix (FRNet paper §3.3 "Frustum-Range Operators", Fig. 5): swap frustum regions
//! between two scans.
//!
//! The frustum grid of eq. (1) is cut into `n` equal row bands (vertical) or column sectors
//! (horizontal); even regions keep scan A's points, odd regions take scan B's, labels
//! travelling with their points. Cuts, draws and the 180° sector swap follow the authors'
//! `FrustumMix` transform (design doc `frnet-architecture.md` §1 and §5 step 4).

use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::angle_split::{at_pitch, at_yaw, bisect, pseudo_yaw, sin_pitch, Split};
use crate::error::{Error, Result};
use crate::op::{check_probability, choose, GridSpec, Mixer};
use crate::projection::FrustumGrid;
use crate::scan::{gather, where_eq, Scan};

/// Mix along rows (inclination bands) or columns (azimuth sectors) of the frustum grid.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Direction {
    Vertical,
    Horizontal,
}

/// FrustumMix sampling ranges (defaults: the authors' SemanticKITTI config).
///
/// # Example
///
/// A vertical mix in two bands of the 64×512 grid: rows 0..32 (the top, with the horizon in
/// row 6) keep scan A's points, rows 32..64 take scan B's.
///
/// ```
/// use mixing::{Direction, FrustumMix, FrustumMixPlan, GridSpec, Mixer, Scan};
///
/// // Each scan: one point on the horizon, one about 22° below it.
/// let pts = |i: f32| vec![[10.0, 0.0, 0.0, i], [10.0, 0.0, -4.0, i]];
/// let a = Scan::from_xyzi(pts(0.1)).with_labels(vec![1, 2], None)?;
/// let b = Scan::from_xyzi(pts(0.9)).with_labels(vec![3, 4], None)?;
/// let grid = GridSpec::kitti_frustum();
/// let plan = FrustumMixPlan { grid, direction: Direction::Vertical, areas: 2, offset: 0 };
/// assert_eq!(plan.cuts()?, [0, 32, 64]);
/// assert_eq!(plan.region(grid.grid()?.row(10.0, 0.0, -4.0) as usize)?, 1);
/// let out = FrustumMix::default().apply(&plan, &a, &b)?;
/// // A's horizon point, then B's low point.
/// assert_eq!(out.semantic, Some(vec![1, 4]));
/// assert_eq!(out.xyzi, [a.xyzi[0], b.xyzi[1]]);
/// # Ok::<(), mixing::Error>(())
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FrustumMix {
    /// The frustum grid (authors: 64×512 over +3°/−25° for KITTI, 32×480 for nuScenes).
    pub grid: GridSpec,
    /// Probability of a vertical mix (authors: 0.5); horizontal otherwise.
    pub vertical_p: f64,
    /// Choices of the number of row bands (authors: {3, 4, 5, 6}).
    pub vertical_areas: Vec<usize>,
    /// Choices of the number of column sectors (authors: {2}, one 180° sector swap).
    pub horizontal_areas: Vec<usize>,
}

impl Default for FrustumMix {
    fn default() -> Self {
        Self {
            grid: GridSpec::kitti_frustum(),
            vertical_p: 0.5,
            vertical_areas: vec![3, 4, 5, 6],
            horizontal_areas: vec![2],
        }
    }
}

/// One FrustumMix: which grid, which direction, how many regions, and the column offset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrustumMixPlan {
    pub grid: GridSpec,
    pub direction: Direction,
    pub areas: usize,
    /// Column offset of the sector cuts (horizontal only; 0 for vertical): sector k covers
    /// columns `[offset + c_k, offset + c_{k+1})` mod W, c the linspace cuts.
    pub offset: usize,
}

/// numpy's `linspace(0, len, n + 1).astype(int)`: `c_k = trunc(k · (len / n))` for `k < n`
/// and `c_n = len` exactly.
///
/// numpy computes `step = len / n` once, multiplies `arange(n + 1)` by it and then overwrites
/// the last element with `stop`; this does the same in `f64`. Checked against numpy 2.4 for
/// every `len < 2100`, `n ≤ 40` (identical), and by the known-answer test below.
pub fn linspace_cuts(len: usize, n: usize) -> Vec<usize> {
    let step = len as f64 / n as f64;
    let mut cuts: Vec<usize> = (0..n).map(|k| (k as f64 * step) as usize).collect();
    cuts.push(len);
    cuts
}

impl FrustumMixPlan {
    /// The grid and the region cuts `c_0 = 0 < … < c_n = L` over rows (vertical, L = H) or over
    /// the offset-shifted columns (horizontal, L = W), after checking the plan.
    pub fn cuts(&self) -> Result<Vec<usize>> {
        self.checked().map(|(_, cuts)| cuts)
    }

    /// The region (0-based; even = scan A, odd = scan B) of a row (vertical plans) or a column
    /// (horizontal plans). Horizontal region k covers columns `[offset + c_k, offset + c_{k+1})`
    /// mod W, so the last region may wrap past column W − 1 to column 0.
    pub fn region(&self, index: usize) -> Result<usize> {
        let (_, cuts) = self.checked()?;
        let len = *cuts.last().expect("cuts are never empty");
        if index >= len {
            return Err(Error::Invalid {
                key: "frustum_mix.region",
                value: index.to_string(),
                reason: "row / column lies outside the grid",
            });
        }
        Ok(region_of(&cuts, self.shift(index, len)))
    }

    /// Position of a row / column relative to the first cut.
    fn shift(&self, index: usize, len: usize) -> usize {
        match self.direction {
            Direction::Vertical => index,
            Direction::Horizontal => (index + len - self.offset) % len,
        }
    }

    /// Checks the plan; returns its projection and cuts.
    fn checked(&self) -> Result<(FrustumGrid, Vec<usize>)> {
        let grid = self.grid.grid()?;
        let len = match self.direction {
            Direction::Vertical => grid.height,
            Direction::Horizontal => grid.width,
        };
        if self.areas == 0 || self.areas > len {
            return Err(Error::Invalid {
                key: "frustum_mix.areas",
                value: self.areas.to_string(),
                reason: "must lie in 1..=the grid side it cuts (H for vertical, W for horizontal)",
            });
        }
        let bad_offset = match self.direction {
            Direction::Vertical => self.offset != 0,
            Direction::Horizontal => self.offset >= len,
        };
        if bad_offset {
            return Err(Error::Invalid {
                key: "frustum_mix.offset",
                value: self.offset.to_string(),
                reason: "must be 0 for a vertical mix and below W for a horizontal one",
            });
        }
        Ok((grid, linspace_cuts(len, self.areas)))
    }

    /// Per row / column: whether it belongs to an odd region (takes scan B's points).
    fn takes_b_table(&self) -> Result<(FrustumGrid, Vec<bool>)> {
        let (grid, cuts) = self.checked()?;
        let len = *cuts.last().expect("cuts are never empty");
        let mut by_shift = vec![false; len];
        for (k, w) in cuts.windows(2).enumerate() {
            by_shift[w[0]..w[1]].fill(k % 2 == 1);
        }
        let table = (0..len).map(|i| by_shift[self.shift(i, len)]).collect();
        Ok((grid, table))
    }
}

/// The k with `cuts[k] <= r < cuts[k + 1]`.
fn region_of(cuts: &[usize], r: usize) -> usize {
    cuts.partition_point(|&c| c <= r) - 1
}

impl Mixer for FrustumMix {
    type Plan = FrustumMixPlan;

    /// Draws, in order: the direction (`random_bool(vertical_p)`), the number of regions, and
    /// for a horizontal mix the authors' `a = randint[0, W/2)`.
    ///
    /// The plan stores the sector cuts' offset `(a + W − ⌊W/2⌋) mod W`: with n = 2 the odd
    /// sector (scan B) is then exactly the authors' columns `[a, a + W/2)` and A keeps the rest.
    /// For even W that is `(a + W/2) mod W`; for odd W the sectors have ⌈W/2⌉ and ⌊W/2⌋ columns
    /// and B's starts at `a` (the authors' B sector has ⌊W/2⌋). Other n reuse the same offset.
    fn sample<R: Rng + ?Sized>(&self, rng: &mut R, a: &Scan, b: &Scan) -> Result<FrustumMixPlan> {
        Scan::check_pair(a, b)?;
        check_probability("frustum_mix.vertical_p", self.vertical_p)?;
        let plan = if rng.random_bool(self.vertical_p) {
            let areas = choose(rng, "frustum_mix.vertical_areas", &self.vertical_areas)?;
            FrustumMixPlan { grid: self.grid, direction: Direction::Vertical, areas, offset: 0 }
        } else {
            let areas = choose(rng, "frustum_mix.horizontal_areas", &self.horizontal_areas)?;
            let w = self.grid.width;
            let half = w / 2;
            let start = if half > 0 { rng.random_range(0..half) } else { 0 };
            let offset = if w > 0 { (start + w - half) % w } else { 0 };
            FrustumMixPlan { grid: self.grid, direction: Direction::Horizontal, areas, offset }
        };
        plan.checked()?;
        Ok(plan)
    }

    /// A's points in even regions, in order, then B's points in odd regions, in order.
    ///
    /// Deviation: the authors concatenate vertical bands in band order (A's band 0, B's band 1,
    /// A's band 2, …); here A's points all come first, in their original order. The points are
    /// the same. Per point this costs one `sqrt` and one division, not an `asin` / `atan2`
    /// (a key-table classifier), with the same result as projecting with [`FrustumGrid::row`] /
    /// `col`.
    fn apply(&self, plan: &FrustumMixPlan, a: &Scan, b: &Scan) -> Result<Scan> {
        Scan::check_pair(a, b)?;
        let (grid, from_b) = plan.takes_b_table()?;
        // Boundaries: rows / columns where the source changes (the wrap at yaw ±π aside).
        let changes = (1..from_b.len()).filter(|&i| from_b[i - 1] != from_b[i]);
        let (mask_a, mask_b) = match plan.direction {
            Direction::Vertical => {
                let exact = |[x, y, z]: [f32; 3]| from_b[grid.row(x, y, z) as usize];
                let (lo, hi) = (-std::f64::consts::FRAC_PI_2, std::f64::consts::FRAC_PI_2);
                let mut cuts: Option<Vec<f64>> = changes
                    .map(|r| {
                        bisect(lo, hi, |a| {
                            let [x, y, z] = at_pitch(a);
                            (grid.row(x, y, z) as usize) < r
                        })
                    })
                    .collect();
                if let Some(c) = &mut cuts {
                    c.sort_by(f64::total_cmp);
                }
                let split = Split::new(lo, hi, cuts.as_deref(), at_pitch, sin_pitch, exact);
                (split.classify_scan(a, sin_pitch, exact), split.classify_scan(b, sin_pitch, exact))
            }
            Direction::Horizontal => {
                let exact = |[x, y, z]: [f32; 3]| from_b[grid.col(x, y, z) as usize];
                let (lo, hi) = (-std::f64::consts::PI, std::f64::consts::PI);
                let cuts: Option<Vec<f64>> = changes
                    .map(|c| {
                        bisect(lo, hi, |a| {
                            let [x, y, z] = at_yaw(a);
                            grid.col(x, y, z) as usize >= c
                        })
                    })
                    .collect();
                let split = Split::new(lo, hi, cuts.as_deref(), at_yaw, pseudo_yaw, exact);
                (split.classify_scan(a, pseudo_yaw, exact), split.classify_scan(b, pseudo_yaw, exact))
            }
        };
        Ok(gather(a, &where_eq(&mask_a, false), b, &where_eq(&mask_b, true)))
    }
}

#[cfg(test)]
mod tests;
