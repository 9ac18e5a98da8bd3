//! # mixing
//!
//! The framework-free augmentation toolkit of the FRNet workspace: FRNet's FrustumMix
//! ([`FrustumMix`]) and RangeInterpolation ([`RangeInterp`], the nine windows of the paper's
//! Tab. 7), the peers the paper compares with ([`LaserMix`], [`PolarMix`], [`InstanceCopy`]),
//! global transforms ([`global`]), Robo3D's corruptions ([`corrupt`]), and a [`Pipeline`] that
//! chains them from a serde / TOML config. It also owns the types every crate shares ([`Scan`], [`SensorProfile`]) and the
//! frustum / range projection of the paper's eq. (1) ([`FrustumGrid`], [`RangeImage`]).
//!
//! Every operation splits *sampling* (random choices drawn into a serde plan) from *applying*
//! (deterministic, reads only the plan): see [`Transform`] and [`Mixer`]. Labels, extra
//! channels and [`Scan::created`] flags travel with their points.
//!
//! It depends on nothing heavier than `rand` and `serde`, so any Rust trainer can import it.
//!
//! ```
//! use mixing::{FrustumGrid, Scan, SensorProfile};
//!
//! // Two points: one straight ahead on the horizon, one behind and below.
//! let scan = Scan::from_xyzi(vec![[10.0, 0.0, 0.0, 0.5], [-5.0, 0.0, -1.0, 0.2]]);
//! let grid = FrustumGrid::new(&SensorProfile::kitti64(), 64, 512).unwrap();
//! let cells = grid.project_scan(&scan);
//! assert_eq!(cells[0].col, 256); // +x is the image centre
//! let stats = grid.stats(&cells);
//! assert_eq!(stats.cells_occupied, 2);
//! ```

mod angle_split;
pub mod corrupt;
mod error;
pub mod frustum_mix;
pub mod global;
pub mod instance_copy;
pub mod laser_mix;
mod op;
pub mod pipeline;
pub mod polar_mix;
mod projection;
mod range_image;
pub mod range_interp;
mod scan;
mod sensor;
pub mod subsample;
#[cfg(test)]
mod test_util;

pub use corrupt::{BeamRule, Corrupt, CorruptPlan, Corruption, Level, Robo3dSet};
pub use error::{Error, Result};
pub use frustum_mix::{Direction, FrustumMix, FrustumMixPlan};
pub use global::{
    Flip, FlipPlan, Jitter, JitterPlan, Rotate, RotatePlan, Scale, ScalePlan, Translate, TranslatePlan,
};
pub use instance_copy::{InstanceCopy, InstanceCopyPlan};
pub use laser_mix::{LaserMix, LaserMixPlan};
pub use op::{GridSpec, Mixer, Plan, Transform};
pub use pipeline::{
    sample_rng, MixPlan, Op, OpKind, Pipeline, PipelineConfig, PipelineError, PipelinePlan, ScanSource, Step,
    StepPlan,
};
pub use polar_mix::{Paste, PolarMix, PolarMixPlan, Sector};
pub use projection::{Cell, FrustumGrid, FrustumStats};
pub use range_image::RangeImage;
pub use range_interp::{holdout, score_hidden, HoldoutScore, RangeInterp, Window, OFF_SURFACE_M};
pub use scan::Scan;
pub use sensor::SensorProfile;
pub use subsample::{Subsample, SubsamplePlan};

/// The README's example runs as a doc test, so it cannot go stale.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
struct ReadmeDoctests;
