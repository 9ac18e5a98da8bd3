//! The model configuration: every channel count, block count and ablation switch of FRNet
//! (design §3, paper Tab. 4), with presets for the paper's models and for this machine.

use mixing::GridSpec;
use serde::{Deserialize, Serialize};

use crate::data::DatasetKind;

/// What the 2D backbone sees.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Representation {
    /// FRNet: every point is encoded and max-pooled into its frustum cell (the FFE, §3.3).
    Frustum,
    /// The pilot-study baseline (paper Fig. 2): one point per pixel, the nearest, with
    /// (range, x, y, z, intensity) as the 5 input channels, as RangeNet++-style methods do. It
    /// predicts per pixel; points get labels by KNN post-processing.
    Range,
}

/// FRNet's architecture. `Default` is the authors' SemanticKITTI model (design §3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelConfig {
    /// Logits of every head, the ignore class included: 19 + 1 for SemanticKITTI (design §1).
    pub num_classes: usize,
    /// The training id of the ignore class (the last logit in the authors' configs).
    pub ignore_index: u32,
    /// The frustum grid and FOV of eq. (1): 64×512, +3°/−25° for SemanticKITTI.
    pub grid: GridSpec,
    /// Raw point features: x, y, z, intensity (design §1 "load 4, use 4").
    pub point_features: usize,
    /// The FFE's four linears (design §3.1): 8→64→128→256→256.
    pub encoder_channels: Vec<usize>,
    /// The FFE's "feat_compression" of cell features: 256→16.
    pub compression_channels: usize,
    /// The stem's three 3×3 convs: 16→64→128→128.
    pub stem_channels: Vec<usize>,
    /// Width of every ResNet stage, the fusion convs and the attention: 128.
    pub channels: usize,
    /// BasicBlocks per stage: (3, 4, 6, 3) for depth 34, (2, 2, 2, 2) for depth 18.
    pub blocks: Vec<usize>,
    /// Stride of each stage's first block: 1, 2, 2, 2.
    pub strides: Vec<usize>,
    /// The 2D head fusion convs: 640→256→128.
    pub fuse_channels: Vec<usize>,
    /// The point head fusion MLPs: 640→256→128.
    pub point_fuse_channels: Vec<usize>,
    /// Backbone outputs that carry an auxiliary 1×1 frustum head: 0 (the fused map), 2, 3, 4.
    pub aux_heads: Vec<usize>,
    pub representation: Representation,
    /// Tab. 4 "FP": frustum-point fusion after every stage, and the point-wise head. Off is the
    /// table's first row: FFE + a plain 2D backbone, prediction per pixel + KNN.
    pub point_fusion: bool,
    /// Tab. 4 "FH": the fusion head (multi-level 2D and point fusion, §3.5). Off: the main head
    /// reads the last stage, `X4↑` and `Q4` — "the output point features from the last layer".
    pub fusion_head: bool,
    /// Tab. 4 "FS": the auxiliary frustum heads and their losses.
    pub frustum_supervision: bool,
    /// BatchNorm momentum: 0.01 in the authors' configs (design §3). Running statistics need
    /// about 1/m steps to settle, so the CPU-scale presets, trained for hundreds of steps rather
    /// than 50 000, use PyTorch's default 0.1 (our deviation).
    pub bn_momentum: f64,
}

impl Default for ModelConfig {
    fn default() -> Self {
        Self::frnet(DatasetKind::SemanticKitti)
    }
}

impl ModelConfig {
    /// The paper's FRNet (depth 34) at the authors' grid for `dataset` (design §1, §3).
    /// SemanticPOSS (40×480) and ScribbleKITTI (KITTI's) have no published config.
    pub fn frnet(dataset: DatasetKind) -> Self {
        let map = dataset.label_map();
        let (height, width) = dataset.default_grid();
        Self {
            num_classes: map.num_classes() + 1,
            ignore_index: map.ignore_index(),
            grid: GridSpec::new(&dataset.sensor(), height, width),
            point_features: 4,
            encoder_channels: vec![64, 128, 256, 256],
            compression_channels: 16,
            stem_channels: vec![64, 128, 128],
            channels: 128,
            blocks: vec![3, 4, 6, 3],
            strides: vec![1, 2, 2, 2],
            fuse_channels: vec![256, 128],
            point_fuse_channels: vec![256, 128],
            aux_heads: vec![0, 2, 3, 4],
            representation: Representation::Frustum,
            point_fusion: true,
            fusion_head: true,
            frustum_supervision: true,
            bn_momentum: 0.01,
        }
    }

    /// Fast-FRNet: the authors published no config. Our assumption is FRNet with depth 18,
    /// blocks (2, 2, 2, 2), which has 7.67 M parameters against the paper's 7.5 M (design §8).
    pub fn fast_frnet(dataset: DatasetKind) -> Self {
        Self { blocks: vec![2, 2, 2, 2], ..Self::frnet(dataset) }
    }

    /// CPU scale for this 2-core machine (our own): a quarter of the channels, two blocks per
    /// stage and half the rows and columns, about 1/30 of the paper model's compute. The shipped
    /// experiments use it.
    pub fn frnet_cpu(dataset: DatasetKind) -> Self {
        let base = Self::frnet(dataset);
        let grid = GridSpec { height: base.grid.height / 2, width: base.grid.width / 2, ..base.grid };
        Self {
            grid,
            encoder_channels: vec![16, 32, 64, 64],
            compression_channels: 16,
            stem_channels: vec![16, 32, 32],
            channels: 32,
            blocks: vec![2, 2, 2, 2],
            fuse_channels: vec![64, 32],
            point_fuse_channels: vec![64, 32],
            bn_momentum: 0.1,
            ..base
        }
    }

    /// The smallest sensible model, for tests and smoke runs: 8–32 channels, one block per
    /// stage, a quarter of the rows and columns.
    pub fn frnet_tiny(dataset: DatasetKind) -> Self {
        let base = Self::frnet(dataset);
        let grid = GridSpec { height: base.grid.height / 4, width: base.grid.width / 4, ..base.grid };
        Self {
            grid,
            encoder_channels: vec![8, 16, 32, 32],
            compression_channels: 8,
            stem_channels: vec![16, 16, 16],
            channels: 16,
            blocks: vec![1, 1, 1, 1],
            fuse_channels: vec![32, 16],
            point_fuse_channels: vec![32, 16],
            bn_momentum: 0.1,
            ..base
        }
    }

    /// The pilot-study range-view baseline on `base`'s backbone (Fig. 2): one point per pixel.
    pub fn range_view(base: Self) -> Self {
        Self {
            representation: Representation::Range,
            point_fusion: false,
            fusion_head: true,
            frustum_supervision: true,
            aux_heads: vec![0],
            ..base
        }
    }

    /// Tab. 4's first row on `base`: FFE + plain 2D backbone, per-pixel prediction + KNN.
    pub fn ffe_only(base: Self) -> Self {
        Self { point_fusion: false, aux_heads: vec![0], ..base }
    }

    /// The names `preset` accepts.
    pub const PRESETS: [&'static str; 6] =
        ["frnet", "fast-frnet", "frnet-cpu", "frnet-tiny", "range-view", "range-view-cpu"];

    /// A preset by name for `dataset`; `None` for an unknown name.
    pub fn preset(name: &str, dataset: DatasetKind) -> Option<Self> {
        Some(match name {
            "frnet" => Self::frnet(dataset),
            "fast-frnet" => Self::fast_frnet(dataset),
            "frnet-cpu" => Self::frnet_cpu(dataset),
            "frnet-tiny" => Self::frnet_tiny(dataset),
            "range-view" => Self::range_view(Self::frnet(dataset)),
            "range-view-cpu" => Self::range_view(Self::frnet_cpu(dataset)),
            _ => return None,
        })
    }

    /// Whether the model predicts per pixel (and needs KNN to label points) rather than per point.
    pub fn predicts_pixels(&self) -> bool {
        !self.point_fusion
    }

    /// Output stride of every stage: 1, 2, 4, 8.
    pub fn stage_strides(&self) -> Vec<usize> {
        self.strides
            .iter()
            .scan(1, |s, &k| {
                *s *= k;
                Some(*s)
            })
            .collect()
    }

    /// Channels of X0, the backbone input: the fusion stem's output with FP, else the stem's.
    pub fn x0_channels(&self) -> usize {
        if self.point_fusion {
            self.channels
        } else {
            *self.stem_channels.last().unwrap_or(&self.channels)
        }
    }

    /// Channels of the 2D head fusion input: X0 and every stage output, concatenated.
    pub fn fuse_in_channels(&self) -> usize {
        self.x0_channels() + self.channels * self.blocks.len()
    }

    /// Checks sizes and switches; the message names the field.
    pub fn validate(&self) -> Result<(), crate::config_error::ConfigError> {
        use crate::config_error::ConfigError;
        let bad = |field: &str, why: String| Err(ConfigError::key(format!("model.{field}"), why));
        if self.num_classes < 2 {
            return bad("num_classes", format!("{} is fewer than 2", self.num_classes));
        }
        if self.ignore_index as usize >= self.num_classes {
            return bad(
                "ignore_index",
                format!(
                    "{} is not one of the {} logits (the ignore class is a logit in FRNet)",
                    self.ignore_index, self.num_classes
                ),
            );
        }
        self.grid.grid().map_err(|e| ConfigError::key("model.grid", e))?;
        if self.point_features < 3 {
            return bad("point_features", format!("{} < 3 (x, y, z are needed)", self.point_features));
        }
        if self.encoder_channels.len() != 4 {
            return bad(
                "encoder_channels",
                format!("has {} entries, the FFE has 4 linears", self.encoder_channels.len()),
            );
        }
        if self.stem_channels.is_empty() {
            return bad("stem_channels", "is empty".into());
        }
        if self.blocks.is_empty() || self.blocks.len() != self.strides.len() {
            return bad("blocks", format!("{} stages but {} strides", self.blocks.len(), self.strides.len()));
        }
        if self.blocks.contains(&0) {
            return bad("blocks", "a stage has 0 blocks".into());
        }
        if self.strides.iter().any(|&s| s != 1 && s != 2) {
            return bad("strides", format!("{:?}: only 1 and 2 are supported", self.strides));
        }
        if self.fuse_channels.is_empty() || self.point_fuse_channels.is_empty() {
            return bad("fuse_channels", "the head fusion needs at least one layer".into());
        }
        let zero =
            [&self.encoder_channels, &self.stem_channels, &self.fuse_channels, &self.point_fuse_channels];
        if self.channels == 0 || self.compression_channels == 0 || zero.iter().any(|v| v.contains(&0)) {
            return bad("channels", "a layer has 0 channels".into());
        }
        if let Some(&h) = self.aux_heads.iter().find(|&&h| h > self.blocks.len()) {
            return bad("aux_heads", format!("{h} is not a backbone output (0..={})", self.blocks.len()));
        }
        if !(self.bn_momentum > 0.0 && self.bn_momentum <= 1.0) {
            return bad("bn_momentum", format!("{} is not in (0, 1]", self.bn_momentum));
        }
        if self.representation == Representation::Range && self.point_fusion {
            return bad("point_fusion", "the range-view baseline has no points to fuse".into());
        }
        if self.predicts_pixels() && !self.aux_heads.contains(&0) {
            return bad("aux_heads", "a per-pixel model predicts with head 0, which is missing".into());
        }
        Ok(())
    }
}
