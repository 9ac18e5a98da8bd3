//! RangeInterpolation (FRNet paper §3.3 "Frustum-Range Operators", Fig. 6, Tab. 7): fill
//! empty range-image pixels with the mean of the points around them, so the 2D branch sees a
//! denser, more coherent image.
//!
//! Every input point is projected onto an H×W grid (eq. (1)) and the nearest one owns its pixel
//! (the [`RangeImage`](crate::RangeImage) rule: ties go to the lower index). Every input point
//! can own a pixel, including points earlier operations marked created: the authors interpolate
//! after InstanceCopy, so pasted instances feed the fill. Each empty pixel whose [`Window`]
//! holds at least `min_valid` owners gets one new point: x, y, z, intensity and extra channels
//! are the owners' mean (summed in `f64` in window order, rounded once to `f32`); its label is
//! the owners' most frequent label (ties: the lowest id) if that label has at least `threshold`
//! of the votes, else `ignore_label` (the paper's "boundary" points, which the loss skips). New
//! points follow the input points in row-major pixel order and are marked created.
//!
//! The instance id of a new point is the one all owners with the winning label share (0 if they
//! differ, or for an ignore label). The output always carries created flags: the input's (all
//! false if it had none), then true for every new point; a trainer drops those predictions.
//!
//! Every decision is taken against the input image: new points never feed other pixels, so
//! the output does not depend on the order of the input points (except between two points at
//! exactly the same range in one pixel, where the lower index wins).
//!
//! ## Against the authors' code (design doc `frnet-architecture.md` §5.6)
//! With the defaults (`1x3`, `min_valid` 2, `threshold` 0.6) this is the authors' rule exactly:
//! a pixel is filled when both horizontal neighbours hold a point, and the label is kept only
//! if they agree (1 of 2 votes is 0.5 < 0.6). The mean of two `f32` values summed in `f64`
//! equals their `float32` `(a + b) / 2` bit for bit. At the seam the authors scan columns
//! x = 1..W−2, so columns 0 and W−1 are never filled; `wrap_columns = false` gives exactly that
//! (those columns lack one of their two neighbours). Their loop writes fills in place, but with
//! `1x3` a filled pixel has both horizontal neighbours occupied, so it is never the neighbour
//! of another empty pixel: in-place and this two-phase pass agree.
//!
//! Deviation: the authors test validity with `index > 0`, so the pixel owning point #0 counts
//! as empty there (it may be filled and never feeds its neighbours); here it is a valid owner.

use std::fmt;
use std::str::FromStr;

use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::op::{check_probability, GridSpec, Transform};
use crate::projection::FrustumGrid;
use crate::scan::Scan;

mod holdout;
pub use holdout::{holdout, score_hidden, HoldoutScore, OFF_SURFACE_M};

/// The nine windows of the paper's Tab. 7: m rows × n columns around an empty pixel, centre
/// excluded; `cross` windows use only the centre row and column.
///
/// # Example
///
/// ```
/// use mixing::Window;
///
/// let w: Window = "cross3x3".parse()?;
/// assert_eq!(w, Window::Cross3x3);
/// assert_eq!(w.offsets(), [(-1, 0), (0, -1), (0, 1), (1, 0)]); // up, left, right, down
/// assert_eq!(w.to_string(), "cross3x3");
/// assert!("3x7".parse::<Window>().is_err());
/// # Ok::<(), mixing::Error>(())
/// ```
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

/// Most neighbours of any window (5×5 minus the centre); sizes the per-pixel vote arrays.
const MAX_NEIGHBOURS: usize = 24;

/// The (row, column) offsets of an m×n window (m, n odd), centre excluded, row-major; with
/// `cross` only the centre row and column. Checked at compile time against the expected count.
const fn offsets<const N: usize>(m: i32, n: i32, cross: bool) -> [(i32, i32); N] {
    let mut out = [(0, 0); N];
    let mut k = 0;
    let mut dr = -(m / 2);
    while dr <= m / 2 {
        let mut dc = -(n / 2);
        while dc <= n / 2 {
            if (dr != 0 || dc != 0) && (!cross || dr == 0 || dc == 0) {
                out[k] = (dr, dc);
                k += 1;
            }
            dc += 1;
        }
        dr += 1;
    }
    assert!(k == N, "window offset count");
    out
}

const O1X3: [(i32, i32); 2] = offsets(1, 3, false);
const O3X1: [(i32, i32); 2] = offsets(3, 1, false);
const O1X5: [(i32, i32); 4] = offsets(1, 5, false);
const O5X1: [(i32, i32); 4] = offsets(5, 1, false);
const OCROSS3: [(i32, i32); 4] = offsets(3, 3, true);
const OCROSS5: [(i32, i32); 8] = offsets(5, 5, true);
const O3X5: [(i32, i32); 14] = offsets(3, 5, false);
const O3X3: [(i32, i32); 8] = offsets(3, 3, false);
const O5X5: [(i32, i32); MAX_NEIGHBOURS] = offsets(5, 5, false);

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

    /// The neighbours as (row, column) offsets, row-major within the window, centre excluded.
    /// Means are summed in this order, so it is part of the output's bits.
    pub fn offsets(self) -> &'static [(i32, i32)] {
        match self {
            Window::W1x3 => &O1X3,
            Window::W3x1 => &O3X1,
            Window::W1x5 => &O1X5,
            Window::W5x1 => &O5X1,
            Window::Cross3x3 => &OCROSS3,
            Window::Cross5x5 => &OCROSS5,
            Window::W3x5 => &O3X5,
            Window::W3x3 => &O3X3,
            Window::W5x5 => &O5X5,
        }
    }

    /// Number of neighbour pixels: the largest meaningful `min_valid`.
    pub fn neighbours(self) -> usize {
        self.offsets().len()
    }

    /// The `min_valid` error reason, naming this window's neighbour count (reasons are static).
    fn min_valid_reason(self) -> &'static str {
        match self.neighbours() {
            2 => "must lie in 1..=2, the window's neighbour count",
            4 => "must lie in 1..=4, the window's neighbour count",
            8 => "must lie in 1..=8, the window's neighbour count",
            14 => "must lie in 1..=14, the window's neighbour count",
            _ => "must lie in 1..=24, the window's neighbour count",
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
            key: "range_interp.window",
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
///
/// # Example
///
/// A 1×8 range image has columns of 45°. Two points lie in columns 3 and 5, so the `1x3`
/// window fills column 4 between them with their mean, labelled by their vote.
///
/// ```
/// use mixing::{GridSpec, RangeInterp, Scan, Transform, Window};
///
/// let interp = RangeInterp {
///     grid: GridSpec { height: 1, width: 8, fov_up_deg: 3.0, fov_down_deg: -25.0 },
///     window: Window::W1x3,
///     ..RangeInterp::default() // min_valid 2, threshold 0.6, ignore_label 19
/// };
/// let pts = vec![[10.0, 5.0, 0.0, 0.25], [5.0, -10.0, 0.0, 0.75]];
/// let grid = interp.grid.grid()?;
/// assert_eq!((grid.project(10.0, 5.0, 0.0).col, grid.project(5.0, -10.0, 0.0).col), (3, 5));
///
/// // Both neighbours say class 0: the new point keeps it.
/// let scan = Scan::from_xyzi(pts.clone()).with_labels(vec![0, 0], None)?;
/// let out = interp.apply(&interp, &scan)?;
/// assert_eq!((out.len(), out.created_count()), (3, 1));
/// assert_eq!(out.xyzi[2], [7.5, -2.5, 0.0, 0.5]);
/// assert_eq!(grid.project(7.5, -2.5, 0.0).col, 4);
/// assert_eq!(out.semantic.as_ref().unwrap()[2], 0);
///
/// // They disagree: 1 of 2 votes is below 0.6, so the new point gets the ignore label.
/// let scan = Scan::from_xyzi(pts).with_labels(vec![0, 1], None)?;
/// assert_eq!(interp.apply(&interp, &scan)?.semantic.unwrap()[2], 19);
/// # Ok::<(), mixing::Error>(())
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RangeInterp {
    /// The range grid (authors: 64×2048 for KITTI, 32×1920 for nuScenes).
    pub grid: GridSpec,
    /// Which neighbours feed an empty pixel (authors: `1x3`, the best row of Tab. 7).
    pub window: Window,
    /// Fewest valid window pixels that make a new point (default 2).
    pub min_valid: usize,
    /// Share of the votes the winning label needs (default 0.6), else `ignore_label`.
    pub threshold: f64,
    /// The training label space's ignore id (KITTI 19, nuScenes 16).
    pub ignore_label: u32,
    /// Let windows wrap across the 360° seam (column W−1 next to column 0). The authors do
    /// not (default false): their loop never fills the first and last column. Rows never wrap.
    /// On a grid narrower than the window a wrapped column can repeat; it then counts twice.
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

impl RangeInterp {
    /// Checks the settings and returns the grid they describe.
    pub fn validate(&self) -> Result<FrustumGrid> {
        check_probability("range_interp.threshold", self.threshold)?;
        if self.min_valid == 0 || self.min_valid > self.window.neighbours() {
            return Err(Error::Invalid {
                key: "range_interp.min_valid",
                value: format!("{} for window {}", self.min_valid, self.window),
                reason: self.window.min_valid_reason(),
            });
        }
        self.grid.grid()
    }
}

impl Transform for RangeInterp {
    type Plan = RangeInterp;
    fn sample<R: Rng + ?Sized>(&self, _rng: &mut R, scan: &Scan) -> Result<RangeInterp> {
        scan.check_input("scan")?;
        self.validate()?;
        Ok(self.clone())
    }

    /// The input points, unchanged, then one created point per filled pixel (row-major).
    fn apply(&self, plan: &RangeInterp, scan: &Scan) -> Result<Scan> {
        scan.check_input("scan")?;
        let grid = plan.validate()?;
        if scan.len() >= EMPTY as usize {
            return Err(Error::Invalid {
                key: "scan",
                value: scan.len().to_string(),
                reason: "RangeInterpolation indexes points as u32: at most 2^32 - 2 points",
            });
        }
        let owners = owner_image(&grid, scan);
        let fills = fill(plan, &grid, &owners, scan);
        Ok(assemble(scan, fills))
    }
}

/// Marks an empty pixel of the owner image.
const EMPTY: u32 = u32::MAX;

/// Owning point per pixel (row-major, [`EMPTY`] where none): the nearest point, ties to the
/// lower index. Same owners as [`RangeImage::build`](crate::RangeImage::build) without the
/// per-point cell vector and `Option` image.
fn owner_image(grid: &FrustumGrid, scan: &Scan) -> Vec<u32> {
    let mut owner = vec![EMPTY; grid.cells()];
    let mut range = vec![f32::INFINITY; grid.cells()];
    for (i, p) in scan.xyzi.iter().enumerate() {
        let k = grid.index(grid.project(p[0], p[1], p[2]));
        let r = scan.range(i);
        if owner[k] == EMPTY || r < range[k] {
            owner[k] = i as u32;
            range[k] = r;
        }
    }
    owner
}

/// The new points of one pass, in row-major pixel order.
#[derive(Debug, Default)]
struct Fills {
    /// Row-major pixel each new point fills.
    pixels: Vec<u32>,
    xyzi: Vec<[f32; 4]>,
    extra: Vec<f32>,
    /// Present when the scan has semantic labels.
    semantic: Option<Vec<u32>>,
    /// Present when the scan has instance ids.
    instance: Option<Vec<u32>>,
}

/// Finds every empty pixel with enough owners in its window and makes its point, reading only
/// the input image (two phases, so the result does not depend on the scan order).
fn fill(plan: &RangeInterp, grid: &FrustumGrid, owner: &[u32], scan: &Scan) -> Fills {
    let (h, w) = (grid.height as i32, grid.width as i32);
    let offsets = plan.window.offsets();
    let d = scan.extra_dim();
    let semantic = scan.semantic.as_deref();
    let instance = scan.instance.as_deref();
    // Each fill needs an owner in its window, so this bounds the fills without over-reserving
    // for a sparse scan on a large grid.
    let occupied = owner.iter().filter(|&&o| o != EMPTY).count();
    let bound = (owner.len() - occupied).min(occupied * offsets.len()).min(1 << 20);
    let mut out = Fills {
        pixels: Vec::with_capacity(bound),
        xyzi: Vec::with_capacity(bound),
        extra: Vec::with_capacity(bound * d),
        semantic: semantic.map(|_| Vec::with_capacity(bound)),
        instance: instance.map(|_| Vec::with_capacity(bound)),
    };
    // Pixels at least the window's reach away from the border need no bounds checks: their
    // neighbours are fixed steps through the row-major image.
    let reach_r = offsets.iter().map(|o| o.0.abs()).max().unwrap_or(0);
    let reach_c = offsets.iter().map(|o| o.1.abs()).max().unwrap_or(0);
    let mut steps = [0isize; MAX_NEIGHBOURS];
    for (s, &(dr, dc)) in steps.iter_mut().zip(offsets) {
        *s = (dr * w + dc) as isize;
    }
    let steps = &steps[..offsets.len()];
    let mut found = [0u32; MAX_NEIGHBOURS];
    let mut extra_sum = vec![0f64; d];
    for r in 0..h {
        let inner_row = r >= reach_r && r + reach_r < h;
        for c in 0..w {
            let k = (r * w + c) as usize;
            if owner[k] != EMPTY {
                continue;
            }
            let mut n = 0;
            if inner_row && c >= reach_c && c + reach_c < w {
                for &s in steps {
                    let o = owner[(k as isize + s) as usize];
                    // Branch-free: occupancy is close to random.
                    found[n] = o;
                    n += (o != EMPTY) as usize;
                }
            } else {
                for &(dr, dc) in offsets {
                    let rr = r + dr;
                    if rr < 0 || rr >= h {
                        continue;
                    }
                    let mut cc = c + dc;
                    if cc < 0 || cc >= w {
                        if !plan.wrap_columns {
                            continue;
                        }
                        cc = cc.rem_euclid(w);
                    }
                    let o = owner[(rr * w + cc) as usize];
                    if o != EMPTY {
                        found[n] = o;
                        n += 1;
                    }
                }
            }
            if n < plan.min_valid {
                continue;
            }
            let found = &found[..n];
            out.pixels.push(k as u32);
            out.xyzi.push(mean_xyzi(&scan.xyzi, found));
            if d > 0 {
                extra_sum.fill(0.0);
                for &o in found {
                    for (s, &v) in extra_sum.iter_mut().zip(scan.extra_row(o as usize)) {
                        *s += v as f64;
                    }
                }
                out.extra.extend(extra_sum.iter().map(|&s| (s / n as f64) as f32));
            }
            let (label, id) = vote(plan, found, semantic, instance);
            if let (Some(v), Some(l)) = (out.semantic.as_mut(), label) {
                v.push(l);
            }
            if let Some(v) = out.instance.as_mut() {
                v.push(id);
            }
        }
    }
    out
}

/// Mean of the owners' x, y, z, intensity: summed in `f64` in window order, rounded once.
fn mean_xyzi(xyzi: &[[f32; 4]], owners: &[u32]) -> [f32; 4] {
    let (mut x, mut y, mut z, mut i) = (0f64, 0f64, 0f64, 0f64);
    for &o in owners {
        let p = xyzi[o as usize];
        x += p[0] as f64;
        y += p[1] as f64;
        z += p[2] as f64;
        i += p[3] as f64;
    }
    let n = owners.len() as f64;
    [(x / n) as f32, (y / n) as f32, (z / n) as f32, (i / n) as f32]
}

/// The label (when the scan has labels) and instance id of a new point.
///
/// Label: the most frequent owner label (ties: lowest id) if its share reaches the threshold,
/// else ignore; ignore-labelled owners vote like any label. Instance: the winner's id when every
/// owner with the winning label has the same one, else 0; 0 for an ignore label. Without
/// semantic labels all owners count as carrying the winning label.
fn vote(
    plan: &RangeInterp,
    owners: &[u32],
    semantic: Option<&[u32]>,
    instance: Option<&[u32]>,
) -> (Option<u32>, u32) {
    let Some(sem) = semantic else {
        let id = instance.map_or(0, |ins| unanimous(owners.iter().map(|&o| ins[o as usize])));
        return (None, id);
    };
    let mut labels = [0u32; MAX_NEIGHBOURS];
    let mut counts = [0u32; MAX_NEIGHBOURS];
    let mut kinds = 0;
    for &o in owners {
        let l = sem[o as usize];
        match labels[..kinds].iter().position(|&x| x == l) {
            Some(j) => counts[j] += 1,
            None => {
                labels[kinds] = l;
                counts[kinds] = 1;
                kinds += 1;
            }
        }
    }
    let (mut winner, mut best) = (labels[0], counts[0]);
    for j in 1..kinds {
        if counts[j] > best || (counts[j] == best && labels[j] < winner) {
            (winner, best) = (labels[j], counts[j]);
        }
    }
    let label = if best as f64 / owners.len() as f64 >= plan.threshold { winner } else { plan.ignore_label };
    let id = match instance {
        Some(ins) if label != plan.ignore_label => {
            unanimous(owners.iter().filter(|&&o| sem[o as usize] == winner).map(|&o| ins[o as usize]))
        }
        _ => 0,
    };
    (Some(label), id)
}

/// The common value of a non-empty sequence, or 0 if the values differ.
fn unanimous(mut ids: impl Iterator<Item = u32>) -> u32 {
    let first = ids.next().unwrap_or(0);
    if ids.all(|i| i == first) {
        first
    } else {
        0
    }
}

/// The input scan with the new points appended and flagged created, at exact capacity.
fn assemble(scan: &Scan, fills: Fills) -> Scan {
    fn join<T: Copy>(a: &[T], b: &[T]) -> Vec<T> {
        let mut v = Vec::with_capacity(a.len() + b.len());
        v.extend_from_slice(a);
        v.extend_from_slice(b);
        v
    }
    let (n, m) = (scan.len(), fills.xyzi.len());
    let mut created = Vec::with_capacity(n + m);
    match &scan.created {
        Some(c) => created.extend_from_slice(c),
        None => created.resize(n, false),
    }
    created.resize(n + m, true);
    Scan {
        xyzi: join(&scan.xyzi, &fills.xyzi),
        extra_names: scan.extra_names.clone(),
        extra: join(&scan.extra, &fills.extra),
        semantic: scan.semantic.as_deref().zip(fills.semantic.as_deref()).map(|(a, b)| join(a, b)),
        instance: scan.instance.as_deref().zip(fills.instance.as_deref()).map(|(a, b)| join(a, b)),
        created: Some(created),
    }
}

#[cfg(test)]
mod tests;
