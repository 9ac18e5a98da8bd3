//! Running one (cell, seed): the executor trait (the grid logic is tested with a fake one), the
//! run file a cell becomes, and the real executor (synthetic cache + semi's run, resumed from
//! the cell's last checkpoint).

use std::path::{Path, PathBuf};

use frnet::eval::evaluate;
use frnet::train::Event;
use indicatif::ProgressBar;
use semi::{SemiRun, SemiRunConfig};

use super::config::RunConfig;
use super::plan::Cell;
use super::results::{CellResult, Curve, Metrics, OrderedMap};

/// One (cell, seed) to run, and its run folder (the TrainConfig `output`).
#[derive(Debug, Clone, Copy)]
pub struct CellPlan<'a> {
    pub cell: &'a Cell,
    pub seed: u64,
    pub dir: &'a std::path::Path,
}

/// The step bar of the running cell.
pub struct Progress {
    pub bar: ProgressBar,
}

impl Progress {
    /// A new cell of `steps` steps starts.
    pub fn start(&self, steps: u64) {
        self.bar.set_length(steps);
        self.bar.set_position(0);
        self.bar.set_message("");
    }

    pub fn step(&self, step: u64, msg: String) {
        self.bar.set_position(step);
        self.bar.set_message(msg);
    }

    pub fn println(&self, msg: String) {
        self.bar.println(msg);
    }
}

/// What runs a cell. `validate` runs on every cell before any cell runs; `prepare` once before
/// the pending cells run (with the bars not yet drawn).
pub trait Executor {
    fn validate(&self, cell: &Cell) -> Result<(), String> {
        let run = semi_run_config(&cell.cfg, 0, PathBuf::new()).resolved().map_err(|e| e.to_string())?;
        run.validate().map_err(|e| e.to_string())?;
        for (name, eval) in &cell.cfg.extra_eval {
            eval.validate(&format!("extra_eval.{name}")).map_err(|e| e.to_string())?;
        }
        run.semi.unwrap_or_default().validate().map_err(|e| e.to_string())
    }

    fn prepare(&mut self, _pending: &[CellPlan]) -> Result<(), String> {
        Ok(())
    }

    fn run_cell(&mut self, run: &CellPlan, progress: &Progress) -> Result<CellResult, String>;

    /// The extra evaluations `names` of a finished (cell, seed)'s final model, without training:
    /// an `[extra_eval]` added to (or changed in) a finished grid.
    fn evaluate_extra(&mut self, run: &CellPlan, names: &[String]) -> Result<Vec<(String, Metrics)>, String>;
}

/// The run file of a cell's seed: the cell's run with `loop.seed = seed` and `output = dir`,
/// exactly what `experiments train` would run. A burn-in is cached under the grid's
/// `output/burn_in` unless the file says where, so every arm of the grid shares it.
pub fn semi_run_config(cfg: &RunConfig, seed: u64, dir: PathBuf) -> SemiRunConfig {
    let mut run = cfg.run.clone();
    run.train.seed = seed;
    if let Some(semi) = run.semi.as_mut().filter(|s| s.burn_in > 0 && s.burn_in_cache.is_none()) {
        semi.burn_in_cache = Some(run.output.join("burn_in"));
    }
    run.output = dir;
    run
}

/// The real executor: generates missing synthetic datasets, trains each cell with [`SemiRun`],
/// continuing a cell from its `last` checkpoint when one is there.
pub struct SemiExecutor {
    pub quiet: bool,
}

/// Generates every synthetic dataset of `runs` that is not on disk yet.
pub fn generate_synthetic<'a>(
    runs: impl IntoIterator<Item = &'a SemiRunConfig>,
    quiet: bool,
) -> Result<(), String> {
    let mut done: Vec<PathBuf> = Vec::new();
    for run in runs {
        if let Some(s) = run.dataset.synth().map_err(|e| e.to_string())? {
            if !done.contains(&s.dir) {
                // Workers and array tasks of one grid may reach the same dataset at once: one
                // writes it, the others wait and then find it up to date.
                let name = s.dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
                let lock = s.dir.with_file_name(format!(".{name}.writing"));
                let (stale, poll) = (std::time::Duration::from_secs(120), std::time::Duration::from_secs(1));
                let _claim = frnet::claim::claim_when_free(&lock, stale, poll)
                    .map_err(|e| format!("claiming {}: {e}", lock.display()))?;
                crate::cmd::synth::generate(&s.cfg, &s.dir, false, quiet).map_err(|e| format!("{e:#}"))?;
                done.push(s.dir);
            }
        }
    }
    Ok(())
}

/// Whether two run files train the same run wherever it lives: equal but for `output` and
/// `semi.burn_in_cache`, which move with a results folder copied to another place or machine,
/// and the memory check's `loop.memory_limit_gib` / `loop.memory_check`, a machine's setting.
pub fn same_run(saved: &str, now: &str) -> bool {
    let placeless = |text: &str| {
        let mut t: toml::Table = text.parse().ok()?;
        t.remove("output");
        if let Some(semi) = t.get_mut("semi").and_then(|v| v.as_table_mut()) {
            semi.remove("burn_in_cache");
        }
        if let Some(lp) = t.get_mut("loop").and_then(|v| v.as_table_mut()) {
            lp.remove("memory_limit_gib");
            lp.remove("memory_check");
        }
        Some(t)
    };
    saved == now || matches!((placeless(saved), placeless(now)), (Some(a), Some(b)) if a == b)
}

/// Resumes `run` from `dir/checkpoints/last` when a checkpoint is there (or, after a kill
/// mid-save, its previous copy beside it: [`frnet::checkpoint::locate`]); a run folder written
/// by another configuration is an error, not overwritten. Returns the step resumed at.
pub fn resume_if_started(run: &mut SemiRun, dir: &Path) -> Result<Option<u64>, String> {
    let last = dir.join("checkpoints").join("last");
    let last = match frnet::checkpoint::locate(&last).map_err(|e| e.to_string())? {
        Some(last) if last.join(frnet::checkpoint::META_FILE).is_file() => last,
        _ => return Ok(None),
    };
    let saved = std::fs::read_to_string(dir.join("config.toml")).unwrap_or_default();
    if !same_run(&saved, run.train_loop.config_text()) {
        return Err(format!(
            "{}: holds a run of another configuration (config.toml differs); remove the folder to start it again",
            dir.display()
        ));
    }
    run.resume(&last).map_err(|e| e.to_string())?;
    Ok(Some(run.step()))
}

/// The progress message of an event.
fn show(progress: &Progress, e: &Event) {
    match e {
        Event::Step { step, loss, semi, .. } => {
            let teacher = match semi {
                Some(s) => format!(
                    ", teacher confidence {:.2}, {:.1} % kept",
                    s.teacher_confidence,
                    100.0 * s.pseudo_kept
                ),
                None => String::new(),
            };
            progress.step(*step, format!("loss {:.3}{teacher}", loss.total));
        }
        Event::Eval { step, model, scores, .. } => {
            progress.println(format!(
                "  step {step}: {model} validation mIoU {:.2} %",
                100.0 * scores.miou_present
            ));
        }
        _ => {}
    }
}

impl Executor for SemiExecutor {
    fn prepare(&mut self, pending: &[CellPlan]) -> Result<(), String> {
        generate_synthetic(pending.iter().map(|r| &r.cell.cfg.run), self.quiet)
    }

    fn run_cell(&mut self, run: &CellPlan, progress: &Progress) -> Result<CellResult, String> {
        let cfg = semi_run_config(&run.cell.cfg, run.seed, run.dir.to_path_buf());
        progress.start(cfg.train.steps);
        let mut sr = SemiRun::new(cfg).map_err(|e| e.to_string())?;
        if let Some(step) = resume_if_started(&mut sr, run.dir)? {
            progress.println(format!("  {} seed {}: resuming at step {step}", run.cell.name, run.seed));
        }
        let outcome = sr.run(&mut |e: &Event| show(progress, e)).map_err(|e| e.to_string())?;
        let report = outcome.report().ok_or("the run has no validation split to score")?;
        let names_owned = sr.train_loop.eval_spec().classes;
        let names: Vec<&str> = names_owned.iter().map(String::as_str).collect();
        let r = report.report(&names);
        let per_class = OrderedMap(r.classes.iter().map(|c| (c.name.clone(), c.iou)).collect());
        let all: Vec<String> = run.cell.cfg.extra_eval.keys().cloned().collect();
        let extra = extra_evals(&sr, &run.cell.cfg, &all)?;
        Ok(CellResult {
            metrics: Metrics::of(report, &names),
            per_class,
            extra: OrderedMap(extra),
            curve: Curve::from_events(&run.dir.join("events.jsonl"))?,
            steps: outcome.steps,
        })
    }

    fn evaluate_extra(&mut self, run: &CellPlan, names: &[String]) -> Result<Vec<(String, Metrics)>, String> {
        let cfg = semi_run_config(&run.cell.cfg, run.seed, run.dir.to_path_buf());
        let end = cfg.train.steps;
        let mut sr = SemiRun::new(cfg).map_err(|e| e.to_string())?;
        let last = run.dir.join("checkpoints").join("last");
        match resume_if_started(&mut sr, run.dir)? {
            Some(step) if step == end => extra_evals(&sr, &run.cell.cfg, names),
            Some(step) => Err(format!("{}: is at step {step}, not the run's end ({end})", last.display())),
            None => Err(format!("{}: no checkpoint to score the extra evaluations with", last.display())),
        }
    }
}

/// The extra evaluations `names` of `cfg` on the run's validation split, with its evaluated
/// model (the teacher of a mean-teacher run).
fn extra_evals(sr: &SemiRun, cfg: &RunConfig, names: &[String]) -> Result<Vec<(String, Metrics)>, String> {
    let classes = sr.train_loop.eval_spec().classes;
    let classes: Vec<&str> = classes.iter().map(String::as_str).collect();
    let val = sr.train_loop.val_set().ok_or("the run has no validation split")?;
    // A corruption follows the run's sensor (a synthetic nuscenes32 reads as KITTI).
    let set = cfg.run.dataset.robo3d_set();
    let mut out = Vec::new();
    for name in names {
        let eval = cfg.extra_eval.get(name).ok_or_else(|| format!("extra_eval.{name}: not in the file"))?;
        let p = sr.train_loop.predictor(sr.eval_model(), eval.with_robo3d_set(set));
        let r = evaluate(&p, val, |_| {}).map_err(|e| format!("extra_eval.{name}: {e}"))?;
        out.push((name.clone(), Metrics::of(&r, &classes)));
    }
    Ok(out)
}
