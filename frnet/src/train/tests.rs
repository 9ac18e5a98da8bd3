//! Training tests: a tiny model overfits one synthetic scan; the loss falls on a real scan.

use candle_core::{Device, Tensor};
use mixing::Scan;

use super::*;
use crate::batch::Batch;
use crate::data::DatasetKind;
use crate::metrics::ConfusionMatrix;
use crate::model::ModelConfig;
use crate::optim::{AdamW, AdamWConfig, OneCycle, OneCycleConfig};
use crate::synth::{generate_scan, SynthConfig};
use crate::train::Event;

/// Every `k`-th point, so tests stay fast on 120k-point scans.
fn subsample(scan: &Scan, k: usize) -> Scan {
    let idx: Vec<usize> = (0..scan.len()).step_by(k).collect();
    scan.select(&idx)
}

/// Trains `cfg` on one fixed scan for `steps` steps; returns the losses and the final report.
fn fit(cfg: &ModelConfig, scan: &Scan, steps: u64, lr: f64) -> (Vec<f64>, crate::metrics::SegReport) {
    let (vm, model) = crate::model::build_model(cfg, Some(0), &Device::Cpu).unwrap();
    let mut opt = AdamW::new(&vm, AdamWConfig::default()).unwrap();
    let sched = OneCycle::new(OneCycleConfig { max_lr: lr, ..Default::default() }, steps);
    let batch = Batch::new(std::slice::from_ref(scan), cfg, &Device::Cpu).unwrap();
    let loss_cfg = LossConfig::default();
    let mut losses = Vec::new();
    for step in 0..steps {
        let out = model.forward_t(&batch, true).unwrap();
        let (loss, parts) = frnet_loss(&out, &batch, &loss_cfg, cfg.ignore_index).unwrap();
        assert!(parts.total.is_finite(), "step {step}: {parts:?}");
        losses.push(parts.total);
        opt.step(&loss.backward().unwrap(), sched.lr_at(step)).unwrap();
    }
    let names: Vec<String> = (0..cfg.num_classes - 1).map(|c| format!("c{c}")).collect();
    let names: Vec<&str> = names.iter().map(String::as_str).collect();
    let score = |logits: Tensor| {
        let pred: Vec<u32> =
            logits.narrow(1, 0, cfg.num_classes - 1).unwrap().argmax(1).unwrap().to_vec1().unwrap();
        let mut cm = ConfusionMatrix::new(cfg.num_classes - 1);
        cm.update(batch.labels.as_ref().unwrap(), &pred).unwrap();
        cm.report(&names)
    };
    let train_mode = score(model.forward_t(&batch, true).unwrap().points.unwrap());
    eprintln!("batch-statistics BN: mIoU {:.3} acc {:.3}", train_mode.miou_present, train_mode.overall_acc);
    (losses, score(model.predict_logits(&batch).unwrap()))
}

#[test]
fn tiny_model_overfits_one_synthetic_scan() {
    let synth = generate_scan(&SynthConfig::default(), 0, 0).unwrap().scan;
    let map = DatasetKind::SemanticKitti.label_map();
    // Every 16th point of the big classes, every point of the classes under 2 000 points:
    // the test is about fitting, so the rare classes keep enough points to be scored.
    let labels = map.to_train_slice(synth.semantic.as_ref().unwrap());
    let mut count = [0usize; 20];
    labels.iter().for_each(|&l| count[l as usize] += 1);
    let keep: Vec<usize> =
        (0..synth.len()).filter(|&i| i % 16 == 0 || count[labels[i] as usize] < 2000).collect();
    let mut scan = synth.select(&keep);
    scan.semantic = Some(keep.iter().map(|&i| labels[i]).collect());
    // frnet-tiny's 2D side with frnet-cpu's point widths: rare classes of 4–33 points have to
    // be told apart from their cell-mates by the point branch.
    let cfg = ModelConfig {
        encoder_channels: vec![16, 32, 64, 64],
        ..ModelConfig::frnet_tiny(DatasetKind::SemanticKitti)
    };
    let steps = 300;
    let (losses, report) = fit(&cfg, &scan, steps, 0.02);
    eprintln!(
        "losses {:?}",
        losses.iter().step_by(10).map(|l| (l * 100.0).round() / 100.0).collect::<Vec<_>>()
    );
    eprintln!(
        "{} points, loss {:.3} → {:.3}, train mIoU (present classes) {:.3}, SK-API {:.3}, acc {:.3}",
        scan.len(),
        losses[0],
        losses[losses.len() - 1],
        report.miou_present,
        report.miou_sk_api,
        report.overall_acc
    );
    assert!(
        report.miou_present >= 0.9,
        "training-set mIoU {:.3} < 0.9\n{}",
        report.miou_present,
        report.to_table()
    );
}

/// The real SemanticKITTI sample frame 00/000000, or `None` (with a notice) without the data.
fn real_scan() -> Option<Scan> {
    let root = std::path::PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../shared/data/semantickitti-sample"
    ));
    let seq = root.join("sequences/00");
    if !seq.is_dir() {
        eprintln!("skipping: ../shared/data/semantickitti-sample not found");
        return None;
    }
    let kind = DatasetKind::SemanticKitti;
    let mut scan = crate::data::load_scan(
        kind,
        &seq.join("velodyne/000000.bin"),
        Some(&seq.join("labels/000000.label")),
    )
    .unwrap();
    scan.semantic = Some(kind.label_map().to_train_slice(scan.semantic.as_ref().unwrap()));
    Some(scan)
}

#[test]
fn loss_decreases_on_a_real_scan() {
    let Some(real) = real_scan() else { return };
    // Every 8th of the 124,668 points keeps the test short; the authors' objective, unchanged.
    let scan = subsample(&real, 8);
    let cfg = ModelConfig::frnet_tiny(DatasetKind::SemanticKitti);
    let (losses, _) = fit(&cfg, &scan, 40, 0.01);
    let first: f64 = losses[..5].iter().sum::<f64>() / 5.0;
    let last: f64 = losses[losses.len() - 5..].iter().sum::<f64>() / 5.0;
    eprintln!(
        "real scan, {} points: mean loss of the first 5 steps {first:.3}, of the last 5 {last:.3}",
        scan.len()
    );
    assert!(last < 0.8 * first, "loss did not fall: {first:.3} → {last:.3}");
}

/// A whole run through the trainer on a synthetic dataset written to disk: events, both
/// checkpoints, resume continuing at the saved step, and a NaN guard that names the step.
#[test]
fn trainer_runs_checkpoints_and_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("synth");
    let synth = SynthConfig { sequences: 2, scans_per_sequence: 2, ..Default::default() };
    crate::synth::write_dataset(&synth, &data, &mut |_, _| {}).unwrap();
    let text = format!(
        r#"
output = "{out}"
[dataset]
format = "semantickitti"
root = "{root}"
train_sequences = ["00"]
val_sequences = ["01"]
max_points = 3000
[model]
preset = "frnet-tiny"
[loop]
steps = 4
batch_size = 2
val_every = 2
log_every = 1
"#,
        out = dir.path().join("run").display(),
        root = data.display()
    );
    let cfg = <TrainConfig>::from_toml(&text, "test.toml").unwrap();
    let mut events = Vec::new();
    let mut trainer = Trainer::new(cfg.clone()).unwrap();
    let mut obs =
        |e: &Event| events.push(serde_json::to_value(e).unwrap()["type"].as_str().unwrap().to_string());
    trainer.run(&mut obs).unwrap();
    assert_eq!(events.iter().filter(|t| *t == "step").count(), 4);
    assert_eq!(events.iter().filter(|t| *t == "eval").count(), 2);
    let last = dir.path().join("run/checkpoints/last");
    assert!(last.join("model.safetensors").is_file() && dir.path().join("run/checkpoints/best").is_dir());
    let lines = std::fs::read_to_string(dir.path().join("run/events.jsonl")).unwrap();
    assert!(lines.lines().all(|l| serde_json::from_str::<serde_json::Value>(l).is_ok()));
    // Resume: the step comes back and a longer run goes on from it.
    let mut more = cfg.clone();
    more.train.steps = 6;
    let mut resumed = Trainer::new(more).unwrap();
    resumed.resume(&last).unwrap();
    assert_eq!(resumed.step(), 4);
    let mut steps = Vec::new();
    resumed
        .run(&mut |e: &Event| {
            if let Event::Step { step, .. } = e {
                steps.push(*step)
            }
        })
        .unwrap();
    assert_eq!(steps, vec![5, 6]);
    // NaN inputs stop the run with a message naming the step (the loss or, where BN turns the
    // NaN into a finite loss, the gradient norm is not finite).
    let mut bad = Trainer::new(cfg).unwrap();
    let mut batch = bad.steps.batch_for_step(0).unwrap();
    batch.points = (batch.points * f64::NAN).unwrap();
    let err = bad.steps.train_step(&batch, 0, 1e-3).unwrap_err().to_string();
    assert!(err.starts_with("step 0: the ") && err.contains("NaN") && err.ends_with("stopping"), "{err}");
}

#[test]
fn config_errors_name_the_key() {
    let base = "output = \"x\"\n[dataset]\nformat = \"semantickitti\"\nroot = \"r\"\n[model]\npreset = \"frnet-tiny\"\n";
    let err = |extra: &str| {
        <TrainConfig>::from_toml(&format!("{base}{extra}"), "run.toml").unwrap_err().to_string()
    };
    assert!(err("[loop]\nsteps = 0\n").contains("loop.steps"), "{}", err("[loop]\nsteps = 0\n"));
    assert!(err("[model.overrides]\nwidth = 3\n").contains("model.overrides.width"));
    assert!(err("[loop]\ngrad_clip = -1.0\n").contains("loop.grad_clip"));
    assert!(err("[loop]\nbogus = 1\n").contains("bogus"));
    assert!(err("[eval]\nmax_points = 0\n").contains("eval.max_points"));
    let v = <TrainConfig>::from_toml(&format!("{base}[eval]\nmax_points = 20000\n"), "r").unwrap();
    assert_eq!(v.eval.max_points, Some(20_000));
    assert_eq!(v.eval.budget().at, crate::train::BudgetAt::Input);
    let v =
        <TrainConfig>::from_toml(&format!("{base}[eval]\nmax_points = 9\nmax_points_at = \"output\"\n"), "r");
    assert_eq!(v.unwrap().eval.budget().output(), Some(9));
    assert!(err("[eval]\nmax_points_at = \"middle\"\n").contains("unknown variant `middle`"));
    let e = <TrainConfig>::from_toml(&base.replace("frnet-tiny", "resnet"), "run.toml").unwrap_err();
    assert_eq!(e.key_name(), Some("model.preset"), "{e}");
    assert!(e.to_string().starts_with("run.toml: model.preset: unknown preset 'resnet'"), "{e}");
    // A Tab. 4 row by override.
    let ok = <TrainConfig>::from_toml(
        &format!("{base}[model.overrides]\npoint_fusion = false\naux_heads = [0]\n"),
        "r",
    )
    .unwrap();
    assert!(!ok.model.build(DatasetKind::SemanticKitti).unwrap().point_fusion);
}

/// `global` is the mean-teacher's view of design §11 (+ RI per the switch, on `interp_grid`).
#[test]
fn global_preset_and_interp_grid() {
    let model = ModelConfig::frnet_tiny(DatasetKind::SemanticKitti);
    let grid = mixing::GridSpec::new(&mixing::SensorProfile::nuscenes32(), 32, 1920);
    let aug = AugmentConfig {
        train: "global".into(),
        range_interp: true,
        interp_grid: Some(grid),
        ..AugmentConfig::default()
    };
    let steps = train_pipeline(&aug, DatasetKind::SemanticKitti, &model).unwrap().config().steps.clone();
    assert_eq!(steps[..4], mixing::PipelineConfig::lasermix_view().steps[..]);
    let mixing::Op::RangeInterp(ri) = &steps[4].op else { panic!("{:?}", steps[4]) };
    assert_eq!((ri.grid, ri.ignore_label), (grid, model.ignore_index));
    assert_eq!(test_interp_for(&aug, DatasetKind::SemanticKitti, 19).grid, grid);
    let plain = AugmentConfig::default();
    assert_eq!(
        test_interp_for(&plain, DatasetKind::SemanticKitti, 19),
        test_interp(DatasetKind::SemanticKitti, 19)
    );
    let off = AugmentConfig { range_interp: false, ..aug };
    assert_eq!(train_pipeline(&off, DatasetKind::SemanticKitti, &model).unwrap().config().steps.len(), 4);
}

#[test]
fn augment_mixer_and_interp_window_reach_the_pipeline() {
    use mixing::{Op, Window};
    let model = ModelConfig::preset("frnet-cpu", DatasetKind::SemanticKitti).unwrap();
    let ops = |aug: &AugmentConfig| -> Vec<Op> {
        let p = train_pipeline(aug, DatasetKind::SemanticKitti, &model).unwrap();
        p.config().steps.iter().map(|s| s.op.clone()).collect()
    };
    let base = AugmentConfig::default();
    assert!(ops(&base).iter().any(|o| matches!(o, Op::FrustumMix(_))));
    let laser = ops(&AugmentConfig { mixer: "laser_mix".into(), ..base.clone() });
    assert!(!laser.iter().any(|o| matches!(o, Op::FrustumMix(_))));
    let Some(Op::LaserMix(l)) = laser.iter().find(|o| matches!(o, Op::LaserMix(_))) else {
        panic!("no LaserMix step in {laser:?}")
    };
    assert_eq!((l.fov_up_deg, l.fov_down_deg), (model.grid.fov_up_deg, model.grid.fov_down_deg));
    let polar = ops(&AugmentConfig { mixer: "polar_mix".into(), ..base.clone() });
    assert!(polar.iter().any(|o| matches!(o, Op::PolarMix(_))));
    let none = ops(&AugmentConfig { mixer: "none".into(), ..base.clone() });
    assert_eq!(none.len() + 1, ops(&base).len());

    let cross = AugmentConfig { interp_window: Window::Cross3x3, ..base.clone() };
    let Some(Op::RangeInterp(r)) = ops(&cross).into_iter().find(|o| matches!(o, Op::RangeInterp(_))) else {
        panic!("no RangeInterp step")
    };
    assert_eq!(r.window, Window::Cross3x3);
    assert_eq!(test_interp_for(&cross, DatasetKind::SemanticKitti, 19).window, Window::Cross3x3);

    let text = "output = \"x\"\n[dataset]\nformat = \"semantickitti\"\nroot = \"x\"\n[model]\npreset = \"frnet-cpu\"\n[augment]\ntrain = \"authors-train\"\nrange_interp = true\nmixer = \"mix3d\"\n";
    let e = <TrainConfig>::from_toml(text, "t.toml").unwrap_err();
    assert_eq!(e.key_name(), Some("augment.mixer"), "{e}");
    assert!(e.to_string().contains("mix3d"), "{e}");
}

/// Three synthetic kitti64 scans written under `dir`, as a training split.
fn synthetic_train_set(dir: &std::path::Path) -> ScanSet {
    let synth = SynthConfig { sequences: 1, scans_per_sequence: 3, ..Default::default() };
    crate::synth::write_dataset(&synth, dir, &mut |_, _| {}).unwrap();
    let data = DataConfig {
        dataset: DatasetKind::SemanticKitti,
        root: dir.to_path_buf(),
        train_sequences: Some(vec!["00".into()]),
        val_sequences: None,
        max_train_scans: None,
        max_val_scans: None,
        max_points: None,
    };
    ScanSet::open(&data, crate::data::Split::Train).unwrap()
}

fn input_budget(max: usize) -> Budget {
    Budget { max_points: Some(max), at: BudgetAt::Input }
}

/// `max_points` reaches every scan a sample is built from: a mixing partner is subsampled like
/// the primary scan, so a FrustumMix output has about one scan's worth of points, not a
/// full-density partner's region pasted into a subsampled scan.
#[test]
fn mixing_partners_are_subsampled_like_the_primary_scan() {
    let dir = tempfile::tempdir().unwrap();
    let set = synthetic_train_set(dir.path());
    let full = set.load_scan(1).unwrap().len();
    let max = 400;
    assert!(full > 20 * max, "{full} points: the scans must be much denser than max_points");
    let src = Subsampled { set: &set, max: Some(max), seed: 5, k: 9 };
    let a = mixing::ScanSource::load(&src, 1).unwrap();
    assert_eq!(a.len(), max);
    assert_eq!(a, mixing::ScanSource::load(&src, 1).unwrap(), "same (sample, partner), same points");
    let other = Subsampled { k: 10, ..src };
    assert_ne!(a, mixing::ScanSource::load(&other, 1).unwrap(), "another sample draws other points");
    // Through the pipeline: FrustumMix (probability 1) with every partner subsampled.
    let model = ModelConfig::preset("frnet-tiny", DatasetKind::SemanticKitti).unwrap();
    let aug = AugmentConfig { train: "authors-train".into(), range_interp: false, ..Default::default() };
    let pipeline = train_pipeline(&aug, DatasetKind::SemanticKitti, &model).unwrap();
    let lp = LoopConfig { batch_size: 2, ..Default::default() };
    // Each scan's logged record (through JSON, as events.jsonl holds it) replays it bit for bit
    // through the run's `replay/labeled.toml` pipeline, from the files it names.
    let replay = mixing::Pipeline::new(plans::replay_pipeline(&pipeline, input_budget(max))).unwrap();
    let load = |f: &ScanFiles| {
        let i = set.refs.iter().position(|r| r.points == f.points).unwrap();
        assert_eq!(f.labels, set.refs[i].labels, "labeled scans name their label files");
        set.load_scan(i).unwrap()
    };
    let mut mixed_in = 0;
    for step in 0..3 {
        let (scans, records) = labeled_scans(&set, &pipeline, &lp, input_budget(max), step).unwrap();
        assert_eq!(records.len(), scans.len());
        for (scan, record) in scans.iter().zip(&records) {
            let made = scan.created_count();
            assert!(scan.len() - made <= 2 * max, "step {step}: {} points from sources of {max}", scan.len());
            let logged: ScanPlan = serde_json::from_str(&serde_json::to_string(record).unwrap()).unwrap();
            assert_eq!(&logged, record);
            assert!(matches!(logged.plan.steps[0], mixing::StepPlan::Subsample(_)), "the budget comes first");
            let others: Vec<Scan> = logged.others.iter().map(load).collect();
            mixed_in += others.len();
            assert_eq!(
                &replay.apply(&logged.plan, &load(&logged.input), &others).unwrap(),
                scan,
                "step {step}"
            );
        }
    }
    assert!(mixed_in > 0, "FrustumMix and InstanceCopy drew partners");
}

/// `subsample` keeps what it kept before it became `mixing::Subsample` (the committed results
/// depend on it): the draw written out here as it was.
#[test]
fn subsample_draws_the_points_it_always_drew() {
    let scan = Scan::from_xyzi((0..5000).map(|i| [i as f32, 0.0, 0.0, 0.0]).collect());
    for (max, seed, k) in [(100, 3, 0), (4999, 0x5eed, 17), (2500, u64::MAX, 1 << 40)] {
        let mut rng = mixing::sample_rng(seed, k);
        let mut keep = rand::seq::index::sample(&mut rng, scan.len(), max).into_vec();
        keep.sort_unstable();
        assert_eq!(
            super::subsample(scan.clone(), Some(max), seed, k),
            scan.select(&keep),
            "{max} {seed} {k}"
        );
    }
    assert_eq!(super::subsample(scan.clone(), Some(5000), 1, 1), scan);
    assert_eq!(super::subsample(scan.clone(), None, 1, 1), scan);
}

/// `max_points_at = "output"`: the pipeline sees full scans (RangeInterpolation fills the
/// sensor's holes, at the full scan's rate), the budget then cuts the output to exactly
/// `max_points`, created points included, and the record ends with it and still replays.
#[test]
fn output_budget_cuts_after_the_pipeline_and_replays() {
    let dir = tempfile::tempdir().unwrap();
    let set = synthetic_train_set(dir.path());
    let model = ModelConfig::preset("frnet-tiny", DatasetKind::SemanticKitti).unwrap();
    let aug = AugmentConfig { train: "authors-train".into(), ..Default::default() };
    let pipeline = train_pipeline(&aug, DatasetKind::SemanticKitti, &model).unwrap();
    let lp = LoopConfig { batch_size: 2, ..Default::default() };
    // The CPU scale's budget: a sixth of a synthetic kitti64 scan.
    let max = 20_000;
    let (first, last) = (input_budget(max), Budget { max_points: Some(max), at: BudgetAt::Output });
    let replay = mixing::Pipeline::new(plans::replay_pipeline(&pipeline, last)).unwrap();
    assert!(matches!(replay.config().steps.last().unwrap().op, mixing::Op::Subsample(_)));
    let (full, _) = labeled_scans(&set, &pipeline, &lp, Budget::default(), 0).unwrap();
    let (cut, records) = labeled_scans(&set, &pipeline, &lp, last, 0).unwrap();
    let (early, _) = labeled_scans(&set, &pipeline, &lp, first, 0).unwrap();
    for ((f, c), (e, record)) in full.iter().zip(&cut).zip(early.iter().zip(&records)) {
        assert_eq!(c.len(), max);
        // The output budget keeps a uniform share: its created share is the full scan's, within
        // binomial noise; subsampling first makes RangeInterpolation create a larger share.
        let share = |s: &Scan| s.created_count() as f64 / s.len() as f64;
        let sd = (share(f) * (1.0 - share(f)) / max as f64).sqrt();
        assert!((share(c) - share(f)).abs() < 5.0 * sd + 1e-9, "{} vs {}", share(c), share(f));
        assert!(share(e) > share(f) + 5.0 * sd, "input budget: {} vs full {}", share(e), share(f));
        // Every kept point is a point of the full output (same pipeline streams).
        let key = |s: &Scan, i: usize| s.xyzi[i].map(f32::to_bits);
        let all: std::collections::HashSet<_> = (0..f.len()).map(|i| key(f, i)).collect();
        assert!((0..c.len()).all(|i| all.contains(&key(c, i))));
        assert!(
            matches!(record.plan.steps.last(), Some(mixing::StepPlan::Subsample(_))),
            "the budget comes last"
        );
        assert!(!matches!(record.plan.steps[0], mixing::StepPlan::Subsample(_)));
        let load = |files: &ScanFiles| {
            set.load_scan(set.refs.iter().position(|r| r.points == files.points).unwrap()).unwrap()
        };
        let others: Vec<Scan> = record.others.iter().map(load).collect();
        assert_eq!(&replay.apply(&record.plan, &load(&record.input), &others).unwrap(), c);
    }
}
