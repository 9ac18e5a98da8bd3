//! `[robustness]` in a grid, with a fake executor: the expansion into corrupted extra
//! evaluations, the errors naming key and value, and the summary's robustness tables.

use super::exec::{CellPlan, Executor, Progress};
use super::plan::resolve;
use super::results::{CellResult, Metrics, OrderedMap};
use super::runner::{report, run_grid, Select};

const GRID: &str = r#"title = "Robustness test"
output = "unused"
seeds = [0, 1]

[dataset]
synthetic = "kitti64"
cache = "unused-cache"

[model]
preset = "frnet-tiny"

[loop]
steps = 3

[eval]
max_points = 500

[robustness]

[table]
rows = ["train_aug"]
compare = "first"

[variants.train_aug.clean]
augment.corrupt = []

[variants.train_aug.fog]
augment.corrupt = { corruption = "fog", level = "moderate", p = 0.5 }
"#;

fn plan(sets: &[&str]) -> Result<super::plan::Plan, String> {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    resolve(GRID, "robustness.toml", &sets, None)
}

const TWO: [&str; 2] = ["robustness.corruptions=['crosstalk', 'fog']", "robustness.levels=['heavy']"];

#[test]
fn robustness_expands_into_one_corrupted_evaluation_per_corruption_and_level() {
    let p = plan(&[]).unwrap();
    for cell in &p.cells {
        let evals = &cell.cfg.extra_eval;
        assert_eq!(evals.len(), 3 * 8, "{:?}", evals.keys());
        let fog = evals["fog/heavy"];
        let c = fog.corrupt.unwrap();
        assert_eq!((c.corruption.name(), c.level.name(), c.seed, c.dataset), ("fog", "heavy", 1205, None));
        assert_eq!(fog.max_points, Some(500), "the clean evaluation's keys: [eval]'s");
    }
    // The fog variant trains with fog; both are scored under it.
    let fog_cell = p.cells.iter().find(|c| c.name == "train_aug=fog").unwrap();
    assert_eq!(fog_cell.cfg.run.augment.corrupt.len(), 1);
    // Two corruptions × one level, in Robo3D's order; their names address them with --set.
    let mut sets = TWO.to_vec();
    sets.push("extra_eval.fog/heavy.tta=true");
    let p = plan(&sets).unwrap();
    let names: Vec<&String> = p.cells[0].cfg.extra_eval.keys().collect();
    assert_eq!(names, ["crosstalk/heavy", "fog/heavy"]);
    assert!(p.cells[0].cfg.extra_eval["fog/heavy"].tta && !p.cells[0].cfg.extra_eval["crosstalk/heavy"].tta);
    // Based on another clean evaluation: its keys and the RR reference.
    let p =
        plan(&[TWO[0], "robustness.eval='dense'", "extra_eval.dense.max_points=100", "robustness.seed=7"])
            .unwrap();
    let e = p.cells[0].cfg.extra_eval["crosstalk/light"];
    assert_eq!((e.max_points, e.corrupt.unwrap().seed), (Some(100), 7));
    assert_eq!(p.cells[0].cfg.extra_eval.len(), 1 + 2 * 3);
}

#[test]
fn bad_robustness_and_corrupt_values_are_one_line_naming_key_and_value() {
    let err = |sets: &[&str]| {
        let e = plan(sets).unwrap_err();
        assert!(!e.contains('\n'), "one line: {e}");
        e
    };
    let e = err(&["robustness.corruptions=['fog', 'fgo']"]);
    assert!(e.contains("robustness.corruptions: invalid corruption = fgo: expected fog"), "{e}");
    let e = err(&["robustness.levels='extreme'"]);
    assert!(e.contains("robustness.levels: invalid level = extreme"), "{e}");
    assert!(err(&["robustness.levels=[]"]).contains("robustness.levels: name at least one"));
    let e = err(&["robustness.eval='dense'"]);
    assert!(e.contains("robustness.eval: no [extra_eval.dense]"), "{e}");
    assert!(err(&["robustness.bogus=1"]).contains("unknown field `bogus`"));
    let e = err(&["eval.corrupt={corruption='fog', level='thick'}"]);
    assert!(e.contains("`eval.corrupt`") && e.contains("invalid level = thick"), "{e}");
    let e = err(&["variants.train_aug.fog.augment.corrupt.corruption='mist'"]);
    assert!(e.contains("invalid corruption = mist"), "{e}");
    // p is checked with the run, naming the key.
    let p = plan(&["variants.train_aug.fog.augment.corrupt.p=1.5"]).unwrap();
    let cell = p.cells.iter().find(|c| c.name == "train_aug=fog").unwrap();
    let e = Fake.validate(cell).unwrap_err();
    assert_eq!(e, "augment.corrupt[0].p: 1.5 must lie in [0, 1]");
}

/// Clean 40 % (+1 per seed); fog/heavy 20 % for the clean-trained row, 30 % for the fog-trained
/// one; crosstalk/heavy 25 % for both.
struct Fake;

fn score(cell: &str, seed: u64, eval: &str) -> f64 {
    let fog_trained = cell.contains("fog");
    match eval {
        "fog/heavy" if fog_trained => 0.30,
        "fog/heavy" => 0.20,
        "crosstalk/heavy" => 0.25,
        _ => 0.40 + 0.01 * seed as f64,
    }
}

fn metrics(m: f64) -> Metrics {
    Metrics { miou: m, miou_sk_api: m, macc: m, oacc: 0.9, miou_2d: None, miou_nearest: None }
}

impl Executor for Fake {
    fn run_cell(&mut self, run: &CellPlan, _: &Progress) -> Result<CellResult, String> {
        let name = &run.cell.name;
        let extra = run.cell.cfg.extra_eval.keys().map(|k| (k.clone(), metrics(score(name, run.seed, k))));
        Ok(CellResult {
            metrics: metrics(score(name, run.seed, "main")),
            per_class: OrderedMap(vec![("car".into(), Some(0.5))]),
            extra: OrderedMap(extra.collect()),
            curve: Default::default(),
            steps: 3,
        })
    }

    fn evaluate_extra(&mut self, run: &CellPlan, names: &[String]) -> Result<Vec<(String, Metrics)>, String> {
        Ok(names.iter().map(|n| (n.clone(), metrics(score(&run.cell.name, run.seed, n)))).collect())
    }
}

#[test]
fn the_summary_gains_the_robustness_tables() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let sets: Vec<String> = TWO.iter().map(|s| s.to_string()).collect();
    let p = resolve(GRID, "robustness.toml", &sets, Some(&out)).unwrap();
    run_grid(&p, &mut Fake, Select::All, true).unwrap();
    let md = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(md.contains("## Robustness: Robo3D's corruptions (mIoU, %)"), "{md}");
    assert!(md.contains("not Robo3D's MinkUNet-18"), "{md}");
    // Clean 40 / 41; fog 20 and 30; crosstalk 25.
    assert!(md.contains("| row | clean | fog | crosstalk |\n|---|---|---|---|\n"), "{md}");
    assert!(md.contains("| clean | 40.5 ± 0.7 | 20.0 ± 0.0 | 25.0 ± 0.0 |"), "{md}");
    // RR: 20/40, 20/41 → 49.4 ± 0.9; crosstalk 25/40, 25/41 → 61.7 ± 1.1; mRR seed by seed.
    assert!(md.contains("| clean | 49.4 ± 0.9 | 61.7 ± 1.1 | 55.6 ± 1.0 |"), "{md}");
    assert!(md.contains("| fog | 74.1 ± 1.3 | 61.7 ± 1.1 | 67.9 ± 1.2 |"), "{md}");
    // CE against the clean-trained row: fog (100 − 30) / (100 − 20) = 87.5, crosstalk 100.
    assert!(md.contains("| fog | 87.5 ± 0.0 | 100.0 ± 0.0 | 93.8 ± 0.0 | clean |"), "{md}");
    assert!(md.contains("| clean | 100.0 ± 0.0 | 100.0 ± 0.0 | 100.0 ± 0.0 | clean |"), "{md}");
    // The main comparison stays; the corrupted ones are the CE table's.
    assert!(md.contains("## Paired differences against the first row (miou, percentage points)"), "{md}");
    assert!(!md.contains("evaluation fog/heavy"), "{md}");
    let csv = std::fs::read_to_string(out.join("robustness.csv")).unwrap();
    let head = csv.lines().next().unwrap();
    assert!(
        head.starts_with("cell,train_aug,n_seeds,reference,clean_mean_pct,clean_std_pct,fog.miou_mean_pct,")
    );
    assert!(head.ends_with(",mrr_mean_pct,mrr_std_pct,mce_mean_pct,mce_std_pct"), "{head}");
    assert!(csv.contains("train_aug=fog,fog,2,train_aug=clean,40.5000,0.7071,30.0000,0.0000,"), "{csv}");
    // `report` rebuilds it, from grid.toml or from results.jsonl alone.
    std::fs::remove_file(out.join("summary.md")).unwrap();
    report(&out).unwrap();
    let rebuilt = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert_eq!(without_date(&rebuilt), without_date(&md));
    let alone = dir.path().join("alone");
    std::fs::create_dir(&alone).unwrap();
    std::fs::copy(out.join("results.jsonl"), alone.join("results.jsonl")).unwrap();
    report(&alone).unwrap();
    let again = std::fs::read_to_string(alone.join("summary.md")).unwrap();
    assert!(again.contains("| fog | 87.5 ± 0.0 | 100.0 ± 0.0 | 93.8 ± 0.0 | clean |"), "{again}");
    // A corruption added to the finished grid is scored from the runs' checkpoints, untrained.
    let three: Vec<String> = ["robustness.corruptions=['crosstalk', 'fog', 'motion_blur']", TWO[1]]
        .iter()
        .map(|s| s.to_string())
        .collect();
    let p = resolve(GRID, "robustness.toml", &three, Some(&out)).unwrap();
    let r = run_grid(&p, &mut Fake, Select::All, true).unwrap();
    assert_eq!((r.ran, r.rescored), (0, 4));
    let md = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(md.contains("| row | clean | fog | motion_blur | crosstalk |"), "{md}");
}

/// The summary without its footnote, which carries the date.
fn without_date(md: &str) -> String {
    md.lines().filter(|l| !l.starts_with("Scale `")).collect::<Vec<_>>().join("\n")
}
