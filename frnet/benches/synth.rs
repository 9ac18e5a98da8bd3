//! Speed of the data layer: simulating a scan, reading a real one, summarising it.
//!
//! `cargo bench -p frnet --bench synth`. The `1 thread` rows are the figure the README quotes
//! ("well under a second on one core"); the real-scan rows skip with a notice when
//! `../shared/data` is absent.

use std::hint::black_box;
use std::path::Path;

use criterion::{criterion_group, criterion_main, Criterion};
use frnet::data::{load_scan, DatasetKind};
use frnet::summary::summarize;
use frnet::synth::{Profile, SynthConfig, SynthSequence};
use frnet::FrustumGrid;

fn synth(c: &mut Criterion) {
    let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    for profile in Profile::ALL {
        let cfg = SynthConfig { profile, scans_per_sequence: 100, seed: 0, ..Default::default() };
        let seq = SynthSequence::new(&cfg, 0).unwrap();
        let mut k = 0;
        c.bench_function(&format!("synth/{}_scan/1_thread", profile.name()), |b| {
            b.iter(|| {
                k = (k + 7) % 100;
                one.install(|| black_box(seq.scan(k).unwrap()))
            })
        });
        c.bench_function(&format!("synth/{}_scan/all_threads", profile.name()), |b| {
            b.iter(|| {
                k = (k + 7) % 100;
                black_box(seq.scan(k).unwrap())
            })
        });
    }
    let cfg = SynthConfig { scans_per_sequence: 100, ..Default::default() };
    c.bench_function("synth/kitti64_street_layout_100_scans", |b| {
        b.iter(|| black_box(SynthSequence::new(&cfg, 0).unwrap()))
    });
}

fn real_scan(c: &mut Criterion) {
    let root =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/semantickitti-sample/sequences/00");
    let (bin, label) = (root.join("velodyne/000000.bin"), root.join("labels/000000.label"));
    if !bin.is_file() {
        eprintln!("skipping real-scan benches: {} not found", bin.display());
        return;
    }
    c.bench_function("data/load_semantickitti_124k_with_labels", |b| {
        b.iter(|| black_box(load_scan(DatasetKind::SemanticKitti, &bin, Some(&label)).unwrap()))
    });
    let scan = load_scan(DatasetKind::SemanticKitti, &bin, Some(&label)).unwrap();
    let grid = FrustumGrid::new(&DatasetKind::SemanticKitti.sensor(), 64, 512).unwrap();
    c.bench_function("summary/inspect_124k_at_64x512", |b| b.iter(|| black_box(summarize(&scan, &grid))));
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20);
    targets = synth, real_scan
}
criterion_main!(benches);
