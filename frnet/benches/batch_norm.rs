//! The fused BatchNorm + residual + activation op against candle's composite (candle_nn::BatchNorm
//! in train mode, then `+ residual` and the composite HSwish / ReLU), f32.
//!
//! `cargo bench -p frnet --bench batch_norm`. Rows `batch_norm/<case>/<impl>/<pass>`:
//! - cases `image_hswish` and `image_hswish_residual` on `[1, 128, 64, 512]`, `points_relu` on
//!   `[120000, 128]`;
//! - impl `fused` or `candle`; pass `fwd_train` (forward in train mode, running statistics
//!   included) or `fwd_bwd` (that forward plus the backward of `Σ y·g` for every input).
//!
//! Throughput is the bytes of `x` read once, so the GB/s figure is per pass over `x`, not the
//! memory traffic the op really makes.

use std::hint::black_box;
use std::time::Duration;

use candle_core::{DType, Device, ModuleT, Result, Tensor, Var};
use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use frnet::kernels::{batch_norm_train, Act};
use frnet::model::hswish;

#[global_allocator]
static GLOBAL: frnet::alloc::MiMalloc = frnet::alloc::MiMalloc;

struct Case {
    name: &'static str,
    shape: Vec<usize>,
    act: Act,
    residual: bool,
}

struct Inputs {
    x: Var,
    weight: Var,
    bias: Var,
    residual: Option<Var>,
    /// The loss weights `g` of `Σ y·g`.
    g: Tensor,
}

impl Inputs {
    fn new(case: &Case, dev: &Device) -> Result<Self> {
        let c = case.shape[1];
        let randn = |shape: &[usize]| Tensor::randn(0f32, 1.0, shape, dev);
        Ok(Self {
            x: Var::from_tensor(&(randn(&case.shape)? + 0.5)?)?,
            weight: Var::from_tensor(&randn(&[c])?.affine(0.1, 1.0)?)?,
            bias: Var::from_tensor(&(randn(&[c])? * 0.1)?)?,
            residual: if case.residual { Some(Var::from_tensor(&randn(&case.shape)?)?) } else { None },
            g: randn(&case.shape)?,
        })
    }

    fn fused(&self, act: Act) -> Result<Tensor> {
        let r = self.residual.as_ref().map(|r| r.as_tensor());
        Ok(batch_norm_train(&self.x, &self.weight, &self.bias, r, act, 1e-3)?.0)
    }

    fn candle(&self, bn: &candle_nn::BatchNorm, act: Act) -> Result<Tensor> {
        let z = bn.forward_t(&self.x, true)?;
        let z = match &self.residual {
            Some(r) => (z + r.as_tensor())?,
            None => z,
        };
        match act {
            Act::HSwish => hswish(&z),
            Act::Relu => z.relu(),
            _ => Ok(z),
        }
    }

    fn backward(&self, y: &Tensor) -> Result<usize> {
        let grads = (y * &self.g)?.sum_all()?.backward()?;
        Ok(grads.get(&self.x).map_or(0, |g| g.elem_count()))
    }
}

fn bench(c: &mut Criterion) {
    frnet::alloc::tune();
    let dev = Device::Cpu;
    let cases = [
        Case { name: "image_hswish", shape: vec![1, 128, 64, 512], act: Act::HSwish, residual: false },
        Case {
            name: "image_hswish_residual",
            shape: vec![1, 128, 64, 512],
            act: Act::HSwish,
            residual: true,
        },
        Case { name: "points_relu", shape: vec![120_000, 128], act: Act::Relu, residual: false },
    ];
    let mut group = c.benchmark_group("batch_norm");
    group.sample_size(10).warm_up_time(Duration::from_millis(500)).measurement_time(Duration::from_secs(4));
    for case in &cases {
        let inputs = Inputs::new(case, &dev).unwrap();
        let ch = case.shape[1];
        let bn = candle_nn::BatchNorm::new_with_momentum(
            ch,
            Tensor::zeros(ch, DType::F32, &dev).unwrap(),
            Tensor::ones(ch, DType::F32, &dev).unwrap(),
            inputs.weight.as_tensor().clone(),
            inputs.bias.as_tensor().clone(),
            1e-3,
            0.01,
        )
        .unwrap();
        let bytes = (case.shape.iter().product::<usize>() * 4) as u64;
        group.throughput(Throughput::Bytes(bytes));
        let name = case.name;
        group.bench_function(format!("{name}/fused/fwd_train"), |b| {
            b.iter(|| black_box(inputs.fused(case.act).unwrap()))
        });
        group.bench_function(format!("{name}/candle/fwd_train"), |b| {
            b.iter(|| black_box(inputs.candle(&bn, case.act).unwrap()))
        });
        group.bench_function(format!("{name}/fused/fwd_bwd"), |b| {
            b.iter(|| black_box(inputs.backward(&inputs.fused(case.act).unwrap()).unwrap()))
        });
        group.bench_function(format!("{name}/candle/fwd_bwd"), |b| {
            b.iter(|| black_box(inputs.backward(&inputs.candle(&bn, case.act).unwrap()).unwrap()))
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
