//! `[augment] corrupt = { corruption = "fog", level = "moderate", p = 0.5 }` (or a list of
//! them): Robo3D's corruptions as training augmentations, so a grid can ask whether training
//! under simulated fog makes a model robust to fog. Each entry becomes one `corrupt` step of
//! the training pipeline, gated by `p` as every pipeline step is, with training-id labels.

use mixing::corrupt::{Corruption, Level, Robo3dSet};
use mixing::{Op, PipelineConfig, Step};
use serde::{Deserialize, Deserializer, Serialize};

use crate::config_error::ConfigError;
use crate::data::DatasetKind;
use crate::eval::corrupted::{by_name, robo3d_set, training_corrupt};

/// One corruption step of the training pipeline.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CorruptAug {
    #[serde(deserialize_with = "by_name")]
    pub corruption: Corruption,
    #[serde(deserialize_with = "by_name")]
    pub level: Level,
    /// The step's probability, its pipeline gate (default 1, as for every step).
    #[serde(default = "one")]
    pub p: f64,
    /// Whose sensor and parameters: default the run's dataset's (filled in when the run is
    /// resolved, as for `eval.corrupt`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dataset: Option<Robo3dSet>,
}

fn one() -> f64 {
    1.0
}

impl CorruptAug {
    /// The pipeline step on scans of `kind` (training ids).
    pub fn step(&self, kind: DatasetKind) -> Step {
        let set = self.dataset.unwrap_or_else(|| robo3d_set(kind));
        Step::new(Op::Corrupt(training_corrupt(self.corruption, self.level, set, kind))).with_p(self.p)
    }

    /// `p` in [0, 1]; the error names `key` (`augment.corrupt[0]`).
    pub fn validate(&self, key: &str) -> Result<(), ConfigError> {
        if !(0.0..=1.0).contains(&self.p) {
            return Err(ConfigError::key(format!("{key}.p"), format!("{} must lie in [0, 1]", self.p)));
        }
        Ok(())
    }
}

/// Puts `steps` before the pipeline's closing RangeInterpolation (or at its end when it has
/// none): the sensor degrades the scan and the interpolation then sees the degraded scan, as
/// it does at test time under `eval.corrupt`.
pub fn insert_corrupt_steps(cfg: &mut PipelineConfig, steps: Vec<Step>) {
    let at = match cfg.steps.last() {
        Some(s) if matches!(s.op, Op::RangeInterp(_)) => cfg.steps.len() - 1,
        _ => cfg.steps.len(),
    };
    cfg.steps.splice(at..at, steps);
}

/// One table or a list of them.
pub fn one_or_many<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<CorruptAug>, D::Error> {
    // An untagged enum would say only "did not match any variant": type the shape first, so a
    // bad name or key comes back with its own message.
    let v = toml::Value::deserialize(d)?;
    let typed = match v {
        toml::Value::Array(_) => v.try_into::<Vec<CorruptAug>>(),
        toml::Value::Table(_) => v.try_into::<CorruptAug>().map(|c| vec![c]),
        other => {
            let why = format!("expected a table {{ corruption, level, p }} or a list of them, got {other}");
            return Err(serde::de::Error::custom(why));
        }
    };
    typed.map_err(|e| serde::de::Error::custom(e.message().trim()))
}

#[cfg(test)]
mod tests {
    use crate::data::DatasetKind;
    use crate::model::ModelConfig;
    use crate::train::{train_pipeline, TrainConfig};
    use mixing::corrupt::{Corruption, Level, Robo3dSet};
    use mixing::Op;

    const BASE: &str =
        "output = \"x\"\n[dataset]\nsynthetic = \"kitti64\"\n[model]\npreset = \"frnet-tiny\"\n";

    fn run(extra: &str) -> Result<TrainConfig, String> {
        <TrainConfig>::from_toml(&format!("{BASE}{extra}"), "run.toml").map_err(|e| e.to_string())
    }

    #[test]
    fn the_training_axis_puts_a_corrupt_step_with_training_ids_before_range_interp() {
        let cfg =
            run("[augment]\ncorrupt = { corruption = \"fog\", level = \"moderate\", p = 0.5 }\n").unwrap();
        let cfg = cfg.resolved().unwrap();
        let model = ModelConfig::frnet_tiny(DatasetKind::SemanticKitti);
        let steps =
            train_pipeline(&cfg.augment, DatasetKind::SemanticKitti, &model).unwrap().config().steps.clone();
        let plain = train_pipeline(&Default::default(), DatasetKind::SemanticKitti, &model).unwrap();
        assert_eq!(steps.len(), plain.config().steps.len() + 1);
        let (corrupt, last) = (&steps[steps.len() - 2], &steps[steps.len() - 1]);
        assert!(matches!(last.op, Op::RangeInterp(_)), "{last:?}");
        let Op::Corrupt(t) = &corrupt.op else { panic!("{corrupt:?}") };
        assert_eq!(corrupt.p, 0.5);
        assert_eq!(
            (t.corruption, t.level, t.dataset),
            (Corruption::Fog, Level::Moderate, Robo3dSet::Semantickitti)
        );
        assert_eq!(t.noise_label, Some(19), "the training ignore id, not Robo3D's raw 21");
        assert_eq!(t.vehicle_classes, Some(vec![vec![0], vec![1], vec![2], vec![3], vec![4]]));
        // A list, p defaulting to 1; without RangeInterpolation the steps close the pipeline.
        let two = "[augment]\nrange_interp = false\ncorrupt = [{ corruption = \"fog\", level = \"light\" }, \
                   { corruption = \"crosstalk\", level = \"heavy\", p = 0.25 }]\n";
        let cfg = run(two).unwrap();
        let steps =
            train_pipeline(&cfg.augment, DatasetKind::SemanticKitti, &model).unwrap().config().steps.clone();
        let tail: Vec<(f64, Corruption)> = steps[steps.len() - 2..]
            .iter()
            .map(|s| match &s.op {
                Op::Corrupt(t) => (s.p, t.corruption),
                other => panic!("{other:?}"),
            })
            .collect();
        assert_eq!(tail, [(1.0, Corruption::Fog), (0.25, Corruption::Crosstalk)]);
        // A synthetic nuscenes32 corrupts as nuScenes-C (32 beams) in KITTI's label space.
        let nus = run("[augment]\ncorrupt = { corruption = \"beam_missing\", level = \"light\" }\n").unwrap();
        let nus = TrainConfig {
            dataset: crate::train::DatasetSpec {
                synthetic: Some(crate::synth::Profile::Nuscenes32),
                ..nus.dataset.clone()
            },
            ..nus
        };
        let nus = nus.resolved().unwrap();
        assert_eq!(nus.augment.corrupt[0].dataset, Some(Robo3dSet::Nuscenes));
        assert_eq!(nus.augment.corrupt[0].step(DatasetKind::SemanticKitti).op, {
            Op::Corrupt(crate::eval::corrupted::training_corrupt(
                Corruption::BeamMissing,
                Level::Light,
                Robo3dSet::Nuscenes,
                DatasetKind::SemanticKitti,
            ))
        });
    }

    #[test]
    fn bad_corrupt_entries_name_key_and_value() {
        let err = |extra: &str| run(extra).unwrap_err();
        let e = err("[augment]\ncorrupt = { corruption = \"fog\", level = \"heavy\", p = 1.5 }\n");
        assert_eq!(e, "run.toml: augment.corrupt[0].p: 1.5 must lie in [0, 1]");
        let e = err("[augment]\ncorrupt = { corruption = \"fgo\", level = \"heavy\" }\n");
        assert!(e.contains("invalid corruption = fgo") && !e.contains('\n'), "{e}");
        let e = err("[augment]\ncorrupt = [{ corruption = \"fog\", level = \"medium\" }]\n");
        assert!(e.contains("invalid level = medium") && !e.contains('\n'), "{e}");
        let e = err("[augment]\ncorrupt = \"fog\"\n");
        assert!(e.contains("expected a table"), "{e}");
        let e = err("[eval]\ncorrupt = { corruption = \"fog\", level = \"heavy\", p = 0.5 }\n");
        assert!(e.contains("unknown field `p`"), "{e}");
    }
}
