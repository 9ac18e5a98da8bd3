//! Builders for the static "stuff" of the street: trees and bushes, hedges and fences, street
//! lights and traffic signs, buildings with windowed façades, and traffic islands.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::geometry::Shape;
use super::scene::{u, Builder, Material};
use super::scribble::Stroke;

impl Builder {
    /// A tree: trunk (71) and one or two porous canopy ellipsoids (70), the canopy's
    /// horizontal radius at most `max_r`.
    pub fn tree(&mut self, rng: &mut ChaCha8Rng, x: f32, y: f32, z: f32, scale: f32, max_r: f32) {
        let r = u(rng, 0.11, 0.26) * scale;
        let trunk_h = u(rng, 2.4, 3.8) * scale;
        let stroke = Stroke::vertical(x, 0.02);
        self.push(
            Shape::Cylinder { c: [x, y], r, z0: z, z1: z + trunk_h },
            71,
            0,
            u(rng, 0.3, 0.5),
            stroke,
            [0.0; 2],
        );
        let (rh, rz) = ((u(rng, 1.4, 3.2) * scale).min(max_r), u(rng, 1.3, 2.8) * scale);
        let cz = z + trunk_h + 0.75 * rz;
        let leaf = u(rng, 0.4, 0.6);
        let canopy = Stroke::horizontal(cz - 0.3 * rz, 0.1 * rz);
        let shape = Shape::Ellipsoid { c: [x, y, cz], r: [rh, rh * u(rng, 0.85, 1.1), rz] };
        self.push(shape, 70, 0, leaf, canopy, [0.0; 2]);
        self.last(false, Material::Foliage, 0.25);
        if rng.random_bool(0.4) {
            let (dx, dy) = (u(rng, -0.6, 0.6) * rh, u(rng, -0.4, 0.4) * rh);
            let shape =
                Shape::Ellipsoid { c: [x + dx, y + dy, cz + 0.5 * rz], r: [0.7 * rh, 0.7 * rh, 0.7 * rz] };
            self.push(shape, 70, 0, leaf, canopy, [0.0; 2]);
            self.last(false, Material::Foliage, 0.25);
        }
    }

    /// A bush (vegetation ellipsoid) standing on `z`.
    pub fn bush(&mut self, rng: &mut ChaCha8Rng, x: f32, y: f32, z: f32) {
        let (rh, rz) = (u(rng, 0.6, 1.6), u(rng, 0.5, 1.1));
        let stroke = Stroke::horizontal(z + 0.7 * rz, 0.08);
        let shape = Shape::Ellipsoid { c: [x, y, z + 0.7 * rz], r: [rh, rh * u(rng, 0.7, 1.0), rz] };
        self.push(shape, 70, 0, u(rng, 0.4, 0.6), stroke, [0.0; 2]);
        self.last(false, Material::Foliage, 0.1);
    }

    /// A straight run along x from `x0` to `x1` at `y`: a hedge (70) or a fence (51).
    #[allow(clippy::too_many_arguments)]
    pub fn run(&mut self, rng: &mut ChaCha8Rng, hedge: bool, x0: f32, x1: f32, y: f32, z: f32) {
        let (thick, h, label, refl, porosity) = if hedge {
            (u(rng, 0.5, 1.0), u(rng, 0.8, 1.9), 70, u(rng, 0.4, 0.6), 0.1)
        } else {
            (
                0.06,
                u(rng, 0.9, 1.9),
                51,
                u(rng, 0.2, 0.55),
                if rng.random_bool(0.5) { u(rng, 0.2, 0.6) } else { 0.0 },
            )
        };
        let stroke = Stroke::horizontal(z + 0.5 * h, 0.06);
        let shape = Shape::Box {
            c: [0.5 * (x0 + x1), y, z + 0.5 * h],
            h: [0.5 * (x1 - x0), 0.5 * thick, 0.5 * h],
            yaw: 0.0,
        };
        self.push(shape, label, 0, refl, stroke, [0.0; 2]);
        self.last(false, if hedge { Material::Foliage } else { Material::Matte }, porosity);
    }

    /// A street light on ground `z`, its arm reaching towards the road (`toward` = ±1 in y).
    pub fn street_light(&mut self, rng: &mut ChaCha8Rng, x: f32, y: f32, z: f32, toward: f32) {
        let (r, h, arm) = (u(rng, 0.08, 0.14), u(rng, 6.0, 9.0), u(rng, 1.0, 2.4));
        let refl = u(rng, 0.3, 0.6);
        let stroke = Stroke::vertical(x, 0.015);
        self.push(Shape::Cylinder { c: [x, y], r, z0: z, z1: z + h }, 80, 0, refl, stroke, [0.0; 2]);
        let arm_box =
            Shape::Box { c: [x, y + toward * 0.5 * arm, z + h - 0.1], h: [0.06, 0.5 * arm, 0.06], yaw: 0.0 };
        self.push(arm_box, 80, 0, refl, Stroke::horizontal(z + h - 0.1, 0.05), [0.0; 2]);
        let lamp = Shape::Box { c: [x, y + toward * arm, z + h - 0.2], h: [0.3, 0.18, 0.08], yaw: 0.0 };
        self.push(lamp, 80, 0, refl, Stroke::None, [0.0; 2]);
    }

    /// A traffic sign: a thin post (pole, 80) carrying one or two plates (81) facing along x.
    pub fn sign(&mut self, rng: &mut ChaCha8Rng, x: f32, y: f32, z: f32) {
        let h = u(rng, 2.2, 3.2);
        let stroke = Stroke::vertical(x, 0.012);
        self.push(
            Shape::Cylinder { c: [x, y], r: u(rng, 0.035, 0.05), z0: z, z1: z + h },
            80,
            0,
            0.4,
            stroke,
            [0.0; 2],
        );
        let plates = if rng.random_bool(0.35) { 2 } else { 1 };
        let side = u(rng, 0.25, 0.4);
        for k in 0..plates {
            let cz = z + h - side - k as f32 * (2.0 * side + 0.08);
            let shape = Shape::Box { c: [x + 0.06, y, cz], h: [0.015, side, side], yaw: 0.0 };
            self.push(shape, 81, 0, u(rng, 0.75, 1.0), Stroke::horizontal(cz, 0.06), [0.0; 2]);
            self.last(false, Material::Retro, 0.0);
        }
    }

    /// A building on ground `z` spanning x0..x1 with its street façade at `y_front`; `out` is
    /// the direction away from the street (±1). Sometimes a second, set-back volume on top or
    /// beside gives the block a varied silhouette.
    #[allow(clippy::too_many_arguments)]
    pub fn building(
        &mut self,
        rng: &mut ChaCha8Rng,
        x0: f32,
        x1: f32,
        y_front: f32,
        out: f32,
        z: f32,
        height: f32,
    ) {
        let depth = u(rng, 8.0, 20.0);
        let refl = u(rng, 0.45, 0.8);
        let storey = u(rng, 2.8, 3.6);
        let facade = Material::Facade {
            storey,
            win_w: u(rng, 0.8, 1.8),
            win_h: u(rng, 1.1, 1.8).min(storey - 0.8),
            pitch: u(rng, 2.2, 4.0),
            sill: u(rng, 0.6, 0.95),
        };
        let stroke = Stroke::horizontal(z + u(rng, 1.5, 3.5), 0.13);
        let (cx, len) = (0.5 * (x0 + x1), x1 - x0);
        let shape = Shape::Box {
            c: [cx, y_front + out * 0.5 * depth, z + 0.5 * height],
            h: [0.5 * len, 0.5 * depth, 0.5 * height],
            yaw: 0.0,
        };
        self.push(shape, 50, 0, refl, stroke, [0.0; 2]);
        self.last(false, facade, 0.0);
        if rng.random_bool(0.35) {
            // A set-back upper storey or tower over part of the block.
            let part = u(rng, 0.3, 0.8) * len;
            let px = u(rng, x0 + 0.5 * part, x1 - 0.5 * part + 1e-3);
            let back = u(rng, 1.5, 4.0);
            let extra = u(rng, 3.0, 12.0);
            let d2 = (depth - back).max(3.0);
            let shape = Shape::Box {
                c: [px, y_front + out * (back + 0.5 * d2), z + height + 0.5 * extra],
                h: [0.5 * part, 0.5 * d2, 0.5 * extra],
                yaw: 0.0,
            };
            self.push(shape, 50, 0, refl, stroke, [0.0; 2]);
            self.last(false, facade, 0.0);
        }
    }

    /// A raised traffic island (other-ground, 49) along the centre line.
    pub fn island(&mut self, x0: f32, x1: f32, y: f32, half_w: f32, h: f32) {
        let shape =
            Shape::Box { c: [0.5 * (x0 + x1), y, 0.5 * h], h: [0.5 * (x1 - x0), half_w, 0.5 * h], yaw: 0.0 };
        self.push(
            shape,
            49,
            0,
            0.55,
            Stroke::Band { n: [0.0, 1.0, 0.0], d: y, half_width: 0.08 * half_w },
            [0.0; 2],
        );
    }
}
