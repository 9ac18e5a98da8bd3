//! 2D convolution as im2col + one matrix product, built from candle ops whose backward passes
//! are fast on CPU. candle 0.11's stock conv2d backward runs its input gradient through a
//! direct-loop `conv_transpose2d` at 2–13 GFLOP/s, ten times slower than its forward
//! (`../shared/design/cpu-performance.md` §2), which made even the tiny preset's train step
//! take seconds. Here both gradients are matrix products (`gemm`) plus copies. The dedicated
//! kernels of the CPU-speed issue replace this; the layer's interface and weight layout
//! (`weight [Cout, Cin, k, k]`, `bias [Cout]`) stay the same.

use candle_core::backend::BackendStorage;
use candle_core::{CpuStorage, CustomOp1, Layout, Module, Result, Shape, Tensor, WithDType};
use candle_nn::{Init, VarBuilder};
use rayon::prelude::*;

/// A square-kernel convolution with "same"-style padding `k / 2` (or 0), stride 1 or 2.
#[derive(Debug, Clone)]
pub struct Conv {
    weight: Tensor,
    bias: Option<Tensor>,
    kernel: usize,
    stride: usize,
    padding: usize,
}

impl Conv {
    /// Fetches `weight` (and `bias`) from `vb`; initial values are re-drawn by
    /// [`super::init::initialise`].
    pub fn new(
        cin: usize,
        cout: usize,
        kernel: usize,
        stride: usize,
        bias: bool,
        vb: VarBuilder,
    ) -> Result<Self> {
        let weight = vb.get_with_hints((cout, cin, kernel, kernel), "weight", Init::Const(0.0))?;
        let bias = if bias { Some(vb.get_with_hints(cout, "bias", Init::Const(0.0))?) } else { None };
        Ok(Self { weight, bias, kernel, stride, padding: kernel / 2 })
    }

    pub fn weight(&self) -> &Tensor {
        &self.weight
    }

    /// Output size along one axis.
    fn out_len(&self, n: usize) -> usize {
        (n + 2 * self.padding - self.kernel) / self.stride + 1
    }
}

impl Module for Conv {
    /// # Shapes
    /// `[B, Cin, H, W]` → `[B, Cout, Ho, Wo]`
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let (b, cin, h, w) = x.dims4()?;
        let (cout, _, k, _) = self.weight.dims4()?;
        let (ho, wo) = (self.out_len(h), self.out_len(w));
        let geo = Geometry { c: cin, h, w, k, stride: self.stride, pad: self.padding, ho, wo };
        // [B, k·k·Cin, Ho·Wo], rows in tap-major, channel-minor order = the weight's (ky, kx, cin).
        let cols = if k == 1 && self.stride == 1 {
            x.reshape((b, cin, h * w))?
        } else {
            x.contiguous()?.apply_op1(Im2Col(geo))?
        };
        let wmat = self.weight.permute((0, 2, 3, 1))?.reshape((cout, k * k * cin))?;
        let y = wmat.broadcast_matmul(&cols)?.reshape((b, cout, ho, wo))?;
        match &self.bias {
            Some(bias) => y.broadcast_add(&bias.reshape((1, cout, 1, 1))?),
            None => Ok(y),
        }
    }
}

/// The sizes one im2col / col2im pass needs.
#[derive(Debug, Clone, Copy)]
struct Geometry {
    c: usize,
    h: usize,
    w: usize,
    k: usize,
    stride: usize,
    pad: usize,
    ho: usize,
    wo: usize,
}

impl Geometry {
    /// Input coordinate of output row/col `o` at kernel offset `t`, if inside the image.
    #[inline]
    fn src(&self, o: usize, t: usize, n: usize) -> Option<usize> {
        let i = (o * self.stride + t) as isize - self.pad as isize;
        (i >= 0 && (i as usize) < n).then_some(i as usize)
    }
}

/// `x [B, C, H, W]` → `cols [B, k·k·C, Ho·Wo]`; its backward is [`Col2Im`].
struct Im2Col(Geometry);

fn im2col<T: WithDType>(x: &[T], g: Geometry, batch: usize) -> Vec<T> {
    let (plane, out) = (g.h * g.w, g.ho * g.wo);
    let mut cols = vec![T::zero(); batch * g.k * g.k * g.c * out];
    cols.par_chunks_mut(out).enumerate().for_each(|(row, dst)| {
        let (b, r) = (row / (g.k * g.k * g.c), row % (g.k * g.k * g.c));
        let (tap, c) = (r / g.c, r % g.c);
        let (ky, kx) = (tap / g.k, tap % g.k);
        let src = &x[(b * g.c + c) * plane..(b * g.c + c + 1) * plane];
        for oy in 0..g.ho {
            let Some(iy) = g.src(oy, ky, g.h) else { continue };
            let line = &src[iy * g.w..(iy + 1) * g.w];
            let d = &mut dst[oy * g.wo..(oy + 1) * g.wo];
            for (ox, v) in d.iter_mut().enumerate() {
                if let Some(ix) = g.src(ox, kx, g.w) {
                    *v = line[ix];
                }
            }
        }
    });
    cols
}

/// `grad_cols [B, k·k·C, Ho·Wo]` → `dx [B, C, H, W]`, summing every tap's contribution.
/// Parallel over input planes, so each thread writes only its own plane.
fn col2im<T: WithDType>(cols: &[T], g: Geometry, batch: usize) -> Vec<T> {
    let (plane, out) = (g.h * g.w, g.ho * g.wo);
    let mut dx = vec![T::zero(); batch * g.c * plane];
    dx.par_chunks_mut(plane).enumerate().for_each(|(bc, dst)| {
        let (b, c) = (bc / g.c, bc % g.c);
        for tap in 0..g.k * g.k {
            let (ky, kx) = (tap / g.k, tap % g.k);
            let row = ((b * g.k * g.k + tap) * g.c + c) * out;
            let src = &cols[row..row + out];
            for oy in 0..g.ho {
                let Some(iy) = g.src(oy, ky, g.h) else { continue };
                for ox in 0..g.wo {
                    if let Some(ix) = g.src(ox, kx, g.w) {
                        dst[iy * g.w + ix] += src[oy * g.wo + ox];
                    }
                }
            }
        }
    });
    dx
}

fn slice<'a, T>(v: &'a [T], l: &Layout, op: &'static str) -> Result<&'a [T]> {
    match l.contiguous_offsets() {
        Some((a, b)) => Ok(&v[a..b]),
        None => Err(candle_core::Error::RequiresContiguous { op }.bt()),
    }
}

impl CustomOp1 for Im2Col {
    fn name(&self) -> &'static str {
        "im2col"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let g = self.0;
        let b = l.shape().dims()[0];
        let out = match s {
            CpuStorage::F32(v) => CpuStorage::F32(im2col(slice(v, l, "im2col")?, g, b)),
            CpuStorage::F64(v) => CpuStorage::F64(im2col(slice(v, l, "im2col")?, g, b)),
            s => candle_core::bail!("im2col: unsupported dtype {:?}", s.dtype()),
        };
        Ok((out, Shape::from((b, g.k * g.k * g.c, g.ho * g.wo))))
    }

    fn bwd(&self, _arg: &Tensor, _res: &Tensor, grad: &Tensor) -> Result<Option<Tensor>> {
        Ok(Some(grad.contiguous()?.apply_op1_no_bwd(&Col2Im(self.0))?))
    }
}

struct Col2Im(Geometry);

impl CustomOp1 for Col2Im {
    fn name(&self) -> &'static str {
        "col2im"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let g = self.0;
        let b = l.shape().dims()[0];
        let out = match s {
            CpuStorage::F32(v) => CpuStorage::F32(col2im(slice(v, l, "col2im")?, g, b)),
            CpuStorage::F64(v) => CpuStorage::F64(col2im(slice(v, l, "col2im")?, g, b)),
            s => candle_core::bail!("col2im: unsupported dtype {:?}", s.dtype()),
        };
        Ok((out, Shape::from((b, g.c, g.h, g.w))))
    }
}

#[cfg(test)]
mod tests {
    use candle_core::{DType, Device, Module, Tensor, Var};
    use candle_nn::{Conv2dConfig, VarBuilder, VarMap};

    use super::Conv;

    /// The im2col conv equals candle's own conv2d, forward and both gradients, for odd sizes at
    /// stride 1 and even ones at stride 2 (candle's own stride-2 backward fails on odd sizes),
    /// kernels 1 and 3, with and without bias (f64).
    #[test]
    fn matches_candle_conv2d_forward_and_gradients() {
        let dev = Device::Cpu;
        for (cin, cout, h, w, k, s, bias) in [
            (3, 4, 5, 7, 3, 1, false),
            (2, 3, 6, 8, 3, 2, true),
            (4, 2, 4, 6, 1, 2, false),
            (3, 5, 4, 6, 1, 1, true),
        ] {
            let vm = VarMap::new();
            let mine =
                Conv::new(cin, cout, k, s, bias, VarBuilder::from_varmap(&vm, DType::F64, &dev)).unwrap();
            for var in vm.all_vars() {
                var.set(&Tensor::randn(0f64, 1.0, var.shape(), &dev).unwrap()).unwrap();
            }
            let bias_t = bias.then(|| vm.data().lock().unwrap()["bias"].as_tensor().clone());
            let cfg = Conv2dConfig { padding: k / 2, stride: s, ..Default::default() };
            let stock = candle_nn::Conv2d::new(mine.weight().clone(), bias_t, cfg);
            let x = Var::from_tensor(&Tensor::randn(0f64, 1.0, (2, cin, h, w), &dev).unwrap()).unwrap();
            let a = mine.forward(x.as_tensor()).unwrap();
            let b = stock.forward(x.as_tensor()).unwrap();
            assert_eq!(a.dims(), b.dims());
            let weights = Tensor::randn(0f64, 1.0, a.shape(), &dev).unwrap();
            let ga = (&a * &weights).unwrap().sum_all().unwrap().backward().unwrap();
            let gb = (&b * &weights).unwrap().sum_all().unwrap().backward().unwrap();
            let close = |p: &Tensor, q: &Tensor, what: &str| {
                let d = (p - q).unwrap().abs().unwrap().max_all().unwrap().to_scalar::<f64>().unwrap();
                assert!(d < 1e-10, "{cin}->{cout} {h}x{w} k{k} s{s}: {what} differs by {d}");
            };
            close(&a, &b, "output");
            close(ga.get(x.as_tensor()).unwrap(), gb.get(x.as_tensor()).unwrap(), "dx");
            close(ga.get(mine.weight()).unwrap(), gb.get(mine.weight()).unwrap(), "dW");
        }
    }

    /// Both gradients of the im2col conv against central finite differences, at odd sizes and
    /// stride 2 too (where candle's own conv cannot serve as the reference).
    #[test]
    fn gradients_match_finite_differences() {
        let dev = Device::Cpu;
        for (cin, cout, h, w, k, s) in [(2, 3, 5, 7, 3, 2), (3, 2, 4, 5, 3, 1), (2, 2, 5, 5, 1, 2)] {
            let vm = VarMap::new();
            let conv =
                Conv::new(cin, cout, k, s, true, VarBuilder::from_varmap(&vm, DType::F64, &dev)).unwrap();
            for var in vm.all_vars() {
                var.set(&Tensor::randn(0f64, 1.0, var.shape(), &dev).unwrap()).unwrap();
            }
            let x = Tensor::randn(0f64, 1.0, (1, cin, h, w), &dev).unwrap();
            crate::ops::tests::check_grad(&x, &|t| conv.forward(t).unwrap());
            let weight = conv.weight().clone();
            let w0 = weight.copy().unwrap();
            crate::ops::tests::check_grad(&w0, &|wt| {
                let probe = Conv { weight: wt.clone(), ..conv.clone() };
                probe.forward(&x).unwrap()
            });
        }
    }
}
