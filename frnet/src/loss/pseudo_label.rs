//! Frustum pseudo-labels, the 2D target of FRNet's auxiliary heads (design `frnet-architecture.md`
//! §2, F: frnet/models/data_preprocessors/data_preprocessor.py).
//!
//! The authors average one-hot labels per occupied cell and take the argmax; counting votes per
//! (cell, class) and taking the first maximum is the same vote in O(points + pixels·classes), with
//! no sort-based `unique`.

/// Majority label of the points in each frustum cell.
///
/// `labels[i]` is point i's class; `pixel_of_point[i]` its flat pixel index `b·H·W + v·W + u`, or
/// `u32::MAX` for a point outside the image (skipped). Returns `num_pixels` labels: each occupied
/// cell gets the class with the most points, **the ignore class voting like any other**, and ties
/// go to the lowest class id (the authors' argmax takes the first maximum); cells with no point get
/// `ignore_index`.
///
/// Labels are expected in `0..num_classes`. A label equal to `ignore_index` is also accepted when
/// `ignore_index >= num_classes` (e.g. 255); it votes too and, being the largest id, loses ties.
///
/// # Panics
/// If the slices differ in length, a pixel index is `>= num_pixels` (and not `u32::MAX`), or a
/// label is out of range as above: all are preprocessing bugs, not data conditions.
pub fn frustum_pseudo_labels(
    labels: &[u32],
    pixel_of_point: &[u32],
    num_pixels: usize,
    num_classes: usize,
    ignore_index: u32,
) -> Vec<u32> {
    frustum_votes(labels, pixel_of_point, num_pixels, num_classes, ignore_index, true)
}

/// [`frustum_pseudo_labels`] where the ignore class may abstain: with `ignore_votes = false`
/// an ignore point casts no vote, so a cell takes the majority of its labelled points and is
/// ignore only when it has none. Mixed scans use this (our reading, semi/README.md): a point
/// whose pseudo-label was rejected is unknown, not a vote for "ignore".
pub fn frustum_votes(
    labels: &[u32],
    pixel_of_point: &[u32],
    num_pixels: usize,
    num_classes: usize,
    ignore_index: u32,
    ignore_votes: bool,
) -> Vec<u32> {
    assert_eq!(labels.len(), pixel_of_point.len(), "frustum_pseudo_labels: labels vs pixel_of_point length");
    // One extra vote slot, after the real classes, for an ignore index outside 0..num_classes.
    let extra = (ignore_index as usize >= num_classes) as usize;
    let slots = num_classes + extra;
    let slot_of = |l: u32| -> usize {
        if (l as usize) < num_classes {
            l as usize
        } else if l == ignore_index {
            num_classes
        } else {
            panic!("frustum_pseudo_labels: label {l} is >= {num_classes} classes and is not the ignore index")
        }
    };
    let mut counts = vec![0u32; num_pixels * slots];
    for (&l, &px) in labels.iter().zip(pixel_of_point) {
        if px == u32::MAX || (!ignore_votes && l == ignore_index) {
            continue;
        }
        let px = px as usize;
        assert!(px < num_pixels, "frustum_pseudo_labels: pixel {px} >= {num_pixels} pixels");
        counts[px * slots + slot_of(l)] += 1;
    }
    counts
        .chunks_exact(slots.max(1))
        .map(|votes| {
            // First maximum wins: strict `>` keeps the lowest slot on ties.
            let (mut best, mut best_n) = (0usize, 0u32);
            for (k, &n) in votes.iter().enumerate() {
                if n > best_n {
                    (best, best_n) = (k, n);
                }
            }
            match (best_n, best) {
                (0, _) => ignore_index,
                (_, k) if k == num_classes => ignore_index,
                (_, k) => k as u32,
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn abstaining_ignore_points_leave_the_majority_to_labelled_ones() {
        // Cell 0: three ignore points (19) and one of class 4; cell 1: only ignore points.
        let (labels, pixels) = ([19, 19, 19, 4, 19, 19], [0, 0, 0, 0, 1, 1]);
        assert_eq!(frustum_votes(&labels, &pixels, 2, 20, 19, true), vec![19, 19]);
        assert_eq!(frustum_votes(&labels, &pixels, 2, 20, 19, false), vec![4, 19]);
        // With an ignore id outside the classes (255) the same holds.
        assert_eq!(frustum_votes(&[255, 255, 2], &[0, 0, 0], 1, 3, 255, false), vec![2]);
    }

    /// Cells: 0 = tie 3 vs 1 (two votes each) -> 1; 1 = ignore (19) majority -> 19; 2 = empty -> 19;
    /// 3 = single point of class 5; a point outside the image (u32::MAX) must not vote.
    #[test]
    fn known_answer() {
        let labels = [3, 1, 3, 1, 19, 19, 2, 5, 7];
        let pixels = [0, 0, 0, 0, 1, 1, 1, 3, u32::MAX];
        let got = frustum_pseudo_labels(&labels, &pixels, 4, 20, 19);
        assert_eq!(got, vec![1, 19, 19, 5]);
    }

    /// A point outside the image would otherwise flip cell 0's vote.
    #[test]
    fn outside_points_are_skipped() {
        let got = frustum_pseudo_labels(&[4, 6, 6], &[0, u32::MAX, u32::MAX], 1, 20, 19);
        assert_eq!(got, vec![4]);
    }

    /// An ignore index outside the class range (255) still votes, and loses ties.
    #[test]
    fn ignore_index_outside_class_range() {
        let got = frustum_pseudo_labels(&[255, 255, 2, 255, 2], &[0, 0, 0, 1, 1], 3, 3, 255);
        assert_eq!(got, vec![255, 2, 255]);
    }

    /// Against a naive per-cell vote (collect the labels, count every class, first maximum).
    #[test]
    fn matches_naive_vote() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let (n, pixels, classes) = (2000, 300, 6);
        let labels: Vec<u32> = (0..n).map(|_| rng.random_range(0..classes as u32)).collect();
        let pix: Vec<u32> = (0..n)
            .map(|_| if rng.random_bool(0.1) { u32::MAX } else { rng.random_range(0..pixels as u32) })
            .collect();
        let got = frustum_pseudo_labels(&labels, &pix, pixels, classes, 5);
        for (cell, &g) in got.iter().enumerate() {
            let mine: Vec<u32> = (0..n).filter(|&i| pix[i] == cell as u32).map(|i| labels[i]).collect();
            let want = if mine.is_empty() {
                5
            } else {
                let count = |k: u32| mine.iter().filter(|&&l| l == k).count();
                let best = (0..classes as u32).map(count).max().unwrap();
                (0..classes as u32).find(|&k| count(k) == best).unwrap()
            };
            assert_eq!(g, want, "cell {cell}");
        }
    }

    #[test]
    #[should_panic(expected = "pixel")]
    fn pixel_out_of_range_panics() {
        frustum_pseudo_labels(&[0], &[4], 4, 20, 19);
    }

    /// Paper scale: 500k points into 4·64·512 cells with 20 classes stays well under a frame time.
    #[test]
    fn large_input_is_fast() {
        let n = 500_000;
        let num_pixels = 4 * 64 * 512;
        let labels: Vec<u32> = (0..n).map(|i| (i * 7 % 20) as u32).collect();
        let pix: Vec<u32> = (0..n).map(|i| ((i as u64 * 2_654_435_761) % num_pixels as u64) as u32).collect();
        let t = std::time::Instant::now();
        let out = frustum_pseudo_labels(&labels, &pix, num_pixels, 20, 19);
        let dt = t.elapsed();
        assert_eq!(out.len(), num_pixels);
        assert!(dt.as_secs_f64() < 0.5, "took {dt:?}");
    }
}
