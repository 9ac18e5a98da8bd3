//! The building blocks every FRNet module uses (design §3): BatchNorm with eps 1e-3 and momentum
//! 0.01, HardSwish in 2D, ReLU on points, bias-free layers followed by BN.

use candle_core::{Module, ModuleT, Result, Tensor};
use candle_nn::{BatchNorm, BatchNormConfig, Linear, VarBuilder};

use super::conv::Conv;

/// BatchNorm as the authors configure it: eps 1e-3 and `momentum` (0.01 in their configs,
/// [`super::ModelConfig::bn_momentum`]); candle's momentum has PyTorch's meaning,
/// `running = (1 − m)·running + m·batch`.
pub fn batch_norm(channels: usize, momentum: f64, vb: VarBuilder) -> Result<BatchNorm> {
    let cfg = BatchNormConfig { eps: 1e-3, remove_mean: true, affine: true, momentum };
    candle_nn::batch_norm(channels, cfg, vb)
}

/// mmcv's HSwish, `x · ReLU6(x + 3) / 6`.
pub fn hswish(x: &Tensor) -> Result<Tensor> {
    x * ((x + 3.0)?.clamp(0f32, 6f32)? / 6.0)?
}

/// The activation after a 2D conv.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Act {
    HSwish,
    None,
}

/// mmcv's ConvModule: a bias-free conv, BN and an activation (`conv`, `bn`).
#[derive(Debug, Clone)]
pub struct ConvBnAct {
    pub conv: Conv,
    pub bn: BatchNorm,
    pub act: Act,
}

impl ConvBnAct {
    /// A `k × k` conv with "same" padding at stride 1 (halving at stride 2).
    pub fn new(
        cin: usize,
        cout: usize,
        k: usize,
        stride: usize,
        act: Act,
        bn: f64,
        vb: VarBuilder,
    ) -> Result<Self> {
        let conv = Conv::new(cin, cout, k, stride, false, vb.pp("conv"))?;
        Ok(Self { conv, bn: batch_norm(cout, bn, vb.pp("bn"))?, act })
    }

    /// # Shapes
    /// `[B, cin, H, W]` → `[B, cout, H/stride, W/stride]`
    pub fn forward_t(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        let y = self.bn.forward_t(&self.conv.forward(x)?, train)?;
        match self.act {
            Act::HSwish => hswish(&y),
            Act::None => Ok(y),
        }
    }
}

/// A point-wise MLP layer: bias-free Linear, BN over all points of the batch, ReLU
/// (`nn.Sequential(Linear, BN, ReLU)`, so the weights are `0.weight`, `1.weight`, …).
#[derive(Debug, Clone)]
pub struct LinearBnRelu {
    pub linear: Linear,
    pub bn: BatchNorm,
}

impl LinearBnRelu {
    pub fn new(cin: usize, cout: usize, bn: f64, vb: VarBuilder) -> Result<Self> {
        let linear = candle_nn::linear_no_bias(cin, cout, vb.pp(0))?;
        Ok(Self { linear, bn: batch_norm(cout, bn, vb.pp(1))? })
    }

    /// # Shapes
    /// `[N, cin]` → `[N, cout]`
    pub fn forward_t(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        self.bn.forward_t(&self.linear.forward(x)?, train)?.relu()
    }
}

/// A stack of [`LinearBnRelu`] layers `c[0] → c[1] → …`, named `0`, `1`, ….
#[derive(Debug, Clone)]
pub struct Mlp {
    pub layers: Vec<LinearBnRelu>,
}

impl Mlp {
    pub fn new(channels: &[usize], bn: f64, vb: VarBuilder) -> Result<Self> {
        let layers =
            channels.windows(2).enumerate().map(|(i, c)| LinearBnRelu::new(c[0], c[1], bn, vb.pp(i)));
        Ok(Self { layers: layers.collect::<Result<_>>()? })
    }

    pub fn forward_t(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        self.layers.iter().try_fold(x.clone(), |x, l| l.forward_t(&x, train))
    }
}

/// A stack of 3×3 [`ConvBnAct`] (HardSwish) layers `c[0] → c[1] → …`, named `0`, `1`, ….
#[derive(Debug, Clone)]
pub struct ConvStack {
    pub layers: Vec<ConvBnAct>,
}

impl ConvStack {
    pub fn new(channels: &[usize], bn: f64, vb: VarBuilder) -> Result<Self> {
        let layers = channels
            .windows(2)
            .enumerate()
            .map(|(i, c)| ConvBnAct::new(c[0], c[1], 3, 1, Act::HSwish, bn, vb.pp(i)));
        Ok(Self { layers: layers.collect::<Result<_>>()? })
    }

    pub fn forward_t(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        self.layers.iter().try_fold(x.clone(), |x, l| l.forward_t(&x, train))
    }
}
