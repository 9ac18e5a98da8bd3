//! Speed of the model on this machine (issue 4 baseline); the frustum operators have their own
//! bench, `frustum_ops`.
//!
//! `cargo bench -p frnet --bench model`. Rows: `model/<preset>/forward_eval` and
//! `model/<preset>/train_step` for `frnet-tiny` and `frnet-cpu` on the synthetic kitti64 scan
//! (seed 0, ~122k points), throughput in points.
//!
//! `experiments bench` reports the same model figures as medians with GFLOP/s; this file is for
//! before/after comparisons of a kernel change.

use std::hint::black_box;
use std::time::Duration;

use candle_core::Device;
use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use frnet::batch::Batch;
use frnet::bench::{synthetic_scan, with_train_labels, ModelBench};
use frnet::data::LabelMap;
use frnet::model::ModelConfig;
use frnet::synth::Profile;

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

criterion_group!(benches, model);
criterion_main!(benches);
