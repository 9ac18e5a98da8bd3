//! `experiments augment` end to end: real SemanticKITTI frames 000000/000001 and the nuScenes
//! sample of `../shared/data` go through the binary, and what it writes is read back with the
//! dataset readers and checked against figures computed here independently (the label round
//! trip from the dataset's own `semantic-kitti.yaml`, FrustumMix's bands from
//! `FrustumGrid::project`). Bad inputs are checked on a tiny scan written by the test.

use std::collections::HashMap;
use std::fs;
use std::path::Path;

use e2e::{count, frame, png_size, run, run_fails, run_json, s, shared_data};
use frnet::data::{kitti, load_scan, DatasetKind, LabelMap};
use mixing::{FrustumGrid, Scan, SensorProfile};
use serde_json::Value;

fn u32s(path: &Path) -> Vec<u32> {
    fs::read(path).unwrap().chunks_exact(4).map(|b| u32::from_le_bytes(b.try_into().unwrap())).collect()
}

/// One `key: value` map section of the SK-API yaml (`learning_map`, `learning_map_inv`).
fn yaml_map(yaml: &str, section: &str) -> HashMap<u32, u32> {
    let mut lines = yaml.lines().skip_while(|l| !l.starts_with(&format!("{section}:"))).skip(1);
    let mut map = HashMap::new();
    for line in lines.by_ref().take_while(|l| l.starts_with(' ')) {
        let entry = line.split('#').next().unwrap();
        if let Some((k, v)) = entry.split_once(':') {
            map.insert(k.trim().parse().unwrap(), v.trim().parse().unwrap());
        }
    }
    assert!(map.len() > 10, "section {section} not found");
    map
}

#[test]
fn range_interp_appends_points_and_keeps_the_originals() {
    let Some(data) = shared_data() else { return };
    let (bin, label) = frame(&data, 0);
    let dir = tempfile::tempdir().unwrap();
    let (ob, ol) = (dir.path().join("out.bin"), dir.path().join("out.label"));
    let v = run_json(&[
        "augment",
        "--op",
        "range_interp",
        "--window",
        "1x3",
        "--input",
        s(&bin),
        "--labels",
        s(&label),
        "--out",
        s(&ob),
        "--out-labels",
        s(&ol),
    ]);
    let (n_in, n_out, added) = (count(&v, "points_in"), count(&v, "points_out"), count(&v, "points_added"));
    assert_eq!(n_in, 124_668);
    assert!(added > 0, "{v}");
    assert_eq!(n_out, n_in + added);
    assert_eq!(v["op"], "range_interp");
    assert_eq!(v["points_other"], Value::Null);
    assert_eq!((&v["plan"]["window"], &v["plan"]["ignore_label"]), (&Value::from("1x3"), &Value::from(19)));
    assert_eq!(
        (&v["plan"]["grid"]["height"], &v["plan"]["grid"]["width"]),
        (&Value::from(64), &Value::from(2048))
    );

    // Both files load as a real scan, one label per point.
    let out = load_scan(DatasetKind::SemanticKitti, &ob, Some(&ol)).unwrap();
    assert_eq!(out.len(), n_out);
    // The originals come first, byte for byte.
    let (input_bytes, out_bytes) = (fs::read(&bin).unwrap(), fs::read(&ob).unwrap());
    assert_eq!(input_bytes.len(), n_in * 16);
    assert_eq!(&out_bytes[..n_in * 16], &input_bytes[..]);
    // Their labels are the input's raw ids after raw → train → raw, per the dataset's own yaml
    // (learning_map then learning_map_inv; 0 = unlabeled), instance ids untouched.
    let yaml = fs::read_to_string(data.join("semantickitti-sample/semantic-kitti.yaml")).unwrap();
    let (forward, inverse) = (yaml_map(&yaml, "learning_map"), yaml_map(&yaml, "learning_map_inv"));
    let (raw_in, raw_out) = (u32s(&label), u32s(&ol));
    assert_eq!(raw_out.len(), n_out);
    let mut changed = 0;
    for i in 0..n_in {
        let sem = raw_in[i] & 0xFFFF;
        let want = (raw_in[i] & 0xFFFF_0000) | inverse[&forward[&sem]];
        assert_eq!(raw_out[i], want, "point {i}: raw {sem}");
        changed += usize::from(want != raw_in[i]);
    }
    // Outliers (1), other-structure (52), other-object (99), moving-car (252 → 10) … change.
    assert!(changed > 1000, "{changed}");
    // Created points carry ids the dataset defines.
    let map = LabelMap::semantic_kitti();
    assert!(out.semantic.unwrap()[n_in..].iter().all(|&r| map.raw_name(r).is_some()));
}

#[test]
fn frustum_mix_with_fixed_flags_is_deterministic_and_takes_alternate_bands() {
    let Some(data) = shared_data() else { return };
    let ((a, la), (b, lb)) = (frame(&data, 0), frame(&data, 1));
    let dir = tempfile::tempdir().unwrap();
    let mix = |name: &str, seed: &str| {
        let (ob, ol) = (dir.path().join(format!("{name}.bin")), dir.path().join(format!("{name}.label")));
        let v = run_json(&[
            "augment",
            "--op",
            "frustum_mix",
            "--direction",
            "vertical",
            "--areas",
            "4",
            "--seed",
            seed,
            "--input",
            s(&a),
            "--labels",
            s(&la),
            "--other",
            s(&b),
            "--other-labels",
            s(&lb),
            "--out",
            s(&ob),
            "--out-labels",
            s(&ol),
        ]);
        (v, fs::read(&ob).unwrap(), fs::read(&ol).unwrap())
    };
    // With every flag given the seed no longer matters.
    let (v, bin1, label1) = mix("one", "0");
    let (v2, bin2, label2) = mix("two", "12345");
    assert!(bin1 == bin2 && label1 == label2, "two runs differ");
    assert_eq!(v["plan"], v2["plan"]);
    assert_eq!(v["plan"]["direction"], "vertical");
    assert_eq!((&v["plan"]["areas"], &v["plan"]["offset"]), (&Value::from(4), &Value::from(0)));

    // linspace(0, 64, 5) = [0, 16, 32, 48, 64]: band = row / 16; even bands from A, odd from B.
    let grid = FrustumGrid::new(&SensorProfile::kitti64(), 64, 512).unwrap();
    let scan_a = load_scan(DatasetKind::SemanticKitti, &a, Some(&la)).unwrap();
    let scan_b = load_scan(DatasetKind::SemanticKitti, &b, Some(&lb)).unwrap();
    let keep = |scan: &Scan, odd: bool| -> Vec<usize> {
        let band = |p: &[f32; 4]| grid.project(p[0], p[1], p[2]).row / 16;
        (0..scan.len()).filter(|&i| (band(&scan.xyzi[i]) % 2 == 1) == odd).collect()
    };
    let (from_a, from_b) = (keep(&scan_a, false), keep(&scan_b, true));
    assert_eq!(count(&v, "points_out"), from_a.len() + from_b.len());
    assert_eq!((count(&v, "points_in"), count(&v, "points_other")), (scan_a.len(), scan_b.len()));
    assert_eq!(count(&v, "points_added"), 0);
    assert!(from_a.len() > 10_000 && from_b.len() > 10_000);
    // A's points in order, then B's, with their (KITTI-format) labels.
    let rows = |path: &Path, idx: &[usize], size: usize| -> Vec<u8> {
        let bytes = fs::read(path).unwrap();
        idx.iter().flat_map(|&i| bytes[i * size..(i + 1) * size].to_vec()).collect()
    };
    assert_eq!(bin1, [rows(&a, &from_a, 16), rows(&b, &from_b, 16)].concat());
    let out = load_scan(
        DatasetKind::SemanticKitti,
        &dir.path().join("one.bin"),
        Some(&dir.path().join("one.label")),
    )
    .unwrap();
    let map = LabelMap::semantic_kitti();
    let round = |r: u32| map.to_raw(map.to_train(r));
    let want: Vec<u32> = from_a
        .iter()
        .map(|&i| round(scan_a.semantic.as_ref().unwrap()[i]))
        .chain(from_b.iter().map(|&i| round(scan_b.semantic.as_ref().unwrap()[i])))
        .collect();
    assert_eq!(out.semantic.unwrap(), want);
}

#[test]
fn instance_copy_appends_the_other_scans_points_of_the_classes() {
    let Some(data) = shared_data() else { return };
    let ((a, la), (b, lb)) = (frame(&data, 0), frame(&data, 1));
    let dir = tempfile::tempdir().unwrap();
    let (ob, ol) = (dir.path().join("out.bin"), dir.path().join("out.label"));
    // Training ids 0 (car) and 17 (pole).
    let v = run_json(&[
        "augment",
        "--op",
        "instance_copy",
        "--classes",
        "0,17",
        "--input",
        s(&a),
        "--labels",
        s(&la),
        "--other",
        s(&b),
        "--other-labels",
        s(&lb),
        "--out",
        s(&ob),
        "--out-labels",
        s(&ol),
    ]);
    assert_eq!(v["plan"], serde_json::json!({"classes": [0, 17]}));
    // The yaml's learning_map numbers classes from 1 (0 = unlabeled): car 1, pole 18.
    let yaml = fs::read_to_string(data.join("semantickitti-sample/semantic-kitti.yaml")).unwrap();
    let forward = yaml_map(&yaml, "learning_map");
    let wanted: Vec<usize> = u32s(&lb)
        .iter()
        .enumerate()
        .filter(|(_, &r)| matches!(forward[&(r & 0xFFFF)], 1 | 18))
        .map(|(i, _)| i)
        .collect();
    let n_in = count(&v, "points_in");
    assert!(wanted.len() > 1000, "{}", wanted.len());
    assert_eq!(count(&v, "points_added"), wanted.len());
    assert_eq!(count(&v, "points_out"), n_in + wanted.len());
    let out = fs::read(&ob).unwrap();
    assert_eq!(&out[..n_in * 16], &fs::read(&a).unwrap()[..]);
    let b_bytes = fs::read(&b).unwrap();
    let copied: Vec<u8> = wanted.iter().flat_map(|&i| b_bytes[i * 16..(i + 1) * 16].to_vec()).collect();
    let mut sorted_out: Vec<&[u8]> = out[n_in * 16..].chunks(16).collect();
    let mut sorted_want: Vec<&[u8]> = copied.chunks(16).collect();
    sorted_out.sort();
    sorted_want.sort();
    assert_eq!(sorted_out, sorted_want, "the appended points are B's points of the classes");
}

#[test]
fn a_logged_plan_replays_byte_for_byte() {
    let Some(data) = shared_data() else { return };
    let ((a, la), (b, lb)) = (frame(&data, 0), frame(&data, 1));
    let dir = tempfile::tempdir().unwrap();
    for op in ["frustum_mix", "polar_mix", "laser_mix", "jitter"] {
        let mixer = op.ends_with("_mix");
        let run_with = |name: &str, extra: &[&str]| {
            let (ob, ol) =
                (dir.path().join(format!("{op}-{name}.bin")), dir.path().join(format!("{op}-{name}.label")));
            let mut args = vec!["augment", "--op", op, "--input", s(&a), "--labels", s(&la)];
            if mixer {
                args.extend(["--other", s(&b), "--other-labels", s(&lb)]);
            }
            args.extend(["--out", s(&ob), "--out-labels", s(&ol)]);
            args.extend(extra);
            let v = run_json(&args);
            (v, fs::read(&ob).unwrap(), fs::read(&ol).unwrap())
        };
        let (v, bin, label) = run_with("sampled", &["--seed", "7"]);
        let plan_file = dir.path().join(format!("{op}-plan.json"));
        fs::write(&plan_file, v["plan"].to_string()).unwrap();
        let (v2, bin2, label2) = run_with("replayed", &["--plan", s(&plan_file)]);
        assert_eq!(v2["plan"], v["plan"], "{op}");
        assert!(bin == bin2 && label == label2, "{op}: the replay differs");
        // Seed 0 (the default) gives another scan, so the replay did not just resample.
        let (_, bin0, _) = run_with("seed0", &["--seed", "0"]);
        assert_ne!(bin0, bin, "{op}");
    }
    // The whole --json output also works as a --plan file.
    let (ob, whole) = (dir.path().join("whole.bin"), dir.path().join("whole.json"));
    let v = run_json(&["augment", "--op", "rotate", "--seed", "7", "--input", s(&a), "--out", s(&ob)]);
    fs::write(&whole, v.to_string()).unwrap();
    let (ob2, ob3) = (dir.path().join("whole2.bin"), dir.path().join("whole3.bin"));
    run_json(&["augment", "--op", "rotate", "--plan", s(&whole), "--input", s(&a), "--out", s(&ob2)]);
    assert_eq!(fs::read(&ob).unwrap(), fs::read(&ob2).unwrap());
    let e = run_fails(&["augment", "--op", "scale", "--plan", s(&whole), "--input", s(&a), "--out", s(&ob3)]);
    assert!(e.contains("whole.json") && e.contains("rotate"), "{e}");
    assert!(!ob3.exists());
}

#[test]
fn png_panels_have_the_documented_size() {
    let Some(data) = shared_data() else { return };
    let (bin, _) = frame(&data, 0);
    let dir = tempfile::tempdir().unwrap();
    // Labelled (found beside the scan): depth, classes, depth, classes, created = 5 panels of
    // the 64x2048 range grid, rows repeated 2048 / (4·64) = 8 times, capped at 256 / 64 = 4.
    let png = dir.path().join("interp.png");
    let out = dir.path().join("interp.bin");
    run_json(&["augment", "--op", "range_interp", "--input", s(&bin), "--out", s(&out), "--png", s(&png)]);
    assert_eq!(png_size(&fs::read(&png).unwrap()), (2048, 5 * 64 * 4 + 4 * 2));
    // Unlabelled: depth, depth, created on the 64x512 frustum grid, rows doubled.
    let scan = data.join("kitti-unlabeled/seq00_000003.bin");
    let png = dir.path().join("flip.png");
    let out = dir.path().join("flip.bin");
    let v = run_json(&["augment", "--op", "flip", "--input", s(&scan), "--out", s(&out), "--png", s(&png)]);
    assert_eq!(png_size(&fs::read(&png).unwrap()), (512, 3 * 64 * 2 + 2 * 2));
    assert_eq!(v["written"].as_array().unwrap().len(), 2);
    // --grid sets the PNG's grid of a global op.
    let png = dir.path().join("grid.png");
    run_json(&[
        "augment",
        "--op",
        "flip",
        "--grid",
        "16x128",
        "--input",
        s(&scan),
        "--out",
        s(&out),
        "--png",
        s(&png),
    ]);
    assert_eq!(png_size(&fs::read(&png).unwrap()), (128, 3 * 16 * 2 + 2 * 2));
}

#[test]
fn nuscenes_output_keeps_ring_and_uint8_labels() {
    let Some(data) = shared_data() else { return };
    let nu = fs::read_dir(data.join("nuscenes-sample")).unwrap().next().unwrap().unwrap().path();
    let dir = tempfile::tempdir().unwrap();
    let input = load_scan(DatasetKind::NuScenes, &nu, None).unwrap();
    // Lidarseg fine ids 0..31 cycling over the points; 0 and e.g. 1 (animal) map to ignore.
    let raw: Vec<u8> = (0..input.len()).map(|i| (i % 32) as u8).collect();
    let labels = dir.path().join("tok_lidarseg.bin");
    fs::write(&labels, &raw).unwrap();
    let (ob, ol) = (dir.path().join("out.pcd.bin"), dir.path().join("out_lidarseg.bin"));
    let v = run_json(&[
        "augment",
        "--op",
        "flip",
        "--flip-x",
        "true",
        "--flip-y",
        "false",
        "--input",
        s(&nu),
        "--labels",
        s(&labels),
        "--out",
        s(&ob),
        "--out-labels",
        s(&ol),
    ]);
    assert_eq!(v["dataset"], "nuscenes");
    assert_eq!(v["plan"], serde_json::json!({"x": true, "y": false}));
    let out = load_scan(DatasetKind::NuScenes, &ob, Some(&ol)).unwrap();
    assert_eq!(fs::metadata(&ob).unwrap().len(), input.len() as u64 * 20);
    assert_eq!(out.extra, input.extra, "ring channel");
    for (p, q) in out.xyzi.iter().zip(&input.xyzi) {
        assert_eq!(*p, [-q[0], q[1], q[2], q[3]]);
    }
    let map = LabelMap::nuscenes();
    let want: Vec<u8> = raw.iter().map(|&r| map.to_raw(map.to_train(r as u32)) as u8).collect();
    assert_eq!(fs::read(&ol).unwrap(), want);
    assert!(want.iter().zip(&raw).any(|(w, r)| w != r), "some raw ids are ignored and become 0");
}

#[test]
fn bad_input_is_one_error_line_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // A tiny labelled scan: 50 points on a 10 m ring, and a label file of the wrong length.
    let pts: Vec<[f32; 4]> = (0..50)
        .map(|i| {
            let t = i as f32 * 0.125;
            [10.0 * t.cos(), 10.0 * t.sin(), -1.0 + 0.01 * i as f32, 0.5]
        })
        .collect();
    let (a, la, short) = (d.join("a.bin"), d.join("a.label"), d.join("short.label"));
    kitti::write_points(&a, &Scan::from_xyzi(pts)).unwrap();
    kitti::write_labels(&la, &[40; 50], None).unwrap();
    kitti::write_labels(&short, &[40; 3], None).unwrap();
    let plan = d.join("plan.json");
    fs::write(&plan, r#"{"x": true}"#).unwrap();
    let blocker = d.join("blocker");
    fs::write(&blocker, "a file where a folder is needed").unwrap();
    let outdir = d.join("out");
    let (ob, ol) = (outdir.join("o.bin"), outdir.join("o.label"));
    let bad_png = blocker.join("o.png");
    let (a, la, short, plan, ob, ol, bad_png) =
        (s(&a), s(&la), s(&short), s(&plan), s(&ob), s(&ol), s(&bad_png));
    let missing = d.join("missing.bin");
    let missing = s(&missing);

    let cases: Vec<(Vec<&str>, Vec<&str>)> = vec![
        (vec!["--op", "flip", "--input", missing, "--out", ob], vec!["missing.bin", "No such file"]),
        (
            vec!["--op", "flip", "--input", a, "--labels", short, "--out", ob],
            vec!["short.label", "3 labels for 50"],
        ),
        (vec!["--op", "blur", "--input", a, "--out", ob], vec!["'blur'", "--op", "frustum_mix"]),
        (vec!["--op", "range_interp", "--window", "2x2", "--input", a, "--out", ob], vec!["--window", "2x2"]),
        (
            vec!["--op", "frustum_mix", "--areas", "0", "--input", a, "--other", a, "--out", ob],
            vec!["--areas"],
        ),
        (vec!["--op", "laser_mix", "--areas", "0", "--input", a, "--other", a, "--out", ob], vec!["--areas"]),
        (vec!["--op", "frustum_mix", "--input", a, "--out", ob], vec!["--other"]),
        (vec!["--op", "instance_copy", "--input", a, "--out", ob], vec!["--other"]),
        (vec!["--op", "flip", "--grid", "64by512", "--input", a, "--out", ob], vec!["--grid", "64by512"]),
        (vec!["--op", "flip", "--grid", "0x512", "--input", a, "--out", ob], vec!["--grid", "0x512"]),
        (
            vec!["--op", "frustum_mix", "--input", a, "--labels", la, "--other", a, "--out", ob],
            vec!["--other-labels"],
        ),
        (
            vec![
                "--op",
                "frustum_mix",
                "--input",
                a,
                "--labels",
                la,
                "--other",
                a,
                "--other-labels",
                short,
                "--out",
                ob,
            ],
            vec!["short.label", "3 labels for 50"],
        ),
        (vec!["--op", "flip", "--areas", "3", "--input", a, "--out", ob], vec!["--areas", "flip"]),
        (vec!["--op", "rotate", "--angle", "x", "--input", a, "--out", ob], vec!["--angle", "'x'"]),
        (vec!["--op", "translate", "--offset-xyz", "1,2", "--input", a, "--out", ob], vec!["--offset-xyz"]),
        (vec!["--op", "flip", "--plan", plan, "--input", a, "--out", ob], vec!["plan.json", "flip"]),
        (vec!["--op", "flip", "--plan", plan, "--flip-x", "true", "--input", a, "--out", ob], vec!["--plan"]),
        (vec!["--op", "flip", "--input", a, "--out-labels", ol, "--out", ob], vec!["--out-labels"]),
        (vec!["--op", "flip", "--input", a], vec!["--out"]),
        (vec!["--op", "flip", "--dataset", "waymo", "--input", a, "--out", ob], vec!["--dataset", "waymo"]),
        // The op itself refuses the plan (more sectors than columns): still nothing written.
        (
            vec![
                "--op",
                "frustum_mix",
                "--direction",
                "horizontal",
                "--areas",
                "600",
                "--input",
                a,
                "--other",
                a,
                "--out",
                ob,
            ],
            vec!["frustum_mix", "600"],
        ),
        // The last of three outputs cannot be written: the first two are not left behind.
        (
            vec![
                "--op",
                "flip",
                "--input",
                a,
                "--labels",
                la,
                "--out",
                ob,
                "--out-labels",
                ol,
                "--png",
                bad_png,
            ],
            vec!["--png", "o.png"],
        ),
    ];
    for (args, needles) in &cases {
        let mut all = vec!["augment"];
        all.extend(args);
        let line = run_fails(&all);
        for n in needles {
            assert!(line.contains(n), "experiments {all:?}: {line:?} should name {n:?}");
        }
        let left: Vec<_> =
            fs::read_dir(&outdir).map(|r| r.map(|e| e.unwrap().file_name()).collect()).unwrap_or_default();
        assert!(left.is_empty(), "experiments {all:?} left {left:?}");
    }
    // The same inputs succeed once the mistake is fixed.
    let out =
        run(&["augment", "--op", "flip", "--input", a, "--labels", la, "--out", ob, "--out-labels", ol]);
    assert!(out.status.success(), "{:?}", out);
    assert_eq!(fs::read_dir(&outdir).unwrap().count(), 2);
}
