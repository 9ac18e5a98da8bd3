//! Tests of nuScenes scan lists and of building them from small JSON fixture tables.

use std::fs;

use super::*;

fn touch(p: &Path) {
    fs::create_dir_all(p.parent().unwrap()).unwrap();
    fs::write(p, [0u8; 20]).unwrap();
}

#[test]
fn list_resolves_relative_paths_and_skips_comments() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path();
    touch(&root.join("samples/LIDAR_TOP/a.pcd.bin"));
    touch(&root.join("samples/LIDAR_TOP/b.pcd.bin"));
    touch(&root.join("lidarseg/t1_lidarseg.bin"));
    let abs = root.join("samples/LIDAR_TOP/b.pcd.bin");
    let list = root.join("list.txt");
    let text = format!(
        "# header\n\nsamples/LIDAR_TOP/a.pcd.bin lidarseg/t1_lidarseg.bin scene=scene-0001 token=t1\n  \
         {}   # unlabeled, absolute\nsamples/LIDAR_TOP/a.pcd.bin - token=t3\n",
        abs.display()
    );
    fs::write(&list, text).unwrap();
    let refs = read_nuscenes_list(&list).unwrap();
    assert_eq!(refs.len(), 3);
    assert_eq!(refs[0].points, root.join("samples/LIDAR_TOP/a.pcd.bin"));
    assert_eq!(refs[0].labels, Some(root.join("lidarseg/t1_lidarseg.bin")));
    assert_eq!((refs[0].sequence.as_str(), refs[0].frame.as_str()), ("scene-0001", "t1"));
    assert_eq!((refs[1].points.clone(), refs[1].labels.clone()), (abs, None));
    assert_eq!((refs[1].sequence.as_str(), refs[1].frame.as_str()), ("", "b"));
    assert_eq!((refs[2].labels.clone(), refs[2].frame.as_str()), (None, "t3"));

    // Written and read back: the same refs, and relative paths inside the folder.
    let out = root.join("copy/list.txt");
    write_nuscenes_list(&out, &refs).unwrap();
    assert_eq!(read_nuscenes_list(&out).unwrap(), refs);
    let same = root.join("same.txt");
    write_nuscenes_list(&same, &refs).unwrap();
    let written = fs::read_to_string(&same).unwrap();
    assert!(written
        .contains("\nsamples/LIDAR_TOP/a.pcd.bin lidarseg/t1_lidarseg.bin scene=scene-0001 token=t1\n"));
    assert_eq!(read_nuscenes_list(&same).unwrap(), refs);
}

#[test]
fn list_errors_name_the_file_and_line() {
    let tmp = tempfile::tempdir().unwrap();
    let list = tmp.path().join("scans.txt");
    touch(&tmp.path().join("a.pcd.bin"));
    let cases = [
        ("a.pcd.bin\n# ok\nmissing.pcd.bin\n", "line 3: points file", "missing.pcd.bin not found"),
        ("a.pcd.bin nolabels.bin\n", "line 1: labels file", "nolabels.bin not found"),
        ("a.pcd.bin - extra\n", "line 1: unexpected field 'extra'", "POINTS [LABELS]"),
        ("a.pcd.bin token=t labels.bin\n", "line 1: unexpected field 'labels.bin'", ""),
    ];
    for (text, want1, want2) in cases {
        fs::write(&list, text).unwrap();
        let e = read_nuscenes_list(&list).unwrap_err().to_string();
        assert!(e.contains("scans.txt") && e.contains(want1) && e.contains(want2), "{e}");
    }
    fs::write(&list, [0xff, 0xfe, b'\n']).unwrap();
    let e = read_nuscenes_list(&list).unwrap_err().to_string();
    assert!(e.contains("scans.txt") && e.contains("not UTF-8"), "{e}");
    let e = read_nuscenes_list(&tmp.path().join("nope.txt")).unwrap_err().to_string();
    assert!(e.contains("nope.txt") && e.contains("No such file"), "{e}");

    let bad = ScanRef {
        points: tmp.path().join("a b.pcd.bin"),
        labels: None,
        sequence: String::new(),
        frame: "x".into(),
    };
    let e = write_nuscenes_list(&list, &[bad]).unwrap_err().to_string();
    assert!(e.contains("cannot be written"), "{e}");
}

/// Writes a v1.0-mini-like fixture: two scenes, LIDAR_TOP keyframes, a camera and a sweep.
fn write_tables(dir: &Path, with_lidarseg: bool) {
    fs::create_dir_all(dir).unwrap();
    let sample_data = r#"[
      {"token": "sd2", "sample_token": "s2", "ego_pose_token": "e", "calibrated_sensor_token": "c",
       "timestamp": 200, "fileformat": "pcd", "is_key_frame": true, "height": 0, "width": 0,
       "filename": "samples/LIDAR_TOP/n1__LIDAR_TOP__200.pcd.bin", "prev": "", "next": ""},
      {"token": "sd1", "sample_token": "s1", "timestamp": 100, "is_key_frame": true,
       "filename": "samples/LIDAR_TOP/n1__LIDAR_TOP__100.pcd.bin"},
      {"token": "sd3", "sample_token": "s3", "timestamp": 50, "is_key_frame": true,
       "filename": "samples/LIDAR_TOP/n2__LIDAR_TOP__50.pcd.bin"},
      {"token": "cam", "sample_token": "s1", "timestamp": 101, "is_key_frame": true,
       "filename": "samples/CAM_FRONT/n1__CAM_FRONT__101.jpg"},
      {"token": "sweep", "sample_token": "s1", "timestamp": 150, "is_key_frame": false,
       "filename": "sweeps/LIDAR_TOP/n1__LIDAR_TOP__150.pcd.bin"}
    ]"#;
    let sample = r#"[{"token": "s1", "scene_token": "A", "timestamp": 100},
                     {"token": "s2", "scene_token": "A"}, {"token": "s3", "scene_token": "B"}]"#;
    let scene = r#"[{"token": "B", "name": "scene-0916", "nbr_samples": 1},
                    {"token": "A", "name": "scene-0103"}]"#;
    let lidarseg = r#"[{"token": "sd1", "sample_data_token": "sd1",
                        "filename": "lidarseg/v1.0-mini/sd1_lidarseg.bin"},
                       {"token": "sd3", "sample_data_token": "sd3",
                        "filename": "lidarseg/v1.0-mini/sd3_lidarseg.bin"}]"#;
    fs::write(dir.join("sample_data.json"), sample_data).unwrap();
    fs::write(dir.join("sample.json"), sample).unwrap();
    fs::write(dir.join("scene.json"), scene).unwrap();
    if with_lidarseg {
        fs::write(dir.join("lidarseg.json"), lidarseg).unwrap();
    }
}

#[test]
fn list_from_tables_keeps_lidar_keyframes_with_their_scene_and_labels() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path();
    write_tables(&root.join("v1.0-mini"), true);
    let refs = nuscenes_list_from_tables(root, "v1.0-mini").unwrap();
    let ids: Vec<_> = refs.iter().map(|r| format!("{}/{}", r.sequence, r.frame)).collect();
    assert_eq!(ids, ["scene-0103/sd1", "scene-0103/sd2", "scene-0916/sd3"]);
    assert_eq!(refs[0].points, root.join("samples/LIDAR_TOP/n1__LIDAR_TOP__100.pcd.bin"));
    assert_eq!(refs[0].labels, Some(root.join("lidarseg/v1.0-mini/sd1_lidarseg.bin")));
    assert_eq!(refs[1].labels, None);

    // Built once, shared as a list: the refs survive the round trip once the files exist.
    for r in &refs {
        touch(&r.points);
        r.labels.iter().for_each(|l| touch(l));
    }
    let list = root.join("mini.txt");
    write_nuscenes_list(&list, &refs).unwrap();
    assert_eq!(read_nuscenes_list(&list).unwrap(), refs);

    // v1.0-test has no lidarseg.json: no labels, not an error.
    write_tables(&root.join("v1.0-test"), false);
    let refs = nuscenes_list_from_tables(root, "v1.0-test").unwrap();
    assert!(refs.len() == 3 && refs.iter().all(|r| r.labels.is_none()));
}

#[test]
fn table_errors_name_the_file_and_cause() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("v1.0-mini");
    let e = nuscenes_list_from_tables(tmp.path(), "v1.0-mini").unwrap_err().to_string();
    assert!(e.contains("sample_data.json") && e.contains("No such file"), "{e}");

    write_tables(&dir, true);
    fs::write(dir.join("scene.json"), r#"[{"token": "A", "name": "scene-0103"},"#).unwrap();
    let e = nuscenes_list_from_tables(tmp.path(), "v1.0-mini").unwrap_err().to_string();
    assert!(e.contains("scene.json") && e.contains("malformed JSON table"), "{e}");

    fs::write(dir.join("scene.json"), r#"[{"token": "A"}]"#).unwrap();
    let e = nuscenes_list_from_tables(tmp.path(), "v1.0-mini").unwrap_err().to_string();
    assert!(e.contains("scene.json") && e.contains("missing field `name`"), "{e}");

    fs::write(dir.join("scene.json"), r#"[{"token": "A", "name": "scene-0103"}]"#).unwrap();
    let e = nuscenes_list_from_tables(tmp.path(), "v1.0-mini").unwrap_err().to_string();
    assert!(e.contains("scene.json") && e.contains("no scene B (referenced by sample s3)"), "{e}");

    fs::write(dir.join("lidarseg.json"), "{}").unwrap();
    let e = nuscenes_list_from_tables(tmp.path(), "v1.0-mini").unwrap_err().to_string();
    assert!(e.contains("lidarseg.json") && e.contains("malformed JSON table"), "{e}");
}
