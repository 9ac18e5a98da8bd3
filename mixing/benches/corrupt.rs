//! Speed of each Robo3D corruption on the real 124k-point SemanticKITTI scan 00/000000: the
//! apply step of a fixed plan (what `experiments corrupt` and a training pipeline pay per scan),
//! and the two one-off builds the physical models cache per process (fog's lookup table per α,
//! snow's 64 flake files per level).
//!
//! `cargo bench -p mixing --bench corrupt`. Single-threaded. Skips with a notice when
//! `../shared/data` is absent. The README's robustness speed table comes from this bench.

use std::hint::black_box;
use std::path::Path;
use std::time::Duration;

use criterion::{criterion_group, criterion_main, Criterion};
use mixing::corrupt::{fog::FogTable, snow};
use mixing::{Corrupt, Corruption, Level, Robo3dSet, Scan, Transform};
use rand::SeedableRng;

mod reference;

fn load() -> Option<Scan> {
    let root =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/semantickitti-sample/sequences/00");
    if !root.join("velodyne/000000.bin").is_file() {
        eprintln!("skipping corrupt benches: {} not found", root.display());
        return None;
    }
    Some(reference::read_kitti(&root.join("velodyne/000000.bin"), &root.join("labels/000000.label")))
}

fn apply(c: &mut Criterion, scan: &Scan) {
    let mut g = c.benchmark_group("corrupt");
    g.sample_size(20).measurement_time(Duration::from_secs(4));
    for corruption in Corruption::ALL {
        let t = Corrupt::new(corruption, Level::Heavy, Robo3dSet::Semantickitti);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let plan = t.sample(&mut rng, scan).unwrap();
        // The first apply builds fog's table or snow's flakes; time the steady state.
        t.apply(&plan, scan).unwrap();
        g.bench_function(corruption.name(), |b| b.iter(|| black_box(t.apply(&plan, scan).unwrap())));
    }
    g.finish();
}

fn builds(c: &mut Criterion) {
    let mut g = c.benchmark_group("corrupt_build");
    g.sample_size(10).measurement_time(Duration::from_secs(10));
    g.bench_function("fog_table_alpha_0.06", |b| b.iter(|| black_box(FogTable::build(0.06))));
    for (level, (rate, v)) in Level::ALL.into_iter().zip(snow::RATES) {
        g.bench_function(format!("snow_field_{level}"), |b| {
            b.iter(|| black_box(snow::SnowField::build(rate, v, snow::PARTICLE_SEED)))
        });
    }
    g.finish();
}

fn all(c: &mut Criterion) {
    let Some(scan) = load() else { return };
    apply(c, &scan);
    builds(c);
}

criterion_group!(benches, all);
criterion_main!(benches);
