//! Tests of the label maps against the tables of datasets.md §1.2, §2.3, §3 (copied here as
//! literals, so the const tables are checked against an independent transcription) and against
//! the real `semantic-kitti.yaml` in `../shared/data` when it is present.

use super::*;
use crate::data::real_data_tests::shared_data;
use std::collections::BTreeMap;

/// datasets.md §1.2: (raw, name, lm, mm, BGR).
const SK_TABLE: [(u32, &str, u32, u32, [u8; 3]); 34] = [
    (0, "unlabeled", 0, 19, [0, 0, 0]),
    (1, "outlier", 0, 19, [0, 0, 255]),
    (10, "car", 1, 0, [245, 150, 100]),
    (11, "bicycle", 2, 1, [245, 230, 100]),
    (13, "bus", 5, 4, [250, 80, 100]),
    (15, "motorcycle", 3, 2, [150, 60, 30]),
    (16, "on-rails", 5, 4, [255, 0, 0]),
    (18, "truck", 4, 3, [180, 30, 80]),
    (20, "other-vehicle", 5, 4, [255, 0, 0]),
    (30, "person", 6, 5, [30, 30, 255]),
    (31, "bicyclist", 7, 6, [200, 40, 255]),
    (32, "motorcyclist", 8, 7, [90, 30, 150]),
    (40, "road", 9, 8, [255, 0, 255]),
    (44, "parking", 10, 9, [255, 150, 255]),
    (48, "sidewalk", 11, 10, [75, 0, 75]),
    (49, "other-ground", 12, 11, [75, 0, 175]),
    (50, "building", 13, 12, [0, 200, 255]),
    (51, "fence", 14, 13, [50, 120, 255]),
    (52, "other-structure", 0, 19, [0, 150, 255]),
    (60, "lane-marking", 9, 8, [170, 255, 150]),
    (70, "vegetation", 15, 14, [0, 175, 0]),
    (71, "trunk", 16, 15, [0, 60, 135]),
    (72, "terrain", 17, 16, [80, 240, 150]),
    (80, "pole", 18, 17, [150, 240, 255]),
    (81, "traffic-sign", 19, 18, [0, 0, 255]),
    (99, "other-object", 0, 19, [255, 255, 50]),
    (252, "moving-car", 1, 0, [245, 150, 100]),
    (253, "moving-bicyclist", 7, 6, [200, 40, 255]),
    (254, "moving-person", 6, 5, [30, 30, 255]),
    (255, "moving-motorcyclist", 8, 7, [90, 30, 150]),
    (256, "moving-on-rails", 5, 4, [255, 0, 0]),
    (257, "moving-bus", 5, 4, [250, 80, 100]),
    (258, "moving-truck", 4, 3, [180, 30, 80]),
    (259, "moving-other-vehicle", 5, 4, [255, 0, 0]),
];

const SK_INV: [u32; 20] = [0, 10, 11, 15, 18, 20, 30, 31, 32, 40, 44, 48, 49, 50, 51, 70, 71, 72, 80, 81];

const SK_NAMES: [&str; 19] = [
    "car",
    "bicycle",
    "motorcycle",
    "truck",
    "other-vehicle",
    "person",
    "bicyclist",
    "motorcyclist",
    "road",
    "parking",
    "sidewalk",
    "other-ground",
    "building",
    "fence",
    "vegetation",
    "trunk",
    "terrain",
    "pole",
    "traffic-sign",
];

/// datasets.md §2.3: (raw, dk); fr = dk − 1, and dk 0 → fr 16.
const NUS_TABLE: [(u32, u32); 32] = [
    (0, 0),
    (1, 0),
    (2, 7),
    (3, 7),
    (4, 7),
    (5, 0),
    (6, 7),
    (7, 0),
    (8, 0),
    (9, 1),
    (10, 0),
    (11, 0),
    (12, 8),
    (13, 0),
    (14, 2),
    (15, 3),
    (16, 3),
    (17, 4),
    (18, 5),
    (19, 0),
    (20, 0),
    (21, 6),
    (22, 9),
    (23, 10),
    (24, 11),
    (25, 12),
    (26, 13),
    (27, 14),
    (28, 15),
    (29, 0),
    (30, 16),
    (31, 0),
];

/// datasets.md §3: (raw, lm, BGR of the raw id).
const POSS_TABLE: [(u32, u32, [u8; 3]); 20] = [
    (0, 0, [0, 0, 0]),
    (4, 1, [30, 30, 255]),
    (5, 1, [30, 30, 255]),
    (6, 2, [200, 40, 255]),
    (7, 3, [245, 150, 100]),
    (8, 4, [0, 60, 135]),
    (9, 5, [0, 175, 0]),
    (10, 6, [0, 0, 255]),
    (11, 6, [0, 0, 255]),
    (12, 6, [0, 0, 255]),
    (13, 7, [150, 240, 255]),
    (14, 8, [0, 255, 125]),
    (15, 9, [0, 200, 255]),
    (16, 10, [255, 255, 50]),
    (17, 11, [50, 120, 255]),
    (18, 0, [0, 0, 0]),
    (19, 0, [0, 0, 0]),
    (20, 0, [0, 0, 0]),
    (21, 12, [245, 230, 100]),
    (22, 13, [128, 128, 128]),
];

const POSS_INV: [u32; 14] = [0, 4, 6, 7, 8, 9, 10, 13, 14, 15, 16, 17, 21, 22];

fn rev(c: [u8; 3]) -> [u8; 3] {
    [c[2], c[1], c[0]]
}

fn maps() -> [&'static LabelMap; 3] {
    [LabelMap::semantic_kitti(), LabelMap::semantic_poss(), LabelMap::nuscenes()]
}

#[test]
fn semantic_kitti_every_row_of_the_table() {
    let m = LabelMap::semantic_kitti();
    assert_eq!((m.num_classes(), m.ignore_index()), (19, 19));
    for (raw, name, lm, mm, bgr) in SK_TABLE {
        assert_eq!(m.to_train(raw), mm, "raw {raw} ({name})");
        assert_eq!(m.to_sk_api(m.to_train(raw)), lm, "raw {raw} ({name}) lm");
        assert_eq!(m.raw_name(raw), Some(name));
        // The class colour is the colour of its learning_map_inv raw id.
        if mm < 19 && SK_INV[lm as usize] == raw {
            assert_eq!(m.color_rgb(mm), rev(bgr), "{name}");
        }
    }
    assert_eq!(m.raw_ids().collect::<Vec<_>>(), SK_TABLE.map(|r| r.0).to_vec());
    for (lm, &raw) in SK_INV.iter().enumerate() {
        assert_eq!(m.to_raw(m.from_sk_api(lm as u32)), raw, "learning_map_inv {lm}");
    }
    for (t, name) in SK_NAMES.iter().enumerate() {
        assert_eq!(m.class_name(t as u32), *name);
    }
    // Folds the brief calls out: moving → static, lane-marking → road, junk → ignore.
    assert_eq!(m.to_train(252), m.to_train(10));
    assert_eq!(m.to_train(60), m.to_train(40));
    for raw in [1, 52, 99] {
        assert_eq!(m.to_train(raw), 19);
    }
    assert_eq!(m.color_rgb(0), [100, 150, 245]); // car, BGR 245,150,100
    assert_eq!(m.class_name(19), "ignore");
    assert_eq!(m.class_name(20), "invalid");
}

#[test]
fn unknown_raw_ids_map_to_ignore() {
    for m in maps() {
        for raw in [21, 22, 23, 41, 42, 43, 300, 65535, 65536, u32::MAX] {
            if m.raw_name(raw).is_none() {
                assert_eq!(m.to_train(raw), m.ignore_index(), "{} raw {raw}", m.name());
            }
        }
    }
    let sk = LabelMap::semantic_kitti();
    assert_eq!(sk.to_train_slice(&[21, 22, 23, 300, 65535, 10]), vec![19, 19, 19, 19, 19, 0]);
    let poss = LabelMap::semantic_poss();
    assert_eq!(poss.to_train_slice(&[2, 3, 23, 99]), vec![13; 4]);
    let nus = LabelMap::nuscenes();
    assert_eq!(nus.to_train_slice(&[32, 41, 42, 43, 255]), vec![16; 5]);
}

#[test]
fn inverse_map_round_trips_for_every_class() {
    for m in maps() {
        for t in 0..m.num_classes() as u32 {
            assert_eq!(m.to_train(m.to_raw(t)), t, "{} class {t}", m.name());
            assert_eq!(m.from_sk_api(m.to_sk_api(t)), t);
            assert_ne!(m.color_rgb(t), [0, 0, 0], "{} class {t} has no colour", m.name());
            assert!(m.raw_name(m.to_raw(t)).is_some());
        }
        let ig = m.ignore_index();
        assert_eq!((m.to_raw(ig), m.to_sk_api(ig), m.from_sk_api(0)), (0, 0, ig));
        assert_eq!((m.to_raw(ig + 7), m.to_sk_api(ig + 7), m.from_sk_api(ig + 1)), (0, 0, ig));
        assert!(m.is_valid_train(ig) && !m.is_valid_train(ig + 1));
        // Raw ids are listed ascending and each trains as a class, or ignore.
        let ids: Vec<u32> = m.raw_ids().collect();
        assert!(ids.windows(2).all(|w| w[0] < w[1]), "{}", m.name());
        assert!(ids.iter().all(|&r| m.to_train(r) <= ig));
    }
}

#[test]
fn nuscenes_every_row_of_the_table() {
    let m = LabelMap::nuscenes();
    assert_eq!((m.num_classes(), m.ignore_index()), (16, 16));
    for (raw, dk) in NUS_TABLE {
        let fr = if dk == 0 { 16 } else { dk - 1 };
        assert_eq!(m.to_train(raw), fr, "raw {raw} ({:?})", m.raw_name(raw));
        assert_eq!(m.to_sk_api(fr), dk);
    }
    assert_eq!(m.raw_ids().count(), 32);
    assert_eq!(m.raw_name(25), Some("flat.other"));
    assert_eq!(m.raw_name(30), Some("static.vegetation"));
    let names = [
        "barrier",
        "bicycle",
        "bus",
        "car",
        "construction_vehicle",
        "motorcycle",
        "pedestrian",
        "traffic_cone",
        "trailer",
        "truck",
        "driveable_surface",
        "other_flat",
        "sidewalk",
        "terrain",
        "manmade",
        "vegetation",
    ];
    for (t, n) in names.iter().enumerate() {
        assert_eq!(m.class_name(t as u32), *n);
    }
    assert_eq!(m.color_rgb(3), [255, 158, 0]); // devkit: car = orange
}

#[test]
fn semantic_poss_every_row_of_the_table() {
    let m = LabelMap::semantic_poss();
    assert_eq!((m.num_classes(), m.ignore_index()), (13, 13));
    for (raw, lm, bgr) in POSS_TABLE {
        assert_eq!(m.to_sk_api(m.to_train(raw)), lm, "raw {raw}");
        if lm > 0 && POSS_INV[lm as usize] == raw {
            assert_eq!(m.color_rgb(lm - 1), rev(bgr));
        }
    }
    assert_eq!(m.to_train(1), 13, "CENet's raw 1 'not know' is ignored");
    for (lm, &raw) in POSS_INV.iter().enumerate() {
        assert_eq!(m.to_raw(m.from_sk_api(lm as u32)), raw);
    }
    assert_eq!(m.class_name(3), "trunk"); // the yaml comment says "truck"; it is trunk
    assert_eq!(m.class_name(12), "ground");
}

/// `key: value  # comment` lines of a top-level yaml section, as strings.
fn yaml_section(text: &str, section: &str) -> BTreeMap<u32, String> {
    let mut out = BTreeMap::new();
    let mut inside = false;
    for line in text.lines() {
        let body = line.split('#').next().unwrap_or("");
        if !line.starts_with(' ') && !line.trim().is_empty() {
            inside = body.trim() == format!("{section}:");
            continue;
        }
        if let (true, Some((k, v))) = (inside, body.split_once(':')) {
            if let Ok(k) = k.trim().parse() {
                out.insert(k, v.trim().trim_matches('"').to_string());
            }
        }
    }
    out
}

#[test]
fn semantic_kitti_matches_the_real_yaml() {
    let Some(data) = shared_data() else { return };
    let path = data.join("semantickitti-sample/semantic-kitti.yaml");
    let text = std::fs::read_to_string(&path).unwrap();
    let m = LabelMap::semantic_kitti();
    let learning_map = yaml_section(&text, "learning_map");
    assert_eq!(learning_map.len(), 34);
    assert_eq!(learning_map.keys().copied().collect::<Vec<_>>(), m.raw_ids().collect::<Vec<_>>());
    for (&raw, lm) in &learning_map {
        assert_eq!(m.to_sk_api(m.to_train(raw)), lm.parse::<u32>().unwrap(), "raw {raw}");
    }
    let inv = yaml_section(&text, "learning_map_inv");
    assert_eq!(inv.len(), 20);
    for (&lm, raw) in &inv {
        assert_eq!(m.to_raw(m.from_sk_api(lm)), raw.parse::<u32>().unwrap(), "lm {lm}");
    }
    for (&raw, name) in &yaml_section(&text, "labels") {
        assert_eq!(m.raw_name(raw), Some(name.as_str()));
    }
    let colors = yaml_section(&text, "color_map");
    for t in 0..19 {
        let c: Vec<u8> = colors[&m.to_raw(t)]
            .trim_matches(|c| c == '[' || c == ']')
            .split(',')
            .map(|v| v.trim().parse().unwrap())
            .collect();
        assert_eq!(m.color_rgb(t), [c[2], c[1], c[0]], "class {t}");
    }
}

#[test]
fn robo3ds_corruption_labels_train_as_ignore() {
    use mixing::corrupt::{Corruption, Robo3dSet};
    for (set, map) in
        [(Robo3dSet::Semantickitti, LabelMap::semantic_kitti()), (Robo3dSet::Nuscenes, LabelMap::nuscenes())]
    {
        for c in [Corruption::Fog, Corruption::Snow, Corruption::Crosstalk] {
            let raw = set.noise_label(c);
            assert_eq!(map.to_train(raw), map.ignore_index(), "{} raw {raw}", map.name());
        }
        // Every vehicle group incomplete echo thins is one training class.
        for group in set.vehicle_classes() {
            let t = map.to_train(group[0]);
            assert!(t < map.ignore_index() && group.iter().all(|&r| map.to_train(r) == t), "{group:?}");
        }
    }
    assert_eq!(Robo3dSet::Nuscenes.noise_label(Corruption::Crosstalk), 43);
}
