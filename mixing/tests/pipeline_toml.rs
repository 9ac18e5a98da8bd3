//! Pipeline configs and plans as TOML: the authors' pipeline written out by hand parses to the
//! preset, and every kind of mistake is an error that names the culprit.

use mixing::{Jitter, Pipeline, PipelineConfig, PipelinePlan, Scan, Step};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// `PipelineConfig::authors_train_kitti()`, every value spelled out.
const AUTHORS_TRAIN_KITTI: &str = r#"
[[steps]]
op = "flip"
p = 1.0
p_x = 0.5
p_y = 0.5

[[steps]]
op = "rotate"
range = [-3.141592653589793, 3.141592653589793]

[[steps]]
op = "scale"
p = 1
range = [0.95, 1.05]

[[steps]]
op = "translate"
std = [0.1, 0.1, 0.1]

[[steps]]
op = "frustum_mix"
p = 1.0
vertical_p = 0.5
vertical_areas = [3, 4, 5, 6]
horizontal_areas = [2]
grid = { height = 64, width = 512, fov_up_deg = 3.0, fov_down_deg = -25.0 }

[[steps]]
op = "instance_copy"
classes = [1, 2, 3, 4, 5, 6, 7, 11, 15, 17, 18]

[[steps]]
op = "range_interp"
window = "1x3"
min_valid = 2
threshold = 0.6
ignore_label = 19
wrap_columns = false

[steps.grid]
height = 64
width = 2048
fov_up_deg = 3.0
fov_down_deg = -25.0
"#;

fn parse(text: &str) -> Result<PipelineConfig, String> {
    toml::from_str(text).map_err(|e| e.to_string())
}

/// The error of a config that parses but does not validate.
fn invalid(text: &str) -> String {
    Pipeline::new(parse(text).unwrap()).unwrap_err().to_string()
}

#[test]
fn full_config_equals_the_preset() {
    assert_eq!(parse(AUTHORS_TRAIN_KITTI).unwrap(), PipelineConfig::authors_train_kitti());
    Pipeline::new(parse(AUTHORS_TRAIN_KITTI).unwrap()).unwrap();
}

#[test]
fn omitted_keys_take_defaults() {
    let short = parse(
        r#"
        [[steps]]
        op = "flip"
        [[steps]]
        op = "rotate"
        [[steps]]
        op = "scale"
        [[steps]]
        op = "translate"
        [[steps]]
        op = "frustum_mix"
        [[steps]]
        op = "instance_copy"
        [[steps]]
        op = "range_interp"
        "#,
    )
    .unwrap();
    assert_eq!(short, PipelineConfig::authors_train_kitti());
}

#[test]
fn presets_round_trip_through_toml() {
    for config in [
        PipelineConfig::authors_train_kitti(),
        PipelineConfig::authors_train_nuscenes(),
        PipelineConfig::authors_test_kitti(),
        PipelineConfig::authors_test_nuscenes(),
        PipelineConfig::lasermix_view(),
    ] {
        let text = toml::to_string(&config).unwrap();
        assert_eq!(parse(&text).unwrap(), config, "{text}");
    }
}

#[test]
fn unknown_key_is_named() {
    let text = AUTHORS_TRAIN_KITTI.replace("vertical_p = 0.5", "vertical_p = 0.5\nareaz = 3");
    let e = parse(&text).unwrap_err();
    assert!(e.contains("unknown field `areaz`"), "{e}");
    let e = parse("steps = []\nseed = 3").unwrap_err();
    assert!(e.contains("unknown field `seed`"), "{e}");
    let e = parse(&AUTHORS_TRAIN_KITTI.replace("p = 1.0\np_x", "p = 1.0\np = 0.5\np_x")).unwrap_err();
    assert!(e.contains("duplicate"), "{e}");
}

#[test]
fn unknown_op_is_named() {
    let e = parse(&AUTHORS_TRAIN_KITTI.replace(r#"op = "scale""#, r#"op = "cutmix""#)).unwrap_err();
    assert!(e.contains("unknown variant `cutmix`"), "{e}");
    let e = parse("[[steps]]\np = 0.5").unwrap_err();
    assert!(e.contains("missing field `op`"), "{e}");
}

#[test]
fn bad_window_is_named() {
    let e = parse(&AUTHORS_TRAIN_KITTI.replace(r#"window = "1x3""#, r#"window = "2x2""#)).unwrap_err();
    assert!(e.contains("window = 2x2: expected one of 1x3"), "{e}");
}

#[test]
fn bad_probability_names_step_and_key() {
    let e = invalid(&AUTHORS_TRAIN_KITTI.replace("p = 1\n", "p = 1.5\n"));
    assert_eq!(e, "steps[2] (scale): invalid p = 1.5: must lie in [0, 1]");
    let e = invalid(&AUTHORS_TRAIN_KITTI.replace("p_x = 0.5", "p_x = -0.5"));
    assert_eq!(e, "steps[0] (flip): invalid flip.p_x = -0.5: must lie in [0, 1]");
}

#[test]
fn empty_choice_list_names_step_and_key() {
    let e = invalid(&AUTHORS_TRAIN_KITTI.replace("vertical_areas = [3, 4, 5, 6]", "vertical_areas = []"));
    assert_eq!(
        e,
        "steps[4] (frustum_mix): invalid frustum_mix.vertical_areas = []: needs at least one choice"
    );
}

#[test]
fn bad_grid_names_step() {
    let e = invalid(&AUTHORS_TRAIN_KITTI.replace("width = 2048", "width = 0"));
    assert!(e.starts_with("steps[6] (range_interp): invalid grid = 64x0"), "{e}");
}

/// A plan logged as TOML replays to the same output (TOML floats round-trip exactly).
#[test]
fn plans_round_trip_through_toml() {
    let scan = |k: usize| {
        let xyzi = (0..300)
            .map(|i| {
                let (yaw, pitch) = (i as f32 * 2.399 + k as f32, -0.4 + 0.45 * (i as f32 * 0.618).fract());
                let r = 5.0 + (i % 30) as f32;
                [r * pitch.cos() * yaw.cos(), r * pitch.cos() * yaw.sin(), r * pitch.sin(), 0.5]
            })
            .collect();
        let semantic = (0..300).map(|i| [9, 1, 13, 17][i % 4]).collect();
        Scan::from_xyzi(xyzi).with_labels(semantic, Some(vec![0; 300])).unwrap()
    };
    let (input, source) = (scan(0), vec![scan(1), scan(2), scan(3)]);
    // With jitter before the mixers: its u64 seeds, in the main scan's steps and the others'.
    let mut config = PipelineConfig::authors_train_kitti();
    config.steps.insert(4, Step::new(Jitter::default()));
    let pipeline = Pipeline::new(config).unwrap();
    for seed in 0..8 {
        let (plan, out) = pipeline.run(&mut ChaCha8Rng::seed_from_u64(seed), &input, &source).unwrap();
        let text = toml::to_string(&plan).unwrap();
        let back: PipelinePlan = toml::from_str(&text).unwrap();
        assert_eq!(back, plan, "{text}");
        assert_eq!(back.replay(&input, &source).unwrap(), out);
    }
}
