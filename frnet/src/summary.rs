//! What a scan holds: point count, bounds, class histogram and frustum occupancy.
//!
//! The figures `experiments inspect` prints, computed once here so the CLI, the tests and the
//! README's real-vs-synthetic comparison all use the same definitions.

use std::collections::{BTreeMap, BTreeSet};

use mixing::{FrustumGrid, FrustumStats, Scan};
use serde::Serialize;

/// Summary of one scan on one frustum grid.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ScanSummary {
    pub points: usize,
    /// Per-channel minimum of x, y, z, intensity (`None` for an empty scan).
    pub bounds_min: Option<[f32; 4]>,
    pub bounds_max: Option<[f32; 4]>,
    /// Raw semantic id → number of points (empty without labels).
    pub class_histogram: BTreeMap<u32, usize>,
    /// Number of distinct nonzero instance ids.
    pub instances: usize,
    pub frustum: FrustumStats,
}

/// Summarises `scan` on `grid`.
pub fn summarize(scan: &Scan, grid: &FrustumGrid) -> ScanSummary {
    let mut lo = [f32::INFINITY; 4];
    let mut hi = [f32::NEG_INFINITY; 4];
    for p in &scan.xyzi {
        for k in 0..4 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let mut class_histogram = BTreeMap::new();
    for &s in scan.semantic.iter().flatten() {
        *class_histogram.entry(s).or_insert(0) += 1;
    }
    let instances = scan.instance.iter().flatten().filter(|&&i| i > 0).collect::<BTreeSet<_>>().len();
    let (bounds_min, bounds_max) = if scan.is_empty() { (None, None) } else { (Some(lo), Some(hi)) };
    ScanSummary {
        points: scan.len(),
        bounds_min,
        bounds_max,
        class_histogram,
        instances,
        frustum: grid.stats(&grid.project_scan(scan)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mixing::SensorProfile;

    #[test]
    fn summary_by_hand() {
        let scan = Scan::from_xyzi(vec![[1.0, -2.0, 0.0, 0.5], [3.0, 4.0, -1.0, 0.1], [1.0, -2.0, 0.0, 0.9]])
            .with_labels(vec![40, 10, 40], Some(vec![0, 5, 0]))
            .unwrap();
        let grid = FrustumGrid::new(&SensorProfile::kitti64(), 64, 512).unwrap();
        let s = summarize(&scan, &grid);
        assert_eq!(s.bounds_min, Some([1.0, -2.0, -1.0, 0.1]));
        assert_eq!(s.bounds_max, Some([3.0, 4.0, 0.0, 0.9]));
        assert_eq!(s.class_histogram, BTreeMap::from([(10, 1), (40, 2)]));
        assert_eq!(s.instances, 1);
        assert_eq!(s.frustum.cells_occupied, 2);
        assert_eq!(s.frustum.max_points_per_cell, 2);
    }
}
