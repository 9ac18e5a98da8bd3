//! Cross-sensor: the scan a sensor with fewer beams would have made. Robo3D deletes a fixed
//! pattern of beams (every 4th, every 2nd, or 48 of 64 — `arange(1, 64, 1.33)` floored — and
//! the same over 32 for nuScenes), then keeps every second remaining point, halving the
//! horizontal resolution too. Nothing is random: the plan is the pattern.

use super::{keep_beams, BeamRule, CorruptPlan, Level, Robo3dSet};
use crate::error::{Error, Result};
use crate::scan::Scan;

/// numpy's `arange(1, beams, step).astype(int)`: `1 + k·step` for every k below `beams`, floored.
pub(super) fn pattern(beams: u32, level: Level) -> Vec<u32> {
    let step = [4.0, 2.0, 1.33][level as usize];
    (0..).map(|k| 1.0 + k as f64 * step).take_while(|&v| v < beams as f64).map(|v| v as u32).collect()
}

pub(super) fn plan(scan: &Scan, set: Robo3dSet, level: Level) -> CorruptPlan {
    let grid = set.beam_grid();
    let rule = BeamRule::detect(scan, grid);
    CorruptPlan::CrossSensor { rule, beams: pattern(grid.height as u32, level), keep_every: 2 }
}

pub(super) fn apply(scan: &Scan, rule: &BeamRule, beams: &[u32], keep_every: usize) -> Result<Scan> {
    if keep_every == 0 {
        return Err(Error::Invalid {
            key: "cross_sensor.keep_every",
            value: "0".into(),
            reason: "must be >= 1",
        });
    }
    let kept: Vec<usize> = keep_beams(scan, rule, beams)?.into_iter().step_by(keep_every).collect();
    Ok(scan.select(&kept))
}
