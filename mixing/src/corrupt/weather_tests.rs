//! Snow and wet ground: the properties that define them, on constructed and real scans.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::snow::{self, Particles};
use super::wet_ground::{self, fresnel_power, ground_transmittance};
use super::*;
use crate::test_util::{multiset, real_pair, row_key};

fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

fn run(c: Corruption, level: Level, scan: &Scan, seed: u64) -> (CorruptPlan, Scan) {
    Corrupt::new(c, level, Robo3dSet::Semantickitti).run(&mut rng(seed), scan).unwrap()
}

#[test]
fn fresnel_conserves_energy_and_matches_normal_incidence() {
    for n in [(1.0003, 1.33), (1.33, 1.0003)] {
        for deg in [0.0f64, 10.0, 30.0, 45.0] {
            let (rs, ts, rp, tp, _) = fresnel_power(deg.to_radians(), n.0, n.1);
            assert!((rs + ts - 1.0).abs() < 1e-12 && (rp + tp - 1.0).abs() < 1e-12, "{n:?} {deg}");
        }
    }
    let (rs, _, rp, _, out) = fresnel_power(0.0, 1.0003, 1.33);
    let r0 = ((1.0003f64 - 1.33) / (1.0003 + 1.33)).powi(2);
    assert!((rs - r0).abs() < 1e-15 && (rp - r0).abs() < 1e-15 && out == 0.0);
    // Through the film and back a dark ground returns less than it reflects dry, and the sum
    // of multiple reflections is the closed form at ρ = 1: T_a T_w / (1 − R_w).
    assert!(ground_transmittance(0.3, 0.2) < 0.2);
    let (_, tas, _, _, o) = fresnel_power(0.3, 1.0003, 1.33);
    let (rws, tws, _, _, _) = fresnel_power(o, 1.33, 1.0003);
    assert!(ground_transmittance(0.3, 1.0) >= tas * tws / (1.0 - rws) - 1e-15);
}

/// A flat road ring of `n` points 10..60 m out at the sensor's height, remission falling with
/// range as a diffuse surface's does, plus `k` car points above it (raw ids 40 road, 10 car).
fn road_and_cars(n: usize, k: usize) -> Scan {
    let mut r = rng(3);
    let mut xyzi = Vec::new();
    let mut labels = Vec::new();
    use rand::Rng;
    for i in 0..n + k {
        let a: f32 = r.random_range(0.0..std::f32::consts::TAU);
        let d: f32 = r.random_range(10.0..60.0);
        let ground = i < n;
        let z = if ground { -1.73 } else { -0.5 };
        let base = if ground { 0.45 } else { 0.3 };
        let intensity = (base * 1.73 / d + r.random_range(0.0..0.08f32)).min(1.0);
        xyzi.push([d * a.cos(), d * a.sin(), z, intensity]);
        labels.push(if ground { 40 } else { 10 });
    }
    Scan::from_xyzi(xyzi).with_labels(labels, None).unwrap()
}

#[test]
fn wet_ground_changes_only_ground_points_and_only_darkens_them() {
    let scan = road_and_cars(6000, 2000);
    let mut kept_before = usize::MAX;
    for level in Level::ALL {
        let (plan, out) = run(Corruption::WetGround, level, &scan, 0);
        let CorruptPlan::WetGround { ground, .. } = &plan else { panic!("{plan:?}") };
        assert_eq!(ground, &Robo3dSet::Semantickitti.ground_classes());
        let labels = out.semantic.as_ref().unwrap();
        // Non-ground first, untouched and in order; then a subset of the ground, in order.
        let cars: Vec<usize> =
            (0..scan.len()).filter(|&i| scan.semantic.as_ref().unwrap()[i] == 10).collect();
        for (j, &i) in cars.iter().enumerate() {
            assert_eq!(row_key(&out, j), row_key(&scan, i), "car point {i}");
        }
        let mut src = 0;
        for (p, &l) in out.xyzi.iter().zip(labels).skip(cars.len()) {
            assert_eq!(l, 40);
            while scan.xyzi[src][..3] != p[..3] {
                src += 1;
            }
            assert!(p[3] <= scan.xyzi[src][3], "wetting only darkens");
        }
        let kept = out.len() - cars.len();
        assert!(kept < 6000, "{level}: some ground points fall under the noise floor");
        assert!(kept <= kept_before, "{level}: deeper water keeps no more ground ({kept} > {kept_before})");
        kept_before = kept;
        let back: CorruptPlan = serde_json::from_str(&serde_json::to_string(&plan).unwrap()).unwrap();
        assert_eq!(Corrupt::default().apply(&back, &scan).unwrap(), out);
    }
    // Fewer than 1000 ground points: Robo3D leaves the scan as it is.
    let few = road_and_cars(999, 50);
    assert_eq!(run(Corruption::WetGround, Level::Heavy, &few, 0).1, few);
    let err = wet_ground::apply(&scan, -1.0, 0.3, &[40], 1.0, 5.0).unwrap_err().to_string();
    assert!(err.contains("wet_ground") && err.contains("-1"), "{err}");
}

#[test]
fn snowflakes_fill_the_occupancy_without_touching_each_other_or_the_sensor() {
    let (rate, v) = snow::RATES[2];
    let p = Particles::sample(rate, v, 7, 0);
    let n = p.range.len();
    let covered: f64 = p.radius.iter().map(|r| r * r).sum();
    let target = snow::occupancy(rate, v) * 80.0 * 80.0;
    let last = p.radius[n - 1] * p.radius[n - 1];
    assert!(covered >= target && covered - last < target, "stops at the first flake past the target");
    assert!(p.range.iter().zip(&p.radius).all(|(r, rho)| r > rho && *r <= 80.0));
    // Exponential diameters of mean μ cut by a uniform plane: E[ρ²] = E[D²]/6 = μ²/3.
    let mu = 1e-2 / snow::gunn_lambda(rate, v);
    let mean_r2 = covered / n as f64;
    assert!((mean_r2 / (mu * mu / 3.0) - 1.0).abs() < 0.05, "E[rho^2] {mean_r2:e} vs {:e}", mu * mu / 3.0);
    // No two discs overlap (checked on a grid of 5 cm cells).
    let mut cells: std::collections::HashMap<(i64, i64), Vec<usize>> = Default::default();
    for i in 0..n {
        let (x, y) = (p.range[i] * p.azimuth[i].cos(), p.range[i] * p.azimuth[i].sin());
        cells.entry(((x / 0.05).floor() as i64, (y / 0.05).floor() as i64)).or_default().push(i);
    }
    for (&(cx, cy), members) in &cells {
        for &i in members {
            for dx in -1..=1 {
                for dy in -1..=1 {
                    for &j in cells.get(&(cx + dx, cy + dy)).into_iter().flatten() {
                        if j <= i {
                            continue;
                        }
                        let (xi, yi) = (p.range[i] * p.azimuth[i].cos(), p.range[i] * p.azimuth[i].sin());
                        let (xj, yj) = (p.range[j] * p.azimuth[j].cos(), p.range[j] * p.azimuth[j].sin());
                        assert!(
                            (xi - xj).hypot(yi - yj) > p.radius[i] + p.radius[j] - 1e-9,
                            "{i} and {j} touch"
                        );
                    }
                }
            }
        }
    }
    // Same seed, same flakes.
    assert_eq!(Particles::sample(rate, v, 7, 0).radius, p.radius);
}

#[test]
fn a_beam_shares_its_cone_among_flakes_nearest_first() {
    let p = Particles::sample(snow::RATES[0].0, snow::RATES[0].1, 11, 3);
    let (mut blocked, mut tried) = (0, 0);
    for k in 0..20_000 {
        let phi = k as f64 * std::f64::consts::TAU / 20_000.0;
        let e = p.occlusion(phi, 40.0);
        tried += 1;
        if e.is_empty() {
            continue;
        }
        blocked += 1;
        let total: f64 = e.iter().map(|x| x.1).sum();
        assert!((total - 1.0).abs() < 1e-9, "shares sum to the whole cone: {e:?}");
        assert_eq!(e.last().unwrap().0, 40.0, "the target comes last");
        assert!(e.windows(2).all(|w| w[0].0 <= w[1].0), "nearest first: {e:?}");
        // A flake alone in the cone blocks exactly the angle it subtends (if inside the cone).
        if e.len() == 2 {
            let i = (0..p.range.len()).find(|&i| p.range[i] == e[0].0).unwrap();
            let rel = (p.azimuth[i] - phi + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                - std::f64::consts::PI;
            if rel.abs() + p.half_angle[i] < 0.0015 {
                assert!((e[0].1 - 2.0 * p.half_angle[i] / 0.003).abs() < 1e-9);
            }
        }
    }
    // Expected beams with a flake within 40 m: 1 − exp(−density · wedge area), the wedge
    // widened by the flakes' own angular size; at light snow well over half the beams.
    let share = blocked as f64 / tried as f64;
    assert!(share > 0.5 && share < 1.0, "{share}");
    // A target in front of every flake is never blocked.
    assert!(p.occlusion(1.0, 0.0).is_empty());
}

#[test]
fn the_strongest_echo_of_an_unblocked_target_is_the_target() {
    for d in [3.0, 17.3, 60.0, 110.0] {
        let (_, dm) = snow::strongest_echo(&[(d, 1.0)], 255.0);
        assert!((dm - d).abs() < 0.2, "{d}: {dm}");
    }
    // A flake at 5 m holding a tenth of the cone outshines a target at 40 m (1/r² law).
    let (i, dm) = snow::strongest_echo(&[(5.0, 0.1), (40.0, 0.9)], 255.0);
    assert!((dm - 5.0).abs() < 0.2 && (i - 0.9 * 255.0 * 0.1 / 25.0).abs() < 0.01 * i, "{i} {dm}");
}

#[test]
fn snow_on_real_scans_labels_every_moved_point_snow_and_keeps_the_rest_in_place() {
    let Some((scan, _)) = real_pair() else { return };
    let original = multiset((0..scan.len()).map(|i| {
        let mut k = row_key(&scan, i);
        k.0[3] = 0; // intensity may change
        k
    }));
    let mut counts = Vec::new();
    for level in Level::ALL {
        let (plan, out) = run(Corruption::Snow, level, &scan, 1);
        let labels = out.semantic.as_ref().unwrap();
        let snowy = labels.iter().filter(|&&l| l == 22).count();
        assert!(snowy > 0, "{level}: no snow point");
        for (i, &l) in labels.iter().enumerate() {
            let mut k = row_key(&out, i);
            k.0[3] = 0;
            if l == 22 {
                // Moved along its own ray in front of the target.
                let r = out.xyzi[i][..3].iter().map(|v| v * v).sum::<f32>().sqrt();
                assert!(r < 121.0, "{r}");
            } else {
                assert!(original.contains_key(&k), "{level}: point {i} neither kept in place nor snow");
            }
            assert!(out.xyzi[i][3] >= 0.0 && out.xyzi[i][3] <= 1.0);
        }
        assert!(out.len() < scan.len(), "{level}: the noise floor deletes points");
        counts.push((out.len(), snowy));
        let back: CorruptPlan = serde_json::from_str(&serde_json::to_string(&plan).unwrap()).unwrap();
        assert_eq!(Corrupt::default().apply(&back, &scan).unwrap(), out, "{level}: replay");
    }
    // Heavier snow (larger flakes, higher occupancy) makes more snow points; it deletes fewer
    // points, because at light snow more, smaller flakes block more beams (Robo3D's levels).
    assert!(counts.windows(2).all(|w| w[1].1 > w[0].1), "snow points grow with severity: {counts:?}");
    eprintln!("snow on 00/000000 ({} points): (kept, snow) light/moderate/heavy = {counts:?}", scan.len());
}

#[test]
fn wet_ground_on_real_scans_darkens_and_thins_the_road_as_water_rises() {
    let Some((scan, _)) = real_pair() else { return };
    let ground = Robo3dSet::Semantickitti.ground_classes();
    let is_ground = |s: &Scan, i: usize| ground.contains(&s.semantic.as_ref().unwrap()[i]);
    let total =
        |s: &Scan| (0..s.len()).filter(|&i| is_ground(s, i)).map(|i| s.xyzi[i][3] as f64).sum::<f64>();
    let clean_ground = (0..scan.len()).filter(|&i| is_ground(&scan, i)).count();
    let mut last = (clean_ground, total(&scan));
    let mut seen = Vec::new();
    for level in Level::ALL {
        let out = run(Corruption::WetGround, level, &scan, 0).1;
        let n = (0..out.len()).filter(|&i| is_ground(&out, i)).count();
        assert_eq!(out.len() - n, scan.len() - clean_ground, "{level}: every non-ground point stays");
        let t = total(&out);
        assert!(
            n <= last.0 && t < last.1,
            "{level}: ground {n} (was {}), remission {t} (was {})",
            last.0,
            last.1
        );
        last = (n, t);
        seen.push(n);
    }
    eprintln!("wet ground on 00/000000: ground points {clean_ground} clean, {seen:?} light/moderate/heavy");
}

#[test]
fn bad_snow_and_wet_ground_plans_are_one_line_errors() {
    let scan = road_and_cars(1200, 10);
    let (plan, _) = run(Corruption::Snow, Level::Light, &scan, 2);
    let CorruptPlan::Snow { rate, velocity, particle_seed, rule, ground, label, intensity_max, .. } = plan
    else {
        panic!("{plan:?}")
    };
    let bad = CorruptPlan::Snow {
        rate,
        velocity,
        particle_seed,
        order: vec![0; 64],
        rule,
        ground: ground.clone(),
        label,
        intensity_max,
    };
    let err = Corrupt::default().apply(&bad, &scan).unwrap_err().to_string();
    assert!(err.contains("snow.order") && err.contains("permutation") && !err.contains('\n'), "{err}");
    let order: Vec<u32> = (0..64).collect();
    let bad =
        CorruptPlan::Snow { rate: -1.0, velocity, particle_seed, order, rule, ground, label, intensity_max };
    let err = Corrupt::default().apply(&bad, &scan).unwrap_err().to_string();
    assert!(err.contains("snow") && err.contains("-1"), "{err}");
    let unlabelled = Scan::from_xyzi(scan.xyzi.clone());
    let err = run_err(Corruption::WetGround, &unlabelled);
    assert!(err.contains("wet_ground") && err.contains("labels"), "{err}");
    assert!(run_err(Corruption::Snow, &unlabelled).contains("labels"));
}

fn run_err(c: Corruption, scan: &Scan) -> String {
    Corrupt::new(c, Level::Heavy, Robo3dSet::Semantickitti).run(&mut rng(0), scan).unwrap_err().to_string()
}

#[test]
fn fog_rounds_intensities_only_on_a_0_to_255_scale() {
    let scan = road_and_cars(50, 50);
    let plan = |t: Corrupt| match t.run(&mut rng(0), &scan).unwrap().0 {
        CorruptPlan::Fog { round_intensity, .. } => round_intensity,
        other => panic!("{other:?}"),
    };
    let nus = Corrupt::new(Corruption::Fog, Level::Heavy, Robo3dSet::Nuscenes);
    assert!(plan(nus.clone()), "nuScenes' stored 0..255 intensities are rounded, as Robo3D does");
    assert!(!plan(Corrupt { intensity_max: Some(1.0), ..nus }), "[0, 1] remission is not");
    assert!(!plan(Corrupt::new(Corruption::Fog, Level::Heavy, Robo3dSet::Semantickitti)));
}
