//! Grid tests with a fake executor (no training).

use std::path::Path;

use super::exec::{CellPlan, Executor, Progress};
use super::plan::{resolve, Cell, Plan};
use super::results::{read_jsonl, result_path, CellResult, Metrics, OrderedMap};
use super::runner::{dry_run, report, run_grid, Select};

const BASE: &str = r#"title = "Test grid"
output = "unused"
seeds = [0]

[dataset]
synthetic = "kitti64"
cache = "unused-cache"

[model]
preset = "frnet-cpu"

[loop]
steps = 3

[semi]
threshold = 0.8

[table]
rows = ["semi.mixer"]
cols = ["fraction"]
labels = { none = "Sup.-only", laser_mix = "LaserMix", "0.01" = "1%" }

[grid]
semi.mixer = ["none", "laser_mix"]
semi.fraction = [0.01, 0.1]

[scales.smoke]
loop.steps = 2
dataset.max_points = 2000
"#;

fn plan(src: &str, sets: &[&str]) -> Result<Plan, String> {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    resolve(src, "grid.toml", &sets, None)
}

fn plan_out(src: &str, sets: &[&str], out: &Path) -> Plan {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    resolve(src, "grid.toml", &sets, Some(out)).unwrap()
}

fn names(p: &Plan) -> Vec<&str> {
    p.cells.iter().map(|c| c.name.as_str()).collect()
}

/// Scores from the cell index and seed; records what ran.
#[derive(Default)]
struct Fake {
    ran: Vec<(String, u64)>,
    /// (cell, seed, extra evaluations) scored without training.
    scored: Vec<(String, u64, Vec<String>)>,
}

fn score(index: usize, seed: u64) -> f64 {
    0.1 * index as f64 + 0.02 * seed as f64 + 0.3
}

impl Executor for Fake {
    fn run_cell(&mut self, run: &CellPlan, _: &Progress) -> Result<CellResult, String> {
        self.ran.push((run.cell.name.clone(), run.seed));
        let m = score(run.cell.index, run.seed);
        let metrics =
            Metrics { miou: m, miou_sk_api: m / 2.0, macc: m, oacc: 0.9, miou_2d: None, miou_nearest: None };
        Ok(CellResult {
            metrics: metrics.clone(),
            per_class: OrderedMap(vec![("car".into(), Some(m)), ("road".into(), None)]),
            extra: OrderedMap(run.cell.cfg.extra_eval.keys().map(|k| (k.clone(), metrics.clone())).collect()),
            curve: Default::default(),
            steps: run.cell.cfg.run.train.steps,
        })
    }

    fn evaluate_extra(&mut self, run: &CellPlan, names: &[String]) -> Result<Vec<(String, Metrics)>, String> {
        self.scored.push((run.cell.name.clone(), run.seed, names.to_vec()));
        let m = score(run.cell.index, run.seed) + 0.05;
        let metrics =
            Metrics { miou: m, miou_sk_api: m / 2.0, macc: m, oacc: 0.9, miou_2d: None, miou_nearest: None };
        Ok(names.iter().map(|n| (n.clone(), metrics.clone())).collect())
    }
}

#[test]
fn expands_in_file_order() {
    let p = plan(BASE, &[]).unwrap();
    assert_eq!(
        names(&p),
        [
            "mixer=none,fraction=0.01",
            "mixer=none,fraction=0.1",
            "mixer=laser_mix,fraction=0.01",
            "mixer=laser_mix,fraction=0.1"
        ]
    );
    let c: &Cell = &p.cells[2];
    assert_eq!(c.cfg.semi().mixer, semi::MixerKind::LaserMix);
    assert_eq!(c.cfg.semi().fraction, 0.01);
    assert_eq!(c.cfg.semi().threshold, 0.8);
    assert_eq!(c.cfg.run.train.steps, 3);
    // Axis order follows the file, not the key order.
    let src = BASE.replace(
        "semi.mixer = [\"none\", \"laser_mix\"]\nsemi.fraction = [0.01, 0.1]",
        "semi.fraction = [1.0, 0.5]\nsemi.mixer = [\"none\", \"laser_mix\"]",
    );
    let p = plan(&src, &[]).unwrap();
    assert_eq!(names(&p)[..2], ["fraction=1.0,mixer=none", "fraction=1.0,mixer=laser_mix"]);
    let d = dry_run(&p);
    assert_eq!(d.lines().count(), 5);
    // 4 pending runs of 3 steps (2 supervised, 2 mean-teacher) and their 3-step validations
    // of 40 scans... on frnet-cpu's measured costs, plus the synthetic data (6 × 40 scans).
    let last = d.lines().last().unwrap();
    assert!(
        last.starts_with("expected: about ") && last.ends_with(" for 4 pending runs on a 2-core AMD EPYC"),
        "{last}"
    );
    assert!(d.contains("mixer laser_mix, fraction 1, 3 steps, synthetic kitti64 6x40  [pending]"), "{d}");

    // A supervised grid names its pipeline's mixer and RangeInterpolation window (Fig. 9, Tab. 7).
    let src = BASE
        .replace("[semi]\nthreshold = 0.8\n", "")
        .replace(
            "rows = [\"semi.mixer\"]\ncols = [\"fraction\"]",
            "rows = [\"augment.mixer\"]\ncols = [\"augment.interp_window\"]",
        )
        .replace(
            "semi.mixer = [\"none\", \"laser_mix\"]\nsemi.fraction = [0.01, 0.1]",
            "augment.mixer = [\"polar_mix\"]\naugment.interp_window = [\"3x1\"]",
        );
    let d = dry_run(&plan(&src, &[]).unwrap());
    let want = "preset frnet-cpu, supervised, augment authors-train (mixer polar_mix, RI 3x1), 3 steps";
    assert!(d.contains(want), "{d}");
}

#[test]
fn names_are_stable_and_sanitised() {
    let base = BASE.split("[table]").next().unwrap();
    let p = plan(&format!("{base}[grid]\n"), &[]).unwrap();
    assert_eq!(names(&p), ["base"]);
    let p = plan(&format!("{base}[grid]\neval.seed = [1]\nsemi.split_seed = [2]\nloop.seed2 = []\n"), &[]);
    assert!(p.unwrap_err().contains("non-empty array"));
    let src = format!(
        "{base}[grid]\neval.seed = [1]\nsemi.split_seed = [2, 3]\nsemi.split_dir = [\"a b/c\", \"none\"]\n"
    );
    let p = plan(&src, &["table.rows=[]", "table.cols=[]"]);
    let e = p.unwrap_err();
    assert!(e.contains("in neither"), "{e}");
    let p = plan(&src, &[]).unwrap();
    assert_eq!(names(&p)[0], "seed=1,split_seed=2,split_dir=a_b_c");
    // Two axes sharing a last segment are named by their full path.
    let src = format!("{base}[grid]\neval.seed = [1]\nsemi.split_seed = [2]\ndataset.synth_seed = [4]\nsemi.mixer = [\"none\"]\n");
    let p = plan(&src, &[]).unwrap();
    assert_eq!(names(&p), ["seed=1,split_seed=2,synth_seed=4,mixer=none"]);
    let src =
        format!("{base}[grid]\neval.seed = [1]\nloop.val_every = [0]\n[grid.extra_eval.k]\nseed = [5]\n");
    let p = plan(&src, &[]).unwrap();
    assert_eq!(names(&p), ["eval.seed=1,val_every=0,extra_eval.k.seed=5"]);
    // Values that sanitise alike stay apart.
    let src = format!("{base}[grid]\nsemi.split_dir = [\"a b\", \"a/b\"]\n");
    let p = plan(&src, &[]).unwrap();
    assert_ne!(p.cells[0].name, p.cells[1].name);
    assert!(p.cells[0].name.starts_with("split_dir=a_b+"));
    assert_eq!(plan(&src, &[]).unwrap().cells[0].name, p.cells[0].name);
}

#[test]
fn set_overrides() {
    let p = plan(BASE, &["loop.steps=5", "seeds=[0,1]", "scale=smoke", "title=a b"]).unwrap();
    let c = &p.cells[0].cfg;
    assert_eq!((c.run.train.steps, c.seeds.clone(), c.title.as_str()), (5, vec![0, 1], "a b"));
    assert_eq!(c.run.dataset.max_points, Some(2000), "the smoke scale applied");
    let p = plan(BASE, &["semi.mixer=polar_mix", "table.rows=[]"]).unwrap();
    assert_eq!(names(&p), ["fraction=0.01", "fraction=0.1"]);
    assert!(p.cells.iter().all(|c| c.cfg.semi().mixer == semi::MixerKind::PolarMix));
    let p = plan(BASE, &["grid.semi.mixer=['polar_mix']"]).unwrap();
    assert_eq!(names(&p)[0], "mixer=polar_mix,fraction=0.01");
}

#[test]
fn scales() {
    let p = plan(BASE, &["scale=smoke"]).unwrap();
    assert_eq!(p.cells[0].cfg.run.train.steps, 2);
    let p = plan(&format!("scale = \"smoke\"\n{BASE}"), &[]).unwrap();
    assert_eq!(p.cells[0].cfg.run.dataset.max_points, Some(2000));
    assert_eq!(plan(BASE, &["scale=cpu"]).unwrap().cells[0].cfg.run.train.steps, 3);
    let e = plan(BASE, &["scale=paper"]).unwrap_err();
    assert!(e.contains("unknown scale 'paper'") && e.contains("smoke"), "{e}");
    let e = plan(&BASE.replace("loop.steps = 2", "loop.stepz = 2"), &["scale=smoke"]).unwrap_err();
    assert!(e.contains("[scales.smoke] line 28") && e.contains("stepz"), "{e}");
}

#[test]
fn unknown_keys_name_key_and_line() {
    let e = plan(&format!("titel = \"x\"\n{BASE}"), &[]).unwrap_err();
    assert!(e.starts_with("grid.toml: line 1: unknown field `titel`"), "{e}");
    let e = plan(&BASE.replace("threshold = 0.8", "threshold = 0.8\nfractoin = 0.1"), &[]).unwrap_err();
    assert!(e.starts_with("grid.toml: line 17: unknown field `fractoin`"), "{e}");
    let e = plan(&BASE.replace("semi.fraction = [", "semi.fractoin = ["), &[]).unwrap_err();
    assert!(e.contains("[grid] line 25") && e.contains("fractoin"), "{e}");
    let e = plan(BASE, &["semi.fractoin=0.5"]).unwrap_err();
    assert!(e.contains("--set semi.fractoin=0.5") && e.contains("unknown field `fractoin`"), "{e}");
    let e = plan(BASE, &["loop.steps=many"]).unwrap_err();
    assert!(e.contains("--set loop.steps=many"), "{e}");
    let e = plan("a = [1,\n", &[]).unwrap_err();
    assert!(e.starts_with("grid.toml: line 1, column 8: unclosed array"), "{e}");
}

#[test]
fn loop_seed_is_rejected() {
    let e = plan(&BASE.replace("steps = 3", "steps = 3\nseed = 4"), &[]).unwrap_err();
    assert!(e.contains("line 14: loop.seed: not allowed"), "{e}");
    let e = plan(BASE, &["loop.seed=1"]).unwrap_err();
    assert!(e.contains("--set loop.seed=1"), "{e}");
    let e = plan(BASE, &["grid.loop.seed=[1,2]"]).unwrap_err();
    assert!(e.contains("loop.seed"), "{e}");
}

#[test]
fn resumes_and_rejects_changed_configs() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let p = plan_out(BASE, &["seeds=[0,1]"], &out);
    assert_eq!(p.output(), out.as_path());
    let mut fake = Fake::default();
    let r = run_grid(&p, &mut fake, Select::All, true).unwrap();
    assert!(result_path(&out, "mixer=none,fraction=0.01", 1)
        .ends_with("cells/mixer=none,fraction=0.01/seed-1/result.json"));
    assert_eq!((r.ran, r.skipped, fake.ran.len()), (8, 0, 8));
    assert!(out.join("grid.toml").is_file());
    let lines = read_jsonl(&out.join("results.jsonl")).unwrap();
    assert_eq!(lines.len(), 8);
    assert_eq!((lines[1].cell.as_str(), lines[1].seed), ("mixer=none,fraction=0.01", 1));
    assert_eq!(lines[3].axes.0[1], ("semi.fraction".to_string(), serde_json::json!(0.1)));
    let mut again = Fake::default();
    let r = run_grid(&p, &mut again, Select::All, true).unwrap();
    assert_eq!((r.ran, r.skipped, again.ran.len()), (0, 8, 0));
    std::fs::remove_file(result_path(&out, "mixer=laser_mix,fraction=0.1", 1)).unwrap();
    let mut third = Fake::default();
    run_grid(&p, &mut third, Select::All, true).unwrap();
    assert_eq!(third.ran, [("mixer=laser_mix,fraction=0.1".to_string(), 1)]);
    // One cell by name or index.
    let mut one = Fake::default();
    let p2 = plan_out(BASE, &["seeds=[0,1,2]"], &out);
    run_grid(&p2, &mut one, Select::Cell("1"), true).unwrap();
    assert_eq!(one.ran, [("mixer=none,fraction=0.1".to_string(), 2)]);
    assert!(run_grid(&p2, &mut one, Select::Cell("nope"), true).unwrap_err().contains("no such cell"));
    // A presentation change is fine, a training change is an error naming the cell.
    assert!(run_grid(
        &plan_out(BASE, &["seeds=[0,1]", "title=new"], &out),
        &mut Fake::default(),
        Select::All,
        true
    )
    .is_ok());
    let changed = plan_out(BASE, &["seeds=[0,1]", "loop.steps=9"], &out);
    let e = run_grid(&changed, &mut Fake::default(), Select::All, true).unwrap_err();
    assert!(e.contains("cell mixer=none,fraction=0.01 seed 0") && e.contains("another --out"), "{e}");
    // `--dry-run` says so too, instead of calling those results done.
    let dry = dry_run(&changed);
    assert!(dry.contains("[pending, 2 made with another configuration"), "{dry}");
    assert!(!dry.contains("[done"), "{dry}");
}

#[test]
fn summary_table_csv_and_report() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let p = plan_out(BASE, &["seeds=[0,1]", "table.per_class=true", "extra_eval.knn.tta=true"], &out);
    let mut fake = Fake::default();
    // Run three of the four cells.
    for i in ["0", "1", "2"] {
        run_grid(&p, &mut fake, Select::Cell(i), true).unwrap();
    }
    let r = run_grid(&p, &mut Fake::default(), Select::Cell("0"), true).unwrap();
    // Cell 0: 30 % and 32 %: mean 31.0, sample std sqrt(2)·1 ≈ 1.4.
    let expected = "| mixer \\ fraction | 1% | 0.1 |\n|---|---|---|\n\
                    | Sup.-only | 31.0 ± 1.4 | 41.0 ± 1.4 |\n| LaserMix | 51.0 ± 1.4 | — |\n";
    assert_eq!(r.table, expected);
    let md = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(md.starts_with("# Test grid\n\n| mixer"), "{md}");
    assert!(md.contains("Scale `cpu`, 3 steps, seeds 0, 1") && md.contains("## Per-class IoU"), "{md}");
    assert!(md.contains("| mixer=none,fraction=0.01 | 31.0 ± 1.4 | — |"), "{md}");
    let csv = std::fs::read_to_string(out.join("summary.csv")).unwrap();
    let rows: Vec<&str> = csv.lines().collect();
    assert_eq!(rows.len(), 5);
    assert!(rows[0].starts_with("cell,mixer,fraction,n_seeds,miou_mean_pct,miou_std_pct,"), "{}", rows[0]);
    assert!(rows[1].starts_with("\"mixer=none,fraction=0.01\",none,0.01,2,31.0000,1.4142,"), "{}", rows[1]);
    assert!(rows[4].starts_with("\"mixer=laser_mix,fraction=0.1\",laser_mix,0.1,0,,,"), "{}", rows[4]);
    // The report rebuilds the same table from results.jsonl alone.
    std::fs::remove_file(out.join("summary.md")).unwrap();
    let (table, files) = report(&out).unwrap();
    assert!(table.starts_with("| mixer \\ fraction | 1% | 0.1 |\n"), "{table}");
    assert!(table.contains("| LaserMix | 51.0 ± 1.4 | — |"), "{table}");
    assert!(files.iter().any(|f| f.ends_with("summary.md")) && out.join("summary.md").is_file());
    // A folder holding nothing but results.jsonl.
    let alone = dir.path().join("alone");
    std::fs::create_dir(&alone).unwrap();
    std::fs::copy(out.join("results.jsonl"), alone.join("results.jsonl")).unwrap();
    let (again, _) = report(&alone).unwrap();
    assert_eq!(again, table);
    assert!(std::fs::read_to_string(alone.join("summary.md")).unwrap().contains("## Per-class IoU"));
    let csv = std::fs::read_to_string(alone.join("summary.csv")).unwrap();
    assert!(csv.lines().next().unwrap().contains(",knn.miou_mean_pct,"), "{csv}");
    assert_eq!(csv.lines().count(), 4, "report knows the cells with results only");
    // Pseudo-axes: metrics in the columns, one row per mixer and fraction.
    let p = plan_out(
        BASE,
        &[
            "seeds=[0,1]",
            "table.rows=['mixer','fraction']",
            "table.cols=['metric']",
            "table.metrics=['miou','miou_sk_api']",
        ],
        &out,
    );
    let r = run_grid(&p, &mut Fake::default(), Select::Cell("0"), true).unwrap();
    assert!(r.table.starts_with("| mixer / fraction \\ metric | mIoU | mIoU (SK-API) |"), "{}", r.table);
    assert!(r.table.contains("| Sup.-only, 1% | 31.0 ± 1.4 | 15.5 ± 0.7 |"), "{}", r.table);
    let out2 = dir.path().join("out2");
    let p = plan_out(BASE, &["extra_eval.knn.tta=true", "table.cols=['fraction','eval']"], &out2);
    assert!(p.cells[0].cfg.extra_eval["knn"].tta);
    // An extra evaluation is the main `[eval]` with its own keys over it.
    let q = plan(BASE, &["eval.max_points=500", "eval.seed=4", "extra_eval.knn.seed=7"]).unwrap();
    let knn = q.cells[0].cfg.extra_eval["knn"];
    assert_eq!((knn.max_points, knn.seed), (Some(500), 7));
    let r = run_grid(&p, &mut Fake::default(), Select::Cell("0"), true).unwrap();
    assert!(
        r.table.starts_with("| mixer \\ fraction / eval | 1%, main | 1%, knn | 0.1, main |"),
        "{}",
        r.table
    );
    assert!(r.table.contains("| Sup.-only | 30.0 | 30.0 | — | — |"), "{}", r.table);
}

#[test]
fn semi_run_config_of_a_cell() {
    let p = plan(BASE, &["dataset.synthetic=nuscenes32", "dataset.scribble=true", "seeds=[3]"]).unwrap();
    let dir = std::path::PathBuf::from("x/cells/a/seed-3");
    let cfg = super::exec::semi_run_config(&p.cells[0].cfg, 3, dir.clone()).resolved().unwrap();
    assert_eq!(cfg.train.seed, 3);
    assert_eq!(cfg.output, dir);
    let data = cfg.dataset.data_config().unwrap();
    assert_eq!(data.dataset, frnet::data::DatasetKind::ScribbleKitti);
    assert_eq!(data.root, Path::new("unused-cache/nuscenes32-6x40-s0-scribble"));
    assert_eq!(data.train_sequences.as_deref().unwrap().len(), 5);
    assert_eq!(data.val_sequences, Some(vec!["05".to_string()]));
    let grid = cfg.model.overrides["grid"].as_table().unwrap();
    assert_eq!(grid["fov_up_deg"].as_float(), Some(10.0));
    assert!(cfg.validate().is_ok());
    let e = plan(BASE, &["dataset.root=/data", "dataset.format=semantickitti"]).unwrap_err();
    assert!(e.contains("dataset.root: not allowed with dataset.synthetic"), "{e}");
}

const VARIANTS: &str = r#"output = "unused"

[dataset]
synthetic = "kitti64"

[model]
preset = "frnet-cpu"

[table]
rows = ["row"]
cols = ["mixer"]

[variants.row.plain]
model.overrides.fusion_head = false
model.overrides.frustum_supervision = false

[variants.row.full]

[variants.row.tta]
eval.tta = true
augment.range_interp = false

[grid]
augment.mixer = ["frustum_mix", "laser_mix"]
"#;

#[test]
fn variants_are_an_axis_in_file_order_applying_their_keys_together() {
    let p = plan(VARIANTS, &[]).unwrap();
    assert_eq!(
        names(&p),
        [
            "row=plain,mixer=frustum_mix",
            "row=plain,mixer=laser_mix",
            "row=full,mixer=frustum_mix",
            "row=full,mixer=laser_mix",
            "row=tta,mixer=frustum_mix",
            "row=tta,mixer=laser_mix"
        ]
    );
    let model = |c: &Cell| c.cfg.run.model.build(frnet::data::DatasetKind::SemanticKitti).unwrap();
    let (plain, full, tta) = (&p.cells[0], &p.cells[2], &p.cells[5]);
    assert!(!model(plain).fusion_head && !model(plain).frustum_supervision);
    assert!(model(full).fusion_head && model(full).frustum_supervision && !full.cfg.run.eval.tta);
    assert!(
        tta.cfg.run.eval.tta && !tta.cfg.run.augment.range_interp && tta.cfg.run.augment.mixer == "laser_mix"
    );
    assert_eq!(plain.axes[0], ("variants.row".to_string(), toml::Value::String("plain".into())));

    // A bad key inside a variant names the variant and its line.
    let bad = VARIANTS.replace("eval.tta = true", "eval.ttaa = true");
    let e = plan(&bad, &[]).unwrap_err();
    assert!(e.contains("[variants.row.tta] line 20") && e.contains("ttaa"), "{e}");
    // A variant must be a table.
    let e = plan(&VARIANTS.replace("[variants.row.full]\n", "[variants.row]\nfull = 3\n"), &[]).unwrap_err();
    assert!(e.contains("variants.row: expected tables"), "{e}");
}

/// A grid file is a run file plus the grid's own keys: every key of `experiments train`'s file
/// is accepted in a grid, each grid key is refused in a run file, and a grid without axes has
/// one cell whose run is exactly the run file's.
#[test]
fn a_grid_accepts_the_run_file_keys_plus_its_own() {
    let run = r#"output = "out"
[dataset]
synthetic = "kitti64"
cache = "c"
[model]
preset = "frnet-tiny"
[loss]
lovasz = 1.0
[optimizer]
lr = 0.002
[schedule]
max_lr = 0.02
[augment]
mixer = "laser_mix"
[loop]
steps = 3
[eval]
tta = true
[semi]
mixer = "laser_mix"
fraction = 0.5
"#;
    let as_run = semi::SemiRunConfig::from_toml(run, "run.toml").unwrap();
    let p = plan(run, &[]).unwrap();
    assert_eq!(p.cells.len(), 1);
    assert_eq!(p.cells[0].cfg.run, as_run, "the cell's run is the run file");
    let sections: Vec<String> = run.parse::<toml::Table>().unwrap().keys().cloned().collect();
    assert_eq!(sections.len(), 10, "every section of a run file is in the test: {sections:?}");
    for (key, text) in [
        ("title", "title = \"t\"\n"),
        ("scale", "scale = \"cpu\"\n"),
        ("seeds", "seeds = [0, 1]\n"),
        ("extra_eval", "[extra_eval.knn]\ntta = true\n"),
        ("table", "[table]\nmetric = \"miou\"\n"),
        ("grid", "[grid]\nloop.steps = [1, 2]\n"),
        ("scales", "[scales.smoke]\nloop.steps = 1\n"),
        ("variants", "[variants.row.a]\nloop.steps = 1\n"),
    ] {
        assert!(super::config::GRID_KEYS.contains(&key));
        // Top-level keys before the first table, tables after the run file's.
        let doc = if text.starts_with('[') { format!("{run}{text}") } else { format!("{text}{run}") };
        plan(&doc, &[]).unwrap_or_else(|e| panic!("{key}: a grid key refused by the grid: {e}"));
        let e = semi::SemiRunConfig::from_toml(&doc, "run.toml").unwrap_err().to_string();
        assert!(e.contains(key) && e.contains("unknown field"), "{key}: {e}");
    }
}

/// An executor that fails on one cell.
struct FailsOn(usize, Fake);

impl Executor for FailsOn {
    fn run_cell(&mut self, run: &CellPlan, p: &Progress) -> Result<CellResult, String> {
        if run.cell.index == self.0 {
            return Err("out of memory (test)".into());
        }
        self.1.run_cell(run, p)
    }

    fn evaluate_extra(&mut self, run: &CellPlan, names: &[String]) -> Result<Vec<(String, Metrics)>, String> {
        if run.cell.index == self.0 {
            return Err("no checkpoint (test)".into());
        }
        self.1.evaluate_extra(run, names)
    }
}

#[test]
fn a_failed_cell_is_recorded_and_the_others_run() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let p = plan_out(BASE, &[], &out);
    let mut exec = FailsOn(1, Fake::default());
    let r = run_grid(&p, &mut exec, Select::All, true).unwrap();
    assert_eq!(exec.1.ran.len(), 3, "the cells after the failure still ran");
    assert_eq!(r.failed.len(), 1);
    assert_eq!((r.failed[0].cell.as_str(), r.failed[0].seed), ("mixer=none,fraction=0.1", 0));
    assert_eq!(r.ran, 3);
    let err = out.join("cells/mixer=none,fraction=0.1/seed-0/error.txt");
    assert_eq!(std::fs::read_to_string(&err).unwrap(), "out of memory (test)\n");
    assert_eq!(read_jsonl(&out.join("results.jsonl")).unwrap().len(), 3);
    // A rerun retries only the failed cell, and its error file goes once it succeeds.
    let mut fake = Fake::default();
    let again = run_grid(&p, &mut fake, Select::All, true).unwrap();
    assert_eq!((fake.ran.len(), again.failed.len()), (1, 0));
    assert!(!err.exists());
}

/// Scores that vary by seed, so paired differences have a spread; an extra evaluation scores
/// seed `s` as the main one scores seed `2 − s`.
#[derive(Default)]
struct Noisy {
    ran: usize,
    scored: usize,
}

const NOISY: [[f64; 3]; 4] = [[0.30, 0.32, 0.31], [0.40, 0.41, 0.42], [0.33, 0.36, 0.32], [0.41, 0.40, 0.44]];

impl Executor for Noisy {
    fn run_cell(&mut self, run: &CellPlan, p: &Progress) -> Result<CellResult, String> {
        self.ran += 1;
        let mut r = Fake::default().run_cell(run, p)?;
        r.metrics.miou = NOISY[run.cell.index][run.seed as usize];
        Ok(r)
    }

    fn evaluate_extra(&mut self, run: &CellPlan, names: &[String]) -> Result<Vec<(String, Metrics)>, String> {
        self.scored += 1;
        let mut m = Fake::default().evaluate_extra(run, names)?;
        for (_, x) in &mut m {
            x.miou = NOISY[run.cell.index][2 - run.seed as usize];
        }
        Ok(m)
    }
}

#[test]
fn paired_differences_against_the_first_row() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let p = plan_out(BASE, &["seeds=[0,1,2]", "table.compare='first'"], &out);
    let r = run_grid(&p, &mut Noisy::default(), Select::All, true).unwrap();
    // LaserMix 1 %: +3, +4, +1 over Sup.-only (mean 2.7, std 1.5: beyond its spread, 3/3 agree);
    // LaserMix 10 %: +1, −1, +2 (mean 0.7 within its std 1.5, 2/3 agree).
    let expected = "| mixer \\ fraction | 1% | 0.1 |\n|---|---|---|\n\
                    | Sup.-only | 31.0 ± 1.0 | 41.0 ± 1.0 |\n| LaserMix | 33.7 ± 2.1 * | 41.7 ± 2.1 |\n";
    assert_eq!(r.table, expected);
    let md = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(md.contains("## Paired differences against the first row (miou, percentage points)"), "{md}");
    assert!(
        md.contains("| LaserMix, 1% | Sup.-only, 1% | +2.7 ± 1.5 * | 3/3 | 0: +3.0, 1: +4.0, 2: +1.0 |"),
        "{md}"
    );
    assert!(
        md.contains("| LaserMix, 0.1 | Sup.-only, 0.1 | +0.7 ± 1.5 | 2/3 | 0: +1.0, 1: -1.0, 2: +2.0 |"),
        "{md}"
    );
    assert!(!md.contains("| Sup.-only, 1% | Sup.-only"), "a reference row is not compared with itself");
    let csv = std::fs::read_to_string(out.join("summary.csv")).unwrap();
    let rows: Vec<&str> = csv.lines().collect();
    assert!(
        rows[0].starts_with("cell,mixer,fraction,n_seeds,paired_reference,paired_delta_mean_pp,"),
        "{}",
        rows[0]
    );
    assert!(rows[3].contains(",3,\"mixer=none,fraction=0.01\",2.6667,1.5275,3,3,"), "{}", rows[3]);
    // Every seed's value, one row per (cell, seed).
    let seeds = std::fs::read_to_string(out.join("seeds.csv")).unwrap();
    assert_eq!(seeds.lines().count(), 1 + 4 * 3);
    assert!(seeds.contains("\"mixer=laser_mix,fraction=0.01\",laser_mix,0.01,1,36.0000,"), "{seeds}");
    // Against the previous row: with two rows it is the same comparison.
    let p = plan_out(BASE, &["seeds=[0,1,2]", "table.compare='previous'"], &dir.path().join("prev"));
    let r = run_grid(&p, &mut Noisy::default(), Select::All, true).unwrap();
    assert_eq!(r.table, expected);
    // Comparing needs an axis to compare along.
    let e =
        plan(BASE, &["table.rows=['metric']", "table.cols=['mixer','fraction']", "table.compare='first'"]);
    assert!(e.unwrap_err().contains("table.compare"), "compare along a pseudo-axis");
}

#[test]
fn an_extra_eval_added_to_a_finished_grid_scores_it_without_training() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let sets = ["seeds=[0,1,2]", "table.compare='first'"];
    let mut exec = Noisy::default();
    run_grid(&plan_out(BASE, &sets, &out), &mut exec, Select::All, true).unwrap();
    assert_eq!((exec.ran, exec.scored), (12, 0));
    let dense = [&sets[..], &["extra_eval.dense.max_points=100", "table.cols=['fraction','eval']"]].concat();
    let p = plan_out(BASE, &dense, &out);
    assert!(dry_run(&p).contains("[done, 3 to score with a new or changed extra_eval]"), "{}", dry_run(&p));
    // `--cell` scores that cell's seeds only.
    let mut exec = Noisy::default();
    let r = run_grid(&p, &mut exec, Select::Cell("1"), true).unwrap();
    assert_eq!((exec.ran, exec.scored, r.rescored), (0, 3, 3));
    let mut exec = Noisy::default();
    let r = run_grid(&p, &mut exec, Select::All, true).unwrap();
    assert_eq!((exec.ran, exec.scored, r.ran, r.rescored, r.skipped), (0, 9, 0, 9, 12));
    let (reported, _) = report(&out).unwrap();
    assert_eq!(reported, r.table, "report shows the run's table");
    assert!(r.table.starts_with("| mixer \\ fraction / eval | 1%, main | 1%, dense |"), "{}", r.table);
    // Sup.-only 1 % scored 31, 32, 30 (seeds reversed): the same mean; LaserMix 1 % now +1, +4, +3.
    assert!(r.table.contains("| Sup.-only | 31.0 ± 1.0 | 31.0 ± 1.0 |"), "{}", r.table);
    let rec = super::results::read_result(&result_path(&out, "mixer=none,fraction=0.01", 0)).unwrap();
    assert_eq!(rec.extra.get("dense").map(|m| m.miou), Some(0.31));
    assert_eq!(rec.config["extra_eval"]["dense"]["max_points"], 100);
    let md = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(md.contains("(miou, evaluation dense, percentage points)"), "{md}");
    assert!(
        md.contains("| LaserMix, 1% | Sup.-only, 1% | +2.7 ± 1.5 * | 3/3 | 0: +1.0, 1: +4.0, 2: +3.0 |"),
        "{md}"
    );
    let csv = std::fs::read_to_string(out.join("summary.csv")).unwrap();
    assert!(csv.lines().next().unwrap().contains(",paired_n,dense.paired_reference,"), "{csv}");
    // Scored once: a rerun has nothing to do; a changed setting scores again.
    let mut exec = Noisy::default();
    run_grid(&p, &mut exec, Select::All, true).unwrap();
    assert_eq!((exec.ran, exec.scored), (0, 0));
    let changed = [&sets[..], &["extra_eval.dense.max_points=200"]].concat();
    let mut exec = Noisy::default();
    run_grid(&plan_out(BASE, &changed, &out), &mut exec, Select::All, true).unwrap();
    assert_eq!((exec.ran, exec.scored), (0, 12));
    let rec = super::results::read_result(&result_path(&out, "mixer=none,fraction=0.01", 0)).unwrap();
    assert_eq!(rec.config["extra_eval"]["dense"]["max_points"], 200);
    // A failure to score is reported beside the run and leaves the result as it was; the
    // table and results.jsonl show only the evaluations the file names, as scored for it.
    let third = [&sets[..], &["extra_eval.third.tta=true", "table.cols=['fraction','eval']"]].concat();
    let p = plan_out(BASE, &third, &out);
    let r = run_grid(&p, &mut FailsOn(0, Fake::default()), Select::All, true).unwrap();
    assert_eq!((r.rescored, r.failed.len(), r.ran), (9, 3, 0));
    assert!(r.failed[0].error.contains("scoring extra_eval third: no checkpoint (test)"), "{:?}", r.failed);
    let err = out.join("cells/mixer=none,fraction=0.01/seed-0/error.txt");
    assert!(std::fs::read_to_string(&err).unwrap().contains("the result is kept"));
    let rec = super::results::read_result(&result_path(&out, "mixer=none,fraction=0.01", 0)).unwrap();
    assert!(rec.extra.get("third").is_none() && rec.extra.get("dense").is_some());
    assert!(!r.table.contains("dense"), "a dropped evaluation leaves the table: {}", r.table);
    let lines = read_jsonl(&out.join("results.jsonl")).unwrap();
    assert!(lines.iter().all(|l| l.extra.get("dense").is_none()));
    assert_eq!(lines.iter().filter(|l| l.extra.get("third").is_some()).count(), 9);
    assert_eq!(report(&out).unwrap().0, r.table);
    // Scored on the rerun, its error file gone.
    let r = run_grid(&p, &mut Fake::default(), Select::All, true).unwrap();
    assert_eq!((r.rescored, r.failed.len()), (3, 0));
    assert!(!err.exists());
}

#[test]
fn a_run_moved_with_its_folder_is_the_same_run() {
    use super::exec::same_run;
    let a =
        "output = \"runs/a/cells/x/seed-0\"\n[loop]\nsteps = 3\n[semi]\nburn_in_cache = \"runs/a/burn_in\"\n";
    let moved = "output = \"/elsewhere/cells/x/seed-0\"\n[loop]\nsteps = 3\n[semi]\nburn_in_cache = \"/elsewhere/burn_in\"\n";
    assert!(same_run(a, a) && same_run(a, moved));
    assert!(!same_run(a, &moved.replace("steps = 3", "steps = 4")), "a training key differs");
    assert!(!same_run(a, ""), "an empty or unreadable config.toml is another run");
    let limited = moved.replace("steps = 3", "steps = 3\nmemory_limit_gib = 20.0\nmemory_check = false");
    assert!(same_run(a, &limited), "the memory check is the machine's setting, not the run's");
}

#[test]
fn the_time_estimate_counts_one_final_validation_and_every_extra_evaluation() {
    use super::estimate::expected_seconds;
    // One run of the first cell (semi.mixer = none: supervised steps).
    let sets = ["loop.steps=100", "loop.batch_size=1", "dataset.max_val_scans=4"];
    let p = plan(BASE, &[&sets[..], &["loop.val_every=0"]].concat()).unwrap();
    fn runs(p: &Plan) -> Vec<CellPlan<'_>> {
        p.cells.iter().take(1).map(|cell| CellPlan { cell, seed: 0, dir: Path::new("unused") }).collect()
    }
    // frnet-cpu: 0.6 s a supervised step, 0.5 s a validation scan; no data to write.
    let once = expected_seconds(&runs(&p), false).unwrap();
    assert!((once - (100.0 * 0.6 + 4.0 * 0.5)).abs() < 1e-9, "{once}");
    let every = plan(BASE, &[&sets[..], &["loop.val_every=25"]].concat()).unwrap();
    let four = expected_seconds(&runs(&every), false).unwrap();
    assert!((four - (60.0 + 4.0 * 4.0 * 0.5)).abs() < 1e-9, "{four}");
    let extra =
        plan(BASE, &[&sets[..], &["loop.val_every=0", "extra_eval.dense.max_points=100"]].concat()).unwrap();
    let two = expected_seconds(&runs(&extra), false).unwrap();
    assert!((two - (60.0 + 2.0 * 4.0 * 0.5)).abs() < 1e-9, "{two}");
}
