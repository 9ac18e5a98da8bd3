//! Training tests: a tiny model overfits one synthetic scan; the loss falls on a real scan.

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use mixing::Scan;

use super::*;
use crate::batch::Batch;
use crate::data::DatasetKind;
use crate::metrics::ConfusionMatrix;
use crate::model::{init, Frnet, ModelConfig};
use crate::optim::{AdamW, AdamWConfig, OneCycle, OneCycleConfig};
use crate::synth::{generate_scan, SynthConfig};

/// Every `k`-th point, so tests stay fast on 120k-point scans.
fn subsample(scan: &Scan, k: usize) -> Scan {
    let idx: Vec<usize> = (0..scan.len()).step_by(k).collect();
    scan.select(&idx)
}

/// Trains `cfg` on one fixed scan for `steps` steps; returns the losses and the final report.
fn fit(cfg: &ModelConfig, scan: &Scan, steps: u64, lr: f64) -> (Vec<f64>, crate::metrics::SegReport) {
    let vm = VarMap::new();
    let model = Frnet::new(VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu), cfg).unwrap();
    init::initialise(&vm, 0).unwrap();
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
        let pred: Vec<u32> = logits.narrow(1, 0, cfg.num_classes - 1).unwrap().argmax(1).unwrap().to_vec1().unwrap();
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
    let keep: Vec<usize> = (0..synth.len()).filter(|&i| i % 16 == 0 || count[labels[i] as usize] < 2000).collect();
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
    eprintln!("losses {:?}", losses.iter().step_by(10).map(|l| (l * 100.0).round() / 100.0).collect::<Vec<_>>());
    eprintln!(
        "{} points, loss {:.3} → {:.3}, train mIoU (present classes) {:.3}, SK-API {:.3}, acc {:.3}",
        scan.len(),
        losses[0],
        losses[losses.len() - 1],
        report.miou_present,
        report.miou_sk_api,
        report.overall_acc
    );
    assert!(report.miou_present >= 0.9, "training-set mIoU {:.3} < 0.9\n{}", report.miou_present, report.to_table());
}

#[test]
#[ignore]
fn profile_tiny_step() {
    use std::time::Instant;
    let synth = generate_scan(&SynthConfig::default(), 0, 0).unwrap().scan;
    let map = DatasetKind::SemanticKitti.label_map();
    let mut scan = subsample(&synth, 8);
    scan.semantic = Some(map.to_train_slice(scan.semantic.as_ref().unwrap()));
    let cfg = ModelConfig::frnet_tiny(DatasetKind::SemanticKitti);
    let vm = VarMap::new();
    let model = Frnet::new(VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu), &cfg).unwrap();
    let batch = Batch::new(std::slice::from_ref(&scan), &cfg, &Device::Cpu).unwrap();
    for _ in 0..2 {
        let t = Instant::now();
        let out = model.forward_t(&batch, true).unwrap();
        let t1 = t.elapsed();
        let target = batch.pixel_label_tensor().unwrap().unwrap();
        let pt = batch.label_tensor().unwrap().unwrap();
        let (_, lg) = &out.frustum[0];
        let t = Instant::now();
        let _ = crate::loss::cross_entropy(out.points.as_ref().unwrap(), &pt, 19, Default::default()).unwrap();
        let a = t.elapsed();
        let t = Instant::now();
        let _ = crate::loss::cross_entropy_2d(lg, &target, 19, Default::default()).unwrap();
        let b = t.elapsed();
        let t = Instant::now();
        let _ = crate::loss::lovasz_softmax(lg, &target, 19).unwrap();
        let c = t.elapsed();
        let t = Instant::now();
        let _ = crate::loss::boundary_loss(lg, &target).unwrap();
        let d = t.elapsed();
        let t = Instant::now();
        let (loss, _) = frnet_loss(&out, &batch, &LossConfig::default(), 19).unwrap();
        let e = t.elapsed();
        let t = Instant::now();
        let _g = loss.backward().unwrap();
        let f = t.elapsed();
        let out = model.forward_t(&batch, true).unwrap();
        let t = Instant::now();
        let _ = crate::loss::cross_entropy(out.points.as_ref().unwrap(), &pt, 19, Default::default()).unwrap().backward().unwrap();
        eprintln!("  point-CE-only backward {:?}", t.elapsed());
        let out = model.forward_t(&batch, true).unwrap();
        let t = Instant::now();
        let _ = crate::loss::cross_entropy_2d(&out.frustum[0].1, &target, 19, Default::default()).unwrap().backward().unwrap();
        eprintln!("  head-0 CE-only backward {:?}", t.elapsed());
        let out = model.forward_t(&batch, true).unwrap();
        let t = Instant::now();
        let _ = crate::loss::lovasz_softmax(&out.frustum[1].1, &target, 19).unwrap().backward().unwrap();
        eprintln!("  head-2 lovasz-only backward {:?}", t.elapsed());
        let out = model.forward_t(&batch, true).unwrap();
        let t = Instant::now();
        let _ = crate::loss::boundary_loss(&out.frustum[1].1, &target).unwrap().backward().unwrap();
        eprintln!("  head-2 boundary-only backward {:?}", t.elapsed());
        eprintln!("fwd {t1:?} ce {a:?} ce2d {b:?} lovasz {c:?} boundary {d:?} total loss {e:?} backward {f:?}");
    }
}

#[test]
#[ignore]
fn profile_conv() {
    use candle_core::{Module, Tensor, Var};
    use std::time::Instant;
    for (cin, cout, h, w, k, s) in [(16, 16, 16, 128, 3, 1), (16, 16, 16, 128, 3, 2), (80, 32, 16, 128, 3, 1), (16, 20, 16, 128, 1, 1), (32, 32, 32, 256, 3, 1)] {
        let x = Var::from_tensor(&Tensor::randn(0f32, 1.0, (1, cin, h, w), &Device::Cpu).unwrap()).unwrap();
        let vm = VarMap::new();
        let vb = VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu);
        let conv = candle_nn::conv2d_no_bias(cin, cout, k, candle_nn::Conv2dConfig { padding: k / 2, stride: s, ..Default::default() }, vb).unwrap();
        for _ in 0..2 {
            let t = Instant::now();
            let y = conv.forward(x.as_tensor()).unwrap();
            let f = t.elapsed();
            let t = Instant::now();
            let _g = y.sqr().unwrap().sum_all().unwrap().backward().unwrap();
            eprintln!("{cin}->{cout} {h}x{w} k{k} s{s}: fwd {f:?} bwd {:?}", t.elapsed());
            let mine = crate::model::conv::Conv::new(cin, cout, k, s, false, VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu)).unwrap();
            let t = Instant::now();
            let y2 = mine.forward(x.as_tensor()).unwrap();
            let f = t.elapsed();
            let diff = (&y2 - &y).unwrap().abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap();
            let t = Instant::now();
            let _g = y2.sqr().unwrap().sum_all().unwrap().backward().unwrap();
            eprintln!("   im2col: fwd {f:?} bwd {:?} max diff {diff}", t.elapsed());
        }
    }
}
