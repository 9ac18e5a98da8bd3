//! Running one (cell, seed): the executor trait (the grid logic is tested with a fake one), the
//! run configuration a cell becomes, and the real executor (synthetic cache + mean teacher).

use std::path::PathBuf;

use candle_core::Device;
use frnet::eval::{evaluate, Predictor};
use frnet::synth::Profile;
use frnet::train::{test_interp_for, TrainConfig};
use indicatif::ProgressBar;
use semi::{Event, MeanTeacher, SemiRunConfig};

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
        semi_run_config(&cell.cfg, 0, PathBuf::new())?.train.validate()
    }

    fn prepare(&mut self, _pending: &[CellPlan]) -> Result<(), String> {
        Ok(())
    }

    fn run_cell(&mut self, run: &CellPlan, progress: &Progress) -> Result<CellResult, String>;
}

/// The run configuration of a cell's seed: frnet's sections, `[data]` from the dataset,
/// `loop.seed = seed`, `output = dir`. Synthetic profiles other than kitti64 get their sensor's
/// FOV in the model grid (unless the file sets it) and in the RangeInterpolation grid.
pub fn semi_run_config(cfg: &RunConfig, seed: u64, dir: PathBuf) -> Result<SemiRunConfig, String> {
    let data = cfg.dataset.data_config()?;
    let mut model = cfg.model.clone();
    let mut augment = cfg.augment.clone();
    if let Some(p) = cfg.dataset.synthetic.filter(|p| *p != Profile::Kitti64) {
        let sensor = p.sensor();
        // RangeInterpolation on the sensor's own beams and fov, at the width of the real
        // dataset of that sensor (nuScenes 32×1920; POSS 40×1920, our choice as for real POSS).
        augment.interp_grid.get_or_insert(mixing::GridSpec::new(&sensor, sensor.beams, 1920));
        let grid = model.overrides.entry("grid").or_insert_with(|| toml::Value::Table(toml::Table::new()));
        let grid = grid.as_table_mut().ok_or("model.overrides.grid: expected a table")?;
        for (k, v) in [("fov_up_deg", sensor.fov_up_deg), ("fov_down_deg", sensor.fov_down_deg)] {
            grid.entry(k).or_insert(toml::Value::Float(v as f64));
        }
    }
    let mut train = cfg.train;
    train.seed = seed;
    let train = TrainConfig {
        data,
        model,
        loss: cfg.loss,
        optimizer: cfg.optimizer,
        schedule: cfg.schedule,
        augment,
        train,
        eval: cfg.eval,
        output: dir,
    };
    Ok(SemiRunConfig { train, semi: cfg.semi.clone() })
}

/// The real executor: generates missing synthetic datasets, trains with [`MeanTeacher`].
pub struct SemiExecutor {
    pub quiet: bool,
}

impl Executor for SemiExecutor {
    fn validate(&self, cell: &Cell) -> Result<(), String> {
        let cfg = semi_run_config(&cell.cfg, 0, PathBuf::new())?;
        cfg.train.validate()?;
        cfg.semi.validate()
    }

    fn prepare(&mut self, pending: &[CellPlan]) -> Result<(), String> {
        let mut done: Vec<PathBuf> = Vec::new();
        for run in pending {
            if let Some(s) = run.cell.cfg.dataset.synth()? {
                if !done.contains(&s.dir) {
                    crate::cmd::synth::generate(&s.cfg, &s.dir, false, self.quiet)
                        .map_err(|e| format!("{e:#}"))?;
                    done.push(s.dir);
                }
            }
        }
        Ok(())
    }

    fn run_cell(&mut self, run: &CellPlan, progress: &Progress) -> Result<CellResult, String> {
        let cfg = semi_run_config(&run.cell.cfg, run.seed, run.dir.to_path_buf())?;
        let kind = cfg.train.data.dataset;
        let augment = cfg.train.augment.clone();
        let range_interp = augment.range_interp;
        progress.start(cfg.train.train.steps);
        let mut mt = MeanTeacher::new(cfg).map_err(|e| e.to_string())?;
        let mut curve = Curve::default();
        let outcome = mt
            .run(&mut |e: &Event| match e {
                Event::Step { step, loss, pseudo_kept, teacher_confidence, .. } => {
                    if loss.is_finite() {
                        curve.loss.push((*step, *loss));
                    }
                    let teacher = if *teacher_confidence > 0.0 {
                        format!(
                            ", teacher confidence {teacher_confidence:.2}, {:.1} % kept",
                            100.0 * pseudo_kept
                        )
                    } else {
                        String::new()
                    };
                    progress.step(*step, format!("loss {loss:.3}{teacher}"));
                }
                Event::Eval { step, miou, .. } => {
                    if miou.is_finite() {
                        curve.val.push((*step, *miou));
                    }
                    progress.println(format!("  step {step}: validation mIoU {:.2} %", 100.0 * miou));
                }
                _ => {}
            })
            .map_err(|e| e.to_string())?;
        let map = kind.label_map();
        let names = map.class_names();
        let report = outcome.report.report(&names);
        let per_class = OrderedMap(report.classes.iter().map(|c| (c.name.clone(), c.iou)).collect());
        let mut extra = Vec::new();
        for (name, eval) in &run.cell.cfg.extra_eval {
            let (model, mcfg) = mt.eval_model();
            let interp = range_interp.then(|| test_interp_for(&augment, kind, mcfg.ignore_index));
            // Evaluation runs on the CPU, as `experiments eval` does.
            let p = Predictor { model, eval: *eval, interp, device: Device::Cpu };
            let r = evaluate(&p, mt.val_set(), |_| {}).map_err(|e| format!("extra_eval.{name}: {e}"))?;
            extra.push((name.clone(), Metrics::of(&r, &names)));
        }
        Ok(CellResult {
            metrics: Metrics::of(&outcome.report, &names),
            per_class,
            extra: OrderedMap(extra),
            curve,
            steps: outcome.steps,
        })
    }
}
