//! Analytic compute of one FRNet forward pass (design §9): multiply-accumulates of every conv and
//! linear layer of [`super::Frnet`] for a [`ModelConfig`] and a point count, layer by layer, so
//! that a benchmark can turn a measured time into an achieved GFLOP/s.
//!
//! Conventions, the design doc's:
//! - A k×k conv costs `cin · cout · k² · h_out · w_out` MACs at its output resolution (strided
//!   convs and the 1×1 downsamples at the stage's stride); a point linear `cin · cout · N`.
//! - The FFE's cell compression (256→16) is counted at every pixel of the grid, as §9 does; the
//!   real layer runs only on the occupied cells (~80 % of them on a KITTI scan).
//! - The auxiliary heads are counted, all of them: this is the training forward. Evaluation of a
//!   point-wise model skips them (0.34 GMAC of the paper model's 144.2).
//! - Not counted (memory-bound or negligible): the bilinear upsampling (two small matmuls per
//!   level), BatchNorm, activations, residual adds, concatenations, and the scatter / gather /
//!   unique operations between points, cells and pixels.
//!
//! A FLOP is half a MAC: [`MacReport::gflop`] = 2 · MACs / 10⁹.

use crate::params::BLOCK_ORDER;
use serde::Serialize;

use super::{ModelConfig, Representation};

/// Whether a layer runs on the dense 2D grid or once per point.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Domain {
    TwoD,
    Points,
}

/// One conv or linear layer of the count.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct LayerMacs {
    /// The parameter block it belongs to, as [`crate::params::count_parameters`] names it
    /// (`voxel_encoder`, `backbone.stem`, …, `auxiliary_head`).
    pub block: String,
    /// The layer within the block, e.g. `res_layers.1.0.conv1`.
    pub layer: String,
    pub domain: Domain,
    pub macs: u64,
}

/// Multiply-accumulates of one forward pass.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct MacReport {
    /// Dense 2D convs (and the cell compression, see the module doc).
    pub two_d: u64,
    /// Point-wise linears, for all points.
    pub points: u64,
    /// Point-wise MACs per point (`points / N`).
    pub per_point: u64,
    /// MACs per parameter block, in [`crate::params::count_parameters`]'s order; blocks without
    /// compute are left out.
    pub per_block: Vec<(String, u64)>,
    /// Every layer counted.
    pub layers: Vec<LayerMacs>,
    pub total: u64,
}

impl MacReport {
    /// Giga floating-point operations, 2 per MAC.
    pub fn gflop(&self) -> f64 {
        2.0 * self.total as f64 / 1e9
    }

    /// Giga MACs.
    pub fn gmac(&self) -> f64 {
        self.total as f64 / 1e9
    }

    /// MACs of one block; 0 when it has none.
    pub fn block(&self, name: &str) -> u64 {
        self.per_block.iter().find(|(b, _)| b == name).map_or(0, |(_, m)| *m)
    }
}

/// The forward MACs of one scan of `points` points (see [`forward_macs_batch`]).
pub fn forward_macs(cfg: &ModelConfig, points: usize) -> MacReport {
    forward_macs_batch(cfg, 1, points)
}

/// The forward MACs of a batch of `batch` scans with `points` points in all: the 2D part scales
/// with the batch, the point part with the points.
pub fn forward_macs_batch(cfg: &ModelConfig, batch: usize, points: usize) -> MacReport {
    let mut c = Counter { batch: batch as u64, points: points as u64, layers: Vec::new() };
    let (h, w) = (cfg.grid.height, cfg.grid.width);
    let ch = cfg.channels;
    let enc = &cfg.encoder_channels;
    let classes = cfg.num_classes;

    // FFE (§3.1): 8 → 64 → 128 → 256 → 256 on points, then 256 → 16 on cells.
    let stem_in = match cfg.representation {
        Representation::Frustum => {
            let mut cin = cfg.point_features + 4;
            for (i, &cout) in enc.iter().enumerate() {
                c.linear("voxel_encoder", &format!("feat_layers.{i}"), cin, cout);
                cin = cout;
            }
            let last = *enc.last().unwrap_or(&0);
            c.conv("voxel_encoder", "compression_layers.0", last, cfg.compression_channels, 1, (h, w));
            cfg.compression_channels
        }
        Representation::Range => cfg.point_features + 1,
    };

    // Stem: 3×3 convs at full resolution.
    let mut cin = stem_in;
    for (i, &cout) in cfg.stem_channels.iter().enumerate() {
        c.conv("backbone.stem", &format!("{i}"), cin, cout, 3, (h, w));
        cin = cout;
    }
    let stem_out = cin;
    if cfg.point_fusion {
        c.linear("backbone.point_stem", "0", stem_out + enc[3], ch);
        c.conv("backbone.fusion_stem", "conv", ch + stem_out, ch, 3, (h, w));
    }

    // Residual stages with the fusion after each (§3.2).
    let mut cin = cfg.x0_channels();
    let (mut sh, mut sw) = (h, w);
    for (i, (&blocks, &stride)) in cfg.blocks.iter().zip(&cfg.strides).enumerate() {
        (sh, sw) = (sh.div_ceil(stride), sw.div_ceil(stride));
        let res = (sh, sw);
        for j in 0..blocks {
            let block_in = if j == 0 { cin } else { ch };
            c.conv("backbone.res_layers", &format!("res_layers.{i}.{j}.conv1"), block_in, ch, 3, res);
            c.conv("backbone.res_layers", &format!("res_layers.{i}.{j}.conv2"), ch, ch, 3, res);
            if j == 0 && (stride != 1 || block_in != ch) {
                c.conv("backbone.res_layers", &format!("res_layers.{i}.0.downsample"), block_in, ch, 1, res);
            }
        }
        cin = ch;
        if cfg.point_fusion {
            c.linear("backbone.point_fusion_layers", &format!("{i}"), 2 * ch, ch);
            c.conv("backbone.pixel_fusion_layers", &format!("{i}"), 2 * ch, ch, 3, res);
            c.conv("backbone.attention_layers", &format!("{i}.0"), ch, ch, 3, res);
            c.conv("backbone.attention_layers", &format!("{i}.1"), ch, ch, 3, res);
        }
    }

    // 2D head fusion: with FP it is the "FH" switch; per-pixel models always have it.
    let levels = cfg.blocks.len();
    let fused_2d = if cfg.fusion_head || !cfg.point_fusion {
        let mut cin = cfg.fuse_in_channels();
        for (i, &cout) in cfg.fuse_channels.iter().enumerate() {
            c.conv("backbone.fuse_layers", &format!("{i}"), cin, cout, 3, (h, w));
            cin = cout;
        }
        cin
    } else {
        ch
    };

    // Point head fusion and FRHead (§3.3).
    if cfg.point_fusion {
        let q_fused = if cfg.fusion_head {
            let mut cin = ch * (levels + 1);
            for (i, &cout) in cfg.point_fuse_channels.iter().enumerate() {
                c.linear("backbone.point_fuse_layers", &format!("{i}"), cin, cout);
                cin = cout;
            }
            cin
        } else {
            ch
        };
        let widths = [fused_2d, q_fused, enc[2], enc[1], enc[0]];
        for i in 0..4 {
            c.linear("decode_head", &format!("mlps.{i}"), widths[i], widths[i + 1]);
        }
        c.linear("decode_head", "conv_seg", enc[0], classes);
    }

    // Frustum heads (1×1 convs), all at full resolution (levels ≥ 1 read the upsampled maps).
    if cfg.frustum_supervision || cfg.predicts_pixels() {
        let mut heads = cfg.aux_heads.clone();
        if !cfg.frustum_supervision {
            heads.retain(|&l| l == 0);
        }
        for (i, &level) in heads.iter().enumerate() {
            let cin = if level == 0 { fused_2d } else { ch };
            c.conv("auxiliary_head", &format!("{i}.conv_seg"), cin, classes, 1, (h, w));
        }
    }
    c.finish(points)
}

/// Accumulates layers.
struct Counter {
    batch: u64,
    points: u64,
    layers: Vec<LayerMacs>,
}

impl Counter {
    fn conv(&mut self, block: &str, layer: &str, cin: usize, cout: usize, k: usize, (h, w): (usize, usize)) {
        let macs = (cin * cout * k * k) as u64 * (h * w) as u64 * self.batch;
        self.push(block, layer, Domain::TwoD, macs);
    }

    fn linear(&mut self, block: &str, layer: &str, cin: usize, cout: usize) {
        self.push(block, layer, Domain::Points, (cin * cout) as u64 * self.points);
    }

    fn push(&mut self, block: &str, layer: &str, domain: Domain, macs: u64) {
        self.layers.push(LayerMacs { block: block.into(), layer: layer.into(), domain, macs });
    }

    fn finish(self, points: usize) -> MacReport {
        let sum = |d: Domain| self.layers.iter().filter(|l| l.domain == d).map(|l| l.macs).sum::<u64>();
        let (two_d, pts) = (sum(Domain::TwoD), sum(Domain::Points));
        let mut per_block: Vec<(String, u64)> = Vec::new();
        for l in &self.layers {
            match per_block.iter_mut().find(|(b, _)| *b == l.block) {
                Some((_, m)) => *m += l.macs,
                None => per_block.push((l.block.clone(), l.macs)),
            }
        }
        // Blocks in the order the layers were visited, which is the parameter report's order
        // except for the point head fusion; sort by that order explicitly.
        per_block.sort_by_key(|(b, _)| BLOCK_ORDER.iter().position(|o| o == b).unwrap_or(usize::MAX));
        let per_point = if points == 0 { 0 } else { pts / points as u64 };
        MacReport { two_d, points: pts, per_point, per_block, total: two_d + pts, layers: self.layers }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::DatasetKind;

    /// GMAC rounded to one decimal, as design §9 prints them.
    fn g1(macs: u64) -> f64 {
        (macs as f64 / 1e8).round() / 10.0
    }

    fn two_d(r: &MacReport, block: &str) -> u64 {
        r.layers.iter().filter(|l| l.block == block && l.domain == Domain::TwoD).map(|l| l.macs).sum()
    }

    #[test]
    fn paper_model_matches_design_section_9() {
        let cfg = ModelConfig::frnet(DatasetKind::SemanticKitti);
        let r = forward_macs(&cfg, 120_000);
        assert_eq!(g1(r.two_d), 144.2);
        assert_eq!(g1(r.block("backbone.stem") + r.block("backbone.fusion_stem")), 17.2);
        assert_eq!(g1(r.block("backbone.res_layers")), 42.9);
        let fusion = r.block("backbone.pixel_fusion_layers") + r.block("backbone.attention_layers");
        assert_eq!(g1(fusion), 25.7);
        assert_eq!(g1(r.block("backbone.fuse_layers")), 58.0);
        let first_fuse =
            r.layers.iter().find(|l| l.layer == "0" && l.block == "backbone.fuse_layers").unwrap();
        assert_eq!(g1(first_fuse.macs), 48.3);
        let small = two_d(&r, "voxel_encoder") + r.block("auxiliary_head");
        assert_eq!((small as f64 / 1e7).round() / 100.0, 0.47);
        // Per point, exactly.
        assert_eq!(r.per_point, 575_232);
        assert_eq!(r.points, 575_232 * 120_000);
        assert_eq!(g1(r.points), 69.0);
        let per_point = |block: &str| {
            r.layers
                .iter()
                .filter(|l| l.block == block && l.domain == Domain::Points)
                .map(|l| l.macs)
                .sum::<u64>()
                / 120_000
        };
        assert_eq!(per_point("voxel_encoder"), 107_008);
        assert_eq!(per_point("backbone.point_stem"), 49_152);
        assert_eq!(per_point("backbone.point_fusion_layers"), 131_072);
        assert_eq!(per_point("backbone.point_fuse_layers"), 196_608);
        assert_eq!(per_point("decode_head"), 91_392);
        // ≈213 GMAC ≈ 427 GFLOP.
        assert_eq!(r.total, r.two_d + r.points);
        assert_eq!(r.gmac().round(), 213.0);
        assert_eq!(r.gflop().round(), 427.0);
        assert_eq!(r.per_block.iter().map(|(_, m)| m).sum::<u64>(), r.total);
    }

    #[test]
    fn depth_18_and_nuscenes_match_design_section_9() {
        let d18 = forward_macs(&ModelConfig::fast_frnet(DatasetKind::SemanticKitti), 120_000);
        assert_eq!(g1(d18.two_d), 127.2);
        assert_eq!(g1(d18.block("backbone.res_layers")), 25.8);
        assert_eq!(d18.per_point, 575_232);
        let nus = forward_macs(&ModelConfig::frnet(DatasetKind::NuScenes), 34_000);
        assert_eq!(g1(nus.two_d), 67.6);
        assert_eq!(g1(nus.block("backbone.stem") + nus.block("backbone.fusion_stem")), 8.1);
        assert_eq!(g1(nus.block("backbone.res_layers")), 20.1);
        assert_eq!(g1(nus.block("backbone.fuse_layers")), 27.2);
        assert_eq!(g1(nus.points), 19.6);
        assert_eq!(nus.gmac().round(), 87.0);
    }

    #[test]
    fn batches_scale_the_grid_and_points_separately() {
        let cfg = ModelConfig::frnet_tiny(DatasetKind::SemanticKitti);
        let one = forward_macs(&cfg, 1000);
        let two = forward_macs_batch(&cfg, 2, 3000);
        assert_eq!(two.two_d, 2 * one.two_d);
        assert_eq!(two.points, 3 * one.points);
        assert_eq!(forward_macs(&cfg, 0).points, 0);
    }

    #[test]
    fn every_switch_removes_its_layers() {
        let base = ModelConfig::frnet(DatasetKind::SemanticKitti);
        let full = forward_macs(&base, 1000);
        let per_pixel = ModelConfig::ffe_only(base.clone());
        let r = forward_macs(&per_pixel, 1000);
        for b in
            ["backbone.point_stem", "backbone.fusion_stem", "backbone.pixel_fusion_layers", "decode_head"]
        {
            assert_eq!(r.block(b), 0, "{b}");
        }
        // FFE only on points; the 2D head fusion stays (the per-pixel decoder); head 0 only.
        assert_eq!(r.per_point, 107_008);
        assert_eq!(r.block("backbone.fuse_layers"), full.block("backbone.fuse_layers"));
        assert_eq!(r.block("auxiliary_head"), 128 * 20 * 64 * 512);

        let no_fh = ModelConfig { fusion_head: false, ..base.clone() };
        let r = forward_macs(&no_fh, 1000);
        assert_eq!(r.block("backbone.fuse_layers") + r.block("backbone.point_fuse_layers"), 0);
        assert_eq!(r.block("decode_head"), full.block("decode_head"), "FRHead reads 128 channels either way");
        let no_fs = ModelConfig { frustum_supervision: false, ..base.clone() };
        assert_eq!(forward_macs(&no_fs, 1000).block("auxiliary_head"), 0);
        assert_eq!(full.total - forward_macs(&no_fs, 1000).total, full.block("auxiliary_head"));

        let range = forward_macs(&ModelConfig::range_view(base.clone()), 1000);
        assert_eq!((range.points, range.block("voxel_encoder")), (0, 0));
        let stem0 = range.layers.iter().find(|l| l.block == "backbone.stem").unwrap();
        assert_eq!(stem0.macs, 5 * 64 * 9 * 64 * 512);

        // Blocks and channels: a stage with one block fewer, channels halved.
        let fewer = ModelConfig { blocks: vec![2, 4, 6, 3], ..base.clone() };
        let conv128 = 128 * 128 * 9 * 64 * 512;
        assert_eq!(full.total - forward_macs(&fewer, 1000).total, 2 * conv128);
        // Without FP, X0 is the stem's 128 channels: 64-channel stages start with a downsample.
        let narrow = ModelConfig { channels: 64, ..ModelConfig::ffe_only(base.clone()) };
        let r = forward_macs(&narrow, 1000);
        let ds = r.layers.iter().find(|l| l.layer == "res_layers.0.0.downsample").unwrap();
        assert_eq!(ds.macs, 128 * 64 * 64 * 512);
        assert!(!full.layers.iter().any(|l| l.layer == "res_layers.0.0.downsample"));
    }

    /// The layer list agrees with the model's weights: every counted layer's MACs divided by its
    /// output positions is its weight count (without biases and BN).
    #[test]
    fn layers_agree_with_the_built_model() {
        use candle_core::{DType, Device};
        use candle_nn::{VarBuilder, VarMap};
        let tiny = ModelConfig::frnet_tiny(DatasetKind::SemanticKitti);
        let configs = [
            ("frnet", ModelConfig::frnet(DatasetKind::SemanticKitti)),
            ("frnet-cpu", ModelConfig::frnet_cpu(DatasetKind::NuScenes)),
            ("range-view-cpu", ModelConfig::range_view(ModelConfig::frnet_cpu(DatasetKind::SemanticKitti))),
            ("tiny", tiny.clone()),
            ("tiny ffe-only", ModelConfig::ffe_only(tiny.clone())),
            ("tiny no FH", ModelConfig { fusion_head: false, ..tiny.clone() }),
            (
                "tiny no FH, FS",
                ModelConfig { fusion_head: false, frustum_supervision: false, ..tiny.clone() },
            ),
            ("tiny 24 ch", ModelConfig { channels: 24, blocks: vec![2, 1, 3, 1], ..tiny.clone() }),
        ];
        for (name, cfg) in configs {
            let vm = VarMap::new();
            let vb = VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu);
            crate::model::Frnet::new(vb, &cfg).unwrap();
            let weights: u64 = vm
                .data()
                .lock()
                .unwrap()
                .iter()
                .filter(|(n, v)| n.ends_with(".weight") && v.rank() >= 2)
                .map(|(_, v)| v.elem_count() as u64)
                .sum();
            // Every conv / linear weight of rank ≥ 2 appears once in the count: at N = 1 point and
            // a 1×1 grid (which stays 1×1 at every stride), MACs equal weights.
            let one =
                ModelConfig { grid: mixing::GridSpec { height: 1, width: 1, ..cfg.grid }, ..cfg.clone() };
            assert_eq!(forward_macs(&one, 1).total, weights, "{name}");
        }
    }
}
