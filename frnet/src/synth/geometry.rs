//! Ray-cast primitives of the synthetic world: oriented boxes, vertical cylinders and
//! axis-aligned ellipsoids, their ray intersections and the bounds the culling grid needs.
//!
//! World shapes ([`Shape`]) are translated into the sensor frame once per scan ([`Local`]), so
//! every ray starts at the origin and intersection code needs only the ray direction.

/// A 3-vector in metres.
pub type V3 = [f32; 3];

pub fn dot(a: V3, b: V3) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// A primitive in the world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Shape {
    /// Oriented box: centre, half extents along its own x / y / z, yaw about +z (radians).
    Box { c: V3, h: V3, yaw: f32 },
    /// Vertical cylinder: axis at `c` (x, y), radius `r`, from `z0` up to `z1`.
    Cylinder { c: [f32; 2], r: f32, z0: f32, z1: f32 },
    /// Axis-aligned ellipsoid: centre and radii.
    Ellipsoid { c: V3, r: V3 },
}

impl Shape {
    /// Centre x (the static primitives are sorted by it for the per-scan range query).
    pub fn center_x(&self) -> f32 {
        match *self {
            Shape::Box { c, .. } | Shape::Ellipsoid { c, .. } => c[0],
            Shape::Cylinder { c, .. } => c[0],
        }
    }

    /// Largest horizontal distance of any point of the shape from its centre.
    pub fn horizontal_radius(&self) -> f32 {
        match *self {
            Shape::Box { h, .. } => h[0].hypot(h[1]),
            Shape::Cylinder { r, .. } => r,
            Shape::Ellipsoid { r, .. } => r[0].max(r[1]),
        }
    }

    /// The shape in the frame of a sensor at `origin`, shifted by `shift` (a mover's motion).
    ///
    /// The subtraction is done in f64 so that shapes kilometres down the street stay exact.
    pub fn to_local(self, origin: [f64; 3], shift: [f32; 2]) -> Local {
        let rel = |v: f32, s: f32, o: f64| ((v as f64 + s as f64) - o) as f32;
        match self {
            Shape::Box { c, h, yaw } => {
                let c = [
                    rel(c[0], shift[0], origin[0]),
                    rel(c[1], shift[1], origin[1]),
                    rel(c[2], 0.0, origin[2]),
                ];
                let (sn, cs) = yaw.sin_cos();
                // The sensor (local origin) in the box's own frame: R^T (0 - c).
                let o = [-(cs * c[0] + sn * c[1]), -(-sn * c[0] + cs * c[1]), -c[2]];
                Local::Box { c, o, h, cs, sn }
            }
            Shape::Cylinder { c, r, z0, z1 } => Local::Cylinder {
                c: [rel(c[0], shift[0], origin[0]), rel(c[1], shift[1], origin[1])],
                r,
                z0: rel(z0, 0.0, origin[2]),
                z1: rel(z1, 0.0, origin[2]),
            },
            Shape::Ellipsoid { c, r } => Local::Ellipsoid {
                c: [
                    rel(c[0], shift[0], origin[0]),
                    rel(c[1], shift[1], origin[1]),
                    rel(c[2], 0.0, origin[2]),
                ],
                inv_r: [1.0 / r[0], 1.0 / r[1], 1.0 / r[2]],
                r,
            },
        }
    }
}

/// A primitive in the sensor frame (rays start at the origin).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Local {
    /// `c`: centre; `o`: the sensor in the box's own frame; `cs`, `sn`: cos / sin of the yaw.
    Box {
        c: V3,
        o: V3,
        h: V3,
        cs: f32,
        sn: f32,
    },
    Cylinder {
        c: [f32; 2],
        r: f32,
        z0: f32,
        z1: f32,
    },
    Ellipsoid {
        c: V3,
        r: V3,
        inv_r: V3,
    },
}

/// What the culling grid needs to know about a primitive seen from the sensor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounds {
    /// Azimuth interval `[lo, hi]` in radians (`hi - lo < π`, `lo` may be negative), or `None`
    /// when the sensor stands inside the footprint and every azimuth may hit.
    pub azimuth: Option<(f32, f32)>,
    /// Smallest horizontal distance from the sensor: no hit can be nearer along any ray.
    pub dmin: f32,
    /// Smallest and largest ray slope (dz per horizontal metre) that can reach the shape.
    pub slope: (f32, f32),
}

impl Local {
    /// Nearest intersection of the ray `t·d` (unit `d`) with `t` in `(0, tmax)`:
    /// the distance and the outward unit surface normal.
    #[inline]
    pub fn intersect(&self, d: V3, tmax: f32) -> Option<(f32, V3)> {
        match *self {
            Local::Box { o, h, cs, sn, .. } => {
                let dl = [cs * d[0] + sn * d[1], -sn * d[0] + cs * d[1], d[2]];
                let (mut tn, mut tf, mut axis) = (f32::NEG_INFINITY, f32::INFINITY, 0usize);
                for i in 0..3 {
                    if dl[i].abs() < 1e-12 {
                        if o[i].abs() > h[i] {
                            return None;
                        }
                        continue;
                    }
                    let inv = 1.0 / dl[i];
                    let (a, b) = ((-h[i] - o[i]) * inv, (h[i] - o[i]) * inv);
                    let (a, b) = if a < b { (a, b) } else { (b, a) };
                    if a > tn {
                        tn = a;
                        axis = i;
                    }
                    tf = tf.min(b);
                }
                if tn > tf || tn <= 0.0 || tn >= tmax {
                    return None;
                }
                let s = -dl[axis].signum();
                let n = match axis {
                    0 => [cs * s, sn * s, 0.0],
                    1 => [-sn * s, cs * s, 0.0],
                    _ => [0.0, 0.0, s],
                };
                Some((tn, n))
            }
            Local::Cylinder { c, r, z0, z1 } => {
                let mut best: Option<(f32, V3)> = None;
                let a = d[0] * d[0] + d[1] * d[1];
                if a > 1e-12 {
                    let b = d[0] * c[0] + d[1] * c[1]; // half of -b in the usual form
                    let cc = c[0] * c[0] + c[1] * c[1] - r * r;
                    let disc = b * b - a * cc;
                    if disc >= 0.0 {
                        let t = (b - disc.sqrt()) / a;
                        let z = t * d[2];
                        if t > 0.0 && t < tmax && z >= z0 && z <= z1 {
                            let inv = 1.0 / r;
                            best = Some((t, [(t * d[0] - c[0]) * inv, (t * d[1] - c[1]) * inv, 0.0]));
                        }
                    }
                }
                // Caps: the top seen from above, the bottom from below.
                let cap = if z1 < 0.0 && d[2] < 0.0 {
                    Some((z1 / d[2], 1.0))
                } else if z0 > 0.0 && d[2] > 0.0 {
                    Some((z0 / d[2], -1.0))
                } else {
                    None
                };
                if let Some((t, nz)) = cap {
                    let lim = best.map_or(tmax, |b| b.0);
                    let (dx, dy) = (t * d[0] - c[0], t * d[1] - c[1]);
                    if t > 0.0 && t < lim && dx * dx + dy * dy <= r * r {
                        best = Some((t, [0.0, 0.0, nz]));
                    }
                }
                best
            }
            Local::Ellipsoid { c, inv_r, .. } => {
                // Scale to the unit sphere: |o' + t d'|² = 1 with o' = -c / r, d' = d / r.
                let o = [-c[0] * inv_r[0], -c[1] * inv_r[1], -c[2] * inv_r[2]];
                let dd = [d[0] * inv_r[0], d[1] * inv_r[1], d[2] * inv_r[2]];
                let a = dot(dd, dd);
                let b = dot(o, dd);
                let cc = dot(o, o) - 1.0;
                let disc = b * b - a * cc;
                if disc < 0.0 || cc < 0.0 {
                    return None; // miss, or the sensor is inside
                }
                let t = (-b - disc.sqrt()) / a;
                if t <= 0.0 || t >= tmax {
                    return None;
                }
                let p = [t * d[0] - c[0], t * d[1] - c[1], t * d[2] - c[2]];
                let n = [p[0] * inv_r[0] * inv_r[0], p[1] * inv_r[1] * inv_r[1], p[2] * inv_r[2] * inv_r[2]];
                let len = dot(n, n).sqrt();
                Some((t, [n[0] / len, n[1] / len, n[2] / len]))
            }
        }
    }

    /// Azimuth interval, nearest horizontal distance and slope interval seen from the origin.
    pub fn bounds(&self) -> Bounds {
        let (azimuth, dmin, dmax, z0, z1) = match *self {
            Local::Box { c, o, h, cs, sn } => {
                let inside = o[0].abs() <= h[0] && o[1].abs() <= h[1];
                let gx = (o[0].abs() - h[0]).max(0.0);
                let gy = (o[1].abs() - h[1]).max(0.0);
                let mut dmax: f32 = 0.0;
                let center = c[1].atan2(c[0]);
                let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
                for (sx, sy) in [(1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)] {
                    let (lx, ly) = (sx * h[0], sy * h[1]);
                    let (x, y) = (c[0] + cs * lx - sn * ly, c[1] + sn * lx + cs * ly);
                    dmax = dmax.max(x.hypot(y));
                    let rel = wrap_pi(y.atan2(x) - center);
                    lo = lo.min(rel);
                    hi = hi.max(rel);
                }
                let az = if inside { None } else { Some((center + lo, center + hi)) };
                (az, gx.hypot(gy), dmax, c[2] - h[2], c[2] + h[2])
            }
            Local::Cylinder { c, r, z0, z1 } => {
                let (az, dmin, dmax) = circle_bounds(c, r);
                (az, dmin, dmax, z0, z1)
            }
            Local::Ellipsoid { c, r, .. } => {
                let (az, dmin, dmax) = circle_bounds([c[0], c[1]], r[0].max(r[1]));
                (az, dmin, dmax, c[2] - r[2], c[2] + r[2])
            }
        };
        Bounds { azimuth, dmin, slope: (slope_of(z0, dmin, dmax, false), slope_of(z1, dmin, dmax, true)) }
    }
}

/// Angular interval and distance range of a disc of radius `r` at `c`, seen from the origin.
fn circle_bounds(c: [f32; 2], r: f32) -> (Option<(f32, f32)>, f32, f32) {
    let d = c[0].hypot(c[1]);
    if d <= r * 1.0001 {
        return (None, 0.0, d + r);
    }
    let half = (r / d).asin();
    let center = c[1].atan2(c[0]);
    (Some((center - half, center + half)), d - r, d + r)
}

/// The extreme slope `z / D` over horizontal distances `D` in `[dmin, dmax]`: the lower bound
/// for the bottom height (`upper = false`) or the upper bound for the top height.
fn slope_of(z: f32, dmin: f32, dmax: f32, upper: bool) -> f32 {
    let near = (z >= 0.0) == upper; // the extreme is at the nearest distance
    if near {
        if dmin <= 1e-6 {
            if upper {
                f32::INFINITY
            } else {
                f32::NEG_INFINITY
            }
        } else {
            z / dmin
        }
    } else {
        z / dmax.max(1e-6)
    }
}

/// Wraps an angle into `(-π, π]`.
pub fn wrap_pi(a: f32) -> f32 {
    use std::f32::consts::{PI, TAU};
    let mut a = a % TAU;
    if a > PI {
        a -= TAU;
    } else if a <= -PI {
        a += TAU;
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit(v: V3) -> V3 {
        let n = dot(v, v).sqrt();
        [v[0] / n, v[1] / n, v[2] / n]
    }

    #[test]
    fn box_hit_distance_and_normal() {
        // A 2 m cube centred 10 m ahead, rotated 90° (a no-op for a cube's faces).
        let s = Shape::Box { c: [10.0, 0.0, 0.0], h: [1.0, 1.0, 1.0], yaw: std::f32::consts::FRAC_PI_2 };
        let l = s.to_local([0.0; 3], [0.0; 2]);
        let (t, n) = l.intersect([1.0, 0.0, 0.0], 100.0).unwrap();
        assert!((t - 9.0).abs() < 1e-5, "{t}");
        assert!((n[0] + 1.0).abs() < 1e-5 && n[1].abs() < 1e-5, "{n:?}");
        assert!(l.intersect([1.0, 0.0, 0.0], 8.0).is_none(), "tmax is respected");
        assert!(l.intersect(unit([1.0, 0.5, 0.0]), 100.0).is_none(), "passes beside");
        // Seen from a sensor 5 m up, the top face is hit with an upward normal.
        let l = s.to_local([0.0, 0.0, 5.0], [0.0; 2]);
        let (_, n) = l.intersect(unit([10.0, 0.0, -4.2]), 100.0).unwrap();
        assert!((n[2] - 1.0).abs() < 1e-5, "{n:?}");
    }

    #[test]
    fn cylinder_side_and_cap() {
        let s = Shape::Cylinder { c: [5.0, 0.0], r: 0.5, z0: -2.0, z1: 1.0 };
        let l = s.to_local([0.0; 3], [0.0; 2]);
        let (t, n) = l.intersect([1.0, 0.0, 0.0], 100.0).unwrap();
        assert!((t - 4.5).abs() < 1e-5 && (n[0] + 1.0).abs() < 1e-5);
        // Above the top: a steep ray hits the cap.
        let l = s.to_local([0.0, 0.0, 3.0], [0.0; 2]);
        let (t, n) = l.intersect(unit([5.0, 0.0, -2.0]), 100.0).unwrap();
        assert!((n[2] - 1.0).abs() < 1e-6 && (t * unit([5.0, 0.0, -2.0])[2] + 2.0).abs() < 1e-4);
    }

    #[test]
    fn ellipsoid_hit() {
        let s = Shape::Ellipsoid { c: [0.0, 10.0, 0.0], r: [1.0, 2.0, 1.0] };
        let (t, n) = s.to_local([0.0; 3], [0.0; 2]).intersect([0.0, 1.0, 0.0], 100.0).unwrap();
        assert!((t - 8.0).abs() < 1e-4 && (n[1] + 1.0).abs() < 1e-5);
    }

    #[test]
    fn bounds_contain_every_hit() {
        // Brute force: every ray that hits lies inside the azimuth, distance and slope bounds.
        let shapes = [
            Shape::Box { c: [6.0, -3.0, 0.5], h: [2.0, 0.8, 0.7], yaw: 0.4 },
            Shape::Box { c: [-4.0, 0.5, -1.0], h: [1.0, 3.0, 0.5], yaw: -1.2 },
            Shape::Cylinder { c: [-2.0, -7.0], r: 0.3, z0: -1.7, z1: 4.0 },
            Shape::Ellipsoid { c: [1.0, 5.0, 3.0], r: [2.0, 2.5, 1.5] },
        ];
        for s in shapes {
            let l = s.to_local([0.0; 3], [0.0; 2]);
            let b = l.bounds();
            let (lo, hi) = b.azimuth.unwrap();
            for i in 0..720 {
                for j in 0..60 {
                    let az = i as f32 * std::f32::consts::TAU / 720.0;
                    let el = (j as f32 - 40.0).to_radians();
                    let d = [el.cos() * az.cos(), el.cos() * az.sin(), el.sin()];
                    if let Some((t, _)) = l.intersect(d, 1e3) {
                        let rel = wrap_pi(az - lo);
                        assert!(rel >= -1e-4 && rel <= hi - lo + 1e-4, "{s:?} az {az}");
                        assert!(t >= b.dmin - 1e-4);
                        let slope = el.tan();
                        assert!(slope >= b.slope.0 - 1e-4 && slope <= b.slope.1 + 1e-4, "{s:?} {el}");
                    }
                }
            }
        }
    }
}
