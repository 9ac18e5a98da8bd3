//! The design doc's conv-stack workload (`../shared/design/cpu-performance.md` §2b), the yardstick
//! the CPU-speed targets are stated in: input `[1, 64, 64, 512]`, a stem conv3×3 64→128 + BN +
//! ReLU, then four ResNet BasicBlocks of 128 channels (conv3×3, BN, ReLU, conv3×3, BN, add,
//! ReLU), loss `mean(y²)`; a train step is the forward in training mode, backward and AdamW.
//! PyTorch's CPU build measured 0.35 s (forward, no_grad) and 1.3–1.5 s (train step) here.
//!
//! [`StackKernels::Fast`] runs it on this crate's kernels ([`crate::kernels`]);
//! [`StackKernels::Stock`] on candle's own `conv2d` and `candle_nn::BatchNorm`, the before.

use std::time::{Duration, Instant};

use candle_core::{DType, Device, Result, Tensor, Var};
use candle_nn::{BatchNorm, BatchNormConfig, ModuleT, VarBuilder, VarMap};
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

use serde::Serialize;

use super::{
    kernel_shares, median, ms, rate, rest_ms, BenchOptions, KernelShare, Phase, Progress, StepTimes,
};
use crate::kernels::profile::KernelTimes;
use crate::kernels::{self, Act};
use crate::optim::{AdamW, AdamWConfig};

/// Which kernels run the stack.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StackKernels {
    /// [`kernels::conv2d`] and the fused [`kernels::batch_norm_train`].
    Fast,
    /// candle's `Tensor::conv2d` and composite `candle_nn::BatchNorm` + `relu`.
    Stock,
}

/// The shape of the workload.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StackShape {
    pub input_channels: usize,
    pub height: usize,
    pub width: usize,
    pub channels: usize,
    pub blocks: usize,
}

impl Default for StackShape {
    /// The design doc's: 64 → 128 channels at 64×512, four blocks.
    fn default() -> Self {
        Self { input_channels: 64, height: 64, width: 512, channels: 128, blocks: 4 }
    }
}

impl StackShape {
    /// Convs in order: the stem, then two per block.
    fn convs(&self) -> Vec<(usize, usize)> {
        let mut v = vec![(self.input_channels, self.channels)];
        v.extend(std::iter::repeat_n((self.channels, self.channels), 2 * self.blocks));
        v
    }

    /// Forward GFLOP of the convs (2 × MACs).
    pub fn forward_gflop(&self) -> f64 {
        let pixels = (self.height * self.width) as f64;
        self.convs().iter().map(|&(i, o)| 2.0 * 9.0 * (i * o) as f64 * pixels).sum::<f64>() / 1e9
    }
}

struct Layer {
    weight: Tensor,
    bn: BatchNorm,
}

/// The stack with its weights and optimiser.
pub struct StackBench {
    pub kernels: StackKernels,
    pub shape: StackShape,
    varmap: VarMap,
    layers: Vec<Layer>,
    input: Tensor,
    opt: AdamW,
}

impl StackBench {
    /// Kaiming-normal conv weights and BN at (1, 0), drawn from `seed`.
    pub fn new(kernels: StackKernels, shape: StackShape, seed: u64, device: &Device) -> Result<Self> {
        let varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, device);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut draw = |n: usize, std: f32| -> Vec<f32> {
            let d = Normal::new(0.0, std).expect("finite std");
            (0..n).map(|_| d.sample(&mut rng)).collect()
        };
        let mut layers = Vec::new();
        for (i, (cin, cout)) in shape.convs().into_iter().enumerate() {
            let vb = vb.pp(format!("layer{i}"));
            let weight = vb.get((cout, cin, 3, 3), "conv")?;
            let init = Tensor::from_vec(
                draw(cout * cin * 9, (2.0 / (cin * 9) as f32).sqrt()),
                weight.shape(),
                device,
            )?;
            Var::from_tensor(&weight)?.set(&init)?;
            let cfg = BatchNormConfig { eps: 1e-5, remove_mean: true, affine: true, momentum: 0.1 };
            layers.push(Layer { weight, bn: candle_nn::batch_norm(cout, cfg, vb.pp("bn"))? });
        }
        let x = draw(shape.input_channels * shape.height * shape.width, 1.0);
        let input = Tensor::from_vec(x, (1, shape.input_channels, shape.height, shape.width), device)?;
        let opt = AdamW::new(&varmap, AdamWConfig::default())?;
        Ok(Self { kernels, shape, varmap, layers, input, opt })
    }

    /// conv3×3 + BN (+ residual) + ReLU with the chosen kernels.
    fn layer(
        &self,
        i: usize,
        weight: &Tensor,
        x: &Tensor,
        residual: Option<&Tensor>,
        train: bool,
    ) -> Result<Tensor> {
        let bn = &self.layers[i].bn;
        match self.kernels {
            StackKernels::Fast => {
                let y = kernels::conv2d(x, weight, 1, 1)?;
                let (w, b) = bn.weight_and_bias().expect("affine BN");
                if train {
                    Ok(kernels::batch_norm_train(&y, w, b, residual, Act::Relu, 1e-5)?.0)
                } else {
                    let (m, v) = (bn.running_mean(), bn.running_var());
                    kernels::batch_norm_eval(&y, w, b, m, v, residual, Act::Relu, 1e-5)
                }
            }
            StackKernels::Stock => {
                let y = bn.forward_t(&x.conv2d(weight, 1, 1, 1, 1)?, train)?;
                match residual {
                    Some(r) => (y + r)?.relu(),
                    None => y.relu(),
                }
            }
        }
    }

    fn run(&self, weights: &[Tensor], train: bool) -> Result<Tensor> {
        let mut x = self.layer(0, &weights[0], &self.input, None, train)?;
        for b in 0..self.shape.blocks {
            let (i, j) = (1 + 2 * b, 2 + 2 * b);
            let h = self.layer(i, &weights[i], &x, None, train)?;
            x = self.layer(j, &weights[j], &h, Some(&x), train)?;
        }
        Ok(x)
    }

    /// One forward with BN in evaluation mode on detached weights (PyTorch's `no_grad`).
    pub fn forward(&self) -> Result<Duration> {
        let weights: Vec<Tensor> = self.layers.iter().map(|l| l.weight.detach()).collect();
        let t = Instant::now();
        let y = self.run(&weights, false)?;
        let d = t.elapsed();
        drop(y);
        Ok(d)
    }

    /// One training step at learning rate `lr`.
    pub fn train_step(&mut self, lr: f64) -> Result<StepTimes> {
        let weights: Vec<Tensor> = self.layers.iter().map(|l| l.weight.clone()).collect();
        let k = KernelTimes::now();
        let t = Instant::now();
        let y = self.run(&weights, true)?;
        let forward = t.elapsed();
        let t = Instant::now();
        let loss = y.sqr()?.mean_all()?;
        let loss_time = t.elapsed();
        let t = Instant::now();
        let grads = loss.backward()?;
        let backward = t.elapsed();
        let t = Instant::now();
        self.opt.step(&grads, lr)?;
        let optimiser = t.elapsed();
        let kernels = KernelTimes::now().since(&k);
        Ok(StepTimes { forward, loss: loss_time, backward, optimiser, kernels })
    }

    /// Parameters of the stack (for a sanity check of the shape).
    pub fn parameters(&self) -> usize {
        self.varmap.all_vars().iter().filter(|v| v.as_tensor().rank() == 4).map(|v| v.elem_count()).sum()
    }
}

/// Medians of a stack run, in milliseconds.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StackReport {
    pub kernels: &'static str,
    pub input: [usize; 3],
    pub channels: usize,
    pub blocks: usize,
    pub iters: usize,
    pub warmup: usize,
    pub forward_gflop: f64,
    pub forward_ms: Option<f64>,
    pub train_step_ms: Option<f64>,
    pub train_forward_ms: Option<f64>,
    pub train_backward_ms: Option<f64>,
    pub train_optimiser_ms: Option<f64>,
    pub forward_gflops: Option<f64>,
    /// Train step counted as 3 × forward FLOPs.
    pub train_gflops: Option<f64>,
    pub train_kernels: Vec<KernelShare>,
    /// Train-step time outside the hand-written kernels (candle's elementwise ops, the loss).
    pub train_rest_ms: Option<f64>,
    pub train_step_runs_ms: Vec<f64>,
}

/// Times the stack's evaluation forward and training steps (`opts.iters` after `opts.warmup`).
pub fn run_stack(
    kernels: StackKernels,
    shape: StackShape,
    opts: &BenchOptions,
    device: &Device,
    progress: &mut dyn FnMut(Progress),
) -> Result<StackReport> {
    let mut bench = StackBench::new(kernels, shape, opts.seed, device)?;
    let runs = opts.warmup + opts.iters;
    let mut forward = Vec::new();
    for run in 0..runs {
        let d = bench.forward()?;
        let warmup = run < opts.warmup;
        progress(Progress { phase: Phase::Forward, run, runs, warmup, time: d });
        if !warmup {
            forward.push(ms(d));
        }
    }
    let mut steps = Vec::new();
    if opts.train {
        for run in 0..runs {
            let s = bench.train_step(AdamWConfig::default().lr)?;
            let warmup = run < opts.warmup;
            progress(Progress { phase: Phase::TrainStep, run, runs, warmup, time: s.total() });
            if !warmup {
                steps.push(s);
            }
        }
    }
    let part = |f: fn(&StepTimes) -> Duration| median(&steps.iter().map(|s| ms(f(s))).collect::<Vec<_>>());
    let step_runs: Vec<f64> = steps.iter().map(|s| ms(s.total())).collect();
    let (forward_ms, train_step_ms) = (median(&forward), median(&step_runs));
    let gflop = shape.forward_gflop();
    let train_kernels = kernel_shares(&steps.iter().map(|s| s.kernels).collect::<Vec<_>>(), train_step_ms);
    Ok(StackReport {
        kernels: match kernels {
            StackKernels::Fast => "fast",
            StackKernels::Stock => "stock",
        },
        input: [shape.input_channels, shape.height, shape.width],
        channels: shape.channels,
        blocks: shape.blocks,
        iters: opts.iters,
        warmup: opts.warmup,
        forward_gflop: gflop,
        forward_ms,
        train_step_ms,
        train_forward_ms: part(|s| s.forward),
        train_backward_ms: part(|s| s.backward),
        train_optimiser_ms: part(|s| s.optimiser),
        forward_gflops: rate(gflop, forward_ms),
        train_gflops: rate(3.0 * gflop, train_step_ms),
        train_rest_ms: rest_ms(&train_kernels, train_step_ms),
        train_kernels,
        train_step_runs_ms: step_runs,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// On a small shape the fast and stock stacks compute the same loss, and a train step runs.
    #[test]
    fn fast_and_stock_agree_on_a_small_stack() {
        let dev = Device::Cpu;
        let shape = StackShape { input_channels: 3, height: 6, width: 10, channels: 4, blocks: 1 };
        let fast = StackBench::new(StackKernels::Fast, shape, 1, &dev).unwrap();
        let stock = StackBench::new(StackKernels::Stock, shape, 1, &dev).unwrap();
        let w = |s: &StackBench| s.layers.iter().map(|l| l.weight.clone()).collect::<Vec<_>>();
        for train in [false, true] {
            let a = fast.run(&w(&fast), train).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap();
            let b = stock.run(&w(&stock), train).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap();
            for (x, y) in a.iter().zip(&b) {
                assert!((x - y).abs() <= 1e-4 * (1.0 + y.abs()), "train {train}: {x} vs {y}");
            }
        }
        assert_eq!(fast.parameters(), 3 * 4 * 9 + 2 * 4 * 4 * 9);
        let mut fast = fast;
        let t = fast.train_step(1e-3).unwrap();
        assert!(t.total() > Duration::ZERO);
    }
}
