//! BatchNorm fused with residual add and activation (stub: the interface the model codes against).

use candle_core::{Result, Tensor};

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
    let _ = (x, weight, bias, residual, act, eps);
    candle_core::bail!("kernels::batch_norm_train: not implemented yet")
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
    let _ = (x, weight, bias, running_mean, running_var, residual, act, eps);
    candle_core::bail!("kernels::batch_norm_eval: not implemented yet")
}
