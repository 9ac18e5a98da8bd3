//! `experiments report DIR`: rebuild a grid's summary.md, summary.csv and plots from
//! `DIR/results.jsonl` alone, and print the table.

use std::path::PathBuf;

use anyhow::{anyhow, Result};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// A grid's results folder (holding results.jsonl).
    dir: PathBuf,
}

pub fn run(args: Args) -> Result<()> {
    let (table, files) = crate::grid::runner::report(&args.dir).map_err(|e| anyhow!(e))?;
    print!("{table}");
    for f in &files {
        eprintln!("wrote {}", f.display());
    }
    Ok(())
}
