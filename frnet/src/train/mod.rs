//! Supervised training (design §7): the TOML run configuration, the objective, the data feed
//! through the mixing pipeline, and the loop with validation and checkpoints.

mod config;
mod data;
mod objective;
mod presets;
mod trainer;

#[cfg(test)]
mod tests;

pub use config::{AugmentConfig, DataConfig, EvalConfig, LoopConfig, LossConfig, ModelSpec, TrainConfig};
pub use data::{sample_index, test_interp, test_interp_for, train_pipeline, ScanSet};
pub use objective::{frnet_loss, LossParts};
pub use presets::{preset_pipeline, PIPELINE_PRESETS};
pub use trainer::{Event, Observer, TrainError, Trainer};
