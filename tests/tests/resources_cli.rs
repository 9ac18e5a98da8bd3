//! Failing resources (issue 19): an output folder that cannot be written, a disk that fills up
//! in the middle of a grid, a file-size limit, and a dataset removed while a run trains. Each
//! ends with a clear error and a non-zero status, keeps every finished result as it was, and
//! leaves no half-written file.
//!
//! The read-only and full-disk cases mount a small tmpfs in a private mount namespace
//! (`unshare -m`; root, or a user namespace with `-r`); where neither is allowed they print a
//! notice and skip. The file-size case (`ulimit -f`) and the removed dataset always run.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use e2e::{experiments_bin, s, text, TINY_RUN};

fn run_file(steps: u64, cache: &Path) -> String {
    let data = TINY_RUN.replace("[dataset]\n", &format!("[dataset]\ncache = \"{}\"\n", cache.display()));
    format!(
        "output = \"unused\"\n{data}[loop]\nsteps = {steps}\nbatch_size = 1\nval_every = 0\nlog_every = 1\ncheckpoint_every = 1\n"
    )
}

fn experiments(cwd: &Path, args: &[&str]) -> Output {
    let o = Command::new(experiments_bin()).args(args).arg("--quiet").current_dir(cwd).output().unwrap();
    assert!(o.status.success(), "experiments {args:?} failed: {}", text(&o).1);
    o
}

/// How `unshare` may give this process a mount namespace of its own, if it can.
fn mount_ns() -> Option<&'static [&'static str]> {
    for flags in [&["-m"][..], &["-r", "-m"][..]] {
        let ok = Command::new("unshare")
            .args(flags)
            .args(["sh", "-c", "mount -t tmpfs -o size=64k tmpfs /mnt"])
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success());
        if ok {
            return Some(flags);
        }
    }
    None
}

/// Runs `script` under `sh` in a private mount namespace (its mounts vanish with it).
fn in_mount_ns(flags: &[&str], cwd: &Path, script: &str) -> Output {
    Command::new("unshare").args(flags).args(["sh", "-c", script]).current_dir(cwd).output().unwrap()
}

/// Every file under `dir`, relative to it.
fn files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push(p.strip_prefix(dir).unwrap().to_path_buf());
            }
        }
    }
    out.sort();
    out
}

/// No temporary file of an atomic write (`.NAME.tmp…`) or checkpoint swap is left behind.
fn assert_nothing_half_written(dir: &Path) {
    let left: Vec<_> = files(dir).into_iter().filter(|f| f.to_string_lossy().contains(".tmp")).collect();
    assert!(left.is_empty(), "half-written files left: {left:?}");
}

/// The one `error: ...` line of a failed run's stderr.
fn error_line(o: &Output) -> String {
    let (_, stderr) = text(o);
    assert!(!stderr.contains("panicked"), "a panic: {stderr}");
    let errors: Vec<&str> = stderr.lines().filter(|l| l.starts_with("error: ")).collect();
    assert!(!errors.is_empty(), "no error line: {stderr}");
    errors.last().unwrap().to_string()
}

#[test]
fn an_output_folder_that_cannot_be_written_is_a_clear_error() {
    let Some(ns) = mount_ns() else {
        eprintln!("notice: no private mount namespace here (unshare -m); read-only output not tested");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("run.toml"), run_file(2, &dir.path().join("synth"))).unwrap();
    std::fs::create_dir(dir.path().join("ro")).unwrap();
    let script = format!(
        "mount -t tmpfs -o ro,size=1m tmpfs ro && exec {} train run.toml --output ro/run --quiet",
        s(&experiments_bin())
    );
    let o = in_mount_ns(ns, dir.path(), &script);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o).1);
    let line = error_line(&o);
    assert!(line.contains("ro/run") && line.contains("Read-only file system"), "{line}");
}

#[test]
fn a_disk_that_fills_up_mid_grid_keeps_the_finished_cell() {
    let Some(ns) = mount_ns() else {
        eprintln!("notice: no private mount namespace here (unshare -m); full disk not tested");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let grid = format!("seeds = [0, 1]\n{}", run_file(2, &dir.path().join("synth")));
    std::fs::write(dir.path().join("grid.toml"), grid).unwrap();
    // Task 0 (seed 0) finishes on a roomy disk; the grid then goes on on a disk with room for
    // what is there and half a checkpoint more.
    experiments(dir.path(), &["run", "grid.toml", "--out", "g", "--task", "0"]);
    let cell0 = dir.path().join("g/cells/base/seed-0");
    let result0 = std::fs::read(cell0.join("result.json")).unwrap();
    let ckpt_bytes: u64 = files(&cell0.join("checkpoints/last"))
        .iter()
        .map(|f| std::fs::metadata(cell0.join("checkpoints/last").join(f)).unwrap().len())
        .sum();
    let used = Command::new("du").args(["-sk", "g"]).current_dir(dir.path()).output().unwrap();
    let used_kib: u64 = text(&used).0.split_whitespace().next().unwrap().parse().unwrap();
    let size_kib = used_kib + 64 + ckpt_bytes / 2048;
    std::fs::create_dir(dir.path().join("full")).unwrap();
    let script = format!(
        "mount -t tmpfs -o size={size_kib}k tmpfs full && cp -a g/. full/ || exit 99; \
         {bin} run grid.toml --out full --quiet; rc=$?; mkdir after && cp -a full/. after/; exit $rc",
        bin = s(&experiments_bin())
    );
    let o = in_mount_ns(ns, dir.path(), &script);
    let (_, stderr) = text(&o);
    assert!(matches!(o.status.code(), Some(1 | 2)), "status {:?}: {stderr}", o.status);
    assert_ne!(o.status.code(), Some(99), "the finished cell did not fit the tmpfs: {stderr}");
    let failed = stderr.lines().find(|l| l.starts_with("failed: cell base seed 1: checkpoint"));
    assert!(failed.is_some_and(|l| l.contains("No space left on device")), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    let after = dir.path().join("after");
    assert_eq!(std::fs::read(after.join("cells/base/seed-0/result.json")).unwrap(), result0);
    assert!(!after.join("cells/base/seed-1/result.json").exists());
    assert_nothing_half_written(&after);
    for line in std::fs::read_to_string(after.join("results.jsonl")).unwrap_or_default().lines() {
        serde_json::from_str::<serde_json::Value>(line)
            .unwrap_or_else(|e| panic!("a torn line {line:?}: {e}"));
    }
    // With room again the grid finishes, the first cell untouched.
    experiments(dir.path(), &["run", "grid.toml", "--out", "after"]);
    assert_eq!(std::fs::read(after.join("cells/base/seed-0/result.json")).unwrap(), result0);
    assert!(after.join("cells/base/seed-1/result.json").is_file());
}

#[test]
fn a_file_size_limit_is_a_clear_error_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("run.toml"), run_file(2, &dir.path().join("synth"))).unwrap();
    // The synthetic scans are bigger than the limit: make them (and a reference run) first.
    experiments(dir.path(), &["train", "run.toml", "--output", "ok"]);
    let script =
        format!("ulimit -f 16 && exec {} train run.toml --output small --quiet", s(&experiments_bin()));
    let o = Command::new("bash").args(["-c", &script]).current_dir(dir.path()).output().unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", text(&o).1);
    let line = error_line(&o);
    assert!(line.contains("small/") && line.contains("File too large"), "{line}");
    assert_nothing_half_written(&dir.path().join("small"));
}

#[test]
fn a_dataset_removed_mid_run_ends_it_with_the_last_checkpoint_whole() {
    let dir = tempfile::tempdir().unwrap();
    let cache = dir.path().join("synth");
    std::fs::write(dir.path().join("run.toml"), run_file(100_000, &cache)).unwrap();
    let mut child = Command::new(experiments_bin())
        .args(["train", "run.toml", "--output", "out", "--quiet"])
        .current_dir(dir.path())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let last = dir.path().join("out/checkpoints/last");
    let start = Instant::now();
    while !(last.join("state.json").is_file()
        && frnet::checkpoint::read_meta(&last).is_ok_and(|m| m.step >= 2))
    {
        assert!(start.elapsed() < Duration::from_secs(120), "no checkpoint at step 2 within 2 minutes");
        std::thread::sleep(Duration::from_millis(20));
    }
    std::fs::remove_dir_all(&cache).unwrap();
    let deadline = Instant::now() + Duration::from_secs(60);
    while child.try_wait().unwrap().is_none() {
        if Instant::now() > deadline {
            child.kill().unwrap();
            panic!("the run went on without its dataset");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let o = child.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", text(&o).1);
    let line = error_line(&o);
    assert!(line.contains("synth") && line.contains("No such file or directory"), "{line}");
    // The last checkpoint is whole: its meta, weights and optimizer load.
    let meta = frnet::checkpoint::read_meta(&last).unwrap();
    assert!(meta.step >= 2);
    let loaded = frnet::eval::load_model(&last, &candle_core::Device::Cpu).unwrap();
    let mut opt = frnet::optim::AdamW::new(&loaded.varmap, frnet::optim::AdamWConfig::default()).unwrap();
    assert!(frnet::checkpoint::load_optimizer(&last, &mut opt).unwrap());
    assert_nothing_half_written(&dir.path().join("out"));
}
