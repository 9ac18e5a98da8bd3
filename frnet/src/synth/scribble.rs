//! Scribble annotations in the style of ScribbleKITTI (Unal et al., CVPR 2022: 8.06 % of points
//! labelled along annotator strokes).
//!
//! Every surface of the world carries one [`Stroke`], fixed in the world (for a moving object,
//! in the object's own frame), so a scribble stays put across the scans of a sequence:
//! a wavy band along each ground strip and a band along each object's long axis. A point keeps
//! its label when it lies inside its surface's stroke; all other points become 0 (unlabeled).

/// A stroke: the set of surface points that keep their label.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Stroke {
    /// Never labelled.
    None,
    /// `|n·p − d| < half_width`: a band around the plane through the object's long axis
    /// (n = +z for horizontally long objects, a horizontal axis for tall thin ones).
    Band { n: [f32; 3], d: f32, half_width: f32 },
    /// A wavy line along x on the ground: `|y − (y0 + amp·sin(k·x + phase))| < half_width`.
    Wave { y0: f32, amp: f32, k: f32, phase: f32, half_width: f32 },
}

impl Stroke {
    /// A horizontal band at height `z` (the long axis of a car, a façade, a fence).
    pub fn horizontal(z: f32, half_width: f32) -> Self {
        Stroke::Band { n: [0.0, 0.0, 1.0], d: z, half_width }
    }

    /// A vertical band through the axis of a tall object at `x` (a pole, a trunk, a person),
    /// i.e. the points within `half_width` of the plane x = const that faces the street.
    pub fn vertical(x: f32, half_width: f32) -> Self {
        Stroke::Band { n: [1.0, 0.0, 0.0], d: x, half_width }
    }

    /// Whether the point `p` (world frame at scan 0, i.e. a mover's own frame) is scribbled.
    #[inline]
    pub fn keeps(&self, p: [f32; 3]) -> bool {
        match *self {
            Stroke::None => false,
            Stroke::Band { n, d, half_width } => {
                (n[0] * p[0] + n[1] * p[1] + n[2] * p[2] - d).abs() < half_width
            }
            Stroke::Wave { y0, amp, k, phase, half_width } => {
                (p[1] - (y0 + amp * (k * p[0] + phase).sin())).abs() < half_width
            }
        }
    }
}

/// Scribble labels: `full[i]` where `keep[i]`, else 0 (unlabeled).
pub fn scribble_labels(full: &[u32], keep: &[bool]) -> Vec<u32> {
    full.iter().zip(keep).map(|(&l, &k)| if k { l } else { 0 }).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bands_and_waves() {
        let h = Stroke::horizontal(1.0, 0.1);
        assert!(h.keeps([5.0, 3.0, 1.05]) && !h.keeps([5.0, 3.0, 1.2]));
        let v = Stroke::vertical(2.0, 0.05);
        assert!(v.keeps([2.01, -7.0, 4.0]) && !v.keeps([2.1, -7.0, 4.0]));
        let w = Stroke::Wave { y0: 1.0, amp: 0.5, k: 1.0, phase: 0.0, half_width: 0.1 };
        let x = std::f32::consts::FRAC_PI_2;
        assert!(w.keeps([x, 1.5, 0.0]) && !w.keeps([x, 1.0, 0.0]));
        assert!(!Stroke::None.keeps([0.0; 3]));
        assert_eq!(scribble_labels(&[40, 50, 10], &[true, false, true]), vec![40, 0, 10]);
    }
}
