//! Tests on the real sample scans in `../shared/data` (see its README); each test skips with a
//! printed notice when that folder is absent.

use std::collections::BTreeSet;
use std::path::PathBuf;

use super::*;

/// The real data folder, or `None` (with a printed notice) when it is absent.
pub(super) fn shared_data() -> Option<PathBuf> {
    let p = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared/data"));
    if p.is_dir() {
        Some(p)
    } else {
        eprintln!("skipping: ../shared/data not found");
        None
    }
}

#[test]
fn semantickitti_sample_scans_and_labels() {
    let Some(data) = shared_data() else { return };
    let root = data.join("semantickitti-sample");
    let refs = list_kitti_layout(&root, &["00"], "labels").unwrap();
    let frames: Vec<_> = refs.iter().map(|r| r.frame.as_str()).collect();
    assert_eq!(frames, ["000000", "000001", "000002"]);
    let map = DatasetKind::SemanticKitti.label_map();
    let known: BTreeSet<u32> = map.raw_ids().collect();
    for (r, want) in refs.iter().zip([124_668, 124_605, 124_478]) {
        assert!(r.labels.is_some(), "{} has no labels", r.frame);
        let scan = r.load(DatasetKind::SemanticKitti).unwrap();
        assert_eq!(scan.len(), want, "frame {}", r.frame);
        let sem = scan.semantic.as_ref().unwrap();
        assert_eq!((sem.len(), scan.instance.as_ref().map(Vec::len)), (want, Some(want)));
        let present: BTreeSet<u32> = sem.iter().copied().collect();
        let unknown: Vec<_> = present.difference(&known).collect();
        assert!(unknown.is_empty(), "frame {}: unknown raw ids {unknown:?}", r.frame);
        let train = map.to_train_slice(sem);
        assert!(train.iter().all(|&t| t <= 19));
        // A street scene: road, building and car are all there.
        for class in [0, 8, 12] {
            assert!(train.contains(&class), "frame {}: no {}", r.frame, map.class_name(class));
        }
        // GT written back as predictions maps to the same training ids.
        let tmp = tempfile::tempdir().unwrap();
        let p = prediction_path(tmp.path(), &r.sequence, &r.frame);
        write_predictions_kitti(&p, &train, map).unwrap();
        let (back, inst) = kitti::read_labels(&p, want).unwrap();
        assert_eq!(map.to_train_slice(&back), train);
        assert!(inst.iter().all(|&i| i == 0));
    }
}

#[test]
fn kitti_unlabeled_scans() {
    let Some(data) = shared_data() else { return };
    for f in ["seq00_000003.bin", "seq00_000004.bin", "seq00_000005.bin"] {
        let p = data.join("kitti-unlabeled").join(f);
        let kind = DatasetKind::guess_from_path(&p);
        assert_eq!(kind, DatasetKind::SemanticKitti);
        let scan = load_scan(kind, &p, None).unwrap();
        assert!((120_000..130_000).contains(&scan.len()), "{f}: {} points", scan.len());
        assert!(scan.semantic.is_none() && scan.instance.is_none());
        let size = std::fs::metadata(&p).unwrap().len() as usize;
        assert_eq!(scan.len() * 16, size);
    }
}

#[test]
fn nuscenes_sample_scan() {
    let Some(data) = shared_data() else { return };
    let p = data.join("nuscenes-sample/n015-2018-07-24-11-22-45+0800__LIDAR_TOP__1532402927647951.pcd.bin");
    let kind = DatasetKind::guess_from_path(&p);
    assert_eq!(kind, DatasetKind::NuScenes);
    assert_eq!(kind.point_dims(), 5);
    let scan = load_scan(kind, &p, None).unwrap();
    assert_eq!(scan.len(), 34_688);
    assert_eq!(scan.extra_names, ["ring"]);
    assert_eq!(scan.extra.len(), 34_688);
    assert!(scan.semantic.is_none() && scan.instance.is_none());
    let rings: BTreeSet<u32> = scan
        .extra
        .iter()
        .map(|&r| {
            assert!(r.fract() == 0.0 && (0.0..=31.0).contains(&r), "ring {r}");
            r as u32
        })
        .collect();
    assert_eq!(rings.len(), 32, "all 32 beams present");

    // Through a scan list (absolute path, outside the list folder) it loads the same.
    let tmp = tempfile::tempdir().unwrap();
    let list = tmp.path().join("one.txt");
    let r = ScanRef { points: p.clone(), labels: None, sequence: String::new(), frame: "tok".into() };
    write_nuscenes_list(&list, std::slice::from_ref(&r)).unwrap();
    let back = read_nuscenes_list(&list).unwrap();
    assert_eq!(back, vec![r]);
    assert_eq!(back[0].load(kind).unwrap(), scan);
}
