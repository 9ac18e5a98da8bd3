//! `experiments train CONFIG.toml`: supervised FRNet training (design §7) with a progress bar
//! (loss, lr, points/s), periodic validation and `best` / `last` checkpoints in the run folder.

use std::path::PathBuf;

use anyhow::{anyhow, Context, Result};
use frnet::train::{Event, TrainConfig, Trainer};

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

pub fn run(args: Args, quiet: bool) -> Result<()> {
    let origin = args.config.display().to_string();
    let text = std::fs::read_to_string(&args.config).with_context(|| format!("reading {origin}"))?;
    let mut cfg = TrainConfig::from_toml(&text, &origin).map_err(|e| anyhow!(e))?;
    if let Some(steps) = args.steps {
        cfg.train.steps = steps;
    }
    if let Some(out) = args.output {
        cfg.output = out;
    }
    cfg.validate().map_err(|e| anyhow!("{origin}: {e}"))?;
    if args.dry_run {
        let model = cfg.model.build(cfg.data.dataset).map_err(|e| anyhow!(e))?;
        let pipeline =
            frnet::train::train_pipeline(&cfg.augment, cfg.data.dataset, &model).map_err(|e| anyhow!(e))?;
        println!("{}", toml::to_string_pretty(&cfg)?);
        println!("[resolved.model]\n{}", toml::to_string_pretty(&model)?);
        println!("[resolved.pipeline]\n{}", toml::to_string_pretty(pipeline.config())?);
        return Ok(());
    }
    let mut trainer = Trainer::new(cfg.clone()).map_err(|e| anyhow!("{origin}: {e}"))?;
    if let Some(dir) = args.resume {
        let dir = if dir.as_os_str().is_empty() { cfg.output.join("checkpoints").join("last") } else { dir };
        trainer.resume(&dir).map_err(|e| anyhow!("resuming: {e}"))?;
    }
    let bar = progress::bar(cfg.train.steps, "train", quiet);
    bar.set_position(trainer.step);
    let mut last_eval = String::new();
    let mut observer = |e: &Event| match e {
        Event::Step { step, lr, loss, points_per_s, .. } => {
            bar.set_position(*step);
            bar.set_message(format!(
                "loss {:.3} lr {:.2e} {:.0} pts/s{last_eval}",
                loss.total, lr, points_per_s
            ));
        }
        Event::Eval { step, miou_sk_api, miou_present, .. } => {
            last_eval = format!(
                " | val mIoU {:.1} % (present) {:.1} % (SK-API)",
                100.0 * miou_present,
                100.0 * miou_sk_api
            );
            bar.println(format!(
                "step {step}: validation mIoU {:.2} % present classes, {:.2} % SK-API (all classes)",
                100.0 * miou_present,
                100.0 * miou_sk_api
            ));
        }
        Event::Checkpoint { kind, path, .. } if *kind == "best" => {
            bar.println(format!("  best checkpoint → {}", path.display()));
        }
        _ => {}
    };
    let best = trainer.run(&mut observer).map_err(|e| anyhow!("{e}"))?;
    bar.finish_and_clear();
    let out = cfg.output.display();
    match best {
        Some(m) => eprintln!(
            "done: {} steps, best validation mIoU {:.2} % (present classes); run folder {out}",
            trainer.step,
            100.0 * m
        ),
        None => eprintln!("done: {} steps; run folder {out}", trainer.step),
    }
    Ok(())
}
