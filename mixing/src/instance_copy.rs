//! InstanceCopy (FRNet's training pipeline, design doc `frnet-architecture.md` §5 step 5):
//! append every point of scan B whose class is in a list, class by class in the authors' order.
//!
//! As the authors do, there is no collision check and no placement: B's points of the listed
//! classes are appended to A where they are, marked created so evaluation can drop them.

use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::op::Mixer;
use crate::scan::{class_indices, gather, Scan};

/// The authors' SemanticKITTI list (training ids): bicycle, motorcycle, truck, other-vehicle,
/// person, bicyclist, motorcyclist, other-ground, trunk, pole, traffic-sign.
pub const KITTI_CLASSES: [u32; 11] = [1, 2, 3, 4, 5, 6, 7, 11, 15, 17, 18];
/// The authors' nuScenes list (training ids 0..=9, barrier … truck).
pub const NUSCENES_CLASSES: [u32; 10] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9];

/// InstanceCopy settings: the classes whose points are copied from scan B into scan A
/// (default: [`KITTI_CLASSES`]).
///
/// # Example
///
/// ```
/// use mixing::{InstanceCopy, Mixer, Scan};
/// use rand::SeedableRng;
///
/// let a = Scan::from_xyzi(vec![[5.0, 0.0, -1.0, 0.1]]).with_labels(vec![0], None)?;
/// let b = Scan::from_xyzi(vec![[8.0, 1.0, 0.0, 0.2], [9.0, 2.0, 0.0, 0.3], [7.0, -3.0, 0.5, 0.4]])
///     .with_labels(vec![5, 0, 5], None)?;
/// let copy = InstanceCopy { classes: vec![5] };
/// let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
/// let (plan, out) = copy.run(&mut rng, &a, &b)?;
/// assert_eq!(plan.classes, [5]); // nothing is random
/// // All of A, then B's two class-5 points, marked created.
/// assert_eq!(out.xyzi, [a.xyzi[0], b.xyzi[0], b.xyzi[2]]);
/// assert_eq!(out.created_count(), 2);
/// assert_eq!(out.original_indices(), [0]);
/// # Ok::<(), mixing::Error>(())
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct InstanceCopy {
    /// Training ids whose points are copied, in this order (a repeated id is copied again).
    pub classes: Vec<u32>,
}

impl Default for InstanceCopy {
    fn default() -> Self {
        Self { classes: KITTI_CLASSES.to_vec() }
    }
}

/// The class list (InstanceCopy draws nothing; the pipeline draws which scan is B).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InstanceCopyPlan {
    pub classes: Vec<u32>,
}

impl Mixer for InstanceCopy {
    type Plan = InstanceCopyPlan;

    /// Copies the class list; nothing is random.
    fn sample<R: Rng + ?Sized>(&self, _rng: &mut R, a: &Scan, b: &Scan) -> Result<InstanceCopyPlan> {
        Scan::check_pair(a, b)?;
        Ok(InstanceCopyPlan { classes: self.classes.clone() })
    }

    /// All of A, then B's points whose class is in the list, marked created: class by class in
    /// list order, each class in B's point order. This follows the authors' `InstanceCopy`,
    /// which concatenates the classes in list order, so a class listed twice is copied twice,
    /// as theirs.
    fn apply(&self, plan: &InstanceCopyPlan, a: &Scan, b: &Scan) -> Result<Scan> {
        Scan::check_pair(a, b)?;
        let semantic = b.semantic.as_deref().ok_or(Error::Invalid {
            key: "labels",
            value: "none".into(),
            reason: "InstanceCopy needs scan B's semantic labels",
        })?;
        let ib = class_indices(semantic, &plan.classes);
        let ia: Vec<usize> = (0..a.len()).collect();
        let mut out = gather(a, &ia, b, &ib);
        let created = out.created.get_or_insert_with(|| vec![false; a.len() + ib.len()]);
        created[a.len()..].fill(true);
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    use super::*;
    use crate::test_util::{real_pair, row_key, synthetic};

    #[test]
    fn appends_listed_classes_marked_created() {
        let (mut a, b) = (synthetic(31, 1000), synthetic(32, 900));
        a.created = Some((0..a.len()).map(|i| i % 5 == 0).collect());
        let plan = InstanceCopyPlan { classes: vec![7, 1, 18, 1] };
        let out = InstanceCopy::default().apply(&plan, &a, &b).unwrap();
        out.check_lengths().unwrap();
        let sem = b.semantic.as_ref().unwrap();
        // Class by class in list order, each in point order; class 1 is listed, so copied, twice.
        let want: Vec<usize> =
            [7, 1, 18, 1].iter().flat_map(|&c| (0..b.len()).filter(move |&i| sem[i] == c)).collect();
        let ones = sem.iter().filter(|&&s| s == 1).count();
        assert!(ones > 0 && want.iter().filter(|&&i| sem[i] == 1).count() == 2 * ones);
        assert_eq!(out.len(), a.len() + want.len());
        for i in 0..a.len() {
            assert_eq!(row_key(&out, i), row_key(&a, i));
        }
        for (j, &i) in want.iter().enumerate() {
            let (bits, s, inst, created) = row_key(&out, a.len() + j);
            let (bb, bs, binst, _) = row_key(&b, i);
            assert_eq!((bits, s, inst, created), (bb, bs, binst, true));
        }
        assert_eq!(out.created_count(), a.created_count() + want.len());
    }

    #[test]
    fn known_answer_and_large_ids() {
        let a = Scan::from_xyzi(vec![[1.0, 0.0, 0.0, 0.0]]).with_labels(vec![40], None).unwrap();
        let b = Scan::from_xyzi(vec![[2.0, 0.0, 0.0, 0.0], [3.0, 0.0, 0.0, 0.0], [4.0, 0.0, 0.0, 0.0]])
            .with_labels(vec![10, 70_000, 11], None)
            .unwrap();
        let out =
            InstanceCopy::default().apply(&InstanceCopyPlan { classes: vec![11, 70_000] }, &a, &b).unwrap();
        // Class 11's point first, as listed, though it comes after class 70 000's in B.
        assert_eq!(out.xyzi.iter().map(|p| p[0]).collect::<Vec<_>>(), [1.0, 4.0, 3.0]);
        assert_eq!(out.semantic.as_deref(), Some(&[40, 11, 70_000][..]));
        assert_eq!(out.created.as_deref(), Some(&[false, true, true][..]));
        let twice =
            InstanceCopy::default().apply(&InstanceCopyPlan { classes: vec![11, 10, 11] }, &a, &b).unwrap();
        assert_eq!(twice.xyzi.iter().map(|p| p[0]).collect::<Vec<_>>(), [1.0, 4.0, 2.0, 4.0]);
        let none = InstanceCopy::default().apply(&InstanceCopyPlan { classes: vec![] }, &a, &b).unwrap();
        assert_eq!(none.xyzi, a.xyzi);
        assert_eq!(none.created_count(), 0);
    }

    #[test]
    fn plan_replays() {
        let (a, b) = (synthetic(33, 500), synthetic(34, 500));
        let ic = InstanceCopy { classes: NUSCENES_CLASSES.to_vec() };
        let (plan, out) = ic.run(&mut ChaCha8Rng::seed_from_u64(1), &a, &b).unwrap();
        assert_eq!(plan.classes, NUSCENES_CLASSES);
        assert_eq!(plan, ic.sample(&mut ChaCha8Rng::seed_from_u64(2), &a, &b).unwrap());
        let back: InstanceCopyPlan = serde_json::from_str(&serde_json::to_string(&plan).unwrap()).unwrap();
        let replay = InstanceCopy::default().apply(&back, &a, &b).unwrap();
        assert_eq!(serde_json::to_vec(&replay).unwrap(), serde_json::to_vec(&out).unwrap());
    }

    #[test]
    fn errors() {
        let (a, b) = (synthetic(1, 20), synthetic(2, 20));
        let ic = InstanceCopy::default();
        let plan = InstanceCopyPlan { classes: vec![1] };
        let (mut ua, mut ub) = (a.clone(), b.clone());
        ua.semantic = None;
        ub.semantic = None;
        assert!(ic.apply(&plan, &ua, &ub).unwrap_err().to_string().contains("invalid labels"));
        assert!(ic.apply(&plan, &a, &ub).unwrap_err().to_string().contains("invalid labels"));
        assert!(ic.apply(&plan, &a, &Scan::default()).unwrap_err().to_string().contains("scan B"));
        assert!(ic.sample(&mut ChaCha8Rng::seed_from_u64(0), &Scan::default(), &b).is_err());
    }

    #[test]
    fn real_scan_pair() {
        let Some((a, b)) = real_pair() else { return };
        // Raw SemanticKITTI ids: 10 car, 80 pole.
        let out = InstanceCopy::default().apply(&InstanceCopyPlan { classes: vec![10, 80] }, &a, &b).unwrap();
        let sem = b.semantic.as_ref().unwrap();
        let want: Vec<usize> =
            [10, 80].iter().flat_map(|&c| (0..b.len()).filter(move |&i| sem[i] == c)).collect();
        assert_eq!(out.len(), a.len() + want.len());
        let b_marked = b.select(&want).mark_created();
        for j in 0..want.len() {
            assert_eq!(row_key(&out, a.len() + j), row_key(&b_marked, j));
        }
    }
}
