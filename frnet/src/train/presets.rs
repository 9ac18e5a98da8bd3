//! The named augmentation pipelines (design §5, §11), resolved for one [`DatasetProfile`]: the
//! one resolver behind training's `augment.train` and `experiments augment --pipeline`, so
//! that both run the same steps on the same grids and classes. Also what a run must be told
//! about a synthetic sensor written in the KITTI layout ([`DatasetProfile::apply_to_run`]).

use crate::config_error::ConfigError;
use mixing::{Op, PipelineConfig, RangeInterp, Step, Window};

use super::{AugmentConfig, ModelSpec};
use crate::data::DatasetProfile;
use crate::model::ModelConfig;

/// The names [`preset_pipeline`] knows; any other name is a pipeline TOML file.
pub const PIPELINE_PRESETS: [&str; 5] = ["authors-train", "authors-test", "lasermix-view", "global", "none"];

/// The authors' test-time RangeInterpolation (design §5.6, 1×3 window) on `profile`'s range
/// grid, with `ignore` as the ignore id.
pub(super) fn authors_interp(profile: &DatasetProfile, ignore: u32) -> RangeInterp {
    let base = PipelineConfig::authors_test_kitti();
    let Op::RangeInterp(interp) = &base.steps[0].op else { unreachable!("preset is one RangeInterp") };
    debug_assert_eq!(interp.window, Window::W1x3);
    RangeInterp { grid: profile.range_grid, ignore_label: ignore, ..interp.clone() }
}

/// [`authors_interp`] with the run's window, on `aug.interp_grid` when one is set.
pub(super) fn run_interp(aug: &AugmentConfig, profile: &DatasetProfile, ignore: u32) -> RangeInterp {
    let interp = authors_interp(profile, ignore);
    RangeInterp { grid: aug.interp_grid.unwrap_or(interp.grid), window: aug.interp_window, ..interp }
}

/// The pipeline preset `name` for `profile` and `model`; `Ok(None)` when `name` is none of
/// [`PIPELINE_PRESETS`]. Errors name the bad key.
///
/// - `authors-train`: design §5 — flip, rotate, scale, translate, FrustumMix on the model's
///   grid (or `aug.mixer` in its place, Fig. 9b/c), InstanceCopy of the profile's classes,
///   RangeInterpolation. With the paper's model (`ModelConfig::frnet`) it is
///   `PipelineConfig::authors_train_kitti` / `_nuscenes`; SemanticPOSS gets the same steps on its
///   own facts (our choice, see [`crate::data::profile`]).
/// - `authors-test`, `none`: RangeInterpolation alone.
/// - `global`: the mean teacher's view of design §11 (`PipelineConfig::lasermix_view`), then
///   RangeInterpolation; `lasermix-view`: that view alone.
///
/// RangeInterpolation runs on the profile's range grid (or `aug.interp_grid`) with
/// `aug.interp_window` and the model's ignore id, and leaves every preset when
/// `aug.range_interp` is off.
pub fn preset_pipeline(
    name: &str,
    profile: &DatasetProfile,
    model: &ModelConfig,
    aug: &AugmentConfig,
) -> Result<Option<PipelineConfig>, ConfigError> {
    let interp = run_interp(aug, profile, model.ignore_index);
    let mut cfg = match name {
        "authors-train" => {
            let mut cfg = PipelineConfig::authors_train_kitti();
            for step in &mut cfg.steps {
                match &mut step.op {
                    Op::FrustumMix(m) => m.grid = model.grid,
                    Op::InstanceCopy(m) => m.classes = profile.instance_classes.to_vec(),
                    Op::RangeInterp(r) => *r = interp.clone(),
                    _ => {}
                }
            }
            swap_mixer(&mut cfg, &aug.mixer, profile, model)?;
            cfg
        }
        "authors-test" | "none" => PipelineConfig { steps: vec![Step::new(interp)] },
        "global" => {
            let mut cfg = PipelineConfig::lasermix_view();
            cfg.steps.push(Step::new(interp));
            cfg
        }
        "lasermix-view" => PipelineConfig::lasermix_view(),
        _ => return Ok(None),
    };
    if !aug.range_interp {
        cfg.steps.retain(|s| !matches!(s.op, Op::RangeInterp(_)));
    }
    Ok(Some(cfg))
}

/// Replaces the authors' FrustumMix step by `mixer` (Fig. 9b/c), same gate probability.
fn swap_mixer(
    cfg: &mut PipelineConfig,
    mixer: &str,
    profile: &DatasetProfile,
    model: &ModelConfig,
) -> Result<(), ConfigError> {
    let op = match mixer {
        "frustum_mix" => return Ok(()),
        "none" => None,
        "laser_mix" => Some(Op::LaserMix(mixing::LaserMix {
            fov_up_deg: model.grid.fov_up_deg,
            fov_down_deg: model.grid.fov_down_deg,
            ..mixing::LaserMix::default()
        })),
        "polar_mix" => Some(Op::PolarMix(mixing::PolarMix {
            classes: profile.polar_classes.to_vec(),
            ..mixing::PolarMix::default()
        })),
        other => return Err(ConfigError::key("augment.mixer", format!("unknown mixer '{other}'"))),
    };
    match op {
        None => cfg.steps.retain(|s| !matches!(s.op, Op::FrustumMix(_))),
        Some(op) => {
            for step in cfg.steps.iter_mut().filter(|s| matches!(s.op, Op::FrustumMix(_))) {
                step.op = op.clone();
            }
        }
    }
    Ok(())
}

impl DatasetProfile {
    /// Tells a run on data written as `self.kind` about this profile's own sensor, where the
    /// run does not say otherwise: its range grid as `augment.interp_grid`, its sensor's FOV in
    /// `model.overrides.grid` (the model keeps its preset's H×W). A kind's own profile (a
    /// synthetic kitti64 too) changes nothing.
    pub fn apply_to_run(
        &self,
        model: &mut ModelSpec,
        augment: &mut AugmentConfig,
    ) -> Result<(), ConfigError> {
        if self.is_native() {
            return Ok(());
        }
        augment.interp_grid.get_or_insert(self.range_grid);
        let grid = model.overrides.entry("grid").or_insert_with(|| toml::Value::Table(toml::Table::new()));
        let grid = grid
            .as_table_mut()
            .ok_or_else(|| ConfigError::key("model.overrides.grid", "expected a table"))?;
        for (k, v) in [("fov_up_deg", self.sensor.fov_up_deg), ("fov_down_deg", self.sensor.fov_down_deg)] {
            grid.entry(k).or_insert(toml::Value::Float(v as f64));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::DatasetKind;
    use crate::synth::Profile;
    use mixing::GridSpec;

    fn preset(name: &str, kind: DatasetKind) -> Option<PipelineConfig> {
        let aug = AugmentConfig::default();
        preset_pipeline(name, &DatasetProfile::of(kind), &ModelConfig::frnet(kind), &aug).unwrap()
    }

    #[test]
    fn presets_are_the_authors_with_the_paper_model() {
        use DatasetKind::*;
        for kind in [SemanticKitti, ScribbleKitti] {
            assert_eq!(preset("authors-train", kind), Some(PipelineConfig::authors_train_kitti()));
            assert_eq!(preset("authors-test", kind), Some(PipelineConfig::authors_test_kitti()));
        }
        assert_eq!(preset("authors-train", NuScenes), Some(PipelineConfig::authors_train_nuscenes()));
        assert_eq!(preset("authors-test", NuScenes), Some(PipelineConfig::authors_test_nuscenes()));
        for kind in DatasetKind::ALL {
            assert_eq!(preset("lasermix-view", kind), Some(PipelineConfig::lasermix_view()));
            assert_eq!(preset("none", kind), preset("authors-test", kind));
            let global = preset("global", kind).unwrap();
            assert_eq!(global.steps[..4], PipelineConfig::lasermix_view().steps[..]);
            assert_eq!(global.steps[4..], preset("none", kind).unwrap().steps[..]);
            assert_eq!(preset("authors_train", kind), None);
        }
        // POSS: the KITTI steps on its grids, ignore id 13 and our classes, InstanceCopy kept.
        let poss = preset("authors-train", SemanticPoss).unwrap();
        let facts = DatasetProfile::of(SemanticPoss);
        let sensor = SemanticPoss.sensor();
        let mut moved = 0;
        for step in &poss.steps {
            moved += 1;
            match &step.op {
                Op::FrustumMix(m) => assert_eq!(m.grid, GridSpec::new(&sensor, 40, 480)),
                Op::InstanceCopy(m) => assert_eq!(m.classes, facts.instance_classes),
                Op::RangeInterp(r) => {
                    assert_eq!((r.grid, r.ignore_label), (GridSpec::new(&sensor, 40, 1920), 13))
                }
                _ => moved -= 1,
            }
        }
        assert_eq!((moved, poss.steps.len()), (3, 7));
        mixing::Pipeline::new(poss).unwrap();
    }

    #[test]
    fn the_switches_reach_every_preset() {
        let kind = DatasetKind::NuScenes;
        let (profile, model) = (DatasetProfile::of(kind), ModelConfig::frnet_tiny(kind));
        let off = AugmentConfig { range_interp: false, ..AugmentConfig::default() };
        for name in PIPELINE_PRESETS {
            let cfg = preset_pipeline(name, &profile, &model, &off).unwrap().unwrap();
            assert!(cfg.steps.iter().all(|s| !matches!(s.op, Op::RangeInterp(_))), "{name}");
        }
        let polar = AugmentConfig { mixer: "polar_mix".into(), ..AugmentConfig::default() };
        let cfg = preset_pipeline("authors-train", &profile, &model, &polar).unwrap().unwrap();
        let Some(Op::PolarMix(m)) = cfg.steps.iter().map(|s| &s.op).find(|o| matches!(o, Op::PolarMix(_)))
        else {
            panic!("no PolarMix step")
        };
        assert_eq!(m.classes, profile.polar_classes);
        let bad = AugmentConfig { mixer: "mix3d".into(), ..AugmentConfig::default() };
        let e = preset_pipeline("authors-train", &profile, &model, &bad).unwrap_err();
        assert_eq!(e.to_string(), "augment.mixer: unknown mixer 'mix3d'");
        assert_eq!(e.key_name(), Some("augment.mixer"));
        // The FrustumMix grid is the model's, smaller than the paper's here.
        let cfg = preset("authors-train", kind).unwrap();
        let tiny = preset_pipeline("authors-train", &profile, &model, &AugmentConfig::default()).unwrap();
        let grid = |c: &PipelineConfig| {
            c.steps.iter().find_map(|s| if let Op::FrustumMix(m) = &s.op { Some(m.grid) } else { None })
        };
        assert_eq!(grid(&tiny.unwrap()), Some(model.grid));
        assert_eq!(grid(&cfg), Some(GridSpec::nuscenes_frustum()));
    }

    /// What `experiments run` did for a synthetic profile before the profile existed.
    fn old_semi_run_config(p: Profile, model: &mut ModelSpec, augment: &mut AugmentConfig) {
        if p == Profile::Kitti64 {
            return;
        }
        let sensor = p.sensor();
        augment.interp_grid.get_or_insert(GridSpec::new(&sensor, sensor.beams, 1920));
        let grid = model.overrides.entry("grid").or_insert_with(|| toml::Value::Table(toml::Table::new()));
        let grid = grid.as_table_mut().unwrap();
        for (k, v) in [("fov_up_deg", sensor.fov_up_deg), ("fov_down_deg", sensor.fov_down_deg)] {
            grid.entry(k).or_insert(toml::Value::Float(v as f64));
        }
    }

    #[test]
    fn synthetic_profiles_reach_the_run_as_before() {
        let spec = |over: &str| ModelSpec { preset: "frnet-cpu".into(), overrides: over.parse().unwrap() };
        let set = AugmentConfig { interp_grid: Some(GridSpec::kitti_range()), ..AugmentConfig::default() };
        for p in Profile::ALL {
            for over in ["", "point_fusion = false", "grid.fov_up_deg = 4.0", "grid = { height = 16 }"] {
                for aug in [AugmentConfig::default(), set.clone()] {
                    let (mut m1, mut a1) = (spec(over), aug.clone());
                    DatasetProfile::synthetic(p).apply_to_run(&mut m1, &mut a1).unwrap();
                    let (mut m2, mut a2) = (spec(over), aug);
                    old_semi_run_config(p, &mut m2, &mut a2);
                    assert_eq!((&m1, &a1), (&m2, &a2), "{p} {over}");
                    // And so the same pipelines.
                    let model = m1.build(DatasetKind::SemanticKitti).unwrap();
                    assert_eq!(
                        model.grid.fov_up_deg,
                        if over.contains("4.0") { 4.0 } else { p.sensor().fov_up_deg }
                    );
                    let profile = DatasetProfile::of(DatasetKind::SemanticKitti);
                    let train = preset_pipeline("authors-train", &profile, &model, &a1).unwrap().unwrap();
                    let Some(Op::RangeInterp(r)) = train.steps.last().map(|s| &s.op) else { panic!() };
                    assert_eq!(r.grid, a1.interp_grid.unwrap_or(GridSpec::kitti_range()));
                }
            }
        }
        let mut bad = spec("grid = 3");
        let e = DatasetProfile::synthetic(Profile::Poss40)
            .apply_to_run(&mut bad, &mut AugmentConfig::default())
            .unwrap_err();
        assert_eq!(e.to_string(), "model.overrides.grid: expected a table");
        // kitti64 needs nothing, even with a bad override.
        DatasetProfile::synthetic(Profile::Kitti64)
            .apply_to_run(&mut bad, &mut AugmentConfig::default())
            .unwrap();
    }
}
