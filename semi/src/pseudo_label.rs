//! Pseudo-labels from the teacher's softmax: argmax where the confidence reaches the threshold,
//! ignore elsewhere (LaserMix `pseudo_thr = 0.9`).

/// `probs` is `[n, classes]` row-major softmax; the ignore class itself is never chosen.
///
/// The confidence is the best non-ignore class's probability; a point keeps that class when
/// the confidence is at least `threshold` (LaserMix masks `max_prob < thr`, so equality keeps).
pub fn pseudo_labels(probs: &[f32], classes: usize, threshold: f32, ignore: u32) -> Vec<u32> {
    assert!(classes > 0 && probs.len().is_multiple_of(classes), "probs is not [n, {classes}]");
    let skip = ignore as usize;
    probs
        .chunks(classes)
        .map(|row| {
            let best = row.iter().enumerate().filter(|&(k, _)| k != skip).fold(
                None::<(usize, f32)>,
                |acc, (k, &p)| match acc {
                    Some((_, bp)) if bp >= p => acc,
                    _ => Some((k, p)),
                },
            );
            match best {
                Some((k, p)) if p >= threshold => k as u32,
                _ => ignore,
            }
        })
        .collect()
}

/// How the teacher's pseudo-labels of a batch fare: what passed the threshold, per class, and
/// (where the unlabeled scans' ground truth exists, a diagnostic only) how right they are.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PseudoStats {
    /// Per class: the share of the points whose best class it is that passed the threshold
    /// (`None` for a class no point chose).
    pub kept_by_class: Vec<Option<f64>>,
    /// Kept pseudo-labels equal to the ground truth, over kept points with ground truth.
    pub precision: Option<f64>,
    /// Kept and correct, over the points with ground truth.
    pub recall: Option<f64>,
    /// The teacher's argmax against the ground truth, over the points with ground truth.
    pub teacher_accuracy: Option<f64>,
}

impl PseudoStats {
    /// `labels` from [`pseudo_labels`] over `probs`; `truth` (ignore = no ground truth) when
    /// known. Only these numbers leave: the ground truth never reaches a scan or a loss.
    pub fn of(probs: &[f32], classes: usize, ignore: u32, labels: &[u32], truth: Option<&[u32]>) -> Self {
        let best = pseudo_labels(probs, classes, 0.0, ignore);
        let mut chose = vec![0u64; classes];
        let mut kept = vec![0u64; classes];
        for (&b, &l) in best.iter().zip(labels) {
            if let Some(c) = chose.get_mut(b as usize) {
                *c += 1;
                kept[b as usize] += (l != ignore) as u64;
            }
        }
        let kept_by_class =
            chose.iter().zip(&kept).map(|(&n, &k)| (n > 0).then(|| k as f64 / n as f64)).collect();
        let ratio = |a: u64, b: u64| (b > 0).then(|| a as f64 / b as f64);
        let (mut precision, mut recall, mut teacher_accuracy) = (None, None, None);
        if let Some(truth) = truth {
            let (mut known, mut kept_known, mut correct, mut argmax_right) = (0u64, 0u64, 0u64, 0u64);
            for ((&t, &l), &b) in truth.iter().zip(labels).zip(&best) {
                if t == ignore {
                    continue;
                }
                known += 1;
                argmax_right += (b == t) as u64;
                if l != ignore {
                    kept_known += 1;
                    correct += (l == t) as u64;
                }
            }
            precision = ratio(correct, kept_known);
            recall = ratio(correct, known);
            teacher_accuracy = ratio(argmax_right, known);
        }
        Self { kept_by_class, precision, recall, teacher_accuracy }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stats_against_hand_counts() {
        // 3 classes, ignore 2. Rows: kept 0, rejected 1 (best 1), kept 1, rejected 0 (best 0).
        let probs = [0.95, 0.05, 0.0, 0.3, 0.6, 0.1, 0.0, 0.92, 0.08, 0.5, 0.4, 0.1];
        let labels = pseudo_labels(&probs, 3, 0.9, 2);
        assert_eq!(labels, vec![0, 2, 1, 2]);
        let truth = [0, 1, 0, 2]; // the third is wrong, the fourth has no ground truth
        let s = PseudoStats::of(&probs, 3, 2, &labels, Some(&truth));
        assert_eq!(s.kept_by_class, vec![Some(0.5), Some(0.5), None]);
        assert_eq!(s.precision, Some(0.5)); // 1 of 2 kept are right
        assert_eq!(s.recall, Some(1.0 / 3.0)); // 1 of 3 known
        assert_eq!(s.teacher_accuracy, Some(2.0 / 3.0)); // argmax 0, 1, 1 vs 0, 1, 0
        let blind = PseudoStats::of(&probs, 3, 2, &labels, None);
        assert_eq!((blind.precision, blind.recall, blind.teacher_accuracy), (None, None, None));
    }

    #[test]
    fn threshold_boundary_and_ignore_class() {
        // 3 classes, class 2 is ignore.
        let probs = [
            0.9, 0.05, 0.05, // exactly at the threshold: kept
            0.05, 0.89, 0.06, // below: ignore
            0.02, 0.03, 0.95, // the ignore class is the most likely: best of the rest (0.03) fails
            0.5, 0.5, 0.0, // a tie keeps the first class (threshold 0.5 below)
        ];
        assert_eq!(pseudo_labels(&probs[..9], 3, 0.9, 2), vec![0, 2, 2]);
        assert_eq!(pseudo_labels(&probs, 3, 0.5, 2)[3], 0);
        // Threshold 0 keeps every point, and still never picks the ignore class.
        assert_eq!(pseudo_labels(&probs, 3, 0.0, 2), vec![0, 1, 1, 0]);
        // Threshold 1 keeps only certainty.
        assert_eq!(pseudo_labels(&[1.0, 0.0, 0.0, 0.999, 0.001, 0.0], 3, 1.0, 2), vec![0, 2]);
        // An ignore id outside the classes skips nothing.
        assert_eq!(pseudo_labels(&[0.1, 0.9], 2, 0.9, 19), vec![1]);
    }
}
