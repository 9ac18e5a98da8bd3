//! Grids beyond one process: `run --slurm` job-array scripts replayed locally, several workers
//! on one results folder (one killed with SIGKILL mid-cell), and `report` merging folders.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use e2e::{experiments_bin, s, text, TINY_RUN};

/// 2 cells × 2 seeds of a supervised tiny model on a tiny synthetic set, checkpointing every
/// step so a killed cell has something to resume from.
fn grid(steps: u64) -> String {
    format!(
        r#"title = "cluster test"
output = "unused"
seeds = [0, 1]
{TINY_RUN}[loop]
steps = {steps}
batch_size = 1
val_every = 0
checkpoint_every = 1
log_every = 1
[grid]
schedule.max_lr = [0.01, 0.005]
"#
    )
}

/// `experiments ARGS --quiet` in `cwd` on one thread (every process of a comparison uses the
/// same count, so a thread-count dependence could not enter it), asserting success; its stdout.
fn experiments(cwd: &Path, args: &[&str]) -> String {
    let threads = if args.contains(&"--workers") { "2" } else { "1" };
    let o = Command::new(experiments_bin())
        .args(args)
        .arg("--quiet")
        .env("RAYON_NUM_THREADS", threads)
        .current_dir(cwd)
        .output()
        .unwrap();
    let (stdout, stderr) = text(&o);
    assert!(o.status.success(), "experiments {args:?} failed: {stderr}");
    stdout
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// `cells/*/seed-*` of a results folder, sorted.
fn runs(out: &Path) -> Vec<PathBuf> {
    let mut found = Vec::new();
    for cell in std::fs::read_dir(out.join("cells")).unwrap().flatten() {
        for seed in std::fs::read_dir(cell.path()).unwrap().flatten() {
            found.push(seed.path());
        }
    }
    found.sort();
    found
}

/// The `start` events of a run: one per process that trained it, with the step it started at.
fn starts(run: &Path) -> Vec<u64> {
    read(&run.join("events.jsonl"))
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .filter(|e| e["type"] == "start")
        .map(|e| e["start_step"].as_u64().unwrap())
        .collect()
}

/// The generated sbatch scripts name one array task per cell × seed and a report job after
/// them; running each task's script locally, in order, and then the report job gives the
/// single-process run's table.
#[test]
fn slurm_tasks_run_one_by_one_reproduce_the_single_process_grid() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("grid.toml"), grid(2)).unwrap();
    let (single, array) = (dir.path().join("single"), dir.path().join("array"));
    experiments(dir.path(), &["run", "grid.toml", "--out", s(&single)]);

    let tasks = experiments(dir.path(), &["run", "grid.toml", "--out", s(&array), "--dry-run", "--slurm"]);
    assert_eq!(tasks.lines().count(), 4, "{tasks}");
    assert!(
        tasks.starts_with("task   0: cell max_lr=0.01 (0) seed 0\ntask   1: cell max_lr=0.01 (0) seed 1\n"),
        "{tasks}"
    );
    let submit = experiments(
        dir.path(),
        &[
            "run",
            "grid.toml",
            "--out",
            s(&array),
            "--slurm",
            "--partition",
            "cpu",
            "--cpus",
            "1",
            "--mem",
            "2G",
        ],
    );
    let slurm = array.join("slurm");
    assert!(submit.trim().ends_with("submit.sh"), "{submit}");
    let script = read(&slurm.join("array-0.sbatch"));
    for line in [
        "#SBATCH --array=0-3",
        "#SBATCH --partition=cpu",
        "#SBATCH --cpus-per-task=1",
        "#SBATCH --mem=2G",
        "#SBATCH --job-name=cluster-test",
        "export RAYON_NUM_THREADS=1",
    ] {
        assert!(script.lines().any(|l| l == line), "no `{line}` in\n{script}");
    }
    // No --time given: twice the expected time, at least 15 min.
    assert!(script.contains("#SBATCH --time=0-00:15:00"), "{script}");
    assert!(script.contains("--task \"$SLURM_ARRAY_TASK_ID\" --quiet"), "{script}");
    let submit = read(&slurm.join("submit.sh"));
    assert!(submit.contains("j0=$(sbatch --parsable array-0.sbatch)"), "{submit}");
    assert!(submit.contains("sbatch --dependency=afterany:$j0 report.sbatch"), "{submit}");
    assert!(!slurm.join("array-1.sbatch").exists(), "one resource group, one array");

    for k in 0..4 {
        let o = Command::new("bash")
            .arg(slurm.join("array-0.sbatch"))
            .env("SLURM_ARRAY_TASK_ID", k.to_string())
            .output()
            .unwrap();
        assert!(o.status.success(), "task {k}: {}", text(&o).1);
        let done = runs(&array).iter().filter(|r| r.join("result.json").is_file()).count();
        assert_eq!(done, k + 1, "task {k} ran exactly its (cell, seed)");
    }
    let o = Command::new("bash").arg(slurm.join("report.sbatch")).output().unwrap();
    assert!(o.status.success(), "report job: {}", text(&o).1);
    assert_eq!(read(&array.join("summary.md")), read(&single.join("summary.md")));
    assert_eq!(read(&array.join("summary.csv")), read(&single.join("summary.csv")));
}

/// Three workers on one folder, one killed (SIGKILL) in the middle of a cell: every
/// (cell, seed) is trained once, the killed one resumes from its checkpoint in another worker,
/// and the table equals a single worker's.
#[test]
fn workers_share_a_grid_and_a_killed_worker_s_cell_resumes_elsewhere() {
    let dir = tempfile::tempdir().unwrap();
    let steps = 12;
    std::fs::write(dir.path().join("grid.toml"), grid(steps)).unwrap();
    let (single, shared) = (dir.path().join("single"), dir.path().join("shared"));
    // The workers start on an empty data cache: one writes the synthetic set, the others wait.
    let start = |_: usize| {
        Command::new(experiments_bin())
            .args(["run", "grid.toml", "--out", s(&shared), "--quiet"])
            .env("RAYON_NUM_THREADS", "1")
            .current_dir(dir.path())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    let mut workers: Vec<_> = (0..3).map(start).collect();
    // The first worker to hold a cell with a checkpoint past step 2 is killed.
    let deadline = Instant::now() + Duration::from_secs(300);
    let (victim, run) = 'found: loop {
        assert!(Instant::now() < deadline, "no cell reached step 3 in 300 s");
        for run in shared.join("cells").read_dir().into_iter().flatten().flatten() {
            for seed in run.path().read_dir().into_iter().flatten().flatten() {
                let p = seed.path();
                let (Ok(claim), Ok(state)) = (
                    std::fs::read_to_string(p.join(".claim")),
                    std::fs::read_to_string(p.join("checkpoints/last/state.json")),
                ) else {
                    continue;
                };
                let step =
                    serde_json::from_str::<serde_json::Value>(&state).ok().and_then(|v| v["step"].as_u64());
                let pid: u32 = claim.split_whitespace().nth(1).and_then(|p| p.parse().ok()).unwrap_or(0);
                if let (Some(step), Some(w)) = (step, workers.iter().position(|w| w.id() == pid)) {
                    if (3..steps).contains(&step) {
                        break 'found (w, p);
                    }
                }
            }
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    let mut killed = workers.remove(victim);
    killed.kill().unwrap();
    killed.wait().unwrap();
    assert!(!run.join("result.json").exists(), "the cell finished before the kill");
    for w in workers {
        let o = w.wait_with_output().unwrap();
        assert!(o.status.success(), "a worker failed: {}", text(&o).1);
    }
    experiments(dir.path(), &["run", "grid.toml", "--out", s(&single)]);
    let all = runs(&shared);
    assert_eq!(all.len(), 4);
    for r in &all {
        assert!(r.join("result.json").is_file(), "{} did not finish", r.display());
        assert!(!r.join(".claim").exists(), "{} is still claimed", r.display());
        let s = starts(r);
        if *r == run {
            assert_eq!(s.len(), 2, "the killed cell ran twice: {s:?}");
            assert!(s[0] == 0 && s[1] >= 3, "and resumed from its checkpoint: {s:?}");
        } else {
            assert_eq!(s, [0], "{} trained once", r.display());
        }
    }
    assert_eq!(read(&shared.join("summary.md")), read(&single.join("summary.md")));

    // `--workers 2` on a fresh folder (RAYON_NUM_THREADS=2 split into 1 each): the same table,
    // rebuilt after both have ended.
    let two = dir.path().join("two");
    experiments(dir.path(), &["run", "grid.toml", "--out", s(&two), "--workers", "2"]);
    assert_eq!(read(&two.join("summary.md")), read(&single.join("summary.md")));
    assert!(two.join("workers/worker-1.log").is_file());
    for r in runs(&two) {
        assert_eq!(starts(&r), [0], "{} trained once", r.display());
    }
}

/// The seeds of one grid run in two folders merge into the whole table; folders of different
/// configurations are refused.
#[test]
fn report_merges_folders_of_one_grid() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("grid.toml"), grid(2)).unwrap();
    let (whole, a, b) = (dir.path().join("whole"), dir.path().join("a"), dir.path().join("b"));
    experiments(dir.path(), &["run", "grid.toml", "--out", s(&whole)]);
    experiments(dir.path(), &["run", "grid.toml", "--out", s(&a), "--set", "seeds=[0]"]);
    experiments(dir.path(), &["run", "grid.toml", "--out", s(&b), "--set", "seeds=[1]"]);
    let merged = dir.path().join("merged");
    let table = experiments(dir.path(), &["report", s(&a), s(&b), "--out", s(&merged)]);
    assert_eq!(read(&merged.join("summary.md")), read(&whole.join("summary.md")));
    assert!(table.contains("max_lr"), "{table}");
    assert_eq!(read(&merged.join("results.jsonl")).lines().count(), 4);
    // A folder trained with other settings is not the same grid.
    let other = dir.path().join("other");
    experiments(
        dir.path(),
        &["run", "grid.toml", "--out", s(&other), "--set", "loop.steps=1", "--set", "seeds=[1]"],
    );
    let line = e2e::run_fails(&["report", s(&a), s(&other), "--out", s(&dir.path().join("bad"))]);
    assert!(line.contains("different configurations"), "{line}");
    let line = e2e::run_fails(&["report", s(&a), s(&b)]);
    assert!(line.contains("--out"), "{line}");
    // A folder copied elsewhere (results brought back from a machine) still resumes and
    // rescores: an evaluation added there is scored from its checkpoints.
    let moved = dir.path().join("moved");
    let o = Command::new("cp").args(["-r", s(&a), s(&moved)]).output().unwrap();
    assert!(o.status.success());
    let add = ["--set", "seeds=[0]", "--set", "extra_eval.sparse.max_points=500"];
    experiments(dir.path(), &[&["run", "grid.toml", "--out", s(&moved)][..], &add].concat());
    for r in runs(&moved) {
        let rec: serde_json::Value = serde_json::from_str(&read(&r.join("result.json"))).unwrap();
        assert!(rec["extra"]["sparse"]["miou"].is_number(), "{}: {rec}", r.display());
    }
}
