//! The typed run file of one cell: frnet's and semi's sections as they are, plus the dataset
//! (synthetic or real), the extra evaluations and the table.

use std::collections::BTreeMap;
use std::path::PathBuf;

use frnet::data::DatasetKind;
use frnet::optim::{AdamWConfig, OneCycleConfig};
use frnet::synth::{Profile, SynthConfig};
use frnet::train::{AugmentConfig, DataConfig, EvalConfig, LoopConfig, LossConfig, ModelSpec};
use semi::SemiConfig;
use serde::{Deserialize, Serialize};

/// The metrics a table can show (fractions in result files, % in tables).
pub const METRICS: [&str; 6] = ["miou", "miou_sk_api", "macc", "oacc", "miou_2d", "miou_nearest"];

fn default_scale() -> String {
    "cpu".into()
}

fn default_seeds() -> Vec<u64> {
    vec![0]
}

/// One cell's document, typed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunConfig {
    #[serde(default)]
    pub title: String,
    pub output: PathBuf,
    #[serde(default = "default_scale")]
    pub scale: String,
    #[serde(default = "default_seeds")]
    pub seeds: Vec<u64>,
    pub dataset: DatasetSpec,
    pub model: ModelSpec,
    #[serde(default)]
    pub loss: LossConfig,
    #[serde(default)]
    pub optimizer: AdamWConfig,
    #[serde(default)]
    pub schedule: OneCycleConfig,
    #[serde(default)]
    pub augment: AugmentConfig,
    #[serde(default, rename = "loop")]
    pub train: LoopConfig,
    #[serde(default)]
    pub eval: EvalConfig,
    #[serde(default)]
    pub semi: SemiConfig,
    /// Named extra evaluations of the final model, each already merged over `[eval]`.
    #[serde(default)]
    pub extra_eval: BTreeMap<String, EvalConfig>,
    #[serde(default)]
    pub table: TableSpec,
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
    grid: Option<toml::Value>,
    scales: Option<toml::Value>,
    variants: Option<toml::Value>,
}

/// `[dataset]`: a synthetic profile generated on first use, or a real dataset's root.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetSpec {
    pub synthetic: Option<Profile>,
    pub scribble: Option<bool>,
    pub sequences: Option<usize>,
    pub scans_per_sequence: Option<usize>,
    pub synth_seed: Option<u64>,
    pub cache: Option<PathBuf>,
    pub root: Option<PathBuf>,
    pub format: Option<DatasetKind>,
    pub train_sequences: Option<Vec<String>>,
    pub val_sequences: Option<Vec<String>>,
    /// 0 or absent: all scans.
    pub max_train_scans: Option<usize>,
    pub max_val_scans: Option<usize>,
    pub max_points: Option<usize>,
}

/// A synthetic dataset and the cache folder it lives in.
#[derive(Debug, Clone, PartialEq)]
pub struct SynthSource {
    pub cfg: SynthConfig,
    pub dir: PathBuf,
}

impl DatasetSpec {
    /// The synthetic dataset, `None` for real data; errors name the key.
    pub fn synth(&self) -> Result<Option<SynthSource>, String> {
        let Some(profile) = self.synthetic else { return Ok(None) };
        if self.root.is_some() {
            return Err("dataset.root: not allowed with dataset.synthetic (give one of them)".into());
        }
        if self.format.is_some() {
            return Err(
                "dataset.format: not allowed with dataset.synthetic (scribble = true selects scribblekitti)"
                    .into(),
            );
        }
        let cfg = SynthConfig {
            profile,
            sequences: self.sequences.unwrap_or(6),
            scans_per_sequence: self.scans_per_sequence.unwrap_or(40),
            seed: self.synth_seed.unwrap_or(0),
            scribble: self.scribble.unwrap_or(false),
            first_sequence: 0,
        };
        cfg.validate().map_err(|e| format!("dataset: {e}"))?;
        let name = format!(
            "{}-{}x{}-s{}{}",
            profile.name(),
            cfg.sequences,
            cfg.scans_per_sequence,
            cfg.seed,
            if cfg.scribble { "-scribble" } else { "" }
        );
        let dir = self.cache.clone().unwrap_or_else(|| PathBuf::from("data/synth")).join(name);
        Ok(Some(SynthSource { cfg, dir }))
    }

    /// frnet's `[data]` of this dataset.
    pub fn data_config(&self) -> Result<DataConfig, String> {
        let nonzero = |n: Option<usize>| n.filter(|&n| n > 0);
        let (dataset, root, train, val) = match self.synth()? {
            Some(s) => {
                let kind =
                    if s.cfg.scribble { DatasetKind::ScribbleKitti } else { DatasetKind::SemanticKitti };
                let all: Vec<String> = s.cfg.sequence_ids().map(|i| format!("{i:02}")).collect();
                let (train, val) = match all.split_last() {
                    Some((last, rest)) if !rest.is_empty() => (rest.to_vec(), vec![last.clone()]),
                    _ => (all.clone(), all.clone()),
                };
                (kind, s.dir, Some(train), Some(val))
            }
            None => {
                for (key, set) in [
                    ("scribble", self.scribble.is_some()),
                    ("sequences", self.sequences.is_some()),
                    ("scans_per_sequence", self.scans_per_sequence.is_some()),
                    ("synth_seed", self.synth_seed.is_some()),
                    ("cache", self.cache.is_some()),
                ] {
                    if set {
                        return Err(format!(
                            "dataset.{key}: a synthetic-dataset key, not allowed with dataset.root"
                        ));
                    }
                }
                let root = self.root.clone().ok_or(
                    "dataset: needs `synthetic = \"kitti64\"` (or nuscenes32, poss40) or `root` and `format`",
                )?;
                let kind = self.format.ok_or(
                    "dataset.format: required with dataset.root (semantickitti, scribblekitti, semanticposs or nuscenes)",
                )?;
                (kind, root, None, None)
            }
        };
        Ok(DataConfig {
            dataset,
            root,
            train_sequences: self.train_sequences.clone().or(train),
            val_sequences: self.val_sequences.clone().or(val),
            max_train_scans: nonzero(self.max_train_scans),
            max_val_scans: nonzero(self.max_val_scans),
            max_points: self.max_points,
        })
    }

    /// `synthetic kitti64 6x40` / `semantickitti /data/kitti`.
    pub fn summary(&self) -> String {
        match self.synth() {
            Ok(Some(s)) => format!(
                "synthetic {} {}x{}{}",
                s.cfg.profile,
                s.cfg.sequences,
                s.cfg.scans_per_sequence,
                if s.cfg.scribble { " scribble" } else { "" }
            ),
            _ => format!(
                "{} {}",
                self.format.map_or("?", |k| k.name()),
                self.root.as_ref().map_or("?".into(), |r| r.display().to_string())
            ),
        }
    }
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
