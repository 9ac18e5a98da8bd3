//! How fast the model runs on this machine: the forward pass in evaluation mode, a whole training
//! step (forward in training mode with every auxiliary head, the design §4 loss, backward, AdamW),
//! and, measured in the same run, the plain matrix-multiply rate the convs could at best reach.
//! `experiments bench` prints these; `benches/model.rs` times the same steps under criterion.
//!
//! Compute comes from [`crate::model::flops`] (convs and linears only). The training step is
//! counted as 3× the forward: backward costs about two forwards, one for the input gradients and
//! one for the weight gradients; the loss and the optimiser are not counted.

pub mod stack;

use std::time::{Duration, Instant};

use candle_core::{Device, Result, Tensor};
use candle_nn::VarMap;
use mixing::Scan;
use serde::Serialize;

use crate::batch::Batch;
use crate::data::LabelMap;
use crate::kernels::profile::{Kernel, KernelTimes};
use crate::model::flops::forward_macs_batch;
use crate::model::{inference_model, Frnet, ModelConfig};
use crate::optim::{AdamW, AdamWConfig};
use crate::synth::{Profile, SynthConfig, SynthError, SynthSequence};
use crate::train::{frnet_loss, LossConfig};

/// FLOPs of a training step per forward FLOP (forward + input gradients + weight gradients).
pub const TRAIN_FLOP_FACTOR: f64 = 3.0;

/// Builds `cfg` on `device` with [`init::initialise`]'s seeded weights
/// ([`crate::model::build_model`]).
pub fn build_model(cfg: &ModelConfig, seed: u64, device: &Device) -> Result<(VarMap, Frnet)> {
    crate::model::build_model(cfg, Some(seed), device)
}

/// The process's peak resident memory so far in MiB (`VmHWM` of `/proc/self/status`); `None`
/// where that file does not exist.
pub fn peak_rss_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}

/// The shared real scan the benchmarks time (SemanticKITTI 00/000000, 124,668 points) and its
/// labels, relative to this crate's manifest (`../shared/data`, never copied into the repository).
pub const REFERENCE_SCAN: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../shared/data/semantickitti-sample/sequences/00/velodyne/000000.bin"
);
pub const REFERENCE_LABELS: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../shared/data/semantickitti-sample/sequences/00/labels/000000.label"
);

/// [`REFERENCE_SCAN`] with its raw labels, or — with a printed notice — the synthetic kitti64
/// scan of seed 0 where the shared data is absent; the second value says which.
pub fn reference_scan() -> (Scan, &'static str) {
    let kind = crate::data::DatasetKind::SemanticKitti;
    let path = std::path::Path::new(REFERENCE_SCAN);
    match crate::data::load_scan(kind, path, Some(std::path::Path::new(REFERENCE_LABELS))) {
        Ok(scan) => (scan, "SemanticKITTI 00/000000 (shared data)"),
        Err(e) => {
            eprintln!("{REFERENCE_SCAN} not readable ({e}); using the synthetic kitti64 scan (seed 0)");
            (
                synthetic_scan(Profile::Kitti64, 0).expect("the synthetic scan simulates"),
                "synthetic kitti64 scan 0",
            )
        }
    }
}

/// Scan 0 of synthetic sequence 0 of `profile` with `seed`, in memory; its labels are
/// SemanticKITTI raw ids (every profile's, see [`crate::synth`]).
pub fn synthetic_scan(profile: Profile, seed: u64) -> std::result::Result<Scan, SynthError> {
    let cfg = SynthConfig { profile, scans_per_sequence: 1, seed, ..Default::default() };
    Ok(SynthSequence::new(&cfg, 0)?.scan(0)?.scan)
}

/// `scan` with its raw labels mapped to training ids by `map`; training ids at or above
/// `num_classes − 1` become `ignore` (only when a synthetic KITTI-labelled scan drives a model
/// with fewer classes, where labels only serve to exercise the loss).
pub fn with_train_labels(mut scan: Scan, map: &LabelMap, num_classes: usize, ignore: u32) -> Scan {
    if let Some(raw) = &scan.semantic {
        let mut ids = map.to_train_slice(raw);
        for id in &mut ids {
            if *id as usize >= num_classes {
                *id = ignore;
            }
        }
        scan.semantic = Some(ids);
    }
    scan
}

/// At most `max` points of `scan`, evenly spaced in point order (points `⌊i·n/max⌋`), so the
/// subsample covers the whole sweep; the scan itself when it has no more than `max`.
pub fn subsample(scan: &Scan, max: usize) -> Scan {
    let n = scan.len();
    if n <= max {
        return scan.clone();
    }
    let idx: Vec<usize> = (0..max).map(|i| (i as u128 * n as u128 / max as u128) as usize).collect();
    scan.select(&idx)
}

/// Shape of the reference matrix product `[m × k] @ [k × n]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct GemmShape {
    pub m: usize,
    pub k: usize,
    pub n: usize,
}

impl Default for GemmShape {
    /// A 3×3 conv 128→128 at 64×512 as im2col sees it: `W [128 × 128·9] @ cols [1152 × 32768]`,
    /// the shape `cpu-performance.md` §2a measures (9.66 GFLOP).
    fn default() -> Self {
        Self { m: 128, k: 1152, n: 32768 }
    }
}

impl GemmShape {
    pub fn gflop(&self) -> f64 {
        2.0 * (self.m * self.k * self.n) as f64 / 1e9
    }
}

/// Times candle's f32 `matmul` at `shape`: one warm-up product, then `runs` timed ones; nothing
/// at all for 0 runs (its 170 MB of operands would otherwise set a small model's peak memory).
pub fn time_gemm(shape: GemmShape, runs: usize, device: &Device) -> Result<Vec<Duration>> {
    if runs == 0 {
        return Ok(Vec::new());
    }
    let a = Tensor::randn(0f32, 1.0, (shape.m, shape.k), device)?;
    let b = Tensor::randn(0f32, 1.0, (shape.k, shape.n), device)?;
    a.matmul(&b)?;
    (0..runs)
        .map(|_| {
            let t = Instant::now();
            let c = a.matmul(&b)?;
            device.synchronize()?;
            let d = t.elapsed();
            drop(c);
            Ok(d)
        })
        .collect()
}

/// Time spent in each part of one training step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StepTimes {
    /// `forward_t(train = true)`, every auxiliary head included.
    pub forward: Duration,
    pub loss: Duration,
    pub backward: Duration,
    pub optimiser: Duration,
    /// Time inside the hand-written kernels during the step.
    pub kernels: KernelTimes,
}

impl StepTimes {
    pub fn total(&self) -> Duration {
        self.forward + self.loss + self.backward + self.optimiser
    }
}

/// A model with its optimiser, ready to time.
pub struct ModelBench {
    pub cfg: ModelConfig,
    pub varmap: VarMap,
    /// Trained by [`Self::train_step`].
    pub model: Frnet,
    /// The same weights, detached, for [`Self::forward`] (see [`inference_model`]).
    pub inference: Frnet,
    opt: AdamW,
    loss: LossConfig,
    lr: f64,
}

impl ModelBench {
    /// Builds `cfg` with seeded weights and the authors' AdamW (design §7) at its base rate.
    pub fn new(cfg: &ModelConfig, seed: u64, device: &Device) -> Result<Self> {
        let (varmap, model) = build_model(cfg, seed, device)?;
        let inference = inference_model(&varmap, cfg, device)?;
        let adamw = AdamWConfig::default();
        let opt = AdamW::new(&varmap, adamw)?;
        Ok(Self {
            cfg: cfg.clone(),
            varmap,
            model,
            inference,
            opt,
            loss: LossConfig::default(),
            lr: adamw.lr,
        })
    }

    /// One evaluation forward of the inference model; returns its time and the time inside
    /// the hand-written kernels.
    pub fn forward(&self, batch: &Batch) -> Result<(Duration, KernelTimes)> {
        let k = KernelTimes::now();
        let t = Instant::now();
        let out = self.inference.forward_t(batch, false)?;
        batch.points.device().synchronize()?;
        let d = t.elapsed();
        let k = KernelTimes::now().since(&k);
        drop(out);
        Ok((d, k))
    }

    /// One training step on `batch`, which must carry labels.
    pub fn train_step(&mut self, batch: &Batch) -> Result<StepTimes> {
        let dev = batch.points.device().clone();
        let k = KernelTimes::now();
        let t = Instant::now();
        let out = self.model.forward_t(batch, true)?;
        dev.synchronize()?;
        let forward = t.elapsed();
        let t = Instant::now();
        let (loss, _) = frnet_loss(&out, batch, &self.loss, self.cfg.ignore_index)?;
        let loss_time = t.elapsed();
        let t = Instant::now();
        let grads = loss.backward()?;
        dev.synchronize()?;
        let backward = t.elapsed();
        let t = Instant::now();
        self.opt.step(&grads, self.lr)?;
        dev.synchronize()?;
        let optimiser = t.elapsed();
        let kernels = KernelTimes::now().since(&k);
        Ok(StepTimes { forward, loss: loss_time, backward, optimiser, kernels })
    }
}

/// One kernel family's share of a measured phase (medians over the timed runs).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct KernelShare {
    pub kernel: Kernel,
    pub name: &'static str,
    pub ms: f64,
    pub calls: u64,
    /// `ms` over the phase's median time.
    pub share: f64,
    /// GFLOP/s for the convs, GB/s (bytes read + written) for the others, in the median run.
    pub rate: Option<f64>,
    /// `"GFLOP/s"` or `"GB/s"`.
    pub unit: &'static str,
}

/// Per-family medians of `runs` (families that ran at all); [`rest_ms`] gives what is left to
/// candle's own ops.
pub fn kernel_shares(runs: &[KernelTimes], phase_ms: Option<f64>) -> Vec<KernelShare> {
    let Some(total) = phase_ms.filter(|&t| t > 0.0) else { return Vec::new() };
    Kernel::ALL
        .iter()
        .filter_map(|&k| {
            let ms = median(&runs.iter().map(|r| ms(r.time(k))).collect::<Vec<_>>())?;
            let calls = runs.first().map_or(0, |r| r.calls(k));
            let work = median(&runs.iter().map(|r| r.work(k) as f64).collect::<Vec<_>>()).unwrap_or(0.0);
            let rate = rate(work / 1e9, Some(ms)).filter(|&r| r > 0.0);
            let unit = if k.counts_flops() { "GFLOP/s" } else { "GB/s" };
            (calls > 0).then_some(KernelShare {
                kernel: k,
                name: k.name(),
                ms,
                calls,
                share: ms / total,
                rate,
                unit,
            })
        })
        .collect()
}

/// The phase time not spent in any hand-written kernel.
pub fn rest_ms(shares: &[KernelShare], phase_ms: Option<f64>) -> Option<f64> {
    phase_ms.map(|t| t - shares.iter().map(|s| s.ms).sum::<f64>())
}

/// The frustum operators' share of a phase (forward and backward together).
pub fn frustum_share(shares: &[KernelShare]) -> f64 {
    shares
        .iter()
        .filter(|s| matches!(s.kernel, Kernel::FrustumForward | Kernel::FrustumBackward))
        .map(|s| s.share)
        .sum()
}

/// What to run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BenchOptions {
    /// Timed repetitions of each measurement (medians are reported).
    pub iters: usize,
    /// Untimed repetitions before them.
    pub warmup: usize,
    /// Seed of the weights.
    pub seed: u64,
    /// Also time training steps (needs labels).
    pub train: bool,
    /// The reference product, and how many times to time it (0: skip it).
    pub gemm: GemmShape,
    pub gemm_runs: usize,
}

impl Default for BenchOptions {
    fn default() -> Self {
        Self { iters: 3, warmup: 1, seed: 0, train: true, gemm: GemmShape::default(), gemm_runs: 5 }
    }
}

/// The phases [`run`] reports progress for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    Gemm,
    Forward,
    TrainStep,
}

/// One measurement, handed to the progress callback.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Progress {
    pub phase: Phase,
    /// 0-based; warm-up runs come first.
    pub run: usize,
    pub runs: usize,
    pub warmup: bool,
    pub time: Duration,
}

/// Medians of a run, in milliseconds, with compute rates. Missing values serialise as `null`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BenchReport {
    pub points: usize,
    pub batch: usize,
    pub grid: [usize; 2],
    pub parameters: usize,
    pub threads: usize,
    pub iters: usize,
    pub warmup: usize,
    /// Host-side collation (`Batch::new`: projection, cell indexing at every stride).
    pub batch_prepare_ms: f64,
    pub forward_ms: Option<f64>,
    pub train_step_ms: Option<f64>,
    pub train_forward_ms: Option<f64>,
    pub train_loss_ms: Option<f64>,
    pub train_backward_ms: Option<f64>,
    pub train_optimiser_ms: Option<f64>,
    pub points_per_s: Option<f64>,
    pub train_points_per_s: Option<f64>,
    pub forward_gmac: f64,
    pub forward_gflop: f64,
    pub train_gflop: f64,
    pub forward_gflops: Option<f64>,
    pub train_gflops: Option<f64>,
    pub gemm_shape: GemmShape,
    pub gemm_ms: Option<f64>,
    pub gemm_gflops: Option<f64>,
    /// All timed runs, for the curious.
    pub forward_runs_ms: Vec<f64>,
    pub train_step_runs_ms: Vec<f64>,
    /// Peak resident memory of the process after the forward runs and after the training steps
    /// (Linux `VmHWM`; it only grows, so the second includes the first).
    pub forward_peak_rss_mib: Option<f64>,
    pub train_peak_rss_mib: Option<f64>,
    /// Time inside each family of hand-written kernels ([`crate::kernels::profile`]).
    pub forward_kernels: Vec<KernelShare>,
    pub train_kernels: Vec<KernelShare>,
    /// Share of the train step in the frustum operators (the issue's ≤ 10 % target).
    pub train_frustum_share: Option<f64>,
}

/// The median of `xs`, `None` when empty or not finite.
pub fn median(xs: &[f64]) -> Option<f64> {
    let mut v: Vec<f64> = xs.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let k = v.len() / 2;
    Some(if v.len() % 2 == 1 { v[k] } else { 0.5 * (v[k - 1] + v[k]) })
}

pub(crate) fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

/// `amount` per second over `ms` milliseconds.
pub(crate) fn rate(amount: f64, ms: Option<f64>) -> Option<f64> {
    ms.filter(|&t| t > 0.0).map(|t| amount / (t / 1e3)).filter(|r| r.is_finite())
}

/// Times the forward pass, the training step (when `opts.train` and the scans carry training
/// labels) and the reference matrix product, calling `progress` after every run.
pub fn run(
    cfg: &ModelConfig,
    scans: &[Scan],
    opts: &BenchOptions,
    device: &Device,
    progress: &mut dyn FnMut(Progress),
) -> Result<BenchReport> {
    let t = Instant::now();
    let batch = Batch::new(scans, cfg, device)?;
    let batch_prepare_ms = ms(t.elapsed());
    let mut bench = ModelBench::new(cfg, opts.seed, device)?;
    let parameters = crate::params::count_parameters(&bench.varmap).total;
    let macs = forward_macs_batch(cfg, scans.len(), batch.num_points());
    let forward_gflop = macs.gflop();
    let train_gflop = TRAIN_FLOP_FACTOR * forward_gflop;

    let runs = opts.warmup + opts.iters;
    let mut gemm = Vec::new();
    for (run, d) in time_gemm(opts.gemm, opts.gemm_runs, device)?.into_iter().enumerate() {
        progress(Progress { phase: Phase::Gemm, run, runs: opts.gemm_runs, warmup: false, time: d });
        gemm.push(ms(d));
    }
    let mut forward = Vec::new();
    let mut forward_k = Vec::new();
    for run in 0..runs {
        let (d, k) = bench.forward(&batch)?;
        let warmup = run < opts.warmup;
        progress(Progress { phase: Phase::Forward, run, runs, warmup, time: d });
        if !warmup {
            forward.push(ms(d));
            forward_k.push(k);
        }
    }
    let forward_peak_rss_mib = peak_rss_mib();
    let mut steps: Vec<StepTimes> = Vec::new();
    if opts.train && batch.labels.is_some() {
        for run in 0..runs {
            let s = bench.train_step(&batch)?;
            let warmup = run < opts.warmup;
            progress(Progress { phase: Phase::TrainStep, run, runs, warmup, time: s.total() });
            if !warmup {
                steps.push(s);
            }
        }
    }
    let train_peak_rss_mib = if steps.is_empty() { None } else { peak_rss_mib() };
    let part = |f: fn(&StepTimes) -> Duration| median(&steps.iter().map(|s| ms(f(s))).collect::<Vec<_>>());
    let train_steps: Vec<f64> = steps.iter().map(|s| ms(s.total())).collect();
    let forward_ms = median(&forward);
    let train_step_ms = median(&train_steps);
    let gemm_ms = median(&gemm);
    let points = batch.num_points();
    let forward_kernels = kernel_shares(&forward_k, forward_ms);
    let train_kernels = kernel_shares(&steps.iter().map(|s| s.kernels).collect::<Vec<_>>(), train_step_ms);
    let train_frustum_share = train_step_ms.map(|_| frustum_share(&train_kernels));
    Ok(BenchReport {
        points,
        batch: scans.len(),
        grid: [cfg.grid.height, cfg.grid.width],
        parameters,
        threads: candle_core::utils::get_num_threads(),
        iters: opts.iters,
        warmup: opts.warmup,
        batch_prepare_ms,
        forward_ms,
        train_step_ms,
        train_forward_ms: part(|s| s.forward),
        train_loss_ms: part(|s| s.loss),
        train_backward_ms: part(|s| s.backward),
        train_optimiser_ms: part(|s| s.optimiser),
        points_per_s: rate(points as f64, forward_ms),
        train_points_per_s: rate(points as f64, train_step_ms),
        forward_gmac: macs.gmac(),
        forward_gflop,
        train_gflop,
        forward_gflops: rate(forward_gflop, forward_ms),
        train_gflops: rate(train_gflop, train_step_ms),
        gemm_shape: opts.gemm,
        gemm_ms,
        gemm_gflops: rate(opts.gemm.gflop(), gemm_ms),
        forward_runs_ms: forward,
        train_step_runs_ms: train_steps,
        forward_peak_rss_mib,
        train_peak_rss_mib,
        forward_kernels,
        train_kernels,
        train_frustum_share,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::DatasetKind;

    #[test]
    fn median_of_odd_even_and_empty() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(&[4.0, 1.0, 2.0, 3.0]), Some(2.5));
        assert_eq!(median(&[]), None);
        assert_eq!(median(&[f64::NAN, 1.0]), Some(1.0));
    }

    #[test]
    fn subsample_is_even_and_deterministic() {
        let scan = Scan::from_xyzi((0..10).map(|i| [i as f32, 0.0, 0.0, 0.0]).collect());
        let s = subsample(&scan, 4);
        let xs: Vec<f32> = s.xyzi.iter().map(|p| p[0]).collect();
        assert_eq!(xs, [0.0, 2.0, 5.0, 7.0]);
        assert_eq!(subsample(&scan, 20).len(), 10);
    }

    /// `n` points over the KITTI FOV with raw SemanticKITTI labels (car, road, sidewalk, …).
    fn random_scan(n: usize) -> Scan {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let raw = [10, 40, 48, 50, 70, 80, 0];
        let xyzi = (0..n)
            .map(|_| {
                let (yaw, pitch, r) = (
                    rng.random_range(-3.1f32..3.1),
                    rng.random_range(-0.4f32..0.04),
                    rng.random_range(2f32..40.0),
                );
                [
                    r * pitch.cos() * yaw.cos(),
                    r * pitch.cos() * yaw.sin(),
                    r * pitch.sin(),
                    rng.random_range(0f32..1.0),
                ]
            })
            .collect();
        let labels = (0..n).map(|_| raw[rng.random_range(0..raw.len())]).collect();
        Scan::from_xyzi(xyzi).with_labels(labels, None).unwrap()
    }

    #[test]
    fn inference_model_shares_weights_and_records_no_graph() {
        let cfg = ModelConfig::frnet_tiny(DatasetKind::SemanticKitti);
        let scan = with_train_labels(random_scan(300), DatasetKind::SemanticKitti.label_map(), 20, 19);
        let batch = Batch::new(&[scan], &cfg, &Device::Cpu).unwrap();
        let mut bench = ModelBench::new(&cfg, 3, &Device::Cpu).unwrap();
        let logits = |m: &Frnet| m.forward_t(&batch, false).unwrap().points.unwrap();
        let (a, b) = (logits(&bench.model), logits(&bench.inference));
        assert!(a.track_op() && !b.track_op());
        let same = |a: &Tensor, b: &Tensor| {
            a.sub(b).unwrap().abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap()
        };
        assert_eq!(same(&a, &b), 0.0);
        // A training step (weights and BN statistics change) shows through.
        bench.train_step(&batch).unwrap();
        let (a, b) = (logits(&bench.model), logits(&bench.inference));
        assert_eq!(same(&a, &b), 0.0);
    }

    #[test]
    fn tiny_model_runs_every_phase() {
        let cfg = ModelConfig::frnet_tiny(DatasetKind::SemanticKitti);
        let map = DatasetKind::SemanticKitti.label_map();
        let raw = random_scan(500);
        let scan = with_train_labels(raw, map, cfg.num_classes, cfg.ignore_index);
        let opts = BenchOptions {
            iters: 1,
            warmup: 1,
            gemm: GemmShape { m: 8, k: 16, n: 32 },
            ..Default::default()
        };
        let mut seen = Vec::new();
        let r =
            run(&cfg, &[scan.clone(), scan], &opts, &Device::Cpu, &mut |p| seen.push((p.phase, p.warmup)))
                .unwrap();
        assert_eq!((r.points, r.batch, r.forward_runs_ms.len(), r.train_step_runs_ms.len()), (1000, 2, 1, 1));
        for v in [r.forward_ms, r.train_step_ms, r.gemm_gflops, r.forward_gflops, r.train_gflops] {
            assert!(v.is_some_and(|x| x > 0.0 && x.is_finite()), "{r:?}");
        }
        assert_eq!(r.train_gflop, 3.0 * r.forward_gflop);
        assert_eq!(seen.iter().filter(|(p, w)| *p == Phase::TrainStep && *w).count(), 1);
        assert_eq!(seen.iter().filter(|(p, _)| *p == Phase::Gemm).count(), 5);
    }
}
