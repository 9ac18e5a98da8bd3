//! The label tables of SemanticKITTI (datasets.md §1.2), nuScenes-lidarseg (§2.3) and
//! SemanticPOSS (§3), written once as const arrays; [`super::label_map::LabelMap`] is built
//! from them and every lookup (forward LUT, inverse map, names, colours) derives from here.
//!
//! Training ids follow the authors' (FRNet / mmdet3d) convention: classes 0..C-1, ignore = C.
//! Colours are stored as RGB; where the upstream yaml gives BGR the row is written with
//! [`bgr`] so the numbers read exactly as in the yaml / datasets.md.

use super::label_map::{ClassInfo, LabelMap, RawLabel};

/// A raw id that trains as class `train`.
const fn cls(raw: u32, name: &'static str, train: u8) -> RawLabel {
    RawLabel { raw, name, train: Some(train) }
}

/// A raw id that is ignored in training and evaluation.
const fn ign(raw: u32, name: &'static str) -> RawLabel {
    RawLabel { raw, name, train: None }
}

/// A training class: official name, learning_map_inv raw id, RGB colour.
const fn class(name: &'static str, raw: u32, rgb: [u8; 3]) -> ClassInfo {
    ClassInfo { name, raw, rgb }
}

/// Converts an upstream BGR triple (SK-API / POSS-API `color_map`) to RGB.
const fn bgr(b: u8, g: u8, r: u8) -> [u8; 3] {
    [r, g, b]
}

/// Forward lookup table raw → train id; ids absent from `raws` map to `ignore`.
///
/// Const-evaluated, so a raw id listed twice or beyond `N` fails the build, not a test.
const fn build_lut<const N: usize>(raws: &[RawLabel], ignore: u8) -> [u8; N] {
    let mut lut = [ignore; N];
    let mut seen = [false; N];
    let mut i = 0;
    while i < raws.len() {
        let r = raws[i];
        assert!(!seen[r.raw as usize], "raw id listed twice");
        seen[r.raw as usize] = true;
        lut[r.raw as usize] = match r.train {
            Some(t) => t,
            None => ignore,
        };
        i += 1;
    }
    lut
}

// ---- SemanticKITTI (SK-API config/semantic-kitti.yaml; datasets.md §1.2) ----------------------

/// All 34 raw ids; the `train` column is the table's `mm` (= lm − 1).
const SK_RAW: [RawLabel; 34] = [
    ign(0, "unlabeled"),
    ign(1, "outlier"),
    cls(10, "car", 0),
    cls(11, "bicycle", 1),
    cls(13, "bus", 4),
    cls(15, "motorcycle", 2),
    cls(16, "on-rails", 4),
    cls(18, "truck", 3),
    cls(20, "other-vehicle", 4),
    cls(30, "person", 5),
    cls(31, "bicyclist", 6),
    cls(32, "motorcyclist", 7),
    cls(40, "road", 8),
    cls(44, "parking", 9),
    cls(48, "sidewalk", 10),
    cls(49, "other-ground", 11),
    cls(50, "building", 12),
    cls(51, "fence", 13),
    ign(52, "other-structure"),
    cls(60, "lane-marking", 8),
    cls(70, "vegetation", 14),
    cls(71, "trunk", 15),
    cls(72, "terrain", 16),
    cls(80, "pole", 17),
    cls(81, "traffic-sign", 18),
    ign(99, "other-object"),
    cls(252, "moving-car", 0),
    cls(253, "moving-bicyclist", 6),
    cls(254, "moving-person", 5),
    cls(255, "moving-motorcyclist", 7),
    cls(256, "moving-on-rails", 4),
    cls(257, "moving-bus", 4),
    cls(258, "moving-truck", 3),
    cls(259, "moving-other-vehicle", 4),
];

/// The 19 classes with their learning_map_inv raw id; colour = that raw id's `color_map`.
const SK_CLASSES: [ClassInfo; 19] = [
    class("car", 10, bgr(245, 150, 100)),
    class("bicycle", 11, bgr(245, 230, 100)),
    class("motorcycle", 15, bgr(150, 60, 30)),
    class("truck", 18, bgr(180, 30, 80)),
    class("other-vehicle", 20, bgr(255, 0, 0)),
    class("person", 30, bgr(30, 30, 255)),
    class("bicyclist", 31, bgr(200, 40, 255)),
    class("motorcyclist", 32, bgr(90, 30, 150)),
    class("road", 40, bgr(255, 0, 255)),
    class("parking", 44, bgr(255, 150, 255)),
    class("sidewalk", 48, bgr(75, 0, 75)),
    class("other-ground", 49, bgr(75, 0, 175)),
    class("building", 50, bgr(0, 200, 255)),
    class("fence", 51, bgr(50, 120, 255)),
    class("vegetation", 70, bgr(0, 175, 0)),
    class("trunk", 71, bgr(0, 60, 135)),
    class("terrain", 72, bgr(80, 240, 150)),
    class("pole", 80, bgr(150, 240, 255)),
    class("traffic-sign", 81, bgr(0, 0, 255)),
];

const SK_LUT: [u8; 260] = build_lut(&SK_RAW, 19);

/// SemanticKITTI (and ScribbleKITTI, which shares its ids): 19 classes, ignore = 19.
pub static SEMANTIC_KITTI: LabelMap =
    LabelMap::from_tables("semantickitti", &SK_RAW, &SK_CLASSES, &SK_LUT, 0);

// ---- SemanticPOSS (POSS-API config/semantic-poss.yaml + CENet's raw 1; datasets.md §3) --------

/// Raw ids 0..22; 2 and 3 are unused upstream and so map to ignore as unknown ids.
const POSS_RAW: [RawLabel; 21] = [
    ign(0, "unlabeled"),
    ign(1, "not know"),
    cls(4, "1 person", 0),
    cls(5, "2+ person", 0),
    cls(6, "rider", 1),
    cls(7, "car", 2),
    cls(8, "trunk", 3),
    cls(9, "plants", 4),
    cls(10, "traffic sign 1", 5),
    cls(11, "traffic sign 2", 5),
    cls(12, "traffic sign 3", 5),
    cls(13, "pole", 6),
    cls(14, "trashcan", 7),
    cls(15, "building", 8),
    cls(16, "cone/stone", 9),
    cls(17, "fence", 10),
    ign(18, "wrong label 1"),
    ign(19, "wrong label 2"),
    ign(20, "wrong label 3"),
    cls(21, "bike", 11),
    cls(22, "ground", 12),
];

const POSS_CLASSES: [ClassInfo; 13] = [
    class("person", 4, bgr(30, 30, 255)),
    class("rider", 6, bgr(200, 40, 255)),
    class("car", 7, bgr(245, 150, 100)),
    class("trunk", 8, bgr(0, 60, 135)),
    class("plants", 9, bgr(0, 175, 0)),
    class("traffic-sign", 10, bgr(0, 0, 255)),
    class("pole", 13, bgr(150, 240, 255)),
    class("trashcan", 14, bgr(0, 255, 125)),
    class("building", 15, bgr(0, 200, 255)),
    class("cone/stone", 16, bgr(255, 255, 50)),
    class("fence", 17, bgr(50, 120, 255)),
    class("bike", 21, bgr(245, 230, 100)),
    class("ground", 22, bgr(128, 128, 128)),
];

const POSS_LUT: [u8; 23] = build_lut(&POSS_RAW, 13);

/// SemanticPOSS: 13 classes, ignore = 13.
pub static SEMANTIC_POSS: LabelMap =
    LabelMap::from_tables("semanticposs", &POSS_RAW, &POSS_CLASSES, &POSS_LUT, 0);

// ---- nuScenes-lidarseg (devkit LidarsegClassMapper; datasets.md §2.3) -------------------------

/// The 32 fine ids as FRNet / Cylinder3D / Robo3D use them (25 = flat.other, 30 = vegetation).
const NUS_RAW: [RawLabel; 32] = [
    ign(0, "noise"),
    ign(1, "animal"),
    cls(2, "human.pedestrian.adult", 6),
    cls(3, "human.pedestrian.child", 6),
    cls(4, "human.pedestrian.construction_worker", 6),
    ign(5, "human.pedestrian.personal_mobility"),
    cls(6, "human.pedestrian.police_officer", 6),
    ign(7, "human.pedestrian.stroller"),
    ign(8, "human.pedestrian.wheelchair"),
    cls(9, "movable_object.barrier", 0),
    ign(10, "movable_object.debris"),
    ign(11, "movable_object.pushable_pullable"),
    cls(12, "movable_object.trafficcone", 7),
    ign(13, "static_object.bicycle_rack"),
    cls(14, "vehicle.bicycle", 1),
    cls(15, "vehicle.bus.bendy", 2),
    cls(16, "vehicle.bus.rigid", 2),
    cls(17, "vehicle.car", 3),
    cls(18, "vehicle.construction", 4),
    ign(19, "vehicle.emergency.ambulance"),
    ign(20, "vehicle.emergency.police"),
    cls(21, "vehicle.motorcycle", 5),
    cls(22, "vehicle.trailer", 8),
    cls(23, "vehicle.truck", 9),
    cls(24, "flat.driveable_surface", 10),
    cls(25, "flat.other", 11),
    cls(26, "flat.sidewalk", 12),
    cls(27, "flat.terrain", 13),
    cls(28, "static.manmade", 14),
    ign(29, "static.other"),
    cls(30, "static.vegetation", 15),
    ign(31, "vehicle.ego"),
];

/// The 16 challenge classes. The devkit has no inverse map; the raw id here is a representative
/// fine class (bus → rigid, pedestrian → adult), used only for visualising in raw ids.
/// Colours: devkit `get_coarse2color`, already RGB.
const NUS_CLASSES: [ClassInfo; 16] = [
    class("barrier", 9, [112, 128, 144]),
    class("bicycle", 14, [220, 20, 60]),
    class("bus", 16, [255, 127, 80]),
    class("car", 17, [255, 158, 0]),
    class("construction_vehicle", 18, [233, 150, 70]),
    class("motorcycle", 21, [255, 61, 99]),
    class("pedestrian", 2, [0, 0, 230]),
    class("traffic_cone", 12, [47, 79, 79]),
    class("trailer", 22, [255, 140, 0]),
    class("truck", 23, [255, 99, 71]),
    class("driveable_surface", 24, [0, 207, 191]),
    class("other_flat", 25, [175, 0, 75]),
    class("sidewalk", 26, [75, 0, 75]),
    class("terrain", 27, [112, 180, 60]),
    class("manmade", 28, [222, 184, 135]),
    class("vegetation", 30, [0, 175, 0]),
];

const NUS_LUT: [u8; 32] = build_lut(&NUS_RAW, 16);

/// nuScenes-lidarseg: 16 classes, ignore = 16 (devkit index = train id + 1).
pub static NUSCENES: LabelMap = LabelMap::from_tables("nuscenes", &NUS_RAW, &NUS_CLASSES, &NUS_LUT, 0);
