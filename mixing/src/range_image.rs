//! The one-point-per-pixel range image: the nearest point owns each pixel.

use crate::projection::{Cell, FrustumGrid};
use crate::scan::Scan;

/// Which point owns each pixel of an H×W range image, and its range.
///
/// The authors sort by descending range and let the last write win, so the nearest point owns
/// a pixel; here ties in range go to the lower point index, which makes the image independent
/// of sort stability.
#[derive(Debug, Clone, PartialEq)]
pub struct RangeImage {
    pub grid: FrustumGrid,
    /// Owning point index per pixel (row-major), `None` for an empty pixel.
    pub owner: Vec<Option<u32>>,
    /// Range of the owning point, `f32::INFINITY` for an empty pixel.
    pub range: Vec<f32>,
}

impl RangeImage {
    /// Builds the image from a scan and its projected cells (from [`FrustumGrid::project_scan`]).
    pub fn build(grid: &FrustumGrid, scan: &Scan, cells: &[Cell]) -> Self {
        assert_eq!(scan.len(), cells.len(), "one cell per point");
        let mut owner = vec![None; grid.cells()];
        let mut range = vec![f32::INFINITY; grid.cells()];
        for (i, &c) in cells.iter().enumerate() {
            let k = grid.index(c);
            let r = scan.range(i);
            // Strictly nearer wins; equal range keeps the earlier (lower) index.
            if owner[k].is_none() || r < range[k] {
                owner[k] = Some(i as u32);
                range[k] = r;
            }
        }
        Self { grid: *grid, owner, range }
    }

    /// Number of pixels that hold a point.
    pub fn occupied(&self) -> usize {
        self.owner.iter().filter(|o| o.is_some()).count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::SensorProfile;

    #[test]
    fn nearest_point_owns_the_pixel() {
        let grid = FrustumGrid::new(&SensorProfile::kitti64(), 64, 512).unwrap();
        let scan = Scan::from_xyzi(vec![
            [20.0, 0.0, 0.0, 0.0],
            [10.0, 0.0, 0.0, 0.0],
            [10.0, 0.0, 0.0, 0.0],
            [30.0, 0.0, 0.0, 0.0],
        ]);
        let cells = grid.project_scan(&scan);
        let img = RangeImage::build(&grid, &scan, &cells);
        let k = grid.index(cells[0]);
        assert_eq!(img.owner[k], Some(1));
        assert_eq!(img.range[k], 10.0);
        assert_eq!(img.occupied(), 1);
    }
}
