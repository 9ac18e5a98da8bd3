//! `experiments augment --pipeline`: the authors' presets and TOML pipelines end to end on
//! real SemanticKITTI frames, replay of a logged pipeline plan, and one-line errors for bad
//! pipeline files (on a tiny scan written by the test).

use std::fs;

use e2e::{count, frame, png_size, run_fails, run_json, s, shared_data};
use frnet::data::kitti;
use mixing::Scan;
use serde_json::Value;

#[test]
fn authors_train_pipeline_runs_and_its_plan_replays_byte_for_byte() {
    let Some(data) = shared_data() else { return };
    let ((a, la), (b, lb), (c, lc)) = (frame(&data, 0), frame(&data, 1), frame(&data, 2));
    let dir = tempfile::tempdir().unwrap();
    let run_with = |name: &str, extra: &[&str]| {
        let (ob, ol) = (dir.path().join(format!("{name}.bin")), dir.path().join(format!("{name}.label")));
        let mut args = vec!["augment", "--pipeline", "authors-train", "--input", s(&a), "--labels", s(&la)];
        args.extend(["--other", s(&b), "--other-labels", s(&lb), "--other", s(&c), "--other-labels", s(&lc)]);
        args.extend(["--out", s(&ob), "--out-labels", s(&ol)]);
        args.extend(extra);
        let v = run_json(&args);
        (v, fs::read(&ob).unwrap(), fs::read(&ol).unwrap())
    };
    let png = dir.path().join("sampled.png");
    let (v, bin, label) = run_with("sampled", &["--seed", "3", "--png", s(&png)]);
    assert_eq!((&v["op"], &v["pipeline"]), (&Value::from("pipeline"), &Value::from("authors-train")));
    assert_eq!(count(&v, "points_in"), 124_668);
    let sizes = [&b, &c].map(|p| fs::metadata(p).unwrap().len() / 16);
    assert_eq!(v["points_other"], serde_json::json!(sizes));
    assert!(count(&v, "points_added") > 0, "{v}");
    let n_out = count(&v, "points_out");
    assert_eq!((bin.len(), label.len()), (n_out * 16, n_out * 4));
    // Every step has p = 1, so all seven ran; each mixer drew one of the two others.
    let steps = v["plan"]["steps"].as_array().unwrap();
    let ops: Vec<&str> = steps.iter().map(|s| s["op"].as_str().unwrap()).collect();
    let want = ["flip", "rotate", "scale", "translate", "frustum_mix", "instance_copy", "range_interp"];
    assert_eq!(ops, want);
    assert!(steps[4..6].iter().all(|s| s["index"].as_u64().unwrap() < 2), "{v}");
    // The PNG is drawn on the 64x512 frustum grid: five panels, rows doubled.
    assert_eq!(png_size(&fs::read(&png).unwrap()), (512, 5 * 64 * 2 + 4 * 2));

    let plan_file = dir.path().join("plan.json");
    fs::write(&plan_file, v["plan"].to_string()).unwrap();
    let (v2, bin2, label2) = run_with("replayed", &["--plan", s(&plan_file)]);
    assert_eq!(v2["plan"], v["plan"]);
    assert!(bin == bin2 && label == label2, "the replay differs");
    // Seed 0 (the default) gives another scan, so the replay did not just resample.
    let (_, bin0, _) = run_with("seed0", &[]);
    assert_ne!(bin0, bin);
}

#[test]
fn bad_pipelines_are_one_error_line_and_write_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let ring = (0..50).map(|i| {
        let t = i as f32 * 0.125;
        [10.0 * t.cos(), 10.0 * t.sin(), -1.0 + 0.01 * i as f32, 0.5]
    });
    let a = d.join("a.bin");
    kitti::write_points(&a, &Scan::from_xyzi(ring.collect())).unwrap();
    let toml = |name: &str, text: &str| {
        let p = d.join(name);
        fs::write(&p, text).unwrap();
        p
    };
    let mix = "[[steps]]\nop = \"flip\"\n\n[[steps]]\nop = \"frustum_mix\"\nvertical_p = 0.5\n";
    let unknown = toml("unknown.toml", &format!("{mix}areaz = 3\n"));
    let mix = toml("mix.toml", mix);
    let invalid = toml("invalid.toml", "[[steps]]\nop = \"frustum_mix\"\nvertical_areas = []\n");
    let ob = d.join("out/o.bin");
    let (a, unknown, mix, invalid, ob) = (s(&a), s(&unknown), s(&mix), s(&invalid), s(&ob));
    let cases: Vec<(Vec<&str>, Vec<&str>)> = vec![
        (vec!["--pipeline", unknown, "--other", a], vec!["unknown.toml: line 7, column 1:", "`areaz`"]),
        (vec!["--pipeline", mix], vec!["mix.toml", "steps[1] (frustum_mix)", "--other"]),
        (vec!["--pipeline", "authors-train"], vec!["--pipeline authors-train", "frustum_mix", "--other"]),
        (
            vec!["--pipeline", invalid, "--other", a],
            vec!["invalid.toml: steps[0] (frustum_mix)", "vertical_areas"],
        ),
        (vec!["--pipeline", "authors_train"], vec!["authors_train", "authors-train, authors-test"]),
        (vec!["--pipeline", mix, "--op", "flip"], vec!["--pipeline", "--op"]),
        (vec!["--pipeline", mix, "--other", a, "--areas", "3"], vec!["--areas", "--pipeline"]),
        (vec!["--op", "frustum_mix", "--other", a, "--other", a], vec!["one --other", "--pipeline"]),
    ];
    for (args, needles) in &cases {
        let mut all = vec!["augment", "--input", a, "--out", ob];
        all.extend(args);
        let line = run_fails(&all);
        for n in needles {
            assert!(line.contains(n), "experiments {all:?}: {line:?} should name {n:?}");
        }
        assert!(!d.join("out").exists(), "experiments {all:?} wrote output");
    }
    fs::create_dir(d.join("out")).unwrap();
    let v = run_json(&["augment", "--pipeline", mix, "--input", a, "--other", a, "--out", ob]);
    assert_eq!((count(&v, "points_in"), &v["points_other"]), (50, &serde_json::json!([50])));
}
