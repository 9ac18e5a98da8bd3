//! Ray casting one scan: a per-azimuth culling grid, nearest-hit tracing with real occlusion,
//! and shading (labels, materials, scribble strokes, the sensor's echo model).
//!
//! Each scan translates the primitives within range into the sensor frame, sorts them by
//! their nearest horizontal distance and files each under every azimuth bin its footprint
//! covers. A ray then tests only its bin's list, skips primitives outside its slope range, and
//! stops as soon as the next primitive's nearest distance is beyond the current hit: the ground
//! is intersected analytically first, so most downward rays test a handful of primitives.
//!
//! Rays run in parallel over beams; all randomness is keyed by (seed, sequence, scan, beam,
//! column), so the output does not depend on the number of threads.

use std::f32::consts::TAU;

use rayon::prelude::*;

use super::geometry::{dot, Local, V3};
use super::scene::{Material, Prim, Scene, DT};
use super::sensor::{hash2, RayRng, SensorModel};

/// A primitive of this scan: its sensor-frame shape, its source, and its shift (movers).
struct FramePrim<'a> {
    local: Local,
    src: &'a Prim,
    shift: [f32; 2],
}

/// A culling-grid entry: nearest horizontal distance, slope interval, primitive index.
#[derive(Debug, Clone, Copy)]
struct Entry {
    dmin: f32,
    slope_lo: f32,
    slope_hi: f32,
    prim: u32,
}

/// How a hit answers: label, instance, reflectivity, finish, scribble.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Shading {
    label: u32,
    instance: u32,
    refl: f32,
    finish: Material,
    scribbled: bool,
}

/// What a ray hit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Surface {
    /// Ground strip `strip`; `face` for the vertical step (curb) rising to it.
    Ground { strip: usize, face: bool },
    /// Primitive `index` of the frame.
    Prim(u32),
}

/// A ray's nearest hit: distance, unit normal, surface.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    pub t: f32,
    pub normal: V3,
    pub surface: Surface,
}

/// One scan's view of the world: the sensor pose and the culling grid.
pub struct Frame<'a> {
    scene: &'a Scene,
    origin: [f64; 3],
    prims: Vec<FramePrim<'a>>,
    bins: usize,
    offsets: Vec<u32>,
    entries: Vec<Entry>,
    max_range: f32,
}

impl<'a> Frame<'a> {
    /// The frame of a sensor at `origin` at scan `k` (movers advanced by `k·DT` seconds).
    pub fn new(scene: &'a Scene, origin: [f64; 3], k: usize, bins: usize, max_range: f32) -> Self {
        let t = k as f32 * DT;
        let ox = origin[0] as f32;
        let reach = max_range + scene.static_reach + 1.0;
        let lo = scene.statics.partition_point(|p| p.shape.center_x() < ox - reach);
        let hi = scene.statics.partition_point(|p| p.shape.center_x() <= ox + reach);
        let statics = scene.statics[lo..hi].iter().map(|p| (p, [0.0f32; 2]));
        let movers = scene.movers.iter().map(|p| (p, [p.vel[0] * t, p.vel[1] * t]));
        let mut found: Vec<(FramePrim<'a>, super::geometry::Bounds)> = statics
            .chain(movers)
            .filter(|(p, s)| (p.shape.center_x() + s[0] - ox).abs() < max_range + p.shape.horizontal_radius())
            .filter_map(|(src, shift)| {
                let local = src.shape.to_local(origin, shift);
                let b = local.bounds();
                (b.dmin < max_range).then_some((FramePrim { local, src, shift }, b))
            })
            .collect();
        found.sort_by(|a, b| a.1.dmin.total_cmp(&b.1.dmin));

        // Bin ranges, counted then filled (CSR), so each bin's list stays sorted by dmin.
        let scale = bins as f32 / TAU;
        let span = |b: &super::geometry::Bounds| -> (usize, usize) {
            match b.azimuth {
                None => (0, bins),
                Some((a0, a1)) => {
                    let first = ((a0 - 1e-4) * scale).floor() as i64;
                    let last = ((a1 + 1e-4) * scale).floor() as i64;
                    let n = ((last - first + 1) as usize).min(bins);
                    (first.rem_euclid(bins as i64) as usize, n)
                }
            }
        };
        let mut counts = vec![0u32; bins + 1];
        for (_, b) in &found {
            let (first, n) = span(b);
            for i in 0..n {
                counts[(first + i) % bins] += 1;
            }
        }
        let mut offsets = vec![0u32; bins + 1];
        for i in 0..bins {
            offsets[i + 1] = offsets[i] + counts[i];
        }
        let mut cursor = offsets.clone();
        let mut entries =
            vec![Entry { dmin: 0.0, slope_lo: 0.0, slope_hi: 0.0, prim: 0 }; offsets[bins] as usize];
        for (idx, (_, b)) in found.iter().enumerate() {
            let (first, n) = span(b);
            let e = Entry { dmin: b.dmin, slope_lo: b.slope.0, slope_hi: b.slope.1, prim: idx as u32 };
            for i in 0..n {
                let bin = (first + i) % bins;
                entries[cursor[bin] as usize] = e;
                cursor[bin] += 1;
            }
        }
        let prims = found.into_iter().map(|(p, _)| p).collect();
        Self { scene, origin, prims, bins, offsets, entries, max_range }
    }

    /// Nearest hit along unit `d` (azimuth `az` in [0, 2π), slope dz/dh), or `None`.
    /// `key` decides pass-through of porous primitives (foliage, fences).
    #[inline]
    pub fn trace(&self, d: V3, az: f32, slope: f32, key: u64) -> Option<Hit> {
        let mut best = self.ground_hit(d);
        let bin = ((az * (self.bins as f32 / TAU)) as usize).min(self.bins - 1);
        let list = &self.entries[self.offsets[bin] as usize..self.offsets[bin + 1] as usize];
        let mut tmax = best.map_or(self.max_range, |h| h.t);
        for e in list {
            if e.dmin >= tmax {
                break;
            }
            if slope < e.slope_lo || slope > e.slope_hi {
                continue;
            }
            let p = &self.prims[e.prim as usize];
            if let Some((t, normal)) = p.local.intersect(d, tmax) {
                let porosity = p.src.porosity;
                if porosity > 0.0 && RayRng::new(hash2(key, p.src.id as u64)).uniform() < porosity {
                    continue;
                }
                tmax = t;
                best = Some(Hit { t, normal, surface: Surface::Prim(e.prim) });
            }
        }
        best
    }

    fn ground_hit(&self, d: V3) -> Option<Hit> {
        let (t, normal, strip) = self.scene.ground.intersect(self.origin, d, self.max_range)?;
        Some(Hit { t, normal, surface: Surface::Ground { strip, face: normal[2] == 0.0 } })
    }

    /// Reference tracer without the culling grid (tests compare it with [`Frame::trace`]).
    #[cfg(test)]
    pub fn trace_brute(&self, d: V3, key: u64) -> Option<Hit> {
        let mut best = self.ground_hit(d);
        let mut tmax = best.map_or(self.max_range, |h| h.t);
        for (i, p) in self.prims.iter().enumerate() {
            if let Some((t, normal)) = p.local.intersect(d, tmax) {
                if p.src.porosity > 0.0 && RayRng::new(hash2(key, p.src.id as u64)).uniform() < p.src.porosity
                {
                    continue;
                }
                tmax = t;
                best = Some(Hit { t, normal, surface: Surface::Prim(i as u32) });
            }
        }
        best
    }

    /// How a hit answers, or `None` when the surface swallows the beam (glass).
    fn shade(&self, hit: &Hit, d: V3, rng: &mut RayRng) -> Option<Shading> {
        let o = self.origin;
        let w = [o[0] + (d[0] * hit.t) as f64, o[1] + (d[1] * hit.t) as f64, o[2] + (d[2] * hit.t) as f64];
        match hit.surface {
            Surface::Ground { strip, face } => {
                let g = &self.scene.ground;
                let s = &g.strips[strip];
                let (x, y) = (w[0] as f32, w[1] as f32);
                let keep = s.stroke.keeps([x, y, w[2] as f32]);
                if face {
                    return Some(Shading {
                        label: s.face_label as u32,
                        instance: 0,
                        refl: s.refl,
                        finish: Material::Matte,
                        scribbled: keep,
                    });
                }
                if (s.label == 40 || s.label == 44) && g.marked(x, y) {
                    return Some(Shading {
                        label: 60,
                        instance: 0,
                        refl: 0.5,
                        finish: Material::Retro,
                        scribbled: keep,
                    });
                }
                // A coarse texture: per 1.5 m cell, ±12 % reflectivity.
                let cell = hash2(
                    hash2(self.scene.texture_key, (x / 1.5).floor() as i64 as u64),
                    (y / 1.5).floor() as i64 as u64,
                );
                let tex = 1.0 + 0.24 * (RayRng::new(cell).uniform() - 0.5);
                Some(Shading {
                    label: s.label as u32,
                    instance: 0,
                    refl: s.refl * tex,
                    finish: Material::Matte,
                    scribbled: keep,
                })
            }
            Surface::Prim(i) => {
                let p = &self.prims[i as usize];
                let src = p.src;
                let local_hit = [d[0] * hit.t, d[1] * hit.t, d[2] * hit.t];
                let mut refl = src.refl;
                if let (
                    Material::Facade { storey, win_w, win_h, pitch, sill },
                    Local::Box { c, h, cs, sn, .. },
                ) = (src.material, p.local)
                {
                    let (rx, ry, rz) = (local_hit[0] - c[0], local_hit[1] - c[1], local_hit[2] - c[2]);
                    let (qx, qy) = (cs * rx + sn * ry, -sn * rx + cs * ry);
                    let nq =
                        [cs * hit.normal[0] + sn * hit.normal[1], -sn * hit.normal[0] + cs * hit.normal[1]];
                    if hit.normal[2].abs() < 0.5 {
                        let along = if nq[1].abs() > nq[0].abs() { qx } else { qy };
                        let zr = rz + h[2];
                        let in_storey = zr - (zr / storey).floor() * storey;
                        if in_storey >= sill
                            && in_storey < sill + win_h
                            && (along + 500.0).rem_euclid(pitch) < win_w
                        {
                            if rng.uniform() < 0.5 {
                                return None; // the beam goes through the glass or away from it
                            }
                            refl = 0.06;
                        }
                    }
                }
                let obj = [(w[0] - p.shift[0] as f64) as f32, (w[1] - p.shift[1] as f64) as f32, w[2] as f32];
                let keep = src.stroke.keeps(obj);
                Some(Shading {
                    label: src.label as u32,
                    instance: src.instance as u32,
                    refl,
                    finish: src.material,
                    scribbled: keep,
                })
            }
        }
    }
}

/// The points of one scan before they become a [`mixing::Scan`].
#[derive(Debug, Default, Clone, PartialEq)]
pub struct RawScan {
    pub xyzi: Vec<[f32; 4]>,
    pub semantic: Vec<u32>,
    pub instance: Vec<u32>,
    /// Whether each point lies on a scribble stroke.
    pub scribble: Vec<bool>,
}

/// Casts every ray of scan `k` from the sensor at `origin`; points in the sensor frame,
/// beam-major (top beam first), each ring in azimuth order from +x counter-clockwise, like
/// KITTI's `.bin` files.
pub fn cast_scan(scene: &Scene, model: &SensorModel, origin: [f64; 3], k: usize, key: u64) -> RawScan {
    // One culling frame per distinct laser height (the HDL-64E's two blocks).
    let mut heights: Vec<f32> = model.beams.iter().map(|b| b.z_offset).collect();
    heights.sort_by(f32::total_cmp);
    heights.dedup();
    let frames: Vec<Frame> = heights
        .iter()
        .map(|&h| {
            let o = [origin[0], origin[1], origin[2] + h as f64];
            Frame::new(scene, o, k, model.azimuth_steps, model.max_range)
        })
        .collect();
    let steps = model.azimuth_steps;
    let rings: Vec<RawScan> = model
        .beams
        .par_iter()
        .enumerate()
        .map(|(b, beam)| {
            let frame = &frames[heights.iter().position(|&h| h == beam.z_offset).unwrap_or(0)];
            let mut ring = RawScan::default();
            for c in 0..steps {
                let az = (c as f32 * (TAU / steps as f32) + beam.azimuth_offset).rem_euclid(TAU);
                let (sa, ca) = az.sin_cos();
                let d = [beam.cos_el * ca, beam.cos_el * sa, beam.sin_el];
                let ray_key = hash2(key, (b as u64) << 32 | c as u64);
                let Some(hit) = frame.trace(d, az, beam.slope, ray_key) else { continue };
                let mut rng = RayRng::new(ray_key);
                let Some(sh) = frame.shade(&hit, d, &mut rng) else { continue };
                let (mut t, mut cos_i) = (hit.t, dot(hit.normal, d).abs());
                if sh.finish == Material::Foliage {
                    // Leaves: the echo comes from up to ~1 m inside, from a random leaf angle.
                    t += (-0.25 * (1.0 - rng.uniform()).ln()).min(1.0);
                    cos_i = 0.25 + 0.75 * rng.uniform();
                }
                let retro = sh.finish == Material::Retro;
                let Some((range, intensity)) = model.echo(&mut rng, t, cos_i, sh.refl, retro) else {
                    continue;
                };
                let z = beam.z_offset + d[2] * range;
                ring.xyzi.push([d[0] * range, d[1] * range, z, intensity]);
                ring.semantic.push(sh.label);
                ring.instance.push(sh.instance);
                ring.scribble.push(sh.scribbled);
            }
            ring
        })
        .collect();
    let mut out = RawScan::default();
    let n = rings.iter().map(|r| r.xyzi.len()).sum();
    out.xyzi.reserve(n);
    for r in rings {
        out.xyzi.extend(r.xyzi);
        out.semantic.extend(r.semantic);
        out.instance.extend(r.instance);
        out.scribble.extend(r.scribble);
    }
    out
}
