//! SemanticPOSS `.tag` files (datasets.md §3): a 40×1800 row-major range image of bools, one
//! byte each, whose N true pixels are the N points of the matching `.bin`, in order.
//! Points and labels themselves use the KITTI formats (`kitti::read_scan`).

use std::path::{Path, PathBuf};

use super::error::{DataError, DataResult};
use super::io;

/// Rows of the Pandora range image (one per beam).
pub const POSS_TAG_ROWS: usize = 40;
/// Columns of the Pandora range image.
pub const POSS_TAG_COLS: usize = 1800;

/// Reads a `.tag` and checks it against the point count of its scan.
///
/// Errors: a size other than 40·1800 bytes, a byte other than 0/1 (numpy bools), or a number of
/// true pixels different from `points`.
pub fn read_poss_tag(path: &Path, points: usize) -> DataResult<Vec<bool>> {
    let bytes = io::read_bytes(path)?;
    let want = POSS_TAG_ROWS * POSS_TAG_COLS;
    if bytes.len() != want {
        return Err(DataError::format(
            path,
            format!("size {} bytes, expected {want} ({POSS_TAG_ROWS}x{POSS_TAG_COLS} bool)", bytes.len()),
        ));
    }
    if let Some(i) = bytes.iter().position(|&b| b > 1) {
        return Err(DataError::format(path, format!("byte {i} is {}, not a bool (0 or 1)", bytes[i])));
    }
    let tag: Vec<bool> = bytes.iter().map(|&b| b == 1).collect();
    let set = tag.iter().filter(|&&t| t).count();
    if set != points {
        return Err(DataError::format(path, format!("{set} tagged pixels for {points} points")));
    }
    Ok(tag)
}

/// The range-image pixel (row-major index `row·1800 + col`) of each point, in point order.
pub fn tag_pixels(tag: &[bool]) -> Vec<u32> {
    tag.iter().enumerate().filter(|(_, &t)| t).map(|(i, _)| i as u32).collect()
}

/// `.../SS/velodyne/NNNNNN.bin` → `.../SS/tag/NNNNNN.tag`; `None` outside a `velodyne/` folder.
pub fn poss_tag_path(points: &Path) -> Option<PathBuf> {
    let dir = points.parent()?;
    if dir.file_name()? != "velodyne" {
        return None;
    }
    Some(dir.parent()?.join("tag").join(points.file_stem()?).with_extension("tag"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::{kitti, load_scan, DatasetKind};
    use mixing::Scan;

    fn tag_with(points: usize) -> Vec<u8> {
        let mut t = vec![0u8; POSS_TAG_ROWS * POSS_TAG_COLS];
        for i in 0..points {
            t[i * 7 + 3] = 1;
        }
        t
    }

    #[test]
    fn tag_checks_size_values_and_count() {
        let tmp = tempfile::tempdir().unwrap();
        let p = tmp.path().join("000000.tag");
        io::atomic_write(&p, &tag_with(3)).unwrap();
        let tag = read_poss_tag(&p, 3).unwrap();
        assert_eq!(tag_pixels(&tag), vec![3, 10, 17]);
        let e = read_poss_tag(&p, 4).unwrap_err().to_string();
        assert!(e.contains("000000.tag") && e.contains("3 tagged pixels for 4 points"), "{e}");
        io::atomic_write(&p, &[1u8; 100]).unwrap();
        let e = read_poss_tag(&p, 100).unwrap_err().to_string();
        assert!(e.contains("000000.tag") && e.contains("size 100 bytes, expected 72000"), "{e}");
        let mut bad = tag_with(2);
        bad[5] = 7;
        io::atomic_write(&p, &bad).unwrap();
        let e = read_poss_tag(&p, 2).unwrap_err().to_string();
        assert!(e.contains("byte 5 is 7"), "{e}");
    }

    #[test]
    fn loading_a_poss_scan_checks_its_tag() {
        let tmp = tempfile::tempdir().unwrap();
        let seq = tmp.path().join("sequences/02");
        let bin = seq.join("velodyne/000000.bin");
        let scan = Scan::from_xyzi(vec![[1.0, 2.0, 0.0, 0.3]; 3]);
        kitti::write_points(&bin, &scan).unwrap();
        kitti::write_labels(&seq.join("labels/000000.label"), &[4, 22, 1], None).unwrap();
        assert_eq!(poss_tag_path(&bin), Some(seq.join("tag/000000.tag")));
        assert_eq!(poss_tag_path(Path::new("x/000000.bin")), None);
        // No tag: loads without one.
        let labels = seq.join("labels/000000.label");
        let got = load_scan(DatasetKind::SemanticPoss, &bin, Some(&labels)).unwrap();
        assert_eq!(got.semantic, Some(vec![4, 22, 1]));
        io::atomic_write(&seq.join("tag/000000.tag"), &tag_with(3)).unwrap();
        load_scan(DatasetKind::SemanticPoss, &bin, Some(&labels)).unwrap();
        io::atomic_write(&seq.join("tag/000000.tag"), &tag_with(2)).unwrap();
        let e = load_scan(DatasetKind::SemanticPoss, &bin, None).unwrap_err().to_string();
        assert!(e.contains("tag/000000.tag") && e.contains("2 tagged pixels for 3 points"), "{e}");
    }
}
