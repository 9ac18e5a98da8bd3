//! Frustum-Point fusion (paper §3.4; design §3.2 "after each stage"): frustum-to-point fusion
//! updates the point features from the stage's image, point-to-frustum fusion pools them back
//! into the image, and a residual attention gates the fused image.

use candle_core::{Result, Tensor};
use candle_nn::VarBuilder;

use super::layers::{Act, ConvBnAct, LinearBnRelu};
use crate::ops::{gather_points, points_to_image_max, FrustumIndex};

/// Frustum-to-point fusion: `Q ← MLP([Inflat(Y); Q])`.
#[derive(Debug, Clone)]
pub struct FrustumToPoint {
    mlp: LinearBnRelu,
}

impl FrustumToPoint {
    pub fn new(
        image_channels: usize,
        point_channels: usize,
        out: usize,
        bn: f64,
        vb: VarBuilder,
    ) -> Result<Self> {
        Ok(Self { mlp: LinearBnRelu::new(image_channels + point_channels, out, bn, vb)? })
    }

    /// # Shapes
    /// `image [B, C, h, w]`, `points [N, Cq]` → `[N, out]`
    pub fn forward_t(
        &self,
        image: &Tensor,
        points: &Tensor,
        index: &FrustumIndex,
        train: bool,
    ) -> Result<Tensor> {
        let from_image = gather_points(image, index)?;
        self.mlp.forward_t(&Tensor::cat(&[&from_image, points], 1)?, train)
    }
}

/// Point-to-frustum fusion: `Z = Conv([Flat(Q); Y])`, the points max-pooled into the image.
#[derive(Debug, Clone)]
pub struct PointToFrustum {
    conv: ConvBnAct,
}

impl PointToFrustum {
    pub fn new(
        point_channels: usize,
        image_channels: usize,
        out: usize,
        bn: f64,
        vb: VarBuilder,
    ) -> Result<Self> {
        Ok(Self { conv: ConvBnAct::new(point_channels + image_channels, out, 3, 1, Act::HSwish, bn, vb)? })
    }

    /// # Shapes
    /// `points [N, Cq]`, `image [B, C, h, w]` → `[B, out, h, w]`
    pub fn forward_t(
        &self,
        points: &Tensor,
        image: &Tensor,
        index: &FrustumIndex,
        train: bool,
    ) -> Result<Tensor> {
        let pooled = points_to_image_max(points, index)?;
        self.conv.forward_t(&Tensor::cat(&[&pooled, image], 1)?, train)
    }
}

/// Residual attention: `A = σ(BN(conv(HSwish(BN(conv(Z))))))`, output `Z·A + Y`.
#[derive(Debug, Clone)]
pub struct ResidualAttention {
    conv1: ConvBnAct,
    conv2: ConvBnAct,
}

impl ResidualAttention {
    pub fn new(channels: usize, bn: f64, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            conv1: ConvBnAct::new(channels, channels, 3, 1, Act::HSwish, bn, vb.pp(0))?,
            conv2: ConvBnAct::new(channels, channels, 3, 1, Act::Sigmoid, bn, vb.pp(1))?,
        })
    }

    /// # Shapes
    /// `fused [B, C, h, w]`, `stage [B, C, h, w]` → `[B, C, h, w]`
    pub fn forward_t(&self, fused: &Tensor, stage: &Tensor, train: bool) -> Result<Tensor> {
        let a = self.conv2.forward_t(&self.conv1.forward_t(fused, train)?, train)?;
        (fused * a)? + stage
    }
}

/// The whole fusion after one stage.
#[derive(Debug, Clone)]
pub struct StageFusion {
    pub to_point: FrustumToPoint,
    pub to_frustum: PointToFrustum,
    pub attention: ResidualAttention,
}

impl StageFusion {
    /// Returns the new image `X_i` and point features `Q_i` from the stage output `Y` and `Q_{i−1}`.
    pub fn forward_t(
        &self,
        stage: &Tensor,
        points: &Tensor,
        index: &FrustumIndex,
        train: bool,
    ) -> Result<(Tensor, Tensor)> {
        let q = self.to_point.forward_t(stage, points, index, train)?;
        let z = self.to_frustum.forward_t(&q, stage, index, train)?;
        Ok((self.attention.forward_t(&z, stage, train)?, q))
    }
}
