//! FRNet's training objective (design §4): point CE on the main head plus, on every auxiliary
//! frustum head, CE + 1.5·Lovász + 1.0·boundary against the frustum pseudo-labels. Per-pixel
//! models (Tab. 4 row 1, the range-view baseline) train head 0 with the 2D terms only.

use candle_core::{Result, Tensor};
use serde::Serialize;

use super::LossConfig;
use crate::batch::Batch;
use crate::loss::{boundary_loss, boundary_loss_skipping, cross_entropy, cross_entropy_2d, lovasz_softmax};
use crate::model::FrnetOutput;

/// The loss terms of one step, for logging.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct LossParts {
    pub total: f64,
    pub point_ce: f64,
    pub frustum_ce: f64,
    pub lovasz: f64,
    pub boundary: f64,
}

impl LossParts {
    /// The terms in words, for a message about a loss that is not finite.
    pub fn describe(&self) -> String {
        format!(
            "point CE {}, frustum CE {}, Lovász {}, boundary {}",
            self.point_ce, self.frustum_ce, self.lovasz, self.boundary
        )
    }
}

/// The total loss and its parts. The batch must carry labels.
pub fn frnet_loss(
    out: &FrnetOutput,
    batch: &Batch,
    cfg: &LossConfig,
    ignore: u32,
) -> Result<(Tensor, LossParts)> {
    objective(out, batch, cfg, ignore, false)
}

/// [`frnet_loss`] on scans whose ignore labels mean "unknown" (rejected pseudo-labels in a mixed
/// scan): ignore points cast no frustum vote ([`crate::loss::frustum_votes`]) and the boundary
/// loss neither trains the ignore channel nor scores ignore pixels
/// ([`crate::loss::boundary_loss_skipping`]). CE and Lovász skip ignore in both.
pub fn frnet_loss_pseudo(
    out: &FrnetOutput,
    batch: &Batch,
    cfg: &LossConfig,
    ignore: u32,
) -> Result<(Tensor, LossParts)> {
    objective(out, batch, cfg, ignore, true)
}

fn objective(
    out: &FrnetOutput,
    batch: &Batch,
    cfg: &LossConfig,
    ignore: u32,
    pseudo: bool,
) -> Result<(Tensor, LossParts)> {
    let dev = batch.points.device();
    let mut total = Tensor::zeros((), batch.points.dtype(), dev)?;
    let mut parts = LossParts::default();
    if let Some(logits) = &out.points {
        let target = batch.label_tensor()?.ok_or_else(|| candle_core::Error::msg("batch has no labels"))?;
        let ce = cross_entropy(logits, &target, ignore, cfg.ce_reduction)?;
        parts.point_ce = ce.to_scalar::<f32>()? as f64;
        total = (total + (ce * cfg.point_ce)?)?;
    }
    if !out.frustum.is_empty() {
        let target = batch
            .pixel_label_tensor_voting(!pseudo)?
            .ok_or_else(|| candle_core::Error::msg("batch has no labels"))?;
        for (_, logits) in &out.frustum {
            let ce = cross_entropy_2d(logits, &target, ignore, cfg.ce_reduction)?;
            let lz = lovasz_softmax(logits, &target, ignore)?;
            let bd = if pseudo {
                boundary_loss_skipping(logits, &target, ignore)?
            } else {
                boundary_loss(logits, &target)?
            };
            parts.frustum_ce += ce.to_scalar::<f32>()? as f64;
            parts.lovasz += lz.to_scalar::<f32>()? as f64;
            parts.boundary += bd.to_scalar::<f32>()? as f64;
            let head = ((ce * cfg.frustum_ce)? + (lz * cfg.lovasz)? + (bd * cfg.boundary)?)?;
            total = (total + head)?;
        }
    }
    parts.total = total.to_scalar::<f32>()? as f64;
    Ok((total, parts))
}
