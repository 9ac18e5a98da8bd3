//! `experiments inspect SCAN`: what a scan holds and how it fills a frustum grid.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::ValueEnum;
use frnet::data::{load_scan, DatasetKind};
use frnet::summary::{summarize, ScanSummary};
use mixing::{FrustumGrid, SensorProfile};
use serde_json::json;

use super::{sibling_labels, GridSize};

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum Format {
    /// SemanticKITTI / ScribbleKITTI / synthetic: float32 x4 `.bin`, uint32 `.label`.
    Kitti,
    /// nuScenes-lidarseg: float32 x5 `.pcd.bin`, uint8 lidarseg `.bin`.
    Nuscenes,
    /// SemanticPOSS: KITTI layout, its own label map and FOV.
    Poss,
}

impl Format {
    fn kind(self) -> DatasetKind {
        match self {
            Format::Kitti => DatasetKind::SemanticKitti,
            Format::Nuscenes => DatasetKind::NuScenes,
            Format::Poss => DatasetKind::SemanticPoss,
        }
    }
}

/// A scan file's format and vertical field of view (`inspect`, `interp-holdout`).
#[derive(Debug, clap::Args)]
pub struct SensorArgs {
    /// File format and label map; guessed from the file name when absent.
    #[arg(long, value_enum)]
    format: Option<Format>,
    /// Upper edge of the vertical FOV in degrees (dataset default when absent).
    #[arg(long, allow_negative_numbers = true)]
    fov_up: Option<f32>,
    /// Lower edge of the vertical FOV in degrees, negative below the horizon.
    #[arg(long, allow_negative_numbers = true)]
    fov_down: Option<f32>,
}

impl SensorArgs {
    /// `--format`'s dataset, else the one `path`'s name suggests.
    pub fn kind(&self, path: &Path) -> DatasetKind {
        self.format.map(Format::kind).unwrap_or_else(|| DatasetKind::guess_from_path(path))
    }

    /// `kind`'s sensor with `--fov-up` / `--fov-down` applied.
    pub fn sensor(&self, kind: DatasetKind) -> SensorProfile {
        let base = kind.sensor();
        SensorProfile {
            fov_up_deg: self.fov_up.unwrap_or(base.fov_up_deg),
            fov_down_deg: self.fov_down.unwrap_or(base.fov_down_deg),
            ..base
        }
    }
}

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The scan: a KITTI-layout `.bin` or a nuScenes `.pcd.bin`.
    scan: PathBuf,
    /// Labels of the scan. For a KITTI-layout scan `.../velodyne/N.bin`, `.../labels/N.label`
    /// is used when it exists and this flag is absent.
    #[arg(long)]
    labels: Option<PathBuf>,
    #[command(flatten)]
    sensor: SensorArgs,
    /// Frustum grid as HxW; the dataset's FRNet grid when absent (KITTI 64x512, nuScenes 32x480).
    #[arg(long)]
    grid: Option<GridSize>,
    /// Print one JSON object instead of the text report.
    #[arg(long)]
    json: bool,
}

pub fn run(args: Args) -> Result<()> {
    let kind = args.sensor.kind(&args.scan);
    let labels = args.labels.clone().or_else(|| sibling_labels(kind, &args.scan));
    let scan = load_scan(kind, &args.scan, labels.as_deref())
        .with_context(|| format!("inspecting {}", args.scan.display()))?;
    let sensor = args.sensor.sensor(kind);
    let (h, w) = args.grid.map(|g| (g.height, g.width)).unwrap_or_else(|| kind.default_grid());
    let grid = FrustumGrid::new(&sensor, h, w).context("--grid / --fov-up / --fov-down")?;
    let report = Report {
        scan: &args.scan,
        labels: labels.as_deref(),
        kind,
        sensor,
        grid,
        summary: summarize(&scan, &grid),
    };
    if args.json {
        println!("{}", report.to_json());
    } else {
        report.print_text();
    }
    Ok(())
}

/// What `inspect` found, ready to print as text or JSON.
struct Report<'a> {
    scan: &'a Path,
    labels: Option<&'a Path>,
    kind: DatasetKind,
    sensor: SensorProfile,
    grid: FrustumGrid,
    summary: ScanSummary,
}

impl Report<'_> {
    fn to_json(&self) -> serde_json::Value {
        let Report { scan, labels, kind, sensor, grid, summary: s } = self;
        let hist: serde_json::Map<String, serde_json::Value> =
            s.class_histogram.iter().map(|(k, v)| (k.to_string(), json!(v))).collect();
        let f = &s.frustum;
        json!({
            "scan": scan.display().to_string(),
            "labels": labels.map(|p| p.display().to_string()),
            "format": kind.name(),
            "grid": [grid.height, grid.width],
            "fov_up_deg": sensor.fov_up_deg,
            "fov_down_deg": sensor.fov_down_deg,
            "points": s.points,
            "bounds_min": s.bounds_min,
            "bounds_max": s.bounds_max,
            "cells_occupied": f.cells_occupied,
            "empty_fraction": f.empty_fraction,
            "max_points_per_cell": f.max_points_per_cell,
            "mean_points_per_cell": f.mean_points_per_cell,
            "points_lost_range_image": f.points_lost_range_image,
            "class_histogram": hist,
            "instances": s.instances,
        })
    }

    fn print_text(&self) {
        let Report { scan, labels, kind, sensor, grid, summary: s } = self;
        println!("scan      {} ({})", scan.display(), kind.name());
        println!("labels    {}", labels.map_or("none".into(), |p| p.display().to_string()));
        println!("points    {}", s.points);
        if let (Some(lo), Some(hi)) = (s.bounds_min, s.bounds_max) {
            let names = ["x", "y", "z", "intensity"];
            let b: Vec<String> =
                (0..4).map(|k| format!("{} [{:.2}, {:.2}]", names[k], lo[k], hi[k])).collect();
            println!("bounds    {}", b.join("  "));
        }
        let f = &s.frustum;
        println!(
            "frustum   {}x{} over {:+.1}/{:+.1} deg",
            grid.height, grid.width, sensor.fov_up_deg, sensor.fov_down_deg
        );
        println!(
            "  cells occupied       {} of {} ({:.2} % empty)",
            f.cells_occupied,
            f.cells_total,
            100.0 * f.empty_fraction
        );
        println!("  points per cell      mean {:.2}, max {}", f.mean_points_per_cell, f.max_points_per_cell);
        println!("  lost by range image  {:.2} % of points", 100.0 * f.points_lost_range_image);
        if s.class_histogram.is_empty() {
            return;
        }
        let map = kind.label_map();
        println!("classes   raw id  name                    trains as         points   share");
        for (&raw, &n) in &s.class_histogram {
            let t = map.to_train(raw);
            let train =
                if t == map.ignore_index() { "ignore".to_string() } else { map.class_name(t).to_string() };
            println!(
                "          {raw:>6}  {:<22}  {train:<15} {n:>8}  {:>5.2} %",
                map.raw_name(raw).unwrap_or("(unknown id)"),
                100.0 * n as f64 / s.points as f64
            );
        }
        if s.instances > 0 {
            println!("instances {}", s.instances);
        }
    }
}
