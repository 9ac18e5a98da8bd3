//! Raw little-endian array files and atomic writes.
//!
//! Every dataset file of the paper's benchmarks is a headerless packed array; these are the
//! only functions that touch their bytes. Writes go to a temporary file beside the target and
//! are renamed into place, so a crash never leaves a half-written file.

use std::fs;
use std::io::Write;
use std::path::Path;

use super::error::{DataError, DataResult};

/// Writes `bytes` to `path` atomically (temporary file in the same folder, then rename),
/// creating parent folders as needed.
pub fn atomic_write(path: &Path, bytes: &[u8]) -> DataResult<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        fs::create_dir_all(dir).map_err(|e| DataError::io(dir, e))?;
    }
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    // pid and clock: unique across the processes (and hosts) that may write one file at once.
    let nanos =
        std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.subsec_nanos());
    let tmp = path.with_file_name(format!(".{name}.tmp{}-{nanos}", std::process::id()));
    let result = (|| {
        let mut f = fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        fs::rename(&tmp, path)
    })();
    result.map_err(|e| {
        let _ = fs::remove_file(&tmp);
        DataError::io(path, e)
    })
}

/// Reads a whole file, naming it in the error.
pub fn read_bytes(path: &Path) -> DataResult<Vec<u8>> {
    fs::read(path).map_err(|e| DataError::io(path, e))
}

/// Reads a packed little-endian `f32` array whose length must be a multiple of `record`.
pub fn read_f32_records(path: &Path, record: usize) -> DataResult<Vec<f32>> {
    let bytes = read_bytes(path)?;
    let rec_bytes = record * 4;
    if bytes.is_empty() {
        return Err(DataError::format(path, "empty file (0 bytes)"));
    }
    if bytes.len() % rec_bytes != 0 {
        return Err(DataError::format(
            path,
            format!(
                "size {} bytes is not a multiple of the {rec_bytes}-byte record ({record} x float32)",
                bytes.len()
            ),
        ));
    }
    Ok(bytes.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect())
}

/// Reads a packed little-endian `u32` array.
pub fn read_u32s(path: &Path) -> DataResult<Vec<u32>> {
    let bytes = read_bytes(path)?;
    if bytes.len() % 4 != 0 {
        return Err(DataError::format(
            path,
            format!("size {} bytes is not a multiple of 4 (uint32 labels)", bytes.len()),
        ));
    }
    Ok(bytes.chunks_exact(4).map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect())
}

/// Packs `f32` values little-endian.
pub fn f32_bytes(values: impl IntoIterator<Item = f32>) -> Vec<u8> {
    values.into_iter().flat_map(f32::to_le_bytes).collect()
}

/// Packs `u32` values little-endian.
pub fn u32_bytes(values: impl IntoIterator<Item = u32>) -> Vec<u8> {
    values.into_iter().flat_map(u32::to_le_bytes).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn roundtrip_and_record_check() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a/b/x.bin");
        atomic_write(&p, &f32_bytes([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])).unwrap();
        assert_eq!(read_f32_records(&p, 2).unwrap(), vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        let e = read_f32_records(&p, 4).unwrap_err().to_string();
        assert!(e.contains("x.bin") && e.contains("not a multiple of the 16-byte record"), "{e}");
        // No temporary file is left behind.
        assert_eq!(fs::read_dir(p.parent().unwrap()).unwrap().count(), 1);
    }
}
