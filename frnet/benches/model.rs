//! Speed of the whole model on this machine: evaluation forward and training step (forward in
//! training mode with every auxiliary head, the design §4 loss, backward, AdamW) of the paper's
//! `frnet` preset (64×512) and the CPU preset `frnet-cpu` (32×256) on the shared real scan
//! SemanticKITTI 00/000000 (124,668 points; the synthetic kitti64 scan where the shared data is
//! absent). Throughput in points; the frustum operators, convs and BatchNorm have their own
//! benches (`frustum_ops`, `conv`, `batch_norm`).
//!
//! `cargo bench -p frnet --bench model` (a few minutes: the paper train step takes ~12 s).
//! `experiments bench` reports the same figures as medians with GFLOP/s and a per-kernel
//! breakdown.

use std::hint::black_box;
use std::time::Duration;

use candle_core::Device;
use criterion::{criterion_group, criterion_main, Criterion, SamplingMode, Throughput};
use frnet::batch::Batch;
use frnet::bench::{reference_scan, with_train_labels, ModelBench};
use frnet::data::{DatasetKind, LabelMap};
use frnet::model::ModelConfig;

#[global_allocator]
static GLOBAL: frnet::alloc::MiMalloc = frnet::alloc::MiMalloc;

fn model(c: &mut Criterion) {
    frnet::alloc::tune();
    let dev = Device::Cpu;
    let (raw, what) = reference_scan();
    eprintln!("model bench on {what}, {} points", raw.len());
    let mut group = c.benchmark_group("model");
    group.sample_size(10).sampling_mode(SamplingMode::Flat).warm_up_time(Duration::from_secs(1));
    for name in ["frnet-cpu", "frnet"] {
        let cfg = ModelConfig::preset(name, DatasetKind::SemanticKitti).unwrap();
        let scan =
            with_train_labels(raw.clone(), LabelMap::semantic_kitti(), cfg.num_classes, cfg.ignore_index);
        let batch = Batch::new(std::slice::from_ref(&scan), &cfg, &dev).unwrap();
        let mut bench = ModelBench::new(&cfg, 0, &dev).unwrap();
        group.throughput(Throughput::Elements(batch.num_points() as u64));
        group.measurement_time(Duration::from_secs(if name == "frnet" { 60 } else { 10 }));
        group.bench_function(format!("{name}/forward_eval"), |b| {
            b.iter(|| black_box(bench.forward(&batch).unwrap()))
        });
        group.measurement_time(Duration::from_secs(if name == "frnet" { 150 } else { 20 }));
        group.bench_function(format!("{name}/train_step"), |b| {
            b.iter(|| black_box(bench.train_step(&batch).unwrap()))
        });
    }
    group.finish();
}

criterion_group!(benches, model);
criterion_main!(benches);
