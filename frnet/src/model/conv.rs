//! The model's convolution layer: a square kernel with "same"-style padding `k / 2`, stride 1
//! or 2, over [`crate::kernels::conv2d`] (shifted GEMMs, both gradients fast). candle 0.11's
//! stock conv2d backward runs its input gradient through a direct-loop `conv_transpose2d` ten
//! times slower than its forward (`../shared/design/cpu-performance.md` §2).

use candle_core::{Module, Result, Tensor};
use candle_nn::{Init, VarBuilder};

use crate::kernels;

/// A square-kernel convolution with "same"-style padding `k / 2`, stride 1 or 2; weight layout
/// `[Cout, Cin, k, k]`, bias `[Cout]`.
#[derive(Debug, Clone)]
pub struct Conv {
    weight: Tensor,
    bias: Option<Tensor>,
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
        Ok(Self { weight, bias, stride, padding: kernel / 2 })
    }

    pub fn weight(&self) -> &Tensor {
        &self.weight
    }
}

impl Module for Conv {
    /// # Shapes
    /// `[B, Cin, H, W]` → `[B, Cout, Ho, Wo]`
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let y = kernels::conv2d(x, &self.weight, self.stride, self.padding)?;
        match &self.bias {
            Some(bias) => y.broadcast_add(&bias.reshape((1, bias.dim(0)?, 1, 1))?),
            None => Ok(y),
        }
    }
}

#[cfg(test)]
mod tests {
    use candle_core::{DType, Device, Module, Tensor, Var};
    use candle_nn::{Conv2dConfig, VarBuilder, VarMap};

    use super::Conv;

    /// The layer equals candle's own conv2d layer, forward and both gradients, for odd sizes at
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

    /// Both gradients of the layer against central finite differences, at odd sizes and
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
