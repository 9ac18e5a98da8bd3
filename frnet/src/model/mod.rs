//! FRNet (paper §3; design §3): the Frustum Feature Encoder, the 2D backbone with frustum-point
//! fusion after every stage, the fusion head, the point-wise main head and the auxiliary frustum
//! heads, plus the ablation variants of Tab. 4 and the range-view baseline of Fig. 2.
//!
//! Weight names follow the authors' module tree (`voxel_encoder`, `backbone`, `decode_head`,
//! `auxiliary_head.i`) so that a converted official checkpoint could one day load by name.

mod backbone;
mod config;
pub mod conv;
pub mod flops;
mod frustum_encoder;
mod frustum_head;
mod fusion;
mod fusion_head;
pub mod init;
mod layers;
pub mod memory;
mod point_head;

#[cfg(test)]
mod tests;

use std::collections::HashMap;

use candle_core::{DType, Device, Result, Tensor};
use candle_nn::{VarBuilder, VarMap};

pub use backbone::{BasicBlock, Stage};
pub use config::{ModelConfig, Representation};
pub use frustum_encoder::{EncoderOutput, FrustumEncoder};
pub use frustum_head::FrustumHead;
pub use fusion::{FrustumToPoint, PointToFrustum, ResidualAttention, StageFusion};
pub use fusion_head::{FrustumFusion, PointFusion};
pub use layers::{batch_norm, hswish, Act, BatchNorm, ConvBnAct, LinearBnRelu};
pub use point_head::PointHead;

use self::layers::{ConvStack, LinearBnRelu as PointMlp};
use crate::batch::Batch;
use crate::ops::{cells_to_image, gather_points};
use crate::params::is_parameter;

/// What one forward pass produces.
#[derive(Debug, Clone)]
pub struct FrnetOutput {
    /// Per-point logits `[N, classes]` of the main head; `None` for per-pixel models.
    pub points: Option<Tensor>,
    /// `(backbone level, logits [B, classes, H, W])` of every frustum head that ran. Training
    /// runs all of them; evaluation only head 0 of a per-pixel model.
    pub frustum: Vec<(usize, Tensor)>,
}

impl FrnetOutput {
    /// Logits of the frustum head on `level`.
    pub fn frustum_level(&self, level: usize) -> Option<&Tensor> {
        self.frustum.iter().find(|(l, _)| *l == level).map(|(_, t)| t)
    }
}

/// The point branch that exists only with frustum-point fusion (Tab. 4 "FP").
#[derive(Debug, Clone)]
struct PointBranch {
    point_stem: PointMlp,
    fusion_stem: PointToFrustum,
    fusions: Vec<StageFusion>,
    point_fusion: Option<PointFusion>,
    head: PointHead,
}

/// The whole network.
#[derive(Debug, Clone)]
pub struct Frnet {
    pub cfg: ModelConfig,
    encoder: Option<FrustumEncoder>,
    stem: ConvStack,
    stages: Vec<Stage>,
    points: Option<PointBranch>,
    frustum_fusion: Option<FrustumFusion>,
    heads: Vec<FrustumHead>,
}

impl Frnet {
    pub fn new(vb: VarBuilder, cfg: &ModelConfig) -> Result<Self> {
        cfg.validate().map_err(candle_core::Error::msg)?;
        let bb = vb.pp("backbone");
        let c = cfg.channels;
        let bn = cfg.bn_momentum;
        let enc = &cfg.encoder_channels;
        let (encoder, stem_in) = match cfg.representation {
            Representation::Frustum => {
                (Some(FrustumEncoder::new(vb.pp("voxel_encoder"), cfg)?), cfg.compression_channels)
            }
            Representation::Range => (None, cfg.point_features + 1),
        };
        let stem = backbone::stem(stem_in, cfg, bb.pp("stem"))?;
        let stages = backbone::stages(cfg, bb.pp("res_layers"))?;
        let stem_out = *cfg.stem_channels.last().unwrap();
        let levels = cfg.blocks.len();
        let points = if cfg.point_fusion {
            let fusions = (0..levels).map(|i| {
                Ok(StageFusion {
                    to_point: FrustumToPoint::new(c, c, c, bn, bb.pp("point_fusion_layers").pp(i))?,
                    to_frustum: PointToFrustum::new(c, c, c, bn, bb.pp("pixel_fusion_layers").pp(i))?,
                    attention: ResidualAttention::new(c, bn, bb.pp("attention_layers").pp(i))?,
                })
            });
            let point_fusion = if cfg.fusion_head {
                Some(PointFusion::new(
                    c * (levels + 1),
                    &cfg.point_fuse_channels,
                    bn,
                    bb.pp("point_fuse_layers"),
                )?)
            } else {
                None
            };
            let q_fused = if cfg.fusion_head { *cfg.point_fuse_channels.last().unwrap() } else { c };
            let x_fused = if cfg.fusion_head { *cfg.fuse_channels.last().unwrap() } else { c };
            Some(PointBranch {
                point_stem: PointMlp::new(stem_out + enc[3], c, bn, bb.pp("point_stem"))?,
                fusion_stem: PointToFrustum::new(c, stem_out, c, bn, bb.pp("fusion_stem"))?,
                fusions: fusions.collect::<Result<_>>()?,
                point_fusion,
                head: PointHead::new(
                    [x_fused, q_fused, enc[2], enc[1], enc[0]],
                    cfg.num_classes,
                    bn,
                    vb.pp("decode_head"),
                )?,
            })
        } else {
            None
        };
        // Per-pixel models (no FP) keep the 2D head fusion: it is the CENet-style decoder the
        // first row of Tab. 4 runs on. With FP, "FH" switches it.
        let frustum_fusion = if cfg.fusion_head || !cfg.point_fusion {
            Some(FrustumFusion::new(cfg.fuse_in_channels(), &cfg.fuse_channels, bn, bb.pp("fuse_layers"))?)
        } else {
            None
        };
        let fused = if frustum_fusion.is_some() { *cfg.fuse_channels.last().unwrap() } else { c };
        let heads = if cfg.frustum_supervision || cfg.predicts_pixels() {
            let mut levels = cfg.aux_heads.clone();
            if !cfg.frustum_supervision {
                levels.retain(|&l| l == 0);
            }
            let mk = |(i, &level): (usize, &usize)| {
                let cin = if level == 0 { fused } else { c };
                FrustumHead::new(level, cin, cfg.num_classes, vb.pp("auxiliary_head").pp(i))
            };
            levels.iter().enumerate().map(mk).collect::<Result<_>>()?
        } else {
            Vec::new()
        };
        Ok(Self { cfg: cfg.clone(), encoder, stem, stages, points, frustum_fusion, heads })
    }

    /// Runs the network on a batch. `train` selects batch statistics in BN and runs every
    /// auxiliary head; evaluation runs only the head that predicts.
    pub fn forward_t(&self, batch: &Batch, train: bool) -> Result<FrnetOutput> {
        let idx0 = batch.cells(1);
        let (h, w) = (self.cfg.grid.height, self.cfg.grid.width);
        // The first frustum image: [B, 16, H, W] from the encoder, or the range image.
        let (image, encoded) = match &self.encoder {
            Some(enc) => {
                let e = enc.forward_t(&batch.points, idx0, train)?;
                (cells_to_image(&e.cell_feats, idx0)?, Some(e))
            }
            None => (batch.range_image()?.clone(), None),
        };
        let mut x = self.stem.forward_t(&image, train)?; // [B, 128, H, W]
        let mut q = None;
        if let (Some(pb), Some(e)) = (&self.points, &encoded) {
            let from_image = gather_points(&x, idx0)?;
            let q0 = pb.point_stem.forward_t(&Tensor::cat(&[&from_image, &e.point_feats], 1)?, train)?;
            x = pb.fusion_stem.forward_t(&q0, &x, idx0, train)?;
            q = Some(q0);
        }
        let mut xs = vec![x.clone()];
        let mut qs: Vec<Tensor> = q.iter().cloned().collect();
        for (i, (stage, stride)) in self.stages.iter().zip(self.cfg.stage_strides()).enumerate() {
            let y = stage.forward_t(&x, train)?;
            x = match (&self.points, &q) {
                (Some(pb), Some(qp)) => {
                    let (xi, qi) = pb.fusions[i].forward_t(&y, qp, batch.cells(stride), train)?;
                    q = Some(qi.clone());
                    qs.push(qi);
                    xi
                }
                _ => y,
            };
            xs.push(x.clone());
        }
        // Every level at full resolution: the fusion head's input and the heads' outputs.
        let ups = fusion_head::upsample_levels(&xs, h, w)?;
        let fused = match &self.frustum_fusion {
            Some(f) => f.forward_t(&ups, train)?,
            None => ups.last().unwrap().clone(),
        };
        let points = match (&self.points, &encoded) {
            (Some(pb), Some(e)) => {
                let q_fused = match &pb.point_fusion {
                    Some(f) => f.forward_t(&qs, train)?,
                    None => qs.last().unwrap().clone(),
                };
                let pixels = gather_points(&fused, idx0)?;
                let [p1, p2, p3] = &e.skips;
                Some(pb.head.forward_t(&pixels, [&q_fused, p3, p2, p1], train)?)
            }
            _ => None,
        };
        let mut frustum = Vec::new();
        for head in &self.heads {
            if !train && (points.is_some() || head.level != 0) {
                continue;
            }
            let input = if head.level == 0 { &fused } else { &ups[head.level] };
            frustum.push((head.level, head.forward(input)?));
        }
        Ok(FrnetOutput { points, frustum })
    }

    /// Per-point class scores for evaluation: the main head's logits, or, for per-pixel models,
    /// head 0's logits `[B, K, H, W]` (the caller runs KNN).
    pub fn predict_logits(&self, batch: &Batch) -> Result<Tensor> {
        let out = self.forward_t(batch, false)?;
        match out.points {
            Some(p) => Ok(p),
            None => out.frustum_level(0).cloned().ok_or_else(|| candle_core::Error::msg("no head 0")),
        }
    }
}

/// The one model constructor: `cfg`'s variables in a fresh [`VarMap`], filled with
/// [`init::initialise`]'s weights for `seed` (or left as built with `None`, for a checkpoint or
/// a copy to fill).
pub fn build_model(cfg: &ModelConfig, seed: Option<u64>, device: &Device) -> Result<(VarMap, Frnet)> {
    let varmap = VarMap::new();
    let model = Frnet::new(VarBuilder::from_varmap(&varmap, DType::F32, device), cfg)?;
    if let Some(seed) = seed {
        init::initialise(&varmap, seed)?;
    }
    Ok((varmap, model))
}

/// A second [`Frnet`] over the same storage as `varmap`'s variables for inference: parameters are
/// detached, so no op records its inputs and every activation is freed as soon as the next layer
/// has read it (candle has no `no_grad` mode; over the variables themselves an evaluation
/// forward keeps the whole graph alive until its output is dropped — several GB for the paper
/// model). Weight updates of the training model show through; BN running statistics are shared.
pub fn inference_model(varmap: &VarMap, cfg: &ModelConfig, device: &Device) -> Result<Frnet> {
    let tensors: HashMap<String, Tensor> = varmap
        .data()
        .lock()
        .unwrap()
        .iter()
        .map(|(name, var)| {
            let t = if is_parameter(name) { var.as_tensor().detach() } else { var.as_tensor().clone() };
            (name.clone(), t)
        })
        .collect();
    Frnet::new(VarBuilder::from_tensors(tensors, DType::F32, device), cfg)
}
