//! The typed document of one cell: the run file of `experiments train` (frnet's `TrainConfig`
//! with semi's `[semi]`, unchanged) plus the grid's own keys, which are split off before the run
//! file is typed, so the two documents cannot drift apart.

use std::collections::BTreeMap;
use std::path::PathBuf;

use frnet::optim::{AdamWConfig, OneCycleConfig};
use frnet::train::{AugmentConfig, DatasetSpec, EvalConfig, LoopConfig, LossConfig, ModelSpec};
use semi::{SemiConfig, SemiRunConfig};
use serde::{Deserialize, Serialize};

use super::robustness::RobustnessSpec;

/// The metrics a table can show (fractions in result files, % in tables).
pub const METRICS: [&str; 6] = ["miou", "miou_sk_api", "macc", "oacc", "miou_2d", "miou_nearest"];

/// The keys a grid file has beyond a run file: these seven typed here, and `grid`, `scales`,
/// `variants`, which the resolver consumes.
pub const GRID_KEYS: [&str; 10] =
    ["title", "scale", "seeds", "extra_eval", "table", "slurm", "robustness", "grid", "scales", "variants"];

fn default_scale() -> String {
    "cpu".into()
}

fn default_seeds() -> Vec<u64> {
    vec![0]
}

/// The grid's own typed keys.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct GridKeys {
    #[serde(default)]
    title: String,
    #[serde(default = "default_scale")]
    scale: String,
    #[serde(default = "default_seeds")]
    seeds: Vec<u64>,
    #[serde(default)]
    extra_eval: BTreeMap<String, EvalConfig>,
    #[serde(default)]
    table: TableSpec,
    #[serde(default)]
    slurm: SlurmSpec,
    #[serde(default)]
    robustness: Option<RobustnessSpec>,
}

/// One cell's document, typed: the grid's keys and the cell's run file.
#[derive(Debug, Clone, PartialEq)]
pub struct RunConfig {
    pub title: String,
    pub scale: String,
    pub seeds: Vec<u64>,
    /// Named extra evaluations of the final model, each already merged over `[eval]`.
    pub extra_eval: BTreeMap<String, EvalConfig>,
    pub table: TableSpec,
    /// The cell's resources as a cluster job (`run --slurm`).
    pub slurm: SlurmSpec,
    /// `[robustness]`: its evaluations are already in `extra_eval`; the summary's tables.
    pub robustness: Option<RobustnessSpec>,
    /// What `experiments train` would read: the cell's run (its `loop.seed` is set per seed).
    pub run: SemiRunConfig,
}

impl RunConfig {
    /// Types a resolved cell document (`grid`, `scales` and `variants` already removed).
    pub fn from_doc(doc: &toml::Table) -> Result<Self, toml::de::Error> {
        let (mut own, mut rest) = (toml::Table::new(), doc.clone());
        for k in GRID_KEYS {
            if let Some(v) = rest.remove(k) {
                own.insert(k.to_string(), v);
            }
        }
        let run: SemiRunConfig = toml::Value::Table(rest).try_into()?;
        let g: GridKeys = toml::Value::Table(own).try_into()?;
        Ok(Self {
            title: g.title,
            scale: g.scale,
            seeds: g.seeds,
            extra_eval: g.extra_eval,
            table: g.table,
            slurm: g.slurm,
            robustness: g.robustness,
            run,
        })
    }

    pub fn output(&self) -> &PathBuf {
        &self.run.output
    }

    /// The cell's `[semi]` (default: supervised on all labels).
    pub fn semi(&self) -> SemiConfig {
        self.run.semi.clone().unwrap_or_default()
    }
}

/// The raw file's keys, every section optional: only to locate a bad key in the file (toml
/// spans the error of the key it was reading).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(dead_code)]
pub struct FileKeys {
    title: Option<String>,
    output: Option<PathBuf>,
    scale: Option<String>,
    seeds: Option<Vec<u64>>,
    dataset: Option<DatasetSpec>,
    model: Option<ModelSpec>,
    loss: Option<LossConfig>,
    optimizer: Option<AdamWConfig>,
    schedule: Option<OneCycleConfig>,
    augment: Option<AugmentConfig>,
    #[serde(rename = "loop")]
    train: Option<LoopConfig>,
    eval: Option<EvalConfig>,
    semi: Option<SemiConfig>,
    extra_eval: Option<BTreeMap<String, EvalConfig>>,
    table: Option<TableSpec>,
    slurm: Option<SlurmSpec>,
    robustness: Option<RobustnessSpec>,
    grid: Option<toml::Value>,
    scales: Option<toml::Value>,
    variants: Option<toml::Value>,
}

/// `[slurm]`: what one (cell, seed) task asks of a Slurm cluster (`experiments run --slurm`);
/// the flags of the same names win. Unset keys are left to the cluster's defaults, except
/// `time`, which defaults to twice the task's expected time.
#[derive(Debug, Clone, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SlurmSpec {
    pub partition: Option<String>,
    /// sbatch's `--time`, e.g. `"2:00:00"` or `"1-00:00:00"`.
    pub time: Option<String>,
    /// CPUs per task; the task's threads follow it.
    pub cpus: Option<u32>,
    /// sbatch's `--mem`, e.g. `"16G"`.
    pub mem: Option<String>,
    pub gpus: Option<u32>,
    /// More `#SBATCH` options, written as given (`"--qos=long"`, `"--account=lidar"`).
    pub sbatch: Vec<String>,
}

/// `[table]`: how summary.md is shaped.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TableSpec {
    /// Axis keys (full dotted path or the cell-name key), `metric` or `eval`; absent: every
    /// axis not in `cols`.
    pub rows: Option<Vec<String>>,
    pub cols: Vec<String>,
    pub metric: String,
    pub metrics: Vec<String>,
    pub labels: BTreeMap<String, String>,
    pub per_class: bool,
    /// Paired comparison along the first row axis: every cell against the cell with that
    /// axis's `first` value (a baseline row such as Sup.-only) or the `previous` value (an
    /// ablation's rows, each against the one before), seed by seed on `metric`.
    pub compare: Option<Compare>,
}

/// Which row a paired comparison takes as each cell's reference.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Compare {
    First,
    Previous,
}

impl Default for TableSpec {
    fn default() -> Self {
        Self {
            rows: None,
            cols: Vec::new(),
            metric: "miou".into(),
            metrics: vec!["miou".into()],
            labels: BTreeMap::new(),
            per_class: false,
            compare: None,
        }
    }
}

impl TableSpec {
    /// Checks the metric names and that every row / column names an axis (`axes`: full path
    /// and cell-name key of each).
    pub fn validate(&self, axes: &[(String, String)]) -> Result<(), String> {
        for m in std::iter::once(&self.metric).chain(&self.metrics) {
            if !METRICS.contains(&m.as_str()) {
                return Err(format!("table: unknown metric '{m}' (expected one of {})", METRICS.join(", ")));
            }
        }
        let (rows, cols) = self.shape(axes);
        for k in rows.iter().chain(&cols) {
            let known = k == "metric" || k == "eval" || axes.iter().any(|(p, n)| p == k || n == k);
            if !known {
                let names: Vec<&str> = axes.iter().map(|(p, _)| p.as_str()).collect();
                return Err(format!(
                    "table: '{k}' is not a grid axis (axes: {}; or \"metric\", \"eval\")",
                    if names.is_empty() { "none".to_string() } else { names.join(", ") }
                ));
            }
        }
        for (p, n) in axes {
            if !rows.iter().chain(&cols).any(|k| k == p || k == n) {
                return Err(format!("table: axis {p} is in neither table.rows nor table.cols"));
            }
        }
        if self.compare.is_some() && !rows.first().is_some_and(|k| axes.iter().any(|(p, n)| p == k || n == k))
        {
            return Err("table.compare: the first of table.rows must be a grid axis to compare along".into());
        }
        Ok(())
    }

    /// The row and column keys, `rows` defaulted to every axis not in `cols`.
    pub fn shape(&self, axes: &[(String, String)]) -> (Vec<String>, Vec<String>) {
        let rows = self.rows.clone().unwrap_or_else(|| {
            axes.iter()
                .filter(|(p, n)| !self.cols.contains(p) && !self.cols.contains(n))
                .map(|(p, _)| p.clone())
                .collect()
        });
        (rows, self.cols.clone())
    }
}
