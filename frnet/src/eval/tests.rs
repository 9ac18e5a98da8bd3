//! Evaluation tests: a saved and reloaded checkpoint predicts bit for bit what the model in
//! memory predicts (BN running statistics included, with and without TTA); predictions have one
//! label per input point with RangeInterpolation on and never the ignore id; per-pixel models
//! (Tab. 4 row 1, the Fig. 2 range view) also give the nearest-pixel and 2D predictions.

use std::collections::BTreeMap;
use std::sync::OnceLock;

use candle_core::{Device, Tensor};
use candle_nn::VarMap;
use mixing::{Scan, Transform};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::*;
use crate::batch::Batch;
use crate::checkpoint::{save_checkpoint, CheckpointMeta};
use crate::data::{kitti, list_kitti_layout, DatasetKind};
use crate::model::{Frnet, ModelConfig};
use crate::synth::{generate_scan, SynthConfig};
use crate::train::{test_interp, Budget, BudgetAt, EvalConfig, ScanSet};

const KIND: DatasetKind = DatasetKind::SemanticKitti;

/// Synthetic scans 0..3 of sequence 0, every 8th point, labels in raw ids (simulated once).
fn raw_scans() -> &'static [Scan] {
    static SCANS: OnceLock<Vec<Scan>> = OnceLock::new();
    SCANS.get_or_init(|| {
        (0..3)
            .map(|i| {
                let synth = generate_scan(&SynthConfig::default(), 0, i).unwrap().scan;
                let keep: Vec<usize> = (0..synth.len()).step_by(8).collect();
                synth.select(&keep)
            })
            .collect()
    })
}

/// Scan `i` with training ids, as `ScanSet::load_scan` gives it.
fn scan(i: usize) -> Scan {
    let mut s = raw_scans()[i].clone();
    s.semantic = s.semantic.map(|raw| KIND.label_map().to_train_slice(&raw));
    s
}

/// `cfg` built into a fresh VarMap and initialised with `seed`.
fn build(cfg: &ModelConfig, seed: u64) -> (VarMap, Frnet) {
    crate::model::build_model(cfg, Some(seed), &Device::Cpu).unwrap()
}

fn bits(t: &Tensor) -> Vec<u32> {
    t.flatten_all().unwrap().to_vec1::<f32>().unwrap().iter().map(|x| x.to_bits()).collect()
}

/// Every variable whose name contains `filter`, as raw bits, by name.
fn snapshot(vm: &VarMap, filter: &str) -> BTreeMap<String, Vec<u32>> {
    let data = vm.data().lock().unwrap();
    data.iter().filter(|(k, _)| k.contains(filter)).map(|(k, v)| (k.clone(), bits(v.as_tensor()))).collect()
}

fn predictor(model: &Frnet, tta: bool, interp: bool) -> Predictor<'_> {
    Predictor {
        model,
        eval: EvalConfig { tta, seed: 3, ..Default::default() },
        interp: interp.then(|| test_interp(KIND, model.cfg.ignore_index)),
        device: Device::Cpu,
    }
}

fn logits(model: &Frnet, s: &Scan) -> Vec<u32> {
    let batch = Batch::new(std::slice::from_ref(s), &model.cfg, &Device::Cpu).unwrap();
    bits(&model.predict_logits(&batch).unwrap())
}

#[test]
fn reloaded_checkpoint_predicts_bit_identically() {
    let cfg = ModelConfig::frnet_tiny(KIND);
    let (vm, model) = build(&cfg, 11);
    let stats_before = snapshot(&vm, "running_");
    assert!(!stats_before.is_empty(), "frnet-tiny has BN running statistics");
    for i in 0..2 {
        let batch = Batch::new(&[scan(i)], &cfg, &Device::Cpu).unwrap();
        model.forward_t(&batch, true).unwrap();
    }
    assert_ne!(snapshot(&vm, "running_"), stats_before, "train-mode forwards move the BN running statistics");

    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("ckpt");
    let meta = CheckpointMeta {
        step: 2,
        total_steps: 10,
        best_metric: None,
        metric_name: "miou_present".into(),
        extra: serde_json::Value::Null,
        ..Default::default()
    };
    save_checkpoint(&dir, &vm, &cfg, None, &meta).unwrap();
    let loaded = load_model(&dir, &Device::Cpu).unwrap();
    assert_eq!(loaded.cfg, cfg);
    assert_eq!(loaded.meta, meta);
    assert_eq!(snapshot(&loaded.varmap, ""), snapshot(&vm, ""), "every variable, bit for bit");

    let test = scan(2);
    let raw = logits(&model, &test);
    assert_eq!(logits(&loaded.model, &test), raw, "main-head logits");
    // The detached copy that `experiments eval` / `infer` predict with.
    let detached = crate::model::inference_model(&loaded.varmap, &cfg, &Device::Cpu).unwrap();
    assert_eq!(logits(&detached, &test), raw, "detached inference model");
    // The saved running statistics are used: the same init without the train-mode forwards differs.
    let (_, fresh) = build(&cfg, 11);
    assert_ne!(logits(&fresh, &test), raw, "logits must depend on the BN running statistics");

    for tta in [false, true] {
        let a = predictor(&model, tta, true).predict(&test, 5).unwrap();
        let b = predictor(&loaded.model, tta, true).predict(&test, 5).unwrap();
        assert_eq!(a.labels, b.labels, "tta {tta}: in memory vs reloaded");
        let c = predictor(&detached, tta, true).predict(&test, 5).unwrap();
        assert_eq!(a.labels, c.labels, "tta {tta}: in memory vs reloaded and detached");
        let again = predictor(&model, tta, true).predict(&test, 5).unwrap();
        assert_eq!(a.labels, again.labels, "tta {tta}: same seed, same prediction");
        assert_eq!(a.labels.len(), test.len());
    }
}

#[test]
fn one_label_per_input_point_with_range_interpolation() {
    let cfg = ModelConfig::frnet_tiny(KIND);
    let (_, model) = build(&cfg, 4);
    let s = scan(0);
    let (_, filled) = test_interp(KIND, cfg.ignore_index).run(&mut ChaCha8Rng::seed_from_u64(0), &s).unwrap();
    assert!(filled.len() > s.len(), "RangeInterpolation adds points ({} → {})", s.len(), filled.len());
    for (tta, interp) in [(false, true), (true, true), (false, false)] {
        let pred = predictor(&model, tta, interp).predict(&s, 0).unwrap();
        assert_eq!(pred.labels.len(), s.len(), "tta {tta}, interp {interp}");
        assert!(
            pred.labels.iter().all(|&l| l < cfg.ignore_index),
            "tta {tta}: a label is the ignore id or beyond"
        );
        // Point-wise models have no per-pixel extras.
        assert!(pred.nearest.is_none() && pred.pixels.is_none());
    }
}

#[test]
fn per_pixel_models_give_knn_nearest_and_pixel_predictions() {
    let tiny = ModelConfig::frnet_tiny(KIND);
    for cfg in [ModelConfig::ffe_only(tiny.clone()), ModelConfig::range_view(tiny)] {
        let what = format!("{:?}", cfg.representation);
        assert!(cfg.predicts_pixels(), "{what}");
        let (_, model) = build(&cfg, 9);
        let s = scan(1);
        let pred = predictor(&model, false, true).predict(&s, 0).unwrap();
        let ignore = cfg.ignore_index;
        assert_eq!(pred.labels.len(), s.len(), "{what}: KNN labels");
        assert!(pred.labels.iter().all(|&l| l < ignore), "{what}");
        let nearest = pred.nearest.as_ref().unwrap_or_else(|| panic!("{what}: no nearest-pixel labels"));
        assert_eq!(nearest.len(), s.len(), "{what}");
        assert!(nearest.iter().all(|&l| l < ignore), "{what}");
        let (pix, target) = pred.pixels.as_ref().unwrap_or_else(|| panic!("{what}: no pixel predictions"));
        let cells = cfg.grid.height * cfg.grid.width;
        assert_eq!((pix.len(), target.len()), (cells, cells), "{what}");
        assert!(pix.iter().all(|&l| l < ignore), "{what}");
        let labelled = target.iter().filter(|&&t| t < ignore).count();
        assert!(labelled > cells / 4 && labelled < cells, "{what}: {labelled} of {cells} pixels labelled");
        // With TTA the labels are still one per input point.
        let tta = predictor(&model, true, true).predict(&s, 0).unwrap();
        assert_eq!(tta.labels.len(), s.len(), "{what}: TTA");
        assert!(tta.labels.iter().all(|&l| l < ignore), "{what}: TTA");
    }
}

/// Scans 0 and 1 with their labels as sequence 00 of a KITTI-layout folder under `root`.
fn two_scan_split(root: &std::path::Path) -> ScanSet {
    let velodyne = root.join("sequences/00/velodyne");
    let labels = root.join("sequences/00/labels");
    for (i, s) in raw_scans()[..2].iter().enumerate() {
        kitti::write_points(&velodyne.join(format!("{i:06}.bin")), s).unwrap();
        kitti::write_labels(&labels.join(format!("{i:06}.label")), s.semantic.as_ref().unwrap(), None)
            .unwrap();
    }
    ScanSet::from_refs(KIND, list_kitti_layout(root, &["00"], "labels").unwrap())
}

#[test]
fn evaluate_scores_a_split_from_disk() {
    let tmp = tempfile::tempdir().unwrap();
    let set = two_scan_split(tmp.path());
    assert!(set.labelled());
    let ignore = KIND.label_map().ignore_index();
    let scored: u64 =
        (0..2).map(|i| scan(i).semantic.unwrap().iter().filter(|&&l| l != ignore).count() as u64).sum();
    let tiny = ModelConfig::frnet_tiny(KIND);
    for cfg in [tiny.clone(), ModelConfig::ffe_only(tiny)] {
        let (_, model) = build(&cfg, 2);
        let mut seen = Vec::new();
        let report = evaluate(&predictor(&model, false, true), &set, |i| seen.push(i)).unwrap();
        assert_eq!(seen, [1, 2]);
        assert_eq!(report.scans, 2);
        assert_eq!(report.points.total(), scored);
        let r = report.report(&[]);
        assert!((0.0..=1.0).contains(&r.miou_sk_api) && (0.0..=1.0).contains(&r.miou_present));
        assert_eq!(report.nearest.is_some(), cfg.predicts_pixels());
        assert_eq!(report.pixels.is_some(), cfg.predicts_pixels());
        if let Some(n) = &report.nearest {
            assert_eq!(n.total(), scored);
        }
    }
}

#[test]
fn evaluate_subsampled_scores_the_budgeted_points_only_before_or_after_interpolation() {
    let tmp = tempfile::tempdir().unwrap();
    let set = two_scan_split(tmp.path());
    let ignore = KIND.label_map().ignore_index();
    let (_, model) = build(&ModelConfig::frnet_tiny(KIND), 2);
    let p = predictor(&model, false, true);
    let max = scan(0).len() / 3;
    // Independently: the points the training budget's draw keeps, per scan's own stream.
    let kept = |seed: u64| -> u64 {
        (0..2)
            .map(|i| {
                let s = crate::train::subsample(scan(i), Some(max), seed ^ EVAL_SUBSAMPLE, i as u64);
                assert_eq!(s.len(), max);
                s.semantic.unwrap().iter().filter(|&&l| l != ignore).count() as u64
            })
            .sum()
    };
    let a = evaluate_subsampled(&p, &set, at_input(max), 7, |_| {}).unwrap();
    assert_eq!(a.points.total(), kept(7));
    assert_eq!(a.points, evaluate_subsampled(&p, &set, at_input(max), 7, |_| {}).unwrap().points);
    assert_ne!(a.points, evaluate_subsampled(&p, &set, at_input(max), 8, |_| {}).unwrap().points);
    // A run file's `eval.max_points` (validation during training) is the same draw.
    let mut budgeted = predictor(&model, false, true);
    budgeted.eval.max_points = Some(max);
    budgeted.eval.seed = 7;
    assert_eq!(evaluate(&budgeted, &set, |_| {}).unwrap().points, a.points);
    // A budget at or above the scan's size is the full evaluation.
    let full = evaluate(&p, &set, |_| {}).unwrap();
    let big = evaluate_subsampled(&p, &set, at_input(scan(0).len().max(scan(1).len())), 7, |_| {}).unwrap();
    assert_eq!(big.points, full.points);

    // An output budget cuts after test-time interpolation.
    let output = Budget { max_points: Some(max), at: BudgetAt::Output };
    // The interpolated scan (measured points and created ones) is what the draw picks from;
    // the measured points among the kept ones are scored.
    let (mut scored, mut created) = (0u64, 0usize);
    for i in 0..2 {
        let full = p.interpolate(&scan(i)).unwrap();
        assert!(full.len() > scan(i).len(), "test-time RI created points");
        let kept = crate::train::subsample(full, Some(max), 7 ^ EVAL_SUBSAMPLE, i as u64);
        assert_eq!(kept.len(), max);
        let labels = kept.semantic.as_ref().unwrap();
        let measured = kept.original_indices();
        created += max - measured.len();
        scored += measured.iter().filter(|&&j| labels[j] != ignore).count() as u64;
    }
    assert!(created > 0, "some created points share the budget");
    let out = evaluate_subsampled(&p, &set, output, 7, |_| {}).unwrap();
    assert_eq!(out.points.total(), scored);
    assert_ne!(out.points, evaluate_subsampled(&p, &set, at_input(max), 7, |_| {}).unwrap().points);
    // Without interpolation the two are one draw of the measured scan.
    let plain = predictor(&model, false, false);
    assert_eq!(
        evaluate_subsampled(&plain, &set, output, 7, |_| {}).unwrap().points,
        evaluate_subsampled(&plain, &set, at_input(max), 7, |_| {}).unwrap().points
    );
}

fn at_input(max: usize) -> Budget {
    Budget { max_points: Some(max), at: BudgetAt::Input }
}

/// `eval.corrupt`: every scan corrupted on its own stream before scoring. The same scores on
/// every call and other than the clean ones; only the corrupted scan's labelled points count
/// (deleted points are gone, points moved into noise carry ignore).
#[test]
fn a_corrupted_evaluation_is_deterministic_and_scores_the_corrupted_scans() {
    use crate::eval::EvalCorrupt;
    use mixing::corrupt::{Corruption, Level};
    let tmp = tempfile::tempdir().unwrap();
    let set = two_scan_split(tmp.path());
    let ignore = KIND.label_map().ignore_index();
    let (_, model) = build(&ModelConfig::frnet_tiny(KIND), 2);
    let clean = evaluate(&predictor(&model, false, true), &set, |_| {}).unwrap();
    for c in [Corruption::BeamMissing, Corruption::Crosstalk, Corruption::Fog] {
        let corrupt = EvalCorrupt::new(c, Level::Heavy);
        let mut p = predictor(&model, false, true);
        p.eval.corrupt = Some(corrupt);
        let a = evaluate(&p, &set, |_| {}).unwrap();
        assert_eq!(a.points, evaluate(&p, &set, |_| {}).unwrap().points, "{c}: deterministic");
        assert_ne!(a.points, clean.points, "{c}: the corruption changes the scores");
        let scored: u64 = (0..2)
            .map(|i| {
                let s = corrupt.apply(KIND, i, &scan(i as usize)).unwrap();
                s.semantic.unwrap().iter().filter(|&&l| l != ignore).count() as u64
            })
            .sum();
        assert_eq!(a.points.total(), scored, "{c}");
        assert!(scored < clean.points.total(), "{c}: points deleted or moved into ignore");
    }
    // The draw is the seed's and the scan index's, not the caller's.
    let beams = |seed| {
        let mut p = predictor(&model, false, true);
        p.eval.corrupt =
            Some(EvalCorrupt { seed, ..EvalCorrupt::new(Corruption::BeamMissing, Level::Heavy) });
        evaluate(&p, &set, |_| {}).unwrap().points
    };
    assert_ne!(beams(1205), beams(1206));
}
