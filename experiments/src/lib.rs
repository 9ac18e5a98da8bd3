//! The `experiments` library: the subcommands ([`cmd`]) and the grid engine ([`grid`]: resolve,
//! expand, run with resume and failure isolation, results, summaries, plots). The binary
//! (`src/main.rs`) parses flags and maps outcomes to exit codes; a trainer of its own can drive
//! grids through [`grid::runner::run_grid`] with any [`grid::exec::Executor`].

pub mod cmd;
pub mod grid;
pub mod plot;
pub mod progress;
pub mod render;
