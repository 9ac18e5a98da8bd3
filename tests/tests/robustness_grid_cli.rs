//! `experiments run experiments/configs/robustness.toml` end to end at its smoke scale, cut to
//! two corruptions × one level by `--set`: the training axis runs, every cell is scored under
//! each corruption, and summary.md and robustness.csv carry the robustness tables.

use std::path::Path;
use std::process::Command;

use e2e::{experiments_bin, s, text};

#[test]
fn a_smoke_robustness_grid_writes_the_robustness_table() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let cfg = Path::new(env!("CARGO_MANIFEST_DIR")).join("../experiments/configs/robustness.toml");
    let args = [
        "run",
        s(&cfg),
        "--set",
        "scale=smoke",
        "--set",
        "robustness.corruptions=['crosstalk', 'beam_missing']",
        "--set",
        "robustness.levels=['heavy']",
        "--out",
        s(&out),
        "--quiet",
    ];
    let o = Command::new(experiments_bin())
        .args(args)
        .current_dir(dir.path())
        .env("RAYON_NUM_THREADS", "1")
        .output()
        .expect("spawning experiments");
    let (stdout, stderr) = text(&o);
    assert!(o.status.success(), "robustness smoke grid failed: {stderr}");
    assert!(stdout.contains("| clean training, kitti64 |"), "{stdout}");
    let results = std::fs::read_to_string(out.join("results.jsonl")).unwrap();
    let records: Vec<serde_json::Value> = results.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(records.len(), 4, "two arms × two sensors, one seed");
    for r in &records {
        let extra = r["extra"].as_object().unwrap();
        let names: Vec<&String> = extra.keys().collect();
        assert_eq!(names, ["beam_missing/heavy", "crosstalk/heavy"], "{r}");
        assert!(extra.values().all(|m| m["miou"].as_f64().is_some_and(|v| (0.0..=1.0).contains(&v))));
    }
    // The fog arms' run files, as they trained: the fog step with each sensor's Robo3D set.
    for (sensor, set) in [("kitti64", "semantickitti"), ("nuscenes32", "nuscenes")] {
        let cell = format!("train_aug=fog,synthetic={sensor}");
        let fog = records.iter().find(|r| r["cell"] == cell.as_str()).unwrap();
        assert_eq!(fog["config"]["augment"]["corrupt"]["corruption"], "fog");
        let run = std::fs::read_to_string(out.join("cells").join(&cell).join("seed-0/config.toml")).unwrap();
        assert!(
            run.contains("corruption = \"fog\"") && run.contains(&format!("dataset = \"{set}\"")),
            "{run}"
        );
    }
    let md = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(md.contains("## Robustness: Robo3D's corruptions (mIoU, %)"), "{md}");
    assert!(md.contains("| row | clean | beam_missing | crosstalk |"), "{md}");
    assert!(md.contains("| row | beam_missing | crosstalk | mRR |"), "{md}");
    assert!(md.contains("| row | beam_missing | crosstalk | mCE | against |"), "{md}");
    // CE is against the first arm: the clean arm against itself is 100.
    assert!(
        md.contains("| clean training, kitti64 | 100.0 | 100.0 | 100.0 | clean training, kitti64 |"),
        "{md}"
    );
    let csv = std::fs::read_to_string(out.join("robustness.csv")).unwrap();
    assert_eq!(csv.lines().count(), 5, "{csv}");
    assert!(csv.lines().next().unwrap().contains(",crosstalk.ce_mean_pct,"), "{csv}");
}
