//! `experiments`: the one binary of the FRNet toolkit.
//!
//! Thin by design: each subcommand parses its flags into a plan, calls a library crate and maps
//! the outcome to an exit code — 0 success, 2 usage, configuration or I/O error. Errors print
//! their whole cause chain on one line: `error: reading X.bin: size 10 bytes is not ...`.

use std::process::ExitCode;

use clap::error::ErrorKind;
use clap::{Parser, Subcommand};

/// mimalloc with freed buffers kept mapped (see `frnet::alloc`).
#[global_allocator]
static GLOBAL: frnet::alloc::MiMalloc = frnet::alloc::MiMalloc;

use experiments::cmd;

#[derive(Parser)]
#[command(
    name = "experiments",
    version,
    about = "FRNet LiDAR segmentation: data, training, experiment grids"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
    /// Hide progress bars (they also hide when stderr is not a terminal).
    #[arg(long, global = true)]
    quiet: bool,
}

#[derive(Subcommand)]
enum Command {
    /// Generate the synthetic LiDAR benchmark in the SemanticKITTI layout.
    Synth(cmd::synth::Args),
    /// Print point count, bounds, class histogram and frustum statistics of one scan.
    Inspect(cmd::inspect::Args),
    /// Score each RangeInterpolation window on pixels hidden from labelled scans (label kept, range error).
    InterpHoldout(cmd::interp_holdout::Args),
    /// Build Robo3D's corrupted benchmark (beam_missing, crosstalk, ...) from a clean labelled split.
    Corrupt(cmd::corrupt::Args),
    /// Apply one augmentation (flip ... range_interp) or a whole pipeline to a scan; optionally draw it.
    Augment(Box<cmd::augment::Args>),
    /// Train FRNet from a TOML run file (progress, validation, best/last checkpoints, resume).
    Train(cmd::train::Args),
    /// Score a checkpoint on a labelled split (test-time RangeInterpolation, optional TTA, both mIoUs).
    Eval(Box<cmd::eval::Args>),
    /// Predict scan files with a checkpoint and write raw-id .label files (optionally coloured PLY).
    Infer(Box<cmd::infer::Args>),
    /// Score prediction .label files against ground truth (mIoU in SK-API and mmdet3d conventions).
    EvalLabels(cmd::eval_labels::Args),
    /// Parameters per block and forward compute (GMAC) of a model preset.
    Params(cmd::params::Args),
    /// Time the forward pass and a training step of a model preset on one scan.
    Bench(cmd::bench::Args),
    /// Run an experiment grid from a TOML run file (cells × seeds, resumable; prints the table).
    Run(cmd::run::Args),
    /// Rebuild a grid's table, CSV and plots from its results folder; merge several folders of one grid.
    Report(cmd::report::Args),
}

fn main() -> ExitCode {
    frnet::alloc::tune();
    reset_sigpipe();
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        // Help and version go to stdout with status 0, as clap does them.
        Err(e) if !e.use_stderr() || e.kind() == ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand => {
            e.exit()
        }
        Err(e) => {
            eprintln!("{}", one_line(&e));
            return ExitCode::from(2);
        }
    };
    let result = match cli.command {
        Command::Synth(args) => cmd::synth::run(args, cli.quiet),
        Command::Inspect(args) => cmd::inspect::run(args),
        Command::InterpHoldout(args) => cmd::interp_holdout::run(args),
        Command::Corrupt(args) => cmd::corrupt::run(args, cli.quiet),
        Command::Augment(args) => cmd::augment::run(*args),
        Command::Train(args) => cmd::train::run(args, cli.quiet),
        Command::Eval(args) => cmd::eval::run(*args, cli.quiet),
        Command::Infer(args) => cmd::infer::run(*args, cli.quiet),
        Command::EvalLabels(args) => cmd::eval_labels::run(args),
        Command::Params(args) => cmd::params::run(args),
        Command::Bench(args) => cmd::bench::run(args, cli.quiet),
        Command::Run(args) => cmd::run::run(args, cli.quiet),
        Command::Report(args) => cmd::report::run(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        // Some cells of a grid failed, the others finished: listed already, status 1.
        Err(e) if e.is::<cmd::run::CellsFailed>() => {
            eprintln!("error: {}", chain_line(&e));
            ExitCode::from(1)
        }
        Err(e) => {
            eprintln!("error: {}", chain_line(&e));
            ExitCode::from(2)
        }
    }
}

/// Rust ignores SIGPIPE, so a closed reader (`experiments eval --json | head`) made every
/// `println!` panic; with the default action the binary ends silently like `cat` or `grep`.
/// Result files are written to a temporary file and renamed, so an ended grid leaves none half-written.
///
/// SIGXFSZ (a write past `ulimit -f`) is ignored instead: by default it kills the process
/// mid-write, where ignored the write fails with "File too large" and the run ends with that
/// error, naming the file, like a full disk (issue 19).
fn reset_sigpipe() {
    #[cfg(unix)]
    // SAFETY: called first in main, before any thread starts; SIG_DFL and SIG_IGN are valid.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
        libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
    }
}

/// The cause chain on one line (`anyhow`'s `{:#}`), each cause cut to its first line: candle
/// appends a backtrace to its errors when RUST_BACKTRACE is set, which would otherwise follow
/// the message (found by the `checkpoint` fuzz target, issue 19).
fn chain_line(e: &anyhow::Error) -> String {
    let first_line = |c: &(dyn std::error::Error + 'static)| {
        c.to_string().lines().next().unwrap_or_default().trim().to_string()
    };
    e.chain().map(first_line).collect::<Vec<_>>().join(": ")
}

/// A usage error on one line, like every other error: clap's message without its usage block
/// (`error: invalid value 'x' for '--areas <N>': invalid digit found in string`).
fn one_line(e: &clap::Error) -> String {
    let text = e.render().to_string();
    let lines =
        text.lines().map(str::trim).take_while(|l| !l.starts_with("Usage:") && !l.starts_with("For more"));
    lines.filter(|l| !l.is_empty()).collect::<Vec<_>>().join(" ")
}
