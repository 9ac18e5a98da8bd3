//! Coloured point clouds as PLY files (binary little-endian), for viewing predictions in
//! MeshLab / CloudCompare / Open3D: one vertex per point, `x y z` float, `red green blue` uchar.
//! Written atomically (temporary file beside the target, then rename; [`crate::data::io`]).

use std::path::Path;

use crate::data::io::atomic_write;
use crate::data::{DataError, DataResult};

/// The PLY header for `n` vertices of float x, y, z and uchar red, green, blue.
pub fn ply_header(n: usize) -> String {
    format!(
        "ply\nformat binary_little_endian 1.0\nelement vertex {n}\nproperty float x\nproperty float y\n\
         property float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n"
    )
}

/// Bytes per vertex: 3 × f32 + 3 × u8.
pub const PLY_VERTEX_BYTES: usize = 15;

/// Writes `xyz[i]` coloured `rgb[i]` as a binary little-endian PLY at `path`, atomically,
/// creating parent folders. Different lengths or a non-finite coordinate are an error naming
/// the file (viewers choke on NaN).
pub fn write_ply_colored(path: &Path, xyz: &[[f32; 3]], rgb: &[[u8; 3]]) -> DataResult<()> {
    if xyz.len() != rgb.len() {
        return Err(DataError::format(path, format!("{} colours for {} points", rgb.len(), xyz.len())));
    }
    if let Some(i) = xyz.iter().position(|p| p.iter().any(|v| !v.is_finite())) {
        return Err(DataError::format(path, format!("point {i} has a non-finite coordinate {:?}", xyz[i])));
    }
    let header = ply_header(xyz.len());
    let mut bytes = Vec::with_capacity(header.len() + xyz.len() * PLY_VERTEX_BYTES);
    bytes.extend_from_slice(header.as_bytes());
    for (p, c) in xyz.iter().zip(rgb) {
        for v in p {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
        bytes.extend_from_slice(c);
    }
    atomic_write(path, &bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_length_and_parse_back() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("out/scan.ply");
        let xyz = [[1.0, -2.5, 3.25], [0.0, 1e-3, -40.0], [7.0, 8.0, 9.0]];
        let rgb = [[255, 0, 10], [1, 2, 3], [0, 0, 0]];
        write_ply_colored(&path, &xyz, &rgb).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let end = b"end_header\n";
        let split = bytes.windows(end.len()).position(|w| w == end).unwrap() + end.len();
        let header = std::str::from_utf8(&bytes[..split]).unwrap();
        let lines: Vec<&str> = header.lines().collect();
        assert_eq!(
            lines,
            [
                "ply",
                "format binary_little_endian 1.0",
                "element vertex 3",
                "property float x",
                "property float y",
                "property float z",
                "property uchar red",
                "property uchar green",
                "property uchar blue",
                "end_header"
            ]
        );
        assert_eq!(bytes.len(), split + 3 * PLY_VERTEX_BYTES);
        let body = &bytes[split..];
        for (i, v) in body.chunks_exact(PLY_VERTEX_BYTES).enumerate() {
            let f = |k: usize| f32::from_le_bytes(v[4 * k..4 * k + 4].try_into().unwrap());
            assert_eq!([f(0), f(1), f(2)], xyz[i]);
            assert_eq!(&v[12..15], &rgb[i]);
        }
        // Only the file itself is in the folder: no temporary left behind.
        assert_eq!(std::fs::read_dir(path.parent().unwrap()).unwrap().count(), 1);
    }

    #[test]
    fn bad_inputs_name_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.ply");
        let e = write_ply_colored(&path, &[[0.0; 3]], &[]).unwrap_err().to_string();
        assert!(e.contains("bad.ply") && e.contains("0 colours for 1 points"), "{e}");
        let e = write_ply_colored(&path, &[[0.0, f32::NAN, 0.0]], &[[0; 3]]).unwrap_err().to_string();
        assert!(e.contains("point 0 has a non-finite coordinate"), "{e}");
        assert!(!path.exists());
        write_ply_colored(&path, &[], &[]).unwrap();
        assert_eq!(std::fs::read(&path).unwrap().len(), ply_header(0).len());
    }
}
