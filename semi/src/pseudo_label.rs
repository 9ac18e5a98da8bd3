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

#[cfg(test)]
mod tests {
    use super::*;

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
