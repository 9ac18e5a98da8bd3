//! The mean teacher (design §11): an EMA copy of the student that labels the unlabeled scans
//! and is the model that gets evaluated, and the semi-supervised training loop around it.

use candle_nn::VarMap;
use serde::Serialize;

use crate::{SemiError, SemiRunConfig};

/// teacher ← (1 − m)·teacher + m·student over parameters (BN running statistics are skipped).
pub fn ema_update(teacher: &VarMap, student: &VarMap, momentum: f64) -> candle_core::Result<()> {
    todo!("helper A: {} {} {momentum}", teacher.all_vars().len(), student.all_vars().len())
}

/// One line of the run's `events.jsonl`, also handed to the observer.
#[derive(Debug, Clone, Serialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum Event {
    Start { steps: u64, labeled: usize, unlabeled: usize, parameters: usize, mixer: &'static str },
    Step {
        step: u64,
        lr: f64,
        /// Total loss and its parts: supervised, mixed (unweighted), consistency (unweighted).
        loss: f64,
        sup: f64,
        mix: f64,
        consistency: f64,
        /// Share of unlabeled points whose pseudo-label passed the threshold.
        pseudo_kept: f64,
        grad_norm: f64,
        step_s: f64,
    },
    /// A validation of the evaluated model (the teacher; the student for `mixer = none`).
    Eval { step: u64, miou: f64, miou_sk_api: f64, overall_acc: f64, seconds: f64 },
    Summary { steps: u64, elapsed_s: f64 },
}

/// What a finished run hands back: the final evaluation of the evaluated model.
pub struct Outcome {
    pub steps: u64,
    pub report: frnet::eval::EvalReport,
    pub elapsed_s: f64,
}

/// A semi-supervised run in progress.
pub struct MeanTeacher {
    pub cfg: SemiRunConfig,
}

impl MeanTeacher {
    pub fn new(cfg: SemiRunConfig) -> Result<Self, SemiError> {
        todo!("helper A {cfg:?}")
    }

    /// Trains to the configured step count, validating every `loop.val_every` steps, and
    /// evaluates the final model on the validation split.
    pub fn run(&mut self, obs: &mut dyn FnMut(&Event)) -> Result<Outcome, SemiError> {
        todo!("helper A {}", obs as *const _ as *const u8 as usize)
    }

    /// The model that is evaluated (teacher, or the student for `mixer = none`), detached, and
    /// its configuration: for extra evaluations by the caller.
    pub fn eval_model(&self) -> (&frnet::model::Frnet, &frnet::model::ModelConfig) {
        todo!("helper A")
    }

    /// The validation split.
    pub fn val_set(&self) -> &frnet::train::ScanSet {
        todo!("helper A")
    }
}
