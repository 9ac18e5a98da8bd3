//! FRHead, the point-wise main head (paper §3.5 eq. 9; design §3.3): the fused frustum features
//! back-projected to points, then four MLPs with additive skips from the point fusion and the
//! encoder (the skip is added after the ReLU), and a linear classifier.

use candle_core::{Module, Result, Tensor};
use candle_nn::{Linear, VarBuilder};

use super::layers::LinearBnRelu;

#[derive(Debug, Clone)]
pub struct PointHead {
    mlps: Vec<LinearBnRelu>,
    conv_seg: Linear,
}

impl PointHead {
    /// `widths` = [in, Q_fused, P3, P2, P1] channels: 128, 128, 256, 128, 64 in the paper model.
    pub fn new(widths: [usize; 5], classes: usize, bn: f64, vb: VarBuilder) -> Result<Self> {
        let mlps = (0..4).map(|i| LinearBnRelu::new(widths[i], widths[i + 1], bn, vb.pp("mlps").pp(i)));
        Ok(Self {
            mlps: mlps.collect::<Result<_>>()?,
            conv_seg: candle_nn::linear(widths[4], classes, vb.pp("conv_seg"))?,
        })
    }

    /// # Shapes
    /// `pixels [N, in]` (X_fused read at each point), `skips` = [Q_fused, P3, P2, P1] → `[N, classes]`
    pub fn forward_t(&self, pixels: &Tensor, skips: [&Tensor; 4], train: bool) -> Result<Tensor> {
        let mut h = pixels.clone();
        for (mlp, skip) in self.mlps.iter().zip(skips) {
            h = (mlp.forward_t(&h, train)? + skip)?;
        }
        self.conv_seg.forward(&h)
    }
}
