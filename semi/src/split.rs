//! Label splits: which training scans keep their labels. Sampled uniformly by a seed (LaserMix's
//! "uniform split") and written as plain list files so a split can be inspected and shared.

use std::path::Path;

use frnet::train::ScanSet;

use crate::SemiError;

/// Indices into a training [`ScanSet`]; both lists ascending, disjoint, together every scan.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LabelSplit {
    pub labeled: Vec<usize>,
    pub unlabeled: Vec<usize>,
}

impl LabelSplit {
    /// `round(fraction · n)` scans (at least 1) chosen uniformly without replacement by `seed`.
    pub fn uniform(n: usize, fraction: f64, seed: u64) -> Result<Self, SemiError> {
        todo!("helper A: {n} {fraction} {seed}")
    }

    /// Writes `labeled.txt` and `unlabeled.txt` in `dir` (one scan's point-file path per line,
    /// atomically).
    pub fn write(&self, dir: &Path, set: &ScanSet) -> Result<(), SemiError> {
        todo!("helper A: {} {}", dir.display(), set.len())
    }

    /// Reads a split written by [`LabelSplit::write`] back against `set`; a path not in `set`
    /// is an error naming the file and line.
    pub fn read(dir: &Path, set: &ScanSet) -> Result<Self, SemiError> {
        todo!("helper A: {} {}", dir.display(), set.len())
    }
}
