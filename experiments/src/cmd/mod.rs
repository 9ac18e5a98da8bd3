//! One module per subcommand.

pub mod augment;
pub mod inspect;
pub mod synth;

use anyhow::{bail, Result};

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
