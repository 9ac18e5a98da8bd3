//! Experiment grids: `experiments run FILE.toml` and `experiments report DIR`.
//!
//! A run file is one training setup (frnet's and semi's sections, a dataset, extra
//! evaluations, a table) plus `[grid]` (every array an axis; the cartesian product in file
//! order, first axis slowest) and `[scales.NAME]` (overrides selected by `scale`). Resolution:
//! `--set`s on the raw document, the scale's leaves, the `--set`s again (they win; an axis whose
//! key is set is dropped), then the grid is expanded and every cell's document is typed
//! ([`config::RunConfig`], unknown keys rejected with the key and its line or origin).
//!
//! - [`doc`]: TOML paths, merges, `--set` values, key lines;
//! - [`config`]: the typed document, the dataset (synthetic cache or real root), `[table]`;
//! - [`plan`]: resolution and expansion; [`names`]: cell names;
//! - [`exec`]: the executor trait and the real one (mean teacher);
//! - [`results`]: `result.json`, `results.jsonl`, resume;
//! - [`summary`]: `summary.md`, `summary.csv`; [`plots`]: the PNG charts;
//! - [`robustness`]: `[robustness]`'s corrupted evaluations; [`robustness_table`]: their tables;
//! - [`runner`]: the loop, the dry run and `report`; [`slurm`]: job-array scripts.

pub mod config;
pub mod doc;
pub mod estimate;
pub mod exec;
pub mod names;
pub mod paired;
pub mod plan;
pub mod plots;
pub mod results;
pub mod robustness;
pub mod robustness_table;
#[cfg(test)]
mod robustness_tests;
pub mod runner;
pub mod slurm;
pub mod summary;
#[cfg(test)]
mod tests;
