//! Supervised training (design §7): the TOML run configuration, the objective, the data feed
//! through the mixing pipeline, and the loop with validation and checkpoints.

mod config;
mod objective;

pub use config::{AugmentConfig, DataConfig, EvalConfig, LoopConfig, LossConfig, ModelSpec, TrainConfig};
pub use objective::{frnet_loss, LossParts};
