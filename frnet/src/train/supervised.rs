//! Supervised training (design §7) as a [`TrainStep`]: seeded batches through the mixing
//! pipeline, the FRNet objective, AdamW; and [`Trainer`], that step in the loop.

use std::path::{Path, PathBuf};

use candle_core::Device;
use candle_nn::VarMap;
use mixing::Pipeline;

use super::data::{labeled_scans, train_pipeline, ScanSet};
use super::events::RunInfo;
use super::memory_check::{self, StepMemory};
use super::plans::{replay_pipeline, StepPlans};
use super::train_loop::{optimise, Optimised, RunOutcome, StepStats, TrainLoop, TrainStep};
use super::{frnet_loss, Budget, LoopConfig, LossConfig, LossParts, Observer, TrainConfig};
use crate::batch::Batch;
use crate::checkpoint::{self, CheckpointMeta};
use crate::config_error::ConfigError;
use crate::data::Split;
use crate::model::{build_model, inference_model, Frnet, ModelConfig};
use crate::optim::AdamW;

/// A training failure, one line naming what and where.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// A checkpoint that does not belong to this run.
    #[error("{}: {what}", dir.display())]
    Mismatch { dir: PathBuf, what: String },
    #[error(transparent)]
    Data(#[from] crate::data::DataError),
    #[error(transparent)]
    Checkpoint(#[from] crate::checkpoint::CheckpointError),
    #[error("step {step}: {what}")]
    Step { step: u64, what: String },
    #[error("step {step}: validation of the {role}: {source}")]
    Eval { step: u64, role: &'static str, source: Box<crate::eval::EvalError> },
    #[error("step {step}: the loss is {value} ({parts}); stopping")]
    NonFinite { step: u64, value: f64, parts: String },
    #[error("{path}: {cause}")]
    Io { path: PathBuf, cause: std::io::Error },
    /// The step's estimated memory exceeds the limit ([`super::memory_check`]).
    #[error("{0}")]
    Memory(String),
}

fn model_err(what: &'static str) -> impl Fn(candle_core::Error) -> TrainError {
    move |e| TrainError::Config(ConfigError::key(what, e))
}

/// One supervised step: a labeled batch, the objective, the optimiser.
pub struct SupervisedStep {
    pub model_cfg: ModelConfig,
    pub varmap: VarMap,
    pub model: Frnet,
    /// The same weights without autograd tracking, for validation (see [`inference_model`]).
    eval_model: Frnet,
    pub optimizer: AdamW,
    train: ScanSet,
    pipeline: Pipeline,
    loss: LossConfig,
    lp: LoopConfig,
    budget: Budget,
    device: Device,
}

impl SupervisedStep {
    /// The model (seeded initialisation), optimiser and pipeline of `cfg`, training on `train`.
    pub fn new<S>(cfg: &TrainConfig<S>, model_cfg: &ModelConfig, train: ScanSet) -> Result<Self, TrainError> {
        if train.is_empty() || !train.labelled() {
            let root = cfg.dataset.data_config().map(|d| d.root).unwrap_or_default();
            let why = format!("the training split under {} needs scans with labels", root.display());
            return Err(ConfigError::key("dataset", why).into());
        }
        let device = Device::Cpu;
        let (varmap, model) =
            build_model(model_cfg, Some(cfg.train.seed), &device).map_err(model_err("model"))?;
        let eval_model = inference_model(&varmap, model_cfg, &device).map_err(model_err("model"))?;
        let optimizer = AdamW::new(&varmap, cfg.optimizer).map_err(model_err("optimizer"))?;
        let kind = cfg.kind().map_err(TrainError::Config)?;
        let pipeline = train_pipeline(&cfg.augment, kind, model_cfg).map_err(TrainError::Config)?;
        let budget = cfg.dataset.budget();
        Ok(Self {
            model_cfg: model_cfg.clone(),
            varmap,
            model,
            eval_model,
            optimizer,
            train,
            pipeline,
            loss: cfg.loss,
            lp: cfg.train,
            budget,
            device,
        })
    }

    /// Loads and augments the scans of step `step`, on all cores, each with its own stream.
    pub fn batch_for_step(&self, step: u64) -> Result<Batch, TrainError> {
        Ok(self.batch_and_plans(step)?.0)
    }

    /// [`Self::batch_for_step`] and the plans that replay its scans.
    pub fn batch_and_plans(&self, step: u64) -> Result<(Batch, StepPlans), TrainError> {
        let (scans, labeled) = labeled_scans(&self.train, &self.pipeline, &self.lp, self.budget, step)?;
        let batch = Batch::new(&scans, &self.model_cfg, &self.device)
            .map_err(|e| TrainError::Step { step, what: e.to_string() })?;
        Ok((batch, StepPlans { labeled, ..Default::default() }))
    }

    /// One optimiser step on `batch` at `lr`: the loss parts and the gradient norms.
    pub fn train_step(
        &mut self,
        batch: &Batch,
        step: u64,
        lr: f64,
    ) -> Result<(LossParts, Optimised), TrainError> {
        let fail = |e: candle_core::Error| TrainError::Step { step, what: e.to_string() };
        let out = self.model.forward_t(batch, true).map_err(fail)?;
        let (loss, parts) = frnet_loss(&out, batch, &self.loss, self.model_cfg.ignore_index).map_err(fail)?;
        let describe = || parts.describe();
        let done = optimise(&loss, describe, &mut self.optimizer, self.lp.grad_clip, lr, step)?;
        Ok((parts, done))
    }
}

impl TrainStep for SupervisedStep {
    fn info(&self) -> RunInfo {
        RunInfo {
            kind: "supervised",
            mixer: None,
            labeled: self.train.len(),
            unlabeled: 0,
            parameters: crate::params::count_parameters(&self.varmap).total,
        }
    }

    fn step(&mut self, step: u64, lr: f64) -> Result<StepStats, TrainError> {
        let (batch, plans) = self.batch_and_plans(step)?;
        let (loss, done) = self.train_step(&batch, step, lr)?;
        Ok(StepStats {
            loss,
            semi: None,
            grad_norm: done.grad_norm,
            grad_norm_clipped: done.grad_norm_clipped,
            points: batch.num_points(),
            plans: Some(plans),
        })
    }

    fn replay_pipelines(&self) -> Vec<(&'static str, mixing::PipelineConfig)> {
        vec![("labeled", replay_pipeline(&self.pipeline, self.budget))]
    }

    fn step_memory(&self) -> StepMemory {
        let points = memory_check::step_points(memory_check::largest_scan(&[&self.train]), self.budget);
        StepMemory::of(&self.model_cfg, self.lp.batch_size, points)
    }

    fn eval_models(&self) -> Vec<(&'static str, &Frnet)> {
        vec![("student", &self.eval_model)]
    }

    fn save(&self, dir: &Path, meta: &CheckpointMeta) -> Result<(), TrainError> {
        Ok(checkpoint::save_checkpoint(dir, &self.varmap, &self.model_cfg, Some(&self.optimizer), meta)?)
    }

    fn restore(&mut self, dir: &Path) -> Result<(), TrainError> {
        checkpoint::load_weights(dir, &self.varmap)?;
        checkpoint::load_optimizer(dir, &mut self.optimizer)?;
        Ok(())
    }
}

/// The validation split of `cfg`, when it validates (`val_every` or named val sequences).
pub fn open_val<S>(cfg: &TrainConfig<S>) -> Result<Option<ScanSet>, TrainError> {
    let data = cfg.dataset.data_config().map_err(TrainError::Config)?;
    if cfg.train.val_every > 0 || data.val_sequences.is_some() {
        Ok(Some(ScanSet::open(&data, Split::Val)?))
    } else {
        Ok(None)
    }
}

/// A supervised run: [`SupervisedStep`] in the [`TrainLoop`].
pub struct Trainer {
    pub steps: SupervisedStep,
    pub train_loop: TrainLoop,
}

impl Trainer {
    /// Builds the model (seeded initialisation), optimiser, schedule and data of `cfg`.
    pub fn new(cfg: TrainConfig) -> Result<Self, TrainError> {
        let cfg = cfg.resolved().map_err(TrainError::Config)?;
        // Checked before the data is listed, so a bad file fails without touching the disk.
        cfg.validate().map_err(TrainError::Config)?;
        let data = cfg.dataset.data_config().map_err(TrainError::Config)?;
        let train = ScanSet::open(&data, Split::Train)?;
        Self::with_train_set(cfg, train)
    }

    /// As [`Trainer::new`], training on `train` instead of the configured split.
    pub fn with_train_set(cfg: TrainConfig, train: ScanSet) -> Result<Self, TrainError> {
        cfg.validate().map_err(TrainError::Config)?;
        let model_cfg =
            cfg.model.build(cfg.kind().map_err(TrainError::Config)?).map_err(TrainError::Config)?;
        let steps = SupervisedStep::new(&cfg, &model_cfg, train)?;
        let run = TrainLoop::new(&cfg, &model_cfg, open_val(&cfg)?)?;
        Ok(Self { steps, train_loop: run })
    }

    /// Optimiser steps done.
    pub fn step(&self) -> u64 {
        self.train_loop.step
    }

    /// Continues from a checkpoint: weights, optimiser moments, step and best metric.
    pub fn resume(&mut self, dir: &Path) -> Result<(), TrainError> {
        self.train_loop.resume(&mut self.steps, dir)
    }

    /// Runs from the current step to the configured end.
    pub fn run(&mut self, obs: &mut dyn Observer) -> Result<RunOutcome, TrainError> {
        self.train_loop.run(&mut self.steps, obs)
    }
}
