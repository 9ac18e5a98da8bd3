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
    /// A mean teacher without mixing (LaserMix's "MT" row): the "mixed" scans are the labeled
    /// and the pseudo-labeled scan themselves, so the mixed term is self-training on the
    /// teacher's pseudo-labels; `mix_weight = 0` leaves the consistency term alone.
    Identity,
    FrustumMix,
    LaserMix,
    PolarMix,
}

impl MixerKind {
    pub const NAMES: [&'static str; 5] = ["none", "identity", "frustum_mix", "laser_mix", "polar_mix"];

    pub fn name(self) -> &'static str {
        match self {
            Self::None => "none",
            Self::Identity => "identity",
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
    /// Read the unlabeled scans' label files where they exist (synthetic data, a split of a
    /// labeled set) for the pseudo-label precision and recall of the step events: a diagnostic
    /// only, the labels never reach a scan or a loss.
    pub pseudo_truth: bool,
    /// LaserMix's choices of the number of pitch bands: `[4, 5, 6, 7, 8]` as in its Cylinder3D
    /// config (where the other defaults come from); its MinkUNet config uses `[3, 4, 5, 6]`.
    pub laser_mix_bands: Vec<usize>,
    /// Supervised steps on the labeled split before the mean teacher starts (0: none, the
    /// paper). They are the first `burn_in` of `loop.steps` (one learning-rate schedule over
    /// the whole run), cached per split, seed, model and settings and shared by every mixer and
    /// by Sup.-only; the teacher starts as the burned-in student.
    pub burn_in: u64,
    /// Where burn-ins are cached (default `output/burn_in`; a grid shares `<grid>/burn_in`).
    pub burn_in_cache: Option<PathBuf>,
    /// Steps of the sigmoid ramp-up `exp(−5 (1 − t/R)²)` of the consistency weight, counted
    /// from the teacher's start (0: full weight from the start, the paper).
    pub consistency_ramp: u64,
    /// EMA warm-up: the student's share is `max(1/(t + 1), ema_momentum)` at teacher step t
    /// (Tarvainen & Valpola's `α_t = min(1 − 1/(t + 1), α)`); off in the paper.
    pub ema_warmup: bool,
    /// Threshold at the teacher's start, moved linearly to `threshold` over `threshold_ramp`
    /// steps (unset: `threshold` throughout, the paper).
    pub threshold_start: Option<f32>,
    pub threshold_ramp: u64,
    /// Start the student from this checkpoint's `model.safetensors` (a supervised run's model),
    /// with a fresh optimiser, instead of the seeded initialisation.
    pub init_student: Option<PathBuf>,
    /// Start the teacher from this checkpoint's `model.safetensors` (default: a copy of the
    /// student).
    pub init_teacher: Option<PathBuf>,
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
            pseudo_truth: true,
            laser_mix_bands: vec![4, 5, 6, 7, 8],
            burn_in: 0,
            burn_in_cache: None,
            consistency_ramp: 0,
            ema_warmup: false,
            threshold_start: None,
            threshold_ramp: 0,
            init_student: None,
            init_teacher: None,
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
        if let Some(t) = self.threshold_start.filter(|t| !(0.0..=1.0).contains(t)) {
            return Err(ConfigError::key("semi.threshold_start", format!("{t} is not in [0, 1]")));
        }
        if self.laser_mix_bands.is_empty() || self.laser_mix_bands.contains(&0) {
            let why = format!("{:?} must be non-empty band counts of at least 1", self.laser_mix_bands);
            return Err(ConfigError::key("semi.laser_mix_bands", why));
        }
        if self.burn_in > 0 && (self.init_student.is_some() || self.init_teacher.is_some()) {
            let why = "a burn-in starts from the seeded initialisation: drop init_student/init_teacher";
            return Err(ConfigError::key("semi.burn_in", why));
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
