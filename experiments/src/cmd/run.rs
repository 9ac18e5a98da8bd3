//! `experiments run FILE.toml`: run an experiment grid (every cell × seed), resuming finished
//! cells, and print its table; see `experiments/src/grid/mod.rs` for the file.

use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, Context, Result};

use crate::grid::config::SlurmSpec;
use crate::grid::exec::SemiExecutor;
use crate::grid::plan::{resolve, Plan};
use crate::grid::runner::{dry_run, run_grid, Select};
use crate::grid::slurm;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The grid's TOML run file.
    file: PathBuf,
    /// List the cells (index, name, seeds, what each runs, done/pending) and exit; with
    /// `--slurm`, the job array's tasks.
    #[arg(long)]
    dry_run: bool,
    /// Run only this cell (its name or 0-based index).
    #[arg(long, value_name = "NAME_OR_INDEX", conflicts_with = "task")]
    cell: Option<String>,
    /// Run only task K: the K-th (cell, seed), cells in grid order and each cell's seeds in
    /// order (a job array's task id; `--dry-run --slurm` lists them).
    #[arg(long, value_name = "K")]
    task: Option<usize>,
    /// Override any key of the file (repeatable): `--set loop.steps=5`, `--set 'seeds=[0,1]'`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Override `output` (the results folder).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Write Slurm job-array scripts to OUT/slurm/ (one array task per cell × seed, a report
    /// job after them) instead of running; `bash OUT/slurm/submit.sh` submits them.
    #[arg(long, conflicts_with_all = ["cell", "task"])]
    slurm: bool,
    /// Start N worker processes on this grid's folder and wait for them (threads split from
    /// the machine's cores; logs in OUT/workers/). Workers claim each (cell, seed) before
    /// running it, so any number of them, here or on other machines sharing the folder, can
    /// work on one grid.
    #[arg(long, value_name = "N", conflicts_with_all = ["slurm", "dry_run"])]
    workers: Option<usize>,
    #[command(flatten)]
    resources: Resources,
}

/// A task's resources with `--slurm`: these win over the file's `[slurm]`.
#[derive(Debug, clap::Args)]
struct Resources {
    /// Slurm partition.
    #[arg(long, requires = "slurm")]
    partition: Option<String>,
    /// Time limit per task (sbatch `--time`, e.g. 2:00:00); default twice the expected time.
    #[arg(long, requires = "slurm")]
    time: Option<String>,
    /// CPUs per task (and the task's threads).
    #[arg(long, requires = "slurm")]
    cpus: Option<u32>,
    /// Memory per task (sbatch `--mem`, e.g. 16G).
    #[arg(long, requires = "slurm")]
    mem: Option<String>,
    /// GPUs per task.
    #[arg(long, requires = "slurm")]
    gpus: Option<u32>,
    /// Another `#SBATCH` option for every task, as written (repeatable): `--sbatch=--qos=long`.
    #[arg(long, requires = "slurm", value_name = "OPTION", allow_hyphen_values = true)]
    sbatch: Vec<String>,
}

pub fn run(args: Args, quiet: bool) -> Result<()> {
    let origin = args.file.display().to_string();
    let text = std::fs::read_to_string(&args.file).with_context(|| format!("reading {origin}"))?;
    let plan = resolve(&text, &origin, &args.set, args.out.as_deref()).map_err(|e| anyhow!(e))?;
    let only = match (&args.cell, args.task) {
        (Some(which), _) => Select::Cell(which),
        (None, Some(k)) => Select::Task(k),
        (None, None) => Select::All,
    };
    if args.dry_run {
        match only {
            Select::Cell(which) => drop(plan.find(which).map_err(|e| anyhow!(e))?),
            Select::Task(k) => drop(plan.task(k).map_err(|e| anyhow!(e))?),
            Select::All => {}
        }
        if args.slurm {
            print!("{}", slurm::task_list(&plan));
        } else {
            print!("{}", dry_run(&plan));
        }
        return Ok(());
    }
    if args.slurm {
        return write_slurm(&plan, &args);
    }
    if let Some(n) = args.workers.filter(|&n| n != 1) {
        return workers(&plan, n, quiet);
    }
    let mut exec = SemiExecutor { quiet };
    let done = run_grid(&plan, &mut exec, only, quiet).map_err(|e| anyhow!(e))?;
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

/// `--workers N`: this command N times without `--workers`, each its share of the cores, then
/// the table rebuilt from every result.
fn workers(plan: &Plan, n: usize, quiet: bool) -> Result<()> {
    if n == 0 {
        bail!("--workers 0: at least one worker is needed");
    }
    let out = plan.output();
    // The synthetic data once, before the workers start.
    crate::grid::exec::generate_synthetic(plan.cells.iter().map(|c| &c.cfg.run), quiet)
        .map_err(|e| anyhow!(e))?;
    let dirs: Vec<PathBuf> =
        plan.tasks().iter().map(|&(c, s)| crate::grid::plan::run_dir(out, &plan.cells[c].name, s)).collect();
    // RAYON_NUM_THREADS, when set, is the budget the workers share (else the machine's cores).
    let cores = std::env::var("RAYON_NUM_THREADS")
        .ok()
        .and_then(|t| t.parse::<usize>().ok())
        .filter(|&t| t > 0)
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |c| c.get()));
    let threads = (cores / n).max(1);
    let logs = out.join("workers");
    std::fs::create_dir_all(&logs).with_context(|| format!("creating {}", logs.display()))?;
    let mut argv: Vec<std::ffi::OsString> = Vec::new();
    let mut it = std::env::args_os().skip(1);
    while let Some(a) = it.next() {
        match a.to_str() {
            Some("--workers") => drop(it.next()),
            Some(s) if s.starts_with("--workers=") => {}
            _ => argv.push(a),
        }
    }
    if !argv.iter().any(|a| a == "--quiet") {
        argv.push("--quiet".into());
    }
    let exe = std::env::current_exe().context("finding this binary to start the workers")?;
    eprintln!("{n} workers, {threads} threads each; logs in {}", logs.display());
    let mut children = Vec::new();
    for k in 0..n {
        let log = logs.join(format!("worker-{k}.log"));
        let file = std::fs::File::create(&log).with_context(|| format!("creating {}", log.display()))?;
        let child = std::process::Command::new(&exe)
            .args(&argv)
            .env("RAYON_NUM_THREADS", threads.to_string())
            .stdout(file.try_clone()?)
            .stderr(file)
            .spawn()
            .with_context(|| format!("starting worker {k}"))?;
        children.push((k, log, child));
    }
    let mut bad = Vec::new();
    for (k, log, mut child) in children {
        let status = child.wait().with_context(|| format!("waiting for worker {k}"))?;
        if !status.success() {
            eprintln!("worker {k} ended with {status} (its log: {})", log.display());
            bad.push(status.code());
        }
    }
    // The table of what finished, even when some workers failed.
    match crate::grid::runner::report(out) {
        Ok((table, files)) => {
            print!("{table}");
            for f in &files {
                eprintln!("wrote {}", f.display());
            }
        }
        Err(e) if !bad.is_empty() => eprintln!("no table: {e}"),
        Err(e) => bail!(e),
    }
    if bad.is_empty() {
        return Ok(());
    }
    // Workers that only had failed cells (exit 1) make this exit 1 too, as one process would.
    let failed_runs = dirs.iter().filter(|d| d.join("error.txt").is_file()).count();
    if bad.iter().all(|&c| c == Some(1)) && failed_runs > 0 {
        return Err(CellsFailed(failed_runs).into());
    }
    bail!("{} of {n} workers failed (see their logs); a rerun resumes what they left", bad.len())
}

fn absolute(path: &Path) -> Result<PathBuf> {
    std::path::absolute(path).with_context(|| format!("{}: cannot make the path absolute", path.display()))
}

fn write_slurm(plan: &Plan, args: &Args) -> Result<()> {
    let r = &args.resources;
    let flags = SlurmSpec {
        partition: r.partition.clone(),
        time: r.time.clone(),
        cpus: r.cpus,
        mem: r.mem.clone(),
        gpus: r.gpus,
        sbatch: r.sbatch.clone(),
    };
    let inv = slurm::Invocation {
        exe: std::env::current_exe().context("finding this binary for the job scripts")?,
        file: absolute(&args.file)?,
        sets: args.set.clone(),
        out: absolute(plan.output())?,
        workdir: std::env::current_dir().context("reading the current folder")?,
    };
    let dir = inv.out.join("slurm");
    for (name, text) in slurm::scripts(plan, &inv, &flags) {
        let path = dir.join(&name);
        frnet::data::io::atomic_write(&path, text.as_bytes())?;
        eprintln!("wrote {}", path.display());
    }
    println!("bash {}", slurm::quote(&dir.join("submit.sh").to_string_lossy()));
    Ok(())
}

/// Some (cell, seed)s failed; the binary exits with status 1.
#[derive(Debug, thiserror::Error)]
#[error("{0} (cell, seed) runs failed (listed above; each folder has its error.txt); a rerun retries them")]
pub struct CellsFailed(pub usize);
