//! Hostile inputs never panic: random plans (tiny and huge grids, extreme areas, offsets,
//! angles, windows, thresholds) on random scans (NaN and infinite coordinates, points at the
//! origin, duplicates, one point, mismatched labels) either work or return an error. Where an
//! op succeeds, its output's arrays are consistent and every non-created point is an input row.

use std::collections::HashSet;

use mixing::{
    Direction, Flip, FlipPlan, FrustumMix, FrustumMixPlan, GridSpec, InstanceCopy, InstanceCopyPlan, Jitter,
    JitterPlan, LaserMix, LaserMixPlan, Mixer, Paste, PolarMix, PolarMixPlan, RangeInterp, Rotate,
    RotatePlan, Scale, ScalePlan, Scan, Sector, Transform, Translate, TranslatePlan, Window,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn hostile_scan(rng: &mut ChaCha8Rng, n: usize, labelled: bool) -> Scan {
    let specials = [0.0, -0.0, f32::NAN, f32::INFINITY, -f32::INFINITY, 1e-38, 1e30, -1e30];
    let mut xyzi = Vec::with_capacity(n);
    for _ in 0..n {
        let mut p = [0f32; 4];
        for v in &mut p {
            *v = if rng.random_bool(0.1) {
                specials[rng.random_range(0..specials.len())]
            } else {
                rng.random_range(-80.0..80.0)
            };
        }
        xyzi.push(p);
    }
    if n > 1 && rng.random_bool(0.5) {
        xyzi[1] = xyzi[0]; // a duplicate point
    }
    let mut s = Scan::from_xyzi(xyzi);
    if labelled {
        s.semantic = Some((0..n).map(|_| rng.random_range(0..25)).collect());
        s.instance = Some((0..n).map(|_| rng.random_range(0..3)).collect());
    }
    s
}

fn grid(rng: &mut ChaCha8Rng) -> GridSpec {
    let sides = [0, 1, 2, 3, 7, 64, 513, 70_000];
    let fovs = [(3.0, -25.0), (90.0, -90.0), (-5.0, -25.0), (10.0, 10.0), (f32::NAN, -25.0), (100.0, -1.0)];
    let (up, down) = fovs[rng.random_range(0..fovs.len())];
    GridSpec {
        height: sides[rng.random_range(0..sides.len())],
        width: sides[rng.random_range(0..sides.len())],
        fov_up_deg: up,
        fov_down_deg: down,
    }
}

fn pick<T: Copy>(rng: &mut ChaCha8Rng, v: &[T]) -> T {
    v[rng.random_range(0..v.len())]
}

fn row(s: &Scan, i: usize) -> (Vec<u32>, Option<u32>, Option<u32>) {
    let bits = s.xyzi[i].iter().map(|v| v.to_bits()).chain(s.extra_row(i).iter().map(|v| v.to_bits()));
    (bits.collect(), s.semantic.as_ref().map(|l| l[i]), s.instance.as_ref().map(|l| l[i]))
}

/// A successful output is consistent and its original points are input rows.
fn check(out: mixing::Result<Scan>, inputs: &[&Scan], geometry_kept: bool) {
    let Ok(out) = out else { return };
    out.check_lengths().unwrap();
    if geometry_kept {
        let pool: HashSet<_> = inputs.iter().flat_map(|s| (0..s.len()).map(move |i| row(s, i))).collect();
        for i in out.original_indices() {
            assert!(pool.contains(&row(&out, i)), "output point {i} is no input point");
        }
    }
}

#[test]
fn random_plans_on_hostile_scans_never_panic() {
    let mut rng = ChaCha8Rng::seed_from_u64(2026);
    let areas = [0, 1, 2, 3, 6, 64, 100_000];
    let angles = [0.0, 1.0, -4.0, 7.0, f64::NAN, f64::INFINITY, 1e300];
    for round in 0..100 {
        let n = pick(&mut rng, &[0, 1, 2, 5, 40, 300]);
        let labelled = rng.random_bool(0.7);
        let a = hostile_scan(&mut rng, n, labelled);
        let (m, b_labelled) = (pick(&mut rng, &[0, 1, 30]), rng.random_bool(0.7));
        let mut b = hostile_scan(&mut rng, m, b_labelled);
        if round % 17 == 0 {
            b.semantic = Some(vec![1; b.len() + 1]); // mismatched length
        }
        let (a, b) = (&a, &b);

        let fm = FrustumMixPlan {
            grid: grid(&mut rng),
            direction: if rng.random_bool(0.5) { Direction::Vertical } else { Direction::Horizontal },
            areas: pick(&mut rng, &areas),
            offset: pick(&mut rng, &[0, 1, 255, 511, 100_000]),
        };
        check(FrustumMix::default().apply(&fm, a, b), &[a, b], true);
        let fm_cfg = FrustumMix { grid: fm.grid, vertical_areas: vec![fm.areas], ..Default::default() };
        let _ = fm_cfg.sample(&mut rng, a, b);

        let lm = LaserMixPlan {
            fov_up_deg: pick(&mut rng, &[3.0, -25.0, 90.0, f32::NAN]),
            fov_down_deg: pick(&mut rng, &[-25.0, 3.0, -90.0]),
            areas: pick(&mut rng, &areas),
        };
        check(LaserMix::default().apply(&lm, a, b), &[a, b], true);
        let _ = LaserMix::default().apply_both(&lm, a, b);

        let pm = PolarMixPlan {
            swap: rng.random_bool(0.7).then(|| Sector {
                start: pick(&mut rng, &[-3.0f32, 0.0, f32::NAN, 5.0]),
                end: pick(&mut rng, &[0.1f32, 3.2, -1.0, f32::INFINITY]),
            }),
            paste: rng.random_bool(0.7).then(|| Paste {
                classes: vec![pick(&mut rng, &[0, 1, 10, 99])],
                angles: (0..pick(&mut rng, &[0, 1, 3])).map(|_| pick(&mut rng, &angles)).collect(),
            }),
        };
        check(PolarMix::default().apply(&pm, a, b), &[a, b], true);
        let polar_cfg = PolarMix { swap_p: pick(&mut rng, &[0.0, 0.5, 1.0, 2.0]), ..Default::default() };
        let _ = polar_cfg.sample(&mut rng, a, b);

        let ic = InstanceCopyPlan { classes: (0..pick(&mut rng, &[0, 1, 4])).map(|k| k * 5).collect() };
        check(InstanceCopy::default().apply(&ic, a, b), &[a, b], true);

        let ri = RangeInterp {
            grid: grid(&mut rng),
            window: pick(&mut rng, &Window::ALL),
            min_valid: pick(&mut rng, &[0, 1, 2, 8, 25]),
            threshold: pick(&mut rng, &[0.0, 0.6, 1.0, 1.5, f64::NAN]),
            ignore_label: 19,
            wrap_columns: rng.random_bool(0.5),
        };
        check(RangeInterp::default().apply(&ri, a), &[a], true);

        let angle = pick(&mut rng, &angles);
        check(Flip::default().apply(&FlipPlan { x: true, y: rng.random_bool(0.5) }, a), &[a], false);
        check(Rotate::default().apply(&RotatePlan { angle }, a), &[a], false);
        check(Scale::default().apply(&ScalePlan { factor: angle }, a), &[a], false);
        check(Translate::default().apply(&TranslatePlan { offset: [angle, 0.0, -angle] }, a), &[a], false);
        let jitter = JitterPlan { seed: round, std: [angle.abs(); 3], clip: [-angle, angle] };
        check(Jitter::default().apply(&jitter, a), &[a], false);
        let _ = Rotate { range: [angle, -angle] }.sample(&mut rng, a);
        let _ = Scale { range: [angle, 1.0] }.sample(&mut rng, a);
        let _ = Translate { std: [angle, 0.1, 0.1] }.sample(&mut rng, a);
    }
}
