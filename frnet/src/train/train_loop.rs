//! The one training loop (design §7): every run, supervised or mean-teacher, is a [`TrainStep`]
//! driven by [`TrainLoop`], which owns the events, the log cadence, validation, the checkpoint
//! policy ([`super::policy`]) and resume.

use std::path::{Path, PathBuf};
use std::time::Instant;

use candle_core::{Device, Tensor};
use mixing::RangeInterp;
use serde::Serialize;

use super::events::{EvalScores, EventLog, RunInfo, SemiParts};
use super::memory_check::{self, StepMemory};
use super::plans::{write_replay_pipelines, StepPlans};
use super::{
    policy, test_interp_for, Event, LoopConfig, LossParts, Observer, ScanSet, TrainConfig, TrainError,
};
use crate::checkpoint::{CheckpointMeta, EvalSpec};
use crate::data::DatasetKind;
use crate::eval::{evaluate, EvalReport, Predictor};
use crate::model::{Frnet, ModelConfig};
use crate::optim::{clip_grad_norm, AdamW, OneCycle};

/// One kind of optimisation step: what a run trains, beneath the loop.
pub trait TrainStep {
    /// What the `start` event says about the run.
    fn info(&self) -> RunInfo;
    /// Runs optimiser step `step` (0-based) at learning rate `lr`.
    fn step(&mut self, step: u64, lr: f64) -> Result<StepStats, TrainError>;
    /// The models to validate, by role (`student`, `teacher`); the first one is the evaluated
    /// model: it decides `best`, and the checkpoints' `model.safetensors` hold it.
    fn eval_models(&self) -> Vec<(&'static str, &Frnet)>;
    /// Writes the whole state (weights, optimiser) with `meta` as checkpoint `dir`.
    fn save(&self, dir: &Path, meta: &CheckpointMeta) -> Result<(), TrainError>;
    /// Reads back what [`TrainStep::save`] wrote.
    fn restore(&mut self, dir: &Path) -> Result<(), TrainError>;
    /// Continues from supervised checkpoint `dir` (a burn-in): its model and optimiser become
    /// this step's trained model and optimiser. A supervised step restores it.
    fn continue_from(&mut self, dir: &Path) -> Result<(), TrainError> {
        self.restore(dir)
    }
    /// The pipelines the steps' plans replay through, by role (`replay/<role>.toml`).
    fn replay_pipelines(&self) -> Vec<(&'static str, mixing::PipelineConfig)> {
        Vec::new()
    }
    /// The estimated peak of one step for the largest scans it can draw ([`memory_check`]).
    fn step_memory(&self) -> StepMemory;
}

/// The numbers of one step.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StepStats {
    pub loss: LossParts,
    pub semi: Option<SemiParts>,
    pub grad_norm: f64,
    /// The norm after clipping (with `loop.grad_clip`).
    pub grad_norm_clipped: Option<f64>,
    pub points: usize,
    /// What the step's scans were built from (a `plans` event).
    pub plans: Option<StepPlans>,
}

/// What a finished run hands back: the last validation of every evaluated model.
pub struct RunOutcome {
    pub steps: u64,
    pub best: Option<f64>,
    pub reports: Vec<(&'static str, EvalReport)>,
    pub elapsed_s: f64,
}

impl RunOutcome {
    /// The evaluated model's last report.
    pub fn report(&self) -> Option<&EvalReport> {
        self.reports.first().map(|(_, r)| r)
    }
}

/// What [`optimise`] measured: the loss, and the global gradient norm before clipping and (with
/// `loop.grad_clip`) after it, measured again on the clipped gradients.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Optimised {
    pub loss: f64,
    pub grad_norm: f64,
    pub grad_norm_clipped: Option<f64>,
}

/// Backward, gradient clipping, the non-finite guard and the optimiser step: the end of every
/// kind of step. `describe` names the loss terms when the loss is not finite.
pub fn optimise(
    total: &Tensor,
    describe: impl FnOnce() -> String,
    optimizer: &mut AdamW,
    grad_clip: Option<f64>,
    lr: f64,
    step: u64,
) -> Result<Optimised, TrainError> {
    let fail = |e: candle_core::Error| TrainError::Step { step, what: e.to_string() };
    let value = total.to_scalar::<f32>().map_err(fail)? as f64;
    if !value.is_finite() {
        return Err(TrainError::NonFinite { step, value, parts: describe() });
    }
    let mut grads = total.backward().map_err(fail)?;
    let norm =
        clip_grad_norm(&mut grads, optimizer.params(), grad_clip.unwrap_or(f64::INFINITY)).map_err(fail)?;
    if !norm.is_finite() {
        return Err(TrainError::Step { step, what: format!("the gradient norm is {norm}; stopping") });
    }
    let grad_norm_clipped = match grad_clip {
        Some(max) if norm > max => {
            Some(clip_grad_norm(&mut grads, optimizer.params(), f64::INFINITY).map_err(fail)?)
        }
        Some(_) => Some(norm),
        None => None,
    };
    optimizer.step(&grads, lr).map_err(fail)?;
    Ok(Optimised { loss: value, grad_norm: norm, grad_norm_clipped })
}

/// The loop around a [`TrainStep`].
pub struct TrainLoop {
    cfg: LoopConfig,
    output: PathBuf,
    /// The resolved run file, written as `config.toml`.
    config_text: String,
    model_cfg: ModelConfig,
    /// `model.preset` (with `+ overrides` when the file has some), for messages.
    model_name: String,
    kind: DatasetKind,
    val: Option<ScanSet>,
    eval: crate::train::EvalConfig,
    interp: Option<RangeInterp>,
    schedule: OneCycle,
    /// Optimiser steps done.
    pub step: u64,
    /// Where [`TrainLoop::run`] stops (and validates and saves as at an end): `loop.steps`
    /// unless [`TrainLoop::stop_at`] set it earlier (a burn-in runs the first W steps of a run).
    end: u64,
    best: Option<f64>,
    /// Bytes of `events.jsonl` to keep when the run starts (0: a fresh run).
    keep_events: u64,
    log: Option<EventLog>,
    last_eval: Option<(u64, Vec<(&'static str, EvalReport)>)>,
}

impl TrainLoop {
    /// The loop of `cfg` (the resolved run file) for `model`, validating on `val`.
    pub fn new<S: Serialize>(
        cfg: &TrainConfig<S>,
        model_cfg: &ModelConfig,
        val: Option<ScanSet>,
    ) -> Result<Self, TrainError> {
        let kind = cfg.kind().map_err(TrainError::Config)?;
        let config_text =
            toml::to_string_pretty(cfg).map_err(|e| crate::config_error::ConfigError::key("config", e))?;
        let interp =
            cfg.augment.range_interp.then(|| test_interp_for(&cfg.augment, kind, model_cfg.ignore_index));
        Ok(Self {
            cfg: cfg.train,
            output: cfg.output.clone(),
            config_text,
            model_cfg: model_cfg.clone(),
            model_name: if cfg.model.overrides.is_empty() {
                cfg.model.preset.clone()
            } else {
                format!("{} + overrides", cfg.model.preset)
            },
            kind,
            val,
            eval: cfg.eval,
            interp,
            schedule: OneCycle::new(cfg.schedule, cfg.train.steps),
            step: 0,
            end: cfg.train.steps,
            best: None,
            keep_events: 0,
            log: None,
            last_eval: None,
        })
    }

    /// How the run validates: what every checkpoint records for `eval` and `infer`.
    pub fn eval_spec(&self) -> EvalSpec {
        let names = self.kind.label_map().class_names();
        EvalSpec {
            dataset: self.kind,
            classes: names.iter().map(|n| n.to_string()).collect(),
            interp: self.interp.clone(),
        }
    }

    /// A predictor with the run's test-time settings and `eval` (TTA, KNN) for `model`.
    pub fn predictor<'a>(&self, model: &'a Frnet, eval: crate::train::EvalConfig) -> Predictor<'a> {
        Predictor { model, eval, interp: self.interp.clone(), device: Device::Cpu }
    }

    pub fn val_set(&self) -> Option<&ScanSet> {
        self.val.as_ref()
    }

    /// The resolved run file as `config.toml` holds it.
    pub fn config_text(&self) -> &str {
        &self.config_text
    }

    /// Continues from checkpoint `dir`: the step's state, the step count, the best metric, and
    /// `events.jsonl` cut back to where the checkpoint was written.
    pub fn resume(&mut self, steps: &mut dyn TrainStep, dir: &Path) -> Result<(), TrainError> {
        let saved: ModelConfig = crate::checkpoint::read_config(dir)?;
        if saved != self.model_cfg {
            let what = "the checkpoint's model config differs from this run's".into();
            return Err(TrainError::Mismatch { dir: dir.to_path_buf(), what });
        }
        steps.restore(dir)?;
        let meta = crate::checkpoint::read_meta(dir)?;
        self.step = meta.step;
        self.best = meta.best_metric;
        self.keep_events = meta.events_bytes.unwrap_or(u64::MAX);
        Ok(())
    }

    /// Starts a fresh run (new events, no best yet) at `step`, from a state the caller has put
    /// into its [`TrainStep`]: a semi run after its burn-in, a run from given weights.
    pub fn start_at(&mut self, step: u64) {
        self.step = step;
        self.best = None;
        self.keep_events = 0;
    }

    /// Stops [`TrainLoop::run`] after `end` steps (at most `loop.steps`), with the validation
    /// and `last` checkpoint of an end; the learning-rate schedule stays the whole run's.
    pub fn stop_at(&mut self, end: u64) {
        self.end = end.min(self.cfg.steps);
    }

    /// Refuses a run whose step's estimated peak exceeds the memory limit
    /// ([`memory_check::limit`]), before anything is written or trained.
    pub fn check_memory(&self, steps: &dyn TrainStep) -> Result<(), TrainError> {
        let env = std::env::var(memory_check::LIMIT_ENV).ok();
        let Some(limit) = memory_check::limit(&self.cfg, env.as_deref()).map_err(TrainError::Memory)? else {
            return Ok(());
        };
        let need = steps.step_memory();
        match memory_check::refusal(&need, &limit, &self.model_name, &self.model_cfg) {
            Some(msg) => Err(TrainError::Memory(msg)),
            None => Ok(()),
        }
    }

    fn emit(&mut self, obs: &mut dyn Observer, event: Event) -> Result<(), TrainError> {
        if let Some(log) = &mut self.log {
            log.write(&event)?;
        }
        obs.event(&event);
        Ok(())
    }

    fn start(&mut self, steps: &dyn TrainStep, obs: &mut dyn Observer) -> Result<(), TrainError> {
        let out = self.output.clone();
        std::fs::create_dir_all(&out).map_err(|cause| TrainError::Io { path: out.clone(), cause })?;
        crate::data::io::atomic_write(&out.join("config.toml"), self.config_text.as_bytes())?;
        write_replay_pipelines(&out, &steps.replay_pipelines())?;
        self.log = Some(EventLog::open(&out.join("events.jsonl"), self.keep_events)?);
        let ev = Event::Start {
            schema: super::events::EVENTS_SCHEMA,
            steps: self.cfg.steps,
            start_step: self.step,
            run: steps.info(),
            val_scans: self.val.as_ref().map_or(0, |v| v.len()),
            classes: self.eval_spec().classes,
            model: Box::new(self.model_cfg.clone()),
        };
        self.emit(obs, ev)
    }

    /// Runs from the current step to the configured end.
    pub fn run(
        &mut self,
        steps: &mut dyn TrainStep,
        obs: &mut dyn Observer,
    ) -> Result<RunOutcome, TrainError> {
        let start = Instant::now();
        self.check_memory(steps)?;
        self.start(steps, obs)?;
        let total = self.end;
        while self.step < total {
            self.one_step(steps, obs)?;
        }
        if self.last_eval.as_ref().is_none_or(|(s, _)| *s != total) && self.val.is_some() {
            // A run resumed at its end: score the saved model once more.
            let reports = self.validate(steps)?;
            self.last_eval = Some((total, reports));
        }
        let elapsed_s = start.elapsed().as_secs_f64();
        let summary = Event::Summary { steps: self.step, best_miou: self.best, elapsed_s };
        self.emit(obs, summary)?;
        self.log = None;
        let reports = self.last_eval.take().map(|(_, r)| r).unwrap_or_default();
        Ok(RunOutcome { steps: self.step, best: self.best, reports, elapsed_s })
    }

    fn one_step(&mut self, steps: &mut dyn TrainStep, obs: &mut dyn Observer) -> Result<(), TrainError> {
        let t0 = Instant::now();
        let lr = self.schedule.lr_at(self.step);
        let stats = steps.step(self.step, lr)?;
        let step_s = t0.elapsed().as_secs_f64();
        self.step += 1;
        let (s, total) = (self.step, self.end);
        if let Some(plans) = stats.plans {
            self.emit(obs, Event::Plans { step: s, plans })?;
        }
        if policy::logs(s, total, &self.cfg) {
            let ev = Event::Step {
                step: s,
                lr,
                loss: stats.loss,
                semi: stats.semi,
                grad_norm: stats.grad_norm,
                grad_norm_clipped: stats.grad_norm_clipped,
                points: stats.points,
                points_per_s: stats.points as f64 / step_s,
                step_s,
            };
            self.emit(obs, ev)?;
        }
        let validated = policy::validates(s, total, &self.cfg, self.val.is_some());
        let mut improved = false;
        if validated {
            let reports = self.validate(steps)?;
            let names = self.kind.label_map().class_names();
            let mut evaluated = None;
            for (model, report) in &reports {
                let scores = EvalScores::of(report, &names);
                // The first model is the evaluated one: its mIoU decides `best`.
                evaluated.get_or_insert(scores.miou_present);
                let ev = Event::Eval { step: s, model, scores, scans: report.scans, seconds: report.seconds };
                self.emit(obs, ev)?;
            }
            if let Some(miou) = evaluated {
                improved = self.best.is_none_or(|b| miou > b);
                if improved {
                    self.best = Some(miou);
                }
            }
            self.last_eval = Some((s, reports));
        }
        let saves = policy::saves(s, total, &self.cfg, validated, improved);
        for (on, kind) in [
            (saves.best, "best".to_string()),
            (saves.last, "last".into()),
            (saves.keep, policy::keep_name(s)),
        ] {
            if on {
                self.save(steps, kind, obs)?;
            }
        }
        Ok(())
    }

    /// Scores the validation split with every model the step names.
    fn validate(&self, steps: &dyn TrainStep) -> Result<Vec<(&'static str, EvalReport)>, TrainError> {
        let Some(val) = &self.val else { return Ok(Vec::new()) };
        let models = steps.eval_models();
        let mut reports = Vec::with_capacity(models.len());
        for (role, model) in models {
            let report = evaluate(&self.predictor(model, self.eval), val, |_| {})
                .map_err(|e| TrainError::Eval { step: self.step, role, source: Box::new(e) })?;
            reports.push((role, report));
        }
        Ok(reports)
    }

    /// Saves checkpoint `kind`: its event first, so the checkpoint's record of the events file
    /// includes it, and a crash before the save is cut back on resume.
    fn save(
        &mut self,
        steps: &dyn TrainStep,
        kind: String,
        obs: &mut dyn Observer,
    ) -> Result<(), TrainError> {
        let rel = Path::new("checkpoints").join(&kind);
        self.emit(obs, Event::Checkpoint { step: self.step, kind, path: rel.clone() })?;
        let events_bytes = match &self.log {
            Some(log) => Some(log.len()?),
            None => None,
        };
        let meta = CheckpointMeta {
            step: self.step,
            total_steps: self.cfg.steps,
            best_metric: self.best,
            metric_name: "miou_present".into(),
            extra: serde_json::Value::Null,
            events_bytes,
            eval: Some(self.eval_spec()),
        };
        steps.save(&self.output.join(rel), &meta)
    }
}
