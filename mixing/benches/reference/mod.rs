//! Straightforward references of the mixing operations: per-point `project`, linear searches,
//! hash maps and per-pixel allocations, written from the text rather than from the
//! optimised code. The benches time them next to the crate's versions; the `reference_agrees`
//! test checks both give identical scans on real data.

#![allow(dead_code)]

use std::collections::{BTreeMap, HashMap, HashSet};

use mixing::{Direction, FrustumMixPlan, InstanceCopyPlan, LaserMixPlan, PolarMixPlan, RangeInterp, Scan};

/// Global transforms the textbook way: one 4×4 homogeneous matrix (f64) applied to every
/// point. `m` is row-major and acts on column vectors (x, y, z, 1).
pub fn affine(m: &[[f64; 4]; 4], scan: &Scan) -> Scan {
    let mut out = scan.clone();
    for p in &mut out.xyzi {
        let v = [p[0] as f64, p[1] as f64, p[2] as f64, 1.0];
        let mut r = [0.0; 3];
        for (k, rk) in r.iter_mut().enumerate() {
            *rk = (0..4).map(|j| m[k][j] * v[j]).sum();
        }
        p[..3].iter_mut().zip(r).for_each(|(o, v)| *o = v as f32);
    }
    out
}

/// The matrix of a counter-clockwise rotation about z by `angle`.
pub fn rotation_z(angle: f64) -> [[f64; 4]; 4] {
    let (s, c) = angle.sin_cos();
    [[c, -s, 0.0, 0.0], [s, c, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
}

/// numpy's `linspace(0, len, n + 1).astype(int)`.
fn cuts(len: usize, n: usize) -> Vec<usize> {
    let step = len as f64 / n as f64;
    let mut c: Vec<usize> = (0..n).map(|k| (k as f64 * step) as usize).collect();
    c.push(len);
    c
}

fn region(cuts: &[usize], v: usize) -> usize {
    cuts.iter().rposition(|&c| c <= v).unwrap().min(cuts.len() - 2)
}

fn join(a: &Scan, keep_a: &[usize], b: &Scan, take_b: &[usize]) -> Scan {
    let mut out = a.select(keep_a);
    out.append(&b.select(take_b)).unwrap();
    out
}

pub fn frustum_mix(plan: &FrustumMixPlan, a: &Scan, b: &Scan) -> Scan {
    let grid = plan.grid.grid().unwrap();
    let (len, shift) = match plan.direction {
        Direction::Vertical => (grid.height, 0),
        Direction::Horizontal => (grid.width, plan.offset),
    };
    let c = cuts(len, plan.areas);
    let region_of = |s: &Scan, i: usize| {
        let cell = grid.project(s.xyzi[i][0], s.xyzi[i][1], s.xyzi[i][2]);
        let v = match plan.direction {
            Direction::Vertical => cell.row as usize,
            Direction::Horizontal => (cell.col as usize + len - shift) % len,
        };
        region(&c, v)
    };
    let keep_a: Vec<usize> = (0..a.len()).filter(|&i| region_of(a, i) % 2 == 0).collect();
    let take_b: Vec<usize> = (0..b.len()).filter(|&i| region_of(b, i) % 2 == 1).collect();
    join(a, &keep_a, b, &take_b)
}

pub fn laser_mix(plan: &LaserMixPlan, a: &Scan, b: &Scan) -> Scan {
    let (up, down) = (plan.fov_up_deg.to_radians(), plan.fov_down_deg.to_radians());
    let n = plan.areas;
    let band = |p: &[f32; 4]| {
        let pitch = p[2].atan2((p[0] * p[0] + p[1] * p[1]).sqrt());
        let k = ((pitch - down) / (up - down) * n as f32).floor();
        if k.is_nan() || k < 0.0 {
            0
        } else {
            (k as usize).min(n - 1)
        }
    };
    let keep_a: Vec<usize> = (0..a.len()).filter(|&i| band(&a.xyzi[i]) % 2 == 0).collect();
    let take_b: Vec<usize> = (0..b.len()).filter(|&i| band(&b.xyzi[i]) % 2 == 1).collect();
    join(a, &keep_a, b, &take_b)
}

pub fn polar_mix(plan: &PolarMixPlan, a: &Scan, b: &Scan) -> Scan {
    let yaw = |p: &[f32; 4]| -p[1].atan2(p[0]);
    let mut out = match plan.swap {
        Some(s) => {
            let inside = |p: &[f32; 4]| s.start < yaw(p) && yaw(p) < s.end;
            let keep_a: Vec<usize> = (0..a.len()).filter(|&i| !inside(&a.xyzi[i])).collect();
            let take_b: Vec<usize> = (0..b.len()).filter(|&i| inside(&b.xyzi[i])).collect();
            join(a, &keep_a, b, &take_b)
        }
        None => a.clone(),
    };
    if let Some(paste) = &plan.paste {
        let sem = b.semantic.as_ref().unwrap();
        let mut idx = Vec::new();
        for &c in &paste.classes {
            idx.extend((0..b.len()).filter(|&i| sem[i] == c));
        }
        let inst = b.select(&idx).mark_created();
        for &angle in &paste.angles {
            let mut copy = inst.clone();
            for p in &mut copy.xyzi {
                let (x, y) = (p[0] as f64, p[1] as f64);
                p[0] = (x * angle.cos() - y * angle.sin()) as f32;
                p[1] = (x * angle.sin() + y * angle.cos()) as f32;
            }
            out.append(&copy).unwrap();
        }
    }
    out
}

/// The authors' order: class by class in list order, each class in point order.
pub fn instance_copy(plan: &InstanceCopyPlan, a: &Scan, b: &Scan) -> Scan {
    let sem = b.semantic.as_ref().unwrap();
    let idx: Vec<usize> =
        plan.classes.iter().flat_map(|&c| (0..b.len()).filter(move |&i| sem[i] == c)).collect();
    let mut out = a.clone();
    out.append(&b.select(&idx).mark_created()).unwrap();
    out
}

/// The window's (row, column) offsets from its name, centre excluded.
fn offsets(name: &str) -> Vec<(i64, i64)> {
    let (cross, dims) = match name.strip_prefix("cross") {
        Some(d) => (true, d),
        None => (false, name),
    };
    let (m, n) = dims.split_once('x').unwrap();
    let (m, n): (i64, i64) = (m.parse().unwrap(), n.parse().unwrap());
    let mut v = Vec::new();
    for dr in -(m / 2)..=m / 2 {
        for dc in -(n / 2)..=n / 2 {
            if (dr, dc) != (0, 0) && (!cross || dr == 0 || dc == 0) {
                v.push((dr, dc));
            }
        }
    }
    v
}

pub fn range_interp(plan: &RangeInterp, scan: &Scan) -> Scan {
    let grid = plan.grid.grid().unwrap();
    let (h, w) = (grid.height as i64, grid.width as i64);
    let mut image: HashMap<(i64, i64), (usize, f32)> = HashMap::new();
    for (i, p) in scan.xyzi.iter().enumerate() {
        let c = grid.project(p[0], p[1], p[2]);
        let r = scan.range(i);
        let e = image.entry((c.row as i64, c.col as i64)).or_insert((i, r));
        if r < e.1 {
            *e = (i, r);
        }
    }
    let window = offsets(&plan.window.to_string());
    let mut added = Vec::new();
    for row in 0..h {
        for col in 0..w {
            if image.contains_key(&(row, col)) {
                continue;
            }
            let mut owners = Vec::new();
            for &(dr, dc) in &window {
                let (r, mut c) = (row + dr, col + dc);
                if plan.wrap_columns {
                    c = c.rem_euclid(w);
                }
                if (0..h).contains(&r) && (0..w).contains(&c) {
                    if let Some(&(i, _)) = image.get(&(r, c)) {
                        owners.push(i);
                    }
                }
            }
            if owners.len() >= plan.min_valid {
                added.push(owners);
            }
        }
    }
    let mut out = scan.clone();
    let d = scan.extra_dim();
    let mut new = Scan { extra_names: scan.extra_names.clone(), ..Default::default() };
    let mut sem = Vec::new();
    let mut inst = Vec::new();
    for owners in &added {
        let k = owners.len() as f64;
        let mut p = [0f32; 4];
        for (c, v) in p.iter_mut().enumerate() {
            *v = (owners.iter().map(|&i| scan.xyzi[i][c] as f64).sum::<f64>() / k) as f32;
        }
        new.xyzi.push(p);
        for c in 0..d {
            new.extra.push((owners.iter().map(|&i| scan.extra_row(i)[c] as f64).sum::<f64>() / k) as f32);
        }
        if let Some(s) = &scan.semantic {
            let mut votes: BTreeMap<u32, usize> = BTreeMap::new();
            for &i in owners {
                *votes.entry(s[i]).or_default() += 1;
            }
            let best = votes.values().copied().max().unwrap();
            let winner = *votes.iter().find(|(_, &n)| n == best).unwrap().0;
            let label = if best as f64 / k >= plan.threshold { winner } else { plan.ignore_label };
            sem.push(label);
            if let Some(ins) = &scan.instance {
                let ids: HashSet<u32> = owners.iter().filter(|&&i| s[i] == winner).map(|&i| ins[i]).collect();
                inst.push(if label == winner && label != plan.ignore_label && ids.len() == 1 {
                    *ids.iter().next().unwrap()
                } else {
                    0
                });
            }
        } else if let Some(ins) = &scan.instance {
            // No semantic labels: the owners' shared instance id, else 0.
            let ids: HashSet<u32> = owners.iter().map(|&i| ins[i]).collect();
            inst.push(if ids.len() == 1 { *ids.iter().next().unwrap() } else { 0 });
        }
    }
    new.semantic = scan.semantic.as_ref().map(|_| sem);
    new.instance = scan.instance.as_ref().map(|_| inst);
    let new = new.mark_created();
    out.append(&new).unwrap();
    if out.created.is_none() {
        out.created = Some(vec![false; out.len()]);
    }
    out
}

/// Reads a SemanticKITTI scan (`.bin` float32 x, y, z, remission; `.label` u32 with the
/// semantic id in the lower and the instance id in the upper 16 bits). Labels stay raw ids:
/// the operations do not care which label space they move.
pub fn read_kitti(bin: &std::path::Path, label: &std::path::Path) -> Scan {
    let bytes = std::fs::read(bin).unwrap();
    let xyzi: Vec<[f32; 4]> = bytes
        .chunks_exact(16)
        .map(|r| std::array::from_fn(|k| f32::from_le_bytes(r[4 * k..4 * k + 4].try_into().unwrap())))
        .collect();
    let raw: Vec<u32> = std::fs::read(label)
        .unwrap()
        .chunks_exact(4)
        .map(|r| u32::from_le_bytes(r.try_into().unwrap()))
        .collect();
    Scan::from_xyzi(xyzi)
        .with_labels(raw.iter().map(|l| l & 0xFFFF).collect(), Some(raw.iter().map(|l| l >> 16).collect()))
        .unwrap()
}

/// Raw SemanticKITTI ids of the authors' InstanceCopy classes (bicycle, motorcycle, truck,
/// other-vehicle, person, bicyclist, motorcyclist, other-ground, trunk, pole, traffic-sign and
/// the moving variants), so the benches copy the real workload without a label map.
pub const KITTI_RAW_COPY_CLASSES: [u32; 17] =
    [11, 15, 18, 20, 30, 31, 32, 49, 71, 80, 81, 253, 254, 255, 257, 258, 259];
/// Raw ids of car … motorcyclist for PolarMix's rotate-paste.
pub const KITTI_RAW_PASTE_CLASSES: [u32; 15] =
    [10, 11, 15, 18, 20, 30, 31, 32, 252, 253, 254, 255, 256, 257, 258];
