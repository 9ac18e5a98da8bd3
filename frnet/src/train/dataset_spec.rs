//! `[dataset]` of a run file: a synthetic profile generated on first use, or a real dataset's
//! root and format; resolved into the scan lists' [`DataConfig`].

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use super::DataConfig;
use crate::config_error::ConfigError;
use crate::data::DatasetKind;
use crate::synth::{Profile, SynthConfig};

/// `[dataset]`: `synthetic = "kitti64"` (or nuscenes32, poss40) with its generator's keys, or
/// `root` + `format` for a real dataset; the split and subsampling keys apply to both.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetSpec {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub synthetic: Option<Profile>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scribble: Option<bool>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sequences: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scans_per_sequence: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub synth_seed: Option<u64>,
    /// The synthetic datasets' cache folder (default `data/synth`, relative to the working folder).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cache: Option<PathBuf>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub root: Option<PathBuf>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub format: Option<DatasetKind>,
    /// Training sequences; default: the dataset's train split (synthetic: all but the last).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub train_sequences: Option<Vec<String>>,
    /// Validation sequences; default: the dataset's val split (synthetic: the last).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub val_sequences: Option<Vec<String>>,
    /// Use at most this many training / validation scans (evenly spaced); 0 or absent: all.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_train_scans: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_val_scans: Option<usize>,
    /// Randomly keep at most this many points of every training scan before augmentation (our
    /// CPU-scale measure; the authors' first version kept 90 % with PointSample). Evaluation
    /// always sees every point.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_points: Option<usize>,
    /// Where `max_points` cuts a training scan: `input` (default) or `output` of the pipeline.
    #[serde(default, skip_serializing_if = "BudgetAt::is_input")]
    pub max_points_at: BudgetAt,
}

/// Where the point budget cuts a training scan. `input` (the default, and the protocol of every
/// result committed before it existed): each scan and mixing partner is subsampled first, so
/// every augmentation sees a scan at a fraction of the sensor's density, and RangeInterpolation
/// fills the holes the subsampling made (Tab. 7 in the README measures how that changes it).
/// `output`: the pipeline runs on full scans, as the authors train, and the budget then keeps
/// a uniform share of its output, original and created points alike.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BudgetAt {
    #[default]
    Input,
    Output,
}

impl BudgetAt {
    pub fn is_input(&self) -> bool {
        *self == BudgetAt::Input
    }
}

/// A training scan's point budget and where it applies.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Budget {
    pub max_points: Option<usize>,
    pub at: BudgetAt,
}

impl Budget {
    /// The budget applied before the pipeline (to the scan and its mixing partners).
    pub fn input(&self) -> Option<usize> {
        self.max_points.filter(|_| self.at == BudgetAt::Input)
    }

    /// The budget applied to the pipeline's output.
    pub fn output(&self) -> Option<usize> {
        self.max_points.filter(|_| self.at == BudgetAt::Output)
    }
}

/// A synthetic dataset and the cache folder it lives in.
#[derive(Debug, Clone, PartialEq)]
pub struct SynthSource {
    pub cfg: SynthConfig,
    pub dir: PathBuf,
}

impl DatasetSpec {
    /// `max_points` and `max_points_at`.
    pub fn budget(&self) -> Budget {
        Budget { max_points: self.max_points, at: self.max_points_at }
    }

    /// The synthetic dataset, `None` for real data; errors name the key.
    pub fn synth(&self) -> Result<Option<SynthSource>, ConfigError> {
        let Some(profile) = self.synthetic else { return Ok(None) };
        if self.root.is_some() {
            return Err(ConfigError::key(
                "dataset.root",
                "not allowed with dataset.synthetic (give one of them)",
            ));
        }
        if self.format.is_some() {
            let why = "not allowed with dataset.synthetic (scribble = true selects scribblekitti)";
            return Err(ConfigError::key("dataset.format", why));
        }
        let cfg = SynthConfig {
            profile,
            sequences: self.sequences.unwrap_or(6),
            scans_per_sequence: self.scans_per_sequence.unwrap_or(40),
            seed: self.synth_seed.unwrap_or(0),
            scribble: self.scribble.unwrap_or(false),
            first_sequence: 0,
        };
        cfg.validate().map_err(|e| ConfigError::key("dataset", e))?;
        let name = format!(
            "{}-{}x{}-s{}{}",
            profile.name(),
            cfg.sequences,
            cfg.scans_per_sequence,
            cfg.seed,
            if cfg.scribble { "-scribble" } else { "" }
        );
        let dir = self.cache.clone().unwrap_or_else(|| PathBuf::from("data/synth")).join(name);
        Ok(Some(SynthSource { cfg, dir }))
    }

    /// The dataset kind the scans are read as (synthetic data is written in the KITTI layout).
    pub fn kind(&self) -> Result<DatasetKind, ConfigError> {
        match (self.synthetic, self.format) {
            (Some(_), _) if self.scribble == Some(true) => Ok(DatasetKind::ScribbleKitti),
            (Some(_), _) => Ok(DatasetKind::SemanticKitti),
            (None, Some(kind)) => Ok(kind),
            (None, None) => Err(ConfigError::key(
                "dataset.format",
                "required with dataset.root (semantickitti, scribblekitti, semanticposs or nuscenes)",
            )),
        }
    }

    /// Robo3D's benchmark whose sensor and parameters fit these scans: nuScenes-C for nuScenes
    /// and the synthetic 32-beam nuscenes32 (written with KITTI labels), else SemanticKITTI-C.
    pub fn robo3d_set(&self) -> mixing::corrupt::Robo3dSet {
        match (self.synthetic, self.format) {
            (Some(Profile::Nuscenes32), _) => mixing::corrupt::Robo3dSet::Nuscenes,
            (Some(_), _) => mixing::corrupt::Robo3dSet::Semantickitti,
            (None, Some(kind)) => crate::eval::corrupted::robo3d_set(kind),
            (None, None) => mixing::corrupt::Robo3dSet::Semantickitti,
        }
    }

    /// The scan lists' configuration of this dataset.
    pub fn data_config(&self) -> Result<DataConfig, ConfigError> {
        let nonzero = |n: Option<usize>| n.filter(|&n| n > 0);
        let (root, train, val) = match self.synth()? {
            Some(s) => {
                let all: Vec<String> = s.cfg.sequence_ids().map(|i| format!("{i:02}")).collect();
                let (train, val) = match all.split_last() {
                    Some((last, rest)) if !rest.is_empty() => (rest.to_vec(), vec![last.clone()]),
                    _ => (all.clone(), all.clone()),
                };
                (s.dir, Some(train), Some(val))
            }
            None => {
                for (key, set) in [
                    ("scribble", self.scribble.is_some()),
                    ("sequences", self.sequences.is_some()),
                    ("scans_per_sequence", self.scans_per_sequence.is_some()),
                    ("synth_seed", self.synth_seed.is_some()),
                    ("cache", self.cache.is_some()),
                ] {
                    if set {
                        let why = "a synthetic-dataset key, not allowed with dataset.root";
                        return Err(ConfigError::key(format!("dataset.{key}"), why));
                    }
                }
                let root = self.root.clone().ok_or_else(|| {
                    let why =
                        "needs `synthetic = \"kitti64\"` (or nuscenes32, poss40) or `root` and `format`";
                    ConfigError::key("dataset", why)
                })?;
                (root, None, None)
            }
        };
        if self.max_points == Some(0) {
            return Err(ConfigError::key("dataset.max_points", "must be at least 1"));
        }
        Ok(DataConfig {
            dataset: self.kind()?,
            root,
            train_sequences: self.train_sequences.clone().or(train),
            val_sequences: self.val_sequences.clone().or(val),
            max_train_scans: nonzero(self.max_train_scans),
            max_val_scans: nonzero(self.max_val_scans),
            max_points: self.max_points,
        })
    }

    /// `synthetic kitti64 6x40` / `semantickitti /data/kitti`.
    pub fn summary(&self) -> String {
        match self.synth() {
            Ok(Some(s)) => format!(
                "synthetic {} {}x{}{}",
                s.cfg.profile,
                s.cfg.sequences,
                s.cfg.scans_per_sequence,
                if s.cfg.scribble { " scribble" } else { "" }
            ),
            _ => format!(
                "{} {}",
                self.format.map_or("?", |k| k.name()),
                self.root.as_ref().map_or("?".into(), |r| r.display().to_string())
            ),
        }
    }
}
