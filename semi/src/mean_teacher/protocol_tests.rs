//! The small-budget protocol: the shared burn-in cache, given initial weights, and the
//! unlabeled ground truth that only diagnostics see.

use std::path::Path;

use frnet::train::{Event, ScanSet};

use super::tests::{json_lines, run_cfg, vars};
use super::*;
use crate::{LabelSplit, SemiRun};

fn quiet() -> impl FnMut(&Event) {
    |_: &Event| {}
}

/// Run `cfg`, returning the step numbers the observer saw.
fn run_steps(cfg: SemiRunConfig) -> Vec<u64> {
    let mut seen = Vec::new();
    let mut obs = |e: &Event| {
        if let Event::Step { step, .. } = e {
            seen.push(*step);
        }
    };
    SemiRun::new(cfg).unwrap().run(&mut obs).unwrap();
    seen
}

fn folders(dir: &Path) -> Vec<std::path::PathBuf> {
    let mut v: Vec<_> = std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().path()).collect();
    v.sort();
    v
}

#[test]
fn burn_in_is_trained_once_shared_by_every_arm_and_retrained_when_its_settings_change() {
    let root = tempfile::tempdir().unwrap();
    let cache = root.path().join("burn_in");
    let cfg = |arm: &str, mixer: &str, burn_in: u64| {
        let semi = format!("burn_in = {burn_in}\nburn_in_cache = \"{}\"", cache.display());
        let mut c = run_cfg(&root.path().join(arm), mixer, &semi);
        c.train.steps = 4;
        c.train.log_every = 1;
        c
    };
    // Sup.-only trains the burn-in (steps 1–2 reach its observer), then continues to step 4.
    assert_eq!(run_steps(cfg("none", "none", 2)), [1, 2, 3, 4]);
    let made = folders(&cache);
    assert_eq!(made.len(), 1);
    let events = std::fs::read(made[0].join("events.jsonl")).unwrap();
    // Every mixer reuses it: no burn-in step is trained again, the cache is untouched.
    for mixer in ["laser_mix", "frustum_mix"] {
        assert_eq!(run_steps(cfg(mixer, mixer, 2)), [3, 4], "{mixer}");
        let ev = json_lines(&root.path().join(mixer).join("events.jsonl"));
        assert_eq!(ev[0]["start_step"], 2, "{mixer}: the arm starts after the burn-in");
    }
    assert_eq!(folders(&cache), made);
    assert_eq!(std::fs::read(made[0].join("events.jsonl")).unwrap(), events);
    // Another burn-in length (or any setting the burn-in trains with) is another burn-in.
    assert_eq!(run_steps(cfg("none3", "none", 3)), [1, 2, 3, 4]);
    let mut other = cfg("lr", "laser_mix", 2);
    other.schedule.max_lr *= 0.5;
    assert_eq!(run_steps(other), [1, 2, 3, 4]);
    assert_eq!(folders(&cache).len(), 3);
    // Sup.-only with a burn-in is Sup.-only without one, bit for bit.
    let mut plain = cfg("plain", "none", 0);
    plain.semi.as_mut().unwrap().burn_in_cache = None;
    run_steps(plain);
    let weights =
        |arm: &str| std::fs::read(root.path().join(arm).join("checkpoints/last/model.safetensors")).unwrap();
    assert!(weights("none") == weights("plain"), "the burn-in changed Sup.-only");
    // After the shared burn-in the mean teacher trains on: its arm ends elsewhere.
    assert!(weights("laser_mix") != weights("none"));
}

#[test]
fn a_burn_in_longer_than_the_run_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = run_cfg(dir.path(), "laser_mix", "burn_in = 2");
    let err = SemiRun::new(cfg).err().unwrap().to_string();
    assert_eq!(err, "semi.burn_in: 2 is not below loop.steps = 2");
}

/// The mean-teacher step of `cfg`, with the unlabeled scans' label files dropped when `blind`.
pub(super) fn step_of(cfg: &SemiRunConfig, blind: bool) -> MeanTeacherStep {
    let semi = cfg.semi.clone().unwrap();
    let data = cfg.dataset.data_config().unwrap();
    let train = ScanSet::open(&data, frnet::data::Split::Train).unwrap();
    let split = LabelSplit::uniform(train.len(), semi.fraction, semi.split_seed).unwrap();
    let unlabeled = if blind { split.unlabeled_set(&train) } else { split.unlabeled_set_with_truth(&train) };
    let model = cfg.model.build(cfg.kind().unwrap()).unwrap();
    MeanTeacherStep::new(cfg, &model, split.labeled_set(&train), unlabeled).unwrap()
}

#[test]
fn unlabeled_ground_truth_reaches_the_diagnostics_and_no_loss() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = run_cfg(dir.path(), "frustum_mix", "");
    cfg.semi.as_mut().unwrap().threshold = 0.05;
    let (mut seeing, mut blind) = (step_of(&cfg, false), step_of(&cfg, true));
    for step in 0..2 {
        let (a, b) = (seeing.train_step(step, 1e-3).unwrap(), blind.train_step(step, 1e-3).unwrap());
        assert_eq!(a.loss, b.loss, "step {step}: the ground truth changed the loss");
        let (sa, sb) = (a.semi.unwrap(), b.semi.unwrap());
        assert_eq!((sa.sup, sa.mix, sa.consistency), (sb.sup, sb.mix, sb.consistency));
        assert!(sa.pseudo_precision.is_some() && sa.pseudo_recall.is_some() && sa.teacher_accuracy.is_some());
        assert_eq!((sb.pseudo_precision, sb.pseudo_recall, sb.teacher_accuracy), (None, None, None));
        assert_eq!(sa.pseudo_kept_class, sb.pseudo_kept_class);
        assert_eq!(sa.pseudo_kept_class.len(), seeing.model_cfg.num_classes);
    }
    assert_eq!(vars(&seeing.student_vars), vars(&blind.student_vars));
    assert_eq!(vars(&seeing.teacher_vars), vars(&blind.teacher_vars));
    // The scans the step trains on carry no labels at all.
    assert!(seeing.unlabeled_scans(0).unwrap().iter().all(|s| s.semantic.is_none() && s.instance.is_none()));
}

#[test]
fn student_and_teacher_start_from_given_checkpoints() {
    let root = tempfile::tempdir().unwrap();
    let sup = |name: &str, seed: u64| {
        let mut c = run_cfg(&root.path().join(name), "none", "");
        c.train.seed = seed;
        SemiRun::new(c).unwrap().run(&mut quiet()).unwrap();
        root.path().join(name).join("checkpoints/last")
    };
    let (a, b) = (sup("a", 0), sup("b", 1));
    let load = |dir: &Path| {
        let mut c = run_cfg(root.path(), "none", "");
        c.train.seed = 7;
        let model = c.model.build(c.kind().unwrap()).unwrap();
        let (v, _) = frnet::model::build_model(&model, Some(3), &candle_core::Device::Cpu).unwrap();
        frnet::checkpoint::load_weights(dir, &v).unwrap();
        vars(&v)
    };
    let semi = format!("init_student = \"{}\"\ninit_teacher = \"{}\"", a.display(), b.display());
    let cfg = run_cfg(&root.path().join("mt"), "laser_mix", &semi);
    let step = step_of(&cfg, false);
    assert_eq!(vars(&step.student_vars), load(&a));
    assert_eq!(vars(&step.teacher_vars), load(&b));
    // Without init_teacher the teacher is a copy of the given student.
    let cfg = run_cfg(&root.path().join("mt2"), "laser_mix", &format!("init_student = \"{}\"", a.display()));
    assert_eq!(vars(&step_of(&cfg, false).teacher_vars), load(&a));
    // A checkpoint of another model is refused, naming the key.
    let mut other =
        run_cfg(&root.path().join("mt3"), "laser_mix", &format!("init_student = \"{}\"", a.display()));
    other.model.preset = "frnet-cpu".into();
    let model = other.model.build(other.kind().unwrap()).unwrap();
    let data = other.dataset.data_config().unwrap();
    let train = ScanSet::open(&data, frnet::data::Split::Train).unwrap();
    let split = LabelSplit::uniform(train.len(), 0.34, 0).unwrap();
    let err = MeanTeacherStep::new(&other, &model, split.labeled_set(&train), split.unlabeled_set(&train))
        .err()
        .unwrap()
        .to_string();
    assert!(
        err.starts_with("semi.init_student: ")
            && err.ends_with("holds another model than this run's [model]"),
        "{err}"
    );
}

#[test]
fn clipped_gradient_norms_are_measured_and_within_the_clip() {
    for clip in [10.0, 0.5] {
        let dir = tempfile::tempdir().unwrap();
        let mut cfg = run_cfg(dir.path(), "laser_mix", "");
        cfg.train.grad_clip = Some(clip);
        SemiRun::new(cfg).unwrap().run(&mut quiet()).unwrap();
        let steps: Vec<_> = json_lines(&dir.path().join("events.jsonl"))
            .into_iter()
            .filter(|e| e["type"] == "step")
            .collect();
        assert_eq!(steps.len(), 2);
        for e in &steps {
            let (before, after) =
                (e["grad_norm"].as_f64().unwrap(), e["grad_norm_clipped"].as_f64().unwrap());
            if before > clip {
                assert!(after <= clip && after > 0.99 * clip, "clip {clip}: {before} -> {after}");
            } else {
                assert_eq!(after, before, "clip {clip}: nothing to clip");
            }
        }
        if clip < 1.0 {
            assert!(steps.iter().all(|e| e["grad_norm"].as_f64().unwrap() > clip), "the small clip must act");
        }
    }
}
