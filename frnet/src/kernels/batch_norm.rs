//! BatchNorm fused with the residual add and the activation that follows it. candle's composite
//! BatchNorm (transpose, mean, sub, sqr, mean, div, mul, add, transpose back) plus a composite
//! activation keeps about ten full-size intermediates per layer alive for the backward; this op
//! keeps only its input and output, makes one statistics pass and one output pass forward, and
//! two passes backward, recomputing `x̂` and the pre-activation from `x` and the saved
//! per-channel mean and inverse deviation.

use candle_core::backend::BackendStorage;
use candle_core::{CpuStorage, CustomOp1, CustomOp2, CustomOp3, DType, Layout, Result, Shape, Tensor};

#[path = "batch_norm_cpu.rs"]
mod cpu;

use cpu::{Dims, Params, Real, HSWISH, NONE, RELU, SIGMOID};

use super::profile::{timed, Kernel, TimedScope};

#[cfg(test)]
#[path = "batch_norm_tests.rs"]
mod tests;

/// The activation applied after BatchNorm (and the residual add).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Act {
    None,
    Relu,
    /// mmcv's HSwish, `x · ReLU6(x + 3) / 6`.
    HSwish,
    Sigmoid,
}

/// Training mode: `y = act(weight · (x − μ) / sqrt(σ² + eps) + bias [+ residual])` with the batch
/// statistics μ, σ² (biased) per channel (dim 1 of `x`, any rank ≥ 2). Returns `y` and the batch
/// mean and biased variance per channel (for the running statistics). Differentiable in `x`,
/// `weight`, `bias` and `residual`.
pub fn batch_norm_train(
    x: &Tensor,
    weight: &Tensor,
    bias: &Tensor,
    residual: Option<&Tensor>,
    act: Act,
    eps: f64,
) -> Result<(Tensor, Vec<f64>, Vec<f64>)> {
    let d = check("batch_norm_train", x, weight, bias, residual, eps)?;
    if d.per_channel() == 0 {
        candle_core::bail!("batch_norm_train: no values per channel in shape {:?}", x.shape());
    }
    let x = x.contiguous()?;
    let mv: Vec<f64> = x.apply_op1_no_bwd(&Moments)?.flatten_all()?.to_vec1()?;
    let (mean, var) = (mv[..d.c].to_vec(), mv[d.c..].to_vec());
    let invstd = var.iter().map(|v| 1.0 / (v + eps).sqrt()).collect();
    let op = BnOp { mean: mean.clone(), invstd, act, train: true };
    Ok((op.apply(&x, weight, bias, residual)?, mean, var))
}

/// Evaluation mode: as [`batch_norm_train`] with the running statistics in place of the batch's.
/// Differentiable in `x`, `weight`, `bias` and `residual`.
#[allow(clippy::too_many_arguments)]
pub fn batch_norm_eval(
    x: &Tensor,
    weight: &Tensor,
    bias: &Tensor,
    running_mean: &Tensor,
    running_var: &Tensor,
    residual: Option<&Tensor>,
    act: Act,
    eps: f64,
) -> Result<Tensor> {
    let d = check("batch_norm_eval", x, weight, bias, residual, eps)?;
    for (name, t) in [("running_mean", running_mean), ("running_var", running_var)] {
        if t.dims() != [d.c] {
            candle_core::bail!("batch_norm_eval: {name} of shape {:?} for {} channels", t.shape(), d.c);
        }
    }
    let mean: Vec<f64> = running_mean.to_dtype(DType::F64)?.to_vec1()?;
    let var: Vec<f64> = running_var.to_dtype(DType::F64)?.to_vec1()?;
    let invstd = var.iter().map(|v| 1.0 / (v + eps).sqrt()).collect();
    BnOp { mean, invstd, act, train: false }.apply(&x.contiguous()?, weight, bias, residual)
}

/// The checks both modes share; returns the `[outer, C, inner]` view of `x`.
fn check(
    op: &str,
    x: &Tensor,
    weight: &Tensor,
    bias: &Tensor,
    residual: Option<&Tensor>,
    eps: f64,
) -> Result<Dims> {
    let dims = x.dims();
    if dims.len() < 2 {
        candle_core::bail!("{op}: input needs rank ≥ 2 (channels on dim 1), got shape {:?}", x.shape());
    }
    if !matches!(x.dtype(), DType::F32 | DType::F64) {
        candle_core::bail!("{op}: unsupported dtype {:?} (f32 or f64)", x.dtype());
    }
    let c = dims[1];
    for (name, t) in [("weight", weight), ("bias", bias)] {
        if t.dims() != [c] {
            candle_core::bail!("{op}: {name} of shape {:?} for input {:?}", t.shape(), x.shape());
        }
        if t.dtype() != x.dtype() {
            candle_core::bail!("{op}: {name} is {:?}, input {:?}", t.dtype(), x.dtype());
        }
    }
    if let Some(r) = residual {
        if r.dims() != dims || r.dtype() != x.dtype() {
            candle_core::bail!(
                "{op}: residual {:?} {:?} for input {:?} {:?}",
                r.shape(),
                r.dtype(),
                x.shape(),
                x.dtype()
            );
        }
    }
    if eps.is_nan() || eps < 0.0 {
        candle_core::bail!("{op}: eps must be ≥ 0, got {eps}");
    }
    Ok(Dims { outer: dims[0], c, inner: dims[2..].iter().product() })
}

fn dims_of(layout: &Layout) -> Result<Dims> {
    match layout.dims() {
        [outer, c, rest @ ..] => Ok(Dims { outer: *outer, c: *c, inner: rest.iter().product() }),
        d => candle_core::bail!("fused batch norm: input needs rank ≥ 2, got {d:?}"),
    }
}

fn slice<'a, T: Real>(s: &'a CpuStorage, l: &Layout, op: &'static str) -> Result<&'a [T]> {
    let data = s.as_slice::<T>()?;
    match l.contiguous_offsets() {
        Some((a, b)) => Ok(&data[a..b]),
        None => Err(candle_core::Error::RequiresContiguous { op }.bt()),
    }
}

/// Runs `$body` with `$a` (the activation) and `$r` (whether HSwish adds a residual) as consts.
macro_rules! with_act {
    ($act:expr, $res:expr, $a:ident, $r:ident, $body:expr) => {
        match ($act, $res) {
            (Act::None, _) => {
                const $a: u8 = NONE;
                const $r: bool = false;
                $body
            }
            (Act::Relu, _) => {
                const $a: u8 = RELU;
                const $r: bool = false;
                $body
            }
            (Act::Sigmoid, _) => {
                const $a: u8 = SIGMOID;
                const $r: bool = false;
                $body
            }
            (Act::HSwish, false) => {
                const $a: u8 = HSWISH;
                const $r: bool = false;
                $body
            }
            (Act::HSwish, true) => {
                const $a: u8 = HSWISH;
                const $r: bool = true;
                $body
            }
        }
    };
}

/// Per-channel batch mean and biased variance, `[2, C]` f64.
struct Moments;

impl CustomOp1 for Moments {
    fn name(&self) -> &'static str {
        "fused-batch-norm-moments"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let d = dims_of(l)?;
        let bytes = (l.shape().elem_count() * s.dtype().size_in_bytes()) as u64;
        let (mean, var) = timed(Kernel::BatchNormForward, bytes, || {
            Ok(match s.dtype() {
                DType::F32 => cpu::moments(slice::<f32>(s, l, self.name())?, d),
                DType::F64 => cpu::moments(slice::<f64>(s, l, self.name())?, d),
                t => candle_core::bail!("fused batch norm: unsupported dtype {t:?}"),
            })
        })?;
        Ok((CpuStorage::F64([mean, var].concat()), Shape::from((2, d.c))))
    }
}

/// The forward op, `(x, [weight; bias] [, residual])`; holds the statistics it normalised with.
struct BnOp {
    mean: Vec<f64>,
    invstd: Vec<f64>,
    act: Act,
    train: bool,
}

impl BnOp {
    fn apply(self, x: &Tensor, weight: &Tensor, bias: &Tensor, residual: Option<&Tensor>) -> Result<Tensor> {
        let wb = Tensor::stack(&[weight, bias], 0)?;
        match residual {
            Some(r) => x.apply_op3(&wb, &r.contiguous()?, self),
            None => x.apply_op2(&wb, self),
        }
    }

    /// The per-channel parameters in `T` from `[weight; bias]` in f64.
    fn params<T: Real>(&self, wb: &[f64]) -> Params<T> {
        let c = self.mean.len();
        let t = |v: &[f64]| v.iter().map(|&v| T::from_f64(v)).collect::<Vec<T>>();
        let s: Vec<f64> = (0..c).map(|j| wb[j] * self.invstd[j]).collect();
        Params { mu: t(&self.mean), s: t(&s), b: t(&wb[c..]), istd: t(&self.invstd) }
    }

    fn fwd<T: Real>(&self, x: &[T], wb: &[T], r: Option<&[T]>, d: Dims) -> Result<Vec<T>> {
        if wb.len() != 2 * d.c || self.mean.len() != d.c || r.is_some_and(|r| r.len() != x.len()) {
            candle_core::bail!("fused batch norm: parameters or residual do not match {d:?}");
        }
        let wb: Vec<f64> = wb.iter().map(|v| v.to_f64()).collect();
        let p = self.params::<T>(&wb);
        Ok(with_act!(self.act, false, A, _R, cpu::forward::<T, A>(x, r, d, &p)))
    }

    fn cpu(
        &self,
        x: (&CpuStorage, &Layout),
        wb: (&CpuStorage, &Layout),
        r: Option<(&CpuStorage, &Layout)>,
    ) -> Result<(CpuStorage, Shape)> {
        let d = dims_of(x.1)?;
        let n = self.name();
        // x and the residual read, y written.
        let tensors = 2 + r.is_some() as usize;
        let bytes = (tensors * x.1.shape().elem_count() * x.0.dtype().size_in_bytes()) as u64;
        let _t = TimedScope::new(Kernel::BatchNormForward, bytes);
        let out = match x.0.dtype() {
            DType::F32 => {
                let r = r.map(|(s, l)| slice::<f32>(s, l, n)).transpose()?;
                CpuStorage::F32(self.fwd(slice(x.0, x.1, n)?, slice(wb.0, wb.1, n)?, r, d)?)
            }
            DType::F64 => {
                let r = r.map(|(s, l)| slice::<f64>(s, l, n)).transpose()?;
                CpuStorage::F64(self.fwd(slice(x.0, x.1, n)?, slice(wb.0, wb.1, n)?, r, d)?)
            }
            t => candle_core::bail!("fused batch norm: unsupported dtype {t:?}"),
        };
        Ok((out, x.1.shape().clone()))
    }

    fn name(&self) -> &'static str {
        "fused-batch-norm"
    }

    /// `(dx, d[weight; bias], dresidual)` by the two backward passes.
    fn backward(
        &self,
        x: &Tensor,
        wb: &Tensor,
        r: Option<&Tensor>,
        y: &Tensor,
        dy: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let dy = dy.contiguous()?;
        let aux = match (self.act, r) {
            (Act::Relu | Act::Sigmoid, _) => y.contiguous()?,
            (Act::HSwish, Some(r)) => r.clone(),
            _ => dy.clone(),
        };
        let wb: Vec<f64> = wb.to_dtype(DType::F64)?.flatten_all()?.to_vec1()?;
        let mut pass = Grad { op: self, wb, residual: r.is_some(), m: None, want_dz: false };
        let sums = x.apply_op3_no_bwd(&aux, &dy, &pass)?;
        let dwb = sums.to_dtype(x.dtype())?;
        let c = self.mean.len();
        let n = (x.elem_count() / c.max(1)).max(1) as f64;
        let sv: Vec<f64> = sums.flatten_all()?.to_vec1()?;
        pass.m = Some(if self.train {
            (sv[c..].iter().map(|v| v / n).collect(), sv[..c].iter().map(|v| v / n).collect())
        } else {
            (vec![0.0; c], vec![0.0; c])
        });
        pass.want_dz = r.is_some() && self.act != Act::None;
        if !x.track_op() && !pass.want_dz {
            return Ok((None, Some(dwb), r.map(|_| dy)));
        }
        let out = x.apply_op3_no_bwd(&aux, &dy, &pass)?;
        Ok(match (pass.want_dz, r) {
            (true, _) => (Some(out.get(0)?), Some(dwb), Some(out.get(1)?)),
            (false, Some(_)) => (Some(out), Some(dwb), Some(dy)),
            (false, None) => (Some(out), Some(dwb), None),
        })
    }
}

impl CustomOp2 for BnOp {
    fn name(&self) -> &'static str {
        BnOp::name(self)
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        self.cpu((s1, l1), (s2, l2), None)
    }

    fn bwd(
        &self,
        x: &Tensor,
        wb: &Tensor,
        y: &Tensor,
        dy: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let (dx, dwb, _) = self.backward(x, wb, None, y, dy)?;
        Ok((dx, dwb))
    }
}

impl CustomOp3 for BnOp {
    fn name(&self) -> &'static str {
        BnOp::name(self)
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        self.cpu((s1, l1), (s2, l2), Some((s3, l3)))
    }

    fn bwd(
        &self,
        x: &Tensor,
        wb: &Tensor,
        r: &Tensor,
        y: &Tensor,
        dy: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        self.backward(x, wb, Some(r), y, dy)
    }
}

/// A backward pass over `(x, aux, dy)`: without `m`, the per-channel sums `[Σ dz·x̂; Σ dz]`
/// (f64 `[2, C]`); with `m` = (mean dz, mean dz·x̂), `dx` (and `dz` stacked after it when
/// `want_dz`).
struct Grad<'a> {
    op: &'a BnOp,
    wb: Vec<f64>,
    residual: bool,
    m: Option<(Vec<f64>, Vec<f64>)>,
    want_dz: bool,
}

impl Grad<'_> {
    fn run<T: Real>(&self, x: &[T], aux: &[T], dy: &[T], d: Dims) -> Result<CpuStorage> {
        if aux.len() != x.len() || dy.len() != x.len() || self.wb.len() != 2 * d.c {
            candle_core::bail!("fused batch norm backward: operands do not match {d:?}");
        }
        let p = self.op.params::<T>(&self.wb);
        Ok(match &self.m {
            None => {
                let (sxh, s) = with_act!(self.op.act, self.residual, A, R, {
                    cpu::grad_sums::<T, A, R>(x, aux, dy, d, &p)
                });
                CpuStorage::F64([sxh, s].concat())
            }
            Some((m1, m2)) => {
                let t = |v: &[f64]| v.iter().map(|&v| T::from_f64(v)).collect::<Vec<T>>();
                let (m1, m2) = (t(m1), t(m2));
                let out = with_act!(self.op.act, self.residual, A, R, {
                    cpu::grad_input::<T, A, R>(x, aux, dy, d, &p, &m1, &m2, self.want_dz)
                });
                T::to_cpu_storage_owned(out)
            }
        })
    }
}

impl CustomOp3 for Grad<'_> {
    fn name(&self) -> &'static str {
        "fused-batch-norm-grad"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let d = dims_of(l1)?;
        let n = self.name();
        // x, aux, dy read; dx (and dz) written on the second pass.
        let tensors = 3 + if self.m.is_some() { 1 + self.want_dz as usize } else { 0 };
        let bytes = (tensors * l1.shape().elem_count() * s1.dtype().size_in_bytes()) as u64;
        let _t = TimedScope::new(Kernel::BatchNormBackward, bytes);
        let out = match s1.dtype() {
            DType::F32 => self.run(slice::<f32>(s1, l1, n)?, slice(s2, l2, n)?, slice(s3, l3, n)?, d)?,
            DType::F64 => self.run(slice::<f64>(s1, l1, n)?, slice(s2, l2, n)?, slice(s3, l3, n)?, d)?,
            t => candle_core::bail!("fused batch norm backward: unsupported dtype {t:?}"),
        };
        let shape = match (&self.m, self.want_dz) {
            (None, _) => Shape::from((2, d.c)),
            (Some(_), false) => l1.shape().clone(),
            (Some(_), true) => Shape::from([&[2][..], l1.dims()].concat()),
        };
        Ok((out, shape))
    }
}
