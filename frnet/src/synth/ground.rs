//! The analytic ground: a piecewise-flat profile across a straight street along +x (road,
//! parking lanes, curb step up to the sidewalk, terrain beyond), with painted lane markings.
//!
//! The height depends on y only, so a ray is intersected by walking the strips it crosses;
//! a ray that reaches a step up below the next strip's height hits the vertical face (the
//! curb), which carries the label of the higher strip (curb faces are sidewalk, as in
//! SemanticKITTI).

use super::geometry::V3;
use super::scribble::Stroke;

/// One strip of the street cross-section, `y0 <= y < y1`, at height `z`.
#[derive(Debug, Clone, PartialEq)]
pub struct Strip {
    pub y0: f32,
    pub y1: f32,
    pub z: f32,
    /// SemanticKITTI raw id (40 road, 44 parking, 48 sidewalk, 72 terrain, 49 other-ground).
    pub label: u16,
    /// Label of the vertical face rising to this strip (a curb is sidewalk, 48).
    pub face_label: u16,
    pub refl: f32,
    pub stroke: Stroke,
}

/// A painted line along x at `y` (raw id 60, lane-marking), solid or dashed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Marking {
    pub y: f32,
    pub half_width: f32,
    /// `(period, painted length)` of a dashed line; `None` for a solid line.
    pub dash: Option<(f32, f32)>,
    pub phase: f32,
}

impl Marking {
    pub fn covers(&self, x: f32, y: f32) -> bool {
        if (y - self.y).abs() > self.half_width {
            return false;
        }
        match self.dash {
            None => true,
            Some((period, on)) => (x - self.phase).rem_euclid(period) < on,
        }
    }
}

/// The street cross-section: contiguous strips sorted by y, the outermost reaching ±∞.
#[derive(Debug, Clone, PartialEq)]
pub struct Ground {
    pub strips: Vec<Strip>,
    pub markings: Vec<Marking>,
}

/// A ground hit: distance, outward normal and the index of the strip that was hit.
pub type GroundHit = (f32, V3, usize);

impl Ground {
    /// Index of the strip holding `y`.
    pub fn strip_at(&self, y: f32) -> usize {
        let k = self.strips.partition_point(|s| s.y1 <= y);
        k.min(self.strips.len() - 1)
    }

    /// Nearest hit of the ray from `origin` (world) along unit `d` with `t < tmax`.
    ///
    /// The origin must be above the ground of its own strip.
    pub fn intersect(&self, origin: [f64; 3], d: V3, tmax: f32) -> Option<GroundHit> {
        let (oy, oz) = (origin[1] as f32, origin[2] as f32);
        let mut k = self.strip_at(oy);
        let mut t_in = 0.0f32;
        loop {
            let s = &self.strips[k];
            let t_out = if d[1] > 1e-9 {
                (s.y1 - oy) / d[1]
            } else if d[1] < -1e-9 {
                (s.y0 - oy) / d[1]
            } else {
                f32::INFINITY
            };
            if d[2] < 0.0 {
                let t = (s.z - oz) / d[2];
                if t >= t_in && t <= t_out {
                    return (t < tmax).then_some((t, [0.0, 0.0, 1.0], k));
                }
            }
            if t_out >= tmax || !t_out.is_finite() {
                return None;
            }
            let next = if d[1] > 0.0 { k + 1 } else { k.wrapping_sub(1) };
            if next >= self.strips.len() {
                return None;
            }
            let z_ray = oz + d[2] * t_out;
            if z_ray < self.strips[next].z {
                // A step up reached below its top: the vertical face, labelled as the higher strip.
                return Some((t_out, [0.0, -d[1].signum(), 0.0], next));
            }
            k = next;
            t_in = t_out;
        }
    }

    /// Whether a point of the road or parking surface lies on a painted marking.
    pub fn marked(&self, x: f32, y: f32) -> bool {
        self.markings.iter().any(|m| m.covers(x, y))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn strip(y0: f32, y1: f32, z: f32, label: u16) -> Strip {
        Strip { y0, y1, z, label, face_label: label, refl: 0.5, stroke: Stroke::None }
    }

    fn street() -> Ground {
        Ground {
            strips: vec![
                strip(-1e4, -5.0, 0.15, 48),
                strip(-5.0, 5.0, 0.0, 40),
                strip(5.0, 8.0, 0.15, 48),
                strip(8.0, 1e4, 0.2, 72),
            ],
            markings: vec![Marking { y: 0.0, half_width: 0.1, dash: Some((9.0, 3.0)), phase: 0.0 }],
        }
    }

    fn unit(v: V3) -> V3 {
        let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        [v[0] / n, v[1] / n, v[2] / n]
    }

    #[test]
    fn flat_road_hit() {
        let g = street();
        let d = unit([10.0, 0.0, -1.73]);
        let (t, n, k) = g.intersect([0.0, 0.0, 1.73], d, 100.0).unwrap();
        assert_eq!((k, n), (1, [0.0, 0.0, 1.0]));
        assert!((t * d[0] - 10.0).abs() < 1e-4);
        assert!(g.intersect([0.0, 0.0, 1.73], d, 5.0).is_none());
    }

    #[test]
    fn curb_face_and_sidewalk() {
        let g = street();
        // Aimed to land at y = 5.02 on the road plane: blocked by the curb face at y = 5.
        let d = unit([0.0, 5.02, -1.73]);
        let (t, n, k) = g.intersect([0.0, 0.0, 1.73], d, 100.0).unwrap();
        assert_eq!((k, g.strips[k].label), (2, 48));
        assert!((t * d[1] - 5.0).abs() < 1e-4 && n == [0.0, -1.0, 0.0]);
        // Steeper over the curb: lands on the sidewalk top.
        let d = unit([0.0, 6.0, -1.58]);
        let (t, n, k) = g.intersect([0.0, 0.0, 1.73], d, 100.0).unwrap();
        assert_eq!((k, n[2]), (2, 1.0));
        assert!((t * d[1] - 6.0).abs() < 1e-3);
        // Looking up never hits; looking left lands on the -y sidewalk.
        assert!(g.intersect([0.0, 0.0, 1.73], unit([1.0, 0.0, 0.1]), 100.0).is_none());
        let (_, _, k) = g.intersect([0.0, 0.0, 1.73], unit([0.0, -10.0, -1.58]), 100.0).unwrap();
        assert_eq!(k, 0);
    }

    #[test]
    fn dashed_marking() {
        let g = street();
        assert!(g.marked(1.0, 0.05) && !g.marked(4.0, 0.05) && !g.marked(1.0, 0.3));
        assert!(g.marked(10.0, 0.0), "the dash pattern repeats every 9 m");
        assert_eq!(g.strips[g.strip_at(6.0)].z, 0.15);
    }
}
