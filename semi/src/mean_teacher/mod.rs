//! The mean teacher (design §11) as a [`TrainStep`] of frnet's loop: an EMA copy of the student
//! that labels the unlabeled scans and is the model that gets evaluated.
//!
//! **Teacher BN.** LaserMix's hook averages parameters only (`skip_buffer = True`): "BN
//! statistics are not averaged; the teacher keeps its own". Our reading: the teacher's forwards
//! run in training mode (batch statistics) without gradients, so its running statistics track
//! the batches it sees, and evaluation runs the teacher in eval mode with those statistics. At
//! step 0 the teacher is a full copy of the student, statistics included.
//!
//! **Checkpoints.** `model.safetensors` holds the teacher (the evaluated model, what `eval` and
//! `infer` load), `student.safetensors` the student, `optimizer.safetensors` the student's
//! optimiser: everything a resumed run needs to continue bit for bit.

mod ema;
mod step;

#[cfg(test)]
mod tests;

#[cfg(test)]
mod protocol_tests;

#[cfg(test)]
mod plans_tests;

use std::path::Path;

use candle_core::Device;
use candle_nn::VarMap;
use frnet::checkpoint::{self, CheckpointMeta, STUDENT_FILE};
use frnet::model::{build_model, inference_model, Frnet, ModelConfig};
use frnet::optim::AdamW;
use frnet::train::memory_check::{self, StepMemory};
use frnet::train::{train_pipeline, RunInfo, ScanSet, StepStats, TrainError, TrainStep};
use mixing::{Pipeline, PipelineConfig};

pub use ema::{copy_weights, ema_update};

use crate::mix::Mixers;
use crate::{SemiConfig, SemiRunConfig};

fn config(key: &'static str) -> impl Fn(candle_core::Error) -> TrainError {
    move |e| TrainError::Config(frnet::config_error::ConfigError::key(key, e))
}

/// The teacher, the student and everything a step reads.
pub struct MeanTeacherStep {
    pub(crate) semi: SemiConfig,
    pub(crate) loss: frnet::train::LossConfig,
    pub(crate) lp: frnet::train::LoopConfig,
    pub(crate) budget: frnet::train::Budget,
    pub model_cfg: ModelConfig,
    pub student_vars: VarMap,
    pub student: Frnet,
    /// The student over detached weights, for its validation (`semi.eval_student`).
    student_eval: Frnet,
    pub teacher_vars: VarMap,
    /// The teacher over detached parameters and its own BN statistics (shared storage with
    /// `teacher_vars`): its forwards record no graph, and a training-mode forward updates its
    /// running statistics in place.
    pub teacher: Frnet,
    pub optimizer: AdamW,
    pub(crate) labeled: ScanSet,
    pub(crate) unlabeled: ScanSet,
    /// `augment.train`, with the labeled subset as the mixers' source.
    pub(crate) pipeline: Pipeline,
    /// The unsup view of §11 (+ RangeInterpolation per `augment.range_interp`).
    pub(crate) view: Pipeline,
    pub(crate) mixers: Mixers,
    pub(crate) device: Device,
    /// The step the teacher started at (`semi.burn_in`, else 0): the schedules count from it.
    pub(crate) start: u64,
}

/// The unsup view of §11 (flip, rotate ±45°, scale, translate) with RangeInterpolation when
/// `augment.range_interp`: `train_pipeline`'s `global` preset.
fn unlabeled_view(cfg: &SemiRunConfig, model: &ModelConfig) -> Result<Pipeline, TrainError> {
    let aug = frnet::train::AugmentConfig { train: "global".into(), ..cfg.augment.clone() };
    let view =
        train_pipeline(&aug, cfg.kind().map_err(TrainError::Config)?, model).map_err(TrainError::Config)?;
    debug_assert!(view.config().steps.iter().all(|s| !s.op.kind().is_mixer()));
    debug_assert_eq!(view.config().steps[..4], PipelineConfig::lasermix_view().steps[..]);
    Ok(view)
}

impl MeanTeacherStep {
    /// Student (seeded initialisation), teacher (a copy), optimiser, pipelines and mixers.
    pub fn new(
        cfg: &SemiRunConfig,
        model_cfg: &ModelConfig,
        labeled: ScanSet,
        unlabeled: ScanSet,
    ) -> Result<Self, TrainError> {
        let device = Device::Cpu;
        let kind = cfg.kind().map_err(TrainError::Config)?;
        let (student_vars, student) =
            build_model(model_cfg, Some(cfg.train.seed), &device).map_err(config("model"))?;
        let (teacher_vars, _) = build_model(model_cfg, None, &device).map_err(config("model"))?;
        copy_weights(&teacher_vars, &student_vars).map_err(config("teacher"))?;
        let teacher = inference_model(&teacher_vars, model_cfg, &device).map_err(config("model"))?;
        let student_eval = inference_model(&student_vars, model_cfg, &device).map_err(config("model"))?;
        let optimizer = AdamW::new(&student_vars, cfg.optimizer).map_err(config("optimizer"))?;
        let pipeline = train_pipeline(&cfg.augment, kind, model_cfg).map_err(TrainError::Config)?;
        let semi = cfg.semi.clone().unwrap_or_default();
        if let Some(dir) = &semi.init_student {
            load_model(dir, model_cfg, &student_vars, "semi.init_student")?;
            copy_weights(&teacher_vars, &student_vars).map_err(config("teacher"))?;
        }
        if let Some(dir) = &semi.init_teacher {
            load_model(dir, model_cfg, &teacher_vars, "semi.init_teacher")?;
        }
        Ok(Self {
            start: semi.burn_in,
            mixers: Mixers::new(model_cfg, kind, &semi.laser_mix_bands),
            semi,
            loss: cfg.loss,
            lp: cfg.train,
            budget: cfg.dataset.budget(),
            model_cfg: model_cfg.clone(),
            student_vars,
            student,
            student_eval,
            teacher_vars,
            teacher,
            optimizer,
            labeled,
            unlabeled,
            pipeline,
            view: unlabeled_view(cfg, model_cfg)?,
            device,
        })
    }
}

/// `dir/model.safetensors` into `vars`, after checking that `dir` holds a model of `model_cfg`.
fn load_model(
    dir: &Path,
    model_cfg: &ModelConfig,
    vars: &VarMap,
    key: &'static str,
) -> Result<(), TrainError> {
    let saved: ModelConfig = checkpoint::read_config(dir)?;
    if &saved != model_cfg {
        let why = format!("{}: holds another model than this run's [model]", dir.display());
        return Err(TrainError::Config(frnet::config_error::ConfigError::key(key, why)));
    }
    Ok(checkpoint::load_weights(dir, vars)?)
}

impl TrainStep for MeanTeacherStep {
    fn info(&self) -> RunInfo {
        RunInfo {
            kind: "mean_teacher",
            mixer: Some(self.semi.mixer.name()),
            labeled: self.labeled.len(),
            unlabeled: self.unlabeled.len(),
            parameters: frnet::params::count_parameters(&self.student_vars).total,
        }
    }

    fn step(&mut self, step: u64, lr: f64) -> Result<StepStats, TrainError> {
        self.train_step(step, lr)
    }

    fn eval_models(&self) -> Vec<(&'static str, &Frnet)> {
        let mut models = vec![("teacher", &self.teacher)];
        if self.semi.eval_student {
            models.push(("student", &self.student_eval));
        }
        models
    }

    fn save(&self, dir: &Path, meta: &CheckpointMeta) -> Result<(), TrainError> {
        let student = [(STUDENT_FILE, &self.student_vars)];
        let opt = Some(&self.optimizer);
        Ok(checkpoint::save_checkpoint_with(dir, &self.teacher_vars, &student, &self.model_cfg, opt, meta)?)
    }

    fn restore(&mut self, dir: &Path) -> Result<(), TrainError> {
        checkpoint::load_weights(dir, &self.teacher_vars)?;
        checkpoint::load_weights_from(dir, STUDENT_FILE, &self.student_vars)?;
        checkpoint::load_optimizer(dir, &mut self.optimizer)?;
        Ok(())
    }

    fn replay_pipelines(&self) -> Vec<(&'static str, mixing::PipelineConfig)> {
        vec![
            ("labeled", frnet::train::plans::replay_pipeline(&self.pipeline, self.budget)),
            ("unlabeled", frnet::train::plans::replay_pipeline(&self.view, self.budget)),
        ]
    }

    /// The student's graphs over the labeled batch, the mixed pairs (two scans per unlabeled
    /// scan) and the unlabeled batch are alive together at the backward; the teacher's weights
    /// ride along (its forwards keep no graph).
    fn step_memory(&self) -> StepMemory {
        let largest = memory_check::largest_scan(&[&self.labeled, &self.unlabeled]);
        let points = memory_check::step_points(largest, self.budget);
        let unlabeled = self.lp.batch_size * self.semi.unlabeled_ratio;
        let (b, scans) = (self.lp.batch_size, self.lp.batch_size + 3 * unlabeled);
        let mut need = StepMemory::holding(&self.model_cfg, b, scans, points);
        need.estimate = need.estimate.with_teacher();
        need
    }

    /// The burn-in's student and optimiser continue; the teacher starts as a full copy of it.
    fn continue_from(&mut self, dir: &Path) -> Result<(), TrainError> {
        load_model(dir, &self.model_cfg, &self.student_vars, "semi.burn_in")?;
        checkpoint::load_optimizer(dir, &mut self.optimizer)?;
        copy_weights(&self.teacher_vars, &self.student_vars).map_err(config("teacher"))
    }
}
