//! `experiments inspect` on the real SemanticKITTI frame 000000 of `../shared/data`, checked
//! against figures computed independently with numpy by `tests/golden/inspect_reference.py`
//! (eq. (1) in float32, `np.bincount` over cells, `np.unique` over raw labels). The shared data's
//! README states the same occupancy (26,254 cells, 19.9 % empty, 78.9 % lost at 64x512).

use e2e::{run_json, shared_data};

/// Output of `python3 tests/golden/inspect_reference.py .../sequences/00 000000`.
const CLASS_HISTOGRAM: [(u32, u64); 17] = [
    (0, 2184),
    (1, 4),
    (10, 4234),
    (40, 34228),
    (44, 3268),
    (48, 26360),
    (50, 18268),
    (51, 370),
    (52, 1471),
    (60, 1053),
    (70, 27123),
    (71, 1192),
    (72, 2964),
    (80, 532),
    (81, 102),
    (99, 1227),
    (255, 88),
];

#[test]
fn frame_000000_matches_the_numpy_reference() {
    let Some(data) = shared_data() else { return };
    let bin = data.join("semantickitti-sample/sequences/00/velodyne/000000.bin");
    let label = data.join("semantickitti-sample/sequences/00/labels/000000.label");
    let v = run_json(&["inspect", bin.to_str().unwrap(), "--labels", label.to_str().unwrap()]);
    assert_eq!(v["points"], 124_668);
    assert_eq!(v["grid"], serde_json::json!([64, 512]));
    assert_eq!(v["cells_occupied"], 26_254);
    assert_eq!(v["max_points_per_cell"], 19);
    let close = |key: &str, want: f64| {
        let got = v[key].as_f64().unwrap();
        assert!((got - want).abs() < 1e-9, "{key}: {got} vs {want}");
    };
    close("empty_fraction", 0.19879150390625);
    close("mean_points_per_cell", 4.7485335567913465);
    close("points_lost_range_image", 0.7894086694259954);
    let hist = v["class_histogram"].as_object().unwrap();
    assert_eq!(hist.len(), CLASS_HISTOGRAM.len());
    for (raw, n) in CLASS_HISTOGRAM {
        assert_eq!(hist[&raw.to_string()], n, "raw id {raw}");
    }
    assert_eq!(v["instances"], 14);
    // float32 values as numpy printed them (x min -78.08739471435547, remission max 0.99).
    assert!((v["bounds_min"][0].as_f64().unwrap() + 78.087_394_714).abs() < 1e-6);
    assert!((v["bounds_max"][3].as_f64().unwrap() - 0.99).abs() < 1e-6);
}

#[test]
fn frame_000000_at_64x2048_and_labels_found_beside_the_scan() {
    let Some(data) = shared_data() else { return };
    let bin = data.join("semantickitti-sample/sequences/00/velodyne/000000.bin");
    // No --labels: the CLI finds ../labels/000000.label itself.
    let v = run_json(&["inspect", bin.to_str().unwrap(), "--grid", "64x2048"]);
    assert_eq!(v["cells_occupied"], 99_545);
    assert_eq!(v["max_points_per_cell"], 6);
    assert!((v["points_lost_range_image"].as_f64().unwrap() - 0.20151923508839478).abs() < 1e-9);
    assert_eq!(v["class_histogram"]["40"], 34228);
}

#[test]
fn fov_flags_match_the_numpy_reference() {
    let Some(data) = shared_data() else { return };
    let bin = data.join("semantickitti-sample/sequences/00/velodyne/000000.bin");
    // `python3 tests/golden/inspect_reference.py .../sequences/00 000000 64 512 2 -24.8`
    let v = run_json(&["inspect", bin.to_str().unwrap(), "--fov-up", "2", "--fov-down", "-24.8"]);
    assert_eq!(v["fov_down_deg"].as_f64().unwrap() as f32, -24.8);
    assert_eq!(v["cells_occupied"], 26_050);
    assert_eq!(v["max_points_per_cell"], 36);
    assert!((v["points_lost_range_image"].as_f64().unwrap() - 0.7910450155613309).abs() < 1e-9);
}
