//! Pseudo-labels from the teacher's softmax: argmax where the confidence reaches the threshold,
//! ignore elsewhere (LaserMix `pseudo_thr = 0.9`).

/// `probs` is `[n, classes]` row-major softmax; the ignore class itself is never chosen.
pub fn pseudo_labels(probs: &[f32], classes: usize, threshold: f32, ignore: u32) -> Vec<u32> {
    todo!("helper A: {} {classes} {threshold} {ignore}", probs.len())
}
