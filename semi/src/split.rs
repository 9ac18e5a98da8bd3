//! Label splits: which training scans keep their labels. Sampled uniformly by a seed (LaserMix's
//! "uniform split") and written as plain list files so a split can be inspected and shared.

use frnet::config_error::ConfigError;
use std::collections::HashMap;
use std::path::Path;

use frnet::train::ScanSet;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::SemiError;

/// The list files of a split folder.
pub const LABELED_FILE: &str = "labeled.txt";
pub const UNLABELED_FILE: &str = "unlabeled.txt";

fn list_text(list: &[usize], set: &ScanSet) -> String {
    let mut text = String::new();
    for &i in list {
        text.push_str(&set.refs[i].points.to_string_lossy());
        text.push('\n');
    }
    text
}

/// Indices into a training [`ScanSet`]; both lists ascending, disjoint, together every scan.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LabelSplit {
    pub labeled: Vec<usize>,
    pub unlabeled: Vec<usize>,
}

impl LabelSplit {
    /// `round(fraction · n)` scans (at least 1) chosen uniformly without replacement by `seed`.
    pub fn uniform(n: usize, fraction: f64, seed: u64) -> Result<Self, SemiError> {
        if !(fraction > 0.0 && fraction <= 1.0) {
            return Err(SemiError::Config(ConfigError::key(
                "semi.fraction",
                format!("{fraction} is not in (0, 1]"),
            )));
        }
        if n == 0 {
            return Err(SemiError::Config(ConfigError::key(
                "semi",
                "the training split has no scans to split",
            )));
        }
        let k = ((fraction * n as f64).round() as usize).clamp(1, n);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut labeled = rand::seq::index::sample(&mut rng, n, k).into_vec();
        labeled.sort_unstable();
        Ok(Self::from_labeled(n, labeled))
    }

    /// The split whose labeled scans are `labeled` (ascending, unique) out of `n`.
    fn from_labeled(n: usize, labeled: Vec<usize>) -> Self {
        let mut is_labeled = vec![false; n];
        labeled.iter().for_each(|&i| is_labeled[i] = true);
        let unlabeled = (0..n).filter(|&i| !is_labeled[i]).collect();
        Self { labeled, unlabeled }
    }

    /// The labeled subset of `set` as its own scan set (the labeled scans' mixing source).
    pub fn labeled_set(&self, set: &ScanSet) -> ScanSet {
        ScanSet::from_refs(set.kind, self.labeled.iter().map(|&i| set.refs[i].clone()).collect())
    }

    /// The unlabeled subset of `set`; its label files are never read.
    pub fn unlabeled_set(&self, set: &ScanSet) -> ScanSet {
        let refs =
            self.unlabeled.iter().map(|&i| frnet::data::ScanRef { labels: None, ..set.refs[i].clone() });
        ScanSet::from_refs(set.kind, refs.collect())
    }

    /// The unlabeled subset with its label files, for the pseudo-label diagnostics only (the
    /// mean-teacher step holds them apart from every scan it trains on; `semi.pseudo_truth`).
    pub fn unlabeled_set_with_truth(&self, set: &ScanSet) -> ScanSet {
        ScanSet::from_refs(set.kind, self.unlabeled.iter().map(|&i| set.refs[i].clone()).collect())
    }

    /// Writes `labeled.txt` and `unlabeled.txt` in `dir` (one scan's point-file path per line,
    /// atomically).
    pub fn write(&self, dir: &Path, set: &ScanSet) -> Result<(), SemiError> {
        for (name, list) in [(LABELED_FILE, &self.labeled), (UNLABELED_FILE, &self.unlabeled)] {
            let text = list_text(list, set);
            let path = dir.join(name);
            frnet::data::io::atomic_write(&path, text.as_bytes())
                .map_err(|e| SemiError::File { path, what: e.to_string() })?;
        }
        Ok(())
    }

    /// What `labeled.txt` holds: one point-file path a line.
    pub fn labeled_text(&self, set: &ScanSet) -> String {
        list_text(&self.labeled, set)
    }

    /// Reads a split written by [`LabelSplit::write`] back against `set`; a path not in `set`
    /// is an error naming the file and line.
    pub fn read(dir: &Path, set: &ScanSet) -> Result<Self, SemiError> {
        let index: HashMap<String, usize> =
            set.refs.iter().enumerate().map(|(i, r)| (r.points.to_string_lossy().into_owned(), i)).collect();
        let mut seen = vec![None::<&str>; set.len()];
        let mut labeled = Vec::new();
        for name in [LABELED_FILE, UNLABELED_FILE] {
            let path = dir.join(name);
            let text = std::fs::read_to_string(&path)
                .map_err(|e| SemiError::File { path: path.clone(), what: e.to_string() })?;
            for (n, line) in text.lines().enumerate() {
                let line = line.trim();
                if line.is_empty() {
                    continue;
                }
                let fail = |what: String| SemiError::File {
                    path: path.clone(),
                    what: format!("line {}: {what}", n + 1),
                };
                let &i = index
                    .get(line)
                    .ok_or_else(|| fail(format!("{line} is not a scan of the training set")))?;
                if let Some(first) = seen[i] {
                    return Err(fail(format!("{line} is already listed in {first}")));
                }
                seen[i] = Some(name);
                if name == LABELED_FILE {
                    labeled.push(i);
                }
            }
        }
        if let Some(i) = seen.iter().position(|s| s.is_none()) {
            let what = format!("{} is in neither list of the split", set.refs[i].points.display());
            return Err(SemiError::File { path: dir.to_path_buf(), what });
        }
        labeled.sort_unstable();
        Ok(Self::from_labeled(set.len(), labeled))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use frnet::data::{DatasetKind, ScanRef};

    fn set(n: usize) -> ScanSet {
        let refs = (0..n)
            .map(|i| ScanRef {
                points: format!("/data/sequences/00/velodyne/{i:06}.bin").into(),
                labels: Some(format!("/data/sequences/00/labels/{i:06}.label").into()),
                sequence: "00".into(),
                frame: format!("{i:06}"),
            })
            .collect();
        ScanSet::from_refs(DatasetKind::SemanticKitti, refs)
    }

    #[test]
    fn uniform_is_seeded_disjoint_and_sized() {
        let n = 1000;
        for (fraction, want) in [(0.01, 10), (0.1, 100), (0.2, 200), (0.5, 500), (1.0, 1000)] {
            let s = LabelSplit::uniform(n, fraction, 7).unwrap();
            assert_eq!(s.labeled.len(), want, "fraction {fraction}");
            assert_eq!(s.unlabeled.len(), n - want);
            let mut all: Vec<usize> = s.labeled.iter().chain(&s.unlabeled).copied().collect();
            all.sort_unstable();
            assert_eq!(all, (0..n).collect::<Vec<_>>(), "disjoint and covering");
            assert!(s.labeled.windows(2).all(|w| w[0] < w[1]) && s.unlabeled.windows(2).all(|w| w[0] < w[1]));
            assert_eq!(s, LabelSplit::uniform(n, fraction, 7).unwrap(), "same seed, same split");
        }
        assert_ne!(LabelSplit::uniform(n, 0.1, 7).unwrap(), LabelSplit::uniform(n, 0.1, 8).unwrap());
        // Uniform: the labeled scans spread over the whole range, not a prefix.
        let s = LabelSplit::uniform(n, 0.1, 7).unwrap();
        assert!(s.labeled.iter().filter(|&&i| i >= n / 2).count() > 30);
        // At least one labeled scan; bad fractions are errors naming the key.
        assert_eq!(LabelSplit::uniform(10, 0.01, 0).unwrap().labeled.len(), 1);
        for bad in [0.0, -0.1, 1.5, f64::NAN] {
            let e = LabelSplit::uniform(10, bad, 0).unwrap_err().to_string();
            assert!(e.starts_with("semi.fraction: "), "{e}");
        }
    }

    #[test]
    fn write_read_roundtrip_and_errors() {
        let dir = tempfile::tempdir().unwrap();
        let scans = set(20);
        let s = LabelSplit::uniform(20, 0.2, 3).unwrap();
        s.write(dir.path(), &scans).unwrap();
        let text = std::fs::read_to_string(dir.path().join(LABELED_FILE)).unwrap();
        assert_eq!(text.lines().count(), 4);
        assert!(text.lines().all(|l| l.ends_with(".bin")), "{text}");
        assert_eq!(LabelSplit::read(dir.path(), &scans).unwrap(), s);
        // A path the training set does not have: the file and line are named.
        let bad = format!("{text}/elsewhere/000001.bin\n");
        std::fs::write(dir.path().join(LABELED_FILE), bad).unwrap();
        let e = LabelSplit::read(dir.path(), &scans).unwrap_err().to_string();
        assert!(e.contains("labeled.txt: line 5: /elsewhere/000001.bin is not a scan"), "{e}");
        // A scan listed twice.
        let first = text.lines().next().unwrap();
        std::fs::write(dir.path().join(LABELED_FILE), format!("{text}{first}\n")).unwrap();
        let e = LabelSplit::read(dir.path(), &scans).unwrap_err().to_string();
        assert!(e.contains("line 5") && e.contains("already listed"), "{e}");
        // A scan in neither list.
        std::fs::write(dir.path().join(LABELED_FILE), text.lines().skip(1).collect::<Vec<_>>().join("\n"))
            .unwrap();
        let e = LabelSplit::read(dir.path(), &scans).unwrap_err().to_string();
        assert!(e.contains("in neither list"), "{e}");
    }
}
