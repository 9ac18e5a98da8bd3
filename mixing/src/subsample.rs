//! Random point subsampling to a budget: what a CPU-scale trainer does to every scan before
//! the rest of the pipeline (`data.max_points`), as an operation so that a logged plan replays it.
//!
//! Not in the authors' pipelines (they train on every point). The plan holds the ChaCha8 seed
//! and stream of the draw rather than the kept indices, so it stays a few bytes for any scan.

use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::op::Transform;
use crate::pipeline::sample_rng;
use crate::scan::Scan;

/// Keeps `max_points` points drawn uniformly without replacement, in scan order; a scan with
/// no more points passes unchanged.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Subsample {
    pub max_points: usize,
}

impl Default for Subsample {
    fn default() -> Self {
        Self { max_points: 100_000 }
    }
}

impl Subsample {
    pub fn validate(&self) -> Result<()> {
        check_keep(self.max_points)
    }
}

/// The kept points are `rand::seq::index::sample(len, keep)` on ChaCha8 stream `(seed, stream)`
/// ([`sample_rng`]), sorted.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SubsamplePlan {
    pub seed: u64,
    pub stream: u64,
    pub keep: usize,
}

impl SubsamplePlan {
    /// The indices kept from a scan of `len` points (all of them when `len <= keep`).
    pub fn indices(&self, len: usize) -> Vec<usize> {
        if len <= self.keep {
            return (0..len).collect();
        }
        let mut rng = sample_rng(self.seed, self.stream);
        let mut keep = rand::seq::index::sample(&mut rng, len, self.keep).into_vec();
        keep.sort_unstable();
        keep
    }
}

impl Transform for Subsample {
    type Plan = SubsamplePlan;
    fn sample<R: Rng + ?Sized>(&self, rng: &mut R, scan: &Scan) -> Result<SubsamplePlan> {
        scan.check_input("scan")?;
        check_keep(self.max_points)?;
        Ok(SubsamplePlan { seed: rng.random(), stream: 0, keep: self.max_points })
    }
    fn apply(&self, plan: &SubsamplePlan, scan: &Scan) -> Result<Scan> {
        scan.check_input("scan")?;
        check_keep(plan.keep)?;
        if scan.len() <= plan.keep {
            return Ok(scan.clone());
        }
        Ok(scan.select(&plan.indices(scan.len())))
    }
}

fn check_keep(keep: usize) -> Result<()> {
    if keep == 0 {
        return Err(Error::Invalid {
            key: "subsample.max_points",
            value: "0".into(),
            reason: "must be >= 1",
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn scan(n: usize) -> Scan {
        let pts = (0..n).map(|i| [i as f32, 1.0, -1.0, 0.5]).collect();
        Scan::from_xyzi(pts).with_labels((0..n as u32).collect(), None).unwrap()
    }

    #[test]
    fn keeps_distinct_points_in_order_with_their_labels() {
        let s = scan(1000);
        let plan = SubsamplePlan { seed: 7, stream: 3, keep: 100 };
        let out = Subsample::default().apply(&plan, &s).unwrap();
        assert_eq!(out.len(), 100);
        let xs: Vec<f32> = out.xyzi.iter().map(|p| p[0]).collect();
        assert!(xs.windows(2).all(|w| w[0] < w[1]), "sorted, distinct");
        let sem = out.semantic.unwrap();
        assert!(xs.iter().zip(&sem).all(|(&x, &l)| x == l as f32), "labels travel with points");
        // Another stream keeps other points; the same plan the same ones.
        let other = SubsamplePlan { stream: 4, ..plan.clone() };
        assert_ne!(other.indices(1000), plan.indices(1000));
        assert_eq!(Subsample { max_points: 1 }.apply(&plan, &s).unwrap().xyzi, out.xyzi);
    }

    #[test]
    fn a_scan_within_budget_passes_unchanged_and_zero_is_refused() {
        let s = scan(50);
        let plan = SubsamplePlan { seed: 1, stream: 0, keep: 50 };
        assert_eq!(Subsample::default().apply(&plan, &s).unwrap(), s);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let err = Subsample { max_points: 0 }.sample(&mut rng, &s).unwrap_err().to_string();
        assert!(err.contains("subsample.max_points"), "{err}");
    }
}
