//! One module per subcommand.

pub mod augment;
pub mod bench;
pub mod corrupt;
pub mod eval;
pub mod eval_labels;
pub mod infer;
pub mod inspect;
pub mod interp_holdout;
pub mod params;
pub mod report;
pub mod robustness;
pub mod run;
pub mod synth;
pub mod train;

use std::path::{Path, PathBuf};

use anyhow::{bail, Result};
use frnet::data::DatasetKind;

/// A frustum grid size given as `HxW` on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GridSize {
    pub height: usize,
    pub width: usize,
}

impl std::str::FromStr for GridSize {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        let err = || format!("invalid grid '{s}': expected HxW with positive integers, e.g. 64x512");
        let (h, w) = s.split_once(['x', 'X']).ok_or_else(err)?;
        let height: usize = h.trim().parse().map_err(|_| err())?;
        let width: usize = w.trim().parse().map_err(|_| err())?;
        if height == 0 || width == 0 {
            return Err(err());
        }
        Ok(Self { height, width })
    }
}

/// Fails with a message naming `flag` when `value` is zero.
pub fn require_positive(flag: &str, value: usize) -> Result<()> {
    if value == 0 {
        bail!("{flag} must be at least 1");
    }
    Ok(())
}

/// `.../velodyne/N.bin` → `.../labels/N.label`, if that file exists (KITTI layout only).
pub fn sibling_labels(kind: DatasetKind, scan: &Path) -> Option<PathBuf> {
    if matches!(kind, DatasetKind::NuScenes) {
        return None;
    }
    // Absolute, so a bare `000000.bin` run inside `velodyne/` finds its labels too.
    let scan = std::path::absolute(scan).ok()?;
    let dir = scan.parent()?;
    if dir.file_name()? != "velodyne" {
        return None;
    }
    let p = dir.parent()?.join("labels").join(scan.file_stem()?).with_extension("label");
    p.is_file().then_some(p)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_parses() {
        assert_eq!("64x512".parse::<GridSize>(), Ok(GridSize { height: 64, width: 512 }));
        assert!("64by512".parse::<GridSize>().unwrap_err().contains("64by512"));
        assert!("0x512".parse::<GridSize>().is_err());
    }
}
