//! Hold-out check of RangeInterpolation: how faithfully a window rebuilds a point it never saw
//! (the mechanism behind Tab. 7, measured without training).
//!
//! Hide a share of the occupied pixels (every point in them), interpolate what is left, and score
//! each new point that lands on a hidden pixel against the point that owned it: its label and
//! its range. The paper conjectures that horizontal windows rebuild surfaces more faithfully and
//! that large windows make noisy points; both are counts here. Hidden pixels are drawn
//! independently, unlike a scan's real holes (sky, glass, dark or far surfaces), which cluster:
//! the check scores the interpolation rule, not which pixels a real scan leaves empty.

use rand::Rng;
use serde::Serialize;

use super::{fill, owner_image, RangeInterp, EMPTY};
use crate::error::{Error, Result};
use crate::op::check_probability;
use crate::scan::Scan;

/// A new point further than this from the range of the point it replaces is counted off the
/// surface (half a metre: wider than a kerb, narrower than a car's depth).
pub const OFF_SURFACE_M: f32 = 0.5;

/// Counts of one or more hold-out draws; they add up across scans and draws.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct HoldoutScore {
    /// Pixels hidden.
    pub hidden: usize,
    /// Hidden pixels the window filled again.
    pub refilled: usize,
    /// Refilled pixels whose hidden owner carries a real label (not the ignore label).
    pub scored: usize,
    /// Scored pixels whose new point carries the owner's label.
    pub label_kept: usize,
    /// Scored pixels whose new point got the ignore label (its owners disagreed).
    pub label_ignored: usize,
    /// Refilled pixels whose new point's range is more than [`OFF_SURFACE_M`] from the owner's.
    pub off_surface: usize,
    /// Sum over refilled pixels of |new range − owner range|, in metres.
    pub range_error_sum: f64,
}

impl HoldoutScore {
    /// Adds another draw's counts.
    pub fn add(&mut self, o: &HoldoutScore) {
        self.hidden += o.hidden;
        self.refilled += o.refilled;
        self.scored += o.scored;
        self.label_kept += o.label_kept;
        self.label_ignored += o.label_ignored;
        self.off_surface += o.off_surface;
        self.range_error_sum += o.range_error_sum;
    }

    /// Scored pixels whose new point carries a wrong real label: the noise a trainer learns from.
    pub fn label_wrong(&self) -> usize {
        self.scored - self.label_kept - self.label_ignored
    }

    /// Mean |new range − owner range| over refilled pixels, metres (0 when none was refilled).
    pub fn mean_range_error(&self) -> f64 {
        if self.refilled == 0 {
            0.0
        } else {
            self.range_error_sum / self.refilled as f64
        }
    }
}

/// Hides each occupied pixel of `interp`'s grid with probability `share`, then scores the
/// refill (see [`score_hidden`]).
pub fn holdout<R: Rng + ?Sized>(
    interp: &RangeInterp,
    scan: &Scan,
    share: f64,
    rng: &mut R,
) -> Result<HoldoutScore> {
    check_probability("holdout.share", share)?;
    let grid = interp.validate()?;
    let owners = owner_image(&grid, scan);
    let hidden: Vec<bool> = owners.iter().map(|&o| o != EMPTY && rng.random_bool(share)).collect();
    score_hidden(interp, scan, &hidden)
}

/// Removes every point in a pixel marked in `hidden` (row-major, one flag per pixel of
/// `interp`'s grid), interpolates the rest and scores each new point on a hidden pixel against
/// the nearest hidden point there (the pixel's owner). Needs semantic labels.
pub fn score_hidden(interp: &RangeInterp, scan: &Scan, hidden: &[bool]) -> Result<HoldoutScore> {
    scan.check_input("scan")?;
    let grid = interp.validate()?;
    let Some(sem) = scan.semantic.as_deref() else {
        return Err(Error::Invalid {
            key: "scan",
            value: format!("{} points without labels", scan.len()),
            reason: "the hold-out check scores labels: the scan needs semantic labels",
        });
    };
    if hidden.len() != grid.cells() {
        return Err(Error::Invalid {
            key: "holdout.hidden",
            value: format!("{} flags", hidden.len()),
            reason: "needs one flag per pixel of the interpolation grid",
        });
    }
    let owners = owner_image(&grid, scan);
    let keep: Vec<usize> = (0..scan.len())
        .filter(|&i| {
            let p = scan.xyzi[i];
            !hidden[grid.index(grid.project(p[0], p[1], p[2]))]
        })
        .collect();
    let kept = scan.select(&keep);
    let fills = fill(interp, &grid, &owner_image(&grid, &kept), &kept);
    let new_labels = fills.semantic.as_deref().unwrap_or(&[]);
    let mut s = HoldoutScore {
        hidden: hidden.iter().zip(&owners).filter(|&(&h, &o)| h && o != EMPTY).count(),
        ..HoldoutScore::default()
    };
    for (j, &k) in fills.pixels.iter().enumerate() {
        let owner = owners[k as usize];
        if !hidden[k as usize] || owner == EMPTY {
            continue; // a pixel the full scan leaves empty too
        }
        s.refilled += 1;
        let p = fills.xyzi[j];
        let r_new = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
        let err = (r_new - scan.range(owner as usize)).abs();
        s.range_error_sum += err as f64;
        s.off_surface += (err > OFF_SURFACE_M) as usize;
        let truth = sem[owner as usize];
        if truth != interp.ignore_label {
            s.scored += 1;
            s.label_kept += (new_labels[j] == truth) as usize;
            s.label_ignored += (new_labels[j] == interp.ignore_label) as usize;
        }
    }
    Ok(s)
}
