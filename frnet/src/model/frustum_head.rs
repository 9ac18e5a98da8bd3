//! The auxiliary frustum heads (paper §3.6 "frustum-level supervision"; design §3.4): a 1×1 conv
//! with bias to the class logits on backbone outputs 0, 2, 3 and 4, trained against the
//! full-resolution frustum pseudo-labels. Per-pixel models predict with head 0.

use candle_core::{Module, Result, Tensor};
use candle_nn::VarBuilder;

use super::conv::Conv;

#[derive(Debug, Clone)]
pub struct FrustumHead {
    /// Which backbone output the head reads.
    pub level: usize,
    conv_seg: Conv,
}

impl FrustumHead {
    pub fn new(level: usize, in_channels: usize, classes: usize, vb: VarBuilder) -> Result<Self> {
        let conv_seg = Conv::new(in_channels, classes, 1, 1, true, vb.pp("conv_seg"))?;
        Ok(Self { level, conv_seg })
    }

    /// # Shapes
    /// `[B, C, H, W]` → `[B, classes, H, W]`
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.conv_seg.forward(x)
    }
}
