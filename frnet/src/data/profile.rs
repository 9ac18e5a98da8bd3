//! The per-dataset facts the augmentation presets need, in one place: sensor, frustum grid,
//! RangeInterpolation grid, ignore id and the mixers' class lists (design §5; datasets.md).
//! Training (`frnet::train::train_pipeline`), the test-time interpolation and `experiments
//! augment` all read them from here, so they cannot drift apart.
//!
//! SemanticPOSS has no published FRNet configuration: its frustum grid (see
//! [`DatasetKind::default_grid`]), its range grid and both class lists are our choices. Its
//! `authors-train` is the KITTI pipeline moved onto these facts, InstanceCopy included, in
//! training and in `experiments augment` alike.

use mixing::instance_copy::{KITTI_CLASSES, NUSCENES_CLASSES};
use mixing::{GridSpec, SensorProfile};

use super::DatasetKind;
use crate::synth::Profile;

/// PolarMix's pasted classes on SemanticKITTI: its vehicles and humans, training ids 0..=7
/// (PolarMix's own config; `mixing::PolarMix::default()`).
pub const KITTI_POLAR_CLASSES: [u32; 8] = [0, 1, 2, 3, 4, 5, 6, 7];
/// PolarMix's pasted classes on nuScenes: the vehicle and human thing classes (bicycle, bus,
/// car, construction_vehicle, motorcycle, pedestrian, trailer, truck).
pub const NUSCENES_POLAR_CLASSES: [u32; 8] = [1, 2, 3, 4, 5, 6, 8, 9];
/// PolarMix's pasted classes on SemanticPOSS (our choice, no published config): its movable
/// things person, rider, car and bike, as KITTI's 0..=7 are vehicles and humans.
pub const POSS_POLAR_CLASSES: [u32; 4] = [0, 1, 2, 11];
/// InstanceCopy's classes on SemanticPOSS (our choice, no published config), KITTI's rule of
/// rare things and thin objects: person, rider, trunk, traffic-sign, pole, trashcan,
/// cone/stone, bike; not car (common) nor plants, building, fence, ground (stuff).
pub const POSS_INSTANCE_CLASSES: [u32; 8] = [0, 1, 3, 5, 6, 7, 9, 11];

/// What the augmentation presets of one dataset depend on. A synthetic sensor written in the
/// KITTI layout ([`DatasetProfile::synthetic`]) keeps KITTI's labels but has its own sensor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DatasetProfile {
    /// Reader and label map; a synthetic profile is written as SemanticKITTI.
    pub kind: DatasetKind,
    pub sensor: SensorProfile,
    /// The frustum grid of the paper's model preset (`ModelConfig::frnet`) and of FrustumMix:
    /// the kind's H×W ([`DatasetKind::default_grid`]) over the sensor's FOV.
    pub frustum_grid: GridSpec,
    /// RangeInterpolation's grid: the authors' KITTI 64×2048 and nuScenes 32×1920; SemanticPOSS
    /// 40×1920 is our choice (one row per beam, nuScenes' width).
    pub range_grid: GridSpec,
    /// The training id of the ignore class (the label map's).
    pub ignore_index: u32,
    /// InstanceCopy's classes (training ids): the authors' KITTI and nuScenes lists, our POSS one.
    pub instance_classes: &'static [u32],
    /// PolarMix's pasted classes (training ids).
    pub polar_classes: &'static [u32],
}

impl DatasetProfile {
    /// The profile of a real benchmark.
    pub fn of(kind: DatasetKind) -> Self {
        let sensor = kind.sensor();
        let (fh, fw) = kind.default_grid();
        let ((rh, rw), instance_classes, polar_classes): (_, &'static [u32], &'static [u32]) = match kind {
            DatasetKind::SemanticKitti | DatasetKind::ScribbleKitti => {
                ((64, 2048), &KITTI_CLASSES, &KITTI_POLAR_CLASSES)
            }
            DatasetKind::NuScenes => ((32, 1920), &NUSCENES_CLASSES, &NUSCENES_POLAR_CLASSES),
            DatasetKind::SemanticPoss => ((40, 1920), &POSS_INSTANCE_CLASSES, &POSS_POLAR_CLASSES),
        };
        Self {
            kind,
            sensor,
            frustum_grid: GridSpec::new(&sensor, fh, fw),
            range_grid: GridSpec::new(&sensor, rh, rw),
            ignore_index: kind.label_map().ignore_index(),
            instance_classes,
            polar_classes,
        }
    }

    /// A synthetic benchmark of `profile`, written in the KITTI layout with KITTI labels:
    /// kitti64 is SemanticKITTI; nuscenes32 and poss40 keep KITTI's frustum H×W and classes but
    /// take their sensor's FOV, and interpolate on one row per beam at the width of that
    /// sensor's real dataset (1920).
    pub fn synthetic(profile: Profile) -> Self {
        let kitti = Self::of(DatasetKind::SemanticKitti);
        if profile == Profile::Kitti64 {
            return kitti;
        }
        let sensor = profile.sensor();
        let (fh, fw) = (kitti.frustum_grid.height, kitti.frustum_grid.width);
        Self {
            sensor,
            frustum_grid: GridSpec::new(&sensor, fh, fw),
            range_grid: GridSpec::new(&sensor, sensor.beams, 1920),
            ..kitti
        }
    }

    /// Whether this is its kind's own profile (false for a synthetic nuscenes32 / poss40,
    /// whose sensor a run must be told about: `DatasetProfile::apply_to_run`).
    pub fn is_native(&self) -> bool {
        *self == Self::of(self.kind)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn range_grids_per_dataset() {
        let hw = |k| {
            let g = DatasetProfile::of(k).range_grid;
            (g.height, g.width)
        };
        assert_eq!(hw(DatasetKind::SemanticKitti), (64, 2048));
        assert_eq!(hw(DatasetKind::ScribbleKitti), (64, 2048));
        assert_eq!(hw(DatasetKind::NuScenes), (32, 1920));
        assert_eq!(hw(DatasetKind::SemanticPoss), (40, 1920));
        assert_eq!(DatasetProfile::of(DatasetKind::SemanticKitti).range_grid, GridSpec::kitti_range());
        assert_eq!(DatasetProfile::of(DatasetKind::NuScenes).range_grid, GridSpec::nuscenes_range());
        let g = DatasetProfile::of(DatasetKind::NuScenes).range_grid;
        assert_eq!((g.fov_up_deg, g.fov_down_deg), (10.0, -30.0));
        // The frustum grid is the paper's model preset's.
        for kind in DatasetKind::ALL {
            let p = DatasetProfile::of(kind);
            assert_eq!(p.frustum_grid, crate::model::ModelConfig::frnet(kind).grid, "{kind}");
            assert_eq!(p.ignore_index, crate::model::ModelConfig::frnet(kind).ignore_index, "{kind}");
            assert!(p.is_native());
        }
        assert_eq!(DatasetProfile::of(DatasetKind::SemanticKitti).frustum_grid, GridSpec::kitti_frustum());
        assert_eq!(DatasetProfile::of(DatasetKind::NuScenes).frustum_grid, GridSpec::nuscenes_frustum());
    }

    #[test]
    fn class_choices_name_the_classes_they_mean() {
        let names = |kind: DatasetKind, ids: &[u32]| {
            let map = kind.label_map();
            ids.iter().map(|&t| map.class_name(t)).collect::<Vec<_>>().join(",")
        };
        let poss = DatasetProfile::of(DatasetKind::SemanticPoss);
        assert_eq!(names(poss.kind, poss.polar_classes), "person,rider,car,bike");
        assert_eq!(
            names(poss.kind, poss.instance_classes),
            "person,rider,trunk,traffic-sign,pole,trashcan,cone/stone,bike"
        );
        let nu = DatasetProfile::of(DatasetKind::NuScenes);
        assert_eq!(
            names(nu.kind, nu.polar_classes),
            "bicycle,bus,car,construction_vehicle,motorcycle,pedestrian,trailer,truck"
        );
        assert_eq!(nu.instance_classes, NUSCENES_CLASSES);
        let kitti = DatasetProfile::of(DatasetKind::SemanticKitti);
        assert_eq!(kitti.instance_classes, KITTI_CLASSES);
        assert_eq!(kitti.polar_classes, mixing::PolarMix::default().classes);
    }

    /// The grids `experiments run` has given synthetic profiles: the sensor's FOV on KITTI's
    /// frustum H×W, RangeInterpolation on beams × 1920; kitti64 is SemanticKITTI itself.
    #[test]
    fn synthetic_profiles_take_their_sensor() {
        let kitti = DatasetProfile::of(DatasetKind::SemanticKitti);
        assert_eq!(DatasetProfile::synthetic(Profile::Kitti64), kitti);
        assert!(DatasetProfile::synthetic(Profile::Kitti64).is_native());
        for p in [Profile::Nuscenes32, Profile::Poss40] {
            let s = p.sensor();
            let d = DatasetProfile::synthetic(p);
            assert!(!d.is_native(), "{p}");
            assert_eq!(d.kind, DatasetKind::SemanticKitti);
            assert_eq!(d.range_grid, GridSpec::new(&s, s.beams, 1920), "{p}");
            assert_eq!(d.frustum_grid, GridSpec::new(&s, 64, 512), "{p}");
            assert_eq!(
                (d.ignore_index, d.instance_classes, d.polar_classes),
                (19, &KITTI_CLASSES[..], &KITTI_POLAR_CLASSES[..])
            );
        }
        let nu = DatasetProfile::synthetic(Profile::Nuscenes32).range_grid;
        assert_eq!((nu.height, nu.width, nu.fov_up_deg, nu.fov_down_deg), (32, 1920, 10.0, -30.0));
        let poss = DatasetProfile::synthetic(Profile::Poss40).range_grid;
        assert_eq!((poss.height, poss.width, poss.fov_up_deg, poss.fov_down_deg), (40, 1920, 7.0, -16.0));
    }
}
