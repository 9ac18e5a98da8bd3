//! `experiments report DIR [DIR...]`: rebuild a grid's results.jsonl, summary.md, summary.csv
//! and plots from its results folder, and print the table; several folders of one grid (copied
//! back from several machines) merge into `--out`.

use std::path::PathBuf;

use anyhow::{anyhow, bail, Result};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// A grid's results folder (`grid.toml` and `cells/`, or `results.jsonl`); several to merge.
    #[arg(required = true, num_args = 1..)]
    dirs: Vec<PathBuf>,
    /// Where the merged results, table and plots go (needed with several folders).
    #[arg(long)]
    out: Option<PathBuf>,
}

pub fn run(args: Args) -> Result<()> {
    let (table, files) = match (&args.dirs[..], &args.out) {
        ([dir], None) => crate::grid::runner::report(dir),
        (_, Some(out)) => crate::grid::runner::merge(&args.dirs, out),
        (_, None) => bail!("report: {} folders given: name the merged folder with --out", args.dirs.len()),
    }
    .map_err(|e| anyhow!(e))?;
    print!("{table}");
    for f in &files {
        eprintln!("wrote {}", f.display());
    }
    Ok(())
}
