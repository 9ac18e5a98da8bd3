//! The SemanticKITTI folder layout shared by SemanticKITTI, ScribbleKITTI, SemanticPOSS and the
//! synthetic benchmark: listing `sequences/SS/velodyne/*.bin` with their labels, and writing
//! `sequences/SS/predictions/NNNNNN.label` in raw ids (datasets.md §1.1, §3, §4).

use std::fs;
use std::path::{Path, PathBuf};

use super::dataset::ScanRef;
use super::error::{DataError, DataResult};
use super::kitti;
use super::label_map::LabelMap;

/// Lists every `root/sequences/SS/velodyne/*.bin` of `sequences`, sorted by sequence (in the
/// order given) then frame, pairing `root/sequences/SS/<label_dir>/NNNNNN.label` when it exists.
///
/// A sequence without a `velodyne/` folder, or with no `.bin` in it, is an error naming the
/// folder: a typo in a root or split should not silently yield an empty dataset.
pub fn list_kitti_layout(
    root: &Path,
    sequences: &[impl AsRef<str>],
    label_dir: &str,
) -> DataResult<Vec<ScanRef>> {
    let mut out = Vec::new();
    for seq in sequences {
        let seq = seq.as_ref();
        let seq_dir = root.join("sequences").join(seq);
        let velodyne = seq_dir.join("velodyne");
        if !velodyne.is_dir() {
            return Err(DataError::format(
                &velodyne,
                format!("folder not found (sequence {seq} needs sequences/{seq}/velodyne/*.bin)"),
            ));
        }
        let mut frames = Vec::new();
        for entry in fs::read_dir(&velodyne).map_err(|e| DataError::io(&velodyne, e))? {
            let path = entry.map_err(|e| DataError::io(&velodyne, e))?.path();
            if path.extension().is_some_and(|e| e == "bin") && path.is_file() {
                if let Some(stem) = path.file_stem().and_then(|s| s.to_str()) {
                    frames.push((stem.to_string(), path.clone()));
                }
            }
        }
        if frames.is_empty() {
            return Err(DataError::format(&velodyne, "no .bin scans in folder"));
        }
        frames.sort();
        for (frame, points) in frames {
            let label = seq_dir.join(label_dir).join(format!("{frame}.label"));
            out.push(ScanRef {
                points,
                labels: label.is_file().then_some(label),
                sequence: seq.to_string(),
                frame,
            });
        }
    }
    Ok(out)
}

/// Where SK-API's evaluator expects a prediction: `root/sequences/SS/predictions/NNNNNN.label`.
pub fn prediction_path(root: &Path, sequence: &str, frame: &str) -> PathBuf {
    root.join("sequences").join(sequence).join("predictions").join(format!("{frame}.label"))
}

/// Writes training-id predictions as a SemanticKITTI `.label` in raw ids (`learning_map_inv`),
/// one uint32 per input point, instance bits 0, atomically.
///
/// The ignore index is written as the unlabeled raw id 0 (SK-API then counts the point as
/// predicted "unlabeled"). An id above the ignore index is a bug upstream and is an error,
/// not silently written as 0.
pub fn write_predictions_kitti(path: &Path, train_ids: &[u32], map: &LabelMap) -> DataResult<()> {
    if let Some(i) = train_ids.iter().position(|&t| !map.is_valid_train(t)) {
        return Err(DataError::format(
            path,
            format!(
                "point {i}: training id {} is outside 0..={} ({})",
                train_ids[i],
                map.ignore_index(),
                map.name()
            ),
        ));
    }
    let raw: Vec<u32> = train_ids.iter().map(|&t| map.to_raw(t)).collect();
    kitti::write_labels(path, &raw, None)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::io;
    use mixing::Scan;

    fn touch_scan(dir: &Path, frame: &str) {
        let scan = Scan::from_xyzi(vec![[1.0, 0.0, 0.0, 0.5]]);
        kitti::write_points(&dir.join(format!("velodyne/{frame}.bin")), &scan).unwrap();
    }

    #[test]
    fn lists_sorted_scans_and_pairs_labels() {
        let tmp = tempfile::tempdir().unwrap();
        let s00 = tmp.path().join("sequences/00");
        for f in ["000002", "000000", "000001"] {
            touch_scan(&s00, f);
        }
        fs::write(s00.join("velodyne/readme.txt"), "not a scan").unwrap();
        kitti::write_labels(&s00.join("labels/000001.label"), &[40], None).unwrap();
        kitti::write_labels(&s00.join("scribbles/000002.label"), &[0], None).unwrap();
        touch_scan(&tmp.path().join("sequences/08"), "000000");

        let refs = list_kitti_layout(tmp.path(), &["08", "00"], "labels").unwrap();
        let frames: Vec<_> = refs.iter().map(|r| format!("{}/{}", r.sequence, r.frame)).collect();
        assert_eq!(frames, ["08/000000", "00/000000", "00/000001", "00/000002"]);
        assert_eq!(refs[2].labels.as_deref(), Some(s00.join("labels/000001.label").as_path()));
        assert!(refs[1].labels.is_none() && refs[3].labels.is_none());

        let scribbles = list_kitti_layout(tmp.path(), &[String::from("00")], "scribbles").unwrap();
        assert!(scribbles[2].labels.as_ref().unwrap().ends_with("scribbles/000002.label"));

        let e = list_kitti_layout(tmp.path(), &["05"], "labels").unwrap_err().to_string();
        assert!(e.contains("sequences/05/velodyne") && e.contains("folder not found"), "{e}");
        fs::create_dir_all(tmp.path().join("sequences/06/velodyne")).unwrap();
        let e = list_kitti_layout(tmp.path(), &["06"], "labels").unwrap_err().to_string();
        assert!(e.contains("sequences/06/velodyne") && e.contains("no .bin scans"), "{e}");
    }

    #[test]
    fn predictions_are_written_in_raw_ids() {
        let tmp = tempfile::tempdir().unwrap();
        let p = prediction_path(tmp.path(), "08", "000123");
        assert!(p.ends_with("sequences/08/predictions/000123.label"));
        let map = LabelMap::semantic_kitti();
        write_predictions_kitti(&p, &[0, 8, 18, 19, 4], map).unwrap();
        assert_eq!(io::read_u32s(&p).unwrap(), vec![10, 40, 81, 0, 20]);
        let e = write_predictions_kitti(&p, &[0, 20], map).unwrap_err().to_string();
        assert!(e.contains("000123.label") && e.contains("point 1: training id 20"), "{e}");
        // The failed write left the earlier file intact.
        assert_eq!(io::read_u32s(&p).unwrap().len(), 5);
    }
}
