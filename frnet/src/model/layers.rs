//! The building blocks every FRNet module uses (design §3): BatchNorm with eps 1e-3 and momentum
//! 0.01, HardSwish in 2D, ReLU on points, bias-free layers followed by BN. BN runs as one fused
//! op with the residual add and activation after it ([`crate::kernels::batch_norm_train`]), which
//! keeps the train step's memory to about one tensor per layer.

use candle_core::{Module, ModuleT, Result, Tensor, Var};
use candle_nn::{Init, Linear, VarBuilder};

use super::conv::Conv;
pub use crate::kernels::Act;
use crate::kernels::{batch_norm_eval, batch_norm_train};

/// BatchNorm over dim 1 with learnable `weight`, `bias` and PyTorch's running statistics
/// (`running = (1 − m)·running + m·batch`, the variance unbiased). The statistics are the
/// VarMap's own variables, so updates land in checkpoints.
#[derive(Debug, Clone)]
pub struct BatchNorm {
    weight: Tensor,
    bias: Tensor,
    running_mean: Var,
    running_var: Var,
    eps: f64,
    momentum: f64,
}

/// BatchNorm as the authors configure it: eps 1e-3 and `momentum` (0.01 in their configs,
/// [`super::ModelConfig::bn_momentum`]) with PyTorch's meaning.
pub fn batch_norm(channels: usize, momentum: f64, vb: VarBuilder) -> Result<BatchNorm> {
    if !(0.0..=1.0).contains(&momentum) {
        candle_core::bail!("batch_norm: momentum must be in [0, 1], got {momentum}");
    }
    let running_mean = vb.get_with_hints(channels, "running_mean", Init::Const(0.0))?;
    let running_var = vb.get_with_hints(channels, "running_var", Init::Const(1.0))?;
    Ok(BatchNorm {
        weight: vb.get_with_hints(channels, "weight", Init::Const(1.0))?,
        bias: vb.get_with_hints(channels, "bias", Init::Const(0.0))?,
        running_mean: Var::from_tensor(&running_mean)?,
        running_var: Var::from_tensor(&running_var)?,
        eps: 1e-3,
        momentum,
    })
}

impl BatchNorm {
    pub fn running_mean(&self) -> &Tensor {
        self.running_mean.as_tensor()
    }

    pub fn running_var(&self) -> &Tensor {
        self.running_var.as_tensor()
    }

    pub fn weight(&self) -> &Tensor {
        &self.weight
    }

    pub fn bias(&self) -> &Tensor {
        &self.bias
    }

    /// `act(BN(x) [+ residual])`; training mode normalises with the batch statistics and moves
    /// the running ones.
    pub fn forward_act(
        &self,
        x: &Tensor,
        residual: Option<&Tensor>,
        act: Act,
        train: bool,
    ) -> Result<Tensor> {
        if !train {
            let (rm, rv) = (self.running_mean.as_tensor(), self.running_var.as_tensor());
            return batch_norm_eval(x, &self.weight, &self.bias, rm, rv, residual, act, self.eps);
        }
        let c = self.weight.elem_count();
        let n = x.elem_count() / c.max(1);
        if n < 2 {
            candle_core::bail!(
                "batch_norm: training needs more than one value per channel, got {:?}",
                x.shape()
            );
        }
        let (y, mean, var) = batch_norm_train(x, &self.weight, &self.bias, residual, act, self.eps)?;
        let m = self.momentum;
        let unbias = n as f64 / (n as f64 - 1.0);
        update(&self.running_mean, |j, r| (1.0 - m) * r + m * mean[j])?;
        update(&self.running_var, |j, r| (1.0 - m) * r + m * var[j] * unbias)?;
        Ok(y)
    }
}

/// `var[j] ← f(j, var[j])`, in f64.
fn update(var: &Var, f: impl Fn(usize, f64) -> f64) -> Result<()> {
    let t = var.as_tensor();
    let old: Vec<f64> = t.to_dtype(candle_core::DType::F64)?.to_vec1()?;
    let new: Vec<f64> = old.iter().enumerate().map(|(j, &r)| f(j, r)).collect();
    var.set(&Tensor::from_vec(new, t.shape(), t.device())?.to_dtype(t.dtype())?)
}

impl ModuleT for BatchNorm {
    fn forward_t(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        self.forward_act(x, None, Act::None, train)
    }
}

/// mmcv's HSwish, `x · ReLU6(x + 3) / 6`.
pub fn hswish(x: &Tensor) -> Result<Tensor> {
    x * ((x + 3.0)?.clamp(0f32, 6f32)? / 6.0)?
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
        self.forward_fused(x, None, self.act, train)
    }

    /// `act(BN(conv(x)) [+ residual])` in one fused op, with `act` in place of the layer's own
    /// (a BasicBlock's second conv adds the identity before its HSwish).
    pub fn forward_fused(
        &self,
        x: &Tensor,
        residual: Option<&Tensor>,
        act: Act,
        train: bool,
    ) -> Result<Tensor> {
        self.bn.forward_act(&self.conv.forward(x)?, residual, act, train)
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
        self.bn.forward_act(&self.linear.forward(x)?, None, Act::Relu, train)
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
