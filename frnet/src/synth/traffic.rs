//! Traffic and people: parked vehicles, pedestrians on the sidewalks, traffic islands, and
//! moving cars, motorcyclists and bicyclists in lane tracks where nobody ever meets anybody
//! (the ego included) during the sequence.

use std::f32::consts::PI;

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::layout::{u, Ctx, Occupied, Side};
use super::scene::{Builder, Vehicle};

/// Movers sharing a lane: (x at scan 0, velocity, half length).
#[derive(Debug, Default)]
struct Track(Vec<(f32, f32, f32)>);

impl Track {
    /// Adds the mover if it keeps `gap` metres from every other one during `[0, t_end]`.
    fn add(&mut self, x0: f32, v: f32, half: f32, t_end: f32, gap: f32) -> bool {
        let ok = self.0.iter().all(|&(x1, v1, h1)| {
            let (r0, r1) = (x0 - x1, x0 - x1 + (v - v1) * t_end);
            let need = half + h1 + gap;
            r0.signum() == r1.signum() && r0.abs() > need && r1.abs() > need
        });
        if ok {
            self.0.push((x0, v, half));
        }
        ok
    }
}

/// Parked vehicles in the parking lane; `forced` puts a truck, a van and a motorcycle
/// 12–50 m behind the start (in view, but never passed by the ego).
pub(super) fn parking(b: &mut Builder, rng: &mut ChaCha8Rng, side: &Side, ctx: &Ctx, forced: bool) {
    if side.parking <= 0.0 {
        return;
    }
    let s = side.s;
    let occupancy = u(rng, 0.35, 0.85) as f64;
    let mut queue: Vec<Option<Vehicle>> =
        if forced { vec![None, Some(Vehicle::Van), Some(Vehicle::Truck)] } else { vec![] };
    let y = s * (ctx.road_half + 0.5 * side.parking);
    let yaw0 = if s < 0.0 { 0.0 } else { PI };
    let mut x = ctx.x_lo;
    while x < ctx.x_hi {
        x += u(rng, 0.4, 2.5);
        if !rng.random_bool(occupancy) {
            x += u(rng, 3.0, 10.0);
            continue;
        }
        let kind = match (x > -50.0 && x < -12.0).then(|| queue.pop()).flatten() {
            Some(k) => k,
            None => match rng.random_range(0..100) {
                0..82 => Some(Vehicle::Car),
                82..91 => Some(Vehicle::Van),
                91..94 => Some(Vehicle::Truck),
                94..95 => Some(Vehicle::Bus),
                _ => None,
            },
        };
        let Some(kind) = kind else {
            // A motorcycle (None) parked close to the curb.
            let yaw = yaw0 + u(rng, -0.15, 0.15);
            b.two_wheeler(rng, true, false, x + 1.0, y + s * 0.5, 0.0, yaw, [0.0; 2]);
            x += 2.1;
            continue;
        };
        let size = Builder::vehicle_size(rng, kind);
        let cy = y + s * (0.5 * side.parking - 0.5 * size[1] - u(rng, 0.1, 0.3)).clamp(-0.4, 0.4);
        let yaw = yaw0 + u(rng, -0.03, 0.03);
        b.vehicle(rng, kind, size, x + 0.5 * size[0], cy, 0.0, yaw, [0.0; 2]);
        x += size[0];
    }
}

/// People standing or walking on the sidewalk, in two walking lines that movers share.
pub(super) fn pedestrians(b: &mut Builder, rng: &mut ChaCha8Rng, side: &Side, ctx: &Ctx, first: bool) {
    let lines = [0.62, 0.88].map(|f| side.s * (side.walk_y + f * side.sidewalk));
    let mut tracks = [Track::default(), Track::default()];
    let mut place = |b: &mut Builder, rng: &mut ChaCha8Rng, x: f32, v: f32| {
        let k = rng.random_range(0..2);
        if tracks[k].add(x, v, 0.35, ctx.t_end, 0.4) {
            b.person(rng, x, lines[k], side.curb, [v, 0.0]);
        }
    };
    if first {
        let (x, v) = (u(rng, 6.0, 25.0), 0.0);
        place(b, rng, x, v);
        let (x, v) = (u(rng, 5.0, 30.0), u(rng, 0.8, 1.7) * if rng.random_bool(0.5) { 1.0 } else { -1.0 });
        place(b, rng, x, v);
    }
    for _ in 0..ctx.per_100m(u(rng, 1.5, 6.0)) {
        let x = u(rng, ctx.x_lo, ctx.x_hi);
        let v = if rng.random_bool(0.5) {
            0.0
        } else {
            u(rng, 0.8, 1.7) * if rng.random_bool(0.5) { 1.0 } else { -1.0 }
        };
        place(b, rng, x, v);
    }
}

/// Raised traffic islands on the centre line, some carrying a sign.
pub(super) fn islands(b: &mut Builder, rng: &mut ChaCha8Rng, ctx: &Ctx) {
    let mut occ = Occupied::default();
    let n = ctx.per_100m(u(rng, 0.2, 0.6));
    for k in 0..=n {
        let x = if k == 0 { u(rng, 15.0, 45.0) } else { u(rng, ctx.x_lo, ctx.x_hi) };
        let len = u(rng, 6.0, 16.0);
        if !occ.take(x - 10.0, x + len + 10.0) {
            continue;
        }
        let (hw, h) = (u(rng, 0.3, 0.5), u(rng, 0.12, 0.18));
        b.island(x, x + len, 0.0, hw, h);
        if rng.random_bool(0.6) {
            b.sign(rng, x + 0.5, 0.0, h);
        }
    }
}

/// Moving cars and motorcyclists in the lanes, and bicyclists along the road edges. Each lane
/// is one track (the ego's lane includes the ego), so nobody drives through anybody.
pub(super) fn traffic(
    b: &mut Builder,
    rng: &mut ChaCha8Rng,
    ctx: &Ctx,
    lanes: usize,
    lane_w: f32,
    ego_y: f32,
    ego_v: f32,
) {
    // Lanes from the right edge to the left edge; the right `lanes` drive +x.
    let lane_y: Vec<f32> = (0..2 * lanes).map(|i| -ctx.road_half + lane_w * (i as f32 + 0.5)).collect();
    let mut tracks: Vec<Track> = lane_y.iter().map(|_| Track::default()).collect();
    let ego_lane = lane_y.iter().position(|&y| (y - ego_y).abs() < 0.01).unwrap_or(0);
    tracks[ego_lane].add(0.0, ego_v, 2.5, ctx.t_end, 0.0);
    let dir = |lane: usize| if lane < lanes { 1.0 } else { -1.0 };
    let (t_end, edge) = (ctx.t_end, [0, 2 * lanes - 1]);
    // A rider: bicycle near the lane's outer edge, or motorcycle in the lane centre.
    let rider =
        |b: &mut Builder, rng: &mut ChaCha8Rng, tracks: &mut [Track], lane: usize, x: f32, motor: bool| {
            let d = dir(lane);
            let v = d * if motor { u(rng, 7.0, 14.0) } else { u(rng, 3.0, 7.0) };
            let y = if motor { lane_y[lane] } else { -d * (ctx.road_half - 0.55) };
            let ok = tracks[lane].add(x, v, 1.1, t_end, 3.0);
            if ok {
                b.two_wheeler(rng, motor, true, x, y, 0.0, if d > 0.0 { 0.0 } else { PI }, [v, 0.0]);
            }
            ok
        };
    let car = |b: &mut Builder, rng: &mut ChaCha8Rng, tracks: &mut [Track], lane: usize, x: f32| {
        let v = dir(lane) * u(rng, 6.0, 14.0);
        let size = Builder::vehicle_size(rng, Vehicle::Car);
        let ok = tracks[lane].add(x, v, 0.5 * size[0], t_end, 4.0);
        if ok {
            let yaw = if v > 0.0 { 0.0 } else { PI };
            let y = lane_y[lane] + u(rng, -0.2, 0.2);
            b.vehicle(rng, Vehicle::Car, size, x, y, 0.0, yaw, [v, 0.0]);
        }
        ok
    };
    // Guaranteed near the start, most common class first (each later one must fit the
    // tracks of the earlier ones for the whole sequence): an oncoming car, a bicyclist
    // (ahead on the right, else oncoming) and an oncoming motorcyclist.
    for _ in 0..50 {
        let x = u(rng, 12.0, 35.0);
        if car(b, rng, &mut tracks, lanes, x) {
            break;
        }
    }
    'cyclist: for lane in edge {
        for _ in 0..20 {
            let x = u(rng, 10.0, 40.0);
            if rider(b, rng, &mut tracks, lane, x, false) {
                break 'cyclist;
            }
        }
    }
    for _ in 0..20 {
        let x = u(rng, 20.0, 70.0);
        if rider(b, rng, &mut tracks, 2 * lanes - 1, x, true) {
            break;
        }
    }
    let density = u(rng, 0.3, 1.2);
    for lane in 0..2 * lanes {
        for _ in 0..ctx.per_100m(density) {
            let x = u(rng, ctx.x_lo, ctx.x_hi);
            match rng.random_range(0..100) {
                0..88 => car(b, rng, &mut tracks, lane, x),
                88..92 => rider(b, rng, &mut tracks, lane, x, true),
                _ => edge.contains(&lane) && rider(b, rng, &mut tracks, lane, x, false),
            };
        }
    }
}
