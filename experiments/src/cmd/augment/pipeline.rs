//! `augment --pipeline`: a whole `mixing::Pipeline` — a TOML config file or a preset — run on
//! scan A, its mixer steps drawing their second scan from the `--other` scans.
//!
//! The mixers' source is the `--other` list alone, in the order given: scan A is not in it (give
//! it again with `--other` to let a mixer draw it). Each mixer records the index it drew, so a
//! `--plan` replays only with the same `--other` list; it goes through `Pipeline::apply`, which
//! also checks that the plan's steps are this pipeline's steps.
//!
//! Presets are training's own (`frnet::train::preset_pipeline`) for `--dataset`'s profile, the
//! paper's model (`ModelConfig::frnet`) and the default `[augment]`: `authors-train` is what
//! training runs with the `frnet` preset (`PipelineConfig::authors_train_kitti` /
//! `_nuscenes`; on SemanticPOSS the KITTI steps on POSS's grids, ignore id and our
//! InstanceCopy classes), `authors-test` and `none` RangeInterpolation alone, `global` the
//! mean teacher's view then RangeInterpolation, `lasermix-view` that view alone. A TOML file's
//! steps keep their own values (the ops' defaults are KITTI's grids and ignore id 19).

use std::path::Path;

use anyhow::{anyhow, bail, Context, Result};
use frnet::data::{DatasetKind, DatasetProfile};
use frnet::model::ModelConfig;
use frnet::train::{preset_pipeline, AugmentConfig, PIPELINE_PRESETS};
use mixing::{GridSpec, Pipeline, PipelineConfig, PipelinePlan, StepPlan};
use rand_chacha::rand_core::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::ops::Outcome;
use super::{check_common, dataset_kind, finish, load_inputs, read_plan, Args};

/// Runs `--pipeline SPEC` (a preset name or a TOML file).
pub(super) fn run(args: &Args, spec: &Path) -> Result<()> {
    args.flags.reject_all()?;
    let replay = args.plan.as_deref().map(|p| read_plan(p, "pipeline", "--pipeline")).transpose()?;
    check_common(args, replay.is_some())?;
    if args.grid.is_some() && args.png.is_none() {
        bail!("--grid with --pipeline sets only the PNG's grid (the steps' grids are the pipeline's): give --png");
    }
    let kind = dataset_kind(args)?;
    let (name, config) = resolve(spec, kind)?;
    let pipeline = Pipeline::new(config).map_err(|e| anyhow!("{name}: {e}"))?;
    if args.other.is_empty() {
        if let Some((i, step)) =
            pipeline.config().steps.iter().enumerate().find(|(_, s)| s.op.kind().is_mixer() && s.p > 0.0)
        {
            bail!(
                "{name}: steps[{i}] ({}) mixes in a second scan: give one or more with --other (scan A \
                 itself is not drawn)",
                step.op.kind()
            );
        }
    }
    let inputs = load_inputs(args, kind)?;
    let (a, others) = (&inputs.a, &inputs.others);
    let (plan, scan) = match replay {
        Some(v) => {
            let file = args.plan.as_deref().unwrap_or(Path::new("")).display();
            let plan: PipelinePlan =
                serde_json::from_value(v).with_context(|| format!("--plan {file}: not a pipeline plan"))?;
            // A plan of another pipeline is left to `apply`, which names the first step that differs.
            let beyond = plan
                .steps
                .iter()
                .enumerate()
                .find_map(|(i, s)| drawn_index(s).filter(|&k| k >= others.len()).map(|k| (i, s, k)));
            if let (true, Some((i, s, index))) = (fits(&pipeline, &plan), beyond) {
                bail!(
                    "--plan {file}: steps[{i}] ({}) mixed in other scan {index}, but {} --other given; give \
                     the --other list of the run that made the plan",
                    s.kind(),
                    others.len()
                );
            }
            let out = pipeline.apply(&plan, a, others).map_err(|e| anyhow!("--plan {file}: {e}"))?;
            (plan, out)
        }
        None => {
            let mut rng = ChaCha8Rng::seed_from_u64(args.seed.unwrap_or(0));
            pipeline.run(&mut rng, a, others).map_err(|e| anyhow!("{name}: {e}"))?
        }
    };
    scan.validate().with_context(|| format!("{name} produced an invalid scan"))?;
    let profile = DatasetProfile::of(kind);
    let view = args.grid.map_or(profile.frustum_grid, |g| GridSpec::new(&profile.sensor, g.height, g.width));
    let steps = steps_text(&plan);
    let plan = serde_json::to_value(&plan).context("serialising the plan")?;
    let label = spec.display().to_string();
    finish(args, &inputs, &Outcome { plan, scan, view }, Some((&label, steps)))
}

/// The config `--pipeline` names and how errors name it: the file's path, or
/// `--pipeline PRESET`.
fn resolve(spec: &Path, kind: DatasetKind) -> Result<(String, PipelineConfig)> {
    let name = format!("--pipeline {}", spec.display());
    if let Some(p) = spec.to_str() {
        if let Some(config) = preset(p, kind).map_err(|e| anyhow!("{name}: {e}"))? {
            return Ok((name, config));
        }
    }
    let file = spec.display();
    if !spec.exists() && spec.extension().is_none() {
        bail!("--pipeline {file}: no such file, nor a preset ({})", PIPELINE_PRESETS.join(", "));
    }
    let text = std::fs::read_to_string(spec).with_context(|| format!("--pipeline {file}"))?;
    let config = parse_toml(&text).map_err(|e| anyhow!("{file}: {e}"))?;
    Ok((file.to_string(), config))
}

/// The preset `name` for `kind` (module docs): training's, for the paper's model; `None` for
/// a name that is none.
fn preset(name: &str, kind: DatasetKind) -> Result<Option<PipelineConfig>, String> {
    preset_pipeline(name, &DatasetProfile::of(kind), &ModelConfig::frnet(kind), &AugmentConfig::default())
        .map_err(|e| e.to_string())
}

/// A `PipelineConfig` from TOML text. A parse error comes on one line, as
/// `line L, column C: message` (or the message alone, see [`locate`]), where toml's own
/// rendering spans several.
pub fn parse_toml(text: &str) -> Result<PipelineConfig, String> {
    toml::from_str(text).map_err(|e: toml::de::Error| {
        let message: Vec<&str> = e.message().lines().map(str::trim).filter(|l| !l.is_empty()).collect();
        let message = message.join(" ");
        match e.span().and_then(|span| locate(text, span.start, &message)) {
            Some((line, column)) => format!("line {line}, column {column}: {message}"),
            None => message,
        }
    })
}

/// Line and column (1-based) of an error that toml puts at byte `start`. toml puts an error
/// inside a step (an unknown key or op) at the first `[[steps]]` header, as the steps are read
/// through `mixing`'s own map; such an error is placed at the one line that assigns the key, or
/// the `"value"`, its message names in backticks, else nowhere.
fn locate(text: &str, start: usize, message: &str) -> Option<(usize, usize)> {
    let start = start.min(text.len());
    if !text[start..].starts_with("[[") {
        let before = &text[..start];
        let column = before.rsplit('\n').next().unwrap_or("").chars().count() + 1;
        return Some((before.matches('\n').count() + 1, column));
    }
    let name = message.split('`').nth(1)?;
    let quoted = format!("\"{name}\"");
    let mut hits = text.lines().enumerate().filter(|(_, l)| {
        let l = l.trim_start();
        l.strip_prefix(name).is_some_and(|rest| rest.trim_start().starts_with('=')) || l.contains(&quoted)
    });
    let (i, line) = hits.next()?;
    if hits.next().is_some() {
        return None;
    }
    let indent = line.chars().take_while(|c| c.is_whitespace()).count();
    Some((i + 1, indent + 1))
}

/// Whether the plan's steps are the pipeline's, one for one.
fn fits(pipeline: &Pipeline, plan: &PipelinePlan) -> bool {
    let steps = &pipeline.config().steps;
    steps.len() == plan.steps.len() && steps.iter().zip(&plan.steps).all(|(s, p)| s.op.kind() == p.kind())
}

/// Index into the source of the scan a mixer step drew.
fn drawn_index(step: &StepPlan) -> Option<usize> {
    match step {
        StepPlan::FrustumMix(m) => Some(m.index),
        StepPlan::LaserMix(m) => Some(m.index),
        StepPlan::PolarMix(m) => Some(m.index),
        StepPlan::InstanceCopy(m) => Some(m.index),
        _ => None,
    }
}

/// What each step did, for the text summary: `flip, rotate skipped, frustum_mix (other 1), ...`.
fn steps_text(plan: &PipelinePlan) -> String {
    let step = |s: &StepPlan| match (s, drawn_index(s)) {
        (StepPlan::Skipped { of }, _) => format!("{of} skipped"),
        (s, Some(i)) => format!("{} (other {i})", s.kind()),
        (s, None) => s.kind().to_string(),
    };
    plan.steps.iter().map(step).collect::<Vec<_>>().join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;
    use mixing::{Flip, Step};

    #[test]
    fn presets_follow_the_dataset() {
        use DatasetKind::*;
        let p = |name, kind| preset(name, kind).unwrap();
        assert_eq!(p("authors-train", SemanticKitti), Some(PipelineConfig::authors_train_kitti()));
        assert_eq!(p("authors-test", NuScenes), Some(PipelineConfig::authors_test_nuscenes()));
        assert_eq!(p("lasermix-view", SemanticPoss), Some(PipelineConfig::lasermix_view()));
        assert_eq!(p("authors_train", SemanticKitti), None);
        // POSS keeps InstanceCopy, with our classes, as training does.
        let poss = p("authors-train", SemanticPoss).unwrap();
        let copy = poss.steps.iter().find_map(|s| match &s.op {
            mixing::Op::InstanceCopy(m) => Some(m.classes.clone()),
            _ => None,
        });
        assert_eq!(copy.as_deref(), Some(DatasetProfile::of(SemanticPoss).instance_classes));
    }

    /// `augment --pipeline NAME` shows what training runs with the `frnet` preset and the
    /// default `[augment]` (`train = NAME`), on every dataset.
    #[test]
    fn presets_are_what_training_runs() {
        for kind in DatasetKind::ALL {
            for name in ["authors-train", "global", "none"] {
                let (_, config) = resolve(Path::new(name), kind).unwrap();
                let aug = AugmentConfig { train: name.into(), ..AugmentConfig::default() };
                let train = frnet::train::train_pipeline(&aug, kind, &ModelConfig::frnet(kind)).unwrap();
                assert_eq!(&config, train.config(), "{name} on {kind}");
            }
        }
    }

    #[test]
    fn toml_errors_are_one_line_with_the_position() {
        let e =
            parse_toml("[[steps]]\nop = \"flip\"\n\n[[steps]]\nop = \"rotate\"\n  areaz = 3\n").unwrap_err();
        assert!(e.starts_with("line 6, column 3: unknown field `areaz`, expected `range`"), "{e}");
        let e = parse_toml("[[steps]]\nop = \"cutmix\"\n").unwrap_err();
        assert!(e.starts_with("line 2, column 6: unknown variant `cutmix`"), "{e}");
        // Two candidate lines: no position rather than a wrong one.
        let e =
            parse_toml("[[steps]]\nop = \"flip\"\nx = 1\n[[steps]]\nop = \"scale\"\nx = 2\n").unwrap_err();
        assert!(e.starts_with("unknown field `x`"), "{e}");
        let e = parse_toml("steps = []\nseed = 3\n").unwrap_err();
        assert_eq!(e, "line 2, column 1: unknown field `seed`, expected `steps`");
        let e = parse_toml("[[steps]\nop = 1").unwrap_err();
        assert!(e.starts_with("line 1, column "), "{e}");
        assert!(!e.contains('\n'), "{e}");
        let c = parse_toml("[[steps]]\nop = \"flip\"\np = 0.5\n").unwrap();
        assert_eq!(c.steps, [Step::new(Flip::default()).with_p(0.5)]);
    }

    #[test]
    fn steps_text_names_skips_and_draws() {
        let pipeline = Pipeline::new(PipelineConfig::authors_train_kitti()).unwrap();
        let scan = |x: f32| {
            let pts = (0..200).map(|i| [x + i as f32 * 0.1, 5.0, -1.0 + i as f32 * 0.005, 0.5]).collect();
            mixing::Scan::from_xyzi(pts).with_labels(vec![0; 200], None).unwrap()
        };
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let (plan, _) = pipeline.run(&mut rng, &scan(3.0), &vec![scan(4.0), scan(6.0)]).unwrap();
        let text = steps_text(&plan);
        assert!(text.starts_with("flip, rotate, scale, translate, frustum_mix (other "), "{text}");
        assert!(text.ends_with("range_interp"), "{text}");
    }
}
