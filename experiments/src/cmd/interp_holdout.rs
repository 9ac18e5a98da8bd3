//! `experiments interp-holdout SCAN...`: how faithfully each RangeInterpolation window rebuilds
//! points it never saw (Tab. 7's mechanism, on real labelled scans, no training).
//!
//! Every draw hides the same pixels for every window (one seed per scan and draw), so the
//! windows are compared on identical holes. See `mixing::range_interp::holdout` for the rule.

use std::path::PathBuf;

use anyhow::{anyhow, bail, Context, Result};
use frnet::data::{load_scan, DatasetKind, DatasetProfile};
use mixing::{holdout, GridSpec, HoldoutScore, RangeInterp, Scan, Transform, Window, OFF_SURFACE_M};
use rand_chacha::rand_core::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde_json::json;

use super::inspect::SensorArgs;
use super::{require_positive, sibling_labels, GridSize};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Labelled scans (KITTI layout: `.../velodyne/N.bin` with `.../labels/N.label`).
    #[arg(required = true)]
    scans: Vec<PathBuf>,
    /// Labels of the scan, when exactly one scan is given.
    #[arg(long)]
    labels: Option<PathBuf>,
    /// Format (guessed from the first file name when absent) and field of view.
    #[command(flatten)]
    sensor: SensorArgs,
    /// Range grid as HxW; the dataset's RangeInterpolation grid when absent (KITTI 64x2048,
    /// nuScenes 32x1920, SemanticPOSS 40x1920).
    #[arg(long)]
    grid: Option<GridSize>,
    /// Share of the occupied pixels hidden in each draw.
    #[arg(long, default_value_t = 0.05)]
    hide: f64,
    /// Hold-out draws per scan.
    #[arg(long, default_value_t = 5)]
    draws: usize,
    /// Seed of the first draw (draw d of scan s uses seed + 1000·s + d).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Windows to score, comma-separated; all nine of Tab. 7 when absent.
    #[arg(long, value_delimiter = ',')]
    windows: Vec<Window>,
    /// Keep this many random points of each scan first, as a CPU-scale trainer's
    /// `dataset.max_points` does before its pipeline (seed: `--seed`).
    #[arg(long)]
    max_points: Option<usize>,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    json: bool,
}

/// One window's counts over every scan and draw, and the points it adds to the full scans.
struct Row {
    window: Window,
    score: HoldoutScore,
    created: usize,
}

pub fn run(args: Args) -> Result<()> {
    if !(args.hide > 0.0 && args.hide < 1.0) {
        bail!("--hide {} must lie strictly between 0 and 1", args.hide);
    }
    require_positive("--draws", args.draws)?;
    if let Some(m) = args.max_points {
        require_positive("--max-points", m)?;
    }
    if args.labels.is_some() && args.scans.len() != 1 {
        bail!("--labels names the labels of one scan; {} scans were given", args.scans.len());
    }
    let kind = args.sensor.kind(&args.scans[0]);
    let profile = DatasetProfile::of(kind);
    let sensor = args.sensor.sensor(kind);
    let (h, w) =
        args.grid.map_or((profile.range_grid.height, profile.range_grid.width), |g| (g.height, g.width));
    let grid = GridSpec::new(&sensor, h, w);
    grid.grid().context("--grid / --fov-up / --fov-down")?;
    let scans: Vec<Scan> = args.scans.iter().map(|p| load(&args, kind, p)).collect::<Result<_>>()?;
    let scans: Vec<Scan> = scans
        .into_iter()
        .enumerate()
        .map(|(s, scan)| frnet::train::subsample(scan, args.max_points, args.seed, s as u64))
        .collect();
    let windows = if args.windows.is_empty() { Window::ALL.to_vec() } else { args.windows.clone() };
    let mut rows = Vec::new();
    for window in windows {
        let interp =
            RangeInterp { grid, window, ignore_label: profile.ignore_index, ..RangeInterp::default() };
        let mut row = Row { window, score: HoldoutScore::default(), created: 0 };
        for (s, scan) in scans.iter().enumerate() {
            row.created += interp.apply(&interp, scan)?.created_count();
            for d in 0..args.draws as u64 {
                let mut rng = ChaCha8Rng::seed_from_u64(args.seed + 1000 * s as u64 + d);
                row.score.add(&holdout(&interp, scan, args.hide, &mut rng)?);
            }
        }
        rows.push(row);
    }
    let points: usize = scans.iter().map(Scan::len).sum();
    if args.json {
        let out = json!({
            "scans": args.scans, "points": points, "grid": [h, w], "hide": args.hide,
            "draws": args.draws, "seed": args.seed, "max_points": args.max_points,
            "off_surface_m": OFF_SURFACE_M,
            "windows": rows.iter().map(|r| json!({
                "window": r.window.name(), "created": r.created, "score": r.score,
                "label_wrong": r.score.label_wrong(), "mean_range_error_m": r.score.mean_range_error(),
            })).collect::<Vec<_>>(),
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        print!("{}", table(&args, points, (h, w), &rows));
    }
    Ok(())
}

/// Loads one scan with its labels mapped to training ids; a scan without labels is an error.
fn load(args: &Args, kind: DatasetKind, path: &std::path::Path) -> Result<Scan> {
    let labels = args.labels.clone().or_else(|| sibling_labels(kind, path));
    let Some(labels) = labels else {
        bail!("{}: no labels found (the hold-out check scores labels: pass --labels, or keep labels/N.label beside velodyne/)", path.display());
    };
    let mut scan =
        load_scan(kind, path, Some(&labels)).map_err(|e| anyhow!("reading {}: {e}", path.display()))?;
    let map = kind.label_map();
    if let Some(sem) = scan.semantic.as_mut() {
        *sem = map.to_train_slice(sem);
    }
    Ok(scan)
}

fn pct(a: usize, b: usize) -> f64 {
    if b == 0 {
        0.0
    } else {
        100.0 * a as f64 / b as f64
    }
}

fn table(args: &Args, points: usize, (h, w): (usize, usize), rows: &[Row]) -> String {
    let budget = args.max_points.map_or(String::new(), |m| format!(" (at most {m} kept per scan)"));
    let mut t = format!(
        "RangeInterpolation hold-out: {} scan(s), {points} points{budget}, {h}x{w} range grid, {:.0} % of \
         occupied pixels hidden, {} draw(s) per scan from seed {}\n",
        args.scans.len(),
        args.hide * 100.0,
        args.draws,
        args.seed
    );
    t.push_str("  created: points the window adds to the full scans (% of their points)\n");
    t.push_str(
        "  refilled: hidden pixels filled again; kept / ignored / wrong: the new point's label against\n",
    );
    t.push_str("  the hidden owner's (% of refilled pixels with a real label); range error: |new − owner|\n");
    t.push_str(&format!(
        "  range, mean over refilled pixels; off-surface: error above {OFF_SURFACE_M} m\n\n"
    ));
    t.push_str("window     created %  refilled %   kept %  ignored %  wrong %  range err m  off-surface %\n");
    for r in rows {
        let s = &r.score;
        t.push_str(&format!(
            "{:<9} {:>9.2}  {:>10.1}  {:>7.1}  {:>9.1}  {:>7.1}  {:>11.3}  {:>13.1}\n",
            r.window.name(),
            pct(r.created, points),
            pct(s.refilled, s.hidden),
            pct(s.label_kept, s.scored),
            pct(s.label_ignored, s.scored),
            pct(s.label_wrong(), s.scored),
            s.mean_range_error(),
            pct(s.off_surface, s.refilled),
        ));
    }
    t
}
