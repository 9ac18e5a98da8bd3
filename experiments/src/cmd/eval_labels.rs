//! `experiments eval-labels --pred DIR --gt DIR`: scores prediction `.label` files against ground
//! truth, as semantic-kitti-api's `evaluate_semantics.py` does (datasets.md §1.3), and prints both
//! mean-IoU conventions (SK-API over all classes, mmdet3d over present ones; §1.4).
//!
//! Both sides hold raw ids (uint32, low 16 bits semantic) and go through the dataset's label map
//! to training ids; a prediction of an ignored or unknown raw id counts as a false negative.
//! Exit codes: 0 all files scored; 1 some files failed (each printed, then a summary; the
//! figures cover the scored files); 2 nothing could be scored, or a usage / folder error.

use std::collections::{BTreeMap, BTreeSet};
use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::ValueEnum;
use frnet::data::{io, DatasetKind, LabelMap};
use frnet::metrics::{ConfusionMatrix, SegReport};
use rayon::prelude::*;
use serde_json::json;

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum Dataset {
    Semantickitti,
    Semanticposs,
    /// Evaluated on SemanticKITTI's full labels with its map (datasets.md §4).
    Scribblekitti,
}

impl Dataset {
    fn kind(self) -> DatasetKind {
        match self {
            Dataset::Semantickitti => DatasetKind::SemanticKitti,
            Dataset::Semanticposs => DatasetKind::SemanticPoss,
            Dataset::Scribblekitti => DatasetKind::ScribbleKitti,
        }
    }
}

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Predictions: a folder of `NNNNNN.label`, or a KITTI-layout root with
    /// `sequences/SS/predictions/NNNNNN.label` (raw ids, as SK-API submissions).
    #[arg(long)]
    pred: PathBuf,
    /// Ground truth: a folder of `NNNNNN.label`, or a KITTI-layout root with
    /// `sequences/SS/labels/NNNNNN.label`. In the KITTI layout only the sequences that have
    /// predictions are scored.
    #[arg(long)]
    gt: PathBuf,
    /// Label map of both sides.
    #[arg(long, value_enum, default_value = "semantickitti")]
    dataset: Dataset,
    /// Print one JSON object instead of the text report.
    #[arg(long)]
    json: bool,
}

/// How a folder holds its `.label` files.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Layout {
    Flat,
    Kitti,
}

impl Layout {
    fn describe(self) -> &'static str {
        match self {
            Layout::Flat => "a flat folder of .label files",
            Layout::Kitti => "a KITTI-layout root (sequences/SS/...)",
        }
    }
}

/// `(sequence, frame)`; the sequence is "" in a flat folder.
type Key = (String, String);

/// The `.label` files of one side, by key.
struct Listing {
    layout: Layout,
    files: BTreeMap<Key, PathBuf>,
}

/// The `*.label` files directly in `dir`, by file stem.
fn label_files(dir: &Path) -> Result<Vec<(String, PathBuf)>> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir).with_context(|| format!("reading {}", dir.display()))? {
        let path = entry.with_context(|| format!("reading {}", dir.display()))?.path();
        if path.extension().is_some_and(|e| e == "label") && path.is_file() {
            if let Some(stem) = path.file_stem().and_then(|s| s.to_str()) {
                out.push((stem.to_string(), path.clone()));
            }
        }
    }
    Ok(out)
}

/// Lists `dir` as a KITTI-layout root (`sequences/SS/<sub>/*.label`, when `sequences/` exists)
/// or as a flat folder. An empty listing is an error naming the folder.
fn list(flag: &str, dir: &Path, sub: &str) -> Result<Listing> {
    if !dir.is_dir() {
        bail!("{flag} {}: folder not found", dir.display());
    }
    let seqs = dir.join("sequences");
    let mut files = BTreeMap::new();
    if seqs.is_dir() {
        for entry in std::fs::read_dir(&seqs).with_context(|| format!("reading {}", seqs.display()))? {
            let seq_dir = entry.with_context(|| format!("reading {}", seqs.display()))?.path();
            let (Some(seq), true) =
                (seq_dir.file_name().and_then(|s| s.to_str()), seq_dir.join(sub).is_dir())
            else {
                continue;
            };
            for (frame, path) in label_files(&seq_dir.join(sub))? {
                files.insert((seq.to_string(), frame), path);
            }
        }
        if files.is_empty() {
            bail!("{flag} {}: no sequences/SS/{sub}/*.label files", dir.display());
        }
        return Ok(Listing { layout: Layout::Kitti, files });
    }
    for (frame, path) in label_files(dir)? {
        files.insert((String::new(), frame), path);
    }
    if files.is_empty() {
        bail!(
            "{flag} {}: no .label files (expected NNNNNN.label, or a KITTI-layout root with sequences/SS/{sub}/)",
            dir.display()
        );
    }
    Ok(Listing { layout: Layout::Flat, files })
}

/// What to do with each key: score a pair, or report a file without its counterpart.
enum Job {
    Pair { pred: PathBuf, gt: PathBuf },
    Unmatched(String),
}

/// Pairs the two listings by (sequence, frame). In the KITTI layout, ground-truth sequences
/// without any prediction are not scored.
fn plan(pred: Listing, gt: Listing, args: &Args) -> Result<Vec<Job>> {
    if pred.layout != gt.layout {
        bail!(
            "--pred {} is {} but --gt {} is {}; give both in the same layout (e.g. both \
             sequences/SS/predictions and sequences/SS/labels folders)",
            args.pred.display(),
            pred.layout.describe(),
            args.gt.display(),
            gt.layout.describe()
        );
    }
    let pred_seqs: BTreeSet<&String> = pred.files.keys().map(|(s, _)| s).collect();
    let mut gt_files: BTreeMap<Key, PathBuf> =
        gt.files.into_iter().filter(|((s, _), _)| pred_seqs.contains(s)).collect();
    let mut jobs = Vec::new();
    for (key, p) in pred.files {
        match gt_files.remove(&key) {
            Some(g) => jobs.push(Job::Pair { pred: p, gt: g }),
            None => jobs.push(Job::Unmatched(format!(
                "{}: prediction without ground truth (no {} in --gt)",
                p.display(),
                describe_key(&key)
            ))),
        }
    }
    for (key, g) in gt_files {
        jobs.push(Job::Unmatched(format!(
            "{}: ground truth without prediction (no {} in --pred)",
            g.display(),
            describe_key(&key)
        )));
    }
    Ok(jobs)
}

fn describe_key((seq, frame): &Key) -> String {
    if seq.is_empty() {
        format!("{frame}.label")
    } else {
        format!("sequence {seq} frame {frame}")
    }
}

/// Reads a `.label` file's semantic raw ids (low 16 bits) as training ids.
fn read_train_ids(path: &Path, map: &LabelMap) -> Result<Vec<u32>> {
    Ok(io::read_u32s(path)?.iter().map(|&v| map.to_train(v & 0xFFFF)).collect())
}

/// Scores one pair into its own matrix.
fn score(pred: &Path, gt: &Path, map: &LabelMap) -> Result<ConfusionMatrix> {
    let (p, g) = (read_train_ids(pred, map)?, read_train_ids(gt, map)?);
    if p.len() != g.len() {
        bail!("{}: {} labels but its ground truth {} has {}", pred.display(), p.len(), gt.display(), g.len());
    }
    let mut m = ConfusionMatrix::new(map.num_classes());
    m.update(&g, &p).with_context(|| pred.display().to_string())?;
    Ok(m)
}

pub fn run(args: Args) -> Result<()> {
    let kind = args.dataset.kind();
    let map = kind.label_map();
    let pred = list("--pred", &args.pred, "predictions")?;
    let gt = list("--gt", &args.gt, "labels")?;
    let jobs = plan(pred, gt, &args)?;
    let total = jobs.len();
    let results: Vec<Result<ConfusionMatrix, String>> = jobs
        .into_par_iter()
        .map(|job| match job {
            Job::Pair { pred, gt } => score(&pred, &gt, map).map_err(|e| format!("{e:#}")),
            Job::Unmatched(msg) => Err(msg),
        })
        .collect();
    let mut matrix = ConfusionMatrix::new(map.num_classes());
    let mut failures = Vec::new();
    for r in results {
        match r {
            Ok(m) => matrix.merge(&m)?,
            Err(e) => failures.push(e),
        }
    }
    let scored = total - failures.len();
    if scored == 0 {
        match failures.as_slice() {
            [one] => bail!("{one}"),
            [first, ..] => bail!("none of {total} files could be scored; the first: {first}"),
            [] => bail!("no files to score"),
        }
    }
    let names = map.class_names();
    let report = matrix.report(&names);
    for f in &failures {
        eprintln!("error: {f}");
    }
    if args.json {
        println!("{}", to_json(&report, &matrix, kind, scored, failures.len())?);
    } else {
        let files = if scored == 1 { "file" } else { "files" };
        println!("scored {scored} {files} ({}), {} points", kind.name(), report.points);
        print!("{}", report.to_table());
    }
    if !failures.is_empty() {
        eprintln!(
            "error: {} of {total} files failed and were left out; the figures cover the {scored} scored",
            failures.len()
        );
        // Exit code 1: finished with counted failures (main maps errors to 2).
        let _ = std::io::stdout().flush();
        std::process::exit(1);
    }
    Ok(())
}

fn to_json(
    report: &SegReport,
    matrix: &ConfusionMatrix,
    kind: DatasetKind,
    files: usize,
    failed: usize,
) -> Result<serde_json::Value> {
    let mut v = serde_json::to_value(report)?;
    let extra = json!({
        "dataset": kind.name(),
        "files": files,
        "files_failed": failed,
        "confusion": matrix.rows(),
    });
    if let (Some(obj), serde_json::Value::Object(add)) = (v.as_object_mut(), extra) {
        obj.extend(add);
    }
    Ok(v)
}
