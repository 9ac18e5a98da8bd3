//! The semi-supervised settings: `[semi]` of the run file (frnet's [`TrainConfig`] with this
//! section in its extension slot).

use std::path::PathBuf;

use frnet::config_error::ConfigError;
use frnet::train::TrainConfig;

use serde::{Deserialize, Serialize};

/// Which mixer builds the two mixed scans of every labeled/unlabeled pair.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MixerKind {
    /// Supervised-only baseline: the student trains on the labeled split alone, no teacher.
    None,
    FrustumMix,
    LaserMix,
    PolarMix,
}

impl MixerKind {
    pub const NAMES: [&'static str; 4] = ["none", "frustum_mix", "laser_mix", "polar_mix"];

    pub fn name(self) -> &'static str {
        match self {
            Self::None => "none",
            Self::FrustumMix => "frustum_mix",
            Self::LaserMix => "laser_mix",
            Self::PolarMix => "polar_mix",
        }
    }
}

/// Mean-teacher settings (design §11). The defaults are the authors' (LaserMix's Cylinder3D
/// config), with `mixer = none` and `fraction = 1`: plain supervised training.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SemiConfig {
    pub mixer: MixerKind,
    /// Share of the training scans that keep their labels, in (0, 1].
    pub fraction: f64,
    /// Seed of the uniform split (independent of the training seed, so seeds share a split).
    pub split_seed: u64,
    /// Unlabeled scans per labeled scan in a step (MultiSourceSampler source ratio 1:1).
    pub unlabeled_ratio: usize,
    /// Pseudo-labels whose teacher confidence is below this become ignore (`pseudo_thr`).
    pub threshold: f32,
    /// Weight of the MSE between student and teacher softmax.
    pub consistency_weight: f64,
    /// Weight of the loss on the mixed scans (`unsup_weight`).
    pub mix_weight: f64,
    /// Student share of the EMA: teacher ← (1 − m)·teacher + m·student (`momentum = 0.01`).
    pub ema_momentum: f64,
    /// Reuse a split folder (`labeled.txt`, `unlabeled.txt`) instead of sampling one.
    pub split_dir: Option<PathBuf>,
    /// Also validate the student (the teacher is always validated); off by default, as each
    /// validation costs a pass over the validation split.
    pub eval_student: bool,
}

impl Default for SemiConfig {
    fn default() -> Self {
        Self {
            mixer: MixerKind::None,
            fraction: 1.0,
            split_seed: 0,
            unlabeled_ratio: 1,
            threshold: 0.9,
            consistency_weight: 250.0,
            mix_weight: 1.0,
            ema_momentum: 0.01,
            split_dir: None,
            eval_student: false,
        }
    }
}

impl SemiConfig {
    /// Range checks; errors name the key (`semi.fraction: ...`).
    pub fn validate(&self) -> Result<(), ConfigError> {
        let f = self.fraction;
        if !(f > 0.0 && f <= 1.0) {
            return Err(ConfigError::key("semi.fraction", format!("{f} is not in (0, 1]")));
        }
        let t = self.threshold;
        if !(0.0..=1.0).contains(&t) {
            return Err(ConfigError::key("semi.threshold", format!("{t} is not in [0, 1]")));
        }
        for (key, w) in [("consistency_weight", self.consistency_weight), ("mix_weight", self.mix_weight)] {
            if !w.is_finite() || w < 0.0 {
                return Err(ConfigError::key(
                    format!("semi.{key}"),
                    format!("{w} is not a finite non-negative weight"),
                ));
            }
        }
        let m = self.ema_momentum;
        if !(0.0..=1.0).contains(&m) {
            return Err(ConfigError::key("semi.ema_momentum", format!("{m} is not in [0, 1]")));
        }
        if self.unlabeled_ratio == 0 {
            return Err(ConfigError::key("semi.unlabeled_ratio", "must be at least 1"));
        }
        Ok(())
    }
}

/// A run file with its `[semi]` section: the document `experiments train` and every grid cell
/// read (absent `[semi]`: supervised training on all labels).
pub type SemiRunConfig = TrainConfig<SemiConfig>;
