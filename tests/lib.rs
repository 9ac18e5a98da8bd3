//! Helpers shared by the end-to-end tests in `tests/tests/`.
//!
//! The tests run the real `experiments` binary. `cargo test --workspace` builds it before any
//! test runs (the `experiments` package has integration tests of its own, which makes cargo
//! build its binary); it is found next to this test executable's `deps/` folder.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// Path of the `experiments` binary of the current build profile.
pub fn experiments_bin() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    let profile_dir = exe.parent().and_then(Path::parent).expect("target/<profile>/deps/<test>");
    let bin = profile_dir.join(format!("experiments{}", std::env::consts::EXE_SUFFIX));
    assert!(
        bin.is_file(),
        "{} not built: run `cargo test --workspace` (or `cargo build -p experiments`) first",
        bin.display()
    );
    bin
}

/// Runs `experiments ARGS...` and returns its output.
pub fn run(args: &[&str]) -> Output {
    Command::new(experiments_bin()).args(args).output().expect("spawning experiments")
}

/// `(stdout, stderr)` of a run as text.
pub fn text(out: &Output) -> (String, String) {
    (String::from_utf8_lossy(&out.stdout).into_owned(), String::from_utf8_lossy(&out.stderr).into_owned())
}

/// Runs `experiments ARGS... --json`, asserts success and parses stdout as one JSON object.
pub fn run_json(args: &[&str]) -> serde_json::Value {
    let mut all = args.to_vec();
    all.push("--json");
    let out = run(&all);
    let (stdout, stderr) = text(&out);
    assert!(out.status.success(), "experiments {all:?} failed: {stderr}");
    serde_json::from_str(&stdout).unwrap_or_else(|e| panic!("not one JSON object ({e}): {stdout}"))
}

/// The real sample scans in `../shared/data`, or `None` with a printed notice when absent.
pub fn shared_data() -> Option<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data");
    if dir.is_dir() {
        Some(dir)
    } else {
        eprintln!("skipping: real sample data not found at {} (see README)", dir.display());
        None
    }
}

/// Runs `experiments ARGS...`, asserts it failed the way every usage or input error must (exit
/// code 2, stderr exactly one line starting with `error:`, nothing on stdout) and returns that
/// line.
pub fn run_fails(args: &[&str]) -> String {
    let out = run(args);
    let (stdout, stderr) = text(&out);
    assert_eq!(out.status.code(), Some(2), "experiments {args:?}: status {:?}, stderr {stderr}", out.status);
    let line = stderr.strip_suffix('\n').unwrap_or(&stderr);
    assert!(line.starts_with("error: ") && !line.contains('\n'), "experiments {args:?}: stderr {stderr:?}");
    assert!(!line.contains("panicked"), "experiments {args:?} panicked: {stderr}");
    assert_eq!(stdout, "", "experiments {args:?} printed to stdout");
    line.to_string()
}
