//! The authors' pipelines (design doc §5 train order, §6 test), values written out so a
//! change of an operation's `Default` cannot change them.

use std::f64::consts::PI;

use super::{PipelineConfig, Step};
use crate::frustum_mix::FrustumMix;
use crate::global::{Flip, Rotate, Scale, Translate};
use crate::instance_copy::{InstanceCopy, KITTI_CLASSES, NUSCENES_CLASSES};
use crate::op::GridSpec;
use crate::range_interp::{RangeInterp, Window};

impl PipelineConfig {
    /// SemanticKITTI training: flip, rotate, scale, translate, FrustumMix 64×512, InstanceCopy,
    /// RangeInterpolation 64×2048 (ignore id 19).
    pub fn authors_train_kitti() -> Self {
        authors_train(GridSpec::kitti_frustum(), &KITTI_CLASSES, GridSpec::kitti_range(), 19)
    }

    /// nuScenes training: as KITTI with FrustumMix 32×480, nuScenes classes and
    /// RangeInterpolation 32×1920 (ignore id 16).
    pub fn authors_train_nuscenes() -> Self {
        authors_train(GridSpec::nuscenes_frustum(), &NUSCENES_CLASSES, GridSpec::nuscenes_range(), 16)
    }

    /// SemanticKITTI test: RangeInterpolation only.
    pub fn authors_test_kitti() -> Self {
        Self { steps: vec![Step::new(authors_interp(GridSpec::kitti_range(), 19))] }
    }

    /// nuScenes test: RangeInterpolation only.
    pub fn authors_test_nuscenes() -> Self {
        Self { steps: vec![Step::new(authors_interp(GridSpec::nuscenes_range(), 16))] }
    }

    /// The LaserMix mean-teacher's view of a scan (design doc §11, LM unsup pipeline): flip
    /// 0.5 / 0.5, rotate U[−π/4, π/4], scale U[0.95, 1.05], translate σ 0.1. Teacher and
    /// student see the same augmented scan; the mixing itself is the loop's job.
    pub fn lasermix_view() -> Self {
        Self {
            steps: vec![
                Step::new(Flip { p_x: 0.5, p_y: 0.5 }),
                Step::new(Rotate { range: [-PI / 4.0, PI / 4.0] }),
                Step::new(Scale { range: [0.95, 1.05] }),
                Step::new(Translate { std: [0.1; 3] }),
            ],
        }
    }
}

fn authors_train(frustum: GridSpec, classes: &[u32], range: GridSpec, ignore_label: u32) -> PipelineConfig {
    PipelineConfig {
        steps: vec![
            // RandomFlip3D: y and x each with p = 0.5.
            Step::new(Flip { p_x: 0.5, p_y: 0.5 }),
            // GlobalRotScaleTrans, in its order: rotate, scale, translate.
            Step::new(Rotate { range: [-PI, PI] }),
            Step::new(Scale { range: [0.95, 1.05] }),
            Step::new(Translate { std: [0.1; 3] }),
            Step::new(FrustumMix {
                grid: frustum,
                vertical_p: 0.5,
                vertical_areas: vec![3, 4, 5, 6],
                horizontal_areas: vec![2],
            }),
            Step::new(InstanceCopy { classes: classes.to_vec() }),
            Step::new(authors_interp(range, ignore_label)),
        ],
    }
}

/// The authors' interpolation: isolated horizontal holes between two valid pixels; their
/// label if the two agree (1 of 2 votes is below 0.6), else ignore; no wrap at the seam.
fn authors_interp(grid: GridSpec, ignore_label: u32) -> RangeInterp {
    RangeInterp {
        grid,
        window: Window::W1x3,
        min_valid: 2,
        threshold: 0.6,
        ignore_label,
        wrap_columns: false,
    }
}
