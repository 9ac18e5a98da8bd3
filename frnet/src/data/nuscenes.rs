//! nuScenes-lidarseg files (datasets.md §2.1): `.pcd.bin` points (float32 × 5: x, y, z,
//! intensity, ring), `<token>_lidarseg.bin` labels (uint8 fine id 0..31 per point), and
//! result files (uint8 devkit 16-class ids 1..16, §2.1 "Results format").

use std::path::{Path, PathBuf};

use mixing::Scan;

use super::error::{DataError, DataResult};
use super::io;
use super::label_map::LabelMap;

/// Reads a `.pcd.bin`: x, y, z, intensity into `xyzi`, the ring (beam 0..31) as extra channel
/// `"ring"`. Non-finite values are rejected, never dropped (result files need one id per point).
pub fn read_nuscenes_points(path: &Path) -> DataResult<Scan> {
    let v = io::read_f32_records(path, 5)?;
    let mut scan = Scan::from_xyzi(v.chunks_exact(5).map(|c| [c[0], c[1], c[2], c[3]]).collect());
    scan.extra_names = vec!["ring".to_string()];
    scan.extra = v.chunks_exact(5).map(|c| c[4]).collect();
    scan.validate().map_err(|e| DataError::format(path, e.to_string()))?;
    Ok(scan)
}

/// Reads a lidarseg label file: one uint8 fine id per point; the count must equal `points`.
pub fn read_nuscenes_labels(path: &Path, points: usize) -> DataResult<Vec<u32>> {
    let bytes = io::read_bytes(path)?;
    if bytes.is_empty() {
        return Err(DataError::format(path, format!("empty file (0 bytes), expected {points} uint8 labels")));
    }
    if bytes.len() != points {
        return Err(DataError::format(path, format!("{} labels for {points} points", bytes.len())));
    }
    Ok(bytes.into_iter().map(u32::from).collect())
}

/// Writes a scan as a `.pcd.bin` (float32 x, y, z, intensity, ring per point), atomically:
/// the inverse of [`read_nuscenes_points`]. The scan must carry exactly the one extra channel
/// `ring`, as that reader gives it.
pub fn write_nuscenes_points(path: &Path, scan: &Scan) -> DataResult<()> {
    if scan.extra_names != ["ring"] {
        return Err(DataError::format(
            path,
            format!(
                "a .pcd.bin needs exactly the extra channel [\"ring\"], the scan has {:?}",
                scan.extra_names
            ),
        ));
    }
    scan.check_lengths().map_err(|e| DataError::format(path, e.to_string()))?;
    let rows = scan.xyzi.iter().zip(&scan.extra).flat_map(|(p, &ring)| [p[0], p[1], p[2], p[3], ring]);
    io::atomic_write(path, &io::f32_bytes(rows))
}

/// Writes raw lidarseg ids as a label file (one uint8 per point), atomically: the inverse of
/// [`read_nuscenes_labels`]. An id above 255 cannot be stored and is an error.
pub fn write_nuscenes_labels(path: &Path, raw: &[u32]) -> DataResult<()> {
    let mut bytes = Vec::with_capacity(raw.len());
    for (i, &r) in raw.iter().enumerate() {
        let b = u8::try_from(r)
            .map_err(|_| DataError::format(path, format!("point {i}: raw id {r} does not fit in uint8")))?;
        bytes.push(b);
    }
    io::atomic_write(path, &bytes)
}

/// Where the devkit expects a result: `root/lidarseg/<split>/<lidar_token>_lidarseg.bin`.
pub fn nuscenes_prediction_path(root: &Path, split: &str, lidar_token: &str) -> PathBuf {
    root.join("lidarseg").join(split).join(format!("{lidar_token}_lidarseg.bin"))
}

/// Writes training-id predictions as a devkit result file: uint8 `train + 1` (1..16), atomically.
///
/// The devkit asserts every prediction is in 1..16, so the ignore index has no valid encoding:
/// it is an error, as is any id above it. A model never predicts ignore when its ignore logit
/// is masked, so hitting this means a bug (or an unmasked argmax) upstream.
pub fn write_predictions_nuscenes(path: &Path, train_ids: &[u32], map: &LabelMap) -> DataResult<()> {
    let c = map.num_classes() as u32;
    if let Some(i) = train_ids.iter().position(|&t| t >= c) {
        let what = if train_ids[i] == c { "is the ignore index, which" } else { "is out of range and" };
        return Err(DataError::format(
            path,
            format!(
                "point {i}: training id {} {what} cannot be submitted (devkit ids 1..={c})",
                train_ids[i]
            ),
        ));
    }
    if c >= u8::MAX as u32 {
        return Err(DataError::format(path, format!("{c} classes do not fit in uint8 ids")));
    }
    let bytes: Vec<u8> = train_ids.iter().map(|&t| map.to_sk_api(t) as u8).collect();
    io::atomic_write(path, &bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn points_labels_and_results_round_trip() {
        let tmp = tempfile::tempdir().unwrap();
        let p = tmp.path().join("a__LIDAR_TOP__1.pcd.bin");
        let rows = [[1.0f32, 2.0, 3.0, 40.0, 0.0], [-1.0, 0.5, -1.5, 3.0, 31.0]];
        io::atomic_write(&p, &io::f32_bytes(rows.iter().flatten().copied())).unwrap();
        let scan = read_nuscenes_points(&p).unwrap();
        assert_eq!(scan.xyzi, vec![[1.0, 2.0, 3.0, 40.0], [-1.0, 0.5, -1.5, 3.0]]);
        assert_eq!(
            (scan.extra_names.clone(), scan.extra.clone()),
            (vec!["ring".to_string()], vec![0.0, 31.0])
        );

        let l = tmp.path().join("tok_lidarseg.bin");
        io::atomic_write(&l, &[17, 24]).unwrap();
        assert_eq!(read_nuscenes_labels(&l, 2).unwrap(), vec![17, 24]);

        // The writers are the readers' inverses, byte for byte.
        let p2 = tmp.path().join("b__LIDAR_TOP__2.pcd.bin");
        write_nuscenes_points(&p2, &scan).unwrap();
        assert_eq!(io::read_bytes(&p2).unwrap(), io::read_bytes(&p).unwrap());
        let l2 = tmp.path().join("tok2_lidarseg.bin");
        write_nuscenes_labels(&l2, &[17, 24]).unwrap();
        assert_eq!(io::read_bytes(&l2).unwrap(), io::read_bytes(&l).unwrap());
        let e = write_nuscenes_labels(&l2, &[3, 256]).unwrap_err().to_string();
        assert!(e.contains("tok2_lidarseg.bin") && e.contains("point 1: raw id 256"), "{e}");
        let e = write_nuscenes_points(&p2, &Scan::from_xyzi(vec![[0.0; 4]])).unwrap_err().to_string();
        assert!(e.contains("extra channel"), "{e}");

        let map = LabelMap::nuscenes();
        let r = nuscenes_prediction_path(tmp.path(), "val", "tok");
        assert!(r.ends_with("lidarseg/val/tok_lidarseg.bin"));
        write_predictions_nuscenes(&r, &[3, 10, 0, 15], map).unwrap();
        assert_eq!(io::read_bytes(&r).unwrap(), vec![4, 11, 1, 16]);
        let e = write_predictions_nuscenes(&r, &[3, 16], map).unwrap_err().to_string();
        assert!(e.contains("tok_lidarseg.bin") && e.contains("point 1: training id 16 is the ignore"), "{e}");
        let e = write_predictions_nuscenes(&r, &[40], map).unwrap_err().to_string();
        assert!(e.contains("out of range"), "{e}");
    }
}
