//! LaserMix (Kong et al., CVPR 2023): swap inclination bands between two scans.
//!
//! TODO(helper): implement.

use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::error::Result;
use crate::op::Mixer;
use crate::scan::Scan;

/// LaserMix sampling ranges (defaults: KITTI pitch range, the MinkUNet config's {3, 4, 5, 6}).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LaserMix {
    pub fov_up_deg: f32,
    pub fov_down_deg: f32,
    /// Choices of the number of bands.
    pub areas: Vec<usize>,
}

impl Default for LaserMix {
    fn default() -> Self {
        Self { fov_up_deg: 3.0, fov_down_deg: -25.0, areas: vec![3, 4, 5, 6] }
    }
}

/// One LaserMix: the pitch range and the number of equal-angle bands.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LaserMixPlan {
    pub fov_up_deg: f32,
    pub fov_down_deg: f32,
    pub areas: usize,
}

impl Mixer for LaserMix {
    type Plan = LaserMixPlan;
    fn sample<R: Rng + ?Sized>(&self, _rng: &mut R, _a: &Scan, _b: &Scan) -> Result<LaserMixPlan> {
        todo!()
    }
    fn apply(&self, _plan: &LaserMixPlan, _a: &Scan, _b: &Scan) -> Result<Scan> {
        todo!()
    }
}
