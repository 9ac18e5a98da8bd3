//! Which laser beam fired each point: the input of beam_missing, cross_sensor (and snow).
//!
//! Robo3D reads the ring channel where the sensor records one (nuScenes' fifth column) and,
//! for KITTI's `.bin` files that have none, rebuilds it from the scan order: the HDL-64E writes
//! its beams one after another, each sweeping the azimuth once, so a new beam starts where the
//! normalised azimuth `u = ½(−atan2(y, −x)/π + 1)` jumps from above 0.8 to below 0.2
//! (`get_kitti_ringID`). A shuffled or subsampled-then-mixed scan breaks that rule, so when the
//! rule finds an implausible number of beams we fall back to the elevation row of the range
//! projection, and the plan records which rule was used.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::op::GridSpec;
use crate::scan::Scan;

/// How a plan assigns beam ids; recorded so that a replay uses the same rule.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "rule", rename_all = "snake_case", deny_unknown_fields)]
pub enum BeamRule {
    /// The scan's `ring` extra channel (nuScenes).
    Ring,
    /// Robo3D's scan-order rule for native-order KITTI scans, clipped to `beams − 1`.
    ScanOrder { beams: u32 },
    /// The row of an H = beams range projection over the sensor's vertical field of view.
    ElevationRow { grid: GridSpec },
}

impl BeamRule {
    /// The rule Robo3D would use on `scan`: its ring channel if it has one, else the scan-order
    /// rule if that finds between half and 1¼ times `grid.height` beams, else the elevation row.
    pub fn detect(scan: &Scan, grid: GridSpec) -> Self {
        if ring_channel(scan).is_some() {
            return BeamRule::Ring;
        }
        let beams = grid.height as u32;
        let found = scan_order_starts(scan) + 1;
        if scan.len() > 1 && found * 2 >= beams && found * 4 <= beams * 5 {
            BeamRule::ScanOrder { beams }
        } else {
            BeamRule::ElevationRow { grid }
        }
    }

    /// The beam id of every point under this rule.
    pub fn beam_ids(&self, scan: &Scan) -> Result<Vec<u32>> {
        match *self {
            BeamRule::Ring => {
                let c = ring_channel(scan).ok_or(Error::Invalid {
                    key: "beam_rule",
                    value: "ring".into(),
                    reason: "the scan has no `ring` extra channel",
                })?;
                let d = scan.extra_dim();
                Ok((0..scan.len()).map(|i| scan.extra[i * d + c].max(0.0) as u32).collect())
            }
            BeamRule::ScanOrder { beams } => {
                let mut ring = 0u32;
                let mut prev = None;
                Ok(scan
                    .xyzi
                    .iter()
                    .map(|p| {
                        let u = azimuth_u(p);
                        if let Some(prev) = prev {
                            if u < 0.2 && prev > 0.8 {
                                ring += 1;
                            }
                        }
                        prev = Some(u);
                        ring.min(beams.saturating_sub(1))
                    })
                    .collect())
            }
            BeamRule::ElevationRow { grid } => {
                let g = grid.grid()?;
                // Row 0 is the top of the projection; beam 0 is the top beam as in KITTI's order.
                Ok(scan.xyzi.iter().map(|p| g.row(p[0], p[1], p[2])).collect())
            }
        }
    }

    /// How many beams ids run over (`0..count`).
    pub fn beams(&self, scan: &Scan) -> Result<u32> {
        Ok(match *self {
            BeamRule::Ring => self.beam_ids(scan)?.into_iter().max().map_or(0, |m| m + 1),
            BeamRule::ScanOrder { beams } => beams,
            BeamRule::ElevationRow { grid } => grid.height as u32,
        })
    }
}

fn ring_channel(scan: &Scan) -> Option<usize> {
    scan.extra_names.iter().position(|n| n == "ring")
}

fn azimuth_u(p: &[f32; 4]) -> f32 {
    0.5 * (-(p[1]).atan2(-p[0]) / std::f32::consts::PI + 1.0)
}

/// The number of beam starts the scan-order rule finds.
fn scan_order_starts(scan: &Scan) -> u32 {
    let u: Vec<f32> = scan.xyzi.iter().map(azimuth_u).collect();
    u.windows(2).filter(|w| w[1] < 0.2 && w[0] > 0.8).count() as u32
}
