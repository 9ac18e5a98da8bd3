//! Model tests: the paper's parameter counts, output shapes of every variant, determinism.

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use mixing::Scan;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::*;
use crate::data::DatasetKind;
use crate::params::count_parameters;

fn build(cfg: &ModelConfig, seed: u64) -> (VarMap, Frnet) {
    super::build_model(cfg, Some(seed), &Device::Cpu).unwrap()
}

#[test]
fn paper_parameter_counts() {
    let (vm, _) = build(&ModelConfig::frnet(DatasetKind::SemanticKitti), 0);
    let r = count_parameters(&vm);
    assert_eq!(r.total, 10_029_572);
    let expected = [
        ("voxel_encoder", 112_288),
        ("backbone.stem", 231_040),
        ("backbone.point_stem", 49_408),
        ("backbone.fusion_stem", 295_168),
        ("backbone.res_layers", 4_776_704),
        ("backbone.point_fusion_layers", 132_096),
        ("backbone.pixel_fusion_layers", 1_180_672),
        ("backbone.attention_layers", 1_181_696),
        ("backbone.fuse_layers", 1_770_240),
        ("backbone.point_fuse_layers", 197_376),
        ("decode_head", 92_564),
        ("auxiliary_head", 10_320),
    ];
    let got: Vec<(&str, usize)> = r.blocks.iter().map(|(b, n)| (b.as_str(), *n)).collect();
    assert_eq!(got, expected);
    let (vm, _) = build(&ModelConfig::frnet(DatasetKind::NuScenes), 0);
    assert_eq!(count_parameters(&vm).total, 10_027_829);
    let (vm, _) = build(&ModelConfig::fast_frnet(DatasetKind::SemanticKitti), 0);
    assert_eq!(count_parameters(&vm).total, 7_666_180);
}

/// A random scan of `n` points spread over the sensor's FOV, with labels.
pub(crate) fn random_scan(n: usize, classes: u32, seed: u64) -> Scan {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let xyzi = (0..n)
        .map(|_| {
            let (yaw, pitch, r) = (
                rng.random_range(-3.1f32..3.1),
                rng.random_range(-0.4f32..0.04),
                rng.random_range(2f32..40.0),
            );
            [
                r * pitch.cos() * yaw.cos(),
                r * pitch.cos() * yaw.sin(),
                r * pitch.sin(),
                rng.random_range(0f32..1.0),
            ]
        })
        .collect();
    let labels = (0..n).map(|_| rng.random_range(0..classes)).collect();
    Scan::from_xyzi(xyzi).with_labels(labels, None).unwrap()
}

#[test]
fn every_variant_produces_the_expected_shapes() {
    let base = ModelConfig::frnet_tiny(DatasetKind::SemanticKitti);
    let (h, w) = (base.grid.height, base.grid.width);
    let variants = [
        ("full", base.clone()),
        ("ffe-only", ModelConfig::ffe_only(base.clone())),
        ("fp", ModelConfig { fusion_head: false, frustum_supervision: false, ..base.clone() }),
        ("fp+fs", ModelConfig { fusion_head: false, ..base.clone() }),
        ("range-view", ModelConfig::range_view(base.clone())),
    ];
    let scans = [random_scan(500, 20, 1), random_scan(300, 20, 2)];
    for (name, cfg) in variants {
        let (_, model) = build(&cfg, 0);
        let batch = Batch::new(&scans, &cfg, &Device::Cpu).unwrap();
        let out = model.forward_t(&batch, true).unwrap();
        match &out.points {
            Some(p) => assert_eq!(p.dims2().unwrap(), (800, 20), "{name}"),
            None => assert!(cfg.predicts_pixels(), "{name}"),
        }
        let heads: Vec<usize> = out.frustum.iter().map(|(l, _)| *l).collect();
        let expect: Vec<usize> = if cfg.frustum_supervision || cfg.predicts_pixels() {
            cfg.aux_heads.iter().copied().filter(|&l| cfg.frustum_supervision || l == 0).collect()
        } else {
            vec![]
        };
        assert_eq!(heads, expect, "{name}");
        for (_, t) in &out.frustum {
            assert_eq!(t.dims4().unwrap(), (2, 20, h, w), "{name}");
        }
        let eval = model.forward_t(&batch, false).unwrap();
        assert_eq!(eval.points.is_some(), !cfg.predicts_pixels(), "{name}");
        assert_eq!(eval.frustum.len(), usize::from(cfg.predicts_pixels()), "{name}");
    }
}

#[test]
fn same_seed_same_weights_and_outputs() {
    let cfg = ModelConfig::frnet_tiny(DatasetKind::SemanticKitti);
    let scans = [random_scan(400, 20, 3)];
    let batch = Batch::new(&scans, &cfg, &Device::Cpu).unwrap();
    let run = |seed| {
        let (_, m) = build(&cfg, seed);
        m.forward_t(&batch, false).unwrap().points.unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap()
    };
    let (a, b, c) = (run(7), run(7), run(8));
    assert_eq!(a, b);
    assert_ne!(a, c);
}

#[test]
fn init_rules_follow_the_library_defaults() {
    let (vm, _) = build(&ModelConfig::frnet_tiny(DatasetKind::SemanticKitti), 1);
    let data = vm.data().lock().unwrap();
    let stats = |name: &str| {
        let v: Vec<f32> = data[name].as_tensor().flatten_all().unwrap().to_vec1().unwrap();
        let mean = v.iter().sum::<f32>() / v.len() as f32;
        let max = v.iter().fold(0f32, |m, x| m.max(x.abs()));
        (mean, max)
    };
    assert_eq!(stats("backbone.stem.0.bn.weight"), (1.0, 1.0));
    assert_eq!(stats("backbone.stem.0.bn.running_var"), (1.0, 1.0));
    assert_eq!(stats("decode_head.conv_seg.bias").1, 0.0);
    // Classifier N(0, 0.01): no value anywhere near PyTorch's default bound 1/sqrt(8).
    assert!(stats("decode_head.conv_seg.weight").1 < 0.06);
    // Default conv init: U(±1/sqrt(fan_in)), fan_in = 16·9 for the stem's second conv.
    assert!(stats("backbone.stem.1.conv.weight").1 <= 1.0 / 12.0);
}

#[test]
fn bn_running_stats_move_by_momentum_001() {
    let vm = VarMap::new();
    let vb = VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu);
    let bn = batch_norm(1, 0.01, vb).unwrap();
    let x = Tensor::new(&[[1f32], [3.0]], &Device::Cpu).unwrap();
    candle_core::ModuleT::forward_t(&bn, &x, true).unwrap();
    let mean: Vec<f32> = bn.running_mean().to_vec1().unwrap();
    let var: Vec<f32> = bn.running_var().to_vec1().unwrap();
    assert!((mean[0] - 0.02).abs() < 1e-6, "0.99·0 + 0.01·2");
    assert!((var[0] - (0.99 + 0.01 * 2.0)).abs() < 1e-6, "unbiased batch var 2");
}

#[test]
fn bn_layer_tracks_candle_batch_norm_over_steps() {
    for shape in [&[4usize, 3, 5, 6][..], &[50, 7]] {
        let c = shape[1];
        let vm = VarMap::new();
        let vb = VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu);
        let bn = batch_norm(c, 0.1, vb.pp("bn")).unwrap();
        let reference = candle_nn::BatchNorm::new_with_momentum(
            c,
            bn.running_mean().copy().unwrap(),
            bn.running_var().copy().unwrap(),
            bn.weight().clone(),
            bn.bias().clone(),
            1e-3,
            0.1,
        )
        .unwrap();
        for step in 0..3 {
            let x = (Tensor::randn(0f32, 2.0, shape, &Device::Cpu).unwrap() + step as f64).unwrap();
            let train = step < 2;
            let y = candle_core::ModuleT::forward_t(&bn, &x, train).unwrap();
            let y_ref = candle_core::ModuleT::forward_t(&reference, &x, train).unwrap();
            let diff = (y - y_ref).unwrap().abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap();
            assert!(diff < 1e-5, "{shape:?} step {step}: {diff}");
            for (a, b) in
                [(bn.running_mean(), reference.running_mean()), (bn.running_var(), reference.running_var())]
            {
                let d = (a - b).unwrap().abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap();
                assert!(d < 1e-5, "{shape:?} step {step}: running stats off by {d}");
            }
        }
        // The running statistics are the VarMap's variables, so checkpoints see the updates.
        let stored = vm.data().lock().unwrap()["bn.running_mean"].as_tensor().clone();
        assert_eq!(stored.to_vec1::<f32>().unwrap(), bn.running_mean().to_vec1::<f32>().unwrap());
        assert_ne!(stored.to_vec1::<f32>().unwrap(), vec![0.0; c]);
    }
}

#[test]
fn bn_layer_refuses_one_value_per_channel_in_training() {
    let vm = VarMap::new();
    let bn = batch_norm(2, 0.01, VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu)).unwrap();
    let x = Tensor::ones((1, 2, 1, 1), DType::F32, &Device::Cpu).unwrap();
    let err = bn.forward_act(&x, None, layers::Act::HSwish, true).unwrap_err();
    assert!(err.to_string().contains("more than one value"), "{err}");
    assert!(bn.forward_act(&x, None, layers::Act::HSwish, false).is_ok());
}
