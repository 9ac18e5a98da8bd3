//! 2D convolution over the `gemm` crate (stub: the interface the model codes against).

use candle_core::{Result, Tensor};

/// `x [B, Cin, H, W]` * `weight [Cout, Cin, k, k]` → `[B, Cout, Ho, Wo]` with
/// `Ho = (H + 2·padding − k) / stride + 1` (likewise `Wo`); f32 or f64; differentiable in `x`
/// and `weight`.
pub fn conv2d(x: &Tensor, weight: &Tensor, stride: usize, padding: usize) -> Result<Tensor> {
    let _ = (x, weight, stride, padding);
    candle_core::bail!("kernels::conv2d: not implemented yet")
}
