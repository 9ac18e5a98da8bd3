//! End-to-end runs on a tiny synthetic dataset: every mixer, determinism, the teacher's BN.

use std::path::Path;
use std::sync::OnceLock;

use frnet::synth::{write_dataset, SynthConfig};

use super::*;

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

fn run_cfg(out: &Path, mixer: &str, semi: &str) -> SemiRunConfig {
    let text = format!(
        r#"
[train]
output = "{out}"
[train.data]
dataset = "semantickitti"
root = "{root}"
train_sequences = ["00"]
val_sequences = ["01"]
max_points = 3000
max_val_scans = 1
[train.model]
preset = "frnet-tiny"
[train.loop]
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

fn vars(v: &VarMap) -> std::collections::BTreeMap<String, Vec<f32>> {
    let data = v.data().lock().unwrap();
    data.iter().map(|(n, t)| (n.clone(), t.as_tensor().flatten_all().unwrap().to_vec1().unwrap())).collect()
}

#[test]
fn every_mixer_runs_end_to_end() {
    for (mixer, extra) in
        [("frustum_mix", ""), ("laser_mix", ""), ("polar_mix", "unlabeled_ratio = 2"), ("none", "")]
    {
        let dir = tempfile::tempdir().unwrap();
        let cfg = run_cfg(dir.path(), mixer, extra);
        let mut mt = MeanTeacher::new(cfg).unwrap();
        assert_eq!((mt.split.labeled.len(), mt.split.unlabeled.len()), (1, 2));
        let mut events = Vec::new();
        let outcome = mt.run(&mut |e: &Event| events.push(e.clone())).unwrap();
        assert_eq!(outcome.steps, 2);
        assert_eq!(outcome.report.scans, 1);
        let steps: Vec<_> = events
            .iter()
            .filter_map(|e| match e {
                Event::Step { loss, sup, mix, consistency, pseudo_kept, .. } => {
                    Some((*loss, *sup, *mix, *consistency, *pseudo_kept))
                }
                _ => None,
            })
            .collect();
        assert_eq!(steps.len(), 2, "{mixer}");
        for (loss, sup, mix, cons, kept) in steps {
            assert!(loss.is_finite() && sup.is_finite() && sup > 0.0, "{mixer}: {loss} {sup}");
            if mixer == "none" {
                assert_eq!((mix, cons, loss), (0.0, 0.0, sup));
            } else {
                assert!(mix > 0.0 && cons >= 0.0 && kept == 1.0, "{mixer}: threshold 0 keeps all");
                assert!(loss >= sup, "{mixer}");
            }
        }
        assert_eq!(events.iter().filter(|e| matches!(e, Event::Eval { .. })).count(), 2, "{mixer}");
        let out = dir.path();
        let lines = std::fs::read_to_string(out.join("events.jsonl")).unwrap();
        let kinds: Vec<String> = lines
            .lines()
            .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()["type"].as_str().unwrap().into())
            .collect();
        assert_eq!(kinds, ["start", "step", "eval", "step", "eval", "summary"], "{mixer}");
        for f in
            ["split/labeled.txt", "split/unlabeled.txt", "config.toml", "checkpoints/final/model.safetensors"]
        {
            assert!(out.join(f).is_file(), "{mixer}: {f}");
        }
        // The final checkpoint is the evaluated model's weights.
        let saved = VarMap::new();
        frnet::model::Frnet::new(VarBuilder::from_varmap(&saved, DType::F32, &Device::Cpu), &mt.model_cfg)
            .unwrap();
        frnet::checkpoint::load_weights(&out.join("checkpoints/final"), &saved).unwrap();
        assert_eq!(vars(&saved), vars(mt.eval_vars()), "{mixer}");
        // The config file reads back; a second run on the saved split folder reuses it.
        let mut again =
            SemiRunConfig::from_toml(&std::fs::read_to_string(out.join("config.toml")).unwrap(), "c")
                .unwrap();
        again.semi.split_dir = Some(out.join("split"));
        again.semi.split_seed = 99;
        assert_eq!(MeanTeacher::new(again).unwrap().split, mt.split, "{mixer}");
    }
}

#[test]
fn first_step_is_deterministic_and_teacher_keeps_its_bn() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = run_cfg(dir.path(), "laser_mix", "");
    cfg.semi.threshold = 0.9;
    let first_step = |cfg: &SemiRunConfig| {
        let mut mt = MeanTeacher::new(cfg.clone()).unwrap();
        let Engine::Semi(s) = &mut mt.engine else { unreachable!() };
        assert_eq!(vars(&s.teacher_vars), vars(&s.student_vars), "step 0: the teacher is a copy");
        let t0 = vars(&s.teacher_vars);
        let r = s.train_step(0, 1e-3).unwrap();
        let (t1, s1) = (vars(&s.teacher_vars), vars(&s.student_vars));
        let next = s.train_step(1, 1e-3).unwrap();
        (r, t0, t1, s1, next.consistency)
    };
    let (a, t0, t1, s1, next_consistency) = first_step(&cfg);
    let (b, ..) = first_step(&cfg);
    // Step 0: teacher = student on the same batches, so the consistency term is exactly 0.
    assert!(a.loss.is_finite() && a.mix > 0.0 && a.consistency == 0.0);
    assert!(next_consistency > 0.0, "after one step the two differ");
    assert_eq!((a.loss, a.sup, a.mix, a.consistency), (b.loss, b.sup, b.mix, b.consistency), "same seed");
    let mut other = cfg.clone();
    other.train.train.seed = 5;
    assert_ne!(first_step(&other).0.loss, a.loss, "another seed, another step");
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
}

#[test]
fn config_errors_name_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let err = |semi: &str| {
        let mut cfg = run_cfg(dir.path(), "laser_mix", "");
        let fraction = if semi.starts_with("fraction") { "" } else { "fraction = 0.34\n" };
        cfg.semi = toml::from_str(&format!("mixer = \"laser_mix\"\n{fraction}{semi}")).unwrap();
        match MeanTeacher::new(cfg) {
            Ok(_) => panic!("{semi}: accepted"),
            Err(e) => e.to_string(),
        }
    };
    let mut cfg = run_cfg(dir.path(), "frustum_mix", "");
    cfg.semi.fraction = 1.0;
    let e = MeanTeacher::new(cfg.clone()).err().unwrap().to_string();
    assert_eq!(e, "semi.fraction: 1 leaves no unlabeled scans for mixer frustum_mix");
    cfg.semi.mixer = MixerKind::None;
    assert!(MeanTeacher::new(cfg).is_ok(), "fraction 1 without a mixer is plain supervised training");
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
    cfg.train.model.preset = "frnet-cpu".into();
    cfg.train.data.max_points = Some(20_000);
    cfg.semi.threshold = 0.9;
    let mut mt = MeanTeacher::new(cfg).unwrap();
    let Engine::Semi(s) = &mut mt.engine else { unreachable!() };
    for step in 0..3 {
        let t0 = std::time::Instant::now();
        let r = s.train_step(step, 1e-3).unwrap();
        eprintln!(
            "step {step}: {:.2} s (loss {:.3}, kept {:.3})",
            t0.elapsed().as_secs_f64(),
            r.loss,
            r.pseudo_kept
        );
    }
}
