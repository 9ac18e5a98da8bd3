//! One training loop: `experiments train` and a one-cell `experiments run` of the same settings
//! write the same events and checkpoints, and a cell killed mid-run resumes from its last
//! checkpoint and ends bit for bit as an uninterrupted run.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use e2e::{experiments_bin, s, text, TINY_RUN};

/// A supervised run on a tiny synthetic dataset (cached under the working folder).
fn run_file(steps: u64, extra: &str) -> String {
    format!(
        r#"output = "unused"
{TINY_RUN}[loop]
steps = {steps}
batch_size = 1
val_every = 2
log_every = 1
{extra}
"#
    )
}

fn experiments(cwd: &Path, args: &[&str]) -> std::process::Output {
    let o = Command::new(experiments_bin()).args(args).arg("--quiet").current_dir(cwd).output().unwrap();
    let (_, stderr) = text(&o);
    assert!(o.status.success(), "experiments {args:?} failed: {stderr}");
    o
}

fn json_lines(path: &Path) -> Vec<serde_json::Value> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    text.lines().map(|l| serde_json::from_str(l).unwrap()).collect()
}

/// A JSON value without the fields that time the run or say when it ended.
fn untimed(mut v: serde_json::Value) -> serde_json::Value {
    if let Some(o) = v.as_object_mut() {
        for k in ["step_s", "points_per_s", "seconds", "elapsed_s", "wall_s", "finished_at", "events_bytes"] {
            o.remove(k);
        }
    }
    v
}

fn read(path: &Path) -> Vec<u8> {
    std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
fn train_and_a_one_cell_run_write_the_same_events_and_checkpoints() {
    let dir = tempfile::tempdir().unwrap();
    let file = run_file(4, "");
    std::fs::write(dir.path().join("run.toml"), &file).unwrap();
    std::fs::write(dir.path().join("grid.toml"), format!("seeds = [0]\n{file}")).unwrap();
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    experiments(dir.path(), &["train", "run.toml", "--output", s(&a)]);
    experiments(dir.path(), &["run", "grid.toml", "--out", s(&b)]);
    let cell = b.join("cells/base/seed-0");
    let (ea, eb) = (json_lines(&a.join("events.jsonl")), json_lines(&cell.join("events.jsonl")));
    assert_eq!(ea.len(), eb.len());
    for (x, y) in ea.into_iter().zip(eb) {
        assert_eq!(untimed(x), untimed(y));
    }
    for ck in ["last", "best"] {
        for f in ["model.safetensors", "optimizer.safetensors", "config.json"] {
            let (x, y) = (a.join("checkpoints").join(ck).join(f), cell.join("checkpoints").join(ck).join(f));
            assert!(read(&x) == read(&y), "checkpoints/{ck}/{f} differs");
        }
        let state = |d: &Path| {
            untimed(
                serde_json::from_slice(&read(&d.join("checkpoints").join(ck).join("state.json"))).unwrap(),
            )
        };
        assert_eq!(state(&a), state(&cell), "checkpoints/{ck}/state.json");
    }
    // The checkpoint says how its run validated, and `eval` scores it that way by default.
    let state: serde_json::Value =
        serde_json::from_slice(&read(&a.join("checkpoints/last/state.json"))).unwrap();
    assert_eq!(state["eval"]["dataset"], "semantickitti", "{state}");
    assert_eq!(state["eval"]["interp"]["window"], "1x3", "{state}");
}

/// The last checkpoint's step, once it is readable.
fn checkpoint_step(cell: &Path) -> Option<u64> {
    let text = std::fs::read_to_string(cell.join("checkpoints/last/state.json")).ok()?;
    serde_json::from_str::<serde_json::Value>(&text).ok()?["step"].as_u64()
}

#[test]
fn a_cell_killed_mid_run_resumes_bit_identical() {
    let dir = tempfile::tempdir().unwrap();
    let steps = 16;
    std::fs::write(
        dir.path().join("grid.toml"),
        format!("seeds = [0]\n{}", run_file(steps, "checkpoint_every = 1")),
    )
    .unwrap();
    let (whole, killed) = (dir.path().join("whole"), dir.path().join("killed"));
    experiments(dir.path(), &["run", "grid.toml", "--out", s(&whole)]);
    let cell = killed.join("cells/base/seed-0");
    let mut child = Command::new(experiments_bin())
        .args(["run", "grid.toml", "--out", s(&killed), "--quiet"])
        .current_dir(dir.path())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(300);
    let at = loop {
        if let Some(step) = checkpoint_step(&cell).filter(|&s| s >= 3) {
            break step;
        }
        assert!(child.try_wait().unwrap().is_none(), "the run ended before step 3 was saved");
        assert!(Instant::now() < deadline, "no checkpoint at step 3 in 300 s");
        std::thread::sleep(Duration::from_millis(5));
    };
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(at < steps && !cell.join("result.json").exists(), "the cell finished before the kill");
    let o = experiments(dir.path(), &["run", "grid.toml", "--out", s(&killed)]);
    let (_, stderr) = text(&o);
    eprintln!("killed after the checkpoint of step {at}; rerun: {stderr}");
    let whole_cell = whole.join("cells/base/seed-0");
    let result = |d: &Path| {
        let mut r = untimed(serde_json::from_slice(&read(&d.join("result.json"))).unwrap());
        r["config"].as_object_mut().unwrap().remove("output");
        r
    };
    assert_eq!(result(&whole_cell), result(&cell), "result.json after resume");
    for f in ["model.safetensors", "optimizer.safetensors"] {
        let (x, y) = (whole_cell.join("checkpoints/last").join(f), cell.join("checkpoints/last").join(f));
        assert!(read(&x) == read(&y), "final {f} differs after resume");
    }
    let steps_logged: Vec<u64> = json_lines(&cell.join("events.jsonl"))
        .iter()
        .filter(|e| e["type"] == "step")
        .map(|e| e["step"].as_u64().unwrap())
        .collect();
    assert_eq!(steps_logged, (1..=steps).collect::<Vec<_>>(), "each step is logged once");
}

/// A bad run file fails on one line that names the file, the line and the cause, once.
#[test]
fn a_bad_run_file_is_one_line_naming_file_line_and_cause() {
    let dir = tempfile::tempdir().unwrap();
    for (extra, cause) in [
        ("[eval]\nmax_points_at = \"middle\"\n", "unknown variant `middle`"),
        ("[eval]\nmax_points = 0\n", "eval.max_points: must be at least 1"),
    ] {
        let file = dir.path().join("run.toml");
        std::fs::write(&file, run_file(2, extra)).unwrap();
        let line = e2e::run_fails(&["train", s(&file), "--dry-run"]);
        assert!(line.contains("run.toml") && line.contains(cause), "{line}");
        assert_eq!(line.matches(cause).count(), 1, "the cause is printed once: {line}");
    }
}
