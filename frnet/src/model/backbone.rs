//! The 2D backbone of FRNet (design §3.2): the stem, and ResNet stages of BasicBlocks with
//! HardSwish (depth 34: 3, 4, 6, 3 blocks; depth 18: 2, 2, 2, 2). The frustum-point fusion that
//! runs after each stage lives in [`super::fusion`].

use candle_core::{Module, Result, Tensor};
use candle_nn::VarBuilder;

use super::conv::Conv;

use super::layers::{batch_norm, Act, BatchNorm, ConvBnAct, ConvStack};
use super::ModelConfig;

/// ResNet's BasicBlock with HardSwish: conv3×3 (stride) + BN + HSwish, conv3×3 + BN, add the
/// identity (downsampled by a 1×1 conv + BN where the shape changes), HSwish; the second BN, the
/// add and the HSwish are one fused op.
#[derive(Debug, Clone)]
pub struct BasicBlock {
    conv1: ConvBnAct,
    conv2: ConvBnAct,
    downsample: Option<(Conv, BatchNorm)>,
}

impl BasicBlock {
    pub fn new(cin: usize, cout: usize, stride: usize, bn: f64, vb: VarBuilder) -> Result<Self> {
        let downsample = if stride != 1 || cin != cout {
            let conv = Conv::new(cin, cout, 1, stride, false, vb.pp("downsample").pp(0))?;
            Some((conv, batch_norm(cout, bn, vb.pp("downsample").pp(1))?))
        } else {
            None
        };
        Ok(Self {
            conv1: ConvBnAct::new(cin, cout, 3, stride, Act::HSwish, bn, vb.pp("conv1"))?,
            conv2: ConvBnAct::new(cout, cout, 3, 1, Act::None, bn, vb.pp("conv2"))?,
            downsample,
        })
    }

    /// # Shapes
    /// `[B, cin, H, W]` → `[B, cout, H/stride, W/stride]`
    pub fn forward_t(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        let y = self.conv1.forward_t(x, train)?;
        let identity = match &self.downsample {
            Some((conv, bn)) => bn.forward_act(&conv.forward(x)?, None, Act::None, train)?,
            None => x.clone(),
        };
        self.conv2.forward_fused(&y, Some(&identity), Act::HSwish, train)
    }
}

/// One ResNet stage: `blocks` BasicBlocks, the first with the stage's stride.
#[derive(Debug, Clone)]
pub struct Stage {
    pub blocks: Vec<BasicBlock>,
}

impl Stage {
    pub fn new(
        cin: usize,
        cout: usize,
        blocks: usize,
        stride: usize,
        bn: f64,
        vb: VarBuilder,
    ) -> Result<Self> {
        let blocks = (0..blocks).map(|j| {
            let (cin, stride) = if j == 0 { (cin, stride) } else { (cout, 1) };
            BasicBlock::new(cin, cout, stride, bn, vb.pp(j))
        });
        Ok(Self { blocks: blocks.collect::<Result<_>>()? })
    }

    pub fn forward_t(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        self.blocks.iter().try_fold(x.clone(), |x, b| b.forward_t(&x, train))
    }
}

/// The stem: three 3×3 ConvBNHSwish layers on the first frustum image (16→64→128→128).
pub fn stem(input_channels: usize, cfg: &ModelConfig, vb: VarBuilder) -> Result<ConvStack> {
    let mut channels = vec![input_channels];
    channels.extend(&cfg.stem_channels);
    ConvStack::new(&channels, cfg.bn_momentum, vb)
}

/// The four ResNet stages (`res_layers.i`).
pub fn stages(cfg: &ModelConfig, vb: VarBuilder) -> Result<Vec<Stage>> {
    let mut cin = cfg.x0_channels();
    let mut out = Vec::new();
    for (i, (&blocks, &stride)) in cfg.blocks.iter().zip(&cfg.strides).enumerate() {
        out.push(Stage::new(cin, cfg.channels, blocks, stride, cfg.bn_momentum, vb.pp(i))?);
        cin = cfg.channels;
    }
    Ok(out)
}
