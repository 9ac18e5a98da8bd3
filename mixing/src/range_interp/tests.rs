//! Known answers drawn as pictures, the authors' loop transcribed, and properties on real data.

use std::collections::HashMap;
use std::path::Path;

use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::*;
use crate::projection::Cell;
use crate::range_image::RangeImage;

/// An 8×16 grid over KITTI's +3°/−25°: rows of 3.5°, columns of 22.5°.
fn small() -> GridSpec {
    GridSpec { height: 8, width: 16, fov_up_deg: 3.0, fov_down_deg: -25.0 }
}

/// The point at range `d` through the centre of pixel (row, col): eq. (1) inverted. Asserts
/// that `project` puts it back on that pixel.
fn at(spec: &GridSpec, row: u32, col: u32, d: f64) -> [f32; 3] {
    let (h, w) = (spec.height as f64, spec.width as f64);
    // u = ½(yaw/π + 1)·W with yaw = −atan2(y, x); v = (1 − (pitch − φ_down)/φ)·H.
    let azimuth = -(2.0 * (col as f64 + 0.5) / w - 1.0) * std::f64::consts::PI;
    let (up, down) = ((spec.fov_up_deg as f64).to_radians(), (spec.fov_down_deg as f64).to_radians());
    let pitch = (1.0 - (row as f64 + 0.5) / h) * (up - down) + down;
    let p = [
        (d * pitch.cos() * azimuth.cos()) as f32,
        (d * pitch.cos() * azimuth.sin()) as f32,
        (d * pitch.sin()) as f32,
    ];
    assert_eq!(spec.grid().unwrap().project(p[0], p[1], p[2]), Cell { row, col }, "at({row}, {col})");
    p
}

/// Ignore id of the pictures: the letter `i`.
const IGNORE: u32 = 9;

fn plan(window: Window, min_valid: usize, threshold: f64, wrap_columns: bool) -> RangeInterp {
    RangeInterp { grid: small(), window, min_valid, threshold, ignore_label: IGNORE, wrap_columns }
}

/// Runs `plan` on a picture and compares with it. Lowercase letters are input points (label
/// `a` = 1, …, `i` = 9 = ignore), uppercase letters the expected fills with that label, `?` a
/// fill labelled ignore, `.` an empty pixel.
fn check(plan: &RangeInterp, picture: &[&str]) {
    let grid = plan.grid.grid().unwrap();
    assert_eq!((picture.len(), picture[0].len()), (grid.height, grid.width), "picture size");
    let mut xyzi = Vec::new();
    let mut labels = Vec::new();
    for (r, line) in picture.iter().enumerate() {
        for (c, ch) in line.chars().enumerate() {
            if ch.is_ascii_lowercase() {
                // Distinct ranges and intensities, so any mix-up shows.
                let [x, y, z] = at(&plan.grid, r as u32, c as u32, 10.0 + xyzi.len() as f64);
                xyzi.push([x, y, z, xyzi.len() as f32]);
                labels.push(ch as u32 - 'a' as u32 + 1);
            }
        }
    }
    let scan = Scan::from_xyzi(xyzi).with_labels(labels, None).unwrap();
    let out = RangeInterp::default().apply(plan, &scan).unwrap();
    let fills = fill(plan, &grid, &owner_image(&grid, &scan), &scan);
    assert_eq!(out.len(), scan.len() + fills.pixels.len());
    let mut got: Vec<Vec<char>> = picture
        .iter()
        .map(|l| l.chars().map(|c| if c.is_ascii_lowercase() { c } else { '.' }).collect())
        .collect();
    for (j, &k) in fills.pixels.iter().enumerate() {
        let label = out.semantic.as_ref().unwrap()[scan.len() + j];
        let ch = if label == IGNORE { '?' } else { (b'A' + label as u8 - 1) as char };
        got[k as usize / grid.width][k as usize % grid.width] = ch;
    }
    let got: Vec<String> = got.into_iter().map(String::from_iter).collect();
    assert_eq!(got.join("\n"), picture.join("\n"), "\n{plan:?}\ngot:\n{}\n", got.join("\n"));
    assert_eq!(out.created_count(), fills.pixels.len());
}

#[test]
fn offsets_are_the_windows_of_tab7() {
    assert_eq!(Window::W1x3.offsets(), [(0, -1), (0, 1)]);
    assert_eq!(Window::W3x1.offsets(), [(-1, 0), (1, 0)]);
    assert_eq!(Window::W1x5.offsets(), [(0, -2), (0, -1), (0, 1), (0, 2)]);
    assert_eq!(Window::W5x1.offsets(), [(-2, 0), (-1, 0), (1, 0), (2, 0)]);
    assert_eq!(Window::Cross3x3.offsets(), [(-1, 0), (0, -1), (0, 1), (1, 0)]);
    assert_eq!(
        Window::Cross5x5.offsets(),
        [(-2, 0), (-1, 0), (0, -2), (0, -1), (0, 1), (0, 2), (1, 0), (2, 0)]
    );
    assert_eq!(
        Window::W3x3.offsets(),
        [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]
    );
    let counts: Vec<usize> = Window::ALL.iter().map(|w| w.neighbours()).collect();
    assert_eq!(counts, [2, 2, 4, 4, 4, 8, 14, 8, 24]);
    for w in Window::ALL {
        assert_eq!(w.name().parse::<Window>().unwrap(), w);
        assert!(!w.offsets().contains(&(0, 0)));
    }
}

/// One point each in the middle (a), the top-left (c) and the bottom-right corner (b); with
/// `min_valid` 1 every pixel whose window reaches a point is filled: the window's shape,
/// clipped at the border rows and, without wrapping, at the seam.
#[test]
fn every_window_by_hand() {
    let e = "................";
    let cases: [(Window, [&str; 8]); 9] = [
        (Window::W1x3, ["CcC.............", e, e, "......AaA.......", e, e, e, "..............Bb"]),
        (
            Window::W3x1,
            [
                ".c..............",
                ".C..............",
                ".......A........",
                ".......a........",
                ".......A........",
                e,
                "...............B",
                "...............b",
            ],
        ),
        (Window::W1x5, ["CcCC............", e, e, ".....AAaAA......", e, e, e, ".............BBb"]),
        (
            Window::W5x1,
            [
                ".c..............",
                ".C.....A........",
                ".C.....A........",
                ".......a........",
                ".......A........",
                ".......A.......B",
                "...............B",
                "...............b",
            ],
        ),
        (
            Window::Cross3x3,
            [
                "CcC.............",
                ".C..............",
                ".......A........",
                "......AaA.......",
                ".......A........",
                e,
                "...............B",
                "..............Bb",
            ],
        ),
        (
            Window::Cross5x5,
            [
                "CcCC............",
                ".C.....A........",
                ".C.....A........",
                ".....AAaAA......",
                ".......A........",
                ".......A.......B",
                "...............B",
                ".............BBb",
            ],
        ),
        (
            Window::W3x5,
            [
                "CcCC............",
                "CCCC............",
                ".....AAAAA......",
                ".....AAaAA......",
                ".....AAAAA......",
                e,
                ".............BBB",
                ".............BBb",
            ],
        ),
        (
            Window::W3x3,
            [
                "CcC.............",
                "CCC.............",
                "......AAA.......",
                "......AaA.......",
                "......AAA.......",
                e,
                "..............BB",
                "..............Bb",
            ],
        ),
        (
            Window::W5x5,
            [
                "CcCC............",
                "CCCC.AAAAA......",
                "CCCC.AAAAA......",
                ".....AAaAA......",
                ".....AAAAA......",
                ".....AAAAA...BBB",
                ".............BBB",
                ".............BBb",
            ],
        ),
    ];
    for (window, picture) in &cases {
        check(&plan(*window, 1, 0.6, false), picture);
    }
}

/// With wrapping, windows reach across the seam (column 15 next to column 0), never across the
/// top and bottom rows.
#[test]
fn wrapping_joins_the_seam_but_not_the_rows() {
    let e = "................";
    check(
        &plan(Window::W1x5, 1, 0.6, true),
        &["CcCC...........C", e, e, ".....AAaAA......", e, e, e, "BB...........BBb"],
    );
    check(
        &plan(Window::W5x5, 1, 0.6, true),
        &[
            "CcCC...........C",
            "CCCC.AAAAA.....C",
            "CCCC.AAAAA.....C",
            ".....AAaAA......",
            ".....AAAAA......",
            "BB...AAAAA...BBB",
            "BB...........BBB",
            "BB...........BBb",
        ],
    );
    // Row 7 would see rows 6 and 0 if rows wrapped.
    check(&plan(Window::W3x1, 2, 0.6, true), &["....a...........", e, e, e, e, e, "....a...........", e]);
    // The authors' seam: column 0 (neighbours 15 and 1) and 15 (14 and 0) fill only when wrapping.
    let seam = |wrap, r4, r5| {
        check(&plan(Window::W1x3, 2, 0.6, wrap), &[e, e, e, e, r4, r5, e, e]);
    };
    seam(false, ".a.............b", "a.............a.");
    seam(true, "?a.............b", "a.............aA");
}

#[test]
fn threshold_and_ties() {
    let e = "................";
    // Cross of 4: 3 of 4 = 0.75 keeps; 2 of 4 is a tie (a wins, 0.5 < 0.6) → ignore; 3 ignore
    // votes win like any label → ignore.
    let t = plan(Window::Cross3x3, 4, 0.6, false);
    check(&t, &[e, e, "...a....a....i..", "..aAb..a?b..i?i.", "...a....b....a..", e, e, e]);
    // Ties go to the lowest label even when the higher one comes first in the window.
    let t = plan(Window::Cross3x3, 4, 0.5, false);
    check(&t, &[e, e, "........b.......", ".......bAa......", "........a.......", e, e, e]);
    // 3 of 5 = 0.6 meets a 0.6 threshold exactly; at 0.65 it does not.
    let five = |thr, mid| {
        check(
            &plan(Window::W3x3, 5, thr, false),
            &[e, e, "..aaa...........", mid, "..i.i...........", e, e, e],
        );
    };
    five(0.6, "...A............");
    five(0.65, "...?............");
}

#[test]
fn min_valid_counts_window_owners() {
    let e = "................";
    let row = ".....aaa........";
    check(&plan(Window::W3x3, 3, 0.6, false), &[e, "......A.........", row, "......A.........", e, e, e, e]);
    check(&plan(Window::W3x3, 2, 0.6, false), &[e, ".....AAA........", row, ".....AAA........", e, e, e, e]);
}

/// Two points at (2, 7) and (2, 9), chosen with simple coordinates.
fn pair() -> Scan {
    let g = small().grid().unwrap();
    let (p, q) = ([10.0, 2.0, -1.0], [10.0, -6.0, -1.0]);
    assert_eq!(g.project(p[0], p[1], p[2]), Cell { row: 2, col: 7 });
    assert_eq!(g.project(q[0], q[1], q[2]), Cell { row: 2, col: 9 });
    let mut s = Scan::from_xyzi(vec![[p[0], p[1], p[2], 0.25], [q[0], q[1], q[2], 0.75]])
        .with_labels(vec![1, 1], Some(vec![4, 4]))
        .unwrap();
    s.extra_names = vec!["ring".into(), "time".into()];
    s.extra = vec![3.0, 0.5, 5.0, 1.5];
    s
}

#[test]
fn means_labels_instances_and_extras_by_hand() {
    let p = RangeInterp { grid: small(), ..Default::default() };
    let s = pair();
    let out = p.apply(&p, &s).unwrap();
    assert_eq!(out.len(), 3);
    assert_eq!(out.xyzi[..2], s.xyzi[..]);
    assert_eq!(out.xyzi[2], [10.0, -2.0, -1.0, 0.5]);
    assert_eq!(out.extra, [3.0, 0.5, 5.0, 1.5, 4.0, 1.0]);
    assert_eq!(out.semantic.as_deref(), Some(&[1, 1, 1][..]));
    assert_eq!(out.instance.as_deref(), Some(&[4, 4, 4][..]));
    assert_eq!(out.created.as_deref(), Some(&[false, false, true][..]));
    // Disagreeing labels: ignore, and no instance.
    let mut d = s.clone();
    d.semantic = Some(vec![1, 2]);
    let out = p.apply(&p, &d).unwrap();
    assert_eq!((out.semantic.unwrap()[2], out.instance.unwrap()[2]), (19, 0));

    // A cross of four around (2, 8); window order (1, 8), (2, 7), (2, 9), (3, 8).
    let g = small().grid().unwrap();
    let mut s = pair();
    s.xyzi.push([10.0, -2.0, -0.25, 0.125]);
    s.xyzi.push([10.0, -2.0, -1.5, 0.875]);
    assert_eq!(g.project(10.0, -2.0, -0.25), Cell { row: 1, col: 8 });
    assert_eq!(g.project(10.0, -2.0, -1.5), Cell { row: 3, col: 8 });
    s.extra.extend([6.0, 2.5, 10.0, 3.5]);
    s.semantic = Some(vec![1, 2, 1, 1]);
    s.instance = Some(vec![4, 7, 4, 4]);
    let c = RangeInterp { grid: small(), window: Window::Cross3x3, min_valid: 4, ..Default::default() };
    let out = c.apply(&c, &s).unwrap();
    assert_eq!(out.len(), 5);
    assert_eq!(out.xyzi[4], [10.0, -2.0, -0.9375, 0.5]);
    assert_eq!(out.extra[8..], [6.0, 2.0]);
    // Sums run in f64: 1 + 3·2⁻²⁴ is 1 in f32 (mean 0.25), but 0.25 + 1.5 ulp in f64, which
    // rounds to 0.25 + 2 ulp = 0.25 + 2⁻²⁴.
    let mut tiny = s.clone();
    for (i, v) in [2f32.powi(-24), 2f32.powi(-24), 1.0, 2f32.powi(-24)].into_iter().enumerate() {
        tiny.xyzi[i][3] = v;
    }
    assert_eq!(c.apply(&c, &tiny).unwrap().xyzi[4][3], 0.25 + 2f32.powi(-24));
    // 3 of 4 votes for label 1, whose owners all belong to instance 4.
    assert_eq!((out.semantic.as_ref().unwrap()[4], out.instance.as_ref().unwrap()[4]), (1, 4));
    // Split instance under the winning label: no instance.
    s.instance = Some(vec![4, 7, 4, 5]);
    let out = c.apply(&c, &s).unwrap();
    assert_eq!((out.semantic.as_ref().unwrap()[4], out.instance.as_ref().unwrap()[4]), (1, 0));
    // Instance ids without semantic labels: kept when all owners agree.
    s.semantic = None;
    s.instance = Some(vec![3, 3, 3, 3]);
    let out = c.apply(&c, &s).unwrap();
    assert_eq!((out.semantic, out.instance.unwrap()[4]), (None, 3));
}

#[test]
fn created_points_feed_and_flags_are_kept() {
    let p = RangeInterp { grid: small(), ..Default::default() };
    // The second point was pasted by InstanceCopy: it still owns its pixel.
    let mut s = pair();
    s.created = Some(vec![false, true]);
    let out = p.apply(&p, &s).unwrap();
    assert_eq!(out.created.as_deref(), Some(&[false, true, true][..]));
    assert_eq!(out.original_indices(), [0]);
    out.validate().unwrap();
    // Nothing to fill: the input, with explicit flags.
    let one = s.select(&[0]);
    let out = p.apply(&p, &one).unwrap();
    assert_eq!((out.len(), out.created.as_deref()), (1, Some(&[false][..])));
}

#[test]
fn unlabelled_scans_fill_the_same_points() {
    let p = RangeInterp { grid: small(), window: Window::W5x5, min_valid: 1, ..Default::default() };
    let s = pair();
    let labelled = p.apply(&p, &s).unwrap();
    let mut bare = s.clone();
    bare.semantic = None;
    bare.instance = None;
    let out = p.apply(&p, &bare).unwrap();
    assert!(out.len() > 20);
    assert_eq!((out.xyzi, out.extra, out.created), (labelled.xyzi, labelled.extra, labelled.created));
    assert_eq!((out.semantic, out.instance), (None, None));
}

#[test]
fn plan_round_trips_and_replays() {
    let s = synthetic(11, 3000);
    let op = RangeInterp {
        grid: GridSpec::kitti_frustum(),
        window: Window::W3x5,
        min_valid: 3,
        threshold: 0.5,
        ignore_label: 0,
        wrap_columns: true,
    };
    let (plan, out) = op.run(&mut ChaCha8Rng::seed_from_u64(0), &s).unwrap();
    assert_eq!(plan, op);
    let back: RangeInterp = serde_json::from_str(&serde_json::to_string(&plan).unwrap()).unwrap();
    assert_eq!(back, plan);
    let replay = RangeInterp::default().apply(&back, &s).unwrap();
    assert!(replay.len() > s.len());
    assert_eq!(serde_json::to_vec(&replay).unwrap(), serde_json::to_vec(&out).unwrap());
    let cfg: RangeInterp = serde_json::from_str(r#"{"window": "cross5x5"}"#).unwrap();
    assert_eq!(cfg, RangeInterp { window: Window::Cross5x5, ..Default::default() });
}

#[test]
fn bad_inputs_are_errors() {
    let op = RangeInterp::default();
    let s = pair();
    let err = |p: &RangeInterp, s: &Scan| p.apply(p, s).unwrap_err().to_string();
    assert_eq!(err(&op, &Scan::default()), "scan has no points");
    let mut short = s.clone();
    short.semantic = Some(vec![1]);
    assert_eq!(err(&op, &short), "semantic labels has 1 entries for 2 points");
    assert_eq!(
        err(&RangeInterp { min_valid: 0, ..op.clone() }, &s),
        "invalid range_interp.min_valid = 0 for window 1x3: must lie in 1..=2, the window's neighbour count"
    );
    for w in Window::ALL {
        let p = RangeInterp { window: w, min_valid: w.neighbours() + 1, ..op.clone() };
        let e = err(&p, &s);
        assert!(e.contains(&format!("1..={}", w.neighbours())), "{e}");
        let p = RangeInterp { window: w, min_valid: w.neighbours(), ..op.clone() };
        p.apply(&p, &s).unwrap();
    }
    for t in [1.5, -0.1, f64::NAN] {
        let e = err(&RangeInterp { threshold: t, ..op.clone() }, &s);
        assert!(e.starts_with("invalid range_interp.threshold"), "{e}");
    }
    let mut g = op.clone();
    g.grid.width = 0;
    assert!(err(&g, &s).contains("grid"));
    assert!(op.sample(&mut ChaCha8Rng::seed_from_u64(0), &Scan::default()).is_err());
    assert!(RangeInterp { min_valid: 3, ..op.clone() }
        .sample(&mut ChaCha8Rng::seed_from_u64(0), &s)
        .is_err());
    let e = "2x2".parse::<Window>().unwrap_err().to_string();
    assert!(e.starts_with("invalid range_interp.window = 2x2: expected one of 1x3"), "{e}");
    let e = serde_json::from_str::<RangeInterp>(r#"{"window": "2x2"}"#).unwrap_err().to_string();
    assert!(e.contains("range_interp.window"), "{e}");
}

/// A labelled scan with an extra channel and distinct ranges, spread over the KITTI FOV.
fn synthetic(seed: u64, n: usize) -> Scan {
    use rand::Rng;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let xyzi = (0..n)
        .map(|k| {
            let yaw: f32 = rng.random_range(-std::f32::consts::PI..std::f32::consts::PI);
            let pitch: f32 = rng.random_range(-26f32..4.0).to_radians();
            let r = 2.0 + k as f32 * 0.01;
            [r * pitch.cos() * yaw.cos(), r * pitch.cos() * yaw.sin(), r * pitch.sin(), rng.random()]
        })
        .collect();
    let semantic = (0..n).map(|_| rng.random_range(0..5)).collect();
    let instance = (0..n).map(|_| rng.random_range(0..3)).collect();
    let mut s = Scan::from_xyzi(xyzi).with_labels(semantic, Some(instance)).unwrap();
    s.extra_names = vec!["ring".into()];
    s.extra = (0..n).map(|k| k as f32).collect();
    s
}

/// SemanticKITTI 00/000000 with raw semantic ids and instance ids, if the sample is present.
fn real() -> Option<Scan> {
    let dir =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/semantickitti-sample/sequences/00");
    let (Ok(bin), Ok(lab)) =
        (std::fs::read(dir.join("velodyne/000000.bin")), std::fs::read(dir.join("labels/000000.label")))
    else {
        eprintln!("skipping: SemanticKITTI sample not found under {}", dir.display());
        return None;
    };
    let f = |c: &[u8]| f32::from_le_bytes(c.try_into().unwrap());
    let xyzi = bin.chunks_exact(16).map(|r| [f(&r[..4]), f(&r[4..8]), f(&r[8..12]), f(&r[12..])]).collect();
    let raw: Vec<u32> = lab.chunks_exact(4).map(|c| u32::from_le_bytes(c.try_into().unwrap())).collect();
    let scan = Scan::from_xyzi(xyzi)
        .with_labels(raw.iter().map(|l| l & 0xffff).collect(), Some(raw.iter().map(|l| l >> 16).collect()))
        .unwrap();
    Some(scan)
}

#[test]
fn owner_image_equals_range_image() {
    let mut scans = vec![synthetic(3, 20_000)];
    // Exact range ties: duplicated points must go to the lower index.
    let mut dup = scans[0].select(&(0..5000).chain(0..5000).collect::<Vec<_>>());
    dup.xyzi[7000][3] = 0.5;
    scans.push(dup);
    scans.extend(real());
    for s in &scans {
        for spec in [GridSpec::kitti_range(), GridSpec::kitti_frustum(), small()] {
            let g = spec.grid().unwrap();
            let want = RangeImage::build(&g, s, &g.project_scan(s));
            let got = owner_image(&g, s);
            assert!(got.iter().zip(&want.owner).all(|(&a, b)| (a != EMPTY).then_some(a) == *b));
        }
    }
}

/// The authors' loop, transcribed: per row, x = 1..W−2, an empty pixel whose left and right
/// neighbours are valid in the original image gets their float32 mean, and their label if the
/// two agree, else ignore.
fn authors(scan: &Scan, spec: &GridSpec, ignore: u32) -> Scan {
    let g = spec.grid().unwrap();
    let img = RangeImage::build(&g, scan, &g.project_scan(scan));
    let sem = scan.semantic.as_ref().unwrap();
    let mut add = Scan::from_xyzi(vec![]).with_labels(vec![], None).unwrap();
    for y in 0..g.height {
        for x in 1..g.width - 1 {
            let at = |x: usize| img.owner[y * g.width + x];
            if let (None, Some(l), Some(r)) = (at(x), at(x - 1), at(x + 1)) {
                let (a, b) = (scan.xyzi[l as usize], scan.xyzi[r as usize]);
                add.xyzi.push(std::array::from_fn(|c| (a[c] + b[c]) / 2.0));
                let (la, lb) = (sem[l as usize], sem[r as usize]);
                add.semantic.as_mut().unwrap().push(if la == lb { la } else { ignore });
            }
        }
    }
    let mut out = scan.clone();
    out.append(&add.mark_created()).unwrap();
    out
}

#[test]
fn defaults_reproduce_the_authors_loop_on_a_real_scan() {
    let Some(mut s) = real() else { return };
    s.instance = None;
    let op = RangeInterp::default();
    let ours = op.apply(&op, &s).unwrap();
    let theirs = authors(&s, &op.grid, op.ignore_label);
    assert!(ours.len() > s.len() + 1000, "the real scan has many isolated holes");
    assert_eq!(serde_json::to_vec(&ours).unwrap(), serde_json::to_vec(&theirs).unwrap());
    // Same on a synthetic scan with an extra-free, tiny grid where the seam matters.
    let s = synthetic(5, 400);
    let s = Scan::from_xyzi(s.xyzi).with_labels(s.semantic.unwrap(), None).unwrap();
    let op = RangeInterp { grid: GridSpec { height: 16, width: 64, ..small() }, ..Default::default() };
    let ours = op.apply(&op, &s).unwrap();
    assert!(ours.len() > s.len() + 10);
    assert_eq!(ours, authors(&s, &op.grid, op.ignore_label));
}

/// A point as bits: xyzi and extra channels, semantic label, instance id.
type Row = (Vec<u32>, Option<u32>, Option<u32>);

/// Created points as a multiset of bit patterns.
fn created_rows(s: &Scan) -> HashMap<Row, usize> {
    let mut m = HashMap::new();
    for i in (0..s.len()).filter(|&i| s.is_created(i)) {
        let mut bits: Vec<u32> = s.xyzi[i].iter().map(|v| v.to_bits()).collect();
        bits.extend(s.extra_row(i).iter().map(|v| v.to_bits()));
        let key = (bits, s.semantic.as_ref().map(|v| v[i]), s.instance.as_ref().map(|v| v[i]));
        *m.entry(key).or_insert(0) += 1;
    }
    m
}

#[test]
fn point_order_does_not_matter() {
    let mut scans = vec![synthetic(7, 30_000)];
    // The real scan holds one exact range tie between different points, which the point order
    // breaks (ties go to the lower index); keep only points with a unique range.
    if let Some(s) = real() {
        let mut seen: HashMap<u32, usize> = HashMap::new();
        (0..s.len()).for_each(|i| *seen.entry(s.range(i).to_bits()).or_insert(0) += 1);
        scans.push(s.select(&(0..s.len()).filter(|&i| seen[&s.range(i).to_bits()] == 1).collect::<Vec<_>>()));
    }
    for s in &scans {
        let mut order: Vec<usize> = (0..s.len()).collect();
        order.shuffle(&mut ChaCha8Rng::seed_from_u64(1));
        let reversed: Vec<usize> = (0..s.len()).rev().collect();
        for window in Window::ALL {
            let p = RangeInterp { window, wrap_columns: window == Window::W5x5, ..Default::default() };
            let base = created_rows(&p.apply(&p, s).unwrap());
            assert!(!base.is_empty(), "{window}");
            for idx in [&order, &reversed] {
                let other = p.apply(&p, &s.select(idx)).unwrap();
                // Not assert_eq!: a failure would print thousands of points.
                assert!(created_rows(&other) == base, "{window}: created points depend on the order");
            }
        }
    }
}

/// Three points on row 0 in columns 2, 3, 4 of [`small`], at ranges 10, 12, 14.
fn row_of_three(labels: [u32; 3]) -> Scan {
    let spec = small();
    let xyz: Vec<[f32; 4]> = [(2, 10.0), (3, 12.0), (4, 14.0)]
        .iter()
        .map(|&(c, d)| {
            let p = at(&spec, 0, c, d);
            [p[0], p[1], p[2], 0.5]
        })
        .collect();
    Scan::from_xyzi(xyz).with_labels(labels.to_vec(), None).unwrap()
}

#[test]
fn holdout_scores_a_refilled_pixel_by_hand() {
    let spec = small();
    let mut hidden = vec![false; 8 * 16];
    hidden[3] = true; // row 0, column 3: the middle point
    let p = plan(Window::W1x3, 2, 0.6, false);
    let s = row_of_three([1, 1, 1]);
    let got = score_hidden(&p, &s, &hidden).unwrap();
    // Independently: the new point is the mean of the outer two; its range is that vector's norm.
    let (a, b) = (at(&spec, 0, 2, 10.0), at(&spec, 0, 4, 14.0));
    let m: Vec<f64> = (0..3).map(|c| (a[c] as f64 + b[c] as f64) / 2.0).collect();
    let err = ((m[0] * m[0] + m[1] * m[1] + m[2] * m[2]).sqrt() - s.range(1) as f64).abs();
    assert_eq!((got.hidden, got.refilled, got.scored, got.label_kept, got.label_ignored), (1, 1, 1, 1, 0));
    assert!((got.range_error_sum - err).abs() < 1e-4, "{} vs {err}", got.range_error_sum);
    // The chord of two rays 45° apart at 10 and 14 m passes well inside 12 m: off the surface.
    assert!(err > OFF_SURFACE_M as f64 && got.off_surface == 1);
    assert_eq!(got.label_wrong(), 0);

    // The outer two disagree: ignore (1 of 2 votes < 0.6). They agree on a wrong class: wrong.
    let got = score_hidden(&p, &row_of_three([1, 1, 2]), &hidden).unwrap();
    assert_eq!((got.scored, got.label_kept, got.label_ignored, got.label_wrong()), (1, 0, 1, 0));
    let got = score_hidden(&p, &row_of_three([2, 1, 2]), &hidden).unwrap();
    assert_eq!((got.scored, got.label_kept, got.label_ignored, got.label_wrong()), (1, 0, 0, 1));
    // An ignore-labelled owner is refilled but not scored.
    let got = score_hidden(&p, &row_of_three([1, IGNORE, 1]), &hidden).unwrap();
    assert_eq!((got.refilled, got.scored), (1, 0));
    // A vertical window on row 0 has one neighbour row, all empty: nothing is refilled.
    let got = score_hidden(&plan(Window::W3x1, 1, 0.6, false), &s, &hidden).unwrap();
    assert_eq!((got.hidden, got.refilled), (1, 0));
    // Hiding an outer point leaves its pixel with one neighbour: 1x3 needs two.
    hidden[3] = false;
    hidden[2] = true;
    assert_eq!(score_hidden(&p, &s, &hidden).unwrap().refilled, 0);
}

#[test]
fn holdout_counts_add_up_on_a_real_scan() {
    let Some(s) = real() else { return };
    let s = Scan::from_xyzi(s.xyzi).with_labels(s.semantic.unwrap(), None).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    for window in Window::ALL {
        let p = RangeInterp { window, ignore_label: 0, ..Default::default() }; // raw 0: unlabeled
        let got = holdout(&p, &s, 0.05, &mut rng).unwrap();
        let occupied = owner_image(&p.grid.grid().unwrap(), &s).iter().filter(|&&o| o != EMPTY).count();
        // About 5 % of the occupied pixels (binomial, ±5 standard deviations).
        let sd = (occupied as f64 * 0.05 * 0.95).sqrt();
        assert!((got.hidden as f64 - occupied as f64 * 0.05).abs() < 5.0 * sd, "{window}: {got:?}");
        assert!(got.refilled <= got.hidden && got.scored <= got.refilled, "{window}: {got:?}");
        assert!(got.label_kept + got.label_ignored <= got.scored && got.off_surface <= got.refilled);
        // Isolated hidden pixels in a dense scan: most come back, most keep their label.
        assert!(got.refilled * 2 > got.hidden && got.label_kept * 2 > got.scored, "{window}: {got:?}");
    }
    // Nothing hidden, nothing scored; a scan without labels is an error naming the scan.
    let p = RangeInterp::default();
    assert_eq!(holdout(&p, &s, 0.0, &mut rng).unwrap(), HoldoutScore::default());
    let e = holdout(&p, &Scan::from_xyzi(s.xyzi.clone()), 0.1, &mut rng).unwrap_err().to_string();
    assert!(e.contains("scan") && e.contains("needs semantic labels"), "{e}");
    assert!(holdout(&p, &s, 1.5, &mut rng).unwrap_err().to_string().contains("holdout.share"));
}
