//! The mean teacher (design §11): an EMA copy of the student that labels the unlabeled scans
//! and is the model that gets evaluated, and the semi-supervised training loop around it.
//!
//! **Teacher BN.** LaserMix's hook averages parameters only (`skip_buffer = True`): "BN
//! statistics are not averaged; the teacher keeps its own". Our reading: the teacher's forwards
//! run in training mode (batch statistics) without gradients, so its running statistics track
//! the batches it sees, and evaluation runs the teacher in eval mode with those statistics. At
//! step 0 the teacher is a full copy of the student, statistics included.

mod ema;
mod run;
mod step;

#[cfg(test)]
mod tests;

use std::fs::File;
use std::path::PathBuf;

use candle_core::{DType, Device};
use candle_nn::{VarBuilder, VarMap};
use frnet::data::Split;
use frnet::model::{inference_model, init, Frnet, ModelConfig};
use frnet::optim::{AdamW, OneCycle};
use frnet::train::{train_pipeline, ScanSet, Trainer};
use mixing::{Pipeline, PipelineConfig};
use serde::Serialize;

pub use ema::{copy_weights, ema_update};

use crate::mix::Mixers;
use crate::split::{LabelSplit, LABELED_FILE};
use crate::{MixerKind, SemiError, SemiRunConfig};

/// One line of the run's `events.jsonl`, also handed to the observer.
#[derive(Debug, Clone, Serialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum Event {
    Start {
        steps: u64,
        labeled: usize,
        unlabeled: usize,
        parameters: usize,
        mixer: &'static str,
    },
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
        /// Mean teacher confidence (best non-ignore class probability) over the unlabeled
        /// points: how far the teacher is from the threshold.
        teacher_confidence: f64,
        grad_norm: f64,
        step_s: f64,
    },
    /// A validation of the evaluated model (the teacher; the student for `mixer = none`).
    Eval {
        step: u64,
        miou: f64,
        miou_sk_api: f64,
        overall_acc: f64,
        seconds: f64,
    },
    Summary {
        steps: u64,
        elapsed_s: f64,
    },
}

/// What a finished run hands back: the final evaluation of the evaluated model.
pub struct Outcome {
    pub steps: u64,
    pub report: frnet::eval::EvalReport,
    pub elapsed_s: f64,
}

/// Who trains: the supervised Trainer on the labeled split (`mixer = none`) or the mean teacher.
enum Engine {
    Supervised(Box<Trainer>),
    Semi(Box<step::SemiState>),
}

/// A semi-supervised run in progress.
pub struct MeanTeacher {
    pub cfg: SemiRunConfig,
    pub model_cfg: ModelConfig,
    pub split: LabelSplit,
    /// Where the split's list files live (`output/split` unless `semi.split_dir`).
    pub split_dir: PathBuf,
    /// Optimiser steps done.
    pub step: u64,
    /// Whether the split was read from `split_dir` (then it is not written again).
    split_read: bool,
    train: ScanSet,
    val: ScanSet,
    engine: Engine,
    /// The evaluated model over detached weights (storage shared with the training weights).
    eval_model: Frnet,
    schedule: OneCycle,
    device: Device,
    events: Option<File>,
}

fn config(key: &str) -> impl Fn(candle_core::Error) -> SemiError + '_ {
    move |e| SemiError::Config(format!("{key}: {e}"))
}

/// The unsup view of §11 (flip, rotate ±45°, scale, translate) with RangeInterpolation when
/// `augment.range_interp`: `train_pipeline`'s `global` preset.
fn unlabeled_view(cfg: &SemiRunConfig, model: &ModelConfig) -> Result<Pipeline, SemiError> {
    let aug = frnet::train::AugmentConfig { train: "global".into(), ..cfg.train.augment.clone() };
    let view = train_pipeline(&aug, cfg.train.data.dataset, model).map_err(SemiError::Config)?;
    debug_assert!(view.config().steps.iter().all(|s| !s.op.kind().is_mixer()));
    debug_assert_eq!(view.config().steps[..4], PipelineConfig::lasermix_view().steps[..]);
    Ok(view)
}

impl MeanTeacher {
    pub fn new(cfg: SemiRunConfig) -> Result<Self, SemiError> {
        cfg.semi.validate().map_err(SemiError::Config)?;
        cfg.train.validate().map_err(SemiError::Config)?;
        let model_cfg = cfg.train.model.build(cfg.train.data.dataset).map_err(SemiError::Config)?;
        let train = ScanSet::open(&cfg.train.data, Split::Train).map_err(frnet::train::TrainError::from)?;
        let val = ScanSet::open(&cfg.train.data, Split::Val).map_err(frnet::train::TrainError::from)?;
        if val.is_empty() || !val.labelled() {
            return Err(SemiError::Config("data: the validation split needs scans with labels".into()));
        }
        let split_dir = cfg.semi.split_dir.clone().unwrap_or_else(|| cfg.train.output.join("split"));
        let split_read = cfg.semi.split_dir.is_some() && split_dir.join(LABELED_FILE).is_file();
        let split = if split_read {
            LabelSplit::read(&split_dir, &train)?
        } else {
            LabelSplit::uniform(train.len(), cfg.semi.fraction, cfg.semi.split_seed)?
        };
        let labeled = split.labeled_set(&train);
        if labeled.is_empty() || !labeled.labelled() {
            return Err(SemiError::Config(format!(
                "semi: the labeled split needs scans with labels (under {})",
                cfg.train.data.root.display()
            )));
        }
        let mixer = cfg.semi.mixer;
        if mixer != MixerKind::None {
            if split.unlabeled.is_empty() {
                let key = if split_read { "semi.split_dir" } else { "semi.fraction" };
                let value =
                    if split_read { split_dir.display().to_string() } else { cfg.semi.fraction.to_string() };
                return Err(SemiError::Config(format!(
                    "{key}: {value} leaves no unlabeled scans for mixer {}",
                    mixer.name()
                )));
            }
            if model_cfg.predicts_pixels() {
                return Err(SemiError::Config(format!(
                    "model.preset: {} has no point head to pseudo-label with (semi.mixer = {})",
                    cfg.train.model.preset,
                    mixer.name()
                )));
            }
        }
        let device = Device::Cpu;
        let schedule = OneCycle::new(cfg.train.schedule, cfg.train.train.steps);
        let (engine, eval_model) = if mixer == MixerKind::None {
            let trainer = Trainer::with_train_set(cfg.train.clone(), labeled)?;
            let eval = inference_model(&trainer.varmap, &model_cfg, &device).map_err(config("model"))?;
            (Engine::Supervised(Box::new(trainer)), eval)
        } else {
            let state = Self::semi_state(&cfg, &model_cfg, &split, &train, labeled, &device)?;
            let eval = state.teacher.clone();
            (Engine::Semi(Box::new(state)), eval)
        };
        Ok(Self {
            cfg,
            model_cfg,
            split,
            split_dir,
            step: 0,
            split_read,
            train,
            val,
            engine,
            eval_model,
            schedule,
            device,
            events: None,
        })
    }

    /// Student (seeded initialisation), teacher (a copy), optimiser, pipelines and mixers.
    fn semi_state(
        cfg: &SemiRunConfig,
        model_cfg: &ModelConfig,
        split: &LabelSplit,
        train: &ScanSet,
        labeled: ScanSet,
        device: &Device,
    ) -> Result<step::SemiState, SemiError> {
        let student_vars = VarMap::new();
        let vb = VarBuilder::from_varmap(&student_vars, DType::F32, device);
        let student = Frnet::new(vb, model_cfg).map_err(config("model"))?;
        init::initialise(&student_vars, cfg.train.train.seed).map_err(config("init"))?;
        let teacher_vars = VarMap::new();
        Frnet::new(VarBuilder::from_varmap(&teacher_vars, DType::F32, device), model_cfg)
            .map_err(config("model"))?;
        copy_weights(&teacher_vars, &student_vars).map_err(config("teacher"))?;
        let teacher = inference_model(&teacher_vars, model_cfg, device).map_err(config("model"))?;
        let optimizer = AdamW::new(&student_vars, cfg.train.optimizer).map_err(config("optimizer"))?;
        let pipeline = train_pipeline(&cfg.train.augment, cfg.train.data.dataset, model_cfg)
            .map_err(SemiError::Config)?;
        Ok(step::SemiState {
            cfg: cfg.clone(),
            model_cfg: model_cfg.clone(),
            student_vars,
            student,
            teacher_vars,
            teacher,
            optimizer,
            labeled,
            unlabeled: split.unlabeled_set(train),
            pipeline,
            view: unlabeled_view(cfg, model_cfg)?,
            mixers: Mixers::new(model_cfg, cfg.train.data.dataset),
            device: device.clone(),
        })
    }

    /// The model that is evaluated (teacher, or the student for `mixer = none`), detached, and
    /// its configuration: for extra evaluations by the caller.
    pub fn eval_model(&self) -> (&frnet::model::Frnet, &frnet::model::ModelConfig) {
        (&self.eval_model, &self.model_cfg)
    }

    /// The validation split.
    pub fn val_set(&self) -> &frnet::train::ScanSet {
        &self.val
    }

    /// The evaluated model's variables (what the final checkpoint holds).
    pub fn eval_vars(&self) -> &VarMap {
        match &self.engine {
            Engine::Supervised(t) => &t.varmap,
            Engine::Semi(s) => &s.teacher_vars,
        }
    }

    /// The student's variables (the supervised Trainer's for `mixer = none`).
    pub fn student_vars(&self) -> &VarMap {
        match &self.engine {
            Engine::Supervised(t) => &t.varmap,
            Engine::Semi(s) => &s.student_vars,
        }
    }
}
