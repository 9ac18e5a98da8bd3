//! End-to-end runs on a tiny synthetic dataset: every mixer, determinism, the teacher's BN.

use std::path::Path;
use std::sync::OnceLock;

use frnet::synth::{write_dataset, SynthConfig};

use candle_nn::VarMap;
use frnet::train::{ScanSet, TrainStep};

use super::*;
use crate::{LabelSplit, MixerKind, SemiRun, SemiRunConfig};

/// 2 sequences × 3 scans, written once for all tests (00 trains, 01 validates).
fn data() -> &'static Path {
    static DATA: OnceLock<tempfile::TempDir> = OnceLock::new();
    DATA.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let cfg = SynthConfig { sequences: 2, scans_per_sequence: 3, ..Default::default() };
        write_dataset(&cfg, dir.path(), &mut |_, _| {}).unwrap();
        dir
    })
    .path()
}

pub(super) fn run_cfg(out: &Path, mixer: &str, semi: &str) -> SemiRunConfig {
    let text = format!(
        r#"
output = "{out}"
[dataset]
format = "semantickitti"
root = "{root}"
train_sequences = ["00"]
val_sequences = ["01"]
max_points = 3000
max_val_scans = 1
[model]
preset = "frnet-tiny"
[loop]
steps = 2
batch_size = 1
val_every = 1
log_every = 1
grad_clip = 10.0
[semi]
mixer = "{mixer}"
fraction = 0.34
threshold = 0.0
{semi}
"#,
        out = out.display(),
        root = data().display()
    );
    SemiRunConfig::from_toml(&text, "test.toml").unwrap()
}

pub(super) fn semi_of(cfg: &mut SemiRunConfig) -> &mut crate::SemiConfig {
    cfg.semi.as_mut().unwrap()
}

pub(super) fn vars(v: &VarMap) -> std::collections::BTreeMap<String, Vec<f32>> {
    let data = v.data().lock().unwrap();
    data.iter().map(|(n, t)| (n.clone(), t.as_tensor().flatten_all().unwrap().to_vec1().unwrap())).collect()
}

/// The mean-teacher step of `cfg` on its split, outside a run.
fn mt_step(cfg: &SemiRunConfig) -> MeanTeacherStep {
    let semi = cfg.semi.clone().unwrap();
    let data = cfg.dataset.data_config().unwrap();
    let train = ScanSet::open(&data, frnet::data::Split::Train).unwrap();
    let split = LabelSplit::uniform(train.len(), semi.fraction, semi.split_seed).unwrap();
    let model = cfg.model.build(cfg.kind().unwrap()).unwrap();
    MeanTeacherStep::new(cfg, &model, split.labeled_set(&train), split.unlabeled_set(&train)).unwrap()
}

pub(super) fn json_lines(path: &Path) -> Vec<serde_json::Value> {
    let text = std::fs::read_to_string(path).unwrap();
    text.lines().map(|l| serde_json::from_str(l).unwrap()).collect()
}

#[test]
fn every_mixer_runs_end_to_end() {
    for (mixer, extra) in [
        ("frustum_mix", ""),
        ("laser_mix", ""),
        ("polar_mix", "unlabeled_ratio = 2"),
        ("identity", ""),
        ("none", ""),
    ] {
        let dir = tempfile::tempdir().unwrap();
        let cfg = run_cfg(dir.path(), mixer, extra);
        let mut run = SemiRun::new(cfg).unwrap();
        assert_eq!((run.split.labeled.len(), run.split.unlabeled.len()), (1, 2));
        let outcome = run.run(&mut |_: &frnet::train::Event| {}).unwrap();
        assert_eq!(outcome.steps, 2);
        assert_eq!(outcome.report().unwrap().scans, 1);
        let out = dir.path();
        let events = json_lines(&out.join("events.jsonl"));
        let kinds: Vec<&str> = events.iter().map(|e| e["type"].as_str().unwrap()).collect();
        assert_eq!(kinds.iter().filter(|k| **k == "step").count(), 2, "{mixer}");
        assert_eq!(kinds.iter().filter(|k| **k == "eval").count(), 2, "{mixer}");
        assert_eq!((kinds[0], *kinds.last().unwrap()), ("start", "summary"), "{mixer}");
        assert_eq!(events[0]["schema"], frnet::train::EVENTS_SCHEMA, "{mixer}");
        for e in events.iter().filter(|e| e["type"] == "step") {
            let (loss, sup) = (e["loss"]["total"].as_f64().unwrap(), e["loss"]["point_ce"].as_f64().unwrap());
            assert!(loss.is_finite() && sup > 0.0, "{mixer}: {e}");
            if mixer == "none" {
                assert!(e.get("semi").is_none(), "{mixer}: a supervised step has no semi part");
            } else {
                let s = &e["semi"];
                assert!(s["mix"].as_f64().unwrap() > 0.0 && s["consistency"].as_f64().unwrap() >= 0.0);
                assert_eq!(s["pseudo_kept"], 1.0, "{mixer}: threshold 0 keeps all");
                assert!(loss >= s["sup"].as_f64().unwrap(), "{mixer}");
            }
        }
        let evaluated = if mixer == "none" { "student" } else { "teacher" };
        assert!(events.iter().filter(|e| e["type"] == "eval").all(|e| e["model"] == evaluated), "{mixer}");
        for f in
            ["split/labeled.txt", "split/unlabeled.txt", "config.toml", "checkpoints/last/model.safetensors"]
        {
            assert!(out.join(f).is_file(), "{mixer}: {f}");
        }
        assert_eq!(out.join("checkpoints/last/student.safetensors").is_file(), mixer != "none", "{mixer}");
        // The config file reads back; a second run on the saved split folder reuses it.
        let mut again =
            SemiRunConfig::from_toml(&std::fs::read_to_string(out.join("config.toml")).unwrap(), "c")
                .unwrap();
        semi_of(&mut again).split_dir = Some(out.join("split"));
        semi_of(&mut again).split_seed = 99;
        assert_eq!(SemiRun::new(again).unwrap().split, run.split, "{mixer}");
    }
}

/// Events without their timing fields, for comparing two runs.
pub(super) fn untimed(mut events: Vec<serde_json::Value>) -> Vec<serde_json::Value> {
    for e in &mut events {
        if let Some(o) = e.as_object_mut() {
            for k in ["step_s", "points_per_s", "seconds", "elapsed_s"] {
                o.remove(k);
            }
        }
    }
    events
}

/// A mean-teacher run resumed from its step-2 checkpoint ends bit for bit where the
/// uninterrupted run ends: teacher, student, optimiser and the events file.
#[test]
fn a_resumed_mean_teacher_run_is_bit_identical() {
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let cfg = |out: &Path| {
        let mut c = run_cfg(out, "frustum_mix", "");
        (c.train.steps, c.train.val_every, c.train.keep_every) = (4, 2, 2);
        c
    };
    SemiRun::new(cfg(a.path())).unwrap().run(&mut |_: &frnet::train::Event| {}).unwrap();
    // b as a run killed after step 3 leaves it: the whole events file (resume cuts it back) and
    // the step-2 checkpoint.
    let ck = b.path().join("checkpoints/step-000002");
    std::fs::create_dir_all(&ck).unwrap();
    for f in std::fs::read_dir(a.path().join("checkpoints/step-000002")).unwrap() {
        let f = f.unwrap();
        std::fs::copy(f.path(), ck.join(f.file_name())).unwrap();
    }
    std::fs::copy(a.path().join("events.jsonl"), b.path().join("events.jsonl")).unwrap();
    let mut resumed = SemiRun::new(cfg(b.path())).unwrap();
    resumed.resume(&ck).unwrap();
    assert_eq!(resumed.step(), 2);
    resumed.run(&mut |_: &frnet::train::Event| {}).unwrap();
    for f in ["model.safetensors", "student.safetensors", "optimizer.safetensors"] {
        let (x, y) = (a.path().join("checkpoints/last").join(f), b.path().join("checkpoints/last").join(f));
        assert!(std::fs::read(&x).unwrap() == std::fs::read(&y).unwrap(), "{f} differs after resume");
    }
    let ea = untimed(json_lines(&a.path().join("events.jsonl")));
    let eb = untimed(json_lines(&b.path().join("events.jsonl")));
    // The resumed file holds a second start event (start_step 2); everything else is the same.
    let eb: Vec<_> = eb.into_iter().filter(|e| !(e["type"] == "start" && e["start_step"] == 2)).collect();
    assert_eq!(ea, eb);
}

#[test]
fn first_step_is_deterministic_and_teacher_keeps_its_bn() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = run_cfg(dir.path(), "laser_mix", "");
    semi_of(&mut cfg).threshold = 0.9;
    let first_step = |cfg: &SemiRunConfig| {
        let mut s = mt_step(cfg);
        assert_eq!(vars(&s.teacher_vars), vars(&s.student_vars), "step 0: the teacher is a copy");
        let t0 = vars(&s.teacher_vars);
        let r = s.train_step(0, 1e-3).unwrap();
        let (t1, s1) = (vars(&s.teacher_vars), vars(&s.student_vars));
        let next = s.train_step(1, 1e-3).unwrap();
        (r, t0, t1, s1, next.semi.unwrap().consistency)
    };
    let (a, t0, t1, s1, next_consistency) = first_step(&cfg);
    let (b, ..) = first_step(&cfg);
    let (sa, sb) = (a.semi.clone().unwrap(), b.semi.clone().unwrap());
    // Step 0: teacher = student on the same batches, so the consistency term is exactly 0.
    assert!(a.loss.total.is_finite() && sa.mix > 0.0 && sa.consistency == 0.0);
    assert!(next_consistency > 0.0, "after one step the two differ");
    assert_eq!((a.loss.total, &sa), (b.loss.total, &sb), "same seed");
    let mut other = cfg.clone();
    other.train.seed = 5;
    assert_ne!(first_step(&other).0.loss.total, a.loss.total, "another seed, another step");
    let (mut stats, mut params) = (0, 0);
    for (name, t) in &t1 {
        let ema: Vec<f32> = t0[name].iter().zip(&s1[name]).map(|(t, s)| t * 0.99f32 + s * 0.01f32).collect();
        if frnet::params::is_parameter(name) {
            let close = t.iter().zip(&ema).all(|(x, y)| (x - y).abs() <= 1e-6 * (1.0 + y.abs()));
            assert!(close, "{name}: parameters follow the EMA");
            params += 1;
        } else if t != &t0[name] {
            // The teacher's own training-mode forwards moved them; the EMA did not.
            assert_ne!(t, &ema, "{name}: running statistics are not averaged");
            assert_ne!(t, &s1[name], "{name}");
            stats += 1;
        }
    }
    assert!(params > 0 && stats > 0, "{params} parameters, {stats} moved statistics");
    let roles = |c: &SemiRunConfig| mt_step(c).eval_models().iter().map(|(r, _)| *r).collect::<Vec<_>>();
    assert_eq!(roles(&cfg), ["teacher"], "the teacher is the evaluated model");
    semi_of(&mut cfg).eval_student = true;
    assert_eq!(roles(&cfg), ["teacher", "student"]);
}

#[test]
fn config_errors_name_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let err = |semi: &str| {
        let mut cfg = run_cfg(dir.path(), "laser_mix", "");
        let fraction = if semi.starts_with("fraction") { "" } else { "fraction = 0.34\n" };
        cfg.semi = Some(toml::from_str(&format!("mixer = \"laser_mix\"\n{fraction}{semi}")).unwrap());
        match SemiRun::new(cfg) {
            Ok(_) => panic!("{semi}: accepted"),
            Err(e) => e.to_string(),
        }
    };
    let mut cfg = run_cfg(dir.path(), "frustum_mix", "");
    semi_of(&mut cfg).fraction = 1.0;
    let e = SemiRun::new(cfg.clone()).err().unwrap().to_string();
    assert_eq!(e, "semi.fraction: 1 leaves no unlabeled scans for mixer frustum_mix");
    semi_of(&mut cfg).mixer = MixerKind::None;
    assert!(SemiRun::new(cfg).is_ok(), "fraction 1 without a mixer is plain supervised training");
    for (semi, key) in [
        ("fraction = 1.5", "semi.fraction"),
        ("threshold = -0.1", "semi.threshold"),
        ("threshold = 1.5", "semi.threshold"),
        ("consistency_weight = -1.0", "semi.consistency_weight"),
        ("mix_weight = nan", "semi.mix_weight"),
        ("ema_momentum = 2.0", "semi.ema_momentum"),
        ("unlabeled_ratio = 0", "semi.unlabeled_ratio"),
    ] {
        let e = err(semi);
        assert!(e.starts_with(key), "{semi}: {e}");
    }
}

/// Wall time of one semi step for `frnet-cpu` at 20 000 points, batch 1 (laser_mix):
/// `cargo test -p semi --release -- --ignored step_timing --nocapture`.
#[test]
#[ignore]
fn step_timing() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = run_cfg(dir.path(), "laser_mix", "");
    cfg.model.preset = "frnet-cpu".into();
    cfg.dataset.max_points = Some(20_000);
    semi_of(&mut cfg).threshold = 0.9;
    let mut s = mt_step(&cfg);
    for step in 0..3 {
        let t0 = std::time::Instant::now();
        let r = s.train_step(step, 1e-3).unwrap();
        eprintln!(
            "step {step}: {:.2} s (loss {:.3}, kept {:.3})",
            t0.elapsed().as_secs_f64(),
            r.loss.total,
            r.semi.unwrap().pseudo_kept
        );
    }
}
