//! The supervised training loop (design §7): seeded batches through the mixing pipeline, the
//! FRNet objective, AdamW with the one-cycle schedule, periodic validation, `best` and `last`
//! checkpoints, resume, and JSON Lines events in the run directory.

use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use candle_core::{DType, Device};
use candle_nn::{VarBuilder, VarMap};
use mixing::{Pipeline, Scan};
use rayon::prelude::*;
use serde::Serialize;

use super::data::{sample_index, test_interp_for, train_pipeline, ScanSet};
use super::{frnet_loss, LossParts, TrainConfig};
use crate::batch::Batch;
use crate::checkpoint::{self, CheckpointMeta};
use crate::data::Split;
use crate::eval::{evaluate, EvalReport, Predictor};
use crate::model::{init, Frnet, ModelConfig};
use crate::optim::{clip_grad_norm, AdamW, OneCycle};

/// A training failure, one line naming what and where.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error("{0}")]
    Config(String),
    #[error(transparent)]
    Data(#[from] crate::data::DataError),
    #[error(transparent)]
    Checkpoint(#[from] crate::checkpoint::CheckpointError),
    #[error("step {step}: {what}")]
    Step { step: u64, what: String },
    #[error("step {step}: the loss is {value} (point CE {pc}, frustum CE {fc}, Lovász {lz}, boundary {bd}); stopping")]
    NonFinite { step: u64, value: f64, pc: f64, fc: f64, lz: f64, bd: f64 },
    #[error("{path}: {cause}")]
    Io { path: PathBuf, cause: std::io::Error },
}

/// One line of `events.jsonl`.
#[derive(Debug, Clone, Serialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum Event {
    Start {
        steps: u64,
        start_step: u64,
        train_scans: usize,
        val_scans: usize,
        parameters: usize,
        model: ModelConfig,
    },
    Step {
        step: u64,
        lr: f64,
        loss: LossParts,
        grad_norm: f64,
        points: usize,
        points_per_s: f64,
        step_s: f64,
    },
    Eval {
        step: u64,
        miou_sk_api: f64,
        miou_present: f64,
        macc_sk_api: f64,
        overall_acc: f64,
        scans: usize,
        seconds: f64,
    },
    Checkpoint {
        step: u64,
        kind: &'static str,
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

/// A training run in progress.
pub struct Trainer {
    pub cfg: TrainConfig,
    pub model_cfg: ModelConfig,
    pub varmap: VarMap,
    pub model: Frnet,
    /// The same weights without autograd tracking, for validation (see
    /// [`crate::model::inference_model`]).
    eval_model: Frnet,
    pub optimizer: AdamW,
    schedule: OneCycle,
    train: ScanSet,
    val: Option<ScanSet>,
    pipeline: Pipeline,
    /// Optimiser steps done.
    pub step: u64,
    best: Option<f64>,
    device: Device,
    events: Option<File>,
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> TrainError + '_ {
    move |cause| TrainError::Io { path: path.to_path_buf(), cause }
}

impl Trainer {
    /// Builds the model (seeded initialisation), optimiser, schedule and data.
    pub fn new(cfg: TrainConfig) -> Result<Self, TrainError> {
        cfg.validate().map_err(TrainError::Config)?;
        let train = ScanSet::open(&cfg.data, Split::Train)?;
        Self::with_train_set(cfg, train)
    }

    /// As [`Trainer::new`], training on `train` instead of the configured split (a label
    /// split's labeled subset, for the semi-supervised baseline); validation is unchanged.
    pub fn with_train_set(cfg: TrainConfig, train: ScanSet) -> Result<Self, TrainError> {
        cfg.validate().map_err(TrainError::Config)?;
        let model_cfg = cfg.model.build(cfg.data.dataset).map_err(TrainError::Config)?;
        let device = Device::Cpu;
        let varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &device);
        let model = Frnet::new(vb, &model_cfg).map_err(|e| TrainError::Config(format!("model: {e}")))?;
        init::initialise(&varmap, cfg.train.seed).map_err(|e| TrainError::Config(format!("init: {e}")))?;
        let eval_model = crate::model::inference_model(&varmap, &model_cfg, &device)
            .map_err(|e| TrainError::Config(format!("model: {e}")))?;
        let optimizer =
            AdamW::new(&varmap, cfg.optimizer).map_err(|e| TrainError::Config(format!("optimizer: {e}")))?;
        let schedule = OneCycle::new(cfg.schedule, cfg.train.steps);
        if train.is_empty() || !train.labelled() {
            return Err(TrainError::Config(format!(
                "data: the training split under {} needs scans with labels",
                cfg.data.root.display()
            )));
        }
        let val = if cfg.train.val_every > 0 || cfg.data.val_sequences.is_some() {
            Some(ScanSet::open(&cfg.data, Split::Val)?)
        } else {
            None
        };
        let pipeline =
            train_pipeline(&cfg.augment, cfg.data.dataset, &model_cfg).map_err(TrainError::Config)?;
        Ok(Self {
            cfg,
            model_cfg,
            varmap,
            model,
            eval_model,
            optimizer,
            schedule,
            train,
            val,
            pipeline,
            step: 0,
            best: None,
            device,
            events: None,
        })
    }

    /// Continues from a checkpoint: weights, optimiser moments, step and best metric.
    pub fn resume(&mut self, dir: &Path) -> Result<(), TrainError> {
        let saved: ModelConfig = checkpoint::read_config(dir)?;
        if saved != self.model_cfg {
            return Err(TrainError::Config(format!(
                "{}: the checkpoint's model config differs from this run's",
                dir.display()
            )));
        }
        checkpoint::load_weights(dir, &self.varmap)?;
        checkpoint::load_optimizer(dir, &mut self.optimizer)?;
        let meta = checkpoint::read_meta(dir)?;
        self.step = meta.step;
        self.best = meta.best_metric;
        Ok(())
    }

    fn run_dir(&self) -> &Path {
        &self.cfg.output
    }

    fn emit(&mut self, obs: &mut dyn Observer, event: Event) -> Result<(), TrainError> {
        if let Some(f) = &mut self.events {
            let line = serde_json::to_string(&event).expect("events serialise");
            let path = self.cfg.output.join("events.jsonl");
            writeln!(f, "{line}").and_then(|_| f.flush()).map_err(io(&path))?;
        }
        obs.event(&event);
        Ok(())
    }

    /// Loads and augments the scans of step `step`, on all cores, each with its own stream.
    pub fn batch_for_step(&self, step: u64) -> Result<Batch, TrainError> {
        let b = self.cfg.train.batch_size as u64;
        let seed = self.cfg.train.seed;
        let scans: Vec<Scan> = (0..b)
            .into_par_iter()
            .map(|j| {
                let k = step * b + j;
                let mut scan = self.train.load_scan(sample_index(seed, k, self.train.len()))?;
                if let Some(max) = self.cfg.data.max_points.filter(|&m| m < scan.len()) {
                    let mut rng = mixing::sample_rng(seed ^ 0x005e_ed0f_9017, k);
                    let mut keep = rand::seq::index::sample(&mut rng, scan.len(), max).into_vec();
                    keep.sort_unstable();
                    scan = scan.select(&keep);
                }
                let (_, out) = self
                    .pipeline
                    .run_sample(seed, k, &scan, &self.train)
                    .map_err(|e| TrainError::Step { step, what: format!("augmentation: {e}") })?;
                Ok(out)
            })
            .collect::<Result<_, TrainError>>()?;
        Batch::new(&scans, &self.model_cfg, &self.device)
            .map_err(|e| TrainError::Step { step, what: e.to_string() })
    }

    /// One optimiser step on `batch`; returns the loss parts and the gradient norm.
    pub fn train_step(&mut self, batch: &Batch) -> Result<(LossParts, f64), TrainError> {
        let step = self.step;
        let fail = |e: candle_core::Error| TrainError::Step { step, what: e.to_string() };
        let out = self.model.forward_t(batch, true).map_err(fail)?;
        let (loss, parts) =
            frnet_loss(&out, batch, &self.cfg.loss, self.model_cfg.ignore_index).map_err(fail)?;
        if !parts.total.is_finite() {
            let p = &parts;
            return Err(TrainError::NonFinite {
                step,
                value: p.total,
                pc: p.point_ce,
                fc: p.frustum_ce,
                lz: p.lovasz,
                bd: p.boundary,
            });
        }
        let mut grads = loss.backward().map_err(fail)?;
        let max = self.cfg.train.grad_clip.unwrap_or(f64::INFINITY);
        let norm = clip_grad_norm(&mut grads, self.optimizer.params(), max).map_err(fail)?;
        if !norm.is_finite() {
            return Err(TrainError::Step { step, what: format!("the gradient norm is {norm}; stopping") });
        }
        let lr = self.schedule.lr_at(step);
        self.optimizer.step(&grads, lr).map_err(fail)?;
        self.step += 1;
        Ok((parts, norm))
    }

    /// Scores the validation split with the current weights.
    pub fn validate(&self) -> Result<Option<EvalReport>, TrainError> {
        let Some(val) = &self.val else { return Ok(None) };
        let interp =
            self.cfg.augment.range_interp.then(|| {
                test_interp_for(&self.cfg.augment, self.cfg.data.dataset, self.model_cfg.ignore_index)
            });
        let p =
            Predictor { model: &self.eval_model, eval: self.cfg.eval, interp, device: self.device.clone() };
        evaluate(&p, val, |_| {})
            .map(Some)
            .map_err(|what| TrainError::Step { step: self.step, what: format!("validation: {what}") })
    }

    fn save(&mut self, obs: &mut dyn Observer, kind: &'static str) -> Result<(), TrainError> {
        let dir = self.run_dir().join("checkpoints").join(kind);
        let meta = CheckpointMeta {
            step: self.step,
            total_steps: self.cfg.train.steps,
            best_metric: self.best,
            metric_name: "miou_present".into(),
            extra: serde_json::Value::Null,
        };
        checkpoint::save_checkpoint(&dir, &self.varmap, &self.model_cfg, Some(&self.optimizer), &meta)?;
        self.emit(obs, Event::Checkpoint { step: self.step, kind, path: dir })
    }

    /// Runs from the current step to the configured end.
    pub fn run(&mut self, obs: &mut dyn Observer) -> Result<Option<f64>, TrainError> {
        let start = Instant::now();
        let out = self.cfg.output.clone();
        std::fs::create_dir_all(&out).map_err(io(&out))?;
        let cfg_text =
            toml::to_string_pretty(&self.cfg).map_err(|e| TrainError::Config(format!("config: {e}")))?;
        crate::data::io::atomic_write(&out.join("config.toml"), cfg_text.as_bytes())?;
        let events = out.join("events.jsonl");
        let file = OpenOptions::new().create(true).append(true).open(&events).map_err(io(&events))?;
        self.events = Some(file);
        let parameters = crate::params::count_parameters(&self.varmap).total;
        let val_scans = self.val.as_ref().map_or(0, |v| v.len());
        let start_event = Event::Start {
            steps: self.cfg.train.steps,
            start_step: self.step,
            train_scans: self.train.len(),
            val_scans,
            parameters,
            model: self.model_cfg.clone(),
        };
        self.emit(obs, start_event)?;
        let total = self.cfg.train.steps;
        while self.step < total {
            let t0 = Instant::now();
            let batch = self.batch_for_step(self.step)?;
            let lr = self.schedule.lr_at(self.step);
            let (loss, grad_norm) = self.train_step(&batch)?;
            let step_s = t0.elapsed().as_secs_f64();
            let s = self.step;
            let log = self.cfg.train.log_every.max(1);
            if s.is_multiple_of(log) || s == total || s == 1 {
                let points = batch.num_points();
                let ev = Event::Step {
                    step: s,
                    lr,
                    loss,
                    grad_norm,
                    points,
                    points_per_s: points as f64 / step_s,
                    step_s,
                };
                self.emit(obs, ev)?;
            }
            let val_now = self.cfg.train.val_every > 0 && s.is_multiple_of(self.cfg.train.val_every);
            if val_now || s == total {
                self.validate_and_keep(obs)?;
            }
            let ck = self.cfg.train.checkpoint_every;
            if (ck > 0 && s.is_multiple_of(ck)) || val_now || s == total {
                self.save(obs, "last")?;
            }
        }
        let best = self.best;
        self.emit(
            obs,
            Event::Summary { steps: self.step, best_miou: best, elapsed_s: start.elapsed().as_secs_f64() },
        )?;
        Ok(best)
    }

    fn validate_and_keep(&mut self, obs: &mut dyn Observer) -> Result<(), TrainError> {
        let Some(report) = self.validate()? else { return Ok(()) };
        let map = self.cfg.data.dataset.label_map();
        let names = map.class_names();
        let r = report.report(&names);
        let ev = Event::Eval {
            step: self.step,
            miou_sk_api: r.miou_sk_api,
            miou_present: r.miou_present,
            macc_sk_api: r.macc_sk_api,
            overall_acc: r.overall_acc,
            scans: report.scans,
            seconds: report.seconds,
        };
        self.emit(obs, ev)?;
        if self.best.is_none_or(|b| r.miou_present > b) {
            self.best = Some(r.miou_present);
            self.save(obs, "best")?;
        }
        Ok(())
    }
}
