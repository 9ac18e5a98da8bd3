//! Bad input to the binary: a one-line error naming the file and the cause, exit code 2.

use std::path::Path;
use std::process::Command;

fn experiments(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_experiments")).args(args).output().unwrap();
    let s = |b: &[u8]| String::from_utf8_lossy(b).into_owned();
    (out.status.code().unwrap_or(-1), s(&out.stdout), s(&out.stderr))
}

/// Asserts exit code 2 and a single `error:` line containing every `needle`.
fn fails_with(args: &[&str], needles: &[&str]) {
    let (code, _, err) = experiments(args);
    assert_eq!(code, 2, "experiments {args:?}: {err}");
    assert_eq!(err.trim_end().lines().count(), 1, "not one line: {err}");
    assert!(err.starts_with("error: "), "{err}");
    for n in needles {
        assert!(err.contains(n), "'{n}' missing from: {err}");
    }
}

fn f32_file(path: &Path, values: &[f32]) {
    std::fs::write(path, values.iter().flat_map(|v| v.to_le_bytes()).collect::<Vec<u8>>()).unwrap();
}

#[test]
fn bin_size_not_a_multiple_of_the_record() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("000000.bin");
    std::fs::write(&p, [0u8; 18]).unwrap();
    fails_with(
        &["inspect", p.to_str().unwrap()],
        &["000000.bin", "18 bytes", "not a multiple of the 16-byte"],
    );
    let n = dir.path().join("scan.pcd.bin");
    f32_file(&n, &[1.0; 8]); // 32 bytes: not a multiple of 5 x float32
    fails_with(&["inspect", n.to_str().unwrap()], &["scan.pcd.bin", "20-byte"]);
}

#[test]
fn label_count_differs_from_point_count() {
    let dir = tempfile::tempdir().unwrap();
    let (b, l) = (dir.path().join("a.bin"), dir.path().join("a.label"));
    f32_file(&b, &[1.0, 2.0, 3.0, 0.5, 4.0, 5.0, 6.0, 0.5]);
    std::fs::write(&l, 40u32.to_le_bytes()).unwrap();
    fails_with(
        &["inspect", b.to_str().unwrap(), "--labels", l.to_str().unwrap()],
        &["a.label", "1 labels for 2 points"],
    );
}

#[test]
fn nan_and_inf_coordinates_are_rejected() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("nan.bin");
    f32_file(&p, &[1.0, 2.0, 3.0, 0.5, 1.0, f32::NAN, 3.0, 0.5]);
    fails_with(&["inspect", p.to_str().unwrap()], &["nan.bin", "point 1", "non-finite", "channel y"]);
    f32_file(&p, &[f32::INFINITY, 2.0, 3.0, 0.5]);
    fails_with(&["inspect", p.to_str().unwrap()], &["nan.bin", "point 0", "inf"]);
}

#[test]
fn empty_file_and_missing_path() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("empty.bin");
    std::fs::write(&p, []).unwrap();
    fails_with(&["inspect", p.to_str().unwrap()], &["empty.bin", "empty file"]);
    let missing = dir.path().join("nope/000001.bin");
    fails_with(&["inspect", missing.to_str().unwrap()], &["nope/000001.bin", "No such file"]);
}

#[test]
fn bad_flags() {
    let (code, _, err) = experiments(&["inspect", "x.bin", "--grid", "64by512"]);
    assert_eq!(code, 2);
    assert!(err.contains("64by512"), "{err}");
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    fails_with(&["synth", "--out", out, "--profile", "velodyne128"], &["velodyne128"]);
    fails_with(&["synth", "--out", out, "--sequences", "0"], &["--sequences"]);
}
