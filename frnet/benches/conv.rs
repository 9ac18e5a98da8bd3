//! The shifted-GEMM convolution kernels at the model's layer sizes (f32, batch 1, 64×512 range
//! image), with candle's stock conv2d and a plain matmul as yardsticks. Throughput is counted
//! in FLOPs, 2·B·Cout·Cin·k²·Ho·Wo per direction, so criterion's "Gelem/s" reads as GFLOP/s.
//! The goal is ≥ 70 % of the matmul rate in every direction of the 3×3 stride-1 case.
//!
//! `cargo bench -p frnet --bench conv` (about a minute).

use std::hint::black_box;
use std::time::Duration;

use candle_core::{Device, Tensor};
use criterion::{criterion_group, criterion_main, Criterion, SamplingMode, Throughput};

use frnet::kernels as conv;

#[global_allocator]
static GLOBAL: frnet::alloc::MiMalloc = frnet::alloc::MiMalloc;

const H: usize = 64;
const W: usize = 512;

fn randn(shape: &[usize]) -> Tensor {
    Tensor::randn(0f32, 1.0, shape, &Device::Cpu).unwrap()
}

/// One layer's three directions; `stock` adds candle's own conv2d forward.
fn layer(
    c: &mut Criterion,
    (cin, cout, k, s): (usize, usize, usize, usize),
    forward_only: bool,
    stock: bool,
) {
    let p = k / 2;
    let (ho, wo) = ((H + 2 * p - k) / s + 1, (W + 2 * p - k) / s + 1);
    let flops = 2 * cout * cin * k * k * ho * wo;
    let x = randn(&[1, cin, H, W]);
    let wt = (randn(&[cout, cin, k, k]) * 0.03).unwrap();
    let grad = randn(&[1, cout, ho, wo]);
    let mut g = c.benchmark_group(format!("conv/{k}x{k}_s{s}_{cin}to{cout}_{H}x{W}"));
    g.sampling_mode(SamplingMode::Flat).throughput(Throughput::Elements(flops as u64));
    g.bench_function("forward", |b| b.iter(|| black_box(conv::conv2d(&x, &wt, s, p).unwrap())));
    if stock {
        g.bench_function("stock_forward", |b| b.iter(|| black_box(x.conv2d(&wt, p, s, 1, 1).unwrap())));
    }
    if !forward_only {
        g.bench_function("grad_input", |b| {
            b.iter(|| black_box(conv::conv2d_grad_input(&grad, &wt, (H, W), s, p).unwrap()))
        });
        g.bench_function("grad_weight", |b| {
            b.iter(|| black_box(conv::conv2d_grad_weight(&x, &grad, k, s, p).unwrap()))
        });
    }
    g.finish();
}

fn convs(c: &mut Criterion) {
    frnet::alloc::tune();
    layer(c, (128, 128, 3, 1), false, true);
    layer(c, (128, 128, 3, 2), false, false);
    layer(c, (128, 128, 1, 2), false, false);
    layer(c, (640, 256, 3, 1), true, false);
}

/// The machine's matrix rate through candle (gemm with its AVX-512 kernels): the same FLOPs
/// as the 3×3 128→128 conv at 64×512.
fn matmul(c: &mut Criterion) {
    frnet::alloc::tune();
    let (m, k, n) = (128, 1152, 32768);
    let a = randn(&[m, k]);
    let b = randn(&[k, n]);
    let mut g = c.benchmark_group("matmul");
    g.sampling_mode(SamplingMode::Flat).throughput(Throughput::Elements((2 * m * k * n) as u64));
    g.bench_function(format!("{m}x{k}x{n}"), |bch| bch.iter(|| black_box(a.matmul(&b).unwrap())));
    g.finish();
}

fn config() -> Criterion {
    Criterion::default()
        .sample_size(10)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2))
}

criterion_group!(name = benches; config = config(); targets = matmul, convs);
criterion_main!(benches);
