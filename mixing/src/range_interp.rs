//! RangeInterpolation (FRNet paper §3.4, Fig. 6, Tab. 7): fill empty range-image pixels.
//!
//! TODO(helper): implement.

use std::fmt;
use std::str::FromStr;

use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::op::{GridSpec, Transform};
use crate::scan::Scan;

/// The nine windows of the paper's Tab. 7: m rows × n columns around an empty pixel, centre
/// excluded; `cross` windows use only the centre row and column.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Window {
    W1x3,
    W3x1,
    W1x5,
    W5x1,
    Cross3x3,
    Cross5x5,
    W3x5,
    W3x3,
    W5x5,
}

impl Window {
    /// All nine, in Tab. 7's order.
    pub const ALL: [Window; 9] = [
        Window::W1x3,
        Window::W3x1,
        Window::W1x5,
        Window::W5x1,
        Window::Cross3x3,
        Window::Cross5x5,
        Window::W3x5,
        Window::W3x3,
        Window::W5x5,
    ];

    /// The name used in configs and on the command line (`1x3`, `cross5x5`, …).
    pub fn name(self) -> &'static str {
        match self {
            Window::W1x3 => "1x3",
            Window::W3x1 => "3x1",
            Window::W1x5 => "1x5",
            Window::W5x1 => "5x1",
            Window::Cross3x3 => "cross3x3",
            Window::Cross5x5 => "cross5x5",
            Window::W3x5 => "3x5",
            Window::W3x3 => "3x3",
            Window::W5x5 => "5x5",
        }
    }
}

impl fmt::Display for Window {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Window {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        Window::ALL.into_iter().find(|w| w.name() == s).ok_or_else(|| Error::Invalid {
            key: "window",
            value: s.to_string(),
            reason: "expected one of 1x3, 3x1, 1x5, 5x1, cross3x3, cross5x5, 3x5, 3x3, 5x5",
        })
    }
}

impl Serialize for Window {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        s.serialize_str(self.name())
    }
}

impl<'de> Deserialize<'de> for Window {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        s.parse().map_err(serde::de::Error::custom)
    }
}

/// RangeInterpolation settings. It draws nothing, so the settings are the plan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RangeInterp {
    /// The range grid (authors: 64×2048 for KITTI, 32×1920 for nuScenes).
    pub grid: GridSpec,
    pub window: Window,
    /// Fewest valid window pixels that make a new point (default 2).
    pub min_valid: usize,
    /// Share of the votes the winning label needs (default 0.6), else `ignore_label`.
    pub threshold: f64,
    /// The training label space's ignore id (KITTI 19, nuScenes 16).
    pub ignore_label: u32,
    /// Let windows wrap across the 360° seam (column W−1 next to column 0). The authors do
    /// not (default false): their loop never fills the first and last column.
    pub wrap_columns: bool,
}

impl Default for RangeInterp {
    fn default() -> Self {
        Self {
            grid: GridSpec::kitti_range(),
            window: Window::W1x3,
            min_valid: 2,
            threshold: 0.6,
            ignore_label: 19,
            wrap_columns: false,
        }
    }
}

impl Transform for RangeInterp {
    type Plan = RangeInterp;
    fn sample<R: Rng + ?Sized>(&self, _rng: &mut R, _scan: &Scan) -> Result<RangeInterp> {
        todo!()
    }
    fn apply(&self, _plan: &RangeInterp, _scan: &Scan) -> Result<Scan> {
        todo!()
    }
}
