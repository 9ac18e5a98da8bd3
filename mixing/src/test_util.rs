//! Test helpers shared by the mixers' unit tests: synthetic and edge-case scans, the real
//! SemanticKITTI pair, and row-by-row comparisons.

use std::collections::HashMap;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::scan::Scan;

/// One point's full row as bits: xyzi, semantic, instance, extra, created.
pub(crate) type RowKey = (Vec<u32>, Option<u32>, Option<u32>, bool);

pub(crate) fn row_key(s: &Scan, i: usize) -> RowKey {
    let mut bits: Vec<u32> = s.xyzi[i].iter().map(|v| v.to_bits()).collect();
    bits.extend(s.extra_row(i).iter().map(|v| v.to_bits()));
    (bits, s.semantic.as_ref().map(|v| v[i]), s.instance.as_ref().map(|v| v[i]), s.is_created(i))
}

/// Multiset of full rows.
pub(crate) fn multiset<I: IntoIterator<Item = RowKey>>(rows: I) -> HashMap<RowKey, usize> {
    let mut m = HashMap::new();
    for r in rows {
        *m.entry(r).or_insert(0) += 1;
    }
    m
}

/// A labelled scan with an extra channel: points spread over all directions and pitches
/// −30°..+8°, from a seed so A and B differ.
pub(crate) fn synthetic(seed: u64, n: usize) -> Scan {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut xyzi = Vec::with_capacity(n);
    for _ in 0..n {
        let yaw: f32 = rng.random_range(-std::f32::consts::PI..std::f32::consts::PI);
        let pitch: f32 = rng.random_range(-30f32..8.0).to_radians();
        let r: f32 = rng.random_range(1.0..60.0);
        let i: f32 = rng.random();
        xyzi.push([r * pitch.cos() * yaw.cos(), r * pitch.cos() * yaw.sin(), r * pitch.sin(), i]);
    }
    let semantic = (0..n).map(|_| rng.random_range(0..20)).collect();
    let instance = (0..n).map(|_| rng.random_range(0..4)).collect();
    let mut s = Scan::from_xyzi(xyzi).with_labels(semantic, Some(instance)).unwrap();
    s.extra_names = vec!["ring".into()];
    s.extra = (0..n).map(|k| (k as u64 * 7 + seed) as f32).collect();
    s
}

/// The source (0 = A, 1 = B) of each output point, asserting that the output is a
/// subsequence of A's rows followed by a subsequence of B's rows (so every output point is
/// exactly one input point, used once, in input order). Rows of A and B must be distinct.
pub(crate) fn split_sources(out: &Scan, a: &Scan, b: &Scan) -> Vec<usize> {
    let (mut src, mut next) = (0, [0usize, 0]);
    let scans = [a, b];
    let mut sources = Vec::with_capacity(out.len());
    for j in 0..out.len() {
        let key = row_key(out, j);
        loop {
            let s = scans[src];
            match (next[src]..s.len()).find(|&i| row_key(s, i) == key) {
                Some(i) => {
                    next[src] = i + 1;
                    break;
                }
                None if src == 0 => src = 1,
                None => panic!("output point {j} is not a remaining input point in order"),
            }
        }
        sources.push(src);
    }
    sources
}

/// Points straddling each of the given pitches and yaws (± up to 2e-6 rad, in steps near
/// an f32 ulp), at several ranges, plus the awkward ones: the origin, the axes, straight
/// up and down, the ±π seam with ±0, tiny and huge coordinates, NaN.
pub(crate) fn edge_points(pitches: &[f64], yaws: &[f64]) -> Vec<[f32; 4]> {
    let mut pts = Vec::new();
    let jitter = (-12..=12).map(|j: i32| j.signum() as f64 * 1e-7 * 1.6f64.powi(j.abs()) * 0.1);
    let jitter: Vec<f64> = jitter.collect();
    let put = |pts: &mut Vec<[f32; 4]>, pitch: f64, yaw: f64, r: f64| {
        let (x, y, z) = (r * pitch.cos() * yaw.cos(), -r * pitch.cos() * yaw.sin(), r * pitch.sin());
        pts.push([x as f32, y as f32, z as f32, pts.len() as f32]);
    };
    for &p in pitches {
        for &j in &jitter {
            for (yaw, r) in [(0.3, 0.7), (-2.0, 9.0), (2.9, 60.0)] {
                put(&mut pts, p + j, yaw, r);
            }
        }
    }
    for &yw in yaws {
        for &j in &jitter {
            for (pitch, r) in [(0.01, 0.7), (-0.2, 9.0), (0.04, 60.0)] {
                put(&mut pts, pitch, yw + j, r);
            }
        }
    }
    let n = pts.len() as f32;
    for (i, p) in [
        [0.0, 0.0, 0.0],
        [-0.0, -0.0, -0.0],
        [0.0, 0.0, 5.0],
        [0.0, 0.0, -5.0],
        [5.0, 0.0, 0.0],
        [-5.0, 0.0, 0.0],
        [-5.0, -0.0, 0.0],
        [-5.0, 1e-30, 0.0],
        [-5.0, -1e-30, 0.0],
        [0.0, 5.0, 0.0],
        [0.0, -5.0, 0.0],
        [1e-30, 1e-30, 1e-30],
        [1e30, -1e30, 1e29],
        [f32::NAN, 1.0, 1.0],
        [1.0, 1.0, f32::NAN],
    ]
    .into_iter()
    .enumerate()
    {
        pts.push([p[0], p[1], p[2], n + i as f32]);
    }
    pts
}

/// A scan of `pts` with labels and an extra channel tagged by `tag` (so A's and B's rows
/// differ).
pub(crate) fn scan_of(pts: Vec<[f32; 4]>, tag: f32) -> Scan {
    let n = pts.len();
    let mut s = Scan::from_xyzi(pts).with_labels((0..n as u32).collect(), Some(vec![1; n])).unwrap();
    s.extra_names = vec!["tag".into()];
    s.extra = vec![tag; n];
    s
}

pub(crate) fn rows_bits(s: &Scan) -> Vec<RowKey> {
    (0..s.len()).map(|i| row_key(s, i)).collect()
}

/// Frames 000000 and 000001 of the SemanticKITTI sample, if present.
pub(crate) fn real_pair() -> Option<(Scan, Scan)> {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared/data/semantickitti-sample/sequences/00");
    let load = |frame: &str| -> Option<Scan> {
        let pts = std::fs::read(format!("{dir}/velodyne/{frame}.bin")).ok()?;
        let lab = std::fs::read(format!("{dir}/labels/{frame}.label")).ok()?;
        let f: Vec<f32> = pts.chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().unwrap())).collect();
        let l: Vec<u32> = lab.chunks_exact(4).map(|c| u32::from_le_bytes(c.try_into().unwrap())).collect();
        let xyzi = f.chunks_exact(4).map(|c| [c[0], c[1], c[2], c[3]]).collect();
        Scan::from_xyzi(xyzi)
            .with_labels(l.iter().map(|v| v & 0xffff).collect(), Some(l.iter().map(|v| v >> 16).collect()))
            .ok()
    };
    match (load("000000"), load("000001")) {
        (Some(a), Some(b)) => Some((a, b)),
        _ => {
            eprintln!("skipping: SemanticKITTI sample not found under {dir}");
            None
        }
    }
}
