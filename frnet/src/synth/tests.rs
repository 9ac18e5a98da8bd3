//! Property tests of the synthetic benchmark: determinism, realism of counts and occupancy,
//! occlusion, sequence coherence, scribbles, files.

use std::collections::{BTreeMap, BTreeSet, HashMap, HashSet};

use super::geometry::Shape;
use super::ground::{Ground, Strip};
use super::raycast::{cast_scan, Frame};
use super::scene::{Ego, Prim, Scene};
use super::scribble::Stroke;
use super::*;

/// SemanticKITTI training class of a raw id (0..18, 19 = ignore), from the data layer's map.
fn learning(raw: u32) -> u32 {
    crate::data::LabelMap::semantic_kitti().to_train(raw)
}

const IGNORE: u32 = 19;

fn cfg(profile: Profile, scans: usize) -> SynthConfig {
    SynthConfig { profile, scans_per_sequence: scans, seed: 7, ..Default::default() }
}

fn labels(s: &SynthScan) -> (&[u32], &[u32]) {
    (s.scan.semantic.as_deref().unwrap(), s.scan.instance.as_deref().unwrap())
}

fn bytes(s: &SynthScan) -> Vec<u8> {
    let mut v: Vec<u8> = s.scan.xyzi.iter().flatten().flat_map(|f| f.to_le_bytes()).collect();
    let (sem, inst) = labels(s);
    v.extend(sem.iter().chain(inst).flat_map(|l| l.to_le_bytes()));
    v.extend(s.scribble.iter().flatten().flat_map(|l| l.to_le_bytes()));
    v
}

#[test]
fn same_seed_same_bytes_whatever_the_thread_count() {
    let c = SynthConfig { scribble: true, ..cfg(Profile::Poss40, 4) };
    let pool = |n| rayon::ThreadPoolBuilder::new().num_threads(n).build().unwrap();
    let one = pool(1).install(|| generate_scan(&c, 0, 2).unwrap());
    let four = pool(4).install(|| generate_scan(&c, 0, 2).unwrap());
    let again = generate_scan(&c, 0, 2).unwrap();
    assert_eq!(bytes(&one), bytes(&four));
    assert_eq!(bytes(&one), bytes(&again));
    let other = generate_scan(&SynthConfig { seed: 8, ..c.clone() }, 0, 2).unwrap();
    assert_ne!(bytes(&one), bytes(&other), "another seed gives another scene");
}

#[test]
fn more_scans_extend_a_sequence_without_changing_its_start() {
    let short = generate_scan(&cfg(Profile::Nuscenes32, 5), 0, 3).unwrap();
    let long = generate_scan(&cfg(Profile::Nuscenes32, 60), 0, 3).unwrap();
    assert_eq!(bytes(&short), bytes(&long));
}

#[test]
fn kitti64_scan_is_realistic() {
    let c = cfg(Profile::Kitti64, 3);
    let seq = SynthSequence::new(&c, 0).unwrap();
    let mut classes = BTreeSet::new();
    for k in 0..3 {
        let s = seq.scan(k).unwrap();
        let n = s.scan.len();
        assert!((100_000..=130_000).contains(&n), "scan {k}: {n} points");
        s.scan.validate().unwrap();
        for i in 0..n {
            // Laser centres sit up to 0.2 m above the origin.
            assert!(s.scan.range(i) <= Profile::Kitti64.max_range() + 0.25 && s.scan.range(i) > 0.5);
            assert!((0.0..=1.0).contains(&s.scan.xyzi[i][3]));
        }
        let (sem, _) = labels(&s);
        assert!(sem.iter().all(|&l| learning(l) != IGNORE), "every point carries a class");
        classes.extend(sem.iter().map(|&l| learning(l)));
        if k == 0 {
            // Frustum occupancy as on the real frame (26,254 cells, 78.9 % lost at 64×512).
            let g = FrustumGrid::new(&Profile::Kitti64.sensor(), 64, 512).unwrap();
            let st = g.stats(&g.project_scan(&s.scan));
            assert!((20_000..=30_000).contains(&st.cells_occupied), "{st:?}");
            assert!((0.70..=0.85).contains(&st.points_lost_range_image), "{st:?}");
            // Remission looks like KITTI's: road darker than buildings, signs bright.
            let mean = |raw: u32| {
                let v: Vec<f32> = (0..n).filter(|&i| sem[i] == raw).map(|i| s.scan.xyzi[i][3]).collect();
                v.iter().sum::<f32>() / v.len().max(1) as f32
            };
            assert!(mean(40) < mean(50) && mean(81) > 0.7, "{} {} {}", mean(40), mean(50), mean(81));
        }
    }
    assert!(classes.len() >= 14, "only {} classes: {classes:?}", classes.len());
}

#[test]
fn other_profiles_fill_their_fov() {
    for (p, lo, hi) in [(Profile::Nuscenes32, 25_000, 40_000), (Profile::Poss40, 50_000, 80_000)] {
        let s = generate_scan(&cfg(p, 1), 0, 0).unwrap();
        assert!((lo..=hi).contains(&s.scan.len()), "{p}: {} points", s.scan.len());
        let sensor = p.sensor();
        for i in 0..s.scan.len() {
            let pitch = (s.scan.xyzi[i][2] / s.scan.range(i)).asin().to_degrees();
            assert!(pitch <= sensor.fov_up_deg + 0.2 && pitch >= sensor.fov_down_deg - 0.2, "{p}: {pitch}");
            assert!(s.scan.range(i) <= p.max_range());
        }
        let (h, w) = p.default_grid();
        let g = FrustumGrid::new(&sensor, h, w).unwrap();
        let st = g.stats(&g.project_scan(&s.scan));
        assert!(st.empty_fraction < 0.4, "{p}: {st:?}");
    }
}

#[test]
fn points_come_ring_by_ring_in_azimuth_order() {
    let s = generate_scan(&cfg(Profile::Nuscenes32, 1), 0, 0).unwrap();
    let az: Vec<f32> =
        s.scan.xyzi.iter().map(|p| p[1].atan2(p[0]).rem_euclid(std::f32::consts::TAU)).collect();
    let wraps = az.windows(2).filter(|w| w[1] < w[0] - 1e-3).count();
    assert!((20..32).contains(&wraps), "{wraps} ring starts");
    // The first ring is the top beam: its points are the highest in pitch on average.
    let pitch = |i: usize| s.scan.xyzi[i][2] / s.scan.range(i);
    let head: f32 = (0..200).map(pitch).sum::<f32>() / 200.0;
    let tail: f32 = (s.scan.len() - 200..s.scan.len()).map(pitch).sum::<f32>() / 200.0;
    assert!(head > tail);
}

#[test]
fn instances_mark_things_and_persist_across_scans() {
    let c = cfg(Profile::Kitti64, 3);
    let seq = SynthSequence::new(&c, 0).unwrap();
    let scans: Vec<SynthScan> = (0..2).map(|k| seq.scan(k).unwrap()).collect();
    // Per scan: instance → (label, sum of world positions, point count).
    type Objects = HashMap<u32, (u32, [f64; 3], usize)>;
    let mut objects: Vec<Objects> = Vec::new();
    for s in &scans {
        let (sem, inst) = labels(s);
        let mut m = Objects::new();
        for i in 0..s.scan.len() {
            assert_eq!(inst[i] != 0, is_thing(sem[i]), "point {i}: raw {} instance {}", sem[i], inst[i]);
            if inst[i] == 0 {
                continue;
            }
            let e = m.entry(inst[i]).or_insert((sem[i], [0.0; 3], 0));
            assert_eq!(e.0, sem[i], "instance {} has two labels", inst[i]);
            for (a, (p, o)) in s.scan.xyzi[i][..3].iter().zip(s.origin).enumerate() {
                e.1[a] += *p as f64 + o;
            }
            e.2 += 1;
        }
        objects.push(m);
    }
    let (mut statics, mut movers) = (0, 0);
    for (id, (label, sum0, n0)) in &objects[0] {
        let Some((label1, sum1, n1)) = objects[1].get(id) else { continue };
        assert_eq!(label, label1, "instance {id} changed class");
        if *n0 < 150 || *n1 < 150 {
            continue;
        }
        let dx = sum1[0] / *n1 as f64 - sum0[0] / *n0 as f64;
        let dy = sum1[1] / *n1 as f64 - sum0[1] / *n0 as f64;
        if *label == 10 {
            // A parked car stays put in the world (up to a change of visible sides).
            assert!(dx.abs() < 0.4 && dy.abs() < 0.3, "parked car {id} moved {dx:.2} {dy:.2}");
            statics += 1;
        } else if *label == 252 {
            assert!(dx.abs() > 0.3, "moving car {id} moved only {dx:.2}");
            movers += 1;
        }
    }
    assert!(statics >= 2, "{statics} parked cars seen twice");
    assert!(movers >= 1, "{movers} moving cars seen twice");
}

#[test]
fn consecutive_scans_overlap_after_one_metre() {
    let seq = SynthSequence::new(&cfg(Profile::Kitti64, 3), 0).unwrap();
    let (a, b) = (seq.scan(0).unwrap(), seq.scan(1).unwrap());
    let step = b.origin[0] - a.origin[0];
    assert!((0.85..=1.15).contains(&step), "ego moved {step} m");
    assert_eq!(a.origin[1], b.origin[1]);
    // Static structure (buildings, poles, trunks) of scan 1, shifted by s along x, lands in
    // the voxels of scan 0 best for s ≈ the ego's motion.
    let statics = |s: &SynthScan| -> Vec<[f32; 3]> {
        let (sem, _) = labels(s);
        (0..s.scan.len())
            .filter(|&i| matches!(sem[i], 50 | 71 | 80))
            .map(|i| {
                let p = s.scan.xyzi[i];
                [p[0], p[1], p[2]]
            })
            .collect()
    };
    let cell =
        |p: [f32; 3]| [(p[0] / 0.2).floor() as i32, (p[1] / 0.2).floor() as i32, (p[2] / 0.2).floor() as i32];
    let grid: HashSet<[i32; 3]> = statics(&a).into_iter().map(cell).collect();
    let pts = statics(&b);
    let score = |s: f32| pts.iter().filter(|p| grid.contains(&cell([p[0] + s, p[1], p[2]]))).count();
    let best = (0..=20).map(|i| i as f32 * 0.1).max_by_key(|&s| score(s)).unwrap();
    assert!((best as f64 - step).abs() <= 0.15, "best shift {best} for a step of {step}");
    assert!(score(best) * 10 > score(0.0) * 14, "{} vs {}", score(best), score(0.0));
}

#[test]
fn scribbles_keep_about_eight_percent_of_true_labels() {
    let c = SynthConfig { scribble: true, ..cfg(Profile::Kitti64, 2) };
    let s = generate_scan(&c, 0, 1).unwrap();
    let (sem, _) = labels(&s);
    let scr = s.scribble.as_ref().unwrap();
    assert_eq!(scr.len(), sem.len());
    let kept = scr.iter().filter(|&&l| l != 0).count();
    let frac = kept as f64 / sem.len() as f64;
    assert!((0.05..=0.12).contains(&frac), "{frac}");
    assert!(scr.iter().zip(sem).all(|(&k, &f)| k == 0 || k == f), "a kept label differs");
    let classes: BTreeSet<u32> = scr.iter().filter(|&&l| l != 0).map(|&l| learning(l)).collect();
    assert!(classes.len() >= 12, "scribbles cover {classes:?}");
    assert!(generate_scan(&cfg(Profile::Kitti64, 2), 0, 1).unwrap().scribble.is_none());
}

/// A flat road, a wall 20 m ahead and a box 10 m ahead in front of it.
fn wall_and_box() -> Scene {
    let road =
        Strip { y0: -1e6, y1: 1e6, z: 0.0, label: 40, face_label: 40, refl: 0.4, stroke: Stroke::None };
    let prim = |shape, label, instance| Prim {
        shape,
        label,
        instance,
        refl: 0.5,
        material: super::scene::Material::Matte,
        porosity: 0.0,
        stroke: Stroke::None,
        vel: [0.0; 2],
        id: 0,
    };
    Scene {
        ground: Ground { strips: vec![road], markings: vec![] },
        statics: vec![
            prim(Shape::Box { c: [20.0, 0.0, 4.0], h: [0.5, 30.0, 4.0], yaw: 0.0 }, 50, 0),
            prim(Shape::Box { c: [10.0, 0.0, 1.0], h: [1.0, 1.5, 1.0], yaw: 0.3 }, 10, 1),
        ],
        static_reach: 0.0,
        movers: vec![],
        ego: Ego { x0: 0.0, y: 0.0, step: 1.0 },
        texture_key: 0,
    }
    .finish()
}

#[test]
fn nearest_hit_wins_no_wall_behind_the_box() {
    let scene = wall_and_box();
    let mut model = SensorModel::new(Profile::Kitti64);
    model.beams.iter_mut().for_each(|b| b.z_offset = 0.0); // every ray starts at the origin
    let raw = cast_scan(&scene, &model, scene.sensor_origin(0, model.height), 0, 1);
    let car = scene.statics.iter().find(|p| p.label == 10).unwrap().shape;
    let (mut walls, mut cars) = (0, 0);
    for (i, p) in raw.xyzi.iter().enumerate() {
        match raw.semantic[i] {
            50 => {
                walls += 1;
                // The segment from the sensor to the wall point must not cross the box.
                let o = [0.0, 0.0, model.height as f64];
                let len = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
                let d = [p[0] / len, p[1] / len, p[2] / len];
                assert!(
                    car.to_local(o, [0.0; 2]).intersect(d, len - 0.1).is_none(),
                    "wall point {i} behind the box"
                );
            }
            10 => cars += 1,
            _ => {}
        }
    }
    assert!(walls > 1000 && cars > 300, "{walls} wall and {cars} box points");
}

#[test]
fn culling_grid_matches_brute_force() {
    let c = cfg(Profile::Kitti64, 5);
    let seq = SynthSequence::new(&c, 0).unwrap();
    let origin = seq.scene.sensor_origin(3, seq.model.height);
    let frame = Frame::new(&seq.scene, origin, 3, seq.model.azimuth_steps, seq.model.max_range);
    let mut hits = 0;
    for (b, beam) in seq.model.beams.iter().enumerate().step_by(3) {
        for col in (0..seq.model.azimuth_steps).step_by(7) {
            let az = (col as f32 * std::f32::consts::TAU / seq.model.azimuth_steps as f32
                + beam.azimuth_offset)
                .rem_euclid(std::f32::consts::TAU);
            let d = [beam.cos_el * az.cos(), beam.cos_el * az.sin(), beam.sin_el];
            let key = (b * 10_000 + col) as u64;
            let fast = frame.trace(d, az, beam.slope, key);
            let slow = frame.trace_brute(d, key);
            assert_eq!(
                fast.map(|h| (h.t, h.surface)),
                slow.map(|h| (h.t, h.surface)),
                "beam {b} column {col}"
            );
            hits += fast.is_some() as usize;
        }
    }
    assert!(hits > 5000, "{hits}");
}

#[test]
fn writes_a_semantickitti_layout_and_reads_its_info_back() {
    let dir = tempfile::tempdir().unwrap();
    let c = SynthConfig { scribble: true, sequences: 2, first_sequence: 3, ..cfg(Profile::Nuscenes32, 2) };
    let mut calls = Vec::new();
    let info = write_dataset(&c, dir.path(), &mut |done, total| calls.push((done, total))).unwrap();
    assert_eq!(calls, vec![(1, 4), (2, 4), (3, 4), (4, 4)]);
    assert_eq!(info.sequences, vec!["03", "04"]);
    assert!(info.complete && info.label_map == "semantickitti" && info.scans_written == 4);
    assert_eq!((info.grid_height, info.grid_width, info.beams, info.azimuth_steps), (32, 480, 32, 1084));
    assert_eq!(read_synth_info(dir.path()).unwrap(), info);
    assert_eq!(info.config(), c);
    let seq = dir.path().join("sequences/04");
    let scan =
        kitti::read_scan(&seq.join("velodyne/000001.bin"), Some(&seq.join("labels/000001.label"))).unwrap();
    let mem = generate_scan(&c, 4, 1).unwrap();
    assert_eq!(scan, mem.scan, "files hold exactly the in-memory scan");
    let (scr, _) = kitti::read_labels(&seq.join("scribbles/000001.label"), scan.len()).unwrap();
    assert_eq!(Some(scr), mem.scribble);
    let present: BTreeSet<u32> = info.classes_present.iter().copied().collect();
    assert!(present.contains(&40) && present.contains(&50) && !present.contains(&0));
}

#[test]
fn bad_configs_are_one_line_errors_naming_the_field() {
    let bad = [
        (SynthConfig { sequences: 0, ..Default::default() }, "sequences"),
        (SynthConfig { scans_per_sequence: 0, ..Default::default() }, "scans_per_sequence"),
        (SynthConfig { first_sequence: 99, sequences: 2, ..Default::default() }, "sequences"),
    ];
    let dir = tempfile::tempdir().unwrap();
    for (c, field) in bad {
        let e = write_dataset(&c, dir.path(), &mut |_, _| {}).unwrap_err().to_string();
        assert!(e.contains(field) && !e.contains('\n'), "{e}");
    }
    assert!(generate_scan(&cfg(Profile::Kitti64, 2), 0, 2).unwrap_err().to_string().contains("scan"));
    assert!(generate_scan(&cfg(Profile::Kitti64, 2), 1, 0).unwrap_err().to_string().contains("sequence"));
    let e = "velodyne128".parse::<Profile>().unwrap_err().to_string();
    assert!(e.contains("profile") && e.contains("velodyne128"), "{e}");
    assert_eq!(Profile::from_name("poss40"), Some(Profile::Poss40));
    let e = toml::from_str::<SynthConfig>("profile = \"lidar\"").unwrap_err();
    assert!(e.message().contains("lidar") || e.message().contains("variant"), "{e}");
    std::fs::write(dir.path().join(INFO_FILE), "profile = 3").unwrap();
    let e = read_synth_info(dir.path()).unwrap_err().to_string();
    assert!(e.contains(INFO_FILE) && !e.contains('\n'), "{e}");
    // Seeds beyond i64 survive the TOML round trip.
    let info = SynthInfo::new(&SynthConfig { seed: u64::MAX, ..Default::default() });
    info.write(dir.path()).unwrap();
    assert_eq!(read_synth_info(dir.path()).unwrap().seed, u64::MAX);
}

/// Diagnostics for the numbers quoted in reports:
/// `RAYON_NUM_THREADS=1 cargo test --release -p frnet --lib synth::tests::report -- --ignored --nocapture`
#[test]
#[ignore]
fn report() {
    for p in Profile::ALL {
        let seq =
            SynthSequence::new(&SynthConfig { profile: p, scans_per_sequence: 200, ..Default::default() }, 0)
                .unwrap();
        let n = 20;
        let t = std::time::Instant::now();
        let scans: Vec<SynthScan> = (0..n).map(|k| seq.scan(k * 10).unwrap()).collect();
        let per = t.elapsed() / n as u32;
        let pts: Vec<usize> = scans.iter().map(|s| s.scan.len()).collect();
        let (lo, hi) = (pts.iter().min().unwrap(), pts.iter().max().unwrap());
        let mean = pts.iter().sum::<usize>() / n;
        println!(
            "{p}: {} threads, {per:?} per scan, points mean {mean} min {lo} max {hi}",
            rayon::current_num_threads()
        );
        let s = &scans[0];
        let mut hist = BTreeMap::new();
        for &l in labels(s).0 {
            *hist.entry(l).or_insert(0usize) += 1;
        }
        let (h, w) = p.default_grid();
        let g = FrustumGrid::new(&p.sensor(), h, w).unwrap();
        println!("  scan 0 classes {hist:?}\n  {h}x{w}: {:?}", g.stats(&g.project_scan(&s.scan)));
    }
    // Class shares and scribble coverage over 12 streets (scan 20 of each).
    let (mut hist, mut kept, mut n) = (BTreeMap::new(), BTreeMap::new(), 0);
    for seed in 0..12 {
        let c = SynthConfig { scans_per_sequence: 40, scribble: true, seed, ..Default::default() };
        let s = generate_scan(&c, 0, 20).unwrap();
        for (&l, &k) in labels(&s).0.iter().zip(s.scribble.as_ref().unwrap()) {
            *hist.entry(l).or_insert(0usize) += 1;
            *kept.entry(l).or_insert(0usize) += (k != 0) as usize;
        }
        n += s.scan.len();
    }
    let pct = |a: usize, b: usize| (1000.0 * a as f64 / b as f64).round() / 10.0;
    let share: Vec<_> = hist.iter().map(|(&k, &v)| (k, pct(v, n))).collect();
    let cover: Vec<_> = hist.iter().map(|(&k, &v)| (k, pct(kept[&k], v))).collect();
    println!("class % {share:?}\nscribble {}% of points; per class % {cover:?}", pct(kept.values().sum(), n));
}

/// 40 seeds × 3 profiles × 3 scans against the ranges the tests assert for one seed:
/// `cargo test --release -p frnet --lib synth::tests::sweep_seeds -- --ignored --nocapture`
#[test]
#[ignore]
fn sweep_seeds() {
    let mut bad = Vec::new();
    for seed in 0..40u64 {
        for p in Profile::ALL {
            let c =
                SynthConfig { profile: p, scans_per_sequence: 3, seed, scribble: true, ..Default::default() };
            let seq = SynthSequence::new(&c, 0).unwrap();
            let mut classes = BTreeSet::new();
            for k in 0..3 {
                let s = seq.scan(k).unwrap();
                classes.extend(labels(&s).0.iter().map(|&l| learning(l)));
                let n = s.scan.len();
                let kept = s.scribble.as_ref().unwrap().iter().filter(|&&l| l != 0).count() as f64 / n as f64;
                let (h, w) = p.default_grid();
                let g = FrustumGrid::new(&p.sensor(), h, w).unwrap();
                let st = g.stats(&g.project_scan(&s.scan));
                let ok_n = match p {
                    Profile::Kitti64 => (100_000..=130_000).contains(&n),
                    Profile::Nuscenes32 => (25_000..=40_000).contains(&n),
                    Profile::Poss40 => (50_000..=80_000).contains(&n),
                };
                let ok_f = p != Profile::Kitti64
                    || ((20_000..=30_000).contains(&st.cells_occupied)
                        && (0.70..=0.85).contains(&st.points_lost_range_image));
                if !ok_n || !ok_f || !(0.05..=0.12).contains(&kept) {
                    bad.push(format!(
                        "seed {seed} {p} scan {k}: n {n} occ {} lost {:.3} scribble {kept:.3}",
                        st.cells_occupied, st.points_lost_range_image
                    ));
                }
            }
            if classes.len() < 15 {
                bad.push(format!("seed {seed} {p}: {} classes {classes:?}", classes.len()));
            }
        }
    }
    for b in &bad {
        println!("{b}");
    }
    println!("{} problems", bad.len());
}
