//! The four benchmarks as one enum: sensor, grid, label map, splits, and the one scan loader the
//! CLI calls (datasets.md §1 SemanticKITTI, §2 nuScenes, §3 SemanticPOSS, §4 ScribbleKITTI).

use std::path::{Path, PathBuf};

use mixing::{Scan, SensorProfile};
use serde::{Deserialize, Serialize};

use super::error::{DataError, DataResult};
use super::label_map::LabelMap;
use super::{kitti, kitti_layout, nuscenes, poss};

/// A benchmark of the FRNet paper.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DatasetKind {
    SemanticKitti,
    ScribbleKitti,
    SemanticPoss,
    NuScenes,
}

/// A dataset split.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    Train,
    Val,
    Test,
}

/// One scan of a dataset: its point file and, where it has one, its label file.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ScanRef {
    pub points: PathBuf,
    pub labels: Option<PathBuf>,
    /// KITTI layout: the two-digit sequence; nuScenes: the scene name, or "" when unknown.
    pub sequence: String,
    /// KITTI layout: the six-digit frame; nuScenes: the LIDAR_TOP sample_data token (what
    /// result files are named by), or the point file's name without `.pcd.bin`.
    pub frame: String,
}

impl ScanRef {
    /// Loads this scan with `kind`'s reader (see [`load_scan`]).
    pub fn load(&self, kind: DatasetKind) -> DataResult<Scan> {
        load_scan(kind, &self.points, self.labels.as_deref())
    }
}

/// SemanticKITTI / ScribbleKITTI sequences (SK-API semantic-kitti.yaml `split`).
pub const SEMANTIC_KITTI_TRAIN: [&str; 10] = ["00", "01", "02", "03", "04", "05", "06", "07", "09", "10"];
pub const SEMANTIC_KITTI_VAL: [&str; 1] = ["08"];
pub const SEMANTIC_KITTI_TEST: [&str; 11] =
    ["11", "12", "13", "14", "15", "16", "17", "18", "19", "20", "21"];

/// SemanticPOSS sequences, CENet's "02 = val" convention (CENet semantic-poss.yaml). POSS-API's
/// own yaml says train 01,04,05 / val 00 / test 02; CENet's is the one range-view papers
/// report, and it has no held-out test set (test = val = 02).
pub const SEMANTIC_POSS_TRAIN: [&str; 5] = ["00", "01", "03", "04", "05"];
pub const SEMANTIC_POSS_VAL: [&str; 1] = ["02"];
pub const SEMANTIC_POSS_TEST: [&str; 1] = ["02"];

impl DatasetKind {
    /// All four kinds.
    pub const ALL: [DatasetKind; 4] = [
        DatasetKind::SemanticKitti,
        DatasetKind::ScribbleKitti,
        DatasetKind::SemanticPoss,
        DatasetKind::NuScenes,
    ];

    /// Parses a command-line / config name (case-insensitive).
    pub fn from_name(name: &str) -> Option<Self> {
        match name.to_ascii_lowercase().as_str() {
            "semantickitti" | "kitti" => Some(Self::SemanticKitti),
            "scribblekitti" => Some(Self::ScribbleKitti),
            "semanticposs" | "poss" => Some(Self::SemanticPoss),
            "nuscenes" => Some(Self::NuScenes),
            _ => None,
        }
    }

    /// Canonical name, accepted by [`Self::from_name`] and used by serde.
    pub fn name(self) -> &'static str {
        match self {
            Self::SemanticKitti => "semantickitti",
            Self::ScribbleKitti => "scribblekitti",
            Self::SemanticPoss => "semanticposs",
            Self::NuScenes => "nuscenes",
        }
    }

    /// Guesses the kind from a point file name: `.pcd.bin` is nuScenes, anything else KITTI.
    pub fn guess_from_path(path: &Path) -> Self {
        let name = path.file_name().map(|n| n.to_string_lossy().to_ascii_lowercase()).unwrap_or_default();
        if name.ends_with(".pcd.bin") {
            Self::NuScenes
        } else {
            Self::SemanticKitti
        }
    }

    /// The sensor's vertical field of view and beam count.
    pub fn sensor(self) -> SensorProfile {
        match self {
            Self::SemanticKitti | Self::ScribbleKitti => SensorProfile::kitti64(),
            Self::SemanticPoss => SensorProfile::poss40(),
            Self::NuScenes => SensorProfile::nuscenes32(),
        }
    }

    /// Frustum grid (H, W). KITTI 64×512 and nuScenes 32×480 are FRNet's configs; ScribbleKITTI
    /// reuses KITTI's (FRNet published none). POSS is our choice, FRNet published none either:
    /// 40 rows, one per beam, × 480 columns (nuScenes' width; divisible by the backbone's
    /// stride 8, which the native 1800/4 = 450 is not).
    pub fn default_grid(self) -> (usize, usize) {
        match self {
            Self::SemanticKitti | Self::ScribbleKitti => (64, 512),
            Self::SemanticPoss => (40, 480),
            Self::NuScenes => (32, 480),
        }
    }

    /// The raw → training id map.
    pub fn label_map(self) -> &'static LabelMap {
        match self {
            Self::SemanticKitti | Self::ScribbleKitti => LabelMap::semantic_kitti(),
            Self::SemanticPoss => LabelMap::semantic_poss(),
            Self::NuScenes => LabelMap::nuscenes(),
        }
    }

    /// float32 values per point in the point files: 4 (x, y, z, intensity), nuScenes 5 (+ ring).
    pub fn point_dims(self) -> usize {
        match self {
            Self::NuScenes => 5,
            _ => 4,
        }
    }

    /// Folder of a sequence's label files for `split`: ScribbleKITTI trains on `scribbles/` and
    /// validates on the full `labels/` (datasets.md §4). nuScenes: `lidarseg` (under dataroot).
    pub fn label_dir(self, split: Split) -> &'static str {
        match (self, split) {
            (Self::ScribbleKitti, Split::Train) => "scribbles",
            (Self::NuScenes, _) => "lidarseg",
            _ => "labels",
        }
    }

    /// KITTI-layout sequences of a split; `None` for nuScenes, whose splits are scene lists
    /// (build a scan list with `nuscenes_list_from_tables`).
    pub fn sequences(self, split: Split) -> Option<&'static [&'static str]> {
        let s: &'static [&'static str] = match (self, split) {
            (Self::NuScenes, _) => return None,
            (Self::SemanticPoss, Split::Train) => &SEMANTIC_POSS_TRAIN,
            (Self::SemanticPoss, Split::Val) => &SEMANTIC_POSS_VAL,
            (Self::SemanticPoss, Split::Test) => &SEMANTIC_POSS_TEST,
            (_, Split::Train) => &SEMANTIC_KITTI_TRAIN,
            (_, Split::Val) => &SEMANTIC_KITTI_VAL,
            (_, Split::Test) => &SEMANTIC_KITTI_TEST,
        };
        Some(s)
    }

    /// Lists a KITTI-layout split under `root` (`root/sequences/SS/velodyne/*.bin`).
    pub fn list_split(self, root: &Path, split: Split) -> DataResult<Vec<ScanRef>> {
        let Some(seqs) = self.sequences(split) else {
            return Err(DataError::format(
                root,
                "nuScenes splits are scene lists: use read_nuscenes_list or nuscenes_list_from_tables",
            ));
        };
        kitti_layout::list_kitti_layout(root, seqs, self.label_dir(split))
    }
}

impl std::fmt::Display for DatasetKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl Split {
    /// Parses "train", "val"/"valid", "test".
    pub fn from_name(name: &str) -> Option<Self> {
        match name.to_ascii_lowercase().as_str() {
            "train" => Some(Self::Train),
            "val" | "valid" => Some(Self::Val),
            "test" => Some(Self::Test),
            _ => None,
        }
    }
}

/// Loads one scan of `kind` with raw label ids: semantic raw ids (and instance ids for the KITTI
/// layout; nuScenes has none). A SemanticPOSS scan is checked against its `tag/NNNNNN.tag`
/// when that file exists. Non-finite values are rejected (see the module doc of `data`).
pub fn load_scan(kind: DatasetKind, points: &Path, labels: Option<&Path>) -> DataResult<Scan> {
    match kind {
        DatasetKind::SemanticKitti | DatasetKind::ScribbleKitti => kitti::read_scan(points, labels),
        DatasetKind::SemanticPoss => {
            let scan = kitti::read_scan(points, labels)?;
            if let Some(tag) = poss::poss_tag_path(points).filter(|t| t.exists()) {
                poss::read_poss_tag(&tag, scan.len())?;
            }
            Ok(scan)
        }
        DatasetKind::NuScenes => {
            let mut scan = nuscenes::read_nuscenes_points(points)?;
            if let Some(l) = labels {
                scan.semantic = Some(nuscenes::read_nuscenes_labels(l, scan.len())?);
            }
            Ok(scan)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_aliases() {
        for k in DatasetKind::ALL {
            assert_eq!(DatasetKind::from_name(k.name()), Some(k));
            assert_eq!(serde_json::to_string(&k).unwrap(), format!("\"{}\"", k.name()));
        }
        assert_eq!(DatasetKind::from_name("kitti"), Some(DatasetKind::SemanticKitti));
        assert_eq!(DatasetKind::from_name("POSS"), Some(DatasetKind::SemanticPoss));
        assert_eq!(DatasetKind::from_name("waymo"), None);
        assert_eq!(Split::from_name("valid"), Some(Split::Val));
    }

    #[test]
    fn per_kind_settings() {
        use DatasetKind::*;
        assert_eq!(DatasetKind::guess_from_path(Path::new("a/b__LIDAR_TOP__1.pcd.bin")), NuScenes);
        assert_eq!(DatasetKind::guess_from_path(Path::new("seq/velodyne/000001.bin")), SemanticKitti);
        assert_eq!((SemanticKitti.default_grid(), NuScenes.default_grid()), ((64, 512), (32, 480)));
        assert_eq!(SemanticPoss.default_grid(), (40, 480));
        assert_eq!(SemanticPoss.sensor().beams, 40);
        assert_eq!((NuScenes.point_dims(), SemanticPoss.point_dims()), (5, 4));
        assert_eq!(ScribbleKitti.label_map().num_classes(), 19);
        assert_eq!(NuScenes.label_map().ignore_index(), 16);
        assert_eq!(ScribbleKitti.label_dir(Split::Train), "scribbles");
        assert_eq!(ScribbleKitti.label_dir(Split::Val), "labels");
        assert_eq!(SemanticKitti.sequences(Split::Val), Some(&["08"][..]));
        assert_eq!(SemanticKitti.sequences(Split::Train).map(<[_]>::len), Some(10));
        assert!(!SEMANTIC_KITTI_TRAIN.contains(&"08"));
        assert_eq!(SemanticPoss.sequences(Split::Val), Some(&["02"][..]));
        assert_eq!(NuScenes.sequences(Split::Train), None);
        assert!(NuScenes.list_split(Path::new("/x"), Split::Train).is_err());
    }
}
