//! `experiments run` end to end: every shipped experiment file at its smoke scale, `--dry-run`,
//! and a grid killed between cells that resumes without losing a finished cell.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use e2e::{experiments_bin, s, text};

fn config(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../experiments/configs").join(name)
}

/// `experiments run CONFIG --set scale=smoke --out OUT` in `cwd` (synthetic data is cached there).
fn smoke(cwd: &Path, name: &str, out: &Path, extra: &[&str]) -> std::process::Output {
    let cfg = config(name);
    let mut args = vec!["run", s(&cfg), "--set", "scale=smoke", "--out", s(out), "--quiet"];
    args.extend_from_slice(extra);
    Command::new(experiments_bin()).args(&args).current_dir(cwd).output().expect("spawning experiments")
}

fn lines(path: &Path) -> Vec<serde_json::Value> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    text.lines()
        .map(|l| {
            serde_json::from_str(l).unwrap_or_else(|e| panic!("{}: bad line ({e}): {l}", path.display()))
        })
        .collect()
}

/// The number of cells × seeds that `--dry-run` lists.
fn planned(cwd: &Path, name: &str, out: &Path) -> usize {
    let o = smoke(cwd, name, out, &["--dry-run"]);
    let (stdout, stderr) = text(&o);
    assert!(o.status.success(), "{name} --dry-run: {stderr}");
    assert!(!out.join("results.jsonl").exists(), "--dry-run ran something");
    // One line per cell: `  3  mixer=laser_mix  seeds [0]: ...`; the smoke files have one seed.
    let n = stdout
        .lines()
        .filter(|l| l.split_whitespace().next().is_some_and(|w| w.parse::<usize>().is_ok()))
        .count();
    assert!(n > 0, "{name} --dry-run listed no cell: {stdout}");
    n
}

fn is_png(path: &Path) -> bool {
    std::fs::read(path).is_ok_and(|b| b.starts_with(b"\x89PNG\r\n\x1a\n"))
}

fn run_shipped(name: &str) {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let cells = planned(dir.path(), name, &out);
    let start = Instant::now();
    let o = smoke(dir.path(), name, &out, &[]);
    let (stdout, stderr) = text(&o);
    assert!(o.status.success(), "{name} at smoke scale failed: {stderr}");
    let results = lines(&out.join("results.jsonl"));
    assert_eq!(results.len(), cells, "{name}: one result line per planned cell");
    for r in &results {
        let miou = r["metrics"]["miou"].as_f64().unwrap_or_else(|| panic!("{name}: no metrics.miou in {r}"));
        // Metrics are stored as fractions.
        assert!((0.0..=1.0).contains(&miou), "{name}: mIoU {miou}");
        assert!(r["wall_s"].as_f64().is_some_and(|w| w > 0.0), "{name}: wall time in {r}");
        assert!(r["per_class"].as_object().is_some_and(|m| !m.is_empty()), "{name}: per-class IoU in {r}");
    }
    let summary = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(summary.contains('|'), "{name}: no table in summary.md");
    assert!(stdout.contains('|'), "{name}: the table is not printed");
    assert!(out.join("summary.csv").is_file());
    for png in ["learning_curves.png", "loss.png", "bars.png"] {
        assert!(is_png(&out.join("plots").join(png)), "{name}: plots/{png} is not a PNG");
    }
    if name.starts_with("semi_") {
        // The mean-teacher cells plot their pseudo-labels (pseudo_precision.png too once a
        // pseudo-label passes the threshold, which a 1-step burn-in does not reach) and score
        // them against the synthetic ground truth.
        for png in ["teacher_confidence.png", "pseudo_kept.png"] {
            assert!(is_png(&out.join("plots").join(png)), "{name}: plots/{png} is not a PNG");
        }
        let laser = results.iter().find(|r| r["axes"]["semi.mixer"] == "laser_mix").unwrap();
        let dir =
            out.join("cells").join(laser["cell"].as_str().unwrap()).join(format!("seed-{}", laser["seed"]));
        let events = lines(&dir.join("events.jsonl"));
        let steps: Vec<_> = events.iter().filter(|e| e["type"] == "step").collect();
        assert!(steps.iter().all(|e| e["semi"]["teacher_accuracy"].is_f64()), "{name}: {:?}", steps.first());
        // One burn-in per split and seed, shared by the split's four rows.
        let splits: std::collections::BTreeSet<String> =
            results.iter().map(|r| format!("{}/{}", r["axes"]["semi.fraction"], r["seed"])).collect();
        let burn_ins = std::fs::read_dir(out.join("burn_in")).map_or(0, |d| d.count());
        assert_eq!(burn_ins, splits.len(), "{name}: burn-ins for {splits:?}");
        assert!(summary.contains("## Paired differences against the first row"), "{name}: {summary}");
    }
    eprintln!("{name}: {cells} cells at smoke scale in {:.1} s", start.elapsed().as_secs_f64());
}

macro_rules! shipped {
    ($($test:ident => $file:literal),* $(,)?) => {
        $(#[test] fn $test() { run_shipped($file) })*
    };
}

shipped! {
    semi_1pct_smoke => "semi_1pct.toml",
    semi_10pct_smoke => "semi_10pct.toml",
    semi_20pct_smoke => "semi_20pct.toml",
    semi_50pct_smoke => "semi_50pct.toml",
    semi_table_smoke => "semi_table.toml",
    ablation_components_smoke => "ablation_components.toml",
    ablation_resolution_smoke => "ablation_resolution.toml",
    ablation_range_interp_smoke => "ablation_range_interp.toml",
    ablation_mixing_smoke => "ablation_mixing.toml",
    pilot_knn_smoke => "pilot_knn.toml",
    benchmark_sup_smoke => "benchmark_sup.toml",
}

/// Every grid file in experiments/configs is covered by a smoke test above.
#[test]
fn every_shipped_grid_has_a_smoke_test() {
    let covered = [
        "semi_1pct.toml",
        "semi_10pct.toml",
        "semi_20pct.toml",
        "semi_50pct.toml",
        "semi_table.toml",
        "ablation_components.toml",
        "ablation_resolution.toml",
        "ablation_range_interp.toml",
        "ablation_mixing.toml",
        "pilot_knn.toml",
        "benchmark_sup.toml",
        // Its smoke run, cut to two corruptions, is robustness_grid_cli's.
        "robustness.toml",
        // A supervised `experiments train` file, not a grid (train_cli tests cover it).
        "synth_frnet_cpu.toml",
    ];
    for entry in std::fs::read_dir(config("")).unwrap() {
        let name = entry.unwrap().file_name().into_string().unwrap();
        if name.ends_with(".toml") {
            assert!(covered.contains(&name.as_str()), "experiments/configs/{name} has no smoke test");
        }
    }
}

/// Kills the run (SIGKILL) as soon as its first cell has finished, runs it again, and checks that
/// the finished cell was kept as it was and every other cell ran.
#[test]
fn a_killed_grid_resumes_without_losing_a_finished_cell() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let cells = planned(dir.path(), "semi_1pct.toml", &out);
    let cfg = config("semi_1pct.toml");
    let mut child = Command::new(experiments_bin())
        .args(["run", s(&cfg), "--set", "scale=smoke", "--out", s(&out), "--quiet"])
        .current_dir(dir.path())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(300);
    let first = loop {
        let found = finished_results(&out);
        if let Some(f) = found.first() {
            break f.clone();
        }
        assert!(child.try_wait().unwrap().is_none(), "the run ended before a cell finished");
        assert!(Instant::now() < deadline, "no cell finished in 300 s");
        std::thread::sleep(Duration::from_millis(20));
    };
    child.kill().unwrap();
    child.wait().unwrap();
    let done_before = finished_results(&out);
    assert!(done_before.len() < cells, "the whole grid finished before the kill; nothing to resume");
    let kept = std::fs::read(&first).unwrap();
    serde_json::from_slice::<serde_json::Value>(&kept).expect("a finished result is whole");

    let o = smoke(dir.path(), "semi_1pct.toml", &out, &[]);
    let (_, stderr) = text(&o);
    assert!(o.status.success(), "the rerun failed: {stderr}");
    let skipped: usize = stderr
        .split(" already finished")
        .next()
        .and_then(|head| head.rsplit(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("the rerun does not say what it skipped: {stderr}"));
    assert_eq!(skipped, done_before.len(), "{stderr}");
    assert_eq!(std::fs::read(&first).unwrap(), kept, "a finished cell was run again");
    assert_eq!(lines(&out.join("results.jsonl")).len(), cells);
    assert_eq!(finished_results(&out).len(), cells);
}

/// Every `result.json` under `out/cells`, sorted.
fn finished_results(out: &Path) -> Vec<PathBuf> {
    let mut found = Vec::new();
    let Ok(cells) = std::fs::read_dir(out.join("cells")) else { return found };
    for cell in cells.flatten() {
        let Ok(seeds) = std::fs::read_dir(cell.path()) else { continue };
        for seed in seeds.flatten() {
            let r = seed.path().join("result.json");
            if r.is_file() {
                found.push(r);
            }
        }
    }
    found.sort();
    found
}

/// `[extra_eval]` added to a finished grid: scored from each run's last checkpoint without
/// training (the result's training record stays as it was), and equal to the scores of a grid
/// that had it from the start, for a supervised cell and a mean-teacher cell (the teacher).
#[test]
fn an_extra_eval_added_later_scores_what_it_would_have_from_the_start() {
    let dir = tempfile::tempdir().unwrap();
    let (later, start) = (dir.path().join("later"), dir.path().join("start"));
    let dense = ["--set", "extra_eval.dense.max_points=700", "--set", "extra_eval.dense.seed=3"];
    let cells = ["0", "3"]; // Sup.-only and FrustumMix
    for c in cells {
        let o = smoke(dir.path(), "semi_1pct.toml", &later, &["--cell", c]);
        assert!(o.status.success(), "cell {c}: {}", text(&o).1);
        let o = smoke(dir.path(), "semi_1pct.toml", &start, &[&["--cell", c][..], &dense].concat());
        assert!(o.status.success(), "cell {c} with the extra eval: {}", text(&o).1);
    }
    let before = finished_results(&later);
    let trained: Vec<serde_json::Value> =
        before.iter().map(|f| serde_json::from_slice(&std::fs::read(f).unwrap()).unwrap()).collect();
    // What training wrote: the event log and the last checkpoint's files.
    let written = |f: &Path| -> Vec<(PathBuf, Vec<u8>)> {
        let run = f.parent().unwrap();
        let last = run.join("checkpoints/last");
        let mut files: Vec<PathBuf> = std::fs::read_dir(&last).unwrap().map(|e| e.unwrap().path()).collect();
        files.push(run.join("events.jsonl"));
        files.sort();
        files.into_iter().map(|p| (p.clone(), std::fs::read(&p).unwrap())).collect()
    };
    let training: Vec<_> = before.iter().map(|f| written(f)).collect();
    for c in cells {
        let o = smoke(dir.path(), "semi_1pct.toml", &later, &[&["--cell", c][..], &dense].concat());
        let (_, stderr) = text(&o);
        assert!(o.status.success(), "scoring cell {c}: {stderr}");
        assert!(stderr.contains("ran 0 (cell, seed) runs, 1 already finished"), "{stderr}");
        assert!(stderr.contains("scored the new extra_eval of 1 finished runs"), "{stderr}");
    }
    assert_eq!(finished_results(&later).len(), 2);
    for (f, files) in before.iter().zip(&training) {
        assert!(written(f) == *files, "{}: scoring rewrote a training file", f.display());
    }
    for (f, was) in before.iter().zip(&trained) {
        let now: serde_json::Value = serde_json::from_slice(&std::fs::read(f).unwrap()).unwrap();
        let rel = f.strip_prefix(&later).unwrap();
        let ref_: serde_json::Value =
            serde_json::from_slice(&std::fs::read(start.join(rel)).unwrap()).unwrap();
        for key in ["metrics", "per_class", "curve", "wall_s", "finished_at"] {
            assert_eq!(now[key], was[key], "{}: {key} changed by scoring", rel.display());
        }
        let dense = &now["extra"]["dense"];
        assert!(dense["miou"].as_f64().is_some(), "{}: {now}", rel.display());
        // 700 points of each scan, not the main evaluation's every point.
        assert_ne!(
            dense,
            &now["metrics"],
            "{}: the extra evaluation's settings were not applied",
            rel.display()
        );
        assert_eq!(
            dense,
            &ref_["extra"]["dense"],
            "{}: scored later ≠ scored at the end of training",
            rel.display()
        );
        assert_eq!(now["config"]["extra_eval"], ref_["config"]["extra_eval"]);
    }
    // Without the checkpoint there is nothing to score: a one-line error, the result untouched.
    let sup = before.iter().find(|f| f.to_string_lossy().contains("mixer=none")).unwrap();
    std::fs::remove_dir_all(sup.parent().unwrap().join("checkpoints")).unwrap();
    let kept = std::fs::read(sup).unwrap();
    let o = smoke(dir.path(), "semi_1pct.toml", &later, &["--cell", "0", "--set", "extra_eval.tta.tta=true"]);
    let (_, stderr) = text(&o);
    assert_eq!(o.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("scoring extra_eval tta:") && stderr.contains("no checkpoint to score"),
        "{stderr}"
    );
    assert_eq!(std::fs::read(sup).unwrap(), kept);
}
