//! Bad input, for the KITTI-layout and the nuScenes readers alike: never a panic, always one line
//! naming the file and the cause (policy in the `data` module doc).

use std::fs;
use std::path::{Path, PathBuf};

use super::*;

/// Asserts that `r` failed with a one-line message naming `file` and containing `cause`.
fn fails<T: std::fmt::Debug>(r: DataResult<T>, file: &str, cause: &str) {
    let e = r.expect_err("bad input was accepted").to_string();
    assert!(!e.contains('\n'), "multi-line error: {e}");
    assert!(e.contains(file), "error does not name {file}: {e}");
    assert!(e.contains(cause), "error does not say '{cause}': {e}");
}

fn floats(dir: &Path, name: &str, values: &[f32]) -> PathBuf {
    let p = dir.join(name);
    io::atomic_write(&p, &io::f32_bytes(values.iter().copied())).unwrap();
    p
}

fn bytes(dir: &Path, name: &str, b: &[u8]) -> PathBuf {
    let p = dir.join(name);
    io::atomic_write(&p, b).unwrap();
    p
}

const KITTI: DatasetKind = DatasetKind::SemanticKitti;
const NUS: DatasetKind = DatasetKind::NuScenes;

#[test]
fn size_not_a_multiple_of_the_record() {
    let t = tempfile::tempdir().unwrap();
    let k = floats(t.path(), "k.bin", &[0.0; 10]); // 40 bytes, record 16
    fails(load_scan(KITTI, &k, None), "k.bin", "not a multiple of the 16-byte record (4 x float32)");
    let n = floats(t.path(), "n.pcd.bin", &[0.0; 8]); // 32 bytes, record 20
    fails(load_scan(NUS, &n, None), "n.pcd.bin", "not a multiple of the 20-byte record (5 x float32)");
    let l = bytes(t.path(), "k.label", &[0; 6]);
    let ok = floats(t.path(), "ok.bin", &[1.0; 4]);
    fails(load_scan(KITTI, &ok, Some(&l)), "k.label", "not a multiple of 4 (uint32 labels)");
}

#[test]
fn label_count_differs_from_point_count() {
    let t = tempfile::tempdir().unwrap();
    let k = floats(t.path(), "k.bin", &[1.0; 8]);
    let l = bytes(t.path(), "k.label", &io::u32_bytes([10, 40, 50]));
    fails(load_scan(KITTI, &k, Some(&l)), "k.label", "3 labels for 2 points");
    let n = floats(t.path(), "n.pcd.bin", &[1.0; 10]);
    let nl = bytes(t.path(), "n_lidarseg.bin", &[17, 24, 30]);
    fails(load_scan(NUS, &n, Some(&nl)), "n_lidarseg.bin", "3 labels for 2 points");
    let nl = bytes(t.path(), "short_lidarseg.bin", &[17]);
    fails(load_scan(NUS, &n, Some(&nl)), "short_lidarseg.bin", "1 labels for 2 points");
}

#[test]
fn non_finite_values_are_rejected_not_dropped() {
    let t = tempfile::tempdir().unwrap();
    let mut v = vec![1.0f32; 4 * 20];
    v[17 * 4 + 2] = f32::NAN;
    let k = floats(t.path(), "k.bin", &v);
    fails(load_scan(KITTI, &k, None), "k.bin", "point 17 has a non-finite value (NaN) in channel z");
    v[17 * 4 + 2] = 0.0;
    v[3] = f32::NEG_INFINITY;
    let k = floats(t.path(), "k2.bin", &v);
    fails(load_scan(KITTI, &k, None), "k2.bin", "point 0 has a non-finite value (-inf) in channel intensity");

    let mut v = vec![1.0f32; 5 * 20];
    v[17 * 5] = f32::NAN;
    let n = floats(t.path(), "n.pcd.bin", &v);
    fails(load_scan(NUS, &n, None), "n.pcd.bin", "point 17 has a non-finite value (NaN) in channel x");
    v[17 * 5] = 0.0;
    v[3 * 5 + 4] = f32::INFINITY;
    let n = floats(t.path(), "n2.pcd.bin", &v);
    fails(load_scan(NUS, &n, None), "n2.pcd.bin", "point 3 has a non-finite value (inf) in channel ring");
}

#[test]
fn empty_files() {
    let t = tempfile::tempdir().unwrap();
    let k = bytes(t.path(), "k.bin", &[]);
    fails(load_scan(KITTI, &k, None), "k.bin", "empty file (0 bytes)");
    let n = bytes(t.path(), "n.pcd.bin", &[]);
    fails(load_scan(NUS, &n, None), "n.pcd.bin", "empty file (0 bytes)");
    let k = floats(t.path(), "ok.bin", &[1.0; 4]);
    let l = bytes(t.path(), "k.label", &[]);
    fails(load_scan(KITTI, &k, Some(&l)), "k.label", "empty file (0 bytes), expected 1 labels");
    let n = floats(t.path(), "ok.pcd.bin", &[1.0; 5]);
    let nl = bytes(t.path(), "n_lidarseg.bin", &[]);
    fails(load_scan(NUS, &n, Some(&nl)), "n_lidarseg.bin", "empty file (0 bytes)");
    let tag = bytes(t.path(), "000000.tag", &[]);
    fails(read_poss_tag(&tag, 1), "000000.tag", "size 0 bytes, expected 72000");
}

#[test]
fn missing_paths() {
    let t = tempfile::tempdir().unwrap();
    let gone = t.path().join("gone.bin");
    fails(load_scan(KITTI, &gone, None), "gone.bin", "No such file");
    fails(load_scan(DatasetKind::SemanticPoss, &gone, None), "gone.bin", "No such file");
    let gone = t.path().join("gone.pcd.bin");
    fails(load_scan(NUS, &gone, None), "gone.pcd.bin", "No such file");
    let k = floats(t.path(), "ok.bin", &[1.0; 4]);
    fails(load_scan(KITTI, &k, Some(&t.path().join("gone.label"))), "gone.label", "No such file");
    let n = floats(t.path(), "ok.pcd.bin", &[1.0; 5]);
    fails(load_scan(NUS, &n, Some(&t.path().join("gone_lidarseg.bin"))), "gone_lidarseg.bin", "No such file");
    // Folders and lists: a KITTI root without the sequence, a list naming a missing scan.
    fails(list_kitti_layout(t.path(), &["08"], "labels"), "sequences/08/velodyne", "folder not found");
    fails(read_nuscenes_list(&t.path().join("gone.txt")), "gone.txt", "No such file");
    let list = bytes(t.path(), "l.txt", b"ok.pcd.bin\ngone.pcd.bin\n");
    fails(read_nuscenes_list(&list), "l.txt", "line 2: points file");
    fails(nuscenes_list_from_tables(t.path(), "v1.0-mini"), "sample_data.json", "No such file");
}

#[test]
fn bad_list_lines_and_tables() {
    let t = tempfile::tempdir().unwrap();
    floats(t.path(), "ok.pcd.bin", &[1.0; 5]);
    let list = bytes(t.path(), "l.txt", b"# scans\nok.pcd.bin - scene=s oops\n");
    fails(read_nuscenes_list(&list), "l.txt", "line 2: unexpected field 'oops'");
    let dir = t.path().join("v1.0-mini");
    fs::create_dir_all(&dir).unwrap();
    fs::write(dir.join("sample_data.json"), "[{\"token\": 3}]").unwrap();
    fails(nuscenes_list_from_tables(t.path(), "v1.0-mini"), "sample_data.json", "malformed JSON table");
    fs::write(dir.join("sample_data.json"), "not json").unwrap();
    fails(nuscenes_list_from_tables(t.path(), "v1.0-mini"), "sample_data.json", "malformed JSON table");
}

#[test]
fn writers_refuse_what_they_cannot_encode() {
    let t = tempfile::tempdir().unwrap();
    let p = t.path().join("sequences/08/predictions/000000.label");
    fails(
        write_predictions_kitti(&p, &[3, 99], LabelMap::semantic_kitti()),
        "000000.label",
        "training id 99",
    );
    let p = t.path().join("tok_lidarseg.bin");
    fails(write_predictions_nuscenes(&p, &[16], LabelMap::nuscenes()), "tok_lidarseg.bin", "ignore index");
    assert!(!p.exists());
}
