//! `experiments augment`: apply one augmentation of the `mixing` crate to a real scan (or mix
//! two), write the result in the input's own format, and optionally draw it (FRNet paper §3.3,
//! Figs. 5–6).
//!
//! Labels are read as raw ids, mapped to training ids for the op (`LabelMap::to_train`) and
//! written back as raw ids (`to_raw`; ignore becomes the dataset's unlabeled id 0), so the
//! output loads wherever a real scan loads. Every output is staged beside its target and
//! renamed into place only once all of them are written: a failure leaves no output file.

mod flags;
mod ops;

use std::fs;
use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, Context, Result};
use frnet::data::{io, kitti, load_scan, nuscenes, DataResult, DatasetKind, LabelMap};
use mixing::Scan;
use serde_json::{json, Value};

use super::{sibling_labels, GridSize};
use crate::render;
use flags::{Op, OpFlags};
use ops::{Outcome, Setup};

#[derive(Debug, clap::Args)]
#[command(
    after_help = "Op flags left out are drawn from --seed; with all of an op's flags given the plan is \
    fixed. --json prints {op, plan, points_in, points_other, points_out, points_added, ...}; its `plan` \
    replays exactly with --plan."
)]
pub struct Args {
    /// The augmentation.
    #[arg(long, value_enum)]
    op: Op,
    /// Scan A: a KITTI-layout `.bin` (SemanticKITTI, SemanticPOSS) or a nuScenes `.pcd.bin`.
    #[arg(long, value_name = "A.bin")]
    input: PathBuf,
    /// Labels of A. For `.../velodyne/N.bin`, `.../labels/N.label` is used when it exists.
    #[arg(long, value_name = "A.label")]
    labels: Option<PathBuf>,
    /// Scan B, mixed into A (mixers only; same dataset as A).
    #[arg(long, value_name = "B.bin")]
    other: Option<PathBuf>,
    /// Labels of B: required when A has labels, as mixing needs both or neither.
    #[arg(long, value_name = "B.label")]
    other_labels: Option<PathBuf>,
    /// Do not look for label files beside the scans.
    #[arg(long)]
    no_labels: bool,
    /// File format, label map, sensor FOV and default grids: semantickitti, nuscenes or poss;
    /// guessed from the file name when absent (`.pcd.bin` is nuScenes).
    #[arg(long, value_name = "NAME", value_parser = parse_dataset)]
    dataset: Option<DatasetKind>,
    /// Grid as HxW: frustum_mix's frustum grid (default KITTI 64x512, nuScenes 32x480, POSS
    /// 40x480), range_interp's range grid (64x2048, 32x1920, 40x1920), and the PNG's grid.
    #[arg(long, value_name = "HxW")]
    grid: Option<GridSize>,
    /// Seed of every random choice (ChaCha8); 0 when absent.
    #[arg(long, value_name = "S")]
    seed: Option<u64>,
    /// Replay a plan exactly: a JSON file holding the `plan` of an earlier --json output (or
    /// that whole output).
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
    let op = args.op;
    let replay = args.plan.as_deref().map(|p| read_plan(p, op)).transpose()?;
    args.flags.check_for(op, replay.is_some())?;
    check_args(&args, replay.is_some())?;
    let kind = args.dataset.unwrap_or_else(|| DatasetKind::guess_from_path(&args.input));
    if let (Some(other), None) = (&args.other, args.dataset) {
        let k = DatasetKind::guess_from_path(other);
        if k != kind {
            bail!("--other {}: looks like a {k} scan but --input is {kind}; give --dataset", other.display());
        }
    }
    let (labels_a, labels_b) = label_files(&args, kind)?;
    if args.out_labels.is_some() && labels_a.is_none() {
        bail!("--out-labels: the input has no labels (give --labels)");
    }
    if op == Op::InstanceCopy && labels_a.is_none() {
        bail!("--op instance_copy copies points by class and needs --labels and --other-labels");
    }

    let map = kind.label_map();
    let a = load("scan A", kind, &args.input, labels_a.as_deref(), map)?;
    let b = match &args.other {
        Some(p) => Some(load("scan B", kind, p, labels_b.as_deref(), map)?),
        None => None,
    };
    let plan_file = args.plan.as_ref().map(|p| p.display().to_string()).unwrap_or_default();
    let setup = Setup {
        kind,
        grid: args.grid,
        seed: args.seed.unwrap_or(0),
        replay: replay.as_ref().map(|v| (v, plan_file.as_str())),
    };
    let outcome = ops::execute(op, &args.flags, &setup, &a, b.as_ref())?;
    outcome.scan.validate().with_context(|| format!("{op} produced an invalid scan"))?;

    let written = write_outputs(&args, kind, map, &a, &outcome)?;
    let out = &outcome.scan;
    if args.json {
        let report = json!({
            "op": op.name(),
            "dataset": kind.name(),
            "plan": outcome.plan,
            "points_in": a.len(),
            "points_other": b.as_ref().map(Scan::len),
            "points_out": out.len(),
            "points_added": out.created_count(),
            "written": written.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
        });
        println!("{report}");
    } else {
        let inputs = match &b {
            Some(b) => format!("{} + {}", a.len(), b.len()),
            None => a.len().to_string(),
        };
        println!("{op} ({kind}): {inputs} points in, {} out, {} created", out.len(), out.created_count());
        println!("plan    {}", outcome.plan);
        let names: Vec<String> = written.iter().map(|p| p.display().to_string()).collect();
        println!("wrote   {}", names.join(", "));
    }
    Ok(())
}

/// Checks the flags that do not depend on the files.
fn check_args(args: &Args, replay: bool) -> Result<()> {
    let op = args.op;
    if replay && args.seed.is_some() {
        bail!("--seed has no effect with --plan, which fixes every random choice");
    }
    if replay && args.grid.is_some() && op.plan_has_grid() {
        bail!("--grid cannot be combined with --plan: the {op} plan fixes its grid");
    }
    if op.is_mixer() && args.other.is_none() {
        bail!("--op {op} mixes two scans: give scan B with --other");
    }
    if !op.is_mixer() {
        if let Some(flag) =
            [("--other", args.other.is_some()), ("--other-labels", args.other_labels.is_some())]
                .into_iter()
                .find_map(|(f, set)| set.then_some(f))
        {
            bail!("{flag} does not apply to --op {op}, which transforms one scan");
        }
    }
    if args.no_labels && (args.labels.is_some() || args.other_labels.is_some()) {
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

/// Label files of A and B: given, or found beside KITTI-layout scans; both or neither.
fn label_files(args: &Args, kind: DatasetKind) -> Result<(Option<PathBuf>, Option<PathBuf>)> {
    if args.no_labels {
        return Ok((None, None));
    }
    let a = args.labels.clone().or_else(|| sibling_labels(kind, &args.input));
    let Some(other) = &args.other else { return Ok((a, None)) };
    let b = args.other_labels.clone().or_else(|| sibling_labels(kind, other));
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
        _ => Ok((a, b)),
    }
}

/// Loads a scan and maps its semantic labels to training ids.
fn load(what: &str, kind: DatasetKind, points: &Path, labels: Option<&Path>, map: &LabelMap) -> Result<Scan> {
    let mut scan = load_scan(kind, points, labels).map_err(|e| anyhow!("reading {what}: {e}"))?;
    if let Some(sem) = scan.semantic.as_mut() {
        *sem = map.to_train_slice(sem);
    }
    Ok(scan)
}

/// The `--plan` file's plan: the file itself, or the `plan` of a whole `--json` output.
fn read_plan(path: &Path, op: Op) -> Result<Value> {
    let text = fs::read_to_string(path).with_context(|| format!("--plan {}", path.display()))?;
    let v: Value =
        serde_json::from_str(&text).with_context(|| format!("--plan {}: not JSON", path.display()))?;
    if let (Some(o), Some(plan)) = (v.get("op"), v.get("plan")) {
        if o != op.name() {
            bail!("--plan {}: holds a plan of {o}, not of --op {op}", path.display());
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
