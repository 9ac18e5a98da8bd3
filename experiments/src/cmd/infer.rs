//! `experiments infer --checkpoint DIR --input FILE_OR_DIR --out FILE_OR_DIR`: predicts scans
//! with a trained model (the test pipeline of design §6, as `eval` runs it) and writes one raw-id
//! label per input point: uint32 `.label` (SemanticKITTI layout, `learning_map_inv`) or, for
//! nuScenes, the devkit's uint8 result encoding (class index 1..=16).
//!
//! Inputs: one point file (`--out` is the label file), a folder of `*.bin` (`--out/NAME.label`,
//! names mirrored), or a KITTI-layout root with `sequences/SS/velodyne/` (written as
//! `--out/sequences/SS/predictions/NNNNNN.label`, the SK-API submission layout). `--ply` adds a
//! PLY coloured by predicted class beside each label file. Exit codes: 0 all written; 1 some
//! files failed (each printed, then a summary); 2 none could be predicted, or a usage error.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use frnet::data::{
    load_scan, prediction_path, write_predictions_kitti, write_predictions_nuscenes, DatasetKind,
};
use frnet::ply::write_ply_colored;
use serde::Serialize;
use serde_json::json;

use super::eval::{ModelArgs, ModelPlan};
use super::params::Dataset;
use crate::progress;

#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(flatten)]
    model: ModelArgs,
    /// A point file (`.bin`, nuScenes `.pcd.bin`), a folder of them, or a KITTI-layout root
    /// (`sequences/SS/velodyne/*.bin`).
    #[arg(long)]
    input: PathBuf,
    /// The label file for one input file; otherwise the output folder.
    #[arg(long)]
    out: PathBuf,
    /// Benchmark of the scans (reader, label map, RangeInterpolation grid); default the dataset
    /// the checkpoint's run validated on, else guessed from the first file's name: `.pcd.bin`
    /// is nuScenes, anything else SemanticKITTI.
    #[arg(long, value_enum)]
    dataset: Option<Dataset>,
    /// Also write `NAME.ply` beside each label file, coloured by predicted class.
    #[arg(long)]
    ply: bool,
    /// Print one JSON object instead of the summary line.
    #[arg(long)]
    json: bool,
}

/// How `--input` holds its scans.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Layout {
    File,
    Flat,
    Kitti,
}

/// One scan to predict and where its outputs go.
struct Job {
    input: PathBuf,
    labels: PathBuf,
    ply: Option<PathBuf>,
}

/// What was written for one scan.
#[derive(Debug, Serialize)]
struct Written {
    input: String,
    labels: String,
    ply: Option<String>,
    points: usize,
}

/// A point file's name without `.pcd.bin` / `.bin`.
fn scan_stem(path: &Path) -> String {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let lower = name.to_ascii_lowercase();
    for ext in [".pcd.bin", ".bin"] {
        if lower.ends_with(ext) {
            return name[..name.len() - ext.len()].to_string();
        }
    }
    name
}

/// The `*.bin` files directly in `dir`, sorted by name.
fn bin_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir).with_context(|| format!("reading {}", dir.display()))? {
        let path = entry.with_context(|| format!("reading {}", dir.display()))?.path();
        if path.is_file() && path.extension().is_some_and(|e| e.eq_ignore_ascii_case("bin")) {
            out.push(path);
        }
    }
    out.sort();
    Ok(out)
}

/// The scans of `--input` and their output paths.
fn plan_jobs(args: &Args) -> Result<(Layout, Vec<Job>)> {
    let with_ply = |labels: PathBuf| {
        let ply = args.ply.then(|| labels.with_extension("ply"));
        (labels, ply)
    };
    let input = &args.input;
    if input.is_file() {
        if args.out.is_dir() {
            bail!(
                "--out {} is a folder; for one input file --out names the label file to write",
                args.out.display()
            );
        }
        let (labels, ply) = with_ply(args.out.clone());
        return Ok((Layout::File, vec![Job { input: input.clone(), labels, ply }]));
    }
    if !input.is_dir() {
        bail!("--input {}: no such file or folder", input.display());
    }
    let sequences = input.join("sequences");
    if sequences.is_dir() {
        let mut seqs: Vec<(String, PathBuf)> = Vec::new();
        for entry in
            std::fs::read_dir(&sequences).with_context(|| format!("reading {}", sequences.display()))?
        {
            let dir = entry.with_context(|| format!("reading {}", sequences.display()))?.path();
            if let (Some(name), true) =
                (dir.file_name().and_then(|n| n.to_str()), dir.join("velodyne").is_dir())
            {
                seqs.push((name.to_string(), dir.join("velodyne")));
            }
        }
        seqs.sort();
        let mut jobs = Vec::new();
        for (seq, velodyne) in seqs {
            for file in bin_files(&velodyne)? {
                let (labels, ply) = with_ply(prediction_path(&args.out, &seq, &scan_stem(&file)));
                jobs.push(Job { input: file, labels, ply });
            }
        }
        if jobs.is_empty() {
            bail!("--input {}: no sequences/SS/velodyne/*.bin scans", input.display());
        }
        return Ok((Layout::Kitti, jobs));
    }
    let jobs: Vec<Job> = bin_files(input)?
        .into_iter()
        .map(|file| {
            let (labels, ply) = with_ply(args.out.join(format!("{}.label", scan_stem(&file))));
            Job { input: file, labels, ply }
        })
        .collect();
    if jobs.is_empty() {
        bail!(
            "--input {}: no .bin scans (expected a point file, a folder of .bin files, or a KITTI-layout \
             root with sequences/SS/velodyne/)",
            input.display()
        );
    }
    Ok((Layout::Flat, jobs))
}

/// Predicts one scan and writes its label file (and PLY); returns the point count.
fn predict_one(plan: &ModelPlan, predictor: &frnet::eval::Predictor, job: &Job, index: u64) -> Result<usize> {
    let kind = plan.kind;
    let map = kind.label_map();
    let scan = load_scan(kind, &job.input, None)?;
    let pred =
        predictor.predict(&scan, index).map_err(|e| anyhow::anyhow!("{}: {e}", job.input.display()))?;
    // The Predictor drops RangeInterpolation's created points; a label file must hold exactly one
    // label per input point, so anything else is refused rather than written misaligned.
    if pred.labels.len() != scan.len() {
        bail!(
            "{}: {} predictions for {} input points (created points not dropped?)",
            job.input.display(),
            pred.labels.len(),
            scan.len()
        );
    }
    match kind {
        DatasetKind::NuScenes => write_predictions_nuscenes(&job.labels, &pred.labels, map)?,
        _ => write_predictions_kitti(&job.labels, &pred.labels, map)?,
    }
    if let Some(ply) = &job.ply {
        let xyz: Vec<[f32; 3]> = scan.xyzi.iter().map(|p| [p[0], p[1], p[2]]).collect();
        let rgb: Vec<[u8; 3]> = pred.labels.iter().map(|&l| map.color_rgb(l)).collect();
        write_ply_colored(ply, &xyz, &rgb)?;
    }
    Ok(scan.len())
}

pub fn run(args: Args, quiet: bool) -> Result<()> {
    let (layout, jobs) = plan_jobs(&args)?;
    let plan =
        args.model.plan(args.dataset.map(Dataset::kind), || DatasetKind::guess_from_path(&jobs[0].input))?;
    let kind = plan.kind;
    if layout != Layout::File {
        // A bad output path fails before the first prediction.
        std::fs::create_dir_all(&args.out)
            .with_context(|| format!("creating --out {}", args.out.display()))?;
    }
    let predictor = plan.predictor();
    let start = Instant::now();
    let bar = progress::bar(jobs.len() as u64, "infer", quiet);
    let mut written = Vec::new();
    let mut failures = Vec::new();
    for (i, job) in jobs.iter().enumerate() {
        match predict_one(&plan, &predictor, job, i as u64) {
            Ok(points) => written.push(Written {
                input: job.input.display().to_string(),
                labels: job.labels.display().to_string(),
                ply: job.ply.as_ref().map(|p| p.display().to_string()),
                points,
            }),
            Err(e) => failures.push(format!("{e:#}")),
        }
        bar.set_position(i as u64 + 1);
    }
    bar.finish_and_clear();
    let seconds = start.elapsed().as_secs_f64();
    let total = jobs.len();
    if written.is_empty() {
        match failures.as_slice() {
            [one] => bail!("{one}"),
            [first, ..] => bail!("none of {total} scans could be predicted; the first: {first}"),
            [] => bail!("no scans to predict"),
        }
    }
    for f in &failures {
        eprintln!("error: {f}");
    }
    let points: usize = written.iter().map(|w| w.points).sum();
    if args.json {
        let v = json!({
            "checkpoint": plan.checkpoint.display().to_string(),
            "dataset": kind.name(),
            "files": written.len(),
            "files_failed": failures.len(),
            "points": points,
            "seconds": seconds,
            "tta": plan.eval.tta,
            "range_interp": plan.interp.is_some(),
            "outputs": written,
        });
        println!("{v}");
    } else {
        let files = if written.len() == 1 { "label file" } else { "label files" };
        let into = match layout {
            Layout::File => written[0].labels.clone(),
            Layout::Flat => args.out.display().to_string(),
            Layout::Kitti => format!("{} (sequences/SS/predictions/)", args.out.display()),
        };
        let ply = if args.ply { " and PLY" } else { "" };
        println!(
            "wrote {} {files}{ply} ({}, {points} points) to {into} in {seconds:.1} s; {}",
            written.len(),
            kind.name(),
            plan.describe_options()
        );
    }
    if !failures.is_empty() {
        eprintln!(
            "error: {} of {total} scans failed and were left out; {} written",
            failures.len(),
            written.len()
        );
        // Exit code 1: finished with counted failures (main maps errors to 2).
        let _ = std::io::stdout().flush();
        std::process::exit(1);
    }
    Ok(())
}
