//! The run file (TOML): one document for every training run, supervised or semi-supervised,
//! alone (`experiments train FILE`) or as a grid's cell (`experiments run FILE`). Its sections
//! are nested as burn's configs are; the resolved document is saved beside the run before
//! training starts.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use super::{Budget, BudgetAt, DatasetSpec};
use crate::config_error::ConfigError;
use crate::data::DatasetKind;
use crate::eval::EvalCorrupt;
use crate::loss::CeReduction;
use crate::model::ModelConfig;
use crate::optim::{AdamWConfig, OneCycleConfig};
use mixing::corrupt::Robo3dSet;

/// Where the scans come from: `[dataset]` resolved ([`DatasetSpec::data_config`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DataConfig {
    pub dataset: DatasetKind,
    /// Dataset root (`sequences/` below it for the KITTI layout, the list file's base for nuScenes).
    pub root: PathBuf,
    /// Training sequences; default: the dataset's train split. A synthetic benchmark written by
    /// `experiments synth` has sequences 00, 01, … and no official split, so name them here.
    #[serde(default)]
    pub train_sequences: Option<Vec<String>>,
    /// Validation sequences; default: the dataset's val split.
    #[serde(default)]
    pub val_sequences: Option<Vec<String>>,
    /// Use at most this many training / validation scans (evenly spaced), for quick runs.
    #[serde(default)]
    pub max_train_scans: Option<usize>,
    #[serde(default)]
    pub max_val_scans: Option<usize>,
    /// Randomly keep at most this many points of every training scan before augmentation (our
    /// CPU-scale measure; the authors' first version kept 90 % with PointSample). Evaluation
    /// always sees every point.
    #[serde(default)]
    pub max_points: Option<usize>,
}

/// The model: a preset by name for the dataset, with optional field overrides (any
/// [`ModelConfig`] key, e.g. `point_fusion = false` for a Tab. 4 row).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelSpec {
    pub preset: String,
    #[serde(default)]
    pub overrides: toml::Table,
}

/// Loss weights (design §4).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LossConfig {
    /// Point-wise CE on the main head: 1.0.
    pub point_ce: f64,
    /// Per auxiliary head: CE 1.0, Lovász 1.5, boundary 1.0.
    pub frustum_ce: f64,
    pub lovasz: f64,
    pub boundary: f64,
    /// The authors' CE divides by all elements, ignored ones included (mmdet avg_non_ignore=False).
    pub ce_reduction: CeReduction,
}

impl Default for LossConfig {
    fn default() -> Self {
        Self {
            point_ce: 1.0,
            frustum_ce: 1.0,
            lovasz: 1.5,
            boundary: 1.0,
            ce_reduction: CeReduction::AllElements,
        }
    }
}

/// Which augmentation pipeline runs on every training scan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AugmentConfig {
    /// `authors-train` (design §5, with FrustumMix on the model's grid), `global` (the
    /// mean-teacher's global view of design §11: flip, rotate ±45°, scale, translate), `none`, or
    /// a path to a mixing pipeline TOML file.
    pub train: String,
    /// RangeInterpolation at training and test time (Tab. 4 "RI"); with the presets it is the
    /// pipeline's last step.
    pub range_interp: bool,
    /// The RangeInterpolation grid of the presets and of validation, instead of the dataset's
    /// (see [`super::test_interp_for`]): lets a synthetic sensor written in the KITTI layout
    /// interpolate on its own field of view.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub interp_grid: Option<mixing::GridSpec>,
    /// RangeInterpolation's window at training and test time (Tab. 7; the authors' `1x3`).
    #[serde(default = "default_window")]
    pub interp_window: mixing::Window,
    /// The mixing step of `authors-train` (Fig. 9b/c): `frustum_mix` (the authors'),
    /// `laser_mix` (over the model grid's pitch range), `polar_mix`, or `none`.
    #[serde(default = "default_mixer")]
    pub mixer: String,
    /// Robo3D corruptions as training steps (`{ corruption = "fog", level = "moderate", p = 0.5 }`
    /// or a list), each before the closing RangeInterpolation ([`super::CorruptAug`]).
    #[serde(
        default,
        deserialize_with = "super::corrupt_aug::one_or_many",
        skip_serializing_if = "Vec::is_empty"
    )]
    pub corrupt: Vec<super::CorruptAug>,
}

fn default_window() -> mixing::Window {
    mixing::Window::W1x3
}

fn default_mixer() -> String {
    "frustum_mix".into()
}

impl Default for AugmentConfig {
    fn default() -> Self {
        Self {
            train: "authors-train".into(),
            range_interp: true,
            interp_grid: None,
            interp_window: default_window(),
            mixer: default_mixer(),
            corrupt: Vec::new(),
        }
    }
}

/// The loop itself.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LoopConfig {
    /// Optimiser steps (the authors: 50 000 for SemanticKITTI at batch 16).
    pub steps: u64,
    /// Scans per step (the authors: 4 per GPU).
    pub batch_size: usize,
    pub seed: u64,
    /// Validate (and checkpoint `best`) every this many steps, and at the end; 0 = only at the end.
    pub val_every: u64,
    /// Write the `last` checkpoint every this many steps; 0 = only at validation and the end.
    pub checkpoint_every: u64,
    /// Also keep a `step-NNNNNN` checkpoint every this many steps; 0 = none.
    pub keep_every: u64,
    /// Clip the global gradient norm; the authors do not.
    pub grad_clip: Option<f64>,
    /// Log a step event every this many steps.
    pub log_every: u64,
    /// The memory a step may use, in GiB, instead of what the machine has available
    /// ([`super::memory_check`]): a run whose estimated step needs more is refused.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub memory_limit_gib: Option<f64>,
    /// Check the step's estimated memory before the run starts (false: train regardless).
    #[serde(skip_serializing_if = "is_true")]
    pub memory_check: bool,
}

fn is_true(b: &bool) -> bool {
    *b
}

impl Default for LoopConfig {
    fn default() -> Self {
        Self {
            steps: 1000,
            batch_size: 2,
            seed: 0,
            val_every: 0,
            checkpoint_every: 0,
            keep_every: 0,
            grad_clip: None,
            log_every: 10,
            memory_limit_gib: None,
            memory_check: true,
        }
    }
}

/// Evaluation options shared by validation and `experiments eval`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EvalConfig {
    /// Test-time augmentation (Tab. 4 "TTA"): 4 flips, each with a random rotation/scale/shift.
    pub tta: bool,
    /// KNN post-processing for per-pixel models (RangeNet++ defaults).
    pub knn: crate::knn::KnnConfig,
    /// Seed of the TTA views' random rotation / scale / translation, and of `max_points`' draw.
    pub seed: u64,
    /// Score at most this many random points of each validation scan, e.g. `dataset.max_points`:
    /// a model trained on a point budget then meets the density it learned on. Unset, the
    /// sensor's full scans, as the paper validates (it also trains on them).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_points: Option<usize>,
    /// Where `max_points` cuts a validation scan, as `dataset.max_points_at` cuts a training
    /// one: `input` (default) before test-time RangeInterpolation, `output` after it (the
    /// interpolation then fills the sensor's holes, not the subsampling's, and created points
    /// share the budget). Only the measured points among those kept are scored.
    #[serde(skip_serializing_if = "BudgetAt::is_input")]
    pub max_points_at: BudgetAt,
    /// Score every validation scan under one Robo3D corruption and level (Robo3D's protocol
    /// on the run's own validation split; `[robustness]` in a grid makes one per pair).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub corrupt: Option<EvalCorrupt>,
}

impl EvalConfig {
    /// `max_points` and `max_points_at`.
    pub fn budget(&self) -> Budget {
        Budget { max_points: self.max_points, at: self.max_points_at }
    }

    /// Checks the keys; errors name them under `key` (`eval`, `extra_eval.fog/heavy`).
    pub fn validate(&self, key: &str) -> Result<(), ConfigError> {
        self.knn.validate().map_err(|e| ConfigError::key(format!("{key}.knn"), e))?;
        if self.max_points == Some(0) {
            return Err(ConfigError::key(format!("{key}.max_points"), "must be at least 1"));
        }
        Ok(())
    }

    /// The corruption's sensor set to `set` unless the file names one.
    pub fn with_robo3d_set(mut self, set: Robo3dSet) -> Self {
        if let Some(c) = self.corrupt.as_mut() {
            c.dataset.get_or_insert(set);
        }
        self
    }
}

/// The extension slot of a run file for crates above frnet: `semi` puts its `[semi]` table
/// here (`TrainConfig<semi::SemiConfig>`); frnet alone accepts none.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoSemi {}

/// A whole run: `experiments train FILE.toml`, and every cell of a grid (a grid file is this
/// document plus the grid's own keys).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig<S = NoSemi> {
    /// Run directory: `config.toml`, `events.jsonl`, `checkpoints/{last,best}`.
    pub output: PathBuf,
    pub dataset: DatasetSpec,
    pub model: ModelSpec,
    #[serde(default)]
    pub loss: LossConfig,
    #[serde(default)]
    pub optimizer: AdamWConfig,
    #[serde(default)]
    pub schedule: OneCycleConfig,
    #[serde(default)]
    pub augment: AugmentConfig,
    #[serde(default, rename = "loop")]
    pub train: LoopConfig,
    #[serde(default)]
    pub eval: EvalConfig,
    /// `[semi]`: the mean-teacher settings (absent: supervised).
    #[serde(default = "Option::default", skip_serializing_if = "Option::is_none")]
    pub semi: Option<S>,
}

impl ModelSpec {
    /// The preset with the overrides applied; errors name the bad key.
    pub fn build(&self, dataset: DatasetKind) -> Result<ModelConfig, ConfigError> {
        let base = ModelConfig::preset(&self.preset, dataset).ok_or_else(|| {
            let names = ModelConfig::PRESETS.join(", ");
            ConfigError::key(
                "model.preset",
                format!("unknown preset '{}' (expected one of {names})", self.preset),
            )
        })?;
        let mut table = toml::Table::try_from(&base).map_err(|e| ConfigError::key("model", e))?;
        merge_overrides(&mut table, &self.overrides, "model.overrides")?;
        let cfg: ModelConfig = toml::Value::Table(table)
            .try_into()
            .map_err(|e: toml::de::Error| ConfigError::key("model.overrides", e.message()))?;
        cfg.validate()?;
        Ok(cfg)
    }
}

/// Writes `over` into `base` key by key; a table merges into the table it replaces (so
/// `grid.width = 256` keeps the grid's other fields). Every key must already exist in `base`.
fn merge_overrides(base: &mut toml::Table, over: &toml::Table, path: &str) -> Result<(), ConfigError> {
    for (key, value) in over {
        let here = format!("{path}.{key}");
        match (base.get_mut(key), value) {
            (None, _) => return Err(ConfigError::key(here, "not a model field")),
            (Some(toml::Value::Table(inner)), toml::Value::Table(sub)) => merge_overrides(inner, sub, &here)?,
            (Some(slot), _) => *slot = value.clone(),
        }
    }
    Ok(())
}

/// A TOML error of file `origin` as `FILE: line L: message` (the line where toml has one).
pub fn toml_error(origin: &str, src: &str, e: &toml::de::Error) -> ConfigError {
    let message = match e.span() {
        Some(span) => {
            let line = src[..span.start.min(src.len())].matches('\n').count() + 1;
            format!("line {line}: {}", e.message().trim())
        }
        None => e.message().trim().to_string(),
    };
    ConfigError::toml(&message).within(origin)
}

impl<S: serde::de::DeserializeOwned> TrainConfig<S> {
    /// Parses and validates a TOML text; `origin` names the file in messages.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, ConfigError> {
        let cfg: Self = toml::from_str(text).map_err(|e| toml_error(origin, text, &e))?;
        cfg.validate().map_err(|e| e.within(origin))?;
        Ok(cfg)
    }
}

impl<S> TrainConfig<S> {
    /// The dataset kind of `[dataset]`.
    pub fn kind(&self) -> Result<DatasetKind, ConfigError> {
        self.dataset.kind()
    }

    /// The document with the sensor of a synthetic non-KITTI profile filled in (unless the file
    /// sets them; [`crate::data::DatasetProfile::apply_to_run`]): its fov in the model grid, and
    /// RangeInterpolation on its own beams and fov. Synthetic data is written in the KITTI
    /// layout, so without this the dataset kind's sensor would be used.
    pub fn resolved(mut self) -> Result<Self, ConfigError> {
        if let Some(p) = self.dataset.synthetic {
            crate::data::DatasetProfile::synthetic(p).apply_to_run(&mut self.model, &mut self.augment)?;
        }
        // Corruptions follow the sensor, which the dataset kind alone does not tell.
        let set = self.dataset.robo3d_set();
        for c in &mut self.augment.corrupt {
            c.dataset.get_or_insert(set);
        }
        self.eval = self.eval.with_robo3d_set(set);
        Ok(self)
    }

    pub fn validate(&self) -> Result<(), ConfigError> {
        self.dataset.data_config()?;
        self.model.build(self.kind()?)?;
        self.optimizer.validate().map_err(|e| ConfigError::key("optimizer", e))?;
        self.schedule.validate().map_err(|e| ConfigError::key("schedule", e))?;
        self.eval.validate("eval")?;
        for (i, c) in self.augment.corrupt.iter().enumerate() {
            c.validate(&format!("augment.corrupt[{i}]"))?;
        }
        if !["frustum_mix", "laser_mix", "polar_mix", "none"].contains(&self.augment.mixer.as_str()) {
            let why = format!(
                "unknown mixer '{}' (expected frustum_mix, laser_mix, polar_mix or none)",
                self.augment.mixer
            );
            return Err(ConfigError::key("augment.mixer", why));
        }
        if self.train.steps == 0 {
            return Err(ConfigError::key("loop.steps", "must be at least 1"));
        }
        if self.train.batch_size == 0 {
            return Err(ConfigError::key("loop.batch_size", "must be at least 1"));
        }
        if let Some(g) = self.train.memory_limit_gib {
            if !(g.is_finite() && g > 0.0) {
                return Err(ConfigError::key(
                    "loop.memory_limit_gib",
                    format!("{g} is not a positive size in GiB"),
                ));
            }
        }
        if let Some(c) = self.train.grad_clip {
            if c.is_nan() || c <= 0.0 {
                return Err(ConfigError::key("loop.grad_clip", format!("{c} is not a positive norm")));
            }
        }
        for (k, w) in [
            ("point_ce", self.loss.point_ce),
            ("frustum_ce", self.loss.frustum_ce),
            ("lovasz", self.loss.lovasz),
            ("boundary", self.loss.boundary),
        ] {
            if !w.is_finite() || w < 0.0 {
                return Err(ConfigError::key(
                    format!("loss.{k}"),
                    format!("{w} is not a finite non-negative weight"),
                ));
            }
        }
        Ok(())
    }
}
