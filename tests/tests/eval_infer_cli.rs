//! `experiments eval` and `experiments infer` end to end: a two-scan synthetic dataset written by
//! the binary, checkpoints of seeded frnet-tiny models saved by the library, then label files
//! with one raw id per input point, PLYs, scores in both conventions that agree with
//! `eval-labels` on infer's output, the per-pixel model's Fig. 2 tables, and one `error:` line
//! with exit code 2 for bad inputs (exit code 1 when only some scans fail).

use std::fs;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use candle_core::Device;
use e2e::{count, run, run_fails, run_json, s, text};
use frnet::checkpoint::{save_checkpoint, CheckpointMeta};
use frnet::data::{DatasetKind, LabelMap};
use frnet::model::ModelConfig;
use serde_json::Value;

/// The shared inputs: a synthetic root (sequence 00, scans 000000 and 000001) and checkpoints.
struct Fixture {
    root: PathBuf,
    frnet: PathBuf,
    range_view: PathBuf,
}

/// Saves `cfg` with seeded weights (no training) as a checkpoint at `dir`.
fn save_model(dir: &Path, cfg: &ModelConfig, seed: u64) {
    let (vm, _) = frnet::model::build_model(cfg, Some(seed), &Device::Cpu).unwrap();
    let meta = CheckpointMeta {
        step: 0,
        total_steps: 0,
        best_metric: None,
        metric_name: "miou_present".into(),
        extra: Value::Null,
        ..Default::default()
    };
    save_checkpoint(dir, &vm, cfg, None, &meta).unwrap();
}

fn fixture() -> &'static Fixture {
    static FIXTURE: OnceLock<Fixture> = OnceLock::new();
    FIXTURE.get_or_init(|| {
        let base = Path::new(env!("CARGO_TARGET_TMPDIR")).join("eval_infer_cli");
        let root = base.join("synth");
        // `synth` reuses a finished dataset of the same config, so reruns skip the simulation.
        let out = run(&["synth", "--out", s(&root), "--sequences", "1", "--scans-per-sequence", "2"]);
        assert!(out.status.success(), "synth failed: {}", text(&out).1);
        let tiny = ModelConfig::frnet_tiny(DatasetKind::SemanticKitti);
        let (frnet, range_view) = (base.join("frnet-tiny"), base.join("range-view-tiny"));
        save_model(&frnet, &tiny, 1);
        save_model(&range_view, &ModelConfig::range_view(tiny), 2);
        Fixture { root, frnet, range_view }
    })
}

fn bin(root: &Path, frame: u32) -> PathBuf {
    root.join(format!("sequences/00/velodyne/{frame:06}.bin"))
}

/// Points of a KITTI `.bin` (16 bytes each).
fn points_in(bin: &Path) -> usize {
    let len = fs::metadata(bin).unwrap().len() as usize;
    assert_eq!(len % 16, 0);
    len / 16
}

/// Asserts `label` holds one uint32 raw id per point of `bin`, each a real SemanticKITTI class.
fn check_labels(label: &Path, bin: &Path) {
    let bytes = fs::read(label).unwrap_or_else(|e| panic!("{}: {e}", label.display()));
    assert_eq!(
        bytes.len(),
        4 * points_in(bin),
        "{}: one uint32 per point of {}",
        label.display(),
        bin.display()
    );
    let map = LabelMap::semantic_kitti();
    let raw_ids: Vec<u32> = map.raw_ids().collect();
    for raw in bytes.chunks_exact(4).map(|b| u32::from_le_bytes(b.try_into().unwrap())) {
        assert!(raw_ids.contains(&raw), "{}: raw id {raw} is not a SemanticKITTI id", label.display());
        assert!(map.to_train(raw) < map.ignore_index(), "{}: raw id {raw} maps to ignore", label.display());
    }
}

/// The vertex count of a PLY's header.
fn ply_vertices(ply: &Path) -> usize {
    let bytes = fs::read(ply).unwrap();
    let end = b"end_header\n";
    let split = bytes.windows(end.len()).position(|w| w == end).expect("PLY header") + end.len();
    let header = std::str::from_utf8(&bytes[..split]).unwrap();
    let line = header.lines().find(|l| l.starts_with("element vertex ")).expect("element vertex line");
    let n: usize = line["element vertex ".len()..].parse().unwrap();
    assert_eq!(bytes.len() - split, n * 15, "{}: 15 bytes per vertex", ply.display());
    n
}

fn f(v: &Value, key: &str) -> f64 {
    v[key].as_f64().unwrap_or_else(|| panic!("{key} missing or not a number in {v}"))
}

/// Checks a `SegReport` object: finite means in [0, 1], one entry per class.
fn check_report(v: &Value, classes: usize) {
    for key in ["miou_sk_api", "miou_present", "macc_sk_api", "macc_present", "overall_acc"] {
        let x = f(v, key);
        assert!(x.is_finite() && (0.0..=1.0).contains(&x), "{key} = {x} in {v}");
    }
    assert_eq!(v["classes"].as_array().map(Vec::len), Some(classes));
}

#[test]
fn infer_one_file_writes_one_raw_label_per_point() {
    let fx = fixture();
    let tmp = tempfile::tempdir().unwrap();
    let input = bin(&fx.root, 0);
    let label = tmp.path().join("out/000000.label");
    let v = run_json(&["infer", "--checkpoint", s(&fx.frnet), "--input", s(&input), "--out", s(&label)]);
    assert_eq!((count(&v, "files"), count(&v, "points")), (1, points_in(&input)), "{v}");
    assert_eq!(v["dataset"], "semantickitti");
    assert_eq!(v["outputs"][0]["labels"], s(&label));
    check_labels(&label, &input);
    // Text mode names the file it wrote.
    let out = run(&[
        "infer",
        "--checkpoint",
        s(&fx.frnet),
        "--input",
        s(&input),
        "--out",
        s(&label),
        "--no-interp",
    ]);
    let (stdout, stderr) = text(&out);
    assert!(out.status.success(), "{stderr}");
    assert!(stdout.contains("wrote 1 label file") && stdout.contains("RangeInterpolation off"), "{stdout}");
    check_labels(&label, &input);
}

#[test]
fn infer_folders_mirror_names_and_write_ply() {
    let fx = fixture();
    let tmp = tempfile::tempdir().unwrap();
    // A flat folder of scans: --out/NNNNNN.label.
    let flat = tmp.path().join("flat");
    let velodyne = fx.root.join("sequences/00/velodyne");
    let v = run_json(&[
        "infer",
        "--checkpoint",
        s(&fx.frnet),
        "--input",
        s(&velodyne),
        "--out",
        s(&flat),
        "--ply",
    ]);
    assert_eq!(count(&v, "files"), 2, "{v}");
    let mut names: Vec<String> =
        fs::read_dir(&flat).unwrap().map(|e| e.unwrap().file_name().into_string().unwrap()).collect();
    names.sort();
    assert_eq!(names, ["000000.label", "000000.ply", "000001.label", "000001.ply"]);
    for frame in 0..2 {
        let input = bin(&fx.root, frame);
        check_labels(&flat.join(format!("{frame:06}.label")), &input);
        assert_eq!(ply_vertices(&flat.join(format!("{frame:06}.ply"))), points_in(&input));
    }
    assert_eq!(count(&v, "points"), points_in(&bin(&fx.root, 0)) + points_in(&bin(&fx.root, 1)));
}

#[test]
fn eval_scores_the_split_and_agrees_with_infer_then_eval_labels() {
    let fx = fixture();
    let root = s(&fx.root);
    let v = run_json(&["eval", "--checkpoint", s(&fx.frnet), "--data", root, "--sequences", "00"]);
    assert_eq!(count(&v, "scans"), 2, "{v}");
    assert_eq!((v["tta"].as_bool(), v["range_interp"].as_bool()), (Some(false), Some(true)));
    assert_eq!(v["labels_from"], "main_head");
    assert!(v["pixels"].is_null() && v["nearest"].is_null(), "a point-wise model has no 2D scores: {v}");
    check_report(&v["points"], 19);
    assert!(f(&v, "seconds") > 0.0);
    assert!(v["max_points"].is_null(), "{v}");

    // At the training density: 500 points of each scan, so at most 1000 scored, the same draw twice.
    let gt = |v: &Value| {
        v["points"]["classes"].as_array().unwrap().iter().map(|c| count(c, "gt_points")).sum::<usize>()
    };
    let args =
        ["eval", "--checkpoint", s(&fx.frnet), "--data", root, "--sequences", "00", "--max-points", "500"];
    let sub = run_json(&args);
    assert_eq!(count(&sub, "max_points"), 500);
    assert!(gt(&sub) <= 1000 && gt(&sub) > 900 && gt(&v) > 2000, "{} of {}", gt(&sub), gt(&v));
    assert_eq!(sub["points"], run_json(&args)["points"]);

    // The same predictions through files: infer on the KITTI root, then score with eval-labels.
    let tmp = tempfile::tempdir().unwrap();
    let pred = tmp.path().join("pred");
    let w = run_json(&["infer", "--checkpoint", s(&fx.frnet), "--input", root, "--out", s(&pred)]);
    assert_eq!(count(&w, "files"), 2, "{w}");
    for frame in 0..2 {
        check_labels(&pred.join(format!("sequences/00/predictions/{frame:06}.label")), &bin(&fx.root, frame));
    }
    let scored = run_json(&["eval-labels", "--pred", s(&pred), "--gt", root]);
    for key in ["miou_sk_api", "miou_present", "overall_acc"] {
        assert_eq!(f(&scored, key), f(&v["points"], key), "{key}: eval vs infer + eval-labels");
    }

    // Text mode: the heading says which predictions the table scores, and both conventions.
    let out =
        run(&["eval", "--checkpoint", s(&fx.frnet), "--data", root, "--sequences", "00", "--max-scans", "1"]);
    let (stdout, stderr) = text(&out);
    assert!(out.status.success(), "{stderr}");
    assert!(stdout.contains("evaluated 1 scans") && stdout.contains("main head"), "{stdout}");
    assert!(
        stdout.contains("mIoU (SK-API, all 19 classes)") && stdout.contains("mIoU (present classes"),
        "{stdout}"
    );
}

#[test]
fn eval_of_a_per_pixel_model_prints_the_fig2_tables() {
    let fx = fixture();
    let args = [
        "eval",
        "--checkpoint",
        s(&fx.range_view),
        "--data",
        s(&fx.root),
        "--sequences",
        "00",
        "--max-scans",
        "1",
    ];
    let v = run_json(&args);
    assert_eq!(count(&v, "scans"), 1);
    assert_eq!(v["labels_from"], "knn");
    assert_eq!(v["knn"]["search"], 5);
    for key in ["points", "pixels", "nearest"] {
        check_report(&v[key], 19);
    }
    let out = run(&args);
    let (stdout, stderr) = text(&out);
    assert!(out.status.success(), "{stderr}");
    for heading in ["KNN post-processing", "2D (range image)", "3D, nearest pixel (no KNN)"] {
        assert!(stdout.contains(heading), "missing {heading:?} in {stdout}");
    }
}

#[test]
fn one_bad_scan_among_many_exits_1_and_all_bad_exits_2() {
    let fx = fixture();
    let tmp = tempfile::tempdir().unwrap();
    let input = tmp.path().join("in");
    fs::create_dir_all(&input).unwrap();
    fs::copy(bin(&fx.root, 0), input.join("000000.bin")).unwrap();
    fs::write(input.join("000001.bin"), [0u8; 10]).unwrap();
    let out_dir = tmp.path().join("out");
    let out = run(&[
        "infer",
        "--checkpoint",
        s(&fx.frnet),
        "--input",
        s(&input),
        "--out",
        s(&out_dir),
        "--no-interp",
    ]);
    let (stdout, stderr) = text(&out);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    let lines: Vec<&str> = stderr.lines().collect();
    assert_eq!(lines.len(), 2, "{stderr}");
    assert!(
        lines[0].starts_with("error: ") && lines[0].contains("000001.bin") && lines[0].contains("10 bytes"),
        "{stderr}"
    );
    assert!(lines[1].contains("1 of 2 scans failed"), "{stderr}");
    assert!(stdout.contains("wrote 1 label file"), "{stdout}");
    check_labels(&out_dir.join("000000.label"), &input.join("000000.bin"));
    assert!(!out_dir.join("000001.label").exists());

    fs::remove_file(input.join("000000.bin")).unwrap();
    let line =
        run_fails(&["infer", "--checkpoint", s(&fx.frnet), "--input", s(&input), "--out", s(&out_dir)]);
    assert!(line.contains("000001.bin") && line.contains("not a multiple"), "{line}");
}

#[test]
fn bad_inputs_are_one_error_line_and_exit_2() {
    let fx = fixture();
    let tmp = tempfile::tempdir().unwrap();
    let (ckpt, root, input) = (s(&fx.frnet), s(&fx.root), bin(&fx.root, 0));
    let label = tmp.path().join("x.label");

    let missing = tmp.path().join("no-such-checkpoint");
    let line = run_fails(&["infer", "--checkpoint", s(&missing), "--input", s(&input), "--out", s(&label)]);
    assert!(line.contains("no-such-checkpoint") && line.contains("no such directory"), "{line}");
    let line = run_fails(&["eval", "--checkpoint", s(&missing), "--data", root, "--sequences", "00"]);
    assert!(line.contains("no such directory"), "{line}");

    let corrupt = tmp.path().join("corrupt");
    fs::create_dir_all(&corrupt).unwrap();
    for file in ["model.safetensors", "state.json"] {
        fs::copy(fx.frnet.join(file), corrupt.join(file)).unwrap();
    }
    fs::write(corrupt.join("config.json"), "{ \"num_classes\": ").unwrap();
    let line = run_fails(&["infer", "--checkpoint", s(&corrupt), "--input", s(&input), "--out", s(&label)]);
    assert!(line.contains("config.json") && line.contains("cannot parse"), "{line}");

    // A checkpoint cut short (a full disk, a copy interrupted): its SHA256SUMS names the file.
    let truncated = tmp.path().join("truncated");
    fs::create_dir_all(&truncated).unwrap();
    for f in fs::read_dir(&fx.frnet).unwrap() {
        let f = f.unwrap();
        fs::copy(f.path(), truncated.join(f.file_name())).unwrap();
    }
    let model = fs::OpenOptions::new().write(true).open(truncated.join("model.safetensors")).unwrap();
    model.set_len(model.metadata().unwrap().len() / 2).unwrap();
    let line = run_fails(&["eval", "--checkpoint", s(&truncated), "--data", root, "--sequences", "00"]);
    assert!(line.contains("model.safetensors") && line.contains("does not match its SHA-256"), "{line}");

    let nowhere = tmp.path().join("nowhere.bin");
    let line = run_fails(&["infer", "--checkpoint", ckpt, "--input", s(&nowhere), "--out", s(&label)]);
    assert!(line.contains("nowhere.bin") && line.contains("no such file or folder"), "{line}");
    assert!(!label.exists());

    // A dataset without labels cannot be evaluated; infer is the command for it.
    let unlabelled = tmp.path().join("unlabelled/sequences/00/velodyne");
    fs::create_dir_all(&unlabelled).unwrap();
    fs::copy(&input, unlabelled.join("000000.bin")).unwrap();
    let line = run_fails(&[
        "eval",
        "--checkpoint",
        ckpt,
        "--data",
        s(&tmp.path().join("unlabelled")),
        "--sequences",
        "00",
    ]);
    assert!(line.contains("no ground-truth labels") && line.contains("000000.label"), "{line}");

    let line = run_fails(&["eval", "--checkpoint", ckpt, "--data", root, "--sequences", "07"]);
    assert!(line.contains("sequences/07/velodyne"), "{line}");
    let line = run_fails(&["eval", "--checkpoint", ckpt, "--data", root, "--knn-search", "4"]);
    assert!(line.contains("--knn-search 4") && line.contains("odd"), "{line}");
    let line = run_fails(&["eval", "--checkpoint", ckpt, "--data", root, "--max-scans", "0"]);
    assert!(line.contains("--max-scans"), "{line}");
    let line = run_fails(&["eval", "--checkpoint", ckpt, "--data", root, "--max-points", "0"]);
    assert!(line.contains("--max-points"), "{line}");
    // A SemanticKITTI model (20 logits) does not fit SemanticPOSS's 13 classes.
    let line = run_fails(&[
        "eval",
        "--checkpoint",
        ckpt,
        "--data",
        root,
        "--dataset",
        "semanticposs",
        "--sequences",
        "00",
    ]);
    assert!(line.contains("20 logits") && line.contains("semanticposs"), "{line}");
}

#[test]
fn nuscenes_scans_are_guessed_from_the_name_and_written_as_devkit_uint8() {
    let fx = fixture();
    let tmp = tempfile::tempdir().unwrap();
    // Every 4th point of a synthetic scan as a nuScenes .pcd.bin (x, y, z, intensity, ring 0).
    let kitti = fs::read(bin(&fx.root, 0)).unwrap();
    let pcd: Vec<u8> =
        kitti.chunks_exact(16).step_by(4).flat_map(|p| [p, &0f32.to_le_bytes()[..]].concat()).collect();
    let n = pcd.len() / 20;
    let scan = tmp.path().join("n008__LIDAR_TOP__1533151603547590.pcd.bin");
    fs::write(&scan, &pcd).unwrap();
    let ckpt = tmp.path().join("nuscenes-tiny");
    save_model(&ckpt, &ModelConfig::frnet_tiny(DatasetKind::NuScenes), 3);

    let label = tmp.path().join("pred.label");
    let v = run_json(&["infer", "--checkpoint", s(&ckpt), "--input", s(&scan), "--out", s(&label)]);
    assert_eq!((v["dataset"].as_str(), count(&v, "points")), (Some("nuscenes"), n), "{v}");
    let bytes = fs::read(&label).unwrap();
    assert_eq!(bytes.len(), n, "one uint8 per point");
    assert!(bytes.iter().all(|&b| (1..=16).contains(&b)), "devkit ids are 1..=16");
    // The SemanticKITTI checkpoint does not fit nuScenes' 16 classes.
    let line = run_fails(&["infer", "--checkpoint", s(&fx.frnet), "--input", s(&scan), "--out", s(&label)]);
    assert!(line.contains("20 logits") && line.contains("nuscenes"), "{line}");

    // eval reads a nuScenes scan list: every point labelled flat.driveable_surface (fine id 24).
    fs::write(tmp.path().join("scan_lidarseg.bin"), vec![24u8; n]).unwrap();
    let list = tmp.path().join("val.txt");
    fs::write(&list, format!("{} scan_lidarseg.bin\n", scan.file_name().unwrap().to_str().unwrap())).unwrap();
    let v = run_json(&["eval", "--checkpoint", s(&ckpt), "--data", s(&list), "--dataset", "nuscenes"]);
    assert_eq!(count(&v, "scans"), 1, "{v}");
    check_report(&v["points"], 16);
    assert_eq!(v["points"]["points"], n);
}

/// A checkpoint that records how its run validated (`state.json`'s `eval`) at `dir`.
fn save_with_spec(dir: &Path, spec: frnet::checkpoint::EvalSpec) -> PathBuf {
    let cfg = ModelConfig::frnet_tiny(DatasetKind::SemanticKitti);
    let (vm, _) = frnet::model::build_model(&cfg, Some(3), &Device::Cpu).unwrap();
    let meta = CheckpointMeta { metric_name: "miou_present".into(), eval: Some(spec), ..Default::default() };
    save_checkpoint(dir, &vm, &cfg, None, &meta).unwrap();
    dir.to_path_buf()
}

/// `eval` scores a checkpoint the way its run validated (here: without RangeInterpolation)
/// unless a flag says otherwise, and refuses a `--dataset` with another class map.
#[test]
fn eval_follows_the_checkpoint_and_refuses_another_class_map() {
    let fx = fixture();
    let base = Path::new(env!("CARGO_TARGET_TMPDIR")).join("eval_infer_cli_spec");
    let names = |k: DatasetKind| k.label_map().class_names().iter().map(|n| n.to_string()).collect();
    let kitti = DatasetKind::SemanticKitti;
    let spec = frnet::checkpoint::EvalSpec { dataset: kitti, classes: names(kitti), interp: None };
    let no_ri = save_with_spec(&base.join("no-ri"), spec);
    let root = s(&fx.root);
    let args = |extra: &[&'static str]| {
        let mut a =
            vec!["eval", "--checkpoint", s(&no_ri), "--data", root, "--sequences", "00", "--max-scans", "1"];
        a.extend_from_slice(extra);
        a
    };
    assert_eq!(run_json(&args(&[]))["range_interp"], false, "the run validated without RI");
    assert_eq!(run_json(&args(&["--dataset-interp"]))["range_interp"], true);
    assert_eq!(
        run_json(&args(&["--dataset", "scribblekitti"]))["dataset"],
        "scribblekitti",
        "same class map"
    );
    let nu = DatasetKind::NuScenes;
    let other = save_with_spec(
        &base.join("nuscenes"),
        frnet::checkpoint::EvalSpec { dataset: nu, classes: names(nu), interp: None },
    );
    let line = run_fails(&["eval", "--checkpoint", s(&other), "--data", root, "--dataset", "semantickitti"]);
    assert!(line.contains("validated on nuscenes") && line.contains("another class map"), "{line}");
}
