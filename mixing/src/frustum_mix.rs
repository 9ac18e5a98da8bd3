//! FrustumMix (FRNet paper §3.4, Fig. 5): swap frustum regions between two scans.
//!
//! TODO(helper): implement. Contract in the module docs of the helper's brief.

use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::error::Result;
use crate::op::{GridSpec, Mixer};
use crate::scan::Scan;

/// Mix along rows (inclination bands) or columns (azimuth sectors) of the frustum grid.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Direction {
    Vertical,
    Horizontal,
}

/// FrustumMix sampling ranges (defaults: the authors' SemanticKITTI config).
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
    /// Column offset of the sector cuts (horizontal only; 0 for vertical).
    pub offset: usize,
}

impl Mixer for FrustumMix {
    type Plan = FrustumMixPlan;
    fn sample<R: Rng + ?Sized>(&self, _rng: &mut R, _a: &Scan, _b: &Scan) -> Result<FrustumMixPlan> {
        todo!()
    }
    fn apply(&self, _plan: &FrustumMixPlan, _a: &Scan, _b: &Scan) -> Result<Scan> {
        todo!()
    }
}
