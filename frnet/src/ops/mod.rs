//! Frustum-range operators (paper §3.3 "Operator Representation": Flat, Inflat, MLP).
//!
//! - [`FrustumIndex`]: the cell indexing of one batch at one stride — unique (batch, row, col)
//!   cells in `torch.unique` order, the inverse index of every point, and the pixel of every cell.
//!   Built once per batch on the host; stride-s cells reuse the stride-1 coordinates divided by s
//!   (design §10), there is no re-projection.
//! - [`scatter_max`]: point features → cell features by max (the paper's Flat pooling), with an
//!   exact backward (ties go to the first point of the cell, as torch_scatter).
//! - [`points_to_image_max`]: the same max written straight into the NCHW image.
//! - [`scatter_mean`]: point features → cell mean (cluster centres).
//! - [`cells_to_image`]: cell features → a dense NCHW image, empty pixels 0 (frustum→pixel).
//! - [`gather_points`]: an NCHW image → one row per point (the paper's Inflat, pixel→point).
//! - [`upsample_bilinear`]: align_corners=True bilinear upsampling as two matrix products, because
//!   candle's `upsample_bilinear2d` has no backward pass on CPU.
//!
//! The five point/cell/pixel maps are custom ops over the index's CSR (`kernels`): they read and
//! write NCHW in place of permuted copies, and each backward is one rayon pass whose tasks own
//! their output rows or planes, because candle's `index_add` (the backward of `index_select`) is
//! single-threaded.
//!
//! candle's stock `scatter_add`/`scatter` backward passes are wrong on CPU
//! (`../shared/design/cpu-performance.md`); nothing here uses them.

mod cells;
mod gather;
mod kernels;
mod scatter_max;
mod upsample;

#[cfg(test)]
mod compare_tests;
#[cfg(test)]
pub(crate) mod tests;

pub use cells::FrustumIndex;
pub use gather::{cells_to_image, gather_points, scatter_mean};
pub use scatter_max::{points_to_image_max, scatter_max};
pub use upsample::{bilinear_matrix, upsample_bilinear};
