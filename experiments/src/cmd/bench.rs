//! `experiments bench --model PRESET`: how fast the model runs here. Times the evaluation
//! forward, a whole training step and, in the same run, candle's plain f32 matrix product at a
//! conv-like shape, and prints medians with the achieved GFLOP/s (see `frnet::bench`).
//!
//! The scan is `--input` (labels from `--labels` or the KITTI layout's `labels/` sibling), or a
//! synthetic scan simulated in memory when it is absent.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use candle_core::Device;
use frnet::bench::stack::{StackKernels, StackShape};
use frnet::bench::{self, BenchOptions, BenchReport, GemmShape, Phase, Progress};
use frnet::data::{load_scan, DatasetKind, LabelMap};
use frnet::synth::Profile;
use frnet::Scan;
use serde_json::json;

use super::params::{preset, thousands, Dataset};
use super::{require_positive, sibling_labels};

/// How GFLOP figures are counted, printed with them.
const CONVENTION: &str = "GFLOP = 2 x MACs of the convs and linears (design sec. 9; BN, activations, \
                          upsampling and scatter/gather not counted); train step = 3 x forward";

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Model preset: frnet, fast-frnet, frnet-cpu, frnet-tiny, range-view, range-view-cpu.
    #[arg(long, required_unless_present = "stack")]
    model: Option<String>,
    /// Time the design doc's conv stack instead of a model (stem conv3x3 64->128 + 4 BasicBlocks
    /// at 64x512, the workload PyTorch's train step measured 1.3-1.5 s on here).
    #[arg(long, conflicts_with_all = ["model", "input", "batch", "max_points", "grid"])]
    stack: bool,
    /// With --stack: also time the stack on candle's stock conv2d and BatchNorm.
    #[arg(long, requires = "stack")]
    stock: bool,
    /// With --stack: image height and width (default the design doc's 64x512).
    #[arg(long, requires = "stack", num_args = 2, value_names = ["H", "W"])]
    stack_size: Option<Vec<usize>>,
    /// Frustum grid height and width instead of the preset's (Tab. 5's resolutions), as a grid
    /// file's `model.overrides.grid.{height,width}` sets them.
    #[arg(long, num_args = 2, value_names = ["H", "W"])]
    grid: Option<Vec<usize>>,
    /// Benchmark the preset is configured for, and the format of `--input`.
    #[arg(long, value_enum, default_value = "semantickitti")]
    dataset: Dataset,
    /// The scan (`.bin`, or nuScenes `.pcd.bin`); a synthetic scan of the dataset's sensor
    /// (kitti64 for SemanticKITTI) when absent.
    #[arg(long)]
    input: Option<PathBuf>,
    /// Labels of `--input` (raw ids); for `.../velodyne/N.bin` the `.../labels/N.label` sibling
    /// is used when it exists. Without labels the training step is not timed.
    #[arg(long, requires = "input")]
    labels: Option<PathBuf>,
    /// Timed runs of each measurement; medians are reported.
    #[arg(long, default_value_t = 3)]
    iters: usize,
    /// Untimed runs before them.
    #[arg(long, default_value_t = 1)]
    warmup: usize,
    /// Scans per batch (copies of the one scan).
    #[arg(long, default_value_t = 1)]
    batch: usize,
    /// Keep at most N points of the scan, evenly spaced in point order (deterministic).
    #[arg(long)]
    max_points: Option<usize>,
    /// Seed of the weights and of the synthetic scan.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Timed runs of the reference matrix product (0 skips it).
    #[arg(long, default_value_t = 5)]
    gemm_runs: usize,
    /// Time the forward pass only.
    #[arg(long)]
    no_train: bool,
    /// Print one JSON object instead of the report.
    #[arg(long)]
    json: bool,
}

/// Where the scan came from.
struct Source {
    description: String,
    kind: &'static str,
    labels: Option<PathBuf>,
    points_in_file: usize,
}

fn profile_for(kind: DatasetKind) -> Profile {
    match kind {
        DatasetKind::SemanticKitti | DatasetKind::ScribbleKitti => Profile::Kitti64,
        DatasetKind::NuScenes => Profile::Nuscenes32,
        DatasetKind::SemanticPoss => Profile::Poss40,
    }
}

pub fn run(args: Args, quiet: bool) -> Result<()> {
    require_positive("--iters", args.iters)?;
    require_positive("--batch", args.batch)?;
    if let Some(m) = args.max_points {
        require_positive("--max-points", m)?;
    }
    let say = |msg: &str| {
        if !quiet {
            eprintln!("bench: {msg}");
        }
    };
    if args.stack {
        return run_stack(&args, &say);
    }
    let model = args.model.clone().context("--model is required")?;
    let kind = args.dataset.kind();
    let mut cfg = preset(&model, kind)?;
    if let Some(hw) = &args.grid {
        (cfg.grid.height, cfg.grid.width) = (hw[0], hw[1]);
        cfg.validate().with_context(|| format!("--grid {} {}", hw[0], hw[1]))?;
    }
    let (scan, source) = match &args.input {
        Some(path) => {
            let labels = args.labels.clone().or_else(|| sibling_labels(kind, path));
            let scan = load_scan(kind, path, labels.as_deref())
                .with_context(|| format!("--input {}", path.display()))?;
            let n = scan.len();
            let with = labels.as_ref().map_or("no labels".to_string(), |l| format!("labels {}", l.display()));
            say(&format!("loaded {} ({} points, {with})", path.display(), thousands(n as u64)));
            let scan = bench::with_train_labels(scan, kind.label_map(), cfg.num_classes, cfg.ignore_index);
            let description = path.display().to_string();
            (scan, Source { description, kind: "file", labels, points_in_file: n })
        }
        None => {
            let profile = profile_for(kind);
            say(&format!(
                "simulating a synthetic {} scan (seed {}, sequence 0, scan 0)",
                profile.name(),
                args.seed
            ));
            let scan = bench::synthetic_scan(profile, args.seed).context("simulating the synthetic scan")?;
            let n = scan.len();
            // The simulator labels every profile with SemanticKITTI raw ids.
            let scan =
                bench::with_train_labels(scan, LabelMap::semantic_kitti(), cfg.num_classes, cfg.ignore_index);
            let description =
                format!("synthetic {} scan (seed {}, sequence 0, scan 0)", profile.name(), args.seed);
            (scan, Source { description, kind: "synthetic", labels: None, points_in_file: n })
        }
    };
    let scan = match args.max_points {
        Some(m) => bench::subsample(&scan, m),
        None => scan,
    };
    if scan.is_empty() {
        bail!("{}: the scan has no points", source.description);
    }
    let train = !args.no_train && scan.semantic.is_some();
    if !args.no_train && !train {
        say("the scan has no labels: the training step is not timed (give --labels)");
    }
    let scans: Vec<Scan> = vec![scan; args.batch];
    let opts = BenchOptions {
        iters: args.iters,
        warmup: args.warmup,
        seed: args.seed,
        train,
        gemm: GemmShape::default(),
        gemm_runs: args.gemm_runs,
    };
    say(&format!(
        "{} on {}x{}, {} point(s) x {} scan(s), {} timed run(s) after {} warm-up",
        model,
        cfg.grid.height,
        cfg.grid.width,
        thousands(scans[0].len() as u64),
        args.batch,
        args.iters,
        args.warmup
    ));
    let mut progress = |p: Progress| say(&progress_line(&p));
    let report = bench::run(&cfg, &scans, &opts, &Device::Cpu, &mut progress)
        .with_context(|| format!("benchmarking {model}"))?;
    if args.json {
        println!("{}", to_json(&args, kind, &source, &report)?);
    } else {
        print_text(&args, kind, &source, &report);
    }
    Ok(())
}

fn progress_line(p: &Progress) -> String {
    let what = match p.phase {
        Phase::Gemm => "gemm",
        Phase::Forward => "forward",
        Phase::TrainStep => "train step",
    };
    let tag = if p.warmup { " (warm-up)" } else { "" };
    format!("{what} {}/{}{tag}: {:.1} ms", p.run + 1, p.runs, p.time.as_secs_f64() * 1e3)
}

/// `--stack`: the conv-stack workload on this crate's kernels (and candle's with `--stock`).
fn run_stack(args: &Args, say: &dyn Fn(&str)) -> Result<()> {
    let opts = BenchOptions {
        iters: args.iters,
        warmup: args.warmup,
        seed: args.seed,
        train: !args.no_train,
        ..Default::default()
    };
    let mut shape = StackShape::default();
    if let Some(hw) = &args.stack_size {
        require_positive("--stack-size", hw[0].min(hw[1]))?;
        (shape.height, shape.width) = (hw[0], hw[1]);
    }
    let mut variants = vec![StackKernels::Fast];
    if args.stock {
        variants.push(StackKernels::Stock);
    }
    let mut reports = Vec::new();
    for kernels in variants {
        say(&format!("conv stack on {kernels:?} kernels"));
        let mut progress = |p: Progress| say(&progress_line(&p));
        reports.push(bench::stack::run_stack(kernels, shape, &opts, &Device::Cpu, &mut progress)?);
    }
    let gemm = bench::time_gemm(GemmShape::default(), args.gemm_runs, &Device::Cpu)?;
    let gemm_ms = bench::median(&gemm.iter().map(|d| d.as_secs_f64() * 1e3).collect::<Vec<_>>());
    let gemm_gflops = gemm_ms.map(|t| GemmShape::default().gflop() / (t / 1e3));
    if args.json {
        println!("{}", json!({ "stack": reports, "gemm_ms": gemm_ms, "gemm_gflops": gemm_gflops }));
        return Ok(());
    }
    println!(
        "conv stack: [1, {}, {}, {}] -> stem conv3x3 -> {} BasicBlocks of {} channels, {:.1} GFLOP forward",
        shape.input_channels,
        shape.height,
        shape.width,
        shape.blocks,
        shape.channels,
        shape.forward_gflop()
    );
    println!(
        "medians of {} run(s) after {} warm-up; PyTorch 2.15 CPU here: 0.35 s forward, 1.3-1.5 s step",
        args.iters, args.warmup
    );
    for r in &reports {
        println!(
            "{:>5}: forward {} ms ({} GFLOP/s), train step {} ms ({} GFLOP/s): forward {} / backward {} / AdamW {} ms",
            r.kernels,
            opt(r.forward_ms, 1),
            opt(r.forward_gflops, 1),
            opt(r.train_step_ms, 1),
            opt(r.train_gflops, 1),
            opt(r.train_forward_ms, 1),
            opt(r.train_backward_ms, 1),
            opt(r.train_optimiser_ms, 1)
        );
        print_kernels("train step", &r.train_kernels, r.train_step_ms);
    }
    println!("gemm f32 [128x1152]@[1152x32768]: {} ms = {} GFLOP/s", opt(gemm_ms, 1), opt(gemm_gflops, 1));
    Ok(())
}

/// The kernel families' share of a phase, and the rest.
fn print_kernels(phase: &str, shares: &[bench::KernelShare], phase_ms: Option<f64>) {
    if shares.is_empty() {
        return;
    }
    println!("  {phase} by kernel:");
    for s in shares {
        let rate = s.rate.map_or(String::new(), |r| format!(", {r:.1} {}", s.unit));
        println!("    {:<22} {:>9.1} ms {:>5.1} %  ({} calls{rate})", s.name, s.ms, 100.0 * s.share, s.calls);
    }
    if let (Some(rest), Some(t)) = (bench::rest_ms(shares, phase_ms), phase_ms) {
        println!("    {:<22} {:>9.1} ms {:>5.1} %", "other (candle ops)", rest, 100.0 * rest / t);
    }
}

fn to_json(args: &Args, kind: DatasetKind, source: &Source, r: &BenchReport) -> Result<serde_json::Value> {
    let mut v = serde_json::to_value(r)?;
    let extra = json!({
        "model": args.model.as_deref(),
        "dataset": kind.name(),
        "input": source.description,
        "input_kind": source.kind,
        "labels": source.labels.as_ref().map(|p| p.display().to_string()),
        "points_in_input": source.points_in_file,
        "gflop_convention": CONVENTION,
    });
    let obj = v.as_object_mut().context("report is an object")?;
    for (k, x) in extra.as_object().context("object")? {
        obj.insert(k.clone(), x.clone());
    }
    Ok(v)
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "-".to_string(), |x| format!("{x:.digits$}"))
}

fn print_text(args: &Args, kind: DatasetKind, source: &Source, r: &BenchReport) {
    println!(
        "bench {} on {} ({}x{} grid, {} parameters)",
        args.model.as_deref().unwrap_or("-"),
        kind.name(),
        r.grid[0],
        r.grid[1],
        thousands(r.parameters as u64)
    );
    let labels = source.labels.as_ref().map_or(String::new(), |p| format!(", labels {}", p.display()));
    println!(
        "input: {} ({} of {} points{labels})",
        source.description,
        thousands(r.points as u64 / r.batch as u64),
        thousands(source.points_in_file as u64)
    );
    println!(
        "machine: {} threads; batch {}, {} point(s); medians of {} run(s) after {} warm-up",
        r.threads,
        r.batch,
        thousands(r.points as u64),
        r.iters,
        r.warmup
    );
    println!("batch collation (host):    {:>10.1} ms", r.batch_prepare_ms);
    println!(
        "forward (eval, no graph): {:>10} ms  {:>12} points/s  {:.1} GFLOP -> {} GFLOP/s",
        opt(r.forward_ms, 1),
        opt(r.points_per_s, 0),
        r.forward_gflop,
        opt(r.forward_gflops, 1)
    );
    println!(
        "train step:                {:>10} ms  {:>12} points/s  {:.1} GFLOP -> {} GFLOP/s",
        opt(r.train_step_ms, 1),
        opt(r.train_points_per_s, 0),
        r.train_gflop,
        opt(r.train_gflops, 1)
    );
    if r.train_step_ms.is_some() {
        println!(
            "  forward (train) {} ms, loss {} ms, backward {} ms, AdamW {} ms",
            opt(r.train_forward_ms, 1),
            opt(r.train_loss_ms, 1),
            opt(r.train_backward_ms, 1),
            opt(r.train_optimiser_ms, 1)
        );
    }
    println!(
        "peak resident memory: {} MiB after the forward runs, {} MiB after the training steps",
        opt(r.forward_peak_rss_mib, 0),
        opt(r.train_peak_rss_mib, 0)
    );
    let g = r.gemm_shape;
    println!(
        "gemm f32 [{}x{}]@[{}x{}]: {:>7} ms = {} GFLOP/s (candle matmul, same run)",
        g.m,
        g.k,
        g.k,
        g.n,
        opt(r.gemm_ms, 1),
        opt(r.gemm_gflops, 1)
    );
    print_kernels("forward", &r.forward_kernels, r.forward_ms);
    print_kernels("train step", &r.train_kernels, r.train_step_ms);
    if let Some(f) = r.train_frustum_share {
        println!("frustum operators: {:.1} % of the train step", 100.0 * f);
    }
    println!("convention: {CONVENTION}");
}
