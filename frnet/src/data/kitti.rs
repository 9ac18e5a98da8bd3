//! SemanticKITTI-layout files: `velodyne/NNNNNN.bin` (float32 × 4) and `labels/NNNNNN.label`
//! (uint32: low 16 bits semantic, high 16 bits instance). SemanticPOSS, ScribbleKITTI and the
//! synthetic benchmark use the same two formats.

use std::path::Path;

use mixing::Scan;

use super::error::{DataError, DataResult};
use super::io;

/// Reads a `.bin` of float32 x, y, z, remission records.
///
/// Rejects (never drops) NaN/Inf values: predictions must keep one label per input point.
pub fn read_points(path: &Path) -> DataResult<Scan> {
    let v = io::read_f32_records(path, 4)?;
    let scan = Scan::from_xyzi(v.chunks_exact(4).map(|c| [c[0], c[1], c[2], c[3]]).collect());
    scan.validate().map_err(|e| DataError::format(path, e.to_string()))?;
    Ok(scan)
}

/// Reads a `.label` file and splits it into (semantic raw id, instance id) per point.
///
/// `points` is the point count of the matching `.bin`; a different label count is an error.
pub fn read_labels(path: &Path, points: usize) -> DataResult<(Vec<u32>, Vec<u32>)> {
    let raw = io::read_u32s(path)?;
    if raw.is_empty() && points > 0 {
        return Err(DataError::format(path, format!("empty file (0 bytes), expected {points} labels")));
    }
    if raw.len() != points {
        return Err(DataError::format(path, format!("{} labels for {} points", raw.len(), points)));
    }
    Ok((raw.iter().map(|v| v & 0xFFFF).collect(), raw.iter().map(|v| v >> 16).collect()))
}

/// Reads a scan and, if given, its labels (raw semantic ids and instance ids).
pub fn read_scan(points: &Path, labels: Option<&Path>) -> DataResult<Scan> {
    let mut scan = read_points(points)?;
    if let Some(l) = labels {
        let (sem, inst) = read_labels(l, scan.len())?;
        scan.semantic = Some(sem);
        scan.instance = Some(inst);
    }
    Ok(scan)
}

/// Writes a scan's x, y, z, intensity as a `.bin` (atomically).
pub fn write_points(path: &Path, scan: &Scan) -> DataResult<()> {
    io::atomic_write(path, &io::f32_bytes(scan.xyzi.iter().flatten().copied()))
}

/// Writes raw semantic ids (and instance ids, else 0) as a `.label` (atomically).
///
/// A semantic id above 0xFFFF or an instance id above 0xFFFF cannot be packed and is an error.
pub fn write_labels(path: &Path, semantic: &[u32], instance: Option<&[u32]>) -> DataResult<()> {
    if let Some(inst) = instance {
        if inst.len() != semantic.len() {
            return Err(DataError::format(
                path,
                format!("{} instance ids for {} labels", inst.len(), semantic.len()),
            ));
        }
    }
    let mut packed = Vec::with_capacity(semantic.len());
    for (i, &s) in semantic.iter().enumerate() {
        let id = instance.map_or(0, |inst| inst[i]);
        if s > 0xFFFF || id > 0xFFFF {
            return Err(DataError::format(
                path,
                format!("point {i}: semantic {s} / instance {id} does not fit in 16 bits"),
            ));
        }
        packed.push(id << 16 | s);
    }
    io::atomic_write(path, &io::u32_bytes(packed))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scan_roundtrip() {
        let dir = tempfile::tempdir().unwrap();
        let scan = Scan::from_xyzi(vec![[1.0, 2.0, 3.0, 0.5], [-1.0, 0.0, 0.5, 0.0]])
            .with_labels(vec![40, 252], Some(vec![0, 7]))
            .unwrap();
        let (b, l) = (dir.path().join("000000.bin"), dir.path().join("000000.label"));
        write_points(&b, &scan).unwrap();
        write_labels(&l, scan.semantic.as_ref().unwrap(), scan.instance.as_deref()).unwrap();
        assert_eq!(read_scan(&b, Some(&l)).unwrap(), scan);
        assert_eq!(io::read_u32s(&l).unwrap()[1], 7 << 16 | 252);
    }
}
