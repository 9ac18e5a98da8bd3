//! Membership against eq. (1)'s projection, the authors' draws, and the key-table fast path at
//! every row and sector edge.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::*;
use crate::test_util::{edge_points, multiset, real_pair, row_key, rows_bits, scan_of, synthetic};

/// Every output row is one input row: A's contribution then B's, and nothing else.
fn assert_conserved(out: &Scan, a: &Scan, b: &Scan) {
    out.check_lengths().unwrap();
    let mut pool = multiset((0..a.len()).map(|i| row_key(a, i)).chain((0..b.len()).map(|i| row_key(b, i))));
    for i in 0..out.len() {
        let c = pool.get_mut(&row_key(out, i)).expect("output point not among the inputs");
        assert!(*c > 0, "output point used more often than it occurs in the inputs");
        *c -= 1;
    }
}

/// Region of a point computed in the test: project with eq. (1), then locate by the cuts.
fn region_by_projection(plan: &FrustumMixPlan, p: &[f32; 4]) -> usize {
    let g = plan.grid.grid().unwrap();
    let cell = g.project(p[0], p[1], p[2]);
    let cuts =
        linspace_cuts(if plan.direction == Direction::Vertical { g.height } else { g.width }, plan.areas);
    let r = match plan.direction {
        Direction::Vertical => cell.row as usize,
        Direction::Horizontal => (cell.col as usize + g.width - plan.offset) % g.width,
    };
    (0..plan.areas).find(|&k| cuts[k] <= r && r < cuts[k + 1]).unwrap()
}

fn check_membership(plan: &FrustumMixPlan, a: &Scan, b: &Scan) {
    let out = FrustumMix::default().apply(plan, a, b).unwrap();
    assert_conserved(&out, a, b);
    let ka: Vec<usize> =
        (0..a.len()).filter(|&i| region_by_projection(plan, &a.xyzi[i]).is_multiple_of(2)).collect();
    let kb: Vec<usize> = (0..b.len()).filter(|&i| region_by_projection(plan, &b.xyzi[i]) % 2 == 1).collect();
    assert!(!ka.is_empty() && !kb.is_empty(), "test scans must exercise both sources");
    assert_eq!(out.len(), ka.len() + kb.len());
    // Order: A's kept points in order, then B's.
    for (j, &i) in ka.iter().enumerate() {
        assert_eq!(row_key(&out, j), row_key(a, i));
    }
    for (j, &i) in kb.iter().enumerate() {
        assert_eq!(row_key(&out, ka.len() + j), row_key(b, i));
    }
    // The plan's own helper agrees with the projection.
    let g = plan.grid.grid().unwrap();
    for p in out.xyzi.iter().take(200) {
        let c = g.project(p[0], p[1], p[2]);
        let idx = if plan.direction == Direction::Vertical { c.row } else { c.col } as usize;
        assert_eq!(plan.region(idx).unwrap(), region_by_projection(plan, p));
    }
}

#[test]
fn linspace_cuts_match_numpy() {
    // python3 -c "import numpy as np; print(np.linspace(0, 64, n + 1).astype(int))"
    assert_eq!(linspace_cuts(64, 3), [0, 21, 42, 64]);
    assert_eq!(linspace_cuts(64, 4), [0, 16, 32, 48, 64]);
    assert_eq!(linspace_cuts(64, 5), [0, 12, 25, 38, 51, 64]);
    assert_eq!(linspace_cuts(64, 6), [0, 10, 21, 32, 42, 53, 64]);
    assert_eq!(linspace_cuts(512, 2), [0, 256, 512]);
    assert_eq!(linspace_cuts(32, 6), [0, 5, 10, 16, 21, 26, 32]);
    assert_eq!(linspace_cuts(480, 3), [0, 160, 320, 480]);
}

#[test]
fn vertical_membership() {
    let (a, b) = (synthetic(1, 3000), synthetic(2, 2500));
    for areas in [1, 3, 4, 5, 6, 64] {
        let plan = FrustumMixPlan {
            grid: GridSpec::kitti_frustum(),
            direction: Direction::Vertical,
            areas,
            offset: 0,
        };
        if areas == 1 {
            assert_eq!(FrustumMix::default().apply(&plan, &a, &b).unwrap(), a);
            continue;
        }
        check_membership(&plan, &a, &b);
    }
}

#[test]
fn horizontal_membership_with_wrapping_offsets() {
    let (a, b) = (synthetic(3, 3000), synthetic(4, 2500));
    for (areas, offset) in [(2, 0), (2, 100), (2, 400), (3, 511), (5, 300)] {
        let plan = FrustumMixPlan {
            grid: GridSpec::kitti_frustum(),
            direction: Direction::Horizontal,
            areas,
            offset,
        };
        check_membership(&plan, &a, &b);
    }
    // Region 1 of (n = 2, offset 400) wraps: columns 144..400.
    let plan = FrustumMixPlan {
        grid: GridSpec::kitti_frustum(),
        direction: Direction::Horizontal,
        areas: 2,
        offset: 400,
    };
    assert_eq!(plan.region(399).unwrap(), 1);
    assert_eq!(plan.region(400).unwrap(), 0);
    assert_eq!(plan.region(511).unwrap(), 0);
    assert_eq!(plan.region(0).unwrap(), 0);
    assert_eq!(plan.region(143).unwrap(), 0);
    assert_eq!(plan.region(144).unwrap(), 1);
}

#[test]
fn horizontal_sample_reproduces_the_authors_sector() {
    let (a, b) = (synthetic(5, 10), synthetic(6, 10));
    let mix = FrustumMix { vertical_p: 0.0, ..Default::default() };
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    for _ in 0..50 {
        let plan = mix.sample(&mut rng, &a, &b).unwrap();
        assert_eq!((plan.direction, plan.areas), (Direction::Horizontal, 2));
        // B's sector must be [s, s + 256) for some s in 0..256.
        let b_cols: Vec<usize> = (0..512).filter(|&c| plan.region(c).unwrap() == 1).collect();
        assert_eq!(b_cols.len(), 256);
        let s = b_cols[0];
        assert!(s < 256, "start {s} outside randint[0, 256)");
        assert_eq!(b_cols, (s..s + 256).collect::<Vec<_>>());
        assert_eq!(plan.offset, (s + 256) % 512);
    }
}

#[test]
fn plan_replays_and_seeds_determine_plans() {
    let (a, b) = (synthetic(7, 2000), synthetic(8, 2000));
    let mix = FrustumMix::default();
    let mut seen = [false; 2];
    for seed in 0..20 {
        let (plan, out) = mix.run(&mut ChaCha8Rng::seed_from_u64(seed), &a, &b).unwrap();
        let again = mix.sample(&mut ChaCha8Rng::seed_from_u64(seed), &a, &b).unwrap();
        assert_eq!(plan, again);
        seen[(plan.direction == Direction::Vertical) as usize] = true;
        let json = serde_json::to_string(&plan).unwrap();
        let back: FrustumMixPlan = serde_json::from_str(&json).unwrap();
        let replay = FrustumMix::default().apply(&back, &a, &b).unwrap();
        assert_eq!(serde_json::to_vec(&replay).unwrap(), serde_json::to_vec(&out).unwrap());
        assert!(mix.vertical_areas.contains(&plan.areas) || plan.direction == Direction::Horizontal);
    }
    assert_eq!(seen, [true, true], "20 seeds should draw both directions");
}

#[test]
fn bad_plans_and_inputs_are_errors() {
    let (a, b) = (synthetic(1, 50), synthetic(2, 50));
    let mix = FrustumMix::default();
    let v = FrustumMixPlan {
        grid: GridSpec::kitti_frustum(),
        direction: Direction::Vertical,
        areas: 3,
        offset: 0,
    };
    let err = |plan: &FrustumMixPlan| mix.apply(plan, &a, &b).unwrap_err().to_string();
    assert!(err(&FrustumMixPlan { areas: 0, ..v.clone() }).contains("frustum_mix.areas"));
    assert!(err(&FrustumMixPlan { areas: 65, ..v.clone() }).contains("frustum_mix.areas"));
    assert!(err(&FrustumMixPlan { offset: 3, ..v.clone() }).contains("frustum_mix.offset"));
    let h = FrustumMixPlan { direction: Direction::Horizontal, areas: 2, offset: 512, ..v.clone() };
    assert!(err(&h).contains("frustum_mix.offset"));
    assert!(err(&FrustumMixPlan { areas: 513, offset: 0, ..h.clone() }).contains("frustum_mix.areas"));
    let mut bad_grid = v.clone();
    bad_grid.grid.height = 0;
    assert!(err(&bad_grid).contains("grid"));
    assert!(mix.apply(&v, &Scan::default(), &b).unwrap_err().to_string().contains("scan A has no points"));
    let mut unlabelled = b.clone();
    unlabelled.semantic = None;
    assert!(mix.apply(&v, &a, &unlabelled).unwrap_err().to_string().contains("labels"));
    assert!(mix.sample(&mut ChaCha8Rng::seed_from_u64(0), &a, &unlabelled).is_err());
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let none = FrustumMix { vertical_p: 1.0, vertical_areas: vec![], ..Default::default() };
    assert!(none.sample(&mut rng, &a, &b).unwrap_err().to_string().contains("frustum_mix.vertical_areas"));
    let zero = FrustumMix { vertical_p: 1.0, vertical_areas: vec![0], ..Default::default() };
    assert!(zero.sample(&mut rng, &a, &b).unwrap_err().to_string().contains("frustum_mix.areas"));
    let p = FrustumMix { vertical_p: 1.5, ..Default::default() };
    assert!(p.sample(&mut rng, &a, &b).unwrap_err().to_string().contains("frustum_mix.vertical_p"));
    assert!(v.region(64).is_err());
}

/// The mix by a naive reference: the region of every point from `project` and the
/// linspace cuts, then `select` and `append`.
fn naive(plan: &FrustumMixPlan, a: &Scan, b: &Scan) -> Scan {
    let region = |p: &[f32; 4]| region_by_projection(plan, p);
    let ia: Vec<usize> = (0..a.len()).filter(|&i| region(&a.xyzi[i]) % 2 == 0).collect();
    let ib: Vec<usize> = (0..b.len()).filter(|&i| region(&b.xyzi[i]) % 2 == 1).collect();
    let mut out = a.select(&ia);
    out.append(&b.select(&ib)).unwrap();
    out
}

#[test]
fn fast_path_equals_the_naive_reference_at_every_edge() {
    let specs = [
        GridSpec::kitti_frustum(),
        GridSpec::nuscenes_frustum(),
        GridSpec { height: 7, width: 33, fov_up_deg: 90.0, fov_down_deg: -90.0 },
        GridSpec { height: 20, width: 2048, fov_up_deg: -5.0, fov_down_deg: -25.0 },
    ];
    for grid in specs {
        let (h, w) = (grid.height, grid.width);
        let (up, down) = (grid.fov_up_deg.to_radians() as f64, grid.fov_down_deg.to_radians() as f64);
        let mut plans = Vec::new();
        for areas in [1, 2, 3, 4, 5, 6, 7, h] {
            if areas <= h {
                plans.push(FrustumMixPlan { grid, direction: Direction::Vertical, areas, offset: 0 });
            }
        }
        for areas in [1, 2, 3, 5, 7, w.min(512)] {
            for offset in [0, 1, w / 2, w - 1, (w * 5) / 7] {
                if areas <= w {
                    plans.push(FrustumMixPlan { grid, direction: Direction::Horizontal, areas, offset });
                }
            }
        }
        // Every row edge, and for each horizontal plan its sector edges (plus the seam).
        let pitches: Vec<f64> = (0..=h).map(|r| up - r as f64 * (up - down) / h as f64).collect();
        for plan in plans {
            let yaws: Vec<f64> = match plan.direction {
                Direction::Vertical => vec![-std::f64::consts::PI, 0.0],
                Direction::Horizontal => std::iter::once(0)
                    .chain(plan.cuts().unwrap().iter().map(|c| (c + plan.offset) % w))
                    .map(|c| (2.0 * c as f64 / w as f64 - 1.0) * std::f64::consts::PI)
                    .collect(),
            };
            let pts = edge_points(&pitches, &yaws);
            let (a, b) = (scan_of(pts.clone(), 0.0), scan_of(pts, 1.0));
            let out = FrustumMix::default().apply(&plan, &a, &b).unwrap();
            assert!(rows_bits(&out) == rows_bits(&naive(&plan, &a, &b)), "{plan:?}");
        }
    }
}

#[test]
fn real_scan_pair() {
    let Some((a, b)) = real_pair() else { return };
    for plan in [
        FrustumMixPlan {
            grid: GridSpec::kitti_frustum(),
            direction: Direction::Vertical,
            areas: 5,
            offset: 0,
        },
        FrustumMixPlan {
            grid: GridSpec::kitti_frustum(),
            direction: Direction::Horizontal,
            areas: 2,
            offset: 300,
        },
    ] {
        check_membership(&plan, &a, &b);
    }
}
