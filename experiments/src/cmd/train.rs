//! `experiments train FILE.toml`: one run of a run file (design §7; with `[semi]`, the mean
//! teacher of §11) with a progress bar (loss, lr, points/s), periodic validation and `best` /
//! `last` checkpoints in the run folder. The file is a grid file without the grid's own keys;
//! a grid cell with the same settings writes the same events and checkpoints.

use std::path::PathBuf;

use anyhow::{anyhow, Context, Result};
use frnet::train::Event;
use semi::{SemiRun, SemiRunConfig};

use crate::grid::exec::generate_synthetic;
use crate::progress;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The run's TOML file (see experiments/configs/synth_frnet_cpu.toml).
    config: PathBuf,
    /// Continue from a checkpoint folder (default when given without a value: OUTPUT/checkpoints/last).
    #[arg(long, num_args = 0..=1, default_missing_value = "")]
    resume: Option<PathBuf>,
    /// Override `loop.steps`.
    #[arg(long)]
    steps: Option<u64>,
    /// Override `output`.
    #[arg(long)]
    output: Option<PathBuf>,
    /// Print the resolved configuration (model and pipeline included) as TOML and exit.
    #[arg(long)]
    dry_run: bool,
}

fn observer(bar: &indicatif::ProgressBar) -> impl FnMut(&Event) + '_ {
    let mut last_eval = String::new();
    move |e: &Event| match e {
        Event::Step { step, lr, loss, points_per_s, .. } => {
            bar.set_position(*step);
            bar.set_message(format!(
                "loss {:.3} lr {:.2e} {:.0} pts/s{last_eval}",
                loss.total, lr, points_per_s
            ));
        }
        Event::Eval { step, model, scores, .. } => {
            let (p, sk) = (100.0 * scores.miou_present, 100.0 * scores.miou_sk_api);
            last_eval = format!(" | {model} mIoU {p:.1} % (present) {sk:.1} % (SK-API)");
            bar.println(format!(
                "step {step}: {model} validation mIoU {p:.2} % present classes, {sk:.2} % SK-API (all classes)"
            ));
        }
        Event::Checkpoint { kind, path, .. } if kind == "best" => {
            bar.println(format!("  best checkpoint → {}", path.display()));
        }
        _ => {}
    }
}

pub fn run(args: Args, quiet: bool) -> Result<()> {
    let origin = args.config.display().to_string();
    let text = std::fs::read_to_string(&args.config).with_context(|| format!("reading {origin}"))?;
    let mut cfg = SemiRunConfig::from_toml(&text, &origin).map_err(|e| anyhow!(e))?;
    if let Some(steps) = args.steps {
        cfg.train.steps = steps;
    }
    if let Some(out) = args.output {
        cfg.output = out;
    }
    cfg.validate().map_err(|e| anyhow!("{origin}: {e}"))?;
    if args.dry_run {
        let cfg = cfg.resolved().map_err(|e| anyhow!("{origin}: {e}"))?;
        let kind = cfg.kind().map_err(|e| anyhow!(e))?;
        let model = cfg.model.build(kind).map_err(|e| anyhow!(e))?;
        let pipeline = frnet::train::train_pipeline(&cfg.augment, kind, &model).map_err(|e| anyhow!(e))?;
        println!("{}", toml::to_string_pretty(&cfg)?);
        println!("[resolved.model]\n{}", toml::to_string_pretty(&model)?);
        println!("[resolved.pipeline]\n{}", toml::to_string_pretty(pipeline.config())?);
        let need = SemiRun::planned_memory(&cfg, &model).map_err(|e| anyhow!("{origin}: {e}"))?;
        println!("{}", crate::cmd::params::memory_section(&need));
        return Ok(());
    }
    generate_synthetic([&cfg], quiet).map_err(|e| anyhow!("{origin}: {e}"))?;
    let out = cfg.output.clone();
    let mut run = SemiRun::new(cfg).map_err(|e| anyhow!("{origin}: {e}"))?;
    run.check_memory().map_err(|e| anyhow!("{origin}: {e}"))?;
    if let Some(dir) = args.resume {
        let dir = if dir.as_os_str().is_empty() { out.join("checkpoints").join("last") } else { dir };
        run.resume(&dir).map_err(|e| anyhow!("resuming: {e}"))?;
    }
    let bar = progress::bar(run.cfg.train.steps, "train", quiet);
    bar.set_position(run.step());
    let outcome = run.run(&mut observer(&bar)).map_err(|e| anyhow!("{e}"))?;
    bar.finish_and_clear();
    match outcome.best {
        Some(m) => eprintln!(
            "done: {} steps, best validation mIoU {:.2} % (present classes); run folder {}",
            outcome.steps,
            100.0 * m,
            out.display()
        ),
        None => eprintln!("done: {} steps; run folder {}", outcome.steps, out.display()),
    }
    Ok(())
}
