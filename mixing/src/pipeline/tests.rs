use std::f64::consts::PI;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::*;
use crate::frustum_mix::FrustumMixPlan;
use crate::global::RotatePlan;
use crate::instance_copy::{InstanceCopyPlan, KITTI_CLASSES, NUSCENES_CLASSES};
use crate::op::GridSpec;

/// `n` points spread over the KITTI FOV (pitch −24°…+2°, all azimuths, 3–40 m) plus a beam
/// at −10° with every other column of the 2048-wide range grid occupied, so that
/// RangeInterpolation has holes to fill. Labels cycle through copied and uncopied classes.
fn scan(seed: u64, n: usize) -> Scan {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut xyzi = Vec::new();
    let mut polar = |yaw: f64, pitch_deg: f64, r: f64, i: f32| {
        let (p, y) = (pitch_deg.to_radians(), yaw);
        xyzi.push([(r * p.cos() * y.cos()) as f32, (r * p.cos() * y.sin()) as f32, (r * p.sin()) as f32, i]);
    };
    for _ in 0..n {
        let (yaw, pitch, r, i) = (
            rng.random_range(-PI..PI),
            rng.random_range(-24.0..2.0),
            rng.random_range(3.0..40.0),
            rng.random(),
        );
        polar(yaw, pitch, r, i);
    }
    for k in 0..60 {
        let col = 600 + 2 * k as usize;
        let yaw = PI * (1.0 - 2.0 * (col as f64 + 0.5) / 2048.0);
        polar(yaw, -10.0, 15.0, 0.5);
    }
    let len = xyzi.len();
    let classes = [9u32, 13, 1, 5, 17, 0, 18];
    let semantic: Vec<u32> = (0..len).map(|k| classes[k % classes.len()]).collect();
    let instance =
        semantic.iter().enumerate().map(|(k, &c)| if c < 9 && c > 0 { 1 + k as u32 % 5 } else { 0 });
    Scan::from_xyzi(xyzi).with_labels(semantic.clone(), Some(instance.collect())).unwrap()
}

fn source() -> Vec<Scan> {
    (0..3).map(|k| scan(100 + k, 200 + 50 * k as usize)).collect()
}

fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

fn kitti() -> Pipeline {
    Pipeline::new(PipelineConfig::authors_train_kitti()).unwrap()
}

fn bytes(scan: &Scan) -> Vec<u8> {
    serde_json::to_vec(scan).unwrap()
}

fn globals() -> PipelineConfig {
    PipelineConfig {
        steps: vec![
            Step::new(Flip { p_x: 0.5, p_y: 0.5 }),
            Step::new(Rotate::default()).with_p(0.7),
            Step::new(Scale::default()),
            Step::new(Translate::default()),
            Step::new(Jitter::default()).with_p(0.5),
        ],
    }
}

/// A source whose every load fails, as a dataset with a missing file would.
struct Broken;
impl ScanSource for Broken {
    fn len(&self) -> usize {
        4
    }
    fn load(&self, index: usize) -> std::result::Result<Scan, String> {
        Err(format!("sequences/00/velodyne/{index:06}.bin: not found"))
    }
}

#[test]
fn authors_train_replays_bit_for_bit_from_json() {
    let pipeline = kitti();
    let (input, src) = (scan(1, 300), source());
    for seed in 0..12 {
        let (plan, out) = pipeline.run(&mut rng(seed), &input, &src).unwrap();
        assert_eq!(plan.steps.len(), 7);
        let json = serde_json::to_string(&plan).unwrap();
        let back: PipelinePlan = serde_json::from_str(&json).unwrap();
        let replayed = back.replay(&input, &src).unwrap();
        assert_eq!(bytes(&replayed), bytes(&out), "seed {seed}: {json}");
        assert_eq!(bytes(&pipeline.apply(&plan, &input, &src).unwrap()), bytes(&out));
        out.validate().unwrap();
    }
}

#[test]
fn authors_train_mixes_and_flags_created_points() {
    let pipeline = kitti();
    let (input, src) = (scan(1, 300), source());
    let (plan, out) = pipeline.run(&mut rng(5), &input, &src).unwrap();
    for (i, step) in plan.steps.iter().enumerate() {
        assert_eq!(step.kind(), pipeline.config().steps[i].op.kind());
        assert!(!step.is_skipped(), "every authors' step has p = 1");
    }
    let (StepPlan::FrustumMix(fm), StepPlan::InstanceCopy(ic)) = (&plan.steps[4], &plan.steps[5]) else {
        panic!("steps 4 and 5 are the mixers: {plan:?}");
    };
    // The other scans went through flip, rotate, scale, translate first.
    for pre in [&fm.pre, &ic.pre] {
        let kinds: Vec<OpKind> = pre.iter().map(StepPlan::kind).collect();
        assert_eq!(kinds, [OpKind::Flip, OpKind::Rotate, OpKind::Scale, OpKind::Translate]);
    }
    assert!(fm.index < 3 && ic.index < 3);
    assert_eq!(ic.mix, InstanceCopyPlan { classes: KITTI_CLASSES.to_vec() });
    // InstanceCopy pastes points of classes 1, 5, 17, 18; RangeInterpolation fills holes.
    assert!(out.created_count() > 0);
    let originals = out.original_indices();
    assert_eq!(originals.len() + out.created_count(), out.len());
}

#[test]
fn same_seed_same_plan_other_seed_other_plan() {
    let pipeline = kitti();
    let (input, src) = (scan(2, 250), source());
    let (a, out_a) = pipeline.run(&mut rng(7), &input, &src).unwrap();
    let (b, out_b) = pipeline.run(&mut rng(7), &input, &src).unwrap();
    assert_eq!(a, b);
    assert_eq!(bytes(&out_a), bytes(&out_b));
    let (c, _) = pipeline.run(&mut rng(8), &input, &src).unwrap();
    assert_ne!(a, c);
}

#[test]
fn p_zero_steps_are_recorded_skipped_and_change_nothing() {
    let mut config = PipelineConfig::authors_train_kitti();
    for step in &mut config.steps {
        step.p = 0.0;
    }
    let pipeline = Pipeline::new(config.clone()).unwrap();
    let (input, src) = (scan(3, 200), source());
    let (plan, out) = pipeline.run(&mut rng(1), &input, &src).unwrap();
    assert_eq!(out, input);
    let kinds: Vec<StepPlan> = config.steps.iter().map(|s| StepPlan::Skipped { of: s.op.kind() }).collect();
    assert_eq!(plan.steps, kinds);
    assert_eq!(plan.replay(&input, &src).unwrap(), input);

    // Only FrustumMix off: its entry says so and the other steps still run.
    config.steps.iter_mut().for_each(|s| s.p = 1.0);
    config.steps[4].p = 0.0;
    let (plan, _) = Pipeline::new(config).unwrap().run(&mut rng(1), &input, &src).unwrap();
    assert_eq!(plan.steps[4], StepPlan::Skipped { of: OpKind::FrustumMix });
    assert!(matches!(plan.steps[5], StepPlan::InstanceCopy(_)));
}

#[test]
fn source_failures_are_errors_not_panics() {
    let pipeline = kitti();
    let input = scan(4, 200);
    let e = pipeline.run(&mut rng(1), &input, &Broken).unwrap_err();
    assert_eq!((e.step, e.op), (4, OpKind::FrustumMix));
    let Error::Source { index, message } = &e.error else { panic!("{e}") };
    assert!(*index < 4 && message.ends_with("not found"), "{e}");
    assert!(e.to_string().starts_with("steps[4] (frustum_mix): scan "), "{e}");

    let empty: &[Scan] = &[];
    let e = pipeline.run(&mut rng(1), &input, empty).unwrap_err();
    assert_eq!(e.step, 4);
    assert!(e.to_string().contains("invalid source = 0 scans"), "{e}");
    // A pipeline without mixers needs no source.
    Pipeline::new(PipelineConfig::authors_test_kitti()).unwrap().run(&mut rng(1), &input, empty).unwrap();

    // Replay: a plan whose index the source lacks.
    let (mut plan, _) = pipeline.run(&mut rng(1), &input, &source()).unwrap();
    let StepPlan::FrustumMix(m) = &mut plan.steps[4] else { panic!("{plan:?}") };
    m.index = 3;
    let e = plan.replay(&input, &source()).unwrap_err();
    assert_eq!(
        e.to_string(),
        "steps[4] (frustum_mix): scan 3 of the mixing source: out of range for a source of 3 scans"
    );
    assert!(matches!(plan.replay(&input, empty).unwrap_err().error, Error::Source { .. }));
}

#[test]
fn mismatched_or_tampered_plans_are_errors() {
    let pipeline = kitti();
    let (input, src) = (scan(5, 200), source());
    let (plan, _) = Pipeline::new(globals()).unwrap().run(&mut rng(1), &input, &src).unwrap();
    let e = pipeline.apply(&plan, &input, &src).unwrap_err();
    assert_eq!(
        e.to_string(),
        "steps[4] (frustum_mix): invalid plan = jitter: the plan was made by a different pipeline"
    );

    // A mixer's pre-transforms are global transforms only.
    let mix = FrustumMixPlan {
        grid: GridSpec::kitti_frustum(),
        direction: Direction::Vertical,
        areas: 3,
        offset: 0,
    };
    let pre = vec![StepPlan::Skipped { of: OpKind::RangeInterp }];
    let bad = PipelinePlan { steps: vec![StepPlan::FrustumMix(MixPlan { index: 0, pre, mix })] };
    let e = bad.replay(&input, &src).unwrap_err();
    assert!(e.to_string().contains("invalid pre = range_interp"), "{e}");
}

#[test]
fn global_pipeline_replays_and_needs_no_source() {
    let pipeline = Pipeline::new(globals()).unwrap();
    let input = scan(6, 300);
    let empty: &[Scan] = &[];
    let mut skipped = 0;
    for seed in 0..20 {
        let (plan, out) = pipeline.run(&mut rng(seed), &input, empty).unwrap();
        let back: PipelinePlan = serde_json::from_str(&serde_json::to_string(&plan).unwrap()).unwrap();
        assert_eq!(bytes(&back.replay(&input, empty).unwrap()), bytes(&out));
        assert_eq!(out.len(), input.len());
        assert_eq!(out.semantic, input.semantic);
        skipped += plan.steps.iter().filter(|s| s.is_skipped()).count();
    }
    assert!(skipped > 0, "rotate (p 0.7) and jitter (p 0.5) are skipped sometimes");
}

#[test]
fn every_gate_takes_one_draw_even_at_p_one() {
    // Known answer for the documented order: gate (one f64), then the transform's draws.
    let input = scan(7, 50);
    let config = PipelineConfig { steps: vec![Step::new(Rotate::default()), Step::new(Rotate::default())] };
    let (plan, _) = Pipeline::new(config).unwrap().run(&mut rng(9), &input, &[][..]).unwrap();
    let mut r = rng(9);
    let mut expect = Vec::new();
    for _ in 0..2 {
        let _gate: f64 = r.random();
        expect.push(StepPlan::Rotate(Rotate::default().sample(&mut r, &input).unwrap()));
    }
    assert_eq!(plan.steps, expect);
    // A skipped step takes its gate draw and nothing else.
    let config = PipelineConfig {
        steps: vec![Step::new(Flip::default()).with_p(0.0), Step::new(Rotate { range: [-1.0, 1.0] })],
    };
    let (plan, _) = Pipeline::new(config).unwrap().run(&mut rng(9), &input, &[][..]).unwrap();
    let mut r = rng(9);
    let _: (f64, f64) = (r.random(), r.random());
    let angle = r.random_range(-1.0..1.0);
    assert_eq!(plan.steps[1], StepPlan::Rotate(RotatePlan { angle }));
}

#[test]
fn test_pipeline_keeps_original_points_first() {
    let input = scan(8, 300);
    let (_, out) = Pipeline::new(PipelineConfig::authors_test_kitti())
        .unwrap()
        .run(&mut rng(1), &input, &[][..])
        .unwrap();
    assert!(out.created_count() > 0, "the −10° beam has one-pixel holes");
    assert_eq!(out.original_indices(), (0..input.len()).collect::<Vec<_>>());
    assert_eq!(out.xyzi[..input.len()], input.xyzi[..]);
}

#[test]
fn nuscenes_presets_run() {
    let input = scan(9, 300);
    let pipeline = Pipeline::new(PipelineConfig::authors_train_nuscenes()).unwrap();
    let (plan, out) = pipeline.run(&mut rng(3), &input, &source()).unwrap();
    assert_eq!(bytes(&plan.replay(&input, &source()).unwrap()), bytes(&out));
    let StepPlan::InstanceCopy(ic) = &plan.steps[5] else { panic!("{plan:?}") };
    assert_eq!(ic.mix.classes, NUSCENES_CLASSES);
    Pipeline::new(PipelineConfig::authors_test_nuscenes()).unwrap();
}

#[test]
fn lasermix_view_rotates_within_45_degrees() {
    let input = scan(4, 50);
    let pipeline = Pipeline::new(PipelineConfig::lasermix_view()).unwrap();
    for seed in 0..50 {
        let (plan, out) = pipeline.run(&mut rng(seed), &input, &source()).unwrap();
        let StepPlan::Rotate(r) = &plan.steps[1] else { panic!("{plan:?}") };
        assert!(r.angle.abs() <= std::f64::consts::FRAC_PI_4, "{}", r.angle);
        assert_eq!((out.len(), &out.semantic), (input.len(), &input.semantic));
    }
}

#[test]
fn new_names_the_bad_step_and_key() {
    let bad = |edit: fn(&mut PipelineConfig)| {
        let mut config = PipelineConfig::authors_train_kitti();
        edit(&mut config);
        Pipeline::new(config).unwrap_err().to_string()
    };
    assert_eq!(bad(|c| c.steps[3].p = 1.5), "steps[3] (translate): invalid p = 1.5: must lie in [0, 1]");
    assert_eq!(bad(|c| c.steps[0].p = f64::NAN), "steps[0] (flip): invalid p = NaN: must lie in [0, 1]");
    assert_eq!(
        bad(|c| c.steps[4].op = FrustumMix { vertical_areas: vec![], ..Default::default() }.into()),
        "steps[4] (frustum_mix): invalid frustum_mix.vertical_areas = []: needs at least one choice"
    );
    assert!(bad(
        |c| c.steps[4].op = FrustumMix { horizontal_areas: vec![2, 1000], ..Default::default() }.into()
    )
    .starts_with("steps[4] (frustum_mix): invalid frustum_mix.areas = 1000"));
    assert!(bad(|c| c.steps[4].op =
        FrustumMix { grid: GridSpec { height: 0, ..GridSpec::kitti_frustum() }, ..Default::default() }
            .into())
    .starts_with("steps[4] (frustum_mix): invalid grid = 0x512"));
    assert!(bad(|c| c.steps[1].op = Rotate { range: [1.0, -1.0] }.into())
        .starts_with("steps[1] (rotate): invalid rotate.range = [1, -1]"));
    assert!(bad(|c| c.steps[3].op = Translate { std: [0.1, -0.1, 0.1] }.into())
        .starts_with("steps[3] (translate): invalid translate.std = -0.1"));
    assert!(bad(|c| c.steps[0].op = Flip { p_x: 2.0, p_y: 0.5 }.into())
        .starts_with("steps[0] (flip): invalid flip.p_x"));
    assert!(bad(|c| c.steps.push(Step::new(LaserMix { fov_up_deg: -25.0, ..Default::default() })))
        .starts_with("steps[7] (laser_mix): invalid laser_mix.fov"));
    assert!(bad(|c| c.steps.push(Step::new(LaserMix { areas: vec![], ..Default::default() })))
        .starts_with("steps[7] (laser_mix): invalid laser_mix.areas = []"));
    assert!(bad(|c| c.steps.push(Step::new(PolarMix { swap_p: -0.1, ..Default::default() })))
        .starts_with("steps[7] (polar_mix): invalid polar_mix.swap_p"));
    assert!(bad(|c| c.steps[6].op = RangeInterp { min_valid: 0, ..Default::default() }.into())
        .starts_with("steps[6] (range_interp): invalid range_interp.min_valid"));
    assert!(bad(|c| c.steps.push(Step::new(Jitter { clip: [0.1, -0.1], ..Default::default() })))
        .starts_with("steps[7] (jitter): invalid jitter.clip"));
}

#[test]
fn step_serde_keeps_p_beside_the_op_keys() {
    let step = Step::new(Flip { p_x: 0.25, p_y: 0.5 }).with_p(0.75);
    let json = serde_json::to_string(&step).unwrap();
    assert_eq!(json, r#"{"op":"flip","p":0.75,"p_x":0.25,"p_y":0.5}"#);
    assert_eq!(serde_json::from_str::<Step>(&json).unwrap(), step);
    // p defaults to 1, op keys to the op's defaults; keys may come in any order.
    let step: Step = serde_json::from_str(r#"{"p_y":0.1,"op":"flip"}"#).unwrap();
    assert_eq!(step, Step::new(Flip { p_x: 0.5, p_y: 0.1 }));
    let err = |s: &str| serde_json::from_str::<Step>(s).unwrap_err().to_string();
    assert!(err(r#"{"op":"flip","p":0.5,"p":0.5}"#).contains("duplicate field `p`"));
    assert!(err(r#"{"op":"flip","px":0.5}"#).contains("unknown field `px`"));
    assert!(err(r#"{"op":"cutmix"}"#).contains("unknown variant `cutmix`"));
    assert!(err(r#"{"p":0.5}"#).contains("missing field `op`"));
    assert!(err(r#"{"op":"flip","p":"high"}"#).contains("invalid type"));
    assert!(err(r#"[1]"#).contains("invalid type"));

    for config in [PipelineConfig::authors_train_kitti(), PipelineConfig::authors_train_nuscenes(), globals()]
    {
        let json = serde_json::to_string(&config).unwrap();
        assert_eq!(serde_json::from_str::<PipelineConfig>(&json).unwrap(), config, "{json}");
    }
}

#[test]
fn names_agree_with_serde() {
    for kind in OpKind::ALL {
        assert_eq!(serde_json::to_string(&kind).unwrap(), format!("\"{}\"", kind.name()));
        assert_eq!(
            serde_json::to_string(&StepPlan::Skipped { of: kind }).unwrap(),
            format!(r#"{{"op":"skipped","of":"{kind}"}}"#)
        );
    }
    for step in PipelineConfig::authors_train_kitti().steps.iter().chain(&globals().steps) {
        let value = serde_json::to_value(step).unwrap();
        assert_eq!(value["op"], step.op.kind().name());
    }
    let e = serde_json::from_str::<StepPlan>(r#"{"op":"skipped","of":"flip","x":true}"#).unwrap_err();
    assert!(e.to_string().contains("unknown field `x`"), "{e}");
}

#[test]
fn samples_have_independent_streams_whatever_the_order() {
    let pipeline = Pipeline::new(PipelineConfig::authors_train_kitti()).unwrap();
    let inputs: Vec<Scan> = (0..4).map(|k| scan(20 + k, 200)).collect();
    let forward: Vec<_> =
        (0..4).map(|i| pipeline.run_sample(7, i as u64, &inputs[i], &source()).unwrap()).collect();
    let backward: Vec<_> =
        (0..4).rev().map(|i| pipeline.run_sample(7, i as u64, &inputs[i], &source()).unwrap()).collect();
    for (i, f) in forward.iter().enumerate() {
        assert_eq!(f, &backward[3 - i], "sample {i}");
    }
    // Streams differ between samples and seeds.
    let (p0, _) = pipeline.run_sample(7, 0, &inputs[0], &source()).unwrap();
    let (p1, _) = pipeline.run_sample(7, 1, &inputs[0], &source()).unwrap();
    let (q0, _) = pipeline.run_sample(8, 0, &inputs[0], &source()).unwrap();
    assert!(p0 != p1 && p0 != q0);
}
