//! Robo3D's corruptions on scans whose labels are already training ids: an evaluation of every
//! validation scan under one corruption and level (`[eval] corrupt = {...}`), the same draw for
//! every run that scores that scan, and the `Corrupt` a training pipeline or `augment` runs.
//!
//! `mixing::Corrupt` speaks Robo3D's raw ids by default; after the label map its noise label
//! must be the map's ignore id and its vehicle groups the mapped classes, or incomplete echo
//! would delete the wrong classes (raw 10 is KITTI's car, training id 10 its sidewalk).

use mixing::corrupt::{Corrupt, Corruption, Level, Robo3dSet};
use mixing::{sample_rng, Scan, Transform};
use serde::{Deserialize, Deserializer, Serialize};

use crate::data::DatasetKind;

/// Robo3D seeds its generators with 1205; `experiments corrupt --seed` defaults to it too.
pub const ROBO3D_SEED: u64 = 1205;

/// Robo3D's benchmark for a dataset kind's label space and sensor (nuScenes-C for nuScenes,
/// SemanticKITTI-C for the KITTI-layout datasets).
pub fn robo3d_set(kind: DatasetKind) -> Robo3dSet {
    if kind == DatasetKind::NuScenes {
        Robo3dSet::Nuscenes
    } else {
        Robo3dSet::Semantickitti
    }
}

/// `corruption` at `level` with `set`'s sensor and parameters, on scans of `kind` in training
/// ids: noise goes to the map's ignore id, and the class groups (incomplete echo's vehicles,
/// wet ground's and snow's ground) are the label space's own, Robo3D's raw groups of `kind`
/// mapped ([`Corrupt::in_training_ids`]); a synthetic nuscenes32 is written with KITTI labels
/// but corrupts as `set` = nuScenes.
pub fn training_corrupt(corruption: Corruption, level: Level, set: Robo3dSet, kind: DatasetKind) -> Corrupt {
    let map = kind.label_map();
    let mut t = Corrupt::new(corruption, level, robo3d_set(kind))
        .in_training_ids(|raw| map.to_train(raw), map.ignore_index());
    t.dataset = set;
    // The scans' own intensity scale: nuScenes' files store 0..255, every KITTI-layout file
    // (the synthetic nuscenes32 included) [0, 1] remission.
    t.intensity_max = Some(if kind == DatasetKind::NuScenes { 255.0 } else { 1.0 });
    t
}

/// A distinct draw stream per (corruption, level), xor-ed into the seed; scan `i` then takes
/// stream `i`. `experiments corrupt` draws the same way, so its `i`-th input scan and the `i`-th
/// validation scan of a corrupted evaluation get the same draws under the same seed (their
/// plans differ only in label ids: raw there, training ids here).
pub fn draw_salt(c: Corruption, l: Level) -> u64 {
    let i = c.index() as u64 * 3 + l as u64 + 1;
    i.wrapping_mul(0x9E37_79B9_7F4A_7C15)
}

/// `[eval] corrupt = { corruption = "fog", level = "heavy" }`: every validation scan is
/// corrupted before the point budget, RangeInterpolation and TTA. Points the corruption
/// deletes are not scored; points it moves into noise carry the ignore id, so neither are they.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvalCorrupt {
    #[serde(deserialize_with = "by_name")]
    pub corruption: Corruption,
    #[serde(deserialize_with = "by_name")]
    pub level: Level,
    /// The draws' seed; scan `i` of the validation list takes its own stream, so every run
    /// scoring the same list meets the same corrupted scans.
    #[serde(default = "robo3d_seed")]
    pub seed: u64,
    /// Whose sensor and parameters: default the run's dataset's (filled in when the run is
    /// resolved: a synthetic nuscenes32 is nuScenes-C though its scans read as KITTI).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dataset: Option<Robo3dSet>,
}

fn robo3d_seed() -> u64 {
    ROBO3D_SEED
}

impl EvalCorrupt {
    pub fn new(corruption: Corruption, level: Level) -> Self {
        Self { corruption, level, seed: ROBO3D_SEED, dataset: None }
    }

    /// Scan `index` of a validation list of `kind`, corrupted (labels in training ids).
    pub fn apply(&self, kind: DatasetKind, index: u64, scan: &Scan) -> Result<Scan, mixing::Error> {
        let set = self.dataset.unwrap_or_else(|| robo3d_set(kind));
        let t = training_corrupt(self.corruption, self.level, set, kind);
        let mut rng = sample_rng(self.seed ^ draw_salt(self.corruption, self.level), index);
        Ok(t.run(&mut rng, scan)?.1)
    }
}

/// A corruption or level by its Robo3D name, the error naming the key and the value (serde's
/// own would list variants without saying which key).
pub fn by_name<'de, D, T>(d: D) -> Result<T, D::Error>
where
    D: Deserializer<'de>,
    T: std::str::FromStr<Err = mixing::Error>,
{
    let s = String::deserialize(d)?;
    s.parse().map_err(serde::de::Error::custom)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn training_ids_get_the_ignore_id_and_the_mapped_vehicle_classes() {
        // KITTI's five vehicle groups are training ids 0..=4, whatever sensor corrupts them
        // (a synthetic nuscenes32 is written with KITTI labels).
        for set in [Robo3dSet::Semantickitti, Robo3dSet::Nuscenes] {
            let t =
                training_corrupt(Corruption::IncompleteEcho, Level::Heavy, set, DatasetKind::SemanticKitti);
            assert_eq!(t.noise_label, Some(19));
            assert_eq!(t.vehicle_classes, Some(vec![vec![0], vec![1], vec![2], vec![3], vec![4]]));
            // road (with lane-marking), parking, sidewalk, other-ground.
            assert_eq!(t.ground_classes, Some(vec![8, 9, 10, 11]));
            assert_eq!(t.dataset, set);
        }
        let map = DatasetKind::NuScenes.label_map();
        let t = training_corrupt(Corruption::Fog, Level::Light, Robo3dSet::Nuscenes, DatasetKind::NuScenes);
        assert_eq!(t.noise_label, Some(map.ignore_index()));
        let groups = t.vehicle_classes.unwrap();
        assert!(!groups.is_empty() && groups.iter().flatten().all(|&id| id < map.ignore_index()));
        assert_eq!(robo3d_set(DatasetKind::SemanticPoss), Robo3dSet::Semantickitti);
    }

    #[test]
    fn eval_corrupt_reads_names_and_refuses_bad_ones_naming_key_and_value() {
        let c: EvalCorrupt = toml::from_str("corruption = \"fog\"\nlevel = \"heavy\"\n").unwrap();
        assert_eq!(c, EvalCorrupt::new(Corruption::Fog, Level::Heavy));
        assert_eq!(c.seed, ROBO3D_SEED);
        let e = toml::from_str::<EvalCorrupt>("corruption = \"fgo\"\nlevel = \"heavy\"\n").unwrap_err();
        assert!(e.message().contains("invalid corruption = fgo: expected fog"), "{e}");
        let e = toml::from_str::<EvalCorrupt>("corruption = \"fog\"\nlevel = \"extreme\"\n").unwrap_err();
        assert!(e.message().contains("invalid level = extreme"), "{e}");
        // The salt is `experiments corrupt`'s: distinct for every pair.
        let mut salts: Vec<u64> =
            Corruption::ALL.iter().flat_map(|&c| Level::ALL.map(|l| draw_salt(c, l))).collect();
        salts.sort_unstable();
        salts.dedup();
        assert_eq!(salts.len(), 24);
    }
}
