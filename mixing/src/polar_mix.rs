//! PolarMix (Xiao et al., NeurIPS 2022): scene-level azimuth swap and instance rotate-paste.
//!
//! TODO(helper): implement.

use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::error::Result;
use crate::op::Mixer;
use crate::scan::Scan;

/// PolarMix sampling ranges (defaults: mmdet3d's SemanticKITTI config).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PolarMix {
    /// Probability of the scene-level sector swap (0.5).
    pub swap_p: f64,
    /// Probability of the instance-level rotate-paste (1.0).
    pub paste_p: f64,
    /// Training ids whose points are rotate-pasted (KITTI: 0..=7, car … motorcyclist).
    pub classes: Vec<u32>,
}

impl Default for PolarMix {
    fn default() -> Self {
        Self { swap_p: 0.5, paste_p: 1.0, classes: (0..=7).collect() }
    }
}

/// An azimuth sector in yaw = −atan2(y, x) radians (the frustum columns' angle):
/// the points with `start < yaw < end`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sector {
    pub start: f32,
    pub end: f32,
}

/// B's points of `classes`, rotated counter-clockwise about z by each of `angles` (radians)
/// and appended to A; the authors' list starts with 0 (the unrotated copy).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Paste {
    pub classes: Vec<u32>,
    pub angles: Vec<f64>,
}

/// One PolarMix: an optional sector swap, then an optional rotate-paste.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolarMixPlan {
    pub swap: Option<Sector>,
    pub paste: Option<Paste>,
}

impl Mixer for PolarMix {
    type Plan = PolarMixPlan;
    fn sample<R: Rng + ?Sized>(&self, _rng: &mut R, _a: &Scan, _b: &Scan) -> Result<PolarMixPlan> {
        todo!()
    }
    fn apply(&self, _plan: &PolarMixPlan, _a: &Scan, _b: &Scan) -> Result<Scan> {
        todo!()
    }
}
