//! `events.jsonl`: one JSON object per line for every run, supervised or mean-teacher, the same
//! schema (its version is in the `start` event), and the observer that sees each event as it is
//! written. A resumed run first cuts the file back to where its checkpoint was saved, so the
//! file reads as one uninterrupted run.

use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::Serialize;

use super::{LossParts, StepPlans, TrainError};
use crate::eval::EvalReport;
use crate::model::ModelConfig;

/// The version of the event schema, written in every `start` event (3: `plans` events).
pub const EVENTS_SCHEMA: u32 = 3;

/// The mean-teacher part of a step.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct SemiParts {
    /// The supervised objective on the labeled batch (`loss.total` is the whole step's loss).
    pub sup: f64,
    /// The objective on the mixed scans and the student–teacher MSE, both unweighted.
    pub mix: f64,
    pub consistency: f64,
    /// Share of unlabeled points whose pseudo-label passed the threshold.
    pub pseudo_kept: f64,
    /// Mean teacher confidence (best non-ignore class probability) over the unlabeled points.
    pub teacher_confidence: f64,
    /// The step's scheduled values: pseudo-label threshold, consistency weight, EMA momentum.
    pub threshold: f64,
    pub consistency_weight: f64,
    pub ema_momentum: f64,
    /// Per class, the share of the points the teacher assigns to it that passed the threshold
    /// (`null` where no point chose the class).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub pseudo_kept_class: Vec<Option<f64>>,
    /// Against the unlabeled scans' ground truth where it exists (a diagnostic: it reaches no
    /// loss): the kept pseudo-labels' precision, their recall, the teacher's argmax accuracy.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pseudo_precision: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pseudo_recall: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub teacher_accuracy: Option<f64>,
}

/// What a run trains, for the `start` event.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunInfo {
    /// `supervised` or `mean_teacher`.
    pub kind: &'static str,
    /// The mean teacher's mixer, `null` for supervised runs.
    pub mixer: Option<&'static str>,
    /// Scans the labeled batches are drawn from, and (mean teacher) the unlabeled ones.
    pub labeled: usize,
    pub unlabeled: usize,
    pub parameters: usize,
}

/// One validation of one model: both mIoU conventions, mAcc, overall accuracy and the
/// per-class IoU (class order of `start.classes`; `null` where a class is neither in the
/// ground truth nor predicted).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvalScores {
    pub miou_present: f64,
    pub miou_sk_api: f64,
    pub macc_present: f64,
    pub macc_sk_api: f64,
    pub overall_acc: f64,
    pub iou: Vec<Option<f64>>,
}

impl EvalScores {
    pub fn of(report: &EvalReport, names: &[&str]) -> Self {
        let r = report.report(names);
        Self {
            miou_present: r.miou_present,
            miou_sk_api: r.miou_sk_api,
            macc_present: r.macc_present,
            macc_sk_api: r.macc_sk_api,
            overall_acc: r.overall_acc,
            iou: r.classes.iter().map(|c| c.iou).collect(),
        }
    }
}

/// One line of `events.jsonl`.
#[derive(Debug, Clone, Serialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum Event {
    Start {
        schema: u32,
        steps: u64,
        start_step: u64,
        #[serde(flatten)]
        run: RunInfo,
        val_scans: usize,
        classes: Vec<String>,
        model: Box<ModelConfig>,
    },
    Step {
        step: u64,
        lr: f64,
        loss: LossParts,
        #[serde(skip_serializing_if = "Option::is_none")]
        semi: Option<SemiParts>,
        /// The global gradient norm before clipping, and after it when `loop.grad_clip` is set.
        grad_norm: f64,
        #[serde(skip_serializing_if = "Option::is_none")]
        grad_norm_clipped: Option<f64>,
        points: usize,
        points_per_s: f64,
        step_s: f64,
    },
    /// What optimiser step `step` (the `step` event's number) trained on: plans that
    /// `experiments augment --plan` replays (see [`super::plans`]). Written every step.
    Plans {
        step: u64,
        #[serde(flatten)]
        plans: StepPlans,
    },
    /// A validation of `model` (`student` or `teacher`).
    Eval {
        step: u64,
        model: &'static str,
        #[serde(flatten)]
        scores: EvalScores,
        scans: usize,
        seconds: f64,
    },
    /// `path` is relative to the run folder.
    Checkpoint {
        step: u64,
        kind: String,
        path: PathBuf,
    },
    Summary {
        steps: u64,
        best_miou: Option<f64>,
        elapsed_s: f64,
    },
}

/// Receives every event as it happens (the CLI draws its progress bar from them).
pub trait Observer {
    fn event(&mut self, event: &Event);
}

impl<F: FnMut(&Event)> Observer for F {
    fn event(&mut self, event: &Event) {
        self(event)
    }
}

/// The open `events.jsonl` of a run.
pub(super) struct EventLog {
    path: PathBuf,
    file: File,
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> TrainError + '_ {
    move |cause| TrainError::Io { path: path.to_path_buf(), cause }
}

impl EventLog {
    /// Opens `path` cut back to `keep` bytes (0: a fresh run).
    pub fn open(path: &Path, keep: u64) -> Result<Self, TrainError> {
        let file = OpenOptions::new().create(true).append(true).open(path).map_err(io(path))?;
        let len = file.metadata().map_err(io(path))?.len();
        if keep < len {
            file.set_len(keep).map_err(io(path))?;
        }
        Ok(Self { path: path.to_path_buf(), file })
    }

    pub fn write(&mut self, event: &Event) -> Result<(), TrainError> {
        let line = serde_json::to_string(event).expect("events serialise");
        writeln!(self.file, "{line}").and_then(|_| self.file.flush()).map_err(io(&self.path))
    }

    /// Bytes written so far (what a checkpoint records, to cut back to on resume).
    pub fn len(&self) -> Result<u64, TrainError> {
        Ok(self.file.metadata().map_err(io(&self.path))?.len())
    }
}
