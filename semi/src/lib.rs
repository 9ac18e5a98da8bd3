//! Mean-teacher semi-supervised training (LaserMix protocol, FRNet paper Tab. 2), any mixer of
//! the `mixing` crate pluggable.
//!
//! The pieces, each in its own module: [`split`] (uniform label splits as list files),
//! [`mean_teacher`] (the EMA teacher and its step), [`pseudo_label`] (confidence thresholding),
//! [`mix`] (pairing labeled and pseudo-labeled scans through a mixer), [`schedule`] (ramp-up,
//! EMA warm-up, threshold schedule), [`burn_in`] (the cached supervised start every arm shares)
//! and [`run`] (a whole run).
//!
//! A run is a run file ([`SemiRunConfig`]: frnet's `TrainConfig` with `[semi]`) handed to
//! [`SemiRun::new`], which checks it, and [`SemiRun::run`], which trains in frnet's one loop:
//! the same events, `best`/`last` checkpoints and resume as a supervised run. `mixer = none`
//! is supervised training on the labeled split. The README maps every setting to design §11.

pub mod burn_in;
pub mod config;
pub mod mean_teacher;
pub mod mix;
pub mod pseudo_label;
pub mod run;
pub mod schedule;
pub mod split;

pub use config::{MixerKind, SemiConfig, SemiRunConfig};
pub use mean_teacher::{copy_weights, ema_update, MeanTeacherStep};
pub use pseudo_label::{pseudo_labels, PseudoStats};
pub use run::SemiRun;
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
    #[error(transparent)]
    Config(#[from] frnet::config_error::ConfigError),
    #[error("{path}: {what}")]
    File { path: std::path::PathBuf, what: String },
    #[error(transparent)]
    Train(#[from] frnet::train::TrainError),
}
