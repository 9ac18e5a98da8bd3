//! The synthetic benchmark end to end: `synth` writes a sequence, `inspect` reads it through
//! the same loader as real data, and its figures fall in the range of the real HDL-64E frame.

use e2e::{run, run_json, shared_data, text};

#[test]
fn synthetic_kitti64_scan_is_in_the_range_of_a_real_scan() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let r = run(&["synth", "--out", out, "--sequences", "1", "--scans-per-sequence", "2", "--seed", "3"]);
    assert!(r.status.success(), "{}", text(&r).1);
    assert!(dir.path().join("synth.toml").is_file());
    let bin = dir.path().join("sequences/00/velodyne/000001.bin");
    let v = run_json(&["inspect", bin.to_str().unwrap()]);
    // A real HDL-64E scan: 124,668 points, 26,254 of 32,768 cells occupied, 78.9 % lost.
    let points = v["points"].as_u64().unwrap();
    assert!((100_000..=130_000).contains(&points), "points {points}");
    let occupied = v["cells_occupied"].as_u64().unwrap();
    assert!((20_000..=30_000).contains(&occupied), "cells occupied {occupied}");
    let lost = v["points_lost_range_image"].as_f64().unwrap();
    assert!((0.70..=0.85).contains(&lost), "lost {lost}");
    let hist = v["class_histogram"].as_object().unwrap();
    assert!(hist.len() >= 10, "only {} raw classes in one scan: {hist:?}", hist.len());
    if let Some(data) = shared_data() {
        // Every raw id the simulator writes is one the real label config knows.
        let yaml = std::fs::read_to_string(data.join("semantickitti-sample/semantic-kitti.yaml")).unwrap();
        for raw in hist.keys() {
            assert!(
                yaml.contains(&format!("\n  {raw}:")) || yaml.contains(&format!("\n  {raw} :")),
                "raw id {raw}"
            );
        }
    }
}

#[test]
fn same_seed_same_bytes() {
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    for d in [&a, &b] {
        let r = run(&[
            "synth",
            "--out",
            d.path().to_str().unwrap(),
            "--profile",
            "nuscenes32",
            "--scans-per-sequence",
            "2",
            "--seed",
            "11",
            "--scribble",
        ]);
        assert!(r.status.success(), "{}", text(&r).1);
    }
    for f in ["velodyne/000001.bin", "labels/000001.label", "scribbles/000001.label"] {
        let read = |d: &tempfile::TempDir| std::fs::read(d.path().join("sequences/00").join(f)).unwrap();
        assert_eq!(read(&a), read(&b), "{f} differs between two runs with the same seed");
    }
}

#[test]
fn a_finished_dataset_is_reused_and_another_config_needs_force() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("synth");
    let args = |seed: &'static str| {
        [
            "synth",
            "--out",
            out.to_str().unwrap(),
            "--profile",
            "nuscenes32",
            "--scans-per-sequence",
            "1",
            "--seed",
            seed,
        ]
        .map(String::from)
    };
    let go = |a: &[String]| run(&a.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(go(&args("1")).status.success());
    let bin = out.join("sequences/00/velodyne/000000.bin");
    let before = std::fs::metadata(&bin).unwrap().modified().unwrap();
    let again = go(&args("1"));
    assert!(again.status.success());
    assert!(text(&again).1.contains("nothing to do"), "{}", text(&again).1);
    assert_eq!(std::fs::metadata(&bin).unwrap().modified().unwrap(), before, "reused, not rewritten");
    let other = go(&args("2"));
    assert_eq!(other.status.code(), Some(2));
    assert!(text(&other).1.contains("--force"), "{}", text(&other).1);
    let mut forced = args("2").to_vec();
    forced.push("--force".into());
    assert!(go(&forced).status.success());
    assert_ne!(std::fs::read(&bin).unwrap(), Vec::<u8>::new());
    let toml = std::fs::read_to_string(out.join("synth.toml")).unwrap();
    assert!(toml.contains("seed = 2") && toml.contains("complete = true"), "{toml}");
}
