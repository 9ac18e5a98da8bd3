//! The embedded synthetic LiDAR benchmark: a ray-cast spinning LiDAR driving down procedural
//! streets, written as SemanticKITTI-layout sequences with full (and optionally scribble)
//! labels, so every experiment runs with nothing downloaded.
//!
//! - `layout` draws a street per sequence (`traffic` adds vehicles and people), `scene` and
//!   `stuff` build its objects from `geometry` primitives over the analytic `ground`;
//! - `sensor` models the beams, noise and echoes of the `kitti64`, `nuscenes32` and
//!   `poss40` profiles, `raycast` casts one scan with real occlusion;
//! - `scribble` keeps ~8 % of labels along world-fixed strokes (ScribbleKITTI-like).
//!
//! Labels are SemanticKITTI raw ids for every profile (label map `semantickitti`); lane
//! markings are raw 60, moving cars 252 and walking people 254, riders and their bikes one
//! bicyclist (31) / motorcyclist (32) instance. Output is deterministic: the same config gives
//! the same bytes, whatever the number of threads.
//!
//! How close to a real HDL-64E frame (124,668 points; 26,254 of 32,768 cells at 64×512, 78.9 %
//! of points lost by one point per pixel): a `kitti64` scan has ~121–126k points, ~27–28k
//! occupied cells and ~77 % lost; remission per class is near KITTI's (road ≈ 0.25, building
//! ≈ 0.45, car ≈ 0.15, signs ≈ 0.9). Not simulated: cross streets, slopes and camber, ego
//! pitch / roll and rolling-shutter skew, multiple echoes, the ego vehicle's own body.

mod geometry;
mod ground;
mod layout;
mod output;
mod raycast;
mod scene;
mod scribble;
mod sensor;
mod stuff;
#[cfg(test)]
mod tests;
mod traffic;

use std::collections::BTreeSet;
use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use mixing::{FrustumGrid, Scan, SensorProfile};
use serde::{Deserialize, Serialize};

use crate::data::{io, kitti, DataError};
pub use output::{prepare_output, Prepared};
pub use scene::is_thing;
use sensor::{hash2, SensorModel};

/// Streets are laid out in blocks of this many scans (about 100 m of driving).
pub const STREET_BLOCK_SCANS: usize = 100;

/// Version of the simulator's output: bump it whenever the same config would give other bytes,
/// so cached datasets of an older version are not reused.
pub const FORMAT_VERSION: u32 = 1;

/// Name of the run description written at the dataset root.
pub const INFO_FILE: &str = "synth.toml";

/// The simulated sensor.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Profile {
    /// Velodyne HDL-64E as in SemanticKITTI: 64 beams, +3° / −25°.
    #[default]
    Kitti64,
    /// Velodyne HDL-32E as in nuScenes: 32 beams, +10° / −30°.
    Nuscenes32,
    /// Hesai Pandora as in SemanticPOSS: 40 beams, +7° / −16°.
    Poss40,
}

impl Profile {
    pub const ALL: [Profile; 3] = [Profile::Kitti64, Profile::Nuscenes32, Profile::Poss40];

    /// `kitti64`, `nuscenes32` or `poss40`.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|p| p.name() == name)
    }

    pub fn name(&self) -> &'static str {
        match self {
            Profile::Kitti64 => "kitti64",
            Profile::Nuscenes32 => "nuscenes32",
            Profile::Poss40 => "poss40",
        }
    }

    /// The field of view and beam count shared with the projection.
    pub fn sensor(&self) -> SensorProfile {
        match self {
            Profile::Kitti64 => SensorProfile::kitti64(),
            Profile::Nuscenes32 => SensorProfile::nuscenes32(),
            Profile::Poss40 => SensorProfile::poss40(),
        }
    }

    /// Firings per beam and revolution (HDL-64E ~2048 at 10 Hz; HDL-32E 1084 at 20 Hz;
    /// Pandora 1800 at 10 Hz).
    pub fn azimuth_steps(&self) -> usize {
        match self {
            Profile::Kitti64 => 2048,
            Profile::Nuscenes32 => 1084,
            Profile::Poss40 => 1800,
        }
    }

    /// The frustum grid (H, W) FRNet uses for this sensor: 64×512, 32×480, 40×480.
    pub fn default_grid(&self) -> (usize, usize) {
        match self {
            Profile::Kitti64 => (64, 512),
            Profile::Nuscenes32 => (32, 480),
            Profile::Poss40 => (40, 480),
        }
    }

    /// Largest range (m) that returns a point.
    pub fn max_range(&self) -> f32 {
        match self {
            Profile::Kitti64 => 120.0,
            Profile::Nuscenes32 => 80.0,
            Profile::Poss40 => 100.0,
        }
    }

    /// Height of the sensor above the road (m); KITTI's is 1.73 m.
    pub fn sensor_height(&self) -> f32 {
        match self {
            Profile::Nuscenes32 => 1.84,
            _ => 1.73,
        }
    }
}

impl fmt::Display for Profile {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Profile {
    type Err = SynthError;
    fn from_str(s: &str) -> Result<Self, SynthError> {
        Self::from_name(s)
            .ok_or_else(|| SynthError::config("profile", s, "unknown profile (kitti64, nuscenes32, poss40)"))
    }
}

/// What to simulate.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SynthConfig {
    pub profile: Profile,
    pub sequences: usize,
    pub scans_per_sequence: usize,
    pub seed: u64,
    /// Also write ScribbleKITTI-style `scribbles/` labels (~8 % of points labelled).
    pub scribble: bool,
    /// Number of the first sequence folder (0 → `sequences/00`).
    pub first_sequence: usize,
}

impl Default for SynthConfig {
    fn default() -> Self {
        Self {
            profile: Profile::Kitti64,
            sequences: 1,
            scans_per_sequence: 100,
            seed: 0,
            scribble: false,
            first_sequence: 0,
        }
    }
}

impl SynthConfig {
    /// Checks counts and ranges, naming the bad field.
    pub fn validate(&self) -> Result<(), SynthError> {
        if self.sequences == 0 {
            return Err(SynthError::config("sequences", 0, "at least one sequence is needed"));
        }
        if self.first_sequence + self.sequences > 100 {
            let v = format!("{}..{}", self.first_sequence, self.first_sequence + self.sequences);
            return Err(SynthError::config(
                "sequences",
                v,
                "sequence numbers must stay below 100 (folders 00..99)",
            ));
        }
        if self.scans_per_sequence == 0 {
            return Err(SynthError::config(
                "scans_per_sequence",
                0,
                "at least one scan per sequence is needed",
            ));
        }
        if self.scans_per_sequence > 100_000 {
            return Err(SynthError::config(
                "scans_per_sequence",
                self.scans_per_sequence,
                "at most 100000 scans",
            ));
        }
        Ok(())
    }

    /// The absolute sequence numbers, e.g. `[0, 1]`.
    pub fn sequence_ids(&self) -> std::ops::Range<usize> {
        self.first_sequence..self.first_sequence + self.sequences
    }
}

/// One simulated scan: points in the sensor frame with SemanticKITTI raw labels and instance
/// ids, and the scribble labels (0 = unlabeled) when the config asks for them.
#[derive(Debug, Clone, PartialEq)]
pub struct SynthScan {
    pub scan: Scan,
    pub scribble: Option<Vec<u32>>,
    /// The sensor's position in the sequence's world frame (the ego drives along +x).
    pub origin: [f64; 3],
}

/// One sequence's world and sensor, built once and cast scan by scan.
pub struct SynthSequence {
    cfg: SynthConfig,
    sequence: usize,
    model: SensorModel,
    scene: scene::Scene,
}

impl SynthSequence {
    /// Lays out sequence number `sequence` (absolute, e.g. 3 for folder `03`).
    pub fn new(cfg: &SynthConfig, sequence: usize) -> Result<Self, SynthError> {
        cfg.validate()?;
        if !cfg.sequence_ids().contains(&sequence) {
            let range = format!("{}..{}", cfg.first_sequence, cfg.first_sequence + cfg.sequences);
            return Err(SynthError::config(
                "sequence",
                sequence,
                format!("not in the configured sequences {range}"),
            ));
        }
        let model = SensorModel::new(cfg.profile);
        // The street is laid out for the scan count rounded up to a whole block of
        // STREET_BLOCK_SCANS, so asking for 5 or 50 scans of a seed gives the same first scans.
        let street_scans = cfg.scans_per_sequence.div_ceil(STREET_BLOCK_SCANS) * STREET_BLOCK_SCANS;
        let scene = layout::build(cfg.seed, sequence, street_scans, &model);
        Ok(Self { cfg: cfg.clone(), sequence, model, scene })
    }

    /// Casts scan `k` (0-based).
    pub fn scan(&self, k: usize) -> Result<SynthScan, SynthError> {
        if k >= self.cfg.scans_per_sequence {
            let reason = format!("scans run from 0 to {}", self.cfg.scans_per_sequence - 1);
            return Err(SynthError::config("scan", k, reason));
        }
        let origin = self.scene.sensor_origin(k, self.model.height);
        let key = hash2(hash2(hash2(self.cfg.seed, 0x4A7_CA57), self.sequence as u64), k as u64);
        let raw = raycast::cast_scan(&self.scene, &self.model, origin, k, key);
        let scribble = self.cfg.scribble.then(|| scribble::scribble_labels(&raw.semantic, &raw.scribble));
        let scan = Scan {
            xyzi: raw.xyzi,
            semantic: Some(raw.semantic),
            instance: Some(raw.instance),
            ..Default::default()
        };
        Ok(SynthScan { scan, scribble, origin })
    }
}

/// Simulates scan `scan` of sequence number `sequence` (builds the sequence's world first;
/// use [`SynthSequence`] to cast many scans of one sequence).
pub fn generate_scan(cfg: &SynthConfig, sequence: usize, scan: usize) -> Result<SynthScan, SynthError> {
    SynthSequence::new(cfg, sequence)?.scan(scan)
}

/// The run description written to `OUT/synth.toml`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SynthInfo {
    pub generator: String,
    pub format_version: u32,
    pub profile: Profile,
    pub beams: usize,
    pub fov_up_deg: f32,
    pub fov_down_deg: f32,
    pub azimuth_steps: usize,
    pub max_range_m: f32,
    pub sensor_height_m: f32,
    /// Suggested frustum grid, rows × columns.
    pub grid_height: usize,
    pub grid_width: usize,
    /// Label space of the `.label` files: SemanticKITTI raw ids for every profile.
    pub label_map: String,
    #[serde(with = "seed_serde")]
    pub seed: u64,
    pub first_sequence: usize,
    /// Sequence folder names, e.g. `["00", "01"]`.
    pub sequences: Vec<String>,
    pub scans_per_sequence: usize,
    pub scribble: bool,
    /// False while writing; true once every scan is on disk.
    pub complete: bool,
    pub scans_written: usize,
    pub points_total: u64,
    /// Raw ids present in the written labels, ascending.
    pub classes_present: Vec<u32>,
}

impl SynthInfo {
    fn new(cfg: &SynthConfig) -> Self {
        let s = cfg.profile.sensor();
        let (grid_height, grid_width) = cfg.profile.default_grid();
        Self {
            generator: "frnet-synth".into(),
            format_version: FORMAT_VERSION,
            profile: cfg.profile,
            beams: s.beams,
            fov_up_deg: s.fov_up_deg,
            fov_down_deg: s.fov_down_deg,
            azimuth_steps: cfg.profile.azimuth_steps(),
            max_range_m: cfg.profile.max_range(),
            sensor_height_m: cfg.profile.sensor_height(),
            grid_height,
            grid_width,
            label_map: "semantickitti".into(),
            seed: cfg.seed,
            first_sequence: cfg.first_sequence,
            sequences: cfg.sequence_ids().map(|s| format!("{s:02}")).collect(),
            scans_per_sequence: cfg.scans_per_sequence,
            scribble: cfg.scribble,
            complete: false,
            scans_written: 0,
            points_total: 0,
            classes_present: Vec::new(),
        }
    }

    pub fn sensor(&self) -> SensorProfile {
        SensorProfile { fov_up_deg: self.fov_up_deg, fov_down_deg: self.fov_down_deg, beams: self.beams }
    }

    /// The suggested frustum grid.
    pub fn grid(&self) -> mixing::Result<FrustumGrid> {
        FrustumGrid::new(&self.sensor(), self.grid_height, self.grid_width)
    }

    /// The config that reproduces this run.
    pub fn config(&self) -> SynthConfig {
        SynthConfig {
            profile: self.profile,
            sequences: self.sequences.len(),
            scans_per_sequence: self.scans_per_sequence,
            seed: self.seed,
            scribble: self.scribble,
            first_sequence: self.first_sequence,
        }
    }

    fn write(&self, dir: &Path) -> Result<(), SynthError> {
        let path = dir.join(INFO_FILE);
        let text = toml::to_string(self).map_err(|e| SynthError::info(&path, e.to_string()))?;
        Ok(io::atomic_write(&path, text.as_bytes())?)
    }
}

/// Seeds are u64; TOML integers are i64, so seeds above i64::MAX are written as strings.
mod seed_serde {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &u64, s: S) -> Result<S::Ok, S::Error> {
        match i64::try_from(*v) {
            Ok(i) => s.serialize_i64(i),
            Err(_) => s.serialize_str(&v.to_string()),
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<u64, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Seed {
            Int(u64),
            Text(String),
        }
        match Seed::deserialize(d)? {
            Seed::Int(v) => Ok(v),
            Seed::Text(t) => {
                t.parse().map_err(|_| serde::de::Error::custom(format!("seed {t:?} is not a u64")))
            }
        }
    }
}

/// Writes the dataset: `OUT/sequences/SS/{velodyne,labels[,scribbles]}/NNNNNN.*` and
/// `OUT/synth.toml` (rewritten when done). `progress(done, total)` is called after each scan.
pub fn write_dataset(
    cfg: &SynthConfig,
    out: &Path,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<SynthInfo, SynthError> {
    cfg.validate()?;
    let mut info = SynthInfo::new(cfg);
    info.write(out)?;
    let total = cfg.sequences * cfg.scans_per_sequence;
    let mut classes = BTreeSet::new();
    for seq in cfg.sequence_ids() {
        let sequence = SynthSequence::new(cfg, seq)?;
        let dir = out.join("sequences").join(format!("{seq:02}"));
        for k in 0..cfg.scans_per_sequence {
            let s = sequence.scan(k)?;
            let name = format!("{k:06}");
            kitti::write_points(&dir.join("velodyne").join(format!("{name}.bin")), &s.scan)?;
            let semantic = s.scan.semantic.as_deref().unwrap_or_default();
            kitti::write_labels(
                &dir.join("labels").join(format!("{name}.label")),
                semantic,
                s.scan.instance.as_deref(),
            )?;
            if let Some(scribble) = &s.scribble {
                kitti::write_labels(&dir.join("scribbles").join(format!("{name}.label")), scribble, None)?;
            }
            classes.extend(semantic.iter().copied());
            info.scans_written += 1;
            info.points_total += s.scan.len() as u64;
            progress(info.scans_written, total);
        }
    }
    info.classes_present = classes.into_iter().collect();
    info.complete = true;
    info.write(out)?;
    Ok(info)
}

/// Reads `dir/synth.toml` (`dir` is the dataset root, or the file itself).
pub fn read_synth_info(dir: &Path) -> Result<SynthInfo, SynthError> {
    let path = if dir.is_dir() { dir.join(INFO_FILE) } else { dir.to_path_buf() };
    let bytes = io::read_bytes(&path)?;
    let text = std::str::from_utf8(&bytes).map_err(|_| SynthError::info(&path, "not UTF-8 text"))?;
    toml::from_str(text).map_err(|e: toml::de::Error| SynthError::info(&path, e.message()))
}

/// An error configuring or writing the synthetic benchmark; messages are one line.
#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    /// A config value is out of range or unknown; names the field.
    #[error("synth config: {field} = {value}: {reason}")]
    Config { field: &'static str, value: String, reason: String },
    /// Writing or reading a dataset file failed.
    #[error(transparent)]
    Data(#[from] DataError),
    /// `synth.toml` could not be written or parsed.
    #[error("{}: {reason}", path.display())]
    Info { path: PathBuf, reason: String },
}

impl SynthError {
    fn config(field: &'static str, value: impl fmt::Display, reason: impl Into<String>) -> Self {
        SynthError::Config { field, value: value.to_string(), reason: reason.into() }
    }

    fn info(path: &Path, reason: impl Into<String>) -> Self {
        let reason: String = reason.into();
        SynthError::Info { path: path.to_path_buf(), reason: reason.trim().replace('\n', "; ") }
    }
}
