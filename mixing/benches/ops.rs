//! Speed of every operation on a real 124k-point SemanticKITTI scan pair, next to the
//! straightforward reference of the same op (`reference/`).
//!
//! `cargo bench -p mixing --bench ops`. Single-threaded (the crate uses no threads). Skips with
//! a notice when `../shared/data` is absent. The README's speed table comes from this bench.

use std::hint::black_box;
use std::path::Path;

use criterion::{criterion_group, criterion_main, Criterion};
use mixing::{
    Direction, Flip, FlipPlan, FrustumMix, FrustumMixPlan, GridSpec, InstanceCopy, InstanceCopyPlan, Jitter,
    JitterPlan, LaserMix, LaserMixPlan, Mixer, Paste, PolarMix, PolarMixPlan, RangeInterp, Rotate,
    RotatePlan, Scale, ScalePlan, Scan, Sector, Transform, Translate, TranslatePlan, Window,
};

mod reference;

fn load() -> Option<(Scan, Scan)> {
    let root =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/semantickitti-sample/sequences/00");
    let read = |f: &str| {
        reference::read_kitti(
            &root.join(format!("velodyne/{f}.bin")),
            &root.join(format!("labels/{f}.label")),
        )
    };
    if !root.join("velodyne/000000.bin").is_file() {
        eprintln!("skipping mixing benches: {} not found", root.display());
        return None;
    }
    Some((read("000000"), read("000001")))
}

fn global(c: &mut Criterion, a: &Scan) {
    let mut g = c.benchmark_group("global");
    let flip = FlipPlan { x: true, y: true };
    g.bench_function("flip", |b| b.iter(|| black_box(Flip::default().apply(&flip, a).unwrap())));
    let rot = RotatePlan { angle: 0.7 };
    g.bench_function("rotate", |b| b.iter(|| black_box(Rotate::default().apply(&rot, a).unwrap())));
    let sc = ScalePlan { factor: 1.03 };
    g.bench_function("scale", |b| b.iter(|| black_box(Scale::default().apply(&sc, a).unwrap())));
    let tr = TranslatePlan { offset: [0.1, -0.05, 0.02] };
    g.bench_function("translate", |b| b.iter(|| black_box(Translate::default().apply(&tr, a).unwrap())));
    let m = reference::rotation_z(0.7);
    g.bench_function("reference/rotate_affine", |b| b.iter(|| black_box(reference::affine(&m, a))));
    let ji = JitterPlan { seed: 1, std: [0.01; 3], clip: [-0.05, 0.05] };
    g.bench_function("jitter", |b| b.iter(|| black_box(Jitter::default().apply(&ji, a).unwrap())));
    g.finish();
}

fn mixers(c: &mut Criterion, a: &Scan, b: &Scan) {
    let mut g = c.benchmark_group("mixers");
    let grid = GridSpec::kitti_frustum();
    let vertical = FrustumMixPlan { grid, direction: Direction::Vertical, areas: 5, offset: 0 };
    let horizontal = FrustumMixPlan { grid, direction: Direction::Horizontal, areas: 2, offset: 300 };
    for (name, plan) in [("vertical", &vertical), ("horizontal", &horizontal)] {
        g.bench_function(format!("frustum_mix_{name}"), |x| {
            x.iter(|| black_box(FrustumMix::default().apply(plan, a, b).unwrap()))
        });
        g.bench_function(format!("reference/frustum_mix_{name}"), |x| {
            x.iter(|| black_box(reference::frustum_mix(plan, a, b)))
        });
    }
    let laser = LaserMixPlan { fov_up_deg: 3.0, fov_down_deg: -25.0, areas: 5 };
    g.bench_function("laser_mix", |x| x.iter(|| black_box(LaserMix::default().apply(&laser, a, b).unwrap())));
    g.bench_function("reference/laser_mix", |x| x.iter(|| black_box(reference::laser_mix(&laser, a, b))));
    let polar = PolarMixPlan {
        swap: Some(Sector { start: -1.0, end: 2.14 }),
        paste: Some(Paste {
            classes: reference::KITTI_RAW_PASTE_CLASSES.to_vec(),
            angles: vec![0.0, 1.2, 3.0],
        }),
    };
    g.bench_function("polar_mix", |x| x.iter(|| black_box(PolarMix::default().apply(&polar, a, b).unwrap())));
    g.bench_function("reference/polar_mix", |x| x.iter(|| black_box(reference::polar_mix(&polar, a, b))));
    let copy = InstanceCopyPlan { classes: reference::KITTI_RAW_COPY_CLASSES.to_vec() };
    g.bench_function("instance_copy", |x| {
        x.iter(|| black_box(InstanceCopy::default().apply(&copy, a, b).unwrap()))
    });
    g.bench_function("reference/instance_copy", |x| {
        x.iter(|| black_box(reference::instance_copy(&copy, a, b)))
    });
    g.finish();
}

fn range_interp(c: &mut Criterion, a: &Scan) {
    let mut g = c.benchmark_group("range_interp_64x2048");
    for window in Window::ALL {
        // Raw ids here: 0 is SemanticKITTI's "unlabeled".
        let plan = RangeInterp { window, ignore_label: 0, ..Default::default() };
        g.bench_function(window.name(), |x| {
            x.iter(|| black_box(RangeInterp::default().apply(&plan, a).unwrap()))
        });
        if window == Window::W1x3 || window == Window::W5x5 {
            g.bench_function(format!("reference/{}", window.name()), |x| {
                x.iter(|| black_box(reference::range_interp(&plan, a)))
            });
        }
    }
    g.finish();
}

/// The authors' whole training pipeline per scan (flip … RangeInterpolation, two scans drawn
/// from the source and pre-transformed), and their test pipeline: the augmentation cost a
/// trainer pays per scan, one thread.
fn pipeline(c: &mut Criterion, a: &Scan, b: &Scan) {
    use mixing::{Pipeline, PipelineConfig};
    use rand::SeedableRng;
    let mut g = c.benchmark_group("pipeline");
    // The class lists and ignore id are in training ids; these scans carry raw ids, so swap in
    // the raw equivalents to copy the real workload.
    let mut train = PipelineConfig::authors_train_kitti();
    for step in &mut train.steps {
        match &mut step.op {
            mixing::Op::InstanceCopy(ic) => ic.classes = reference::KITTI_RAW_COPY_CLASSES.to_vec(),
            mixing::Op::RangeInterp(ri) => ri.ignore_label = 0,
            _ => {}
        }
    }
    let train = Pipeline::new(train).unwrap();
    let source = vec![a.clone(), b.clone()];
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    g.bench_function("authors_train_kitti", |x| {
        x.iter(|| black_box(train.run(&mut rng, a, &source).unwrap()))
    });
    let test = Pipeline::new(PipelineConfig::authors_test_kitti()).unwrap();
    g.bench_function("authors_test_kitti", |x| x.iter(|| black_box(test.run(&mut rng, a, &source).unwrap())));
    g.finish();
}

fn all(c: &mut Criterion) {
    let Some((a, b)) = load() else { return };
    global(c, &a);
    mixers(c, &a, &b);
    range_interp(c, &a);
    pipeline(c, &a, &b);
}

criterion_group!(benches, all);
criterion_main!(benches);
