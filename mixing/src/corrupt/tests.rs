use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::cross_sensor::pattern;
use super::*;
use crate::test_util::{real_pair, row_key, synthetic};

/// A native-order 64-beam scan: beam b sweeps the azimuth once, top beam first, `per` points a
/// beam, starting just past u = 0 as the HDL-64E's files do. Labels: the beam id.
fn native_order(beams: u32, per: usize) -> Scan {
    let mut xyzi = Vec::new();
    let mut labels = Vec::new();
    for b in 0..beams {
        let pitch = (2.5 - b as f32 * 24.5 / (beams - 1) as f32).to_radians();
        for k in 0..per {
            // Robo3D's u = ½(−atan2(y, −x)/π + 1) runs from 0 to 1 once per beam.
            let u = (k as f32 + 0.5) / per as f32;
            let a = (1.0 - 2.0 * u) * std::f32::consts::PI; // atan2(y, −x) = −(2u − 1)π
            let (y, mx) = (a.sin(), a.cos());
            let r = 10.0 + (k % 7) as f32;
            xyzi.push([-mx * r * pitch.cos(), y * r * pitch.cos(), r * pitch.sin(), 0.3]);
            labels.push(b);
        }
    }
    Scan::from_xyzi(xyzi).with_labels(labels, None).unwrap()
}

fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

fn run(c: Corruption, level: Level, set: Robo3dSet, scan: &Scan, seed: u64) -> (CorruptPlan, Scan) {
    Corrupt::new(c, level, set).run(&mut rng(seed), scan).unwrap()
}

#[test]
fn scan_order_rule_finds_native_beams_and_falls_back_on_shuffled_scans() {
    let scan = native_order(64, 200);
    let grid = Robo3dSet::Semantickitti.beam_grid();
    let rule = BeamRule::detect(&scan, grid);
    assert_eq!(rule, BeamRule::ScanOrder { beams: 64 });
    assert_eq!(rule.beam_ids(&scan).unwrap(), scan.semantic.clone().unwrap());

    // Shuffling breaks the order: thousands of "starts", so the elevation row is used. It is
    // not the beam id (the grid's rows are not the HDL-64E's beam pitches) but a monotone
    // function of it: each beam falls in one row, lower beams in lower rows.
    let mut order: Vec<usize> = (0..scan.len()).collect();
    rand::seq::SliceRandom::shuffle(order.as_mut_slice(), &mut rng(1));
    let shuffled = scan.select(&order);
    let rule = BeamRule::detect(&shuffled, grid);
    assert!(matches!(rule, BeamRule::ElevationRow { .. }), "{rule:?}");
    let rows = rule.beam_ids(&shuffled).unwrap();
    let mut row_of = vec![None; 64];
    for (&row, &beam) in rows.iter().zip(shuffled.semantic.as_ref().unwrap()) {
        assert!(*row_of[beam as usize].get_or_insert(row) == row, "beam {beam} spans rows");
    }
    let row_of: Vec<u32> = row_of.into_iter().map(Option::unwrap).collect();
    assert!(row_of.windows(2).all(|w| w[0] <= w[1]), "{row_of:?}");
    assert!(row_of.windows(2).filter(|w| w[0] < w[1]).count() >= 50, "{row_of:?}");

    // A ring channel wins over both.
    let mut ringed = Scan::from_xyzi(vec![[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]]);
    ringed.extra_names = vec!["ring".into()];
    ringed.extra = vec![7.0, 3.0];
    assert_eq!(BeamRule::detect(&ringed, grid), BeamRule::Ring);
    assert_eq!(BeamRule::Ring.beam_ids(&ringed).unwrap(), vec![7, 3]);
}

#[test]
fn beam_missing_deletes_exactly_the_drawn_beams_from_the_middle_of_the_fan() {
    let scan = native_order(64, 50);
    for (level, count) in [(Level::Light, 16), (Level::Moderate, 32), (Level::Heavy, 48)] {
        let (plan, out) = run(Corruption::BeamMissing, level, Robo3dSet::Semantickitti, &scan, 5);
        let CorruptPlan::BeamMissing { beams, .. } = &plan else { panic!("{plan:?}") };
        assert_eq!(beams.len(), count);
        assert!(beams.iter().all(|b| (4..=58).contains(b)), "{beams:?}");
        let labels = out.semantic.as_ref().unwrap();
        assert!(labels.iter().all(|l| !beams.contains(l)), "a dropped beam survived");
        let distinct = {
            let mut b = beams.clone();
            b.sort_unstable();
            b.dedup();
            b.len()
        };
        assert_eq!(out.len(), scan.len() - distinct * 50);
        // The survivors are the input's rows, in order.
        let kept: Vec<usize> = (0..scan.len()).filter(|&i| !beams.contains(&(i as u32 / 50))).collect();
        assert!(kept.iter().enumerate().all(|(j, &i)| row_key(&out, j) == row_key(&scan, i)));
    }
}

#[test]
fn cross_sensor_patterns_are_numpys_arange_and_halve_the_rest() {
    let light = pattern(64, Level::Light);
    assert_eq!(light, (1..64).step_by(4).collect::<Vec<u32>>());
    assert_eq!(pattern(64, Level::Moderate), (1..64).step_by(2).collect::<Vec<u32>>());
    let heavy = pattern(64, Level::Heavy);
    // arange(1, 64, 1.33).astype(int): 1, 2.33, 3.66, 4.99, 6.32, 7.65, 8.98, 10.31, ...
    assert_eq!(heavy.len(), 48);
    assert_eq!(&heavy[..8], &[1, 2, 3, 4, 6, 7, 8, 10]);
    assert_eq!(*heavy.last().unwrap(), 63); // 1 + 47 · 1.33 = 63.51
    assert_eq!([8, 16, 24], [Level::Light, Level::Moderate, Level::Heavy].map(|l| pattern(32, l).len()));

    let scan = native_order(64, 50);
    let (_, out) = run(Corruption::CrossSensor, Level::Moderate, Robo3dSet::Semantickitti, &scan, 0);
    assert_eq!(out.len(), 32 * 50 / 2);
    assert!(out.semantic.unwrap().iter().all(|b| b % 2 == 0), "odd beams are the ones dropped");
}

#[test]
fn crosstalk_moves_a_share_of_points_and_labels_them_ignore() {
    let scan = synthetic(3, 5000);
    for (set, label, share) in [(Robo3dSet::Semantickitti, 23, 0.01), (Robo3dSet::Nuscenes, 43, 0.05)] {
        let (plan, out) = run(Corruption::Crosstalk, Level::Heavy, set, &scan, 9);
        assert!(matches!(plan, CorruptPlan::Crosstalk { count, .. } if count == (share * 5000.0) as usize));
        assert_eq!(out.len(), scan.len());
        let moved: Vec<usize> = (0..scan.len()).filter(|&i| out.xyzi[i] != scan.xyzi[i]).collect();
        assert_eq!(moved.len(), (share * 5000.0) as usize);
        let (a, b) = (out.semantic.as_ref().unwrap(), scan.semantic.as_ref().unwrap());
        for i in 0..scan.len() {
            assert_eq!(a[i] == label, moved.contains(&i), "point {i}");
            if !moved.contains(&i) {
                assert_eq!(a[i], b[i]);
            }
        }
        assert_eq!(out.extra, scan.extra, "extra channels (the ring) are not noised");
    }
}

#[test]
fn incomplete_echo_thins_each_vehicle_class_and_nothing_else() {
    // 40 cars (10 + 252 together), 8 bicycles (too few), 30 roads.
    let mut labels = vec![10; 25];
    labels.extend([252; 15]);
    labels.extend([11; 8]);
    labels.extend([40; 30]);
    let n = labels.len();
    let scan = Scan::from_xyzi((0..n).map(|i| [i as f32, 1.0, 0.0, 0.1]).collect())
        .with_labels(labels, None)
        .unwrap();
    let (_, out) = run(Corruption::IncompleteEcho, Level::Light, Robo3dSet::Semantickitti, &scan, 2);
    let count = |v: &[u32], ids: &[u32]| v.iter().filter(|l| ids.contains(l)).count();
    let s = out.semantic.as_ref().unwrap();
    assert_eq!(count(s, &[10, 252]), 40 - 30); // ⌊40 · 0.75⌋ = 30 deleted
    assert_eq!(count(s, &[11]), 8);
    assert_eq!(count(s, &[40]), 30);
    // Survivors are input rows in order (x is the input index).
    assert!(out.xyzi.windows(2).all(|w| w[0][0] < w[1][0]));
    assert!((0..out.len()).all(|j| s[j] == scan.semantic.as_ref().unwrap()[out.xyzi[j][0] as usize]));
    let unlabelled = Scan::from_xyzi(vec![[1.0, 0.0, 0.0, 0.0]]);
    let err = Corrupt::new(Corruption::IncompleteEcho, Level::Light, Robo3dSet::Semantickitti)
        .run(&mut rng(0), &unlabelled)
        .unwrap_err();
    assert!(err.to_string().contains("semantic labels"), "{err}");
}

#[test]
fn motion_blur_shifts_every_point_by_one_offset_plus_small_jitter() {
    let scan = synthetic(4, 20_000);
    let (plan, out) = run(Corruption::MotionBlur, Level::Heavy, Robo3dSet::Semantickitti, &scan, 11);
    let CorruptPlan::MotionBlur { offset, sigma, .. } = plan else { panic!() };
    assert_eq!(sigma, 0.3);
    assert_eq!(out.semantic, scan.semantic);
    for (c, shift) in offset.into_iter().enumerate() {
        let d: Vec<f32> = (0..scan.len()).map(|i| out.xyzi[i][c] - scan.xyzi[i][c] - shift).collect();
        let mean = d.iter().sum::<f32>() / d.len() as f32;
        let std = (d.iter().map(|x| (x - mean).powi(2)).sum::<f32>() / d.len() as f32).sqrt();
        let want = if c == 2 { 0.015 } else { 0.03 };
        assert!(mean.abs() < 0.002, "axis {c}: jitter mean {mean}");
        assert!((std - want).abs() < 0.1 * want, "axis {c}: jitter std {std}, want {want}");
    }
    assert!((0..scan.len()).all(|i| out.xyzi[i][3] == scan.xyzi[i][3]), "intensity unchanged");
}

#[test]
fn plans_replay_byte_identically_from_json_with_a_default_instance() {
    let scan = native_order(64, 40);
    for c in Corruption::ALL {
        for level in Level::ALL {
            let (plan, out) = run(c, level, Robo3dSet::Semantickitti, &scan, 21);
            let back: CorruptPlan = serde_json::from_str(&serde_json::to_string(&plan).unwrap()).unwrap();
            let replay = Corrupt::default().apply(&back, &scan).unwrap();
            let bits = |s: &Scan| (0..s.len()).map(|i| row_key(s, i)).collect::<Vec<_>>();
            assert_eq!(bits(&replay), bits(&out), "{c} {level}");
            assert_eq!(run(c, level, Robo3dSet::Semantickitti, &scan, 21).0, plan, "same seed, same plan");
        }
    }
}

#[test]
fn corruption_and_level_names_parse_and_bad_names_are_one_line_errors() {
    assert_eq!("cross_sensor".parse::<Corruption>().unwrap(), Corruption::CrossSensor);
    assert!("fogg".parse::<Corruption>().unwrap_err().to_string().contains("fogg"));
    assert_eq!("heavy".parse::<Level>().unwrap(), Level::Heavy);
}

#[test]
fn real_kitti_scans_are_in_native_order_and_their_beams_descend() {
    let Some((a, b)) = real_pair() else { return };
    for scan in [a, b] {
        let rule = BeamRule::detect(&scan, Robo3dSet::Semantickitti.beam_grid());
        assert_eq!(rule, BeamRule::ScanOrder { beams: 64 });
        let ids = rule.beam_ids(&scan).unwrap();
        // Median pitch per beam falls from the top beam to the bottom one (HDL-64E: +2° to
        // −24.9°), with only the two banks' interleaving allowed to break it by a little.
        let mut pitches: Vec<Vec<f32>> = vec![Vec::new(); 64];
        for (i, &b) in ids.iter().enumerate() {
            let [x, y, z, _] = scan.xyzi[i];
            pitches[b as usize].push(z.atan2((x * x + y * y).sqrt()).to_degrees());
        }
        let medians: Vec<f32> = pitches
            .iter_mut()
            .filter(|p| p.len() > 100)
            .map(|p| {
                p.sort_by(f32::total_cmp);
                p[p.len() / 2]
            })
            .collect();
        assert!(medians.len() >= 60, "{} well-filled beams", medians.len());
        assert!(medians[0] > 0.0 && *medians.last().unwrap() < -20.0, "{medians:?}");
        let rises = medians.windows(2).filter(|w| w[1] > w[0] + 0.2).count();
        assert!(rises <= 2, "median pitch rises {rises} times: {medians:?}");
    }
}

#[test]
fn a_corruption_is_a_pipeline_step_whose_plan_replays_from_toml() {
    use crate::pipeline::{Pipeline, PipelineConfig, PipelinePlan};
    let config: PipelineConfig = toml::from_str(
        r#"
        [[steps]]
        op = "corrupt"
        corruption = "beam_missing"
        level = "heavy"

        [[steps]]
        op = "corrupt"
        p = 0.5
        corruption = "crosstalk"
        level = "light"
        dataset = "semantickitti"
        "#,
    )
    .unwrap();
    let pipeline = Pipeline::new(config).unwrap();
    let scan = native_order(64, 30);
    let none: &[Scan] = &[];
    let (plan, out) = pipeline.run(&mut rng(3), &scan, none).unwrap();
    assert!(out.len() < scan.len());
    let back: PipelinePlan = toml::from_str(&toml::to_string(&plan).unwrap()).unwrap();
    assert_eq!(back.replay(&scan, none).unwrap(), out);

    let bad: Result<PipelineConfig, _> =
        toml::from_str("[[steps]]\nop = \"corrupt\"\ncorruption = \"snowy\"\nlevel = \"light\"\n");
    let err = bad.unwrap_err().to_string();
    assert!(err.contains("snowy"), "{err}");
}

/// The soft response by an independent rule: midpoint sums over the echo range R' = R − ct/2
/// (dt = 2 dR'/c) on 200,000 cells, instead of Simpson over t.
fn response_by_range(alpha: f64, r: f64) -> f64 {
    let (c, tau) = (299_792_458.0f64, 20e-9f64);
    let n = 200_000;
    let (lo, hi) = (r - c * tau, r);
    let h = (hi - lo) / n as f64;
    (0..n)
        .map(|k| {
            let rr = lo + (k as f64 + 0.5) * h;
            if rr <= 0.9 {
                return 0.0;
            }
            let t = 2.0 * (r - rr) / c;
            let s = (std::f64::consts::PI * t / (2.0 * tau)).sin();
            let xi = ((rr - 0.9) / 0.1).clamp(0.0, 1.0);
            s * s * (-2.0 * alpha * rr).exp() * xi / (rr * rr) * 2.0 * h / c
        })
        .sum()
}

#[test]
fn fog_response_matches_an_independent_integral_and_the_far_field_limit() {
    for alpha in [0.0, 0.06] {
        for r in [1.5, 3.0, 6.0, 25.0, 150.0] {
            let ours = fog::soft_response(alpha, r);
            let other = response_by_range(alpha, r);
            assert!((ours - other).abs() <= 2e-3 * other, "alpha {alpha} r {r}: {ours:e} vs {other:e}");
        }
    }
    // Far away the 6 m pulse sees ~constant 1/R²: the integral tends to τ_h / R² (∫ sin² = τ_h).
    let r = 150.0;
    assert!((fog::soft_response(0.0, r) * r * r / 20e-9 - 1.0).abs() < 0.05);
    // Inside the crossover there is no fog echo.
    assert_eq!(fog::soft_response(0.0, 0.8), 0.0);
    // Simpson is exact for cubics on an odd sample count; 'avg' (even count) for lines.
    let cubic: Vec<f64> = (0..9).map(|i| (i as f64 * 0.5).powi(3)).collect();
    assert!((fog::simpson_avg(&cubic, 0.5) - 4.0f64.powi(4) / 4.0).abs() < 1e-12);
    let line: Vec<f64> = (0..10).map(|i| 3.0 * i as f64 * 0.5 + 1.0).collect();
    assert!((fog::simpson_avg(&line, 0.5) - (1.5 * 4.5 * 4.5 + 4.5)).abs() < 1e-12);
}

#[test]
fn fog_table_is_a_running_peak_in_front_of_the_target() {
    let t = fog::FogTable::build(0.03);
    assert_eq!(t.distance.len(), 2001);
    assert!(t.integral.windows(2).all(|w| w[1] >= w[0]), "the peak over R <= r0 can only grow");
    assert!(t.distance.iter().zip(0..).all(|(&d, k)| d <= k as f64 / 10.0 + 1e-9), "the fog is in front");
    let (d, i) = t.lookup(50.0);
    assert!(d > 0.9 && d < 8.0 && i > 0.0, "peak a few metres out: {d} m, {i:e}");
    assert_eq!(t.lookup(0.5), (0.0, 0.0));
    assert_eq!(t.lookup(1e6), t.lookup(200.0));
}

#[test]
fn fog_moves_the_points_whose_fog_echo_wins_and_attenuates_the_rest() {
    let scan = synthetic(6, 4000);
    let (alpha, seed) = (0.06, 5);
    let apply = |beta| fog::apply(&scan, alpha, beta, seed, 21, false).unwrap();
    let heavy = apply(fog::BETAS[2]);
    let light = apply(fog::BETAS[0]);
    let table = fog::FogTable::build(alpha);
    let fogged = |out: &Scan| -> Vec<usize> {
        (0..out.len()).filter(|&i| out.semantic.as_ref().unwrap()[i] == 21).collect()
    };
    let (h, l) = (fogged(&heavy), fogged(&light));
    assert!(!h.is_empty() && h.len() > l.len(), "heavy {} light {}", h.len(), l.len());
    assert!(l.iter().all(|i| h.contains(i)), "denser fog takes every point lighter fog took");
    for i in 0..scan.len() {
        let [x, y, z, inten] = scan.xyzi[i];
        let r0 = ((x * x + y * y + z * z) as f64).sqrt();
        let (d, integral) = table.lookup(r0);
        let fog = integral * inten as f64 * r0 * r0 * fog::BETAS[2] / fog::BETA0;
        let hard = inten as f64 * (-2.0 * alpha * r0).exp();
        let p = heavy.xyzi[i];
        assert_eq!(h.contains(&i), fog > hard, "point {i}");
        if fog > hard {
            assert!((p[3] as f64 - fog).abs() <= 1e-6 * fog.max(1.0));
            // Range d · r0 / u with u in (r0 − 10, r0 + 10).
            let r = ((p[0] * p[0] + p[1] * p[1] + p[2] * p[2]) as f64).sqrt();
            if r0 > 10.5 {
                assert!(
                    r >= d * r0 / (r0 + 10.0) * 0.999 && r <= d * r0 / (r0 - 10.0) * 1.001,
                    "point {i}: {r}"
                );
            }
        } else {
            assert_eq!(&p[..3], &scan.xyzi[i][..3]);
            assert!((p[3] as f64 - hard).abs() <= 1e-6);
        }
    }
}

#[test]
fn a_pipeline_in_training_ids_sets_its_own_noise_label_and_vehicle_classes() {
    use crate::pipeline::{Pipeline, PipelineConfig};
    // Training ids (SemanticKITTI): 0 car .. 4 other-vehicle, 19 ignore.
    let config: PipelineConfig = toml::from_str(
        r#"
        [[steps]]
        op = "corrupt"
        corruption = "crosstalk"
        level = "heavy"
        noise_label = 19

        [[steps]]
        op = "corrupt"
        corruption = "incomplete_echo"
        level = "heavy"
        vehicle_classes = [[0], [1], [2], [3], [4]]
        "#,
    )
    .unwrap();
    let mut labels: Vec<u32> = vec![0; 400];
    labels.extend([8; 600]); // road
    let n = labels.len();
    let scan = Scan::from_xyzi((0..n).map(|i| [10.0 + i as f32 * 0.01, 1.0, -1.0, 0.2]).collect())
        .with_labels(labels, None)
        .unwrap();
    let none: &[Scan] = &[];
    let (_, out) = Pipeline::new(config).unwrap().run(&mut rng(4), &scan, none).unwrap();
    let s = out.semantic.unwrap();
    assert_eq!(s.iter().filter(|&&l| l == 19).count(), 10, "crosstalk: 1 % of 1000, as ignore");
    assert!(!s.contains(&23));
    let cars = s.iter().filter(|&&l| l == 0).count();
    assert!(cars < 40, "incomplete echo thinned the cars (training id 0): {cars} left");
    assert!(s.iter().filter(|&&l| l == 8).count() >= 590, "roads kept");
}
