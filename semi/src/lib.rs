//! Mean-teacher semi-supervised training (LaserMix protocol, FRNet paper Tab. 2), any mixer of
//! the `mixing` crate pluggable.
//!
//! The pieces, each in its own module: [`split`] (uniform label splits as list files),
//! [`mean_teacher`] (the EMA teacher and the training loop), [`pseudo_label`] (confidence
//! thresholding) and [`mix`] (pairing labeled and pseudo-labeled scans through a mixer).
//!
//! A run is a [`SemiRunConfig`] (the supervised run's `[train]` tables plus `[semi]`) handed to
//! [`MeanTeacher::new`], which checks it, and [`MeanTeacher::run`], which trains, evaluates the
//! teacher and writes `events.jsonl`, the split lists and `checkpoints/final`. `mixer = none`
//! is the supervised baseline on the labeled split. The README maps every setting to design §11.

pub mod config;
pub mod mean_teacher;
pub mod mix;
pub mod pseudo_label;
pub mod split;

pub use config::{MixerKind, SemiConfig, SemiRunConfig};
pub use mean_teacher::{copy_weights, ema_update, Event, MeanTeacher, Outcome};
pub use pseudo_label::pseudo_labels;
pub use split::LabelSplit;

pub use frnet;

/// The README's example compiles as a doc test, so it cannot go stale.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
struct ReadmeDoctests;
pub use mixing;

/// A semi-supervised run failure, one line naming what and where.
#[derive(Debug, thiserror::Error)]
pub enum SemiError {
    #[error("{0}")]
    Config(String),
    #[error("{path}: {what}")]
    File { path: std::path::PathBuf, what: String },
    #[error(transparent)]
    Train(#[from] frnet::train::TrainError),
    #[error("step {step}: {what}")]
    Step { step: u64, what: String },
}
