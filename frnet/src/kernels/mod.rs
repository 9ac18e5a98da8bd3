//! Hand-written CPU kernels for the model's hot paths (the CPU-speed issue), each a candle
//! custom op with its own backward pass so that candle stays the tensor and autograd framework:
//!
//! - [`conv2d`]: 2D convolution as shifted matrix products over the `gemm` crate (no im2col
//!   buffer), forward, input gradient and weight gradient.
//! - [`batch_norm_train`] / [`batch_norm_eval`]: BatchNorm fused with the residual add and the
//!   activation that follows it, one pass over memory forward and two backward, where candle's
//!   composite BatchNorm keeps ~6 full-size intermediates per layer alive for the backward.
//!
//! [`profile`] counts the wall time spent in each family, for the benchmarks.
//!
//! `../shared/design/cpu-performance.md` has the measurements that motivated each.

mod batch_norm;
mod conv;
pub mod profile;

pub use batch_norm::{batch_norm_eval, batch_norm_train, Act};
pub use conv::{conv2d, conv2d_grad_input, conv2d_grad_weight};
