//! Robo3D's corruptions (Kong et al., ICCV 2023): the eight ways SemanticKITTI-C and
//! nuScenes-C degrade a clean validation scan, each at light / moderate / heavy, as ordinary
//! [`Transform`]s — a sample step draws a [`CorruptPlan`], an apply step replays it byte for
//! byte — so a corruption can build a benchmark (`experiments corrupt`) or be a training
//! augmentation inside a [`Pipeline`](crate::Pipeline).
//!
//! Parameters are Robo3D's generators' (`create/{semantickitti_c,nuscenes_c}/<type>/`,
//! datasets.md §5.2). Labels are raw ids, as the loaders return them: deleted points take their
//! labels with them, and points a corruption displaces into noise are relabelled with Robo3D's
//! ignore ids (21 fog / 22 snow / 23 crosstalk on KITTI, 41 / 42 / 43 on nuScenes), which the
//! label maps send to ignore.
//!
//! Deviations: the random draws are ChaCha8 streams from a plan's seed, not numpy's global
//! seed 1205, so the distributions are Robo3D's but the particular noise is not; nuScenes'
//! moderate / heavy crosstalk and motion blur are absent from Robo3D's code and are scaled here
//! by KITTI's ratios (see [`Params`]). The three physical models build what they need from
//! their equations: fog (Hahner et al. 2021) its lookup table ([`fog`]), snow (Hahner et al.
//! 2022) its snowflake discs ([`snow`]), wet ground (Bijelic) its laser-parameter fit from the
//! scan's own ground ([`wet_ground`]); each module lists what it simplifies.

mod beam_missing;
mod beams;
mod cross_sensor;
mod crosstalk;
pub mod fog;
mod incomplete_echo;
mod laser;
mod motion_blur;
pub mod snow;
#[cfg(test)]
mod tests;
#[cfg(test)]
mod weather_tests;
pub mod wet_ground;

use std::fmt;
use std::str::FromStr;

use rand::Rng;
use serde::{Deserialize, Serialize};

pub use beams::BeamRule;

use crate::error::{Error, Result};
use crate::op::{GridSpec, Transform};
use crate::scan::Scan;

/// The eight corruptions, in Robo3D's table order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Corruption {
    Fog,
    WetGround,
    Snow,
    MotionBlur,
    BeamMissing,
    Crosstalk,
    IncompleteEcho,
    CrossSensor,
}

impl Corruption {
    pub const ALL: [Corruption; 8] = [
        Corruption::Fog,
        Corruption::WetGround,
        Corruption::Snow,
        Corruption::MotionBlur,
        Corruption::BeamMissing,
        Corruption::Crosstalk,
        Corruption::IncompleteEcho,
        Corruption::CrossSensor,
    ];

    /// The folder name of Robo3D's layout (`fog`, `wet_ground`, …).
    pub fn name(self) -> &'static str {
        match self {
            Corruption::Fog => "fog",
            Corruption::WetGround => "wet_ground",
            Corruption::Snow => "snow",
            Corruption::MotionBlur => "motion_blur",
            Corruption::BeamMissing => "beam_missing",
            Corruption::Crosstalk => "crosstalk",
            Corruption::IncompleteEcho => "incomplete_echo",
            Corruption::CrossSensor => "cross_sensor",
        }
    }

    /// The position in [`Corruption::ALL`] (Robo3D's table order).
    pub fn index(self) -> usize {
        self as usize
    }
}

impl fmt::Display for Corruption {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Corruption {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        Corruption::ALL.into_iter().find(|c| c.name() == s).ok_or(Error::Invalid {
            key: "corruption",
            value: s.into(),
            reason: "expected fog, wet_ground, snow, motion_blur, beam_missing, crosstalk, incomplete_echo or cross_sensor",
        })
    }
}

/// Robo3D's three severities.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Level {
    Light,
    Moderate,
    Heavy,
}

impl Level {
    pub const ALL: [Level; 3] = [Level::Light, Level::Moderate, Level::Heavy];

    pub fn name(self) -> &'static str {
        match self {
            Level::Light => "light",
            Level::Moderate => "moderate",
            Level::Heavy => "heavy",
        }
    }

    /// 0, 1, 2: the index into a generator's per-severity lists.
    fn index(self) -> usize {
        self as usize
    }
}

impl fmt::Display for Level {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Level {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        Level::ALL.into_iter().find(|l| l.name() == s).ok_or(Error::Invalid {
            key: "level",
            value: s.into(),
            reason: "expected light, moderate or heavy",
        })
    }
}

/// Which of Robo3D's two benchmarks a corruption follows: its sensor (64 or 32 beams), its
/// parameters and its ignore label ids.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Robo3dSet {
    /// SemanticKITTI-C: HDL-64E, raw SemanticKITTI ids.
    #[default]
    Semantickitti,
    /// nuScenes-C: HDL-32E, raw nuScenes-lidarseg ids.
    Nuscenes,
}

impl Robo3dSet {
    /// The range grid the elevation-row beam rule projects on: one row per beam.
    pub fn beam_grid(self) -> GridSpec {
        match self {
            Robo3dSet::Semantickitti => {
                GridSpec { height: 64, width: 2048, fov_up_deg: 3.0, fov_down_deg: -25.0 }
            }
            Robo3dSet::Nuscenes => {
                GridSpec { height: 32, width: 1920, fov_up_deg: 10.0, fov_down_deg: -30.0 }
            }
        }
    }

    /// Robo3D's raw label for points moved into noise by fog, snow and crosstalk.
    pub fn noise_label(self, c: Corruption) -> u32 {
        let base = match self {
            Robo3dSet::Semantickitti => 20,
            Robo3dSet::Nuscenes => 40,
        };
        base + match c {
            Corruption::Snow => 2,
            Corruption::Crosstalk => 3,
            _ => 1,
        }
    }

    /// Robo3D's ground classes for wet ground and snow's noise floor, raw ids: SemanticKITTI
    /// lm 9–12 (road with lane-marking 60, parking, sidewalk, other-ground), nuScenes devkit
    /// 11–13 (driveable surface, other flat, sidewalk).
    pub fn ground_classes(self) -> Vec<u32> {
        match self {
            Robo3dSet::Semantickitti => vec![40, 60, 44, 48, 49],
            Robo3dSet::Nuscenes => vec![24, 25, 26],
        }
    }

    /// The full scale of the benchmark's stored intensity: KITTI remission in [0, 1], nuScenes
    /// 0..255.
    pub fn intensity_max(self) -> f32 {
        match self {
            Robo3dSet::Semantickitti => 1.0,
            Robo3dSet::Nuscenes => 255.0,
        }
    }

    /// Robo3D's vehicle classes for incomplete echo, as groups of raw ids (one group per
    /// training class): SemanticKITTI lm 1–5 (car, bicycle, motorcycle, truck, other-vehicle,
    /// with their moving-* ids), nuScenes devkit classes 2–6, 9, 10 (bicycle, bus, car,
    /// construction vehicle, motorcycle, trailer, truck).
    pub fn vehicle_classes(self) -> Vec<Vec<u32>> {
        match self {
            Robo3dSet::Semantickitti => {
                vec![vec![10, 252], vec![11], vec![15], vec![18, 258], vec![13, 16, 20, 256, 257, 259]]
            }
            Robo3dSet::Nuscenes => {
                vec![vec![14], vec![15, 16], vec![17], vec![18], vec![21], vec![22], vec![23]]
            }
        }
    }
}

/// One corruption at one severity for one benchmark: the operation's config.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Corrupt {
    pub corruption: Corruption,
    pub level: Level,
    #[serde(default)]
    pub dataset: Robo3dSet,
    /// The label of points moved into noise (fog, crosstalk); default Robo3D's raw id. A
    /// trainer that maps raw ids to training ids before its pipeline sets its ignore id here.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub noise_label: Option<u32>,
    /// Incomplete echo's vehicle classes as groups of labels; default Robo3D's raw-id groups
    /// ([`Robo3dSet::vehicle_classes`]). In training ids (SemanticKITTI): `[[0], [1], [2], [3], [4]]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vehicle_classes: Option<Vec<Vec<u32>>>,
    /// Wet ground's and snow's ground classes; default Robo3D's raw ids
    /// ([`Robo3dSet::ground_classes`]). In training ids (SemanticKITTI): `[8, 9, 10, 11]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ground_classes: Option<Vec<u32>>,
    /// Full scale of the scans' intensity, which snow and wet ground rescale to Robo3D's; default
    /// the benchmark's ([`Robo3dSet::intensity_max`]). A synthetic nuScenes-like scan with
    /// KITTI-style [0, 1] remission sets 1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub intensity_max: Option<f32>,
}

impl Default for Corrupt {
    fn default() -> Self {
        Self::new(Corruption::BeamMissing, Level::Moderate, Robo3dSet::Semantickitti)
    }
}

/// What a corruption drew; `apply` reads nothing else. Per-point noise is regenerated from
/// `seed` (ChaCha8 stream 0), so a plan stays a few bytes for any scan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "corruption", rename_all = "snake_case", deny_unknown_fields)]
pub enum CorruptPlan {
    /// Delete every point of these beams (drawn with replacement, so ids can repeat).
    BeamMissing { rule: BeamRule, beams: Vec<u32> },
    /// Delete these beams, then keep every `keep_every`-th remaining point.
    CrossSensor { rule: BeamRule, beams: Vec<u32>, keep_every: usize },
    /// Add `sigma`·N(0, 1) to x, y, z and intensity of `count` distinct points; relabel them.
    Crosstalk { seed: u64, count: usize, sigma: f32, label: u32 },
    /// Per class group with more than `min_points` points, delete ⌊count · ratio⌋ of them.
    IncompleteEcho { seed: u64, ratio: f64, min_points: usize, classes: Vec<Vec<u32>> },
    /// Hahner's fog at extinction `alpha` and backscatter `beta`: attenuate, and move points
    /// whose fog echo is stronger to the fog (labelled `label`); nuScenes rounds intensities.
    Fog { alpha: f64, beta: f64, seed: u64, label: u32, round_intensity: bool },
    /// Shift all points by `offset`, then jitter each by N(0, σ/10) in x, y and N(0, σ/20) in z,
    /// clipped to ±3σ.
    MotionBlur { offset: [f32; 3], seed: u64, sigma: f32 },
    /// Hahner's snowfall: flakes from `(rate mm/h, velocity m/s, particle_seed)`, channel `c`
    /// reading flake file `order[c]`; blocked beams take the strongest echo (snow points get
    /// `label`), then points under the ground's noise floor are deleted.
    Snow {
        rate: f64,
        velocity: f64,
        particle_seed: u64,
        order: Vec<u32>,
        rule: BeamRule,
        ground: Vec<u32>,
        label: u32,
        intensity_max: f32,
    },
    /// Bijelic's wet ground: a `water_m` film darkens the `ground` classes' returns, and those
    /// under `noise_floor` times the fitted noise line are deleted.
    WetGround { water_m: f64, noise_floor: f64, ground: Vec<u32>, intensity_max: f32, hist_lower: f64 },
}

/// Robo3D's per-severity parameters (light, moderate, heavy).
pub struct Params;

impl Params {
    /// Beams beam_missing deletes: 16/32/48 of 64, 8/16/24 of 32.
    pub fn beam_missing_count(set: Robo3dSet, level: Level) -> usize {
        let per = match set {
            Robo3dSet::Semantickitti => 16,
            Robo3dSet::Nuscenes => 8,
        };
        per * (level.index() + 1)
    }

    /// Crosstalk's share of points: KITTI 0.006/0.008/0.01. nuScenes' light 0.03 is Robo3D's;
    /// its moderate / heavy are not in Robo3D's code and are 0.03 scaled as KITTI's (0.04, 0.05).
    pub fn crosstalk_fraction(set: Robo3dSet, level: Level) -> f64 {
        match set {
            Robo3dSet::Semantickitti => [0.006, 0.008, 0.01][level.index()],
            Robo3dSet::Nuscenes => [0.03, 0.04, 0.05][level.index()],
        }
    }

    /// Motion blur's σ in metres: 0.2/0.25/0.3 (nuScenes' moderate / heavy are not in Robo3D's
    /// code and take KITTI's).
    pub fn motion_blur_sigma(_set: Robo3dSet, level: Level) -> f32 {
        [0.2, 0.25, 0.3][level.index()]
    }

    /// Wet ground's noise floor: KITTI 0.3/0.3/0.7, nuScenes 0.2/0.3/0.7.
    pub fn wet_ground_noise_floor(set: Robo3dSet, level: Level) -> f64 {
        match set {
            Robo3dSet::Semantickitti => [0.3, 0.3, 0.7][level.index()],
            Robo3dSet::Nuscenes => [0.2, 0.3, 0.7][level.index()],
        }
    }

    /// Incomplete echo's share of each vehicle class deleted.
    pub fn incomplete_echo_ratio(_set: Robo3dSet, level: Level) -> f64 {
        [0.75, 0.85, 0.95][level.index()]
    }
}

impl Corrupt {
    pub fn new(corruption: Corruption, level: Level, dataset: Robo3dSet) -> Self {
        Self {
            corruption,
            level,
            dataset,
            noise_label: None,
            vehicle_classes: None,
            ground_classes: None,
            intensity_max: None,
        }
    }

    /// The same corruption on scans whose labels were mapped by `to_train` (a raw → training
    /// id map) with `ignore` as its ignore id: noise points labelled ignore, the class groups
    /// mapped (ids mapped to ignore dropped, empty or repeated groups removed).
    pub fn in_training_ids(mut self, to_train: impl Fn(u32) -> u32, ignore: u32) -> Self {
        self.noise_label = Some(ignore);
        let mut classes: Vec<Vec<u32>> = Vec::new();
        for group in self.dataset.vehicle_classes() {
            let mut ids: Vec<u32> = group.iter().map(|&r| to_train(r)).filter(|&id| id != ignore).collect();
            ids.sort_unstable();
            ids.dedup();
            if !ids.is_empty() && !classes.contains(&ids) {
                classes.push(ids);
            }
        }
        self.vehicle_classes = Some(classes);
        let mut ground: Vec<u32> =
            self.dataset.ground_classes().into_iter().map(to_train).filter(|&id| id != ignore).collect();
        ground.sort_unstable();
        ground.dedup();
        self.ground_classes = Some(ground);
        self
    }

    fn intensity_max(&self) -> f32 {
        self.intensity_max.unwrap_or_else(|| self.dataset.intensity_max())
    }

    fn ground_classes(&self) -> Vec<u32> {
        self.ground_classes.clone().unwrap_or_else(|| self.dataset.ground_classes())
    }

    fn noise_label(&self) -> u32 {
        self.noise_label.unwrap_or_else(|| self.dataset.noise_label(self.corruption))
    }
}

impl Transform for Corrupt {
    type Plan = CorruptPlan;

    fn sample<R: Rng + ?Sized>(&self, rng: &mut R, scan: &Scan) -> Result<CorruptPlan> {
        scan.check_input("scan")?;
        let (set, level) = (self.dataset, self.level);
        Ok(match self.corruption {
            Corruption::BeamMissing => beam_missing::sample(rng, scan, set, level),
            Corruption::CrossSensor => cross_sensor::plan(scan, set, level),
            Corruption::Crosstalk => CorruptPlan::Crosstalk {
                seed: rng.random(),
                count: (Params::crosstalk_fraction(set, level) * scan.len() as f64) as usize,
                sigma: 3.0,
                label: self.noise_label(),
            },
            Corruption::IncompleteEcho => CorruptPlan::IncompleteEcho {
                seed: rng.random(),
                ratio: Params::incomplete_echo_ratio(set, level),
                min_points: 10,
                classes: self.vehicle_classes.clone().unwrap_or_else(|| set.vehicle_classes()),
            },
            Corruption::MotionBlur => motion_blur::sample(rng, Params::motion_blur_sigma(set, level)),
            Corruption::Fog => CorruptPlan::Fog {
                alpha: fog::sample_alpha(rng),
                beta: fog::BETAS[level.index()],
                seed: rng.random(),
                label: self.noise_label(),
                // nuScenes rounds its 0..255 intensities; [0, 1] remission (KITTI, and a
                // synthetic nuScenes-like scan) would round to 0 or 1.
                round_intensity: self.intensity_max() > 1.0,
            },
            Corruption::Snow => {
                let (rate, velocity) = snow::RATES[level.index()];
                let mut order: Vec<u32> = (0..snow::FILES as u32).collect();
                rand::seq::SliceRandom::shuffle(order.as_mut_slice(), rng);
                let rule = if scan.extra_names.iter().any(|n| n == "ring") {
                    BeamRule::Ring
                } else {
                    BeamRule::ElevationRow { grid: set.beam_grid() }
                };
                CorruptPlan::Snow {
                    rate,
                    velocity,
                    particle_seed: snow::PARTICLE_SEED,
                    order,
                    rule,
                    ground: self.ground_classes(),
                    label: self.noise_label(),
                    intensity_max: self.intensity_max(),
                }
            }
            Corruption::WetGround => CorruptPlan::WetGround {
                water_m: wet_ground::WATER_M[level.index()],
                noise_floor: Params::wet_ground_noise_floor(set, level),
                ground: self.ground_classes(),
                intensity_max: self.intensity_max(),
                hist_lower: match set {
                    Robo3dSet::Semantickitti => 5.0,
                    Robo3dSet::Nuscenes => 0.0,
                },
            },
        })
    }

    fn apply(&self, plan: &CorruptPlan, scan: &Scan) -> Result<Scan> {
        scan.check_input("scan")?;
        match plan {
            CorruptPlan::BeamMissing { rule, beams } => beam_missing::apply(scan, rule, beams),
            CorruptPlan::CrossSensor { rule, beams, keep_every } => {
                cross_sensor::apply(scan, rule, beams, *keep_every)
            }
            CorruptPlan::Crosstalk { seed, count, sigma, label } => {
                crosstalk::apply(scan, *seed, *count, *sigma, *label)
            }
            CorruptPlan::IncompleteEcho { seed, ratio, min_points, classes } => {
                incomplete_echo::apply(scan, *seed, *ratio, *min_points, classes)
            }
            CorruptPlan::Fog { alpha, beta, seed, label, round_intensity } => {
                fog::apply(scan, *alpha, *beta, *seed, *label, *round_intensity)
            }
            CorruptPlan::MotionBlur { offset, seed, sigma } => {
                motion_blur::apply(scan, *offset, *seed, *sigma)
            }
            CorruptPlan::Snow {
                rate,
                velocity,
                particle_seed,
                order,
                rule,
                ground,
                label,
                intensity_max,
            } => snow::apply(
                scan,
                *rate,
                *velocity,
                *particle_seed,
                order,
                rule,
                ground,
                *label,
                *intensity_max,
            ),
            CorruptPlan::WetGround { water_m, noise_floor, ground, intensity_max, hist_lower } => {
                wet_ground::apply(scan, *water_m, *noise_floor, ground, *intensity_max, *hist_lower)
            }
        }
    }
}

/// The points whose beam is not in `drop`, in scan order.
fn keep_beams(scan: &Scan, rule: &BeamRule, drop: &[u32]) -> Result<Vec<usize>> {
    let ids = rule.beam_ids(scan)?;
    let dropped: std::collections::HashSet<u32> = drop.iter().copied().collect();
    Ok((0..scan.len()).filter(|&i| !dropped.contains(&ids[i])).collect())
}

/// The scan's semantic labels, or the one-line error of a corruption that needs them.
fn labels<'a>(scan: &'a Scan, key: &'static str, reason: &'static str) -> Result<&'a [u32]> {
    scan.semantic.as_deref().ok_or(Error::Invalid { key, value: "unlabelled scan".into(), reason })
}
