//! 2D convolution as shifted matrix products over the `gemm` crate, forward and both gradients.
//! candle 0.11's own CPU conv runs its forward at ~35–40 GFLOP/s and its input gradient (a
//! direct-loop `conv_transpose2d`) at 13–19, where a plain matrix product reaches 144–220;
//! these kernels run all three directions at about the matrix rate
//! (`../shared/design/cpu-performance.md` §2 and "Convs"; kernels in `conv_gemm.rs`).

use super::profile::{Kernel, TimedScope};
use candle_core::backend::BackendStorage;
use candle_core::{CpuStorage, CustomOp2, DType, Layout, Result, Shape, Tensor, WithDType};

#[path = "conv_gemm.rs"]
mod conv_gemm;
#[cfg(test)]
#[path = "conv_tests.rs"]
mod tests;

use conv_gemm::Geom;

/// `x [B, Cin, H, W]` * `weight [Cout, Cin, k, k]` → `[B, Cout, Ho, Wo]` with
/// `Ho = (H + 2·padding − k) / stride + 1` (likewise `Wo`); f32 or f64; differentiable in `x`
/// and `weight`.
pub fn conv2d(x: &Tensor, weight: &Tensor, stride: usize, padding: usize) -> Result<Tensor> {
    const OP: &str = "conv2d";
    check_dtypes(OP, x, weight)?;
    let [b, cin, h, w] = dims4(OP, "x", x)?;
    let [cout, wcin, k, _] = kernel_dims(OP, weight)?;
    if wcin != cin {
        candle_core::bail!("{OP}: x has {cin} channels but weight {:?} expects {wcin}", weight.dims());
    }
    let g = geometry(OP, [b, cin, h, w], cout, k, stride, padding)?;
    x.contiguous()?.apply_op2(&weight.contiguous()?, ConvOp { kind: Kind::Forward, g })
}

/// The input gradient of [`conv2d`] for an input of size `input_hw`: `grad [B, Cout, Ho, Wo]`
/// → `[B, Cin, H, W]`. No autograd.
pub fn conv2d_grad_input(
    grad: &Tensor,
    weight: &Tensor,
    input_hw: (usize, usize),
    stride: usize,
    padding: usize,
) -> Result<Tensor> {
    const OP: &str = "conv2d_grad_input";
    check_dtypes(OP, grad, weight)?;
    let [b, gout, gh, gw] = dims4(OP, "grad", grad)?;
    let [cout, cin, k, _] = kernel_dims(OP, weight)?;
    let g = geometry(OP, [b, cin, input_hw.0, input_hw.1], cout, k, stride, padding)?;
    if (gout, gh, gw) != (cout, g.ho, g.wo) {
        candle_core::bail!(
            "{OP}: grad {:?} does not match weight {:?} on a {input_hw:?} input (expected [{b}, {cout}, {}, {}])",
            grad.dims(),
            weight.dims(),
            g.ho,
            g.wo
        );
    }
    grad.contiguous()?.apply_op2_no_bwd(&weight.contiguous()?, &ConvOp { kind: Kind::GradInput, g })
}

/// The weight gradient of [`conv2d`] for a `kernel × kernel` weight: `x [B, Cin, H, W]`,
/// `grad [B, Cout, Ho, Wo]` → `[Cout, Cin, k, k]`. No autograd.
pub fn conv2d_grad_weight(
    x: &Tensor,
    grad: &Tensor,
    kernel: usize,
    stride: usize,
    padding: usize,
) -> Result<Tensor> {
    const OP: &str = "conv2d_grad_weight";
    check_dtypes(OP, x, grad)?;
    let [b, cin, h, w] = dims4(OP, "x", x)?;
    let [gb, cout, gh, gw] = dims4(OP, "grad", grad)?;
    let g = geometry(OP, [b, cin, h, w], cout, kernel, stride, padding)?;
    if (gb, gh, gw) != (b, g.ho, g.wo) {
        candle_core::bail!(
            "{OP}: grad {:?} does not match x {:?} with kernel {kernel}, stride {stride}, padding {padding}",
            grad.dims(),
            x.dims()
        );
    }
    x.contiguous()?.apply_op2_no_bwd(&grad.contiguous()?, &ConvOp { kind: Kind::GradWeight, g })
}

fn check_dtypes(op: &str, a: &Tensor, b: &Tensor) -> Result<()> {
    if !matches!(a.dtype(), DType::F32 | DType::F64) {
        candle_core::bail!("{op}: unsupported dtype {:?} (f32 or f64 only)", a.dtype());
    }
    if a.dtype() != b.dtype() {
        candle_core::bail!("{op}: dtype mismatch, {:?} and {:?}", a.dtype(), b.dtype());
    }
    Ok(())
}

fn dims4(op: &str, what: &str, t: &Tensor) -> Result<[usize; 4]> {
    match *t.dims() {
        [a, b, c, d] => Ok([a, b, c, d]),
        ref d => candle_core::bail!("{op}: {what} must have rank 4, got shape {d:?}"),
    }
}

fn kernel_dims(op: &str, weight: &Tensor) -> Result<[usize; 4]> {
    let d = dims4(op, "weight", weight)?;
    if d[2] != d[3] {
        candle_core::bail!("{op}: only square kernels, got weight {d:?}");
    }
    Ok(d)
}

/// Validates the sizes of a call and derives the output size.
fn geometry(op: &str, [b, cin, h, w]: [usize; 4], cout: usize, k: usize, s: usize, p: usize) -> Result<Geom> {
    if cin == 0 || cout == 0 {
        candle_core::bail!("{op}: zero channels ({cin} in, {cout} out)");
    }
    if k == 0 || s == 0 {
        candle_core::bail!("{op}: kernel {k} and stride {s} must be positive");
    }
    if h + 2 * p < k || w + 2 * p < k {
        candle_core::bail!("{op}: empty output, kernel {k} exceeds the {h}x{w} input padded by {p}");
    }
    let (ho, wo) = ((h + 2 * p - k) / s + 1, (w + 2 * p - k) / s + 1);
    Ok(Geom { b, cin, cout, h, w, k, s, p, ho, wo })
}

#[derive(Debug, Clone, Copy)]
enum Kind {
    Forward,
    GradInput,
    GradWeight,
}

/// One of the three kernels on two contiguous operands: `(x, weight)`, `(grad, weight)` or
/// `(x, grad)`.
struct ConvOp {
    kind: Kind,
    g: Geom,
}

impl ConvOp {
    fn run<T: WithDType>(&self, a: &[T], b: &[T]) -> Vec<T> {
        match self.kind {
            Kind::Forward => conv_gemm::forward(a, b, &self.g),
            Kind::GradInput => conv_gemm::grad_input(a, b, &self.g),
            Kind::GradWeight => conv_gemm::grad_weight(a, b, &self.g),
        }
    }

    /// Element counts of the two operands and the dims of the result.
    fn sizes(&self) -> (usize, usize, [usize; 4]) {
        let g = &self.g;
        let x = g.b * g.cin * g.h * g.w;
        let wgt = g.cout * g.cin * g.k * g.k;
        let y = g.b * g.cout * g.ho * g.wo;
        match self.kind {
            Kind::Forward => (x, wgt, [g.b, g.cout, g.ho, g.wo]),
            Kind::GradInput => (y, wgt, [g.b, g.cin, g.h, g.w]),
            Kind::GradWeight => (x, y, [g.cout, g.cin, g.k, g.k]),
        }
    }
}

fn operand<'a, T>(v: &'a [T], l: &Layout, len: usize, op: &'static str) -> Result<&'a [T]> {
    match l.contiguous_offsets() {
        Some((a, b)) if b - a == len => Ok(&v[a..b]),
        Some(_) => candle_core::bail!("{op}: operand {:?} has the wrong size, expected {len}", l.dims()),
        None => Err(candle_core::Error::RequiresContiguous { op }.bt()),
    }
}

impl CustomOp2 for ConvOp {
    fn name(&self) -> &'static str {
        match self.kind {
            Kind::Forward => "conv2d",
            Kind::GradInput => "conv2d-grad-input",
            Kind::GradWeight => "conv2d-grad-weight",
        }
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (n1, n2, dims) = self.sizes();
        let op = self.name();
        let g = &self.g;
        let flops = 2 * g.b * g.cout * g.cin * g.k * g.k * g.ho * g.wo;
        let kernel = match self.kind {
            Kind::Forward => Kernel::ConvForward,
            Kind::GradInput => Kernel::ConvGradInput,
            Kind::GradWeight => Kernel::ConvGradWeight,
        };
        let _t = TimedScope::new(kernel, flops as u64);
        let out = match (s1, s2) {
            (CpuStorage::F32(a), CpuStorage::F32(b)) => {
                CpuStorage::F32(self.run(operand(a, l1, n1, op)?, operand(b, l2, n2, op)?))
            }
            (CpuStorage::F64(a), CpuStorage::F64(b)) => {
                CpuStorage::F64(self.run(operand(a, l1, n1, op)?, operand(b, l2, n2, op)?))
            }
            _ => candle_core::bail!("{op}: unsupported dtypes {:?} and {:?}", s1.dtype(), s2.dtype()),
        };
        Ok((out, Shape::from_dims(&dims)))
    }

    fn bwd(
        &self,
        x: &Tensor,
        weight: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let Kind::Forward = self.kind else {
            return Err(candle_core::Error::BackwardNotSupported { op: self.name() });
        };
        let g = &self.g;
        // The first layer's input (the data) needs no gradient.
        let dx =
            if x.track_op() { Some(conv2d_grad_input(grad, weight, (g.h, g.w), g.s, g.p)?) } else { None };
        let dw = if weight.track_op() { Some(conv2d_grad_weight(x, grad, g.k, g.s, g.p)?) } else { None };
        Ok((dx, dw))
    }
}
