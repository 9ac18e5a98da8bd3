//! FRNet's training losses and their 2D target (design `frnet-architecture.md` §2, §4).
//!
//! Total = CE_point + Σ over the 4 auxiliary heads [CE_2D + 1.5·Lovász_2D + 1.0·Boundary_2D], each
//! 2D head trained against the full-resolution [`frustum_pseudo_labels`] map.
//!
//! - [`cross_entropy`] / [`cross_entropy_2d`]: mmdet-style CE with an ignore index; the authors'
//!   [`CeReduction::AllElements`] divides by all elements, ignored ones included.
//! - [`lovasz_softmax`]: mmdet3d's Lovász-softmax ("present" classes, ignored pixels dropped).
//! - [`boundary_loss`]: BF1 boundary loss, ignore channel included.
//! - [`frustum_pseudo_labels`]: per-cell majority vote of the point labels (host code).
//!
//! Every loss takes logits of any float dtype on any device and returns a rank-0 tensor. Only
//! candle ops with verified backward passes are used (`cpu-performance.md` §1): `log_softmax` /
//! `softmax` (never `softmax_last_dim`), `gather`, `index_select`; the boundary pool's arg-max and
//! the Lovász sort run on the host (never `max_pool2d`, `cumsum` or `scatter_add` in the graph).

mod boundary_loss;
mod cross_entropy;
mod lovasz;
mod pseudo_label;
#[cfg(test)]
mod tests;

pub use boundary_loss::{boundary_loss, boundary_loss_skipping};
pub use cross_entropy::{cross_entropy, cross_entropy_2d, CeReduction};
pub use lovasz::lovasz_softmax;
pub use pseudo_label::{frustum_pseudo_labels, frustum_votes};
