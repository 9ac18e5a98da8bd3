//! The Fusion Head (paper §3.5, eqs. 7–9; design §3.2 "head fusion"): every level's frustum
//! features, upsampled to full resolution, are fused by two convs; every level's point features
//! by two MLPs.

use candle_core::{Result, Tensor};
use candle_nn::VarBuilder;

use super::layers::{ConvStack, Mlp};
use crate::ops::upsample_bilinear;

/// 2D head fusion: `[X0, X1↑, …, X4↑]` (640 ch) → 256 → 128.
#[derive(Debug, Clone)]
pub struct FrustumFusion {
    convs: ConvStack,
}

impl FrustumFusion {
    pub fn new(in_channels: usize, channels: &[usize], bn: f64, vb: VarBuilder) -> Result<Self> {
        let mut c = vec![in_channels];
        c.extend(channels);
        Ok(Self { convs: ConvStack::new(&c, bn, vb)? })
    }

    /// `levels` at full resolution already (bilinearly upsampled) → `[B, out, H, W]`.
    pub fn forward_t(&self, levels: &[Tensor], train: bool) -> Result<Tensor> {
        self.convs.forward_t(&Tensor::cat(levels, 1)?, train)
    }
}

/// Point head fusion: `[Q0, …, Q4]` (640 ch) → 256 → 128.
#[derive(Debug, Clone)]
pub struct PointFusion {
    mlp: Mlp,
}

impl PointFusion {
    pub fn new(in_channels: usize, channels: &[usize], bn: f64, vb: VarBuilder) -> Result<Self> {
        let mut c = vec![in_channels];
        c.extend(channels);
        Ok(Self { mlp: Mlp::new(&c, bn, vb)? })
    }

    pub fn forward_t(&self, levels: &[Tensor], train: bool) -> Result<Tensor> {
        self.mlp.forward_t(&Tensor::cat(levels, 1)?, train)
    }
}

/// Bilinear (align_corners=True) upsampling of every level to `height × width`.
pub fn upsample_levels(levels: &[Tensor], height: usize, width: usize) -> Result<Vec<Tensor>> {
    levels.iter().map(|x| upsample_bilinear(x, height, width)).collect()
}
