//! Speed of the model and of its frustum operators on this machine (issue 4 baseline).
//!
//! `cargo bench -p frnet --bench model`. Rows:
//! - `model/<preset>/forward_eval` and `model/<preset>/train_step` for `frnet-tiny` and
//!   `frnet-cpu` on the synthetic kitti64 scan (seed 0, ~122k points), throughput in points;
//! - `ops/scatter_max_fwd_bwd`, `ops/gather_points_fwd_bwd`: N = 120k points, C = 64 channels,
//!   a 64×512 grid, throughput in elements (N·C).
//!
//! `experiments bench` reports the same model figures as medians with GFLOP/s; this file is for
//! before/after comparisons of a kernel change.

use std::hint::black_box;
use std::time::Duration;

use candle_core::{Device, Tensor, Var};
use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use frnet::batch::Batch;
use frnet::bench::{synthetic_scan, with_train_labels, ModelBench};
use frnet::data::LabelMap;
use frnet::model::ModelConfig;
use frnet::ops::{gather_points, scatter_max, FrustumIndex};
use frnet::synth::Profile;
use rand::{Rng, SeedableRng};

fn model(c: &mut Criterion) {
    let dev = Device::Cpu;
    let raw = synthetic_scan(Profile::Kitti64, 0).expect("synthetic scan");
    let mut group = c.benchmark_group("model");
    group.sample_size(10).warm_up_time(Duration::from_secs(1)).measurement_time(Duration::from_secs(10));
    for name in ["frnet-tiny", "frnet-cpu"] {
        let cfg = ModelConfig::preset(name, frnet::data::DatasetKind::SemanticKitti).unwrap();
        let scan =
            with_train_labels(raw.clone(), LabelMap::semantic_kitti(), cfg.num_classes, cfg.ignore_index);
        let batch = Batch::new(std::slice::from_ref(&scan), &cfg, &dev).unwrap();
        let mut bench = ModelBench::new(&cfg, 0, &dev).unwrap();
        group.throughput(Throughput::Elements(batch.num_points() as u64));
        group.bench_function(format!("{name}/forward_eval"), |b| {
            b.iter(|| black_box(bench.forward(&batch).unwrap()))
        });
        group.bench_function(format!("{name}/train_step"), |b| {
            b.iter(|| black_box(bench.train_step(&batch).unwrap()))
        });
    }
    group.finish();
}

/// `n` random points on a `h × w` grid, one scan.
fn random_index(n: usize, (h, w): (usize, usize), dev: &Device) -> FrustumIndex {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let rows: Vec<u32> = (0..n).map(|_| rng.random_range(0..h as u32)).collect();
    let cols: Vec<u32> = (0..n).map(|_| rng.random_range(0..w as u32)).collect();
    FrustumIndex::new(&vec![0; n], &rows, &cols, 1, (h, w), 1, dev).unwrap()
}

fn ops(c: &mut Criterion) {
    let dev = Device::Cpu;
    let (n, ch, h, w) = (120_000, 64, 64, 512);
    let index = random_index(n, (h, w), &dev);
    let points = Var::from_tensor(&Tensor::randn(0f32, 1.0, (n, ch), &dev).unwrap()).unwrap();
    let image = Var::from_tensor(&Tensor::randn(0f32, 1.0, (1, ch, h, w), &dev).unwrap()).unwrap();
    let mut group = c.benchmark_group("ops");
    group.sample_size(20).measurement_time(Duration::from_secs(5));
    group.throughput(Throughput::Elements((n * ch) as u64));
    group.bench_function("scatter_max_fwd_bwd/120k_points_64ch_64x512", |b| {
        b.iter(|| {
            let cells = scatter_max(points.as_tensor(), &index).unwrap();
            black_box(cells.sum_all().unwrap().backward().unwrap())
        })
    });
    group.bench_function("gather_points_fwd_bwd/120k_points_64ch_64x512", |b| {
        b.iter(|| {
            let rows = gather_points(image.as_tensor(), &index).unwrap();
            black_box(rows.sum_all().unwrap().backward().unwrap())
        })
    });
    group.finish();
}

criterion_group!(benches, ops, model);
criterion_main!(benches);
