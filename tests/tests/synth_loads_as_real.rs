//! The synthetic benchmark reads through the same loaders as the real datasets: its full
//! labels as SemanticKITTI, its scribbles as ScribbleKITTI, its raw ids through the label map.

use frnet::data::{list_kitti_layout, DatasetKind, LabelMap};
use frnet::synth::{read_synth_info, write_dataset, Profile, SynthConfig};

#[test]
fn scribble_dataset_lists_and_loads_like_scribblekitti() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = SynthConfig {
        profile: Profile::Kitti64,
        scans_per_sequence: 2,
        seed: 5,
        scribble: true,
        ..Default::default()
    };
    write_dataset(&cfg, dir.path(), &mut |_, _| {}).unwrap();
    let info = read_synth_info(dir.path()).unwrap();
    assert_eq!(info.config(), cfg);
    assert!(info.complete);

    let full = list_kitti_layout(dir.path(), &info.sequences, "labels").unwrap();
    let weak = list_kitti_layout(
        dir.path(),
        &info.sequences,
        DatasetKind::ScribbleKitti.label_dir(frnet::data::Split::Train),
    )
    .unwrap();
    assert_eq!(full.len(), 2);
    assert_eq!(weak.len(), 2);
    let map = LabelMap::semantic_kitti();
    for (f, w) in full.iter().zip(&weak) {
        assert_eq!(f.points, w.points);
        let a = f.load(DatasetKind::SemanticKitti).unwrap();
        let b = w.load(DatasetKind::ScribbleKitti).unwrap();
        let (ta, tb) = (
            map.to_train_slice(a.semantic.as_ref().unwrap()),
            map.to_train_slice(b.semantic.as_ref().unwrap()),
        );
        // Full labels: every point has a real class; scribbles: ~8 % labelled, each equal to the full label.
        assert!(ta.iter().all(|&t| t < map.ignore_index()));
        let labelled: Vec<usize> = (0..tb.len()).filter(|&i| tb[i] != map.ignore_index()).collect();
        let frac = labelled.len() as f64 / tb.len() as f64;
        assert!((0.04..=0.14).contains(&frac), "scribbles label {frac:.3} of points");
        assert!(labelled.iter().all(|&i| ta[i] == tb[i]));
        // The sensor frame and grid the info file names give the occupancy of a real scan.
        let grid = info.grid().unwrap();
        let st = grid.stats(&grid.project_scan(&a));
        assert!((0.70..=0.85).contains(&st.points_lost_range_image), "{st:?}");
    }
}
