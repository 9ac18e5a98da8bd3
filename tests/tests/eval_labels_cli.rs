//! `experiments eval-labels` end to end: tiny `.label` files with raw ids are written here, the
//! binary scores them, and its JSON must equal confusion matrices and means computed by hand
//! (in the comments). Bad inputs give one `error:` line and exit code 2, or, when only some
//! files fail, each failure, a summary and exit code 1.

use std::fs;
use std::path::Path;

use e2e::{run, run_fails, run_json, s, text};
use serde_json::Value;

/// Writes raw uint32 values (instance bits included) little-endian, creating folders.
fn write_u32s(path: &Path, values: &[u32]) {
    fs::create_dir_all(path.parent().unwrap()).unwrap();
    fs::write(path, values.iter().flat_map(|v| v.to_le_bytes()).collect::<Vec<u8>>()).unwrap();
}

fn f(v: &Value, key: &str) -> f64 {
    v[key].as_f64().unwrap_or_else(|| panic!("{key} missing in {v}"))
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() < 1e-9
}

/// The expected confusion matrix: C rows of C + 1 zeros, then `cells` (gt, pred, count).
fn confusion(c: usize, cells: &[(usize, usize, u64)]) -> Vec<Vec<u64>> {
    let mut m = vec![vec![0; c + 1]; c];
    for &(g, p, n) in cells {
        m[g][p] = n;
    }
    m
}

fn ious(v: &Value) -> Vec<Option<f64>> {
    v["classes"].as_array().unwrap().iter().map(|c| c["iou"].as_f64()).collect()
}

#[test]
fn kitti_layout_two_frames_hand_computed() {
    let tmp = tempfile::tempdir().unwrap();
    let (pred, gt) = (tmp.path().join("pred"), tmp.path().join("gt"));
    // SemanticKITTI raw → training ids: 10 car → 0, 252 moving-car → 0, 40 road → 8,
    // 60 lane-marking → 8, 48 sidewalk → 10, 81 traffic-sign → 18, 0 unlabeled → ignore (19).
    // Frame 000000: gt   car car car   road road  unl unl  moving-car
    //               pred car road unl  road road  car road car
    write_u32s(&gt.join("sequences/08/labels/000000.label"), &[10, 10, 10, 40, 40, 0, 0, 252]);
    write_u32s(&pred.join("sequences/08/predictions/000000.label"), &[10, 40, 0, 40, 40, 10, 40, 10]);
    // Frame 000001: gt   road road          sidewalk car
    //               pred road traffic-sign  sidewalk lane-marking(= road)
    // Instance bits (high 16) must be ignored on both sides.
    write_u32s(&gt.join("sequences/08/labels/000001.label"), &[40 | 5 << 16, 40, 48, 10 | 1 << 16]);
    write_u32s(&pred.join("sequences/08/predictions/000001.label"), &[40, 81 | 9 << 16, 48, 60]);
    // A ground-truth sequence without predictions is not scored (KITTI layout).
    write_u32s(&gt.join("sequences/00/labels/000000.label"), &[10, 10]);

    // Points with unlabeled gt never count: 10 points. Rows gt, columns pred, column 19 = ignore:
    //   car      (0): car 2, road 2, ignore 1        gt 5
    //   road     (8): road 3, traffic-sign 1         gt 4
    //   sidewalk(10): sidewalk 1                     gt 1
    // Column sums: car 2, road 5, sidewalk 1, traffic-sign 1, ignore 1.
    // IoU = TP / (gt + pred − TP): car 2/5 = 0.4, road 3/6 = 0.5, sidewalk 1/1 = 1,
    // traffic-sign 0/1 = 0 (predicted only), the other 15 classes 0/0 (absent from both).
    // mIoU SK-API = (0.4 + 0.5 + 1 + 0) / 19 = 0.1; present (mmdet3d) = 1.9 / 4 = 0.475.
    // Acc = TP / gt: car 0.4, road 0.75, sidewalk 1; mAcc SK-API = 2.15 / 19, present 2.15 / 3.
    // overall acc = 6 / 10; SK-API acc leaves the ignore prediction out: 6 / 9.
    let v = run_json(&["eval-labels", "--pred", s(&pred), "--gt", s(&gt)]);
    let want = confusion(19, &[(0, 0, 2), (0, 8, 2), (0, 19, 1), (8, 8, 3), (8, 18, 1), (10, 10, 1)]);
    assert_eq!(v["confusion"], serde_json::json!(want), "{v}");
    assert_eq!(
        (&v["files"], &v["files_failed"], &v["points"]),
        (&Value::from(2), &Value::from(0), &Value::from(10))
    );
    assert_eq!((&v["pred_outside"], &v["dataset"]), (&Value::from(1), &Value::from("semantickitti")));
    let mut want_iou = vec![None; 19];
    want_iou[0] = Some(0.4);
    want_iou[8] = Some(0.5);
    want_iou[10] = Some(1.0);
    want_iou[18] = Some(0.0);
    assert_eq!(ious(&v), want_iou);
    let classes = v["classes"].as_array().unwrap();
    assert_eq!((&classes[0]["name"], &classes[0]["acc"]), (&Value::from("car"), &Value::from(0.4)));
    assert_eq!((&classes[8]["gt_points"], &classes[8]["pred_points"]), (&Value::from(4), &Value::from(5)));
    assert_eq!((&classes[18]["acc"], &classes[1]["iou"]), (&Value::Null, &Value::Null));
    assert!(close(f(&v, "miou_sk_api"), 0.1), "{v}");
    assert!(close(f(&v, "miou_present"), 0.475), "{v}");
    assert!(close(f(&v, "macc_sk_api"), 2.15 / 19.0), "{v}");
    assert!(close(f(&v, "macc_present"), 2.15 / 3.0), "{v}");
    assert!(close(f(&v, "overall_acc"), 0.6), "{v}");
    assert!(close(f(&v, "acc_sk_api"), 6.0 / 9.0), "{v}");
    assert_eq!((&v["classes_present"], &v["classes_in_gt"]), (&Value::from(4), &Value::from(3)));

    // The text report says which mean is which.
    let out = run(&["eval-labels", "--pred", s(&pred), "--gt", s(&gt)]);
    let (stdout, stderr) = text(&out);
    assert!(out.status.success(), "{stderr}");
    assert!(stdout.contains("scored 2 files (semantickitti), 10 points"), "{stdout}");
    let line =
        |label: &str| stdout.lines().find(|l| l.starts_with(label)).unwrap_or_else(|| panic!("{stdout}"));
    assert!(line("mIoU (SK-API, all 19 classes):").ends_with(" 10.00 %"), "{stdout}");
    assert!(line("mIoU (present classes, mmdet3d, 4 of 19):").ends_with(" 47.50 %"), "{stdout}");
    assert!(line("road ").contains(" 50.00 ") && line("road ").contains(" 75.00 "), "{stdout}");
}

#[test]
fn flat_folders_semantic_poss_hand_computed() {
    let tmp = tempfile::tempdir().unwrap();
    let (pred, gt) = (tmp.path().join("pred"), tmp.path().join("gt"));
    // SemanticPOSS raw → training ids: 4 "1 person" and 5 "2+ person" → person 0, 7 car → 2,
    // 9 plants → 4, 22 ground → 12, 0 unlabeled and 18 "wrong label" → ignore (13).
    //   gt   1person 2+person car car  ground ground ground unl    wrong  plants
    //   pred 1person car      car car  ground plants unl    ground 1person plants
    write_u32s(&gt.join("000000.label"), &[4, 5, 7 | 3 << 16, 7, 22, 22, 22, 0, 18, 9]);
    write_u32s(&pred.join("000000.label"), &[4, 7, 7, 7 | 1 << 16, 22, 9, 0, 22, 4, 9]);
    // 8 counted points. Rows gt, columns pred, column 13 = ignore:
    //   person(0): person 1, car 1             gt 2
    //   car   (2): car 2                       gt 2
    //   plants(4): plants 1                    gt 1
    //   ground(12): ground 1, plants 1, ign 1  gt 3
    // Column sums: person 1, car 3, plants 2, ground 1.
    // IoU: person 1/(2+1−1) = 1/2, car 2/(2+3−2) = 2/3, plants 1/(1+2−1) = 1/2,
    // ground 1/(3+1−1) = 1/3; sum 2 → SK-API 2/13, present 2/4.
    // Acc: 1/2, 1, 1, 1/3; sum 17/6 → SK-API 17/78, present 17/24.
    // overall acc 5/8, SK-API acc 5/7.
    let v = run_json(&["eval-labels", "--pred", s(&pred), "--gt", s(&gt), "--dataset", "semanticposs"]);
    let want =
        confusion(13, &[(0, 0, 1), (0, 2, 1), (2, 2, 2), (4, 4, 1), (12, 12, 1), (12, 4, 1), (12, 13, 1)]);
    assert_eq!(v["confusion"], serde_json::json!(want), "{v}");
    let mut want_iou = vec![None; 13];
    want_iou[0] = Some(0.5);
    want_iou[2] = Some(2.0 / 3.0);
    want_iou[4] = Some(0.5);
    want_iou[12] = Some(1.0 / 3.0);
    for (got, want) in ious(&v).iter().zip(&want_iou) {
        assert!(got.zip(*want).is_some_and(|(a, b)| close(a, b)) || (got.is_none() && want.is_none()), "{v}");
    }
    assert_eq!(
        (&v["points"], &v["files"], &v["dataset"]),
        (&Value::from(8), &Value::from(1), &Value::from("semanticposs"))
    );
    assert!(close(f(&v, "miou_sk_api"), 2.0 / 13.0), "{v}");
    assert!(close(f(&v, "miou_present"), 0.5), "{v}");
    assert!(close(f(&v, "macc_sk_api"), 17.0 / 78.0), "{v}");
    assert!(close(f(&v, "macc_present"), 17.0 / 24.0), "{v}");
    assert!(close(f(&v, "overall_acc"), 5.0 / 8.0), "{v}");
    assert!(close(f(&v, "acc_sk_api"), 5.0 / 7.0), "{v}");
}

#[test]
fn bad_inputs_are_one_line_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let (pred, gt) = (tmp.path().join("pred"), tmp.path().join("gt"));
    write_u32s(&gt.join("000000.label"), &[10, 40, 40]);

    // Missing folder.
    let missing = tmp.path().join("nope");
    let e = run_fails(&["eval-labels", "--pred", s(&missing), "--gt", s(&gt)]);
    assert!(e.contains("--pred") && e.contains("nope") && e.contains("folder not found"), "{e}");
    // Empty folder.
    fs::create_dir_all(&pred).unwrap();
    let e = run_fails(&["eval-labels", "--pred", s(&pred), "--gt", s(&gt)]);
    assert!(e.contains("no .label files"), "{e}");
    // Label count mismatch: names both files.
    write_u32s(&pred.join("000000.label"), &[10, 40]);
    let e = run_fails(&["eval-labels", "--pred", s(&pred), "--gt", s(&gt)]);
    assert!(
        e.contains("pred/000000.label: 2 labels but its ground truth") && e.contains("gt/000000.label has 3"),
        "{e}"
    );
    // Size not a multiple of 4.
    fs::write(pred.join("000000.label"), [1u8, 0, 0, 0, 7]).unwrap();
    let e = run_fails(&["eval-labels", "--pred", s(&pred), "--gt", s(&gt)]);
    assert!(e.contains("pred/000000.label") && e.contains("not a multiple of 4"), "{e}");
    // No file matches: a prediction without ground truth and a ground truth without prediction.
    fs::remove_file(pred.join("000000.label")).unwrap();
    write_u32s(&pred.join("000007.label"), &[10]);
    let e = run_fails(&["eval-labels", "--pred", s(&pred), "--gt", s(&gt)]);
    assert!(e.contains("none of 2 files could be scored"), "{e}");
    assert!(e.contains("000007.label: prediction without ground truth"), "{e}");
    // Layouts differ.
    write_u32s(&tmp.path().join("kitti/sequences/08/labels/000000.label"), &[10]);
    let e = run_fails(&["eval-labels", "--pred", s(&pred), "--gt", s(&tmp.path().join("kitti"))]);
    assert!(e.contains("same layout"), "{e}");
    // Bad dataset name: clap's one-line usage error.
    let e = run_fails(&["eval-labels", "--pred", s(&pred), "--gt", s(&gt), "--dataset", "nuscenes"]);
    assert!(e.contains("nuscenes"), "{e}");
}

#[test]
fn some_files_failing_is_exit_code_1_with_a_summary() {
    let tmp = tempfile::tempdir().unwrap();
    let (pred, gt) = (tmp.path().join("pred"), tmp.path().join("gt"));
    for frame in ["000000", "000001", "000002"] {
        write_u32s(&gt.join(format!("{frame}.label")), &[10, 40]);
    }
    write_u32s(&pred.join("000000.label"), &[10, 40]);
    write_u32s(&pred.join("000001.label"), &[10, 40, 40]);
    // 000002 has no prediction.
    let out = run(&["eval-labels", "--pred", s(&pred), "--gt", s(&gt), "--json"]);
    let (stdout, stderr) = text(&out);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    let lines: Vec<&str> = stderr.lines().collect();
    assert_eq!(lines.len(), 3, "{stderr}");
    assert!(lines.iter().all(|l| l.starts_with("error: ")), "{stderr}");
    assert!(lines[0].contains("000001.label: 3 labels but its ground truth"), "{stderr}");
    assert!(lines[1].contains("000002.label: ground truth without prediction"), "{stderr}");
    assert!(lines[2].contains("2 of 3 files failed") && lines[2].contains("1 scored"), "{stderr}");
    let v: Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(
        (&v["files"], &v["files_failed"], &v["points"]),
        (&Value::from(1), &Value::from(2), &Value::from(2))
    );
    assert!(close(f(&v, "miou_present"), 1.0), "{v}");
}
