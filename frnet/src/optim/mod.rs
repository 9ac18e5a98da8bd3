//! Optimisation as FRNet trains (design `frnet-architecture.md` §7): decoupled AdamW with
//! savable moments, the mmengine / PyTorch one-cycle learning-rate schedule and global
//! gradient-norm clipping.
//!
//! - [`AdamW`]: `torch.optim.AdamW` (amsgrad off), with [`AdamW::state_tensors`] /
//!   [`AdamW::load_state`] so a resumed run continues with its moments (candle_nn's AdamW keeps
//!   them private, `cpu-performance.md` §1).
//! - [`OneCycle`]: `OneCycleLR`, cosine annealing in both phases, no momentum cycling.
//! - [`clip_grad_norm`] / [`grad_norm`]: `torch.nn.utils.clip_grad_norm_` over a `GradStore`.
//!
//! Both config structs are serde values with `deny_unknown_fields`; their `Default` is the
//! authors' SemanticKITTI setting and `validate()` names the bad field.

pub mod adamw;
pub mod clip;
pub mod one_cycle;

pub use adamw::{AdamW, AdamWConfig};
pub use clip::{clip_grad_norm, grad_norm};
pub use one_cycle::{OneCycle, OneCycleConfig};

/// An optimiser or schedule config value is out of its valid range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("invalid {field} = {value}: {reason}")]
pub struct ConfigError {
    /// The field, prefixed with its config (`adamw.lr`, `one_cycle.pct_start`).
    pub field: &'static str,
    pub value: String,
    pub reason: &'static str,
}

/// `Ok` when `ok(value)` holds, else a [`ConfigError`] naming `field`.
pub(crate) fn check(
    field: &'static str,
    value: f64,
    ok: impl FnOnce(f64) -> bool,
    reason: &'static str,
) -> Result<(), ConfigError> {
    if value.is_finite() && ok(value) {
        Ok(())
    } else {
        Err(ConfigError { field, value: value.to_string(), reason })
    }
}
