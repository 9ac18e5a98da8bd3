//! `experiments corrupt --input CLEAN --out ROOT_C`: Robo3D's corruption benchmark built from a
//! clean labelled split, in Robo3D's layout (`ROOT_C/<corruption>/<level>/…`), resumable and
//! atomic like `synth`.
//!
//! KITTI layout: `--input` is one sequence folder (`…/sequences/08`, with `velodyne/` and
//! `labels/`) and each level folder gets `velodyne/`, `labels/` (SemanticKITTI-C's layout).
//! nuScenes: `--input` is a scan list file; each level folder gets `samples/LIDAR_TOP/`,
//! `lidarseg/v1.0-trainval/` with the input's file names and a `scans.txt` list of them
//! (nuScenes-C's folders; tokens are the input's file names). Every scan's plan is kept in
//! `plans/<frame>.json`, so a corrupted scan can be replayed from its clean one.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use frnet::data::io::atomic_write;
use frnet::data::{kitti, nuscenes, read_nuscenes_list, write_nuscenes_list, DatasetKind, ScanRef};
use mixing::corrupt::{Corrupt, Corruption, Level, Robo3dSet};
use mixing::{sample_rng, Scan, Transform};
use serde::{Deserialize, Serialize};

use super::eval::evenly_spaced;
use super::require_positive;
use crate::progress;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The clean labelled scans: a KITTI-layout sequence folder (`velodyne/`, `labels/`), or
    /// for `--dataset nuscenes` a scan list file.
    #[arg(long)]
    input: PathBuf,
    /// Output root; `<corruption>/<level>/` folders are written inside.
    #[arg(long)]
    out: PathBuf,
    /// Comma-separated corruptions; default every one this build implements.
    #[arg(long, value_delimiter = ',')]
    corruptions: Vec<String>,
    /// Comma-separated levels (light, moderate, heavy); default all three.
    #[arg(long, value_delimiter = ',')]
    levels: Vec<String>,
    /// Benchmark whose parameters and ignore ids apply; default nuscenes when --input is a
    /// file, semantickitti otherwise.
    #[arg(long, value_enum)]
    dataset: Option<Set>,
    /// Seed of every draw (Robo3D seeds numpy with 1205); same seed, same bytes.
    #[arg(long, default_value_t = 1205)]
    seed: u64,
    /// Corrupt at most N scans, evenly spaced over the input.
    #[arg(long, value_name = "N")]
    max_scans: Option<usize>,
    /// Replace level folders written with other settings; without it they are an error.
    #[arg(long)]
    force: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Set {
    Semantickitti,
    Nuscenes,
}

/// What a level folder holds, written before its first scan: a folder of other settings is
/// never mixed into, and a finished one is recognised and skipped.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LevelInfo {
    pub input: String,
    pub dataset: Robo3dSet,
    pub corruption: Corruption,
    pub level: Level,
    pub seed: u64,
    pub scans: usize,
}

pub fn run(args: Args, quiet: bool) -> Result<()> {
    let set = match args.dataset {
        Some(Set::Nuscenes) => Robo3dSet::Nuscenes,
        Some(Set::Semantickitti) => Robo3dSet::Semantickitti,
        None if args.input.is_file() => Robo3dSet::Nuscenes,
        None => Robo3dSet::Semantickitti,
    };
    let corruptions = parse_list(&args.corruptions, "--corruptions", || Corruption::ALL.to_vec())?;
    let levels = parse_list(&args.levels, "--levels", || Level::ALL.to_vec())?;
    if let Some(n) = args.max_scans {
        require_positive("--max-scans", n)?;
    }
    let refs = input_refs(&args.input, set, args.max_scans)?;
    let total = (refs.len() * corruptions.len() * levels.len()) as u64;
    let bar = progress::bar(total, "corrupt", quiet);
    let start = Instant::now();
    let (mut written, mut points_in, mut points_out) = (0usize, 0usize, 0usize);
    for &corruption in &corruptions {
        for &level in &levels {
            let dir = args.out.join(corruption.name()).join(level.name());
            let info = LevelInfo {
                input: args.input.display().to_string(),
                dataset: set,
                corruption,
                level,
                seed: args.seed,
                scans: refs.len(),
            };
            prepare_level(&dir, &info, args.force)?;
            Layout::create_dirs(&dir, set)?;
            let op = Corrupt::new(corruption, level, set);
            let salt = frnet::eval::corrupted::draw_salt(corruption, level);
            let mut out_refs = Vec::with_capacity(refs.len());
            for (i, r) in refs.iter().enumerate() {
                let layout = Layout::new(&dir, set, r)?;
                if !layout.points.is_file() {
                    let clean = load(set, r)?;
                    let mut rng = sample_rng(args.seed ^ salt, i as u64);
                    let (plan, out) = op
                        .run(&mut rng, &clean)
                        .with_context(|| format!("{corruption} {level} of {}", r.points.display()))?;
                    // Plan, then labels, then points: a scan whose points exist is complete.
                    atomic_write(&layout.plan, format!("{}\n", serde_json::to_string(&plan)?).as_bytes())?;
                    write(set, &layout, &out)?;
                    written += 1;
                    points_in += clean.len();
                    points_out += out.len();
                }
                out_refs.push(layout.scan_ref(r));
                bar.inc(1);
            }
            if set == Robo3dSet::Nuscenes {
                write_nuscenes_list(&dir.join("scans.txt"), &out_refs)?;
            }
        }
    }
    bar.finish_and_clear();
    let secs = start.elapsed().as_secs_f64();
    let kept = if points_in > 0 { 100.0 * points_out as f64 / points_in as f64 } else { 100.0 };
    eprintln!(
        "wrote {written} corrupted scans ({} already there) to {} in {secs:.1} s; points kept {kept:.1} %",
        total as usize - written,
        args.out.display()
    );
    Ok(())
}

/// `--corruptions fog,snow` or the default.
fn parse_list<T: std::str::FromStr<Err = mixing::Error>>(
    given: &[String],
    flag: &str,
    default: impl FnOnce() -> Vec<T>,
) -> Result<Vec<T>> {
    if given.is_empty() {
        return Ok(default());
    }
    given.iter().map(|s| s.trim().parse::<T>().with_context(|| flag.to_string())).collect()
}

/// The clean scans, labelled, evenly thinned to `max`.
fn input_refs(input: &Path, set: Robo3dSet, max: Option<usize>) -> Result<Vec<ScanRef>> {
    let refs = match set {
        Robo3dSet::Nuscenes => {
            if !input.is_file() {
                bail!("--input {}: --dataset nuscenes needs a scan list file, not a folder", input.display());
            }
            read_nuscenes_list(input)?
        }
        Robo3dSet::Semantickitti => kitti_folder(input)?,
    };
    if refs.is_empty() {
        bail!("--input {}: no scans found", input.display());
    }
    if let Some(r) = refs.iter().find(|r| r.labels.is_none()) {
        bail!("{}: no labels for this scan; Robo3D corrupts labelled validation scans", r.points.display());
    }
    Ok(evenly_spaced(refs, max))
}

/// The scans of one KITTI-layout sequence folder (or of a Robo3D level folder), sorted.
pub fn kitti_folder(dir: &Path) -> Result<Vec<ScanRef>> {
    let velodyne = dir.join("velodyne");
    if !velodyne.is_dir() {
        let hint =
            if dir.join("sequences").is_dir() { " (give one sequence, e.g. ROOT/sequences/08)" } else { "" };
        bail!("--input {}: no velodyne/ folder inside{hint}", dir.display());
    }
    let mut frames: Vec<String> = std::fs::read_dir(&velodyne)
        .with_context(|| format!("reading {}", velodyne.display()))?
        .filter_map(|e| e.ok())
        .filter_map(|e| e.file_name().to_str().and_then(|n| n.strip_suffix(".bin")).map(str::to_string))
        .collect();
    frames.sort();
    let sequence = dir.file_name().and_then(|n| n.to_str()).unwrap_or("").to_string();
    Ok(frames
        .into_iter()
        .map(|frame| {
            let labels = dir.join("labels").join(format!("{frame}.label"));
            ScanRef {
                points: velodyne.join(format!("{frame}.bin")),
                labels: labels.is_file().then_some(labels),
                sequence: sequence.clone(),
                frame,
            }
        })
        .collect())
}

fn load(set: Robo3dSet, r: &ScanRef) -> Result<Scan> {
    let kind = match set {
        Robo3dSet::Semantickitti => DatasetKind::SemanticKitti,
        Robo3dSet::Nuscenes => DatasetKind::NuScenes,
    };
    Ok(r.load(kind)?)
}

/// Where one corrupted scan's three files go.
struct Layout {
    points: PathBuf,
    labels: PathBuf,
    plan: PathBuf,
}

impl Layout {
    fn new(dir: &Path, set: Robo3dSet, r: &ScanRef) -> Result<Self> {
        let name = |p: &Path| p.file_name().map(PathBuf::from).context("scan path without a file name");
        let (points, labels) = match set {
            Robo3dSet::Semantickitti => (
                dir.join("velodyne").join(format!("{}.bin", r.frame)),
                dir.join("labels").join(format!("{}.label", r.frame)),
            ),
            Robo3dSet::Nuscenes => (
                dir.join("samples/LIDAR_TOP").join(name(&r.points)?),
                dir.join("lidarseg/v1.0-trainval").join(name(r.labels.as_deref().expect("checked"))?),
            ),
        };
        Ok(Self { points, labels, plan: dir.join("plans").join(format!("{}.json", r.frame)) })
    }

    /// Creates a level folder's subfolders, once before its first scan.
    fn create_dirs(dir: &Path, set: Robo3dSet) -> Result<()> {
        let subs: &[&str] = match set {
            Robo3dSet::Semantickitti => &["velodyne", "labels", "plans"],
            Robo3dSet::Nuscenes => &["samples/LIDAR_TOP", "lidarseg/v1.0-trainval", "plans"],
        };
        for sub in subs {
            let d = dir.join(sub);
            std::fs::create_dir_all(&d).with_context(|| format!("creating {}", d.display()))?;
        }
        Ok(())
    }

    fn scan_ref(&self, r: &ScanRef) -> ScanRef {
        ScanRef {
            points: self.points.clone(),
            labels: Some(self.labels.clone()),
            sequence: r.sequence.clone(),
            frame: r.frame.clone(),
        }
    }
}

fn write(set: Robo3dSet, layout: &Layout, scan: &Scan) -> Result<()> {
    let semantic = scan.semantic.as_deref().context("corrupted scan lost its labels")?;
    match set {
        Robo3dSet::Semantickitti => {
            kitti::write_labels(&layout.labels, semantic, scan.instance.as_deref())?;
            kitti::write_points(&layout.points, scan)?;
        }
        Robo3dSet::Nuscenes => {
            nuscenes::write_nuscenes_labels(&layout.labels, semantic)?;
            nuscenes::write_nuscenes_points(&layout.points, scan)?;
        }
    }
    Ok(())
}

/// Creates `dir` with its `corrupt.toml`, or checks that the one there matches.
fn prepare_level(dir: &Path, info: &LevelInfo, force: bool) -> Result<()> {
    let path = dir.join("corrupt.toml");
    if path.is_file() {
        let text = std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
        let old: Option<LevelInfo> = toml::from_str(&text).ok();
        if old.as_ref() == Some(info) {
            return Ok(());
        }
        if !force {
            bail!(
                "{} holds a corruption with other settings (see {}); pass --force to replace it",
                dir.display(),
                path.display()
            );
        }
        std::fs::remove_dir_all(dir).with_context(|| format!("removing {}", dir.display()))?;
    }
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    atomic_write(&path, toml::to_string(info)?.as_bytes())?;
    Ok(())
}
