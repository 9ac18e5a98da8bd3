//! Frustum projection, FRNet paper eq. (1): row `v` from pitch, column `u` from yaw.
//!
//! `u = floor(½·(1 − atan2(y, x)/π)·W)` and `v = floor((1 − (asin(z/d) + |φ_down|)/φ)·H)`, both
//! clamped into the grid, so points outside the vertical FOV land in the first or last row and
//! every point keeps a cell (the authors' preprocessor does the same). Column 0 looks backwards
//! (−x), W/2 forwards (+x), W/4 to the left (+y); row 0 is the top of the FOV.
//!
//! Arithmetic is in `f32` in the authors' operation order, so cells match their PyTorch code.
//! The authors do not guard d = 0 (`asin(0/0)` is NaN); here a point at the origin gets pitch 0.
//! φ is taken as φ_up − φ_down with offset −φ_down: for the paper's sensors (φ_up ≥ 0 ≥ φ_down)
//! that is eq. (1)'s |φ_up| + |φ_down| and |φ_down| exactly, and it stays right for a FOV that
//! lies wholly above or below the horizon, where the absolute values would not.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::scan::Scan;
use crate::sensor::SensorProfile;

/// Largest grid side; far beyond any LiDAR's beams or azimuth steps.
const MAX_SIDE: usize = 1 << 16;
/// Largest grid (64 M cells, 256 MiB per u32 image): a typo such as `64x5120000` is an error,
/// not an out-of-memory abort.
const MAX_CELLS: usize = 1 << 26;

/// A frustum cell / range-image pixel: `row` counts from the top of the FOV.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct Cell {
    pub row: u32,
    pub col: u32,
}

/// The H×W frustum grid of a sensor's field of view.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FrustumGrid {
    pub height: usize,
    pub width: usize,
    /// −φ_down in radians (|φ_down| for a FOV that reaches below the horizon).
    fov_down_abs: f32,
    /// φ = φ_up − φ_down in radians (|φ_up| + |φ_down| for the paper's sensors).
    fov: f32,
}

/// Occupancy statistics of a scan on a frustum grid (what `experiments inspect` prints).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FrustumStats {
    pub points: usize,
    pub cells_total: usize,
    pub cells_occupied: usize,
    /// Fraction of the H·W cells that hold no point.
    pub empty_fraction: f64,
    /// Mean number of points per *occupied* cell.
    pub mean_points_per_cell: f64,
    pub max_points_per_cell: usize,
    /// Fraction of points a one-point-per-pixel range image drops: (points − occupied) / points.
    pub points_lost_range_image: f64,
}

impl FrustumGrid {
    /// A grid of `height` rows and `width` columns over `sensor`'s vertical field of view.
    pub fn new(sensor: &SensorProfile, height: usize, width: usize) -> Result<Self> {
        sensor.validate()?;
        if height == 0 || width == 0 || height > MAX_SIDE || width > MAX_SIDE || height * width > MAX_CELLS {
            return Err(Error::Invalid {
                key: "grid",
                value: format!("{height}x{width}"),
                reason: "grid sides must be 1..=65536 and the grid at most 2^26 cells",
            });
        }
        Ok(Self { height, width, fov_down_abs: (-sensor.fov_down_deg).to_radians(), fov: sensor.fov_rad() })
    }

    /// Number of cells, H·W.
    pub fn cells(&self) -> usize {
        self.height * self.width
    }

    /// Row-major index of a cell, `row·W + col`.
    pub fn index(&self, cell: Cell) -> usize {
        cell.row as usize * self.width + cell.col as usize
    }

    /// The cell of one point (eq. (1), floor and clamp).
    pub fn project(&self, x: f32, y: f32, z: f32) -> Cell {
        Cell { row: self.row(x, y, z), col: self.col(x, y, z) }
    }

    /// Only the row of [`project`](Self::project), bit for bit: the pitch half of eq. (1), for
    /// callers (vertical FrustumMix) that need no `atan2`.
    pub fn row(&self, x: f32, y: f32, z: f32) -> u32 {
        let d = (x * x + y * y + z * z).sqrt();
        let pitch = if d > 0.0 { (z / d).clamp(-1.0, 1.0).asin() } else { 0.0 };
        let v = (1.0 - (pitch + self.fov_down_abs) / self.fov) * self.height as f32;
        clamp_floor(v, self.height)
    }

    /// Only the column of [`project`](Self::project), bit for bit: the yaw half of eq. (1), for
    /// callers (horizontal FrustumMix) that need no `asin`. `z` is unused; it keeps the
    /// signature parallel to `project`.
    pub fn col(&self, x: f32, y: f32, _z: f32) -> u32 {
        let yaw = -y.atan2(x);
        let u = 0.5 * (yaw / std::f32::consts::PI + 1.0) * self.width as f32;
        clamp_floor(u, self.width)
    }

    /// The cell of every point of a scan, in point order.
    pub fn project_scan(&self, scan: &Scan) -> Vec<Cell> {
        scan.xyzi.iter().map(|p| self.project(p[0], p[1], p[2])).collect()
    }

    /// Points per cell, row-major H·W.
    pub fn counts(&self, cells: &[Cell]) -> Vec<u32> {
        let mut counts = vec![0u32; self.cells()];
        for &c in cells {
            counts[self.index(c)] += 1;
        }
        counts
    }

    /// Occupancy statistics of projected points.
    pub fn stats(&self, cells: &[Cell]) -> FrustumStats {
        let counts = self.counts(cells);
        let occupied = counts.iter().filter(|&&c| c > 0).count();
        let points = cells.len();
        let ratio = |a: usize, b: usize| if b == 0 { 0.0 } else { a as f64 / b as f64 };
        FrustumStats {
            points,
            cells_total: self.cells(),
            cells_occupied: occupied,
            empty_fraction: ratio(self.cells() - occupied, self.cells()),
            mean_points_per_cell: ratio(points, occupied),
            max_points_per_cell: counts.iter().copied().max().unwrap_or(0) as usize,
            points_lost_range_image: ratio(points - occupied, points),
        }
    }
}

/// `floor(x)` clamped to `[0, n − 1]`; NaN goes to 0.
///
/// Truncation equals floor for x ≥ 0, and negative x and NaN go to 0 anyway, so no call to
/// `floorf` is needed (it is not inlined on baseline x86-64 and cost ~10 % of RangeInterp).
fn clamp_floor(x: f32, n: usize) -> u32 {
    if x >= (n - 1) as f32 {
        (n - 1) as u32
    } else if x >= 0.0 {
        x as u32
    } else {
        0 // negative or NaN
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn kitti(h: usize, w: usize) -> FrustumGrid {
        FrustumGrid::new(&SensorProfile::kitti64(), h, w).unwrap()
    }

    #[test]
    fn orientation_matches_the_authors() {
        let g = kitti(64, 512);
        // Forward (+x) is the centre column, left (+y) a quarter, right (−y) three quarters.
        assert_eq!(g.project(10.0, 0.0, 0.0).col, 256);
        assert_eq!(g.project(0.0, 10.0, 0.0).col, 128);
        assert_eq!(g.project(0.0, -10.0, 0.0).col, 384);
        // Straight back is yaw = ±π: column 0 or clamped W−1.
        let back = g.project(-10.0, 1e-3, 0.0).col;
        assert!(back == 0 || back == 511);
    }

    #[test]
    fn rows_follow_pitch_and_clamp() {
        let g = kitti(64, 512);
        // The horizon is 3° below the top of a 28° FOV: row floor(3/28·64) = 6.
        assert_eq!(g.project(10.0, 0.0, 0.0).row, 6);
        // Above the FOV clamps to row 0, below it to the last row.
        assert_eq!(g.project(1.0, 0.0, 5.0).row, 0);
        assert_eq!(g.project(1.0, 0.0, -5.0).row, 63);
        // −24.9° lies in the last row.
        let z = -(24.9f32.to_radians().tan());
        assert_eq!(g.project(1.0, 0.0, z).row, 63);
    }

    #[test]
    fn zero_range_and_nan_do_not_panic() {
        let g = kitti(64, 512);
        let c = g.project(0.0, 0.0, 0.0);
        assert_eq!(c, Cell { row: 6, col: 256 });
        let c = g.project(f32::NAN, 0.0, 0.0);
        assert!(c.row < 64 && c.col < 512);
    }

    #[test]
    fn stats_by_hand() {
        let g = kitti(2, 4);
        let cells = [
            Cell { row: 0, col: 0 },
            Cell { row: 0, col: 0 },
            Cell { row: 0, col: 0 },
            Cell { row: 1, col: 3 },
        ];
        let s = g.stats(&cells);
        assert_eq!(s.cells_occupied, 2);
        assert_eq!(s.max_points_per_cell, 3);
        assert_eq!(s.empty_fraction, 6.0 / 8.0);
        assert_eq!(s.mean_points_per_cell, 2.0);
        assert_eq!(s.points_lost_range_image, 0.5);
        let empty = g.stats(&[]);
        assert_eq!((empty.cells_occupied, empty.points_lost_range_image), (0, 0.0));
    }

    #[test]
    fn bad_grid_is_an_error() {
        assert!(FrustumGrid::new(&SensorProfile::kitti64(), 0, 512).is_err());
        assert!(FrustumGrid::new(&SensorProfile::kitti64(), 64, 5_120_000).is_err());
        assert!(FrustumGrid::new(&SensorProfile::kitti64(), 8192, 8193).is_err());
        assert!(FrustumGrid::new(&SensorProfile::kitti64(), 64, 65536).is_ok());
        let flat = SensorProfile { fov_up_deg: 0.0, fov_down_deg: 0.0, beams: 1 };
        assert!(FrustumGrid::new(&flat, 64, 512).is_err());
        let upside_down = SensorProfile { fov_up_deg: -25.0, fov_down_deg: 3.0, beams: 64 };
        let e = FrustumGrid::new(&upside_down, 64, 512).unwrap_err().to_string();
        assert!(e.contains("fov_up must lie above fov_down"), "{e}");
    }

    #[test]
    fn a_fov_below_the_horizon_spans_the_rows() {
        // A sensor looking 5°..25° down: eq. (1) with |up| + |down| would give a 30° FOV.
        let down = SensorProfile { fov_up_deg: -5.0, fov_down_deg: -25.0, beams: 20 };
        let g = FrustumGrid::new(&down, 20, 512).unwrap();
        let at = |deg: f32| g.project(1.0, 0.0, -deg.to_radians().tan()).row;
        assert_eq!(at(5.5), 0);
        assert_eq!(at(15.5), 10);
        assert_eq!(at(24.5), 19);
    }
}
