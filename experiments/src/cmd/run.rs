//! `experiments run FILE.toml`: run an experiment grid (every cell × seed), resuming finished
//! cells, and print its table; see `experiments/src/grid/mod.rs` for the file.

use std::path::PathBuf;

use anyhow::{anyhow, Context, Result};

use crate::grid::exec::SemiExecutor;
use crate::grid::plan::resolve;
use crate::grid::runner::{dry_run, run_grid};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The grid's TOML run file.
    file: PathBuf,
    /// List the cells (index, name, seeds, what each runs, done/pending) and exit.
    #[arg(long)]
    dry_run: bool,
    /// Run only this cell (its name or 0-based index), e.g. one per cluster array job.
    #[arg(long, value_name = "NAME_OR_INDEX")]
    cell: Option<String>,
    /// Override any key of the file (repeatable): `--set loop.steps=5`, `--set 'seeds=[0,1]'`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Override `output` (the results folder).
    #[arg(long)]
    out: Option<PathBuf>,
}

pub fn run(args: Args, quiet: bool) -> Result<()> {
    let origin = args.file.display().to_string();
    let text = std::fs::read_to_string(&args.file).with_context(|| format!("reading {origin}"))?;
    let plan = resolve(&text, &origin, &args.set, args.out.as_deref()).map_err(|e| anyhow!(e))?;
    if args.dry_run {
        if let Some(which) = &args.cell {
            plan.find(which).map_err(|e| anyhow!(e))?;
        }
        print!("{}", dry_run(&plan));
        return Ok(());
    }
    let mut exec = SemiExecutor { quiet };
    let done = run_grid(&plan, &mut exec, args.cell.as_deref(), quiet).map_err(|e| anyhow!(e))?;
    print!("{}", done.table);
    eprintln!("ran {} (cell, seed) runs, {} already finished", done.ran, done.skipped);
    if done.rescored > 0 {
        eprintln!("scored the new extra_eval of {} finished runs from their last checkpoint", done.rescored);
    }
    for f in &done.files {
        eprintln!("wrote {}", f.display());
    }
    if done.failed.is_empty() {
        return Ok(());
    }
    for f in &done.failed {
        eprintln!("failed: cell {} seed {}: {}", f.cell, f.seed, f.error);
    }
    Err(CellsFailed(done.failed.len()).into())
}

/// Some (cell, seed)s failed; the binary exits with status 1.
#[derive(Debug, thiserror::Error)]
#[error("{0} (cell, seed) runs failed (listed above; each folder has its error.txt); a rerun retries them")]
pub struct CellsFailed(pub usize);
