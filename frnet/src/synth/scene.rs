//! The synthetic world: primitives with labels and materials, and builders for every kind of
//! object the street holds (vehicles, people, riders, trees, street furniture, buildings).
//!
//! Labels are SemanticKITTI raw ids. Each *thing* (vehicle, person, rider, two-wheeler) gets an
//! instance id unique within its sequence; stuff has instance 0. A vehicle is body + cabin +
//! axle blocks, a person legs + torso + arms + head, a tree trunk + canopy, and so on.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::geometry::Shape;
use super::ground::Ground;
use super::scribble::Stroke;

/// Seconds between scans (10 Hz, as KITTI's HDL-64E).
pub const DT: f32 = 0.1;

/// How a surface answers the laser beyond its reflectivity.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Material {
    Matte,
    /// Retro-reflective sheeting: bright at any incidence (sign plates).
    Retro,
    /// Leaves: echoes come from somewhat inside the envelope, at random incidence.
    Foliage,
    /// A façade with a grid of glass windows (mostly no echo, else dark), in the box's own
    /// frame: storey height, window width and height, horizontal pitch, sill height.
    Facade {
        storey: f32,
        win_w: f32,
        win_h: f32,
        pitch: f32,
        sill: f32,
    },
}

/// One primitive of the world with everything a hit on it reports.
#[derive(Debug, Clone, PartialEq)]
pub struct Prim {
    pub shape: Shape,
    /// SemanticKITTI raw id.
    pub label: u16,
    /// Instance id (0 for stuff).
    pub instance: u16,
    pub refl: f32,
    pub material: Material,
    /// Probability that a ray passes through (foliage, chain-link fences).
    pub porosity: f32,
    pub stroke: Stroke,
    /// Velocity (m/s) along x and y; zero for static primitives.
    pub vel: [f32; 2],
    /// Stable id within the scene, used to key the per-ray pass-through draw.
    pub id: u32,
}

/// The ego vehicle's straight drive along +x: position at scan `k` is `x0 + k·step`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ego {
    pub x0: f64,
    pub y: f64,
    /// Metres per scan (≈1 m, KITTI at 10 Hz and ~36 km/h).
    pub step: f64,
}

/// A sequence's world: ground, static primitives sorted by centre x, and movers.
#[derive(Debug, Clone)]
pub struct Scene {
    pub ground: Ground,
    pub statics: Vec<Prim>,
    /// Largest horizontal radius of a static primitive (pads the x range query).
    pub static_reach: f32,
    pub movers: Vec<Prim>,
    pub ego: Ego,
    /// Key of the ground's intensity texture.
    pub texture_key: u64,
}

impl Scene {
    /// Sorts the statics by centre x and records their reach; call after building.
    pub fn finish(mut self) -> Self {
        self.statics.sort_by(|a, b| a.shape.center_x().total_cmp(&b.shape.center_x()));
        self.static_reach = self.statics.iter().map(|p| p.shape.horizontal_radius()).fold(0.0, f32::max);
        for (i, p) in self.statics.iter_mut().chain(self.movers.iter_mut()).enumerate() {
            p.id = i as u32;
        }
        self
    }

    /// The sensor's world position at scan `k`.
    pub fn sensor_origin(&self, k: usize, height: f32) -> [f64; 3] {
        [self.ego.x0 + k as f64 * self.ego.step, self.ego.y, height as f64]
    }
}

/// Raw ids that are things (carry instance ids), SemanticKITTI's convention.
pub fn is_thing(label: u32) -> bool {
    matches!(label, 10 | 11 | 13 | 15 | 16 | 18 | 20 | 30 | 31 | 32 | 252..=259)
}

/// Kinds of vehicle the builder knows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Vehicle {
    Car,
    Van,
    Bus,
    Truck,
}

/// Collects primitives and hands out instance ids.
#[derive(Debug, Default)]
pub struct Builder {
    pub statics: Vec<Prim>,
    pub movers: Vec<Prim>,
    next_instance: u32,
}

pub(super) fn u(rng: &mut ChaCha8Rng, lo: f32, hi: f32) -> f32 {
    rng.random_range(lo..hi)
}

/// A yawed offset from an object's centre.
fn at(x: f32, y: f32, cs: f32, sn: f32, dx: f32, dy: f32) -> (f32, f32) {
    (x + cs * dx - sn * dy, y + sn * dx + cs * dy)
}

impl Builder {
    /// A fresh instance id, ≥ 1 (wrapping within the 16 bits a `.label` file holds).
    pub fn instance(&mut self) -> u16 {
        self.next_instance += 1;
        ((self.next_instance - 1) % 0xFFFF + 1) as u16
    }

    #[allow(clippy::too_many_arguments)]
    pub fn push(
        &mut self,
        shape: Shape,
        label: u16,
        instance: u16,
        refl: f32,
        stroke: Stroke,
        vel: [f32; 2],
    ) {
        let p = Prim {
            shape,
            label,
            instance,
            refl,
            material: Material::Matte,
            porosity: 0.0,
            stroke,
            vel,
            id: 0,
        };
        if vel == [0.0, 0.0] {
            self.statics.push(p);
        } else {
            self.movers.push(p);
        }
    }

    /// Sets material and porosity of the primitive pushed last.
    pub(super) fn last(&mut self, moving: bool, material: Material, porosity: f32) {
        let list = if moving { &mut self.movers } else { &mut self.statics };
        if let Some(p) = list.last_mut() {
            p.material = material;
            p.porosity = porosity;
        }
    }

    /// Draws the size of a vehicle: (length, width, body top, ground clearance).
    pub fn vehicle_size(rng: &mut ChaCha8Rng, kind: Vehicle) -> [f32; 4] {
        match kind {
            Vehicle::Car => [u(rng, 3.7, 4.9), u(rng, 1.65, 1.9), u(rng, 0.85, 1.05), 0.25],
            Vehicle::Van => [u(rng, 4.8, 5.6), u(rng, 1.9, 2.05), u(rng, 1.9, 2.4), 0.3],
            Vehicle::Bus => [u(rng, 10.0, 12.0), 2.55, u(rng, 2.9, 3.2), 0.35],
            Vehicle::Truck => [u(rng, 6.5, 9.0), 2.45, u(rng, 3.3, 3.9), 0.9],
        }
    }

    /// A vehicle of `size` (see [`Builder::vehicle_size`]) centred at (x, y) on ground `z`,
    /// heading `yaw`. Moving cars are raw 252 (moving-car), parked ones 10.
    #[allow(clippy::too_many_arguments)]
    pub fn vehicle(
        &mut self,
        rng: &mut ChaCha8Rng,
        kind: Vehicle,
        size: [f32; 4],
        x: f32,
        y: f32,
        z: f32,
        yaw: f32,
        vel: [f32; 2],
    ) {
        let moving = vel != [0.0, 0.0];
        let label = match (kind, moving) {
            (Vehicle::Car, false) => 10,
            (Vehicle::Car, true) => 252,
            (Vehicle::Truck, _) => 18,
            (Vehicle::Van | Vehicle::Bus, _) => 20,
        };
        let id = self.instance();
        // Paint: mostly dark-to-mid, a few white cars; KITTI cars average ~0.15 remission.
        let paint = if rng.random_bool(0.15) { u(rng, 0.45, 0.7) } else { u(rng, 0.08, 0.35) };
        let [len, wid, body_top, clear] = size;
        let (sn, cs) = yaw.sin_cos();
        let stroke = Stroke::horizontal(z + 0.5 * (clear + body_top.min(1.2)), 0.08);
        let boxed = |b: &mut Self, dx: f32, hx: f32, hy: f32, z0: f32, z1: f32, refl: f32| {
            let (cx, cy) = at(x, y, cs, sn, dx, 0.0);
            let shape = Shape::Box { c: [cx, cy, z + 0.5 * (z0 + z1)], h: [hx, hy, 0.5 * (z1 - z0)], yaw };
            b.push(shape, label, id, refl, stroke, vel);
        };
        match kind {
            Vehicle::Car => {
                boxed(self, 0.0, 0.5 * len, 0.5 * wid, clear, body_top, paint);
                let cab = u(rng, 0.48, 0.6) * len;
                let top = body_top + u(rng, 0.42, 0.62);
                boxed(self, -0.06 * len, 0.5 * cab, 0.45 * wid, body_top, top, u(rng, 0.05, 0.12));
            }
            Vehicle::Van | Vehicle::Bus => {
                let hood = if kind == Vehicle::Van { 0.9 } else { 0.0 };
                boxed(self, -0.5 * hood, 0.5 * (len - hood), 0.5 * wid, clear, body_top, paint);
                if hood > 0.0 {
                    boxed(self, 0.5 * len - 0.5 * hood, 0.5 * hood, 0.48 * wid, clear, 1.1, paint);
                }
            }
            Vehicle::Truck => {
                let cab_len = 2.1;
                let cargo = len - cab_len - 0.2;
                boxed(self, 0.5 * len - 0.5 * cab_len, 0.5 * cab_len, 0.5 * wid, 0.5, 3.0, paint);
                let cargo_refl = u(rng, 0.3, 0.7);
                boxed(self, -0.5 * len + 0.5 * cargo, 0.5 * cargo, 0.51 * wid, clear, body_top, cargo_refl);
            }
        }
        // Wheels: blocks at the axles close the gap under the body (black rubber).
        let wheel = if kind == Vehicle::Truck { 0.5 } else { 0.33 };
        let axle = 0.5 * len - wheel - 0.35;
        for dx in [axle, -axle] {
            boxed(self, dx, wheel, 0.47 * wid, 0.0, 2.0 * wheel, 0.06);
        }
    }

    /// A person standing or walking along x at (x, y) on ground `z`.
    pub fn person(&mut self, rng: &mut ChaCha8Rng, x: f32, y: f32, z: f32, vel: [f32; 2]) {
        let label = if vel == [0.0, 0.0] { 30 } else { 254 };
        let id = self.instance();
        let s = u(rng, 1.55, 1.95) / 1.75;
        let (cloth, skin) = (u(rng, 0.08, 0.55), u(rng, 0.25, 0.5));
        let stroke = Stroke::vertical(x, 0.02);
        let stride = if vel == [0.0, 0.0] { 0.0 } else { u(rng, -0.18, 0.18) };
        for (dx, dy) in [(stride, 0.1 * s), (-stride, -0.1 * s)] {
            let shape = Shape::Cylinder { c: [x + dx, y + dy], r: 0.07 * s, z0: z, z1: z + 0.86 * s };
            self.push(shape, label, id, cloth, stroke, vel);
        }
        let torso = Shape::Ellipsoid { c: [x, y, z + 1.15 * s], r: [0.14 * s, 0.22 * s, 0.34 * s] };
        self.push(torso, label, id, cloth, stroke, vel);
        for dy in [0.27 * s, -0.27 * s] {
            let arm = Shape::Cylinder { c: [x, y + dy], r: 0.045 * s, z0: z + 0.78 * s, z1: z + 1.42 * s };
            self.push(arm, label, id, cloth, stroke, vel);
        }
        let head = Shape::Ellipsoid { c: [x, y, z + 1.64 * s], r: [0.1 * s, 0.09 * s, 0.12 * s] };
        self.push(head, label, id, skin, stroke, vel);
    }

    /// A two-wheeler along `yaw`: a bicycle (`motor = false`) or motorcycle, with or without
    /// rider. Rider and machine share one label, as in SemanticKITTI (bicyclist 31,
    /// motorcyclist 32; parked bicycle 11, motorcycle 15).
    #[allow(clippy::too_many_arguments)]
    pub fn two_wheeler(
        &mut self,
        rng: &mut ChaCha8Rng,
        motor: bool,
        rider: bool,
        x: f32,
        y: f32,
        z: f32,
        yaw: f32,
        vel: [f32; 2],
    ) {
        let label = match (motor, rider) {
            (false, false) => 11,
            (true, false) => 15,
            (false, true) => 31,
            (true, true) => 32,
        };
        let id = self.instance();
        let (sn, cs) = yaw.sin_cos();
        let stroke = Stroke::horizontal(z + 0.55, 0.06);
        let (len, half_w, top, refl) = if motor {
            (2.05, 0.22, 1.05, u(rng, 0.15, 0.5))
        } else {
            (1.75, 0.05, 0.78, u(rng, 0.15, 0.45))
        };
        let frame =
            Shape::Box { c: [x, y, z + 0.5 * top + 0.05], h: [0.5 * len, half_w, 0.5 * top - 0.05], yaw };
        self.push(frame, label, id, refl, stroke, vel);
        let (hx, hy) = at(x, y, cs, sn, 0.38 * len, 0.0);
        let bar = Shape::Box { c: [hx, hy, z + top + 0.12], h: [0.05, 0.32, 0.06], yaw };
        self.push(bar, label, id, refl, stroke, vel);
        if rider {
            let cloth = u(rng, 0.08, 0.5);
            let (tx, ty) = at(x, y, cs, sn, -0.1, 0.0);
            let torso = Shape::Ellipsoid { c: [tx, ty, z + 1.28], r: [0.26, 0.2, 0.3] };
            self.push(torso, label, id, cloth, stroke, vel);
            let (hx, hy) = at(x, y, cs, sn, 0.12, 0.0);
            let head = Shape::Ellipsoid { c: [hx, hy, z + 1.68], r: [0.12, 0.11, 0.13] };
            self.push(head, label, id, u(rng, 0.2, 0.6), stroke, vel);
            for side in [0.14, -0.14] {
                let (lx, ly) = at(x, y, cs, sn, -0.05, side);
                let leg = Shape::Cylinder { c: [lx, ly], r: 0.075, z0: z + 0.35, z1: z + 1.05 };
                self.push(leg, label, id, cloth, stroke, vel);
            }
        }
    }
}
