//! Training (design §7): the run file, the objective, the data feed through the mixing
//! pipeline, and the one loop ([`TrainLoop`]) that drives every kind of step ([`TrainStep`]):
//! supervised here ([`SupervisedStep`]), the mean teacher in the `semi` crate.

mod config;
mod corrupt_aug;
mod data;
mod dataset_spec;
mod events;
pub mod memory_check;
mod objective;
pub mod plans;
pub mod policy;
mod presets;
mod supervised;
mod train_loop;

#[cfg(test)]
mod tests;

pub use config::{
    toml_error, AugmentConfig, DataConfig, EvalConfig, LoopConfig, LossConfig, ModelSpec, NoSemi, TrainConfig,
};
pub use corrupt_aug::{insert_corrupt_steps, CorruptAug};
pub use data::{
    labeled_scans, sample_index, subsample, test_interp, test_interp_for, train_pipeline, ScanSet,
    Subsampled, LABELED_SUBSAMPLE, SOURCE_SUBSAMPLE,
};
pub use dataset_spec::{Budget, BudgetAt, DatasetSpec, SynthSource};
pub use events::{EvalScores, Event, Observer, RunInfo, SemiParts, EVENTS_SCHEMA};
pub use objective::{frnet_loss, frnet_loss_pseudo, LossParts};
pub use plans::{MixRecord, ScanFiles, ScanPlan, StepPlans};
pub use presets::{preset_pipeline, PIPELINE_PRESETS};
pub use supervised::{open_val, SupervisedStep, TrainError, Trainer};
pub use train_loop::{optimise, Optimised, RunOutcome, StepStats, TrainLoop, TrainStep};
