//! InstanceCopy (FRNet's pipeline): append every point of B whose class is in a list.
//!
//! TODO(helper): implement.

use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::error::Result;
use crate::op::Mixer;
use crate::scan::Scan;

/// The authors' SemanticKITTI list (training ids): bicycle, motorcycle, truck, other-vehicle,
/// person, bicyclist, motorcyclist, other-ground, trunk, pole, traffic-sign.
pub const KITTI_CLASSES: [u32; 11] = [1, 2, 3, 4, 5, 6, 7, 11, 15, 17, 18];
/// The authors' nuScenes list (training ids 0..=9, barrier … truck).
pub const NUSCENES_CLASSES: [u32; 10] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9];

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct InstanceCopy {
    /// Training ids whose points are copied.
    pub classes: Vec<u32>,
}

impl Default for InstanceCopy {
    fn default() -> Self {
        Self { classes: KITTI_CLASSES.to_vec() }
    }
}

/// The class list (InstanceCopy draws nothing; the pipeline draws which scan is B).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InstanceCopyPlan {
    pub classes: Vec<u32>,
}

impl Mixer for InstanceCopy {
    type Plan = InstanceCopyPlan;
    fn sample<R: Rng + ?Sized>(&self, _rng: &mut R, _a: &Scan, _b: &Scan) -> Result<InstanceCopyPlan> {
        todo!()
    }
    fn apply(&self, _plan: &InstanceCopyPlan, _a: &Scan, _b: &Scan) -> Result<Scan> {
        todo!()
    }
}
