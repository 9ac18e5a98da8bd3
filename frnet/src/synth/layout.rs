//! Procedural layout of one sequence's street along +x: the cross-section (1–2 lanes per
//! direction, parking lanes, curbs, sidewalks, grass verges, terrain), lane markings, two rows
//! of buildings with yards (fences, hedges, bushes, trees) and small parks, and the street
//! furniture; `traffic` adds vehicles and people.
//!
//! Every layer draws from its own ChaCha8 stream keyed by (seed, sequence, layer), so layouts
//! are reproducible. Objects are packed along x so that nothing overlaps. A few rare classes
//! are always placed in view of the first scan (a truck, a van and a motorcycle parked 12–50 m
//! behind it; a sign, bicycles, people, an island, a bicyclist, a motorcyclist and an oncoming
//! car ahead), so even a short sequence shows all 19 classes.

use std::f32::consts::{FRAC_PI_2, TAU};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::ground::{Ground, Marking, Strip};
use super::scene::{Builder, Ego, Scene, DT};
use super::scribble::Stroke;
use super::sensor::{hash2, SensorModel};
use super::traffic;

pub(super) fn u(rng: &mut ChaCha8Rng, lo: f32, hi: f32) -> f32 {
    rng.random_range(lo..hi)
}

/// One side of the street, as distances |y| from the centre line; `s` is −1 (right) or +1.
#[derive(Debug, Clone, Copy)]
pub(super) struct Side {
    pub(super) s: f32,
    pub(super) parking: f32,
    pub(super) verge: f32,
    pub(super) curb: f32,
    pub(super) sidewalk: f32,
    /// |y| of the curb line, of the sidewalk's inner edge and of the lot line behind it.
    pub(super) curb_y: f32,
    pub(super) walk_y: f32,
    pub(super) lot_y: f32,
    pub(super) terrain_z: f32,
}

impl Side {
    fn draw(rng: &mut ChaCha8Rng, s: f32, road_half: f32, parking: bool) -> Side {
        let parking = if parking { u(rng, 2.0, 2.5) } else { 0.0 };
        let verge = if rng.random_bool(0.3) { u(rng, 1.2, 3.0) } else { 0.0 };
        let curb = u(rng, 0.10, 0.18);
        let sidewalk = u(rng, 2.5, 5.0);
        let curb_y = road_half + parking;
        let walk_y = curb_y + verge;
        let terrain_z = curb + u(rng, -0.04, 0.12);
        Side { s, parking, verge, curb, sidewalk, curb_y, walk_y, lot_y: walk_y + sidewalk, terrain_z }
    }

    /// |y| where poles, signs, street trees and parked bicycles stand.
    pub(super) fn furniture_y(&self) -> f32 {
        if self.verge > 0.0 {
            self.curb_y + 0.5 * self.verge
        } else {
            self.curb_y + 0.55
        }
    }
}

/// Intervals along x already taken, for packing objects without overlap.
#[derive(Debug, Default)]
pub(super) struct Occupied(Vec<(f32, f32)>);

impl Occupied {
    pub(super) fn take(&mut self, a: f32, b: f32) -> bool {
        if self.0.iter().any(|&(p, q)| a < q && p < b) {
            return false;
        }
        self.0.push((a, b));
        true
    }
}

/// What the layout knows while placing.
pub(super) struct Ctx {
    pub(super) x_lo: f32,
    pub(super) x_hi: f32,
    pub(super) t_end: f32,
    pub(super) road_half: f32,
}

impl Ctx {
    pub(super) fn per_100m(&self, rate: f32) -> usize {
        (rate * (self.x_hi - self.x_lo) / 100.0).round() as usize
    }
}

/// Builds the world of `sequence`: long enough for `scans` scans plus the sensor's range at
/// both ends.
pub fn build(seed: u64, sequence: usize, scans: usize, model: &SensorModel) -> Scene {
    let key = hash2(hash2(seed, 0x5717_7E57), sequence as u64);
    let stream = |layer: u64| ChaCha8Rng::seed_from_u64(hash2(key, layer));
    let mut rng = stream(0);
    let lanes = if rng.random_bool(0.3) { 2 } else { 1 };
    let lane_w = u(&mut rng, 3.1, 3.8);
    let road_half = lanes as f32 * lane_w;
    let park_r = rng.random_bool(0.7);
    let park_l = rng.random_bool(0.6) || !park_r;
    let sides = [Side::draw(&mut rng, -1.0, road_half, park_r), Side::draw(&mut rng, 1.0, road_half, park_l)];
    let step = u(&mut rng, 0.9, 1.1) as f64;
    let ego_lane = rng.random_range(0..lanes);
    let ego_y = -(road_half - lane_w * (ego_lane as f32 + 0.5));
    let reach = model.max_range + 40.0;
    let ctx = Ctx {
        x_lo: -reach,
        x_hi: (scans.max(1) - 1) as f32 * step as f32 + reach,
        t_end: (scans.max(1) - 1) as f32 * DT,
        road_half,
    };
    let ground = ground(&mut rng, &sides, road_half, lanes, lane_w);

    let mut b = Builder::default();
    for (i, side) in sides.iter().enumerate() {
        let li = i as u64 * 16;
        let mut furniture = Occupied::default();
        buildings(&mut b, &mut stream(1 + li), side, &ctx);
        street_furniture(&mut b, &mut stream(2 + li), side, &ctx, &mut furniture, i == 0);
        traffic::parking(&mut b, &mut stream(3 + li), side, &ctx, i == 0 || !park_r);
        traffic::pedestrians(&mut b, &mut stream(4 + li), side, &ctx, i == 0);
    }
    traffic::islands(&mut b, &mut stream(40), &ctx);
    traffic::traffic(&mut b, &mut stream(41), &ctx, lanes, lane_w, ego_y, step as f32 / DT);
    Scene {
        ground,
        statics: b.statics,
        static_reach: 0.0,
        movers: b.movers,
        ego: Ego { x0: 0.0, y: ego_y as f64, step },
        texture_key: hash2(key, 99),
    }
    .finish()
}

/// The cross-section strips and the painted lines.
fn ground(rng: &mut ChaCha8Rng, sides: &[Side; 2], road_half: f32, lanes: usize, lane_w: f32) -> Ground {
    let asphalt = u(rng, 0.33, 0.48);
    let (paving, grass, parking) = (u(rng, 0.5, 0.7), u(rng, 0.5, 0.7), u(rng, 0.42, 0.62));
    let wave = |rng: &mut ChaCha8Rng, y0: f32, y1: f32| {
        let w = (y1 - y0).abs().min(8.0);
        Stroke::Wave {
            y0: if y1.is_finite() { 0.5 * (y0 + y1) } else { y0 + 2.5 * (y1 - y0).signum() },
            amp: 0.2 * w,
            k: TAU / u(rng, 12.0, 30.0),
            phase: u(rng, 0.0, TAU),
            half_width: 0.045 * w,
        }
    };
    // Strips of one side, outward: (inner |y|, outer |y|, z, label, face label, reflectivity).
    let mut strips = Vec::new();
    for side in sides {
        let mut list = Vec::new();
        if side.parking > 0.0 {
            list.push((road_half, side.curb_y, 0.0, 44, 44, parking));
        }
        if side.verge > 0.0 {
            list.push((side.curb_y, side.walk_y, side.curb + 0.02, 72, 48, grass));
        }
        list.push((side.walk_y, side.lot_y, side.curb, 48, 48, paving));
        list.push((side.lot_y, f32::INFINITY, side.terrain_z, 72, 72, grass));
        for (a, b, z, label, face, refl) in list {
            let (y0, y1) = if side.s < 0.0 { (-b, -a) } else { (a, b) };
            let stroke = wave(rng, side.s * a, side.s * b);
            strips.push(Strip {
                y0: y0.max(-1e6),
                y1: y1.min(1e6),
                z,
                label,
                face_label: face,
                refl,
                stroke,
            });
        }
    }
    let stroke = wave(rng, -road_half, road_half);
    strips.push(Strip {
        y0: -road_half,
        y1: road_half,
        z: 0.0,
        label: 40,
        face_label: 40,
        refl: asphalt,
        stroke,
    });
    strips.sort_by(|a, b| a.y0.total_cmp(&b.y0));

    let line = |y: f32, dash: Option<(f32, f32)>, phase: f32| Marking { y, half_width: 0.075, dash, phase };
    let mut markings = Vec::new();
    let dash = (u(rng, 9.0, 15.0), u(rng, 3.0, 6.0));
    let phase = u(rng, 0.0, 20.0);
    if lanes == 1 && rng.random_bool(0.7) {
        markings.push(line(0.0, Some(dash), phase));
    } else {
        markings.push(line(0.0, None, 0.0));
    }
    if lanes == 2 {
        markings.push(line(lane_w, Some(dash), phase));
        markings.push(line(-lane_w, Some(dash), phase));
    }
    for side in sides {
        if rng.random_bool(0.75) {
            markings.push(line(side.s * (road_half - 0.25), None, 0.0));
        }
    }
    Ground { strips, markings }
}

/// Two rows of buildings with gaps, setbacks and yards (fences, hedges, bushes, trees).
fn buildings(b: &mut Builder, rng: &mut ChaCha8Rng, side: &Side, ctx: &Ctx) {
    let s = side.s;
    let gap_p = u(rng, 0.1, 0.35) as f64;
    let base_h = u(rng, 6.0, 15.0);
    let lot_len = u(rng, 12.0, 30.0);
    let z = side.terrain_z;
    let mut x = ctx.x_lo;
    while x < ctx.x_hi {
        let len = u(rng, 0.5, 1.5) * lot_len;
        let (x0, x1) = (x, x + len);
        x = x1;
        if rng.random_bool(0.08) {
            // A small park: lawn, trees and bushes.
            yard(b, rng, side, x0, x1, 25.0);
            for _ in 0..(len / 6.0) as usize {
                let (tx, ty) = (u(rng, x0, x1), s * (side.lot_y + u(rng, 3.0, 25.0)));
                b.tree(rng, tx, ty, z, 1.1, 8.0);
            }
            continue;
        }
        if rng.random_bool(gap_p) {
            // A gap: lawn with trees or bushes, sometimes fenced off.
            let gap = u(rng, 3.0, 14.0).min(len);
            x = x0 + gap;
            yard(b, rng, side, x0, x0 + gap, 12.0);
            continue;
        }
        let setback = if rng.random_bool(0.35) { 0.0 } else { u(rng, 1.0, 6.0) };
        let h = (base_h * u(rng, 0.5, 1.6)).clamp(3.5, 30.0);
        b.building(rng, x0, x1, s * (side.lot_y + setback), s, z, h);
        if setback >= 1.5 {
            yard(b, rng, side, x0, x1, setback);
        }
        x += if rng.random_bool(0.5) { 0.0 } else { u(rng, 0.5, 3.0) };
    }
    // A second row far behind the first, seen through the gaps.
    let back = side.lot_y + u(rng, 24.0, 40.0);
    let mut x = ctx.x_lo;
    while x < ctx.x_hi {
        let len = u(rng, 10.0, 40.0);
        if rng.random_bool(0.7) {
            let h = (1.2 * base_h * u(rng, 0.6, 1.6)).clamp(4.0, 35.0);
            b.building(rng, x, x + len, s * back, s, z, h);
        }
        x += len + u(rng, 0.0, 8.0);
    }
}

/// The strip between the sidewalk and a façade `depth` metres back, from x0 to x1: a fence
/// or hedge along the sidewalk, bushes and trees.
fn yard(b: &mut Builder, rng: &mut ChaCha8Rng, side: &Side, x0: f32, x1: f32, depth: f32) {
    let (s, z, len) = (side.s, side.terrain_z, x1 - x0);
    let r: f64 = rng.random();
    if r < 0.3 && len > 2.0 {
        b.run(rng, false, x0 + 0.2, x1 - 0.2, s * (side.lot_y + 0.3), z);
    } else if r < 0.8 && len > 2.0 {
        b.run(rng, true, x0 + 0.3, x1 - 0.3, s * (side.lot_y + 0.8), z);
    }
    let room = depth - 1.6;
    if room > 0.6 {
        for _ in 0..(len / 4.0 * u(rng, 0.5, 2.5)).round() as usize {
            let (bx, by) = (u(rng, x0, x1), s * (side.lot_y + 1.4 + u(rng, 0.0, room)));
            b.bush(rng, bx, by, z);
        }
    }
    if depth > 3.0 {
        for _ in 0..(len / u(rng, 5.0, 12.0)) as usize {
            if rng.random_bool(0.7) {
                let (tx, ty) = (u(rng, x0, x1), s * (side.lot_y + u(rng, 1.5, depth - 1.0)));
                b.tree(rng, tx, ty, z, 1.0, 8.0);
            }
        }
    }
}

/// Street lights, street trees, traffic signs and parked bicycles along the curb.
fn street_furniture(
    b: &mut Builder,
    rng: &mut ChaCha8Rng,
    side: &Side,
    ctx: &Ctx,
    occ: &mut Occupied,
    first: bool,
) {
    let (s, fy) = (side.s, side.furniture_y());
    let y = s * fy;
    let z = if side.verge > 0.0 { side.curb + 0.02 } else { side.curb };
    if first {
        // Guaranteed near the start: a sign and a group of parked bicycles.
        let x = u(rng, 8.0, 30.0);
        occ.take(x - 0.5, x + 0.5);
        b.sign(rng, x, y, z);
        let x = u(rng, 4.0, 20.0);
        if occ.take(x - 0.6, x + 2.5) {
            bicycles(b, rng, side, x, y, z);
        }
    }
    let spacing = u(rng, 24.0, 40.0);
    let mut x = ctx.x_lo + u(rng, 0.0, spacing);
    while x < ctx.x_hi {
        if occ.take(x - 0.5, x + 0.5) {
            b.street_light(rng, x, y, z, -s);
        }
        x += spacing * u(rng, 0.9, 1.1);
    }
    if rng.random_bool(0.8) {
        // An avenue: regularly spaced trees; canopies stay clear of the travel lanes.
        let spacing = u(rng, 6.0, 11.0);
        let max_r = (fy - ctx.road_half + 1.2).max(1.2);
        let mut x = ctx.x_lo + u(rng, 0.0, spacing);
        while x < ctx.x_hi {
            if occ.take(x - 0.7, x + 0.7) {
                b.tree(rng, x, y + s * 0.1, z, 0.9, max_r);
            }
            x += spacing * u(rng, 0.9, 1.1);
        }
    }
    for _ in 0..ctx.per_100m(u(rng, 1.0, 3.0)) {
        let x = u(rng, ctx.x_lo, ctx.x_hi);
        if occ.take(x - 0.5, x + 0.5) {
            b.sign(rng, x, y, z);
        }
    }
    for _ in 0..ctx.per_100m(u(rng, 0.3, 1.5)) {
        let x = u(rng, ctx.x_lo, ctx.x_hi);
        if occ.take(x - 0.6, x + 2.5) {
            bicycles(b, rng, side, x, y, z);
        }
    }
}

/// One to three parked bicycles side by side (across the sidewalk where it is wide enough).
fn bicycles(b: &mut Builder, rng: &mut ChaCha8Rng, side: &Side, x: f32, y: f32, z: f32) {
    let across = if side.verge > 0.0 { side.verge > 2.5 } else { side.sidewalk > 3.4 };
    for k in 0..rng.random_range(1..4) {
        let bx = x + k as f32 * 0.75;
        let (by, yaw) = if across {
            (y + side.s * 0.35, FRAC_PI_2 + u(rng, -0.2, 0.2))
        } else {
            (y + side.s * 0.15, u(rng, -0.1, 0.1))
        };
        b.two_wheeler(rng, false, false, bx, by, z, yaw, [0.0; 2]);
        if !across {
            break;
        }
    }
}
