//! `experiments corrupt` and `experiments eval --robustness` end to end: Robo3D's layout from a
//! synthetic kitti64 split, plans that replay each corrupted scan from its clean one, a rerun
//! that writes nothing, one-line errors, and CE / RR recomputed from the per-level mIoUs.

use std::fs;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use candle_core::Device;
use e2e::{run, run_fails, run_json, s, text};
use frnet::checkpoint::{save_checkpoint, CheckpointMeta};
use frnet::data::{kitti, DatasetKind};
use frnet::model::ModelConfig;
use mixing::corrupt::{Corrupt, CorruptPlan};
use mixing::Transform;
use serde_json::Value;

struct Fixture {
    root: PathBuf,
    corrupted: PathBuf,
    checkpoint: PathBuf,
}

const CORRUPTIONS: &str =
    "fog,wet_ground,snow,beam_missing,crosstalk,cross_sensor,incomplete_echo,motion_blur";

fn fixture() -> &'static Fixture {
    static FIXTURE: OnceLock<Fixture> = OnceLock::new();
    FIXTURE.get_or_init(|| {
        let base = Path::new(env!("CARGO_TARGET_TMPDIR")).join("corrupt_cli");
        let root = base.join("synth");
        let out = run(&["synth", "--out", s(&root), "--sequences", "1", "--scans-per-sequence", "2"]);
        assert!(out.status.success(), "synth failed: {}", text(&out).1);
        let corrupted = base.join("synth-c");
        let _ = fs::remove_dir_all(&corrupted);
        let out = run(&[
            "corrupt",
            "--input",
            s(&root.join("sequences/00")),
            "--out",
            s(&corrupted),
            "--corruptions",
            CORRUPTIONS,
            "--levels",
            "light,heavy",
        ]);
        assert!(out.status.success(), "corrupt failed: {}", text(&out).1);
        let cfg = ModelConfig::frnet_tiny(DatasetKind::SemanticKitti);
        let (vm, _) = frnet::model::build_model(&cfg, Some(1), &Device::Cpu).unwrap();
        let checkpoint = base.join("frnet-tiny");
        let meta =
            CheckpointMeta { metric_name: "miou_present".into(), extra: Value::Null, ..Default::default() };
        save_checkpoint(&checkpoint, &vm, &cfg, None, &meta).unwrap();
        Fixture { root, corrupted, checkpoint }
    })
}

fn level_dir(f: &Fixture, c: &str, l: &str) -> PathBuf {
    f.corrupted.join(c).join(l)
}

#[test]
fn corrupt_writes_robo3ds_layout_and_every_scan_replays_from_its_plan() {
    let f = fixture();
    for c in CORRUPTIONS.split(',') {
        for l in ["light", "heavy"] {
            let dir = level_dir(f, c, l);
            assert!(dir.join("corrupt.toml").is_file(), "{}", dir.display());
            assert!(!dir.join("moderate").exists());
            for frame in ["000000", "000001"] {
                let clean = kitti::read_scan(
                    &f.root.join(format!("sequences/00/velodyne/{frame}.bin")),
                    Some(&f.root.join(format!("sequences/00/labels/{frame}.label"))),
                )
                .unwrap();
                let bin = dir.join(format!("velodyne/{frame}.bin"));
                let label = dir.join(format!("labels/{frame}.label"));
                let out = kitti::read_scan(&bin, Some(&label)).unwrap();
                let plan: CorruptPlan = serde_json::from_str(
                    &fs::read_to_string(dir.join(format!("plans/{frame}.json"))).unwrap(),
                )
                .unwrap();
                let replay = Corrupt::default().apply(&plan, &clean).unwrap();
                assert_eq!(replay.xyzi, out.xyzi, "{c} {l} {frame}: the plan replays the written points");
                assert_eq!(replay.semantic, out.semantic, "{c} {l} {frame}: and their labels");
                let sem = out.semantic.as_ref().unwrap();
                match c {
                    "crosstalk" => {
                        let want = ((if l == "light" { 0.006 } else { 0.01 }) * clean.len() as f64) as usize;
                        assert_eq!(sem.iter().filter(|&&x| x == 23).count(), want, "{c} {l}");
                        assert_eq!(out.len(), clean.len());
                    }
                    "motion_blur" => assert_eq!(out.semantic, clean.semantic),
                    "fog" => {
                        // Same points, each either attenuated in place or moved into the fog (21).
                        assert_eq!(out.len(), clean.len());
                        let (a, b) = (sem, clean.semantic.as_ref().unwrap());
                        for i in 0..out.len() {
                            if a[i] == 21 {
                                assert!(out.xyzi[i].iter().all(|v| v.is_finite()), "{c} {l}: fog point {i}");
                            } else {
                                assert_eq!((a[i], &out.xyzi[i][..3]), (b[i], &clean.xyzi[i][..3]));
                                assert!(out.xyzi[i][3] <= clean.xyzi[i][3], "{c} {l}: attenuated");
                            }
                        }
                    }
                    "cross_sensor" => {
                        // Heavy keeps 16 of 64 beams, light 48, then every second point.
                        let keep = if l == "light" { 48.0 } else { 16.0 } / 64.0 / 2.0;
                        let share = out.len() as f64 / clean.len() as f64;
                        assert!(
                            (share - keep).abs() < 0.08,
                            "{c} {l}: kept {share:.3}, want about {keep:.3}"
                        );
                    }
                    "wet_ground" => {
                        // Raw ground ids 40, 44, 48, 49, 60 thinned; every other point kept, first.
                        let ground = |x: &u32| [40, 44, 48, 49, 60].contains(x);
                        let other = clean.semantic.as_ref().unwrap().iter().filter(|x| !ground(x)).count();
                        assert!(sem[..other].iter().all(|x| !ground(x)), "{c} {l}: non-ground first");
                        assert!(sem[other..].iter().all(ground), "{c} {l}: then ground");
                        assert!(out.len() < clean.len(), "{c} {l}: ground points deleted");
                    }
                    "snow" => {
                        assert!(sem.contains(&22), "{c} {l}: snow points (label 22)");
                        assert!(out.len() < clean.len(), "{c} {l}: weak returns deleted");
                    }
                    _ => assert!(out.len() < clean.len(), "{c} {l}: points deleted"),
                }
            }
        }
    }
}

#[test]
fn a_rerun_writes_nothing_and_bad_settings_are_one_line_errors() {
    let f = fixture();
    let input = f.root.join("sequences/00");
    let bin = level_dir(f, "crosstalk", "heavy").join("velodyne/000001.bin");
    let before = fs::read(&bin).unwrap();
    let args = ["corrupt", "--input", s(&input), "--out", s(&f.corrupted), "--corruptions", CORRUPTIONS];
    let out = run(&[&args[..], &["--levels", "light,heavy"]].concat());
    let (_, stderr) = text(&out);
    assert!(
        out.status.success() && stderr.contains("wrote 0 corrupted scans (32 already there)"),
        "{stderr}"
    );
    assert_eq!(fs::read(&bin).unwrap(), before);

    let err = run_fails(&[&args[..], &["--levels", "heavy", "--seed", "7"]].concat());
    assert!(err.contains("other settings") && err.contains("--force"), "{err}");
    let err =
        run_fails(&["corrupt", "--input", s(&input), "--out", s(&f.corrupted), "--corruptions", "snowfall"]);
    assert!(err.contains("snowfall") && err.contains("wet_ground"), "{err}");
    let err = run_fails(&["corrupt", "--input", s(&input), "--out", s(&f.corrupted), "--levels", "severe"]);
    assert!(err.contains("severe"), "{err}");
    let err = run_fails(&["corrupt", "--input", s(&f.root), "--out", s(&f.corrupted)]);
    assert!(err.contains("sequences/08"), "{err}");
}

/// `eval --robustness` of the fixture's model on its corrupted folders, as JSON.
fn eval_robustness(f: &Fixture) -> Value {
    let args = ["--checkpoint", s(&f.checkpoint), "--data", s(&f.root), "--sequences", "00"];
    run_json(&[&["eval"][..], &args, &["--robustness", s(&f.corrupted)]].concat())
}

#[test]
fn eval_robustness_scores_each_level_folder_and_ce_rr_follow_robo3ds_formulas() {
    let f = fixture();
    let v = eval_robustness(f);
    let r = &v["robustness"];
    let clean = r["clean_miou"].as_f64().unwrap();
    assert!((clean - 100.0 * v["points"]["miou_sk_api"].as_f64().unwrap()).abs() < 1e-9);
    let levels = r["levels"].as_array().unwrap();
    assert_eq!(levels.len(), 16, "8 corruptions × 2 levels: {r}");
    assert!(levels.iter().all(|l| l["scans"] == 2));
    // Only two levels each: no corruption is complete, so no CE / RR and no means.
    assert_eq!(r["corruptions"].as_array().unwrap().len(), 0);
    assert!(r["mce"].is_null() && r["mrr"].is_null());

    // With the moderate level too, crosstalk is complete: CE and RR from its three mIoUs and
    // Robo3D's baseline mean for crosstalk (58.34), recomputed here.
    let input = f.root.join("sequences/00");
    let out = run(&[
        "corrupt",
        "--input",
        s(&input),
        "--out",
        s(&f.corrupted),
        "--corruptions",
        "crosstalk",
        "--levels",
        "moderate",
    ]);
    assert!(out.status.success(), "{}", text(&out).1);
    let v = eval_robustness(f);
    let r = &v["robustness"];
    let m: Vec<f64> = ["light", "moderate", "heavy"]
        .iter()
        .map(|l| {
            r["levels"]
                .as_array()
                .unwrap()
                .iter()
                .find(|x| x["corruption"] == "crosstalk" && x["level"] == *l)
                .unwrap()["miou"]
                .as_f64()
                .unwrap()
        })
        .collect();
    let ct = &r["corruptions"][0];
    assert_eq!(ct["corruption"], "crosstalk");
    let ce = 100.0 * m.iter().map(|x| 100.0 - x).sum::<f64>() / (3.0 * (100.0 - 58.34));
    let rr = 100.0 * m.iter().sum::<f64>() / (3.0 * clean);
    assert!((ct["ce"].as_f64().unwrap() - ce).abs() < 1e-9, "{ct} vs {ce}");
    assert!((ct["rr"].as_f64().unwrap() - rr).abs() < 1e-9, "{ct} vs {rr}");
    fs::remove_dir_all(level_dir(f, "crosstalk", "moderate")).unwrap();
}

#[test]
fn with_all_eight_corruptions_at_three_levels_eval_prints_mce_and_mrr() {
    let f = fixture();
    let all = f.corrupted.parent().unwrap().join("synth-c-all");
    let _ = fs::remove_dir_all(&all);
    let out = run(&["corrupt", "--input", s(&f.root.join("sequences/00")), "--out", s(&all)]);
    assert!(out.status.success(), "{}", text(&out).1);
    let args = ["--checkpoint", s(&f.checkpoint), "--data", s(&f.root), "--sequences", "00"];
    let v = run_json(&[&["eval"][..], &args, &["--robustness", s(&all)]].concat());
    let r = &v["robustness"];
    assert_eq!(r["levels"].as_array().unwrap().len(), 24);
    let per = r["corruptions"].as_array().unwrap();
    assert_eq!(per.len(), 8, "{r}");
    let mean = |k: &str| per.iter().map(|c| c[k].as_f64().unwrap()).sum::<f64>() / 8.0;
    assert!((r["mce"].as_f64().unwrap() - mean("ce")).abs() < 1e-9, "{r}");
    assert!((r["mrr"].as_f64().unwrap() - mean("rr")).abs() < 1e-9, "{r}");
}

#[test]
fn augment_runs_a_corruption_in_training_ids_and_draws_it() {
    let f = fixture();
    let dir = f.corrupted.parent().unwrap().join("augment");
    fs::create_dir_all(&dir).unwrap();
    let (bin, label) =
        (f.root.join("sequences/00/velodyne/000000.bin"), f.root.join("sequences/00/labels/000000.label"));
    let (out, png) = (dir.join("fog.bin"), dir.join("fog.png"));
    let base = ["augment", "--input", s(&bin), "--labels", s(&label), "--out", s(&out)];
    let v = run_json(&[&base[..], &["--op", "fog", "--level", "heavy", "--png", s(&png)]].concat());
    assert_eq!(v["plan"]["corruption"], "fog");
    assert_eq!(v["plan"]["beta"], 0.2);
    assert_eq!(v["plan"]["label"], 19, "augment works in training ids: fog points become ignore (19)");
    assert_eq!(v["points_in"], v["points_out"]);
    let (w, h) = e2e::png_size(&fs::read(&png).unwrap());
    assert!(w > 0 && h > 0);
    let v = run_json(&[&base[..], &["--op", "incomplete_echo"]].concat());
    assert_eq!(v["plan"]["classes"], serde_json::json!([[0], [1], [2], [3], [4]]));
    assert_eq!(v["plan"]["ratio"], 0.85, "moderate by default");
    let err = run_fails(&[&base[..], &["--op", "flip", "--level", "heavy"]].concat());
    assert!(err.contains("--level does not apply to --op flip"), "{err}");
}
