//! Helpers shared by the end-to-end tests in `tests/tests/`.
//!
//! The tests run the real `experiments` binary. `cargo test --workspace` builds it before any
//! test runs (the `experiments` package has integration tests of its own, which makes cargo
//! build its binary); it is found next to this test executable's `deps/` folder.

pub mod fuzz;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The `[dataset]` and `[model]` of the tests' tiny supervised runs: frnet-tiny on 2 × 3
/// synthetic kitti64 scans (cached under the working folder) at 2,000 points, one validation
/// scan.
pub const TINY_RUN: &str = r#"[dataset]
synthetic = "kitti64"
sequences = 2
scans_per_sequence = 3
max_val_scans = 1
max_points = 2000
[model]
preset = "frnet-tiny"
"#;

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

/// A path as the `&str` argument the binary takes.
pub fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// `(velodyne/N.bin, labels/N.label)` of the SemanticKITTI sample.
pub fn frame(data: &Path, n: u32) -> (PathBuf, PathBuf) {
    let seq = data.join("semantickitti-sample/sequences/00");
    (seq.join(format!("velodyne/{n:06}.bin")), seq.join(format!("labels/{n:06}.label")))
}

/// An integer field of a `--json` report.
pub fn count(v: &serde_json::Value, key: &str) -> usize {
    v[key].as_u64().unwrap_or_else(|| panic!("{key} missing in {v}")) as usize
}

/// Width and height from a PNG's IHDR chunk, after checking the signature.
pub fn png_size(bytes: &[u8]) -> (u32, u32) {
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "PNG signature");
    assert_eq!(&bytes[8..16], b"\0\0\0\x0dIHDR", "IHDR must come first");
    let be = |k: usize| u32::from_be_bytes(bytes[k..k + 4].try_into().unwrap());
    assert_eq!((bytes[24], bytes[25]), (8, 2), "8-bit RGB");
    (be(16), be(20))
}
