//! Raw dataset label ids ↔ training ids (datasets.md §1.2 SemanticKITTI, §2.3 nuScenes-lidarseg,
//! §3 SemanticPOSS, §4 ScribbleKITTI = SemanticKITTI's map).
//!
//! Training ids are the authors' (FRNet / mmdet3d) convention: classes `0..C`, ignore = `C`
//! (SemanticKITTI 19 → 20 logits, nuScenes 16, POSS 13). Unlike mmdet3d's zero-filled LUT, which
//! turns an unlisted raw id into class 0 (car), an unknown raw id here always maps to ignore
//! (datasets.md §1.2 recommendation; matters for Robo3D's synthetic ids 21/22/23 and 41/42/43).
//! The "SK-API space" (0 = ignore, 1..=C) is SK-API's `lm`, POSS-API's `lm` and the nuScenes
//! devkit's 16-class index all at once: `sk = train + 1`.

use super::label_tables;

/// One raw id of a dataset's annotation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RawLabel {
    /// The id stored in label files (SemanticKITTI: the low 16 bits of the `.label` value).
    pub raw: u32,
    /// Official name from the dataset's yaml / devkit.
    pub name: &'static str,
    /// Training id, or `None` where the dataset ignores this raw id.
    pub train: Option<u8>,
}

/// One training class.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ClassInfo {
    /// Official class name (SK-API names, not mmdet3d's 'trunck'/'terrian').
    pub name: &'static str,
    /// The raw id predictions are written as (`learning_map_inv`).
    pub raw: u32,
    /// Display colour, RGB.
    pub rgb: [u8; 3],
}

/// A dataset's label map: forward LUT, inverse map, names and colours from one const table.
#[derive(Debug)]
pub struct LabelMap {
    name: &'static str,
    raws: &'static [RawLabel],
    classes: &'static [ClassInfo],
    /// raw → train, indexed by raw id; ids past its end are unknown and map to ignore.
    lut: &'static [u8],
    /// The dataset's "unlabeled" raw id, which the ignore index is written back as.
    unlabeled_raw: u32,
}

/// Name [`LabelMap::class_name`] gives the ignore index.
const IGNORE_NAME: &str = "ignore";

impl LabelMap {
    /// Assembles a map from the tables in `label_tables` (const, so maps can be statics).
    pub(crate) const fn from_tables(
        name: &'static str,
        raws: &'static [RawLabel],
        classes: &'static [ClassInfo],
        lut: &'static [u8],
        unlabeled_raw: u32,
    ) -> Self {
        Self { name, raws, classes, lut, unlabeled_raw }
    }

    /// SemanticKITTI's map (raw 0..259 → 19 classes); ScribbleKITTI uses it too.
    pub fn semantic_kitti() -> &'static LabelMap {
        &label_tables::SEMANTIC_KITTI
    }

    /// SemanticPOSS' map (raw 0..22 → 13 classes).
    pub fn semantic_poss() -> &'static LabelMap {
        &label_tables::SEMANTIC_POSS
    }

    /// nuScenes-lidarseg's map (32 fine ids → 16 challenge classes).
    pub fn nuscenes() -> &'static LabelMap {
        &label_tables::NUSCENES
    }

    /// The dataset this map belongs to ("semantickitti", "semanticposs", "nuscenes").
    pub fn name(&self) -> &'static str {
        self.name
    }

    /// Number of real classes C; a model has C + 1 logits (the last is ignore).
    pub fn num_classes(&self) -> usize {
        self.classes.len()
    }

    /// The ignore training id, equal to C.
    pub fn ignore_index(&self) -> u32 {
        self.classes.len() as u32
    }

    /// Raw id → training id. Unknown raw ids map to ignore, never to a real class.
    pub fn to_train(&self, raw: u32) -> u32 {
        match self.lut.get(raw as usize) {
            Some(&t) => t as u32,
            None => self.ignore_index(),
        }
    }

    /// [`Self::to_train`] over a whole label array.
    pub fn to_train_slice(&self, raw: &[u32]) -> Vec<u32> {
        raw.iter().map(|&r| self.to_train(r)).collect()
    }

    /// Training id → raw id (`learning_map_inv`). Ignore, and any id ≥ C, give the dataset's
    /// unlabeled raw id 0; writers that must not hide a bad id check [`Self::is_valid_train`].
    pub fn to_raw(&self, train: u32) -> u32 {
        self.classes.get(train as usize).map_or(self.unlabeled_raw, |c| c.raw)
    }

    /// Whether `train` is a class or the ignore index (0..=C).
    pub fn is_valid_train(&self, train: u32) -> bool {
        train <= self.ignore_index()
    }

    /// Training id → SK-API space (0 = ignore, 1..=C): SK-API / POSS-API `lm`, nuScenes devkit
    /// index. Ids > C are invalid and also give 0.
    pub fn to_sk_api(&self, train: u32) -> u32 {
        if train < self.ignore_index() {
            train + 1
        } else {
            0
        }
    }

    /// SK-API space → training id: 0 and ids > C give ignore.
    pub fn from_sk_api(&self, sk: u32) -> u32 {
        if sk == 0 || sk > self.ignore_index() {
            self.ignore_index()
        } else {
            sk - 1
        }
    }

    /// The name of every training class, in id order (a report's column heads).
    pub fn class_names(&self) -> Vec<&'static str> {
        (0..self.num_classes() as u32).map(|c| self.class_name(c)).collect()
    }

    /// Official class name of a training id; "ignore" for the ignore index, "invalid" beyond.
    pub fn class_name(&self, train: u32) -> &'static str {
        match self.classes.get(train as usize) {
            Some(c) => c.name,
            None if train == self.ignore_index() => IGNORE_NAME,
            None => "invalid",
        }
    }

    /// Official name of a raw id, `None` for an id the dataset does not define.
    pub fn raw_name(&self, raw: u32) -> Option<&'static str> {
        self.raws.iter().find(|r| r.raw == raw).map(|r| r.name)
    }

    /// Display colour (RGB) of a training id; black for ignore and invalid ids.
    pub fn color_rgb(&self, train: u32) -> [u8; 3] {
        self.classes.get(train as usize).map_or([0, 0, 0], |c| c.rgb)
    }

    /// Every raw id the dataset defines, ascending.
    pub fn raw_ids(&self) -> impl Iterator<Item = u32> + '_ {
        self.raws.iter().map(|r| r.raw)
    }

    /// The raw-id table rows (raw id, name, training id).
    pub fn raw_labels(&self) -> &'static [RawLabel] {
        self.raws
    }

    /// The class table rows (name, inverse raw id, colour), indexed by training id.
    pub fn classes(&self) -> &'static [ClassInfo] {
        self.classes
    }
}

#[cfg(test)]
#[path = "label_map_tests.rs"]
mod tests;
