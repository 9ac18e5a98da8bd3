//! The optimised operations give byte-identical scans to the straightforward references in
//! `benches/reference` (written from the issue text with per-point `project`, hash maps and
//! linear searches) on real SemanticKITTI scans, for many plans and all nine windows.

use std::path::Path;

use mixing::{
    Direction, FrustumMix, FrustumMixPlan, GridSpec, InstanceCopy, InstanceCopyPlan, LaserMix, LaserMixPlan,
    Mixer, Paste, PolarMix, PolarMixPlan, RangeInterp, Scan, Sector, Transform, Window,
};

#[path = "../benches/reference/mod.rs"]
mod reference;

fn real_pair() -> Option<(Scan, Scan)> {
    let root =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/semantickitti-sample/sequences/00");
    if !root.join("velodyne/000000.bin").is_file() {
        eprintln!("skipping: {} not found (real-data reference checks need ../shared/data)", root.display());
        return None;
    }
    let read = |f: &str| {
        reference::read_kitti(
            &root.join(format!("velodyne/{f}.bin")),
            &root.join(format!("labels/{f}.label")),
        )
    };
    Some((read("000000"), read("000002")))
}

fn bytes(s: &Scan) -> Vec<u8> {
    serde_json::to_vec(s).unwrap()
}

#[test]
fn frustum_mix_matches_reference() {
    let Some((a, b)) = real_pair() else { return };
    for grid in [GridSpec::kitti_frustum(), GridSpec::kitti_range()] {
        for areas in [1, 2, 3, 4, 5, 6, 7] {
            let v = FrustumMixPlan { grid, direction: Direction::Vertical, areas, offset: 0 };
            let ours = FrustumMix::default().apply(&v, &a, &b).unwrap();
            assert_eq!(bytes(&ours), bytes(&reference::frustum_mix(&v, &a, &b)), "vertical {areas}");
            for offset in [0, 1, 255, grid.width - 1] {
                let h = FrustumMixPlan { grid, direction: Direction::Horizontal, areas, offset };
                let ours = FrustumMix::default().apply(&h, &a, &b).unwrap();
                assert_eq!(
                    bytes(&ours),
                    bytes(&reference::frustum_mix(&h, &a, &b)),
                    "horizontal {areas} {offset}"
                );
            }
        }
    }
}

#[test]
fn laser_and_polar_mix_match_reference() {
    let Some((a, b)) = real_pair() else { return };
    for areas in 1..=8 {
        let plan = LaserMixPlan { fov_up_deg: 3.0, fov_down_deg: -25.0, areas };
        let ours = LaserMix::default().apply(&plan, &a, &b).unwrap();
        assert_eq!(bytes(&ours), bytes(&reference::laser_mix(&plan, &a, &b)), "laser_mix {areas}");
    }
    let paste = Paste { classes: reference::KITTI_RAW_PASTE_CLASSES.to_vec(), angles: vec![0.0, 1.3, 3.5] };
    for swap in [None, Some(Sector { start: -2.5, end: 0.64 }), Some(Sector { start: -0.1, end: 3.04 })] {
        for paste in [None, Some(paste.clone())] {
            let plan = PolarMixPlan { swap, paste };
            let ours = PolarMix::default().apply(&plan, &a, &b).unwrap();
            assert_eq!(bytes(&ours), bytes(&reference::polar_mix(&plan, &a, &b)), "{plan:?}");
        }
    }
    let plan = InstanceCopyPlan { classes: reference::KITTI_RAW_COPY_CLASSES.to_vec() };
    let ours = InstanceCopy::default().apply(&plan, &a, &b).unwrap();
    assert_eq!(bytes(&ours), bytes(&reference::instance_copy(&plan, &a, &b)));
    assert!(ours.created_count() > 1000, "the sample holds poles, trunks and signs");
}

#[test]
fn range_interp_matches_reference_for_all_windows() {
    let Some((a, _)) = real_pair() else { return };
    for window in Window::ALL {
        for wrap_columns in [false, true] {
            let plan = RangeInterp { window, ignore_label: 0, wrap_columns, ..Default::default() };
            let ours = RangeInterp::default().apply(&plan, &a).unwrap();
            let theirs = reference::range_interp(&plan, &a);
            assert!(ours.len() > a.len(), "{window} fills something");
            assert_eq!(ours.len(), theirs.len(), "{window} wrap={wrap_columns}: point count");
            assert_eq!(bytes(&ours), bytes(&theirs), "{window} wrap={wrap_columns}");
        }
    }
}

#[test]
fn global_transforms_match_a_homogeneous_matrix() {
    use mixing::{Flip, FlipPlan, Rotate, RotatePlan, Scale, ScalePlan, Translate, TranslatePlan};
    let Some((a, _)) = real_pair() else { return };
    let id = |d: [f64; 3], t: [f64; 3]| {
        [[d[0], 0.0, 0.0, t[0]], [0.0, d[1], 0.0, t[1]], [0.0, 0.0, d[2], t[2]], [0.0, 0.0, 0.0, 1.0]]
    };
    let cases = [
        (Flip::default().apply(&FlipPlan { x: true, y: true }, &a).unwrap(), id([-1.0, -1.0, 1.0], [0.0; 3])),
        (Rotate::default().apply(&RotatePlan { angle: 0.7 }, &a).unwrap(), reference::rotation_z(0.7)),
        (Scale::default().apply(&ScalePlan { factor: 1.03 }, &a).unwrap(), id([1.03; 3], [0.0; 3])),
        (
            Translate::default().apply(&TranslatePlan { offset: [0.1, -0.05, 0.02] }, &a).unwrap(),
            id([1.0; 3], [0.1, -0.05, 0.02]),
        ),
    ];
    for (k, (ours, m)) in cases.iter().enumerate() {
        let theirs = reference::affine(m, &a);
        let close =
            ours.xyzi.iter().zip(&theirs.xyzi).all(|(p, q)| (0..4).all(|c| (p[c] - q[c]).abs() <= 1e-5));
        assert!(close, "case {k}");
        assert_eq!((&ours.semantic, &ours.instance), (&a.semantic, &a.instance));
    }
}

/// The nuScenes sample (x, y, z, intensity, ring per point, no labels): extra channels are
/// averaged like coordinates, and the mixers carry them with their points.
#[test]
fn nuscenes_ring_channel_travels_and_is_interpolated() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(
        "../../shared/data/nuscenes-sample/n015-2018-07-24-11-22-45+0800__LIDAR_TOP__1532402927647951.pcd.bin",
    );
    let Ok(raw) = std::fs::read(&path) else {
        eprintln!("skipping: {} not found", path.display());
        return;
    };
    let f: Vec<f32> = raw.chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().unwrap())).collect();
    let mut scan = Scan::from_xyzi(f.chunks_exact(5).map(|r| [r[0], r[1], r[2], r[3]]).collect());
    scan.extra_names = vec!["ring".into()];
    scan.extra = f.chunks_exact(5).map(|r| r[4]).collect();
    for window in [Window::W1x3, Window::Cross3x3, Window::W5x5] {
        let plan =
            RangeInterp { grid: GridSpec::nuscenes_range(), window, ignore_label: 16, ..Default::default() };
        let ours = RangeInterp::default().apply(&plan, &scan).unwrap();
        assert!(ours.len() > scan.len() && ours.semantic.is_none());
        assert_eq!(
            serde_json::to_vec(&ours).unwrap(),
            serde_json::to_vec(&reference::range_interp(&plan, &scan)).unwrap()
        );
    }
    let mut other = scan.clone();
    other.extra.iter_mut().for_each(|r| *r += 100.0); // tag B's rows
    let plan = FrustumMixPlan {
        grid: GridSpec::nuscenes_frustum(),
        direction: Direction::Vertical,
        areas: 4,
        offset: 0,
    };
    let out = FrustumMix::default().apply(&plan, &scan, &other).unwrap();
    assert_eq!(bytes(&out), bytes(&reference::frustum_mix(&plan, &scan, &other)));
    let from_b = out.extra.iter().filter(|&&r| r >= 100.0).count();
    assert!(from_b > 0 && from_b < out.len(), "both scans contribute rows, rings tagged");
}
