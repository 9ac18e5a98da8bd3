//! A whole run of a run file: the label split, the step it trains with (frnet's supervised step
//! for `mixer = none`, else the mean teacher) and frnet's loop around it. `experiments train`
//! and every grid cell run through here, so one setting writes one set of files.

use std::path::{Path, PathBuf};

use frnet::config_error::ConfigError;
use frnet::data::Split;
use frnet::model::{Frnet, ModelConfig};
use frnet::train::memory_check::{self, StepMemory};
use frnet::train::{Observer, RunOutcome, ScanSet, SupervisedStep, TrainError, TrainLoop, TrainStep};

use crate::mean_teacher::MeanTeacherStep;
use crate::split::{LabelSplit, LABELED_FILE};
use crate::{MixerKind, SemiError, SemiRunConfig};

/// A run in progress.
pub struct SemiRun {
    /// The resolved run file (what `config.toml` holds).
    pub cfg: SemiRunConfig,
    pub model_cfg: ModelConfig,
    pub split: LabelSplit,
    /// Where the split's list files live (`output/split` unless `semi.split_dir`).
    pub split_dir: PathBuf,
    /// Whether the split was read from `split_dir` (then it is not written again).
    split_read: bool,
    train: ScanSet,
    steps: Box<dyn TrainStep>,
    pub train_loop: TrainLoop,
}

impl SemiRun {
    /// Checks `cfg`, lists the data, draws (or reads) the split and builds the step.
    pub fn new(cfg: SemiRunConfig) -> Result<Self, SemiError> {
        let cfg = cfg.resolved().map_err(SemiError::Config)?;
        cfg.validate().map_err(SemiError::Config)?;
        let semi = cfg.semi.clone().unwrap_or_default();
        semi.validate().map_err(SemiError::Config)?;
        if semi.burn_in >= cfg.train.steps && semi.burn_in > 0 {
            let why = format!("{} is not below loop.steps = {}", semi.burn_in, cfg.train.steps);
            return Err(SemiError::Config(ConfigError::key("semi.burn_in", why)));
        }
        let kind = cfg.kind().map_err(SemiError::Config)?;
        let model_cfg = cfg.model.build(kind).map_err(SemiError::Config)?;
        let data = cfg.dataset.data_config().map_err(SemiError::Config)?;
        let train = ScanSet::open(&data, Split::Train).map_err(TrainError::from)?;
        let split_dir = semi.split_dir.clone().unwrap_or_else(|| cfg.output.join("split"));
        let split_read = semi.split_dir.is_some() && split_dir.join(LABELED_FILE).is_file();
        let split = if split_read {
            LabelSplit::read(&split_dir, &train)?
        } else {
            LabelSplit::uniform(train.len(), semi.fraction, semi.split_seed)?
        };
        let labeled = split.labeled_set(&train);
        if labeled.is_empty() || !labeled.labelled() {
            let why = format!("the labeled split needs scans with labels (under {})", data.root.display());
            return Err(SemiError::Config(ConfigError::key("semi", why)));
        }
        let steps: Box<dyn TrainStep> = if semi.mixer == MixerKind::None {
            Box::new(SupervisedStep::new(&cfg, &model_cfg, labeled)?)
        } else {
            Self::check_semi(&cfg, &model_cfg, &split, split_read, &split_dir)?;
            let unlabeled = if semi.pseudo_truth {
                split.unlabeled_set_with_truth(&train)
            } else {
                split.unlabeled_set(&train)
            };
            Box::new(MeanTeacherStep::new(&cfg, &model_cfg, labeled, unlabeled)?)
        };
        let val = if semi.mixer == MixerKind::None {
            frnet::train::open_val(&cfg)?
        } else {
            let val = ScanSet::open(&data, Split::Val).map_err(TrainError::from)?;
            if val.is_empty() || !val.labelled() {
                let why = "the validation split needs scans with labels";
                return Err(SemiError::Config(ConfigError::key("dataset", why)));
            }
            Some(val)
        };
        let train_loop = TrainLoop::new(&cfg, &model_cfg, val)?;
        Ok(Self { cfg, model_cfg, split, split_dir, split_read, train, steps, train_loop })
    }

    /// What a mean teacher needs beyond a supervised run: unlabeled scans and a point head.
    fn check_semi(
        cfg: &SemiRunConfig,
        model_cfg: &ModelConfig,
        split: &LabelSplit,
        split_read: bool,
        split_dir: &Path,
    ) -> Result<(), SemiError> {
        let semi = cfg.semi.clone().unwrap_or_default();
        if split.unlabeled.is_empty() {
            let (key, value) = if split_read {
                ("semi.split_dir", split_dir.display().to_string())
            } else {
                ("semi.fraction", semi.fraction.to_string())
            };
            let why = format!("{value} leaves no unlabeled scans for mixer {}", semi.mixer.name());
            return Err(SemiError::Config(ConfigError::key(key, why)));
        }
        if model_cfg.predicts_pixels() {
            let why = format!(
                "{} has no point head to pseudo-label with (semi.mixer = {})",
                cfg.model.preset,
                semi.mixer.name()
            );
            return Err(SemiError::Config(ConfigError::key("model.preset", why)));
        }
        Ok(())
    }

    /// Optimiser steps done.
    pub fn step(&self) -> u64 {
        self.train_loop.step
    }

    /// Continues from checkpoint `dir` (see [`TrainLoop::resume`]).
    pub fn resume(&mut self, dir: &Path) -> Result<(), SemiError> {
        Ok(self.train_loop.resume(self.steps.as_mut(), dir)?)
    }

    /// The evaluated model (the teacher; the student of a supervised run), detached.
    pub fn eval_model(&self) -> &Frnet {
        self.steps.eval_models()[0].1
    }

    /// The step's estimated peak of `cfg` (resolved) without building the run, for a dry run:
    /// the training split's largest scan when the data is there, else the dataset's default.
    pub fn planned_memory(cfg: &SemiRunConfig, model_cfg: &ModelConfig) -> Result<StepMemory, SemiError> {
        let kind = cfg.kind()?;
        let data = cfg.dataset.data_config()?;
        let largest = match ScanSet::open(&data, Split::Train) {
            Ok(set) if !set.is_empty() => memory_check::largest_scan(&[&set]),
            _ => memory_check::default_scan_points(kind),
        };
        let points = memory_check::step_points(largest, cfg.dataset.budget());
        let b = cfg.train.batch_size;
        Ok(match cfg.semi.as_ref().filter(|s| s.mixer != MixerKind::None) {
            Some(semi) => {
                let mut need = StepMemory::holding(model_cfg, b, b + 3 * b * semi.unlabeled_ratio, points);
                need.estimate = need.estimate.with_teacher();
                need
            }
            None => StepMemory::of(model_cfg, b, points),
        })
    }

    /// Refuses the run when its step's estimated peak exceeds the memory limit
    /// ([`TrainLoop::check_memory`]); [`Self::run`] checks first, before any burn-in.
    pub fn check_memory(&self) -> Result<(), SemiError> {
        Ok(self.train_loop.check_memory(self.steps.as_ref())?)
    }

    /// Writes the split lists (unless they were read), takes the burn-in (from the cache or
    /// trained now) when the run starts before its end, and trains to the configured end.
    pub fn run(&mut self, obs: &mut dyn Observer) -> Result<RunOutcome, SemiError> {
        self.check_memory()?;
        if !self.split_read {
            self.split.write(&self.split_dir, &self.train)?;
        }
        let burn_in = self.cfg.semi.as_ref().map_or(0, |s| s.burn_in);
        if self.train_loop.step < burn_in {
            let dir = crate::burn_in::ensure(&self.cfg, &self.split.labeled_text(&self.train), obs)?;
            self.steps.continue_from(&dir)?;
            self.train_loop.start_at(burn_in);
        }
        Ok(self.train_loop.run(self.steps.as_mut(), obs)?)
    }
}
