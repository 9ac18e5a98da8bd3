//! Frustum Feature Encoder (paper §3.3, eq. 2; design §3.1): per-point MLPs on
//! `[x, y, z, i, ‖xyz‖, xyz − x̄ȳz̄]` with the cell mean as cluster centre, then max-pooling of the
//! point features into their frustum cells and a compression of the cell features.

use candle_core::{Module, ModuleT, Result, Tensor};
use candle_nn::{Linear, VarBuilder};

use super::layers::{batch_norm, BatchNorm, LinearBnRelu};
use super::ModelConfig;
use crate::ops::{scatter_max, scatter_mean, FrustumIndex};

/// What the encoder hands on: skips for the point head, point features for the backbone, and the
/// compressed cell features that become the first frustum image.
#[derive(Debug, Clone)]
pub struct EncoderOutput {
    /// P1, P2, P3: outputs of the first three MLP layers (64, 128, 256 channels).
    pub skips: [Tensor; 3],
    /// P4: the last linear's output, `[N, 256]`.
    pub point_feats: Tensor,
    /// Compressed cell features, `[M, 16]`.
    pub cell_feats: Tensor,
}

#[derive(Debug, Clone)]
pub struct FrustumEncoder {
    pre_norm: BatchNorm,
    layers: Vec<LinearBnRelu>,
    last: Linear,
    compression: Linear,
}

impl FrustumEncoder {
    pub fn new(vb: VarBuilder, cfg: &ModelConfig) -> Result<Self> {
        let input = cfg.point_features + 4;
        let c = &cfg.encoder_channels;
        let widths = [input, c[0], c[1], c[2]];
        let layers = (0..3).map(|i| {
            LinearBnRelu::new(widths[i], widths[i + 1], cfg.bn_momentum, vb.pp("feat_layers").pp(i))
        });
        Ok(Self {
            pre_norm: batch_norm(input, cfg.bn_momentum, vb.pp("pre_norm"))?,
            layers: layers.collect::<Result<_>>()?,
            last: candle_nn::linear(c[2], c[3], vb.pp("feat_layers").pp(3))?,
            compression: candle_nn::linear(
                c[3],
                cfg.compression_channels,
                vb.pp("compression_layers").pp(0),
            )?,
        })
    }

    /// # Shapes
    /// `points [N, F]` (x, y, z, intensity, …) with `index` at stride 1 → see [`EncoderOutput`].
    pub fn forward_t(&self, points: &Tensor, index: &FrustumIndex, train: bool) -> Result<EncoderOutput> {
        let xyz = points.narrow(1, 0, 3)?;
        let dist = xyz.sqr()?.sum_keepdim(1)?.sqrt()?; // [N, 1]
        let centre = scatter_mean(&xyz, index)?.index_select(index.point_cell_tensor(), 0)?;
        let offset = (&xyz - centre)?;
        let x = Tensor::cat(&[points, &dist, &offset], 1)?; // [N, F + 4]
        let x = self.pre_norm.forward_t(&x, train)?;
        let p1 = self.layers[0].forward_t(&x, train)?;
        let p2 = self.layers[1].forward_t(&p1, train)?;
        let p3 = self.layers[2].forward_t(&p2, train)?;
        let p4 = self.last.forward(&p3)?;
        let cells = scatter_max(&p4, index)?; // [M, 256]
        let cell_feats = self.compression.forward(&cells)?.relu()?; // [M, 16]
        Ok(EncoderOutput { skips: [p1, p2, p3], point_feats: p4, cell_feats })
    }
}
