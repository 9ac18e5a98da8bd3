//! `experiments augment`: apply one augmentation of the `mixing` crate to a real scan (or mix
//! two), or a whole `mixing::Pipeline` (`--pipeline`, see [`pipeline`]), write the result in the
//! input's own format, and optionally draw it (FRNet paper §3.3, Figs. 5–6).
//!
//! Labels are read as raw ids, mapped to training ids for the op (`LabelMap::to_train`) and
//! written back as raw ids (`to_raw`; ignore becomes the dataset's unlabeled id 0), so the
//! output loads wherever a real scan loads. Every output is staged beside its target and
//! renamed into place only once all of them are written: a failure leaves no output file.

mod flags;
mod ops;
mod pipeline;

/// The pipeline TOML reader `augment --pipeline` uses (the fuzz targets call it too).
pub use pipeline::parse_toml as parse_pipeline_toml;

use std::fs;
use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, Context, Result};
use frnet::data::{io, kitti, load_scan, nuscenes, DataResult, DatasetKind, DatasetProfile, LabelMap};
use mixing::Scan;
use serde_json::{json, Value};

use super::{sibling_labels, GridSize};
use crate::render;
use flags::{Op, OpFlags};
use ops::{Outcome, Setup};

#[derive(Debug, clap::Args)]
#[command(
    group(clap::ArgGroup::new("mode").required(true).args(["op", "pipeline"])),
    after_help = "Op flags left out are drawn from --seed; with all of an op's flags given the plan is \
    fixed. --json prints {op, plan, points_in, points_other, points_out, points_added, ...}; its `plan` \
    replays exactly with --plan (with --pipeline: together with the same --pipeline and --other list)."
)]
pub struct Args {
    /// The augmentation (or run a whole pipeline with --pipeline).
    #[arg(long, value_enum)]
    op: Option<Op>,
    /// Run a pipeline instead of one op: a TOML `mixing::PipelineConfig` file (`[[steps]]` tables,
    /// `op = "flip"` ...), or a preset of --dataset, the same as training's with the frnet model:
    /// authors-train, authors-test (FRNet's train / test pipelines; on POSS the KITTI ones on POSS
    /// grids, ignore id and classes), lasermix-view, global (lasermix-view + RangeInterpolation),
    /// none (RangeInterpolation). Its mixer steps draw their second scan from the --other scans
    /// only: scan A is not added to that source. Op flags do not apply; the steps' settings are
    /// the config's.
    #[arg(long, value_name = "FILE.toml|PRESET")]
    pipeline: Option<PathBuf>,
    /// Scan A: a KITTI-layout `.bin` (SemanticKITTI, SemanticPOSS) or a nuScenes `.pcd.bin`.
    #[arg(long, value_name = "A.bin")]
    input: PathBuf,
    /// Labels of A. For `.../velodyne/N.bin`, `.../labels/N.label` is used when it exists.
    #[arg(long, value_name = "A.label")]
    labels: Option<PathBuf>,
    /// Scan B, mixed into A (mixers only; same dataset as A). With --pipeline it may be repeated:
    /// the scans its mixer steps draw from (A itself is not among them).
    #[arg(long, value_name = "B.bin")]
    other: Vec<PathBuf>,
    /// Labels of B: required when A has labels, as mixing needs both or neither. With several
    /// --other, one per --other in the same order (or none, to use the files beside them).
    #[arg(long, value_name = "B.label")]
    other_labels: Vec<PathBuf>,
    /// Do not look for label files beside the scans.
    #[arg(long)]
    no_labels: bool,
    /// File format, label map, sensor FOV and default grids: semantickitti, nuscenes or poss;
    /// guessed from the file name when absent (`.pcd.bin` is nuScenes).
    #[arg(long, value_name = "NAME", value_parser = parse_dataset)]
    dataset: Option<DatasetKind>,
    /// Grid as HxW: frustum_mix's frustum grid (default KITTI 64x512, nuScenes 32x480, POSS
    /// 40x480), range_interp's range grid (64x2048, 32x1920, 40x1920), and the PNG's grid. With
    /// --pipeline only the PNG's grid (the steps' grids are the config's).
    #[arg(long, value_name = "HxW")]
    grid: Option<GridSize>,
    /// Seed of every random choice (ChaCha8); 0 when absent.
    #[arg(long, value_name = "S")]
    seed: Option<u64>,
    /// Replay a plan exactly: a JSON file holding the `plan` of an earlier --json output (or
    /// that whole output). A pipeline's plan needs the same --pipeline and --other list.
    #[arg(long, value_name = "FILE.json")]
    plan: Option<PathBuf>,
    /// Output points, in the input's format.
    #[arg(long, value_name = "OUT.bin")]
    out: PathBuf,
    /// Output labels (raw ids, the input's label format).
    #[arg(long, value_name = "OUT.label")]
    out_labels: Option<PathBuf>,
    /// Draw A and the output as range images: depth and classes before, depth and classes
    /// after, and created points in white (see the README).
    #[arg(long, value_name = "OUT.png")]
    png: Option<PathBuf>,
    /// Print one JSON object instead of the text summary.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    flags: OpFlags,
}

fn parse_dataset(s: &str) -> Result<DatasetKind, String> {
    DatasetKind::from_name(s).ok_or_else(|| "expected semantickitti, nuscenes or poss".to_string())
}

pub fn run(args: Args) -> Result<()> {
    let op = match (args.op, &args.pipeline) {
        (Some(op), None) => op,
        (None, Some(spec)) => return pipeline::run(&args, spec),
        _ => bail!("give exactly one of --op OP and --pipeline FILE.toml"),
    };
    let replay = args.plan.as_deref().map(|p| read_plan(p, op.name(), &format!("--op {op}"))).transpose()?;
    args.flags.check_for(op, replay.is_some())?;
    check_args(&args, op, replay.is_some())?;
    let kind = dataset_kind(&args)?;
    let inputs = load_inputs(&args, kind)?;
    if op == Op::InstanceCopy && inputs.a.semantic.is_none() {
        bail!("--op instance_copy copies points by class and needs --labels and --other-labels");
    }
    let (a, b) = (&inputs.a, inputs.others.first());
    let plan_file = args.plan.as_ref().map(|p| p.display().to_string()).unwrap_or_default();
    let setup = Setup {
        profile: DatasetProfile::of(kind),
        grid: args.grid,
        seed: args.seed.unwrap_or(0),
        replay: replay.as_ref().map(|v| (v, plan_file.as_str())),
    };
    let outcome = ops::execute(op, &args.flags, &setup, a, b)?;
    outcome.scan.validate().with_context(|| format!("{op} produced an invalid scan"))?;
    finish(&args, &inputs, &outcome, None)
}

/// Scan A and the `--other` scans, labels as training ids.
struct Inputs {
    kind: DatasetKind,
    a: Scan,
    others: Vec<Scan>,
}

/// `--dataset`, or the one guessed from `--input`, which every `--other` must share.
fn dataset_kind(args: &Args) -> Result<DatasetKind> {
    let kind = args.dataset.unwrap_or_else(|| DatasetKind::guess_from_path(&args.input));
    if args.dataset.is_none() {
        for other in &args.other {
            let k = DatasetKind::guess_from_path(other);
            if k != kind {
                bail!(
                    "--other {}: looks like a {k} scan but --input is {kind}; give --dataset",
                    other.display()
                );
            }
        }
    }
    Ok(kind)
}

/// Finds the label files and loads A and the `--other` scans.
fn load_inputs(args: &Args, kind: DatasetKind) -> Result<Inputs> {
    let (labels_a, labels_others) = label_files(args, kind)?;
    if args.out_labels.is_some() && labels_a.is_none() {
        bail!("--out-labels: the input has no labels (give --labels)");
    }
    let map = kind.label_map();
    let a = load("scan A", kind, &args.input, labels_a.as_deref(), map)?;
    let one = args.other.len() == 1;
    let others = (args.other.iter().zip(&labels_others).enumerate())
        .map(|(i, (p, l))| {
            let what = if one { "scan B".to_string() } else { format!("other scan {i}") };
            load(&what, kind, p, l.as_deref(), map)
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(Inputs { kind, a, others })
}

/// Writes the outputs and prints the summary, as text or `--json`; `pipeline` names the
/// `--pipeline` run (its JSON `op` is "pipeline") and its steps as text.
fn finish(args: &Args, inputs: &Inputs, o: &Outcome, pipeline: Option<(&str, String)>) -> Result<()> {
    let (kind, a) = (inputs.kind, &inputs.a);
    let written = write_outputs(args, kind, kind.label_map(), a, o)?;
    let out = &o.scan;
    let counts: Vec<usize> = inputs.others.iter().map(Scan::len).collect();
    let op = args.op.map_or("pipeline", Op::name);
    if args.json {
        let mut report = json!({
            "op": op,
            "dataset": kind.name(),
            "plan": o.plan,
            "points_in": a.len(),
            "points_other": if pipeline.is_some() { json!(counts) } else { json!(counts.first()) },
            "points_out": out.len(),
            "points_added": out.created_count(),
            "written": written.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
        });
        if let Some((name, _)) = &pipeline {
            report["pipeline"] = json!(name);
        }
        println!("{report}");
    } else {
        let list = |c: &[usize], sep| c.iter().map(usize::to_string).collect::<Vec<_>>().join(sep);
        let (title, inputs) = match &pipeline {
            Some((name, _)) if counts.is_empty() => (format!("pipeline {name}"), a.len().to_string()),
            Some((name, _)) => {
                (format!("pipeline {name}"), format!("{} (others {})", a.len(), list(&counts, ", ")))
            }
            None => (op.to_string(), list(&[&[a.len()], &counts[..]].concat(), " + ")),
        };
        println!("{title} ({kind}): {inputs} points in, {} out, {} created", out.len(), out.created_count());
        if let Some((_, steps)) = &pipeline {
            println!("steps   {steps}");
        }
        println!("plan    {}", o.plan);
        let names: Vec<String> = written.iter().map(|p| p.display().to_string()).collect();
        println!("wrote   {}", names.join(", "));
    }
    Ok(())
}

/// Checks the flags of an `--op` run that do not depend on the files.
fn check_args(args: &Args, op: Op, replay: bool) -> Result<()> {
    check_common(args, replay)?;
    if replay && args.grid.is_some() && op.plan_has_grid() {
        bail!("--grid cannot be combined with --plan: the {op} plan fixes its grid");
    }
    if op.is_mixer() && args.other.is_empty() {
        bail!("--op {op} mixes two scans: give scan B with --other");
    }
    if op.is_mixer() && args.other.len() > 1 {
        bail!(
            "--op {op} mixes two scans: give one --other, not {} (several are for --pipeline)",
            args.other.len()
        );
    }
    if !op.is_mixer() {
        if let Some(flag) =
            [("--other", !args.other.is_empty()), ("--other-labels", !args.other_labels.is_empty())]
                .into_iter()
                .find_map(|(f, set)| set.then_some(f))
        {
            bail!("{flag} does not apply to --op {op}, which transforms one scan");
        }
    }
    Ok(())
}

/// Checks of both modes that do not depend on the files.
fn check_common(args: &Args, replay: bool) -> Result<()> {
    if replay && args.seed.is_some() {
        bail!("--seed has no effect with --plan, which fixes every random choice");
    }
    if args.no_labels && (args.labels.is_some() || !args.other_labels.is_empty()) {
        bail!("--no-labels conflicts with --labels / --other-labels");
    }
    let outs = [
        ("--out", Some(&args.out)),
        ("--out-labels", args.out_labels.as_ref()),
        ("--png", args.png.as_ref()),
    ];
    for (i, (f, p)) in outs.iter().enumerate() {
        for (g, q) in &outs[i + 1..] {
            if p.is_some() && p == q {
                bail!("{g} names the same file as {f}");
            }
        }
    }
    Ok(())
}

/// Label files of A and of each `--other` scan: given, or found beside KITTI-layout scans; all
/// or none.
fn label_files(args: &Args, kind: DatasetKind) -> Result<(Option<PathBuf>, Vec<Option<PathBuf>>)> {
    let n = args.other.len();
    if args.no_labels {
        return Ok((None, vec![None; n]));
    }
    if !args.other_labels.is_empty() && args.other_labels.len() != n {
        bail!(
            "--other-labels: given {} times for {n} --other scans; give one per --other, in the same order",
            args.other_labels.len()
        );
    }
    let a = args.labels.clone().or_else(|| sibling_labels(kind, &args.input));
    let mut others = Vec::with_capacity(n);
    for (i, other) in args.other.iter().enumerate() {
        let b = args.other_labels.get(i).cloned().or_else(|| sibling_labels(kind, other));
        match (&a, &b) {
            (Some(la), None) => bail!(
                "--other-labels: scan A has labels ({}) but scan B {} has none; give --other-labels, or \
                 --no-labels to mix points only",
                la.display(),
                other.display()
            ),
            (None, Some(lb)) => bail!(
                "--labels: scan B has labels ({}) but scan A {} has none; give --labels, or --no-labels \
                 to mix points only",
                lb.display(),
                args.input.display()
            ),
            _ => others.push(b),
        }
    }
    Ok((a, others))
}

/// Loads a scan and maps its semantic labels to training ids.
fn load(what: &str, kind: DatasetKind, points: &Path, labels: Option<&Path>, map: &LabelMap) -> Result<Scan> {
    let mut scan = load_scan(kind, points, labels).map_err(|e| anyhow!("reading {what}: {e}"))?;
    if let Some(sem) = scan.semantic.as_mut() {
        *sem = map.to_train_slice(sem);
    }
    Ok(scan)
}

/// The `--plan` file's plan: the file itself, or the `plan` of a whole `--json` output, whose
/// `op` must be `op` (`mode` names the run in the error: `--op flip`, `--pipeline`).
fn read_plan(path: &Path, op: &str, mode: &str) -> Result<Value> {
    let text = fs::read_to_string(path).with_context(|| format!("--plan {}", path.display()))?;
    let v: Value =
        serde_json::from_str(&text).with_context(|| format!("--plan {}: not JSON", path.display()))?;
    if let (Some(o), Some(plan)) = (v.get("op"), v.get("plan")) {
        if o != op {
            bail!("--plan {}: holds a plan of {o}, not of {mode}", path.display());
        }
        return Ok(plan.clone());
    }
    Ok(v)
}

/// Writes points, labels and the PNG (as asked), all or none; returns the paths written.
fn write_outputs(
    args: &Args,
    kind: DatasetKind,
    map: &LabelMap,
    a: &Scan,
    o: &Outcome,
) -> Result<Vec<PathBuf>> {
    let out = &o.scan;
    let png = match &args.png {
        Some(p) => {
            let grid = o.view.grid().context("--grid (PNG grid)")?;
            let img = render::before_after(&grid, a, out, map);
            Some((p, render::encode_png(&img).with_context(|| format!("encoding {}", p.display()))?))
        }
        None => None,
    };
    let mut staged = Staged::default();
    staged.add("--out", &args.out, |p| match kind {
        DatasetKind::NuScenes => nuscenes::write_nuscenes_points(p, out),
        _ => kitti::write_points(p, out),
    })?;
    if let Some(path) = &args.out_labels {
        let sem = out.semantic.as_ref().ok_or_else(|| anyhow!("--out-labels: the output has no labels"))?;
        let raw: Vec<u32> = sem.iter().map(|&t| map.to_raw(t)).collect();
        staged.add("--out-labels", path, |p| match kind {
            DatasetKind::NuScenes => nuscenes::write_nuscenes_labels(p, &raw),
            _ => kitti::write_labels(p, &raw, out.instance.as_deref()),
        })?;
    }
    if let Some((path, bytes)) = &png {
        staged.add("--png", path, |p| io::atomic_write(p, bytes))?;
    }
    staged.commit()
}

/// Output files written beside their targets under temporary names, renamed into place by
/// [`Staged::commit`]; whatever is still staged when this is dropped is removed.
#[derive(Default)]
struct Staged {
    files: Vec<(PathBuf, PathBuf)>,
}

impl Staged {
    fn add(&mut self, flag: &str, target: &Path, write: impl FnOnce(&Path) -> DataResult<()>) -> Result<()> {
        let name =
            target.file_name().ok_or_else(|| anyhow!("{flag} {}: not a file name", target.display()))?;
        let tmp = target.with_file_name(format!(".{}.augment{}", name.to_string_lossy(), std::process::id()));
        // Pushed first, so a half-written temporary is removed too.
        self.files.push((tmp.clone(), target.to_path_buf()));
        write(&tmp).map_err(|e| anyhow!("writing {flag} {}: {e}", target.display()))
    }

    fn commit(mut self) -> Result<Vec<PathBuf>> {
        let mut done = Vec::new();
        while !self.files.is_empty() {
            let (tmp, target) = self.files.remove(0);
            if let Err(e) = fs::rename(&tmp, &target) {
                let _ = fs::remove_file(&tmp);
                return Err(e).with_context(|| format!("writing {}", target.display()));
            }
            done.push(target);
        }
        Ok(done)
    }
}

impl Drop for Staged {
    fn drop(&mut self) {
        for (tmp, _) in &self.files {
            let _ = fs::remove_file(tmp);
        }
    }
}
