//! `experiments eval --checkpoint DIR --data ROOT`: scores a trained model on a labelled split
//! the authors' way (design §6): test-time RangeInterpolation, the network, predictions of the
//! created points dropped, optional TTA; per-pixel models label points by KNN and also get the
//! 2D and nearest-pixel scores of the paper's Fig. 2. Both mIoU conventions are printed.
//!
//! Also holds the flags `eval` and `infer` share ([`ModelArgs`]) and the plan they build from
//! them ([`ModelPlan`]): the loaded checkpoint, checked against the dataset, and the evaluation
//! options a [`Predictor`] runs with.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use candle_core::Device;
use frnet::data::{read_nuscenes_list, DatasetKind, ScanRef, Split};
use frnet::eval::robustness::Baseline;
use frnet::eval::{evaluate, load_model, EvalReport, LoadedModel, Predictor};
use frnet::knn::{KnnConfig, KnnError};
use frnet::metrics::{ConfusionMatrix, SegReport};
use frnet::train::{test_interp, BudgetAt, DataConfig, EvalConfig, ScanSet};
use mixing::RangeInterp;
use serde_json::{json, Value};

use super::params::Dataset;
use super::{require_positive, robustness};
use crate::progress;

/// The model and how it predicts: flags shared by `eval` and `infer`.
#[derive(Debug, clap::Args)]
pub struct ModelArgs {
    /// Checkpoint directory (`config.json`, `model.safetensors`, `state.json`), as training
    /// writes under `checkpoints/{last,best}`.
    #[arg(long)]
    pub checkpoint: PathBuf,
    /// Test-time augmentation (Tab. 4 "TTA"): 4 flipped views, each randomly rotated, scaled
    /// and shifted; their per-point softmax is averaged.
    #[arg(long)]
    pub tta: bool,
    /// Switch off test-time RangeInterpolation (Tab. 4 "RI"). By default the checkpoint's own
    /// (the window and grid its run validated with, none if it validated without), else the
    /// dataset's (the authors' 1×3).
    #[arg(long)]
    pub no_interp: bool,
    /// Use the dataset's default RangeInterpolation (the authors' 1×3 on its grid) instead of
    /// the one the checkpoint records.
    #[arg(long, conflicts_with = "no_interp")]
    pub dataset_interp: bool,
    /// KNN post-processing of per-pixel models: side S of the search window (odd; RangeNet++ 5).
    #[arg(long, value_name = "S")]
    pub knn_search: Option<usize>,
    /// KNN: neighbours that vote, 1..=S² (RangeNet++ 5).
    #[arg(long, value_name = "K")]
    pub knn_k: Option<usize>,
    /// KNN: standard deviation of the Gaussian in pixels (RangeNet++ 1.0).
    #[arg(long, value_name = "F")]
    pub knn_sigma: Option<f32>,
    /// KNN: largest weighted range difference of a voter in metres, 0 disables (RangeNet++ 1.0).
    #[arg(long, value_name = "F")]
    pub knn_cutoff: Option<f32>,
    /// Seed of the TTA views' random rotation, scale and translation (and of `eval --max-points`).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

/// A checkpoint ready to predict `kind`'s scans.
pub struct ModelPlan {
    pub checkpoint: PathBuf,
    pub kind: DatasetKind,
    pub loaded: LoadedModel,
    pub eval: EvalConfig,
    pub interp: Option<RangeInterp>,
}

impl ModelArgs {
    /// The KNN settings: RangeNet++'s defaults with the given flags, validated.
    fn knn(&self) -> Result<KnnConfig> {
        let d = KnnConfig::default();
        let knn = KnnConfig {
            search: self.knn_search.unwrap_or(d.search),
            k: self.knn_k.unwrap_or(d.k),
            sigma: self.knn_sigma.unwrap_or(d.sigma),
            cutoff: self.knn_cutoff.unwrap_or(d.cutoff),
        };
        match knn.validate() {
            Ok(()) => Ok(knn),
            Err(KnnError::Config { field, value, reason }) => {
                bail!("invalid --knn-{field} {value}: {reason}")
            }
            Err(e) => bail!("{e}"),
        }
    }

    /// Validates the flags, then loads the checkpoint and checks it against the dataset: `given`
    /// (`--dataset`), else the one the checkpoint records, else `guess()`.
    pub fn plan(&self, given: Option<DatasetKind>, guess: impl FnOnce() -> DatasetKind) -> Result<ModelPlan> {
        let eval = EvalConfig { tta: self.tta, knn: self.knn()?, seed: self.seed, ..Default::default() };
        let loaded = load_model(&self.checkpoint, &Device::Cpu)?;
        let spec = loaded.meta.eval.clone();
        let kind = given.or(spec.as_ref().map(|s| s.dataset)).unwrap_or_else(guess);
        let names: Vec<String> = kind.label_map().class_names().iter().map(|n| n.to_string()).collect();
        if let Some(s) = spec.as_ref().filter(|s| s.classes != names) {
            bail!(
                "checkpoint {}: its run validated on {} ({} classes), but --dataset {} has another class map ({} classes)",
                self.checkpoint.display(),
                s.dataset.name(),
                s.classes.len(),
                kind.name(),
                kind.label_map().num_classes()
            );
        }
        let map = kind.label_map();
        let cfg = &loaded.cfg;
        if cfg.num_classes != map.num_classes() + 1 || cfg.ignore_index != map.ignore_index() {
            bail!(
                "checkpoint {}: the model has {} logits with ignore id {}, but --dataset {} needs {} \
                 ({} classes + ignore) with ignore id {}",
                self.checkpoint.display(),
                cfg.num_classes,
                cfg.ignore_index,
                kind.name(),
                map.num_classes() + 1,
                map.num_classes(),
                map.ignore_index()
            );
        }
        let interp = match (&spec, self.no_interp, self.dataset_interp) {
            (_, true, _) => None,
            (Some(s), false, false) if s.dataset == kind => s.interp.clone(),
            _ => Some(test_interp(kind, cfg.ignore_index)),
        };
        // `loaded.model` runs on detached weights (`frnet::model::inference_model`): over the
        // variables every forward would keep its graph alive (15.9 GB for the paper model).
        Ok(ModelPlan { checkpoint: self.checkpoint.clone(), kind, loaded, eval, interp })
    }
}

impl ModelPlan {
    pub fn predictor(&self) -> Predictor<'_> {
        Predictor {
            model: &self.loaded.model,
            eval: self.eval,
            interp: self.interp.clone(),
            device: Device::Cpu,
        }
    }

    /// Where the point-wise labels come from, as a short key for JSON.
    pub fn labels_from(&self) -> &'static str {
        match (self.loaded.cfg.predicts_pixels(), self.eval.tta) {
            (false, _) => "main_head",
            (true, false) => "knn",
            (true, true) => "own_pixel_tta",
        }
    }

    /// The same in words, for the heading of the point-wise table.
    fn describe_labels(&self) -> String {
        let k = self.eval.knn;
        match self.labels_from() {
            "main_head" => "main head (point-wise)".to_string(),
            "knn" => format!(
                "KNN post-processing of the per-pixel head (search {}, k {}, sigma {}, cutoff {})",
                k.search, k.k, k.sigma, k.cutoff
            ),
            _ => "each point's own pixel of the per-pixel head, softmax averaged over the 4 TTA views \
                  (no KNN with TTA)"
                .to_string(),
        }
    }

    /// `TTA on, RangeInterpolation on`.
    pub fn describe_options(&self) -> String {
        let on = |b: bool| if b { "on" } else { "off" };
        format!("TTA {}, RangeInterpolation {}", on(self.eval.tta), on(self.interp.is_some()))
    }
}

#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(flatten)]
    model: ModelArgs,
    /// Dataset root: a KITTI-layout folder (`sequences/SS/{velodyne,labels}`), or for nuScenes a
    /// scan list file (`frnet::data::nuscenes_list` format) whose scans all have labels.
    #[arg(long)]
    data: PathBuf,
    /// Benchmark: label map, sensor and RangeInterpolation grid; default the dataset the
    /// checkpoint's run validated on (semantickitti for checkpoints that do not say).
    #[arg(long, value_enum)]
    dataset: Option<Dataset>,
    /// Comma-separated sequences to score (KITTI layout); default the dataset's val split
    /// (SemanticKITTI 08, SemanticPOSS 02). A synthetic benchmark has 00, 01, …
    #[arg(long, value_delimiter = ',', value_name = "SS,..")]
    sequences: Option<Vec<String>>,
    /// Score at most N scans, evenly spaced over the split.
    #[arg(long, value_name = "N")]
    max_scans: Option<usize>,
    /// Score at most N random points of each scan (drawn with --seed), e.g. the training budget
    /// `dataset.max_points`, to see a model at the density it trained on; default the full scans.
    #[arg(long, value_name = "N")]
    max_points: Option<usize>,
    /// Where --max-points cuts a scan: before test-time RangeInterpolation (`input`) or after
    /// it (`output`, as `dataset.max_points_at = "output"` trains).
    #[arg(long, value_enum, value_name = "AT", default_value = "input")]
    max_points_at: At,
    /// Also score every `<corruption>/<level>` folder of this Robo3D benchmark (`experiments
    /// corrupt`'s output) and print per-level mIoU, CE, RR, mCE and mRR; `--data` is the clean split.
    #[arg(long, value_name = "ROOT_C")]
    robustness: Option<PathBuf>,
    /// Print one JSON object instead of the tables.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum At {
    Input,
    Output,
}

/// Every `len / max`-th ref, as `ScanSet::open` spaces `max_val_scans`.
pub(crate) fn evenly_spaced(refs: Vec<ScanRef>, max: Option<usize>) -> Vec<ScanRef> {
    match max.filter(|&m| m < refs.len()) {
        Some(m) => (0..m).map(|i| refs[i * refs.len() / m].clone()).collect(),
        None => refs,
    }
}

/// The scans to score, all with labels.
fn scan_set(args: &Args, kind: DatasetKind) -> Result<ScanSet> {
    let set = if kind == DatasetKind::NuScenes {
        if args.sequences.is_some() {
            bail!("--sequences applies to the KITTI layout; for nuScenes, --data is a scan list file");
        }
        if !args.data.is_file() {
            bail!(
                "--data {}: --dataset nuscenes needs a scan list file (POINTS LABELS per line), not a folder",
                args.data.display()
            );
        }
        let refs = read_nuscenes_list(&args.data)?;
        ScanSet::from_refs(kind, evenly_spaced(refs, args.max_scans))
    } else {
        if !args.data.is_dir() {
            bail!("--data {}: folder not found", args.data.display());
        }
        if let Some(bad) = args.sequences.iter().flatten().find(|s| s.trim().is_empty()) {
            bail!("--sequences: empty sequence name in the list ({bad:?})");
        }
        let cfg = DataConfig {
            dataset: kind,
            root: args.data.clone(),
            train_sequences: None,
            val_sequences: args.sequences.clone(),
            max_train_scans: None,
            max_val_scans: args.max_scans,
            max_points: None,
        };
        ScanSet::open(&cfg, Split::Val)?
    };
    if set.is_empty() {
        bail!("--data {}: no scans to evaluate", args.data.display());
    }
    if let Some(r) = set.refs.iter().find(|r| r.labels.is_none()) {
        bail!(
            "{}: no ground-truth labels for this scan ({}); eval scores against labels — \
             `experiments infer` predicts without them",
            r.points.display(),
            expected_labels(kind, r)
        );
    }
    Ok(set)
}

/// Where the labels of `r` would have been.
fn expected_labels(kind: DatasetKind, r: &ScanRef) -> String {
    let dir = kind.label_dir(Split::Val);
    match r.points.parent().and_then(Path::parent) {
        Some(seq) if kind != DatasetKind::NuScenes => {
            format!("expected {}", seq.join(dir).join(format!("{}.label", r.frame)).display())
        }
        _ => "the scan list gives none".to_string(),
    }
}

pub fn run(args: Args, quiet: bool) -> Result<()> {
    if let Some(n) = args.max_scans {
        require_positive("--max-scans", n)?;
    }
    if let Some(n) = args.max_points {
        require_positive("--max-points", n)?;
    }
    if args.max_points_at == At::Output && args.max_points.is_none() {
        bail!("--max-points-at output: needs --max-points N (the budget it places)");
    }
    let mut plan = args.model.plan(args.dataset.map(Dataset::kind), || DatasetKind::SemanticKitti)?;
    // Validation's own mechanism (`eval.max_points`, `eval.max_points_at`), drawn with --seed.
    plan.eval.max_points = args.max_points;
    plan.eval.max_points_at = match args.max_points_at {
        At::Input => BudgetAt::Input,
        At::Output => BudgetAt::Output,
    };
    let kind = plan.kind;
    let set = scan_set(&args, kind)?;
    let bar = progress::bar(set.len() as u64, "eval", quiet);
    let report = evaluate(&plan.predictor(), &set, |done| bar.set_position(done as u64))
        .with_context(|| format!("evaluating {}", plan.checkpoint.display()))?;
    bar.finish_and_clear();
    let map = kind.label_map();
    let names = map.class_names();
    if let Some(root) = &args.robustness {
        let predictor = plan.predictor();
        let levels = robustness::evaluate_levels(&predictor, kind, root, args.max_scans, quiet)?;
        let clean = 100.0 * report.points.report(&names).miou_sk_api;
        let set = robustness::robo3d_set(kind);
        if args.json {
            let mut v = to_json(&plan, &report, &names)?;
            v["robustness"] = robustness::to_json(set, clean, &levels);
            println!("{v}");
        } else {
            println!(
                "{} with {} (step {}); {}",
                Baseline::minkunet18(set).name,
                plan.checkpoint.display(),
                plan.loaded.meta.step,
                plan.describe_options()
            );
            robustness::print_table(set, clean, &levels);
        }
        return Ok(());
    }
    if args.json {
        println!("{}", to_json(&plan, &report, &names)?);
        return Ok(());
    }
    let sequences: Vec<&str> = {
        let mut s: Vec<&str> =
            set.refs.iter().map(|r| r.sequence.as_str()).filter(|s| !s.is_empty()).collect();
        s.dedup();
        s
    };
    let from =
        if sequences.is_empty() { String::new() } else { format!(", sequences {}", sequences.join(",")) };
    let after = if args.max_points_at == At::Output { " after test-time RI" } else { "" };
    let density = args.max_points.map(|n| format!(", at most {n} points each{after}")).unwrap_or_default();
    println!(
        "evaluated {} scans ({}{from}{density}) with {} (step {}) in {:.1} s; {}",
        report.scans,
        kind.name(),
        plan.checkpoint.display(),
        plan.loaded.meta.step,
        report.seconds,
        plan.describe_options()
    );
    println!();
    println!("3D point-wise scores; predictions: {}", plan.describe_labels());
    print!("{}", report.points.report(&names).to_table());
    let extra = [
        (
            "2D (range image): each pixel's prediction against its 2D target (counts are pixels)",
            &report.pixels,
        ),
        ("3D, nearest pixel (no KNN): each point takes its own pixel's class", &report.nearest),
    ];
    for (heading, matrix) in extra {
        if let Some(m) = matrix {
            println!();
            println!("{heading}");
            print!("{}", m.report(&names).to_table());
        }
    }
    Ok(())
}

fn report_json(m: &Option<ConfusionMatrix>, names: &[&str]) -> Result<Value> {
    Ok(match m {
        Some(m) => serde_json::to_value::<SegReport>(m.report(names))?,
        None => Value::Null,
    })
}

fn to_json(plan: &ModelPlan, report: &EvalReport, names: &[&str]) -> Result<Value> {
    Ok(json!({
        "checkpoint": plan.checkpoint.display().to_string(),
        "step": plan.loaded.meta.step,
        "dataset": plan.kind.name(),
        "scans": report.scans,
        "max_points": plan.eval.max_points,
        "max_points_at": plan.eval.max_points_at,
        "seconds": report.seconds,
        "tta": plan.eval.tta,
        "range_interp": plan.interp.is_some(),
        "labels_from": plan.labels_from(),
        "knn": if plan.loaded.cfg.predicts_pixels() { serde_json::to_value(plan.eval.knn)? } else { Value::Null },
        "points": serde_json::to_value(report.points.report(names))?,
        "pixels": report_json(&report.pixels, names)?,
        "nearest": report_json(&report.nearest, names)?,
    }))
}
