//! `experiments`: the one binary of the FRNet toolkit.
//!
//! Thin by design: each subcommand parses its flags into a plan, calls a library crate and maps
//! the outcome to an exit code — 0 success, 2 usage, configuration or I/O error. Errors print
//! their whole cause chain on one line: `error: reading X.bin: size 10 bytes is not ...`.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod cmd;
mod progress;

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
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Synth(args) => cmd::synth::run(args, cli.quiet),
        Command::Inspect(args) => cmd::inspect::run(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}
