//! Dataset I/O: the four benchmarks of the FRNet paper and their label maps (datasets.md §1–4).
//!
//! - [`kitti`]: `.bin` / `.label` files; [`kitti_layout`]: `sequences/SS/...` listing, splits'
//!   folders and SK-API prediction files; [`poss`]: SemanticPOSS `.tag` files.
//! - [`nuscenes`]: `.pcd.bin` points, lidarseg labels and devkit result files;
//!   [`nuscenes_list`]: scan lists, built once from the devkit's JSON tables.
//! - [`LabelMap`]: raw ids ↔ training ids (classes `0..C`, ignore = `C`, as FRNet / mmdet3d).
//! - [`DatasetKind`] and [`load_scan`]: one entry point per benchmark, returning raw label ids.
//! - [`DatasetProfile`]: what the augmentation presets need per dataset (sensor, grids, ignore
//!   id, class lists), also for a synthetic sensor written in the KITTI layout.
//!
//! Bad-input policy: no reader panics; each failure is one [`DataError`] line naming the file and
//! the cause (size not a multiple of the record, empty file, label count ≠ point count, missing
//! path, malformed table or list line). Points with NaN / Inf in any channel are **rejected, not
//! dropped** ("point 17 has a non-finite value (NaN) in channel z"): a prediction file must hold
//! one label per input point, so silently removing points would misalign it with the scan.

pub mod dataset;
mod error;
pub mod io;
pub mod kitti;
pub mod kitti_layout;
pub mod label_map;
mod label_tables;
pub mod nuscenes;
pub mod nuscenes_list;
pub mod poss;
pub mod profile;

#[cfg(test)]
mod bad_input_tests;
#[cfg(test)]
mod real_data_tests;

pub use dataset::{load_scan, DatasetKind, ScanRef, Split};
pub use error::{DataError, DataResult};
pub use kitti_layout::{list_kitti_layout, prediction_path, write_predictions_kitti};
pub use label_map::{ClassInfo, LabelMap, RawLabel};
pub use nuscenes::{
    nuscenes_prediction_path, read_nuscenes_labels, read_nuscenes_points, write_nuscenes_labels,
    write_nuscenes_points, write_predictions_nuscenes,
};
pub use nuscenes_list::{nuscenes_list_from_tables, read_nuscenes_list, write_nuscenes_list};
pub use poss::{read_poss_tag, tag_pixels};
pub use profile::DatasetProfile;
