//! Analytic peak memory of one training step (issue 19, "Reliability"): what the process holds at
//! the worst moment of a step for a [`ModelConfig`], a batch size and a point count, so that a
//! run whose step cannot fit is refused before it starts instead of being OOM-killed mid-run.
//!
//! The walk mirrors [`super::flops`] layer by layer, counting what each layer's forward leaves
//! in candle's graph for the backward (every op keeps its inputs and its output alive until the
//! loss is dropped), as the ops of this crate are written:
//! - conv or linear + fused BN ([`crate::kernels::batch_norm_train`]): the product and the BN
//!   output, 2 tensors of `cout`; a linear or 1×1 conv with bias likewise (product, bias add);
//!   a BasicBlock 4 (+2 with its downsample); the residual attention 6 (two convs, `Z·A`, `+Y`).
//! - every `Tensor::cat` a copy of its inputs; every gather to points and every max-pooling to
//!   the image its output, and the pooling's recorded argmax, `[cells, C]` u32
//!   ([`crate::ops::points_to_image_max`]).
//! - the bilinear upsampling two products per level (`[h, W]` rows, then `[H, W]`).
//! - the loss: per frustum head about 24 tensors of the logits' size (CE's log-softmax, Lovász's
//!   softmax, errors and weights, the boundary loss's softmax and gathers, and the gradients
//!   candle's backward leaves on their constant operands); the point CE 3 of the point logits.
//!
//! Cells per stride are bounded by `min(points, h·w)` per scan. Parameters come from the MAC
//! walk on a 1×1 grid at one point (where MACs equal conv and linear weights; BN and biases
//! are left out, < 1 %), each held 4 times: weights, gradients, AdamW's two moments.
//!
//! Two global constants, not fitted per preset:
//! - [`BACKWARD_FACTOR`]: what the backward adds on top of the kept activations (the gradients
//!   alive at once, candle's `zeros_like + add` per edge, the kernels' scratch, allocator slack),
//!   as a share of them. Calibrated on ONE configuration, `frnet-cpu` at 124,668 points, batch 1
//!   (measured 1,989 MiB); every other preset and size is out of sample
//!   (`experiments/results/memory_estimate_2026-12-18/`).
//! - [`BASE_BYTES`]: the process without a model (binary, threads, the loaded scan's copies).

use serde::Serialize;

use super::flops::forward_macs;
use super::{ModelConfig, Representation};

/// The backward's working set per byte of forward activations kept for it (see the module doc).
pub const BACKWARD_FACTOR: f64 = 0.68;

/// The process's own resident memory before any tensor: the binary, rayon's threads, buffers.
pub const BASE_BYTES: u64 = 64 << 20;

/// Bytes of f32 (and of the u32 argmax and index arrays).
const F: u64 = 4;

/// Per frustum head: tensors of the logits' size kept by the 2D loss terms (module doc).
const LOSS_PER_HEAD: u64 = 24;

/// The peak of one training step, by what holds it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct MemoryEstimate {
    /// The weights (convs and linears).
    pub params_bytes: u64,
    /// Their gradients.
    pub grads_bytes: u64,
    /// AdamW's first and second moments.
    pub optimizer_bytes: u64,
    /// Forward activations on the grid (pixels and occupied cells, loss included), all scans.
    pub activations_2d_bytes: u64,
    /// Forward activations per point (loss included), all points.
    pub activations_points_bytes: u64,
    /// The backward's working set on top: [`BACKWARD_FACTOR`] × the activations.
    pub backward_bytes: u64,
    /// The batch itself: scans, features, labels, the cell indices at every stride.
    pub data_bytes: u64,
    /// [`BASE_BYTES`].
    pub base_bytes: u64,
    pub total_bytes: u64,
}

impl MemoryEstimate {
    /// The total in GiB.
    pub fn total_gib(&self) -> f64 {
        gib(self.total_bytes)
    }

    /// Adds a second copy of the weights without gradients or moments (the mean teacher's).
    pub fn with_teacher(mut self) -> Self {
        let weights = self.grads_bytes;
        self.params_bytes += weights;
        self.total_bytes += weights;
        self
    }
}

/// Bytes as GiB.
pub fn gib(bytes: u64) -> f64 {
    bytes as f64 / (1u64 << 30) as f64
}

/// The peak resident memory of one training step of `cfg` on `batch` scans of `points` points
/// each: forward in training mode with every auxiliary head, the loss, backward, AdamW.
pub fn train_step_peak_bytes(cfg: &ModelConfig, batch: usize, points: usize) -> MemoryEstimate {
    let (b, n) = (batch as u64, points as u64);
    let weights = forward_macs(&unit_grid(cfg), 1).total;
    let per_scan = Walk::new(cfg, n).run();
    let activations_2d_bytes = F * b * (per_scan.pixels + per_scan.cells);
    let activations_points_bytes = F * b * n * per_scan.per_point;
    let backward_bytes =
        (BACKWARD_FACTOR * (activations_2d_bytes + activations_points_bytes) as f64).round() as u64;
    let data_bytes = F * b * (n * per_scan.data_per_point + per_scan.data_per_scan);
    let params_bytes = F * weights;
    let mut e = MemoryEstimate {
        params_bytes,
        grads_bytes: params_bytes,
        optimizer_bytes: 2 * params_bytes,
        activations_2d_bytes,
        activations_points_bytes,
        backward_bytes,
        data_bytes,
        base_bytes: BASE_BYTES,
        total_bytes: 0,
    };
    e.total_bytes = e.params_bytes
        + e.grads_bytes
        + e.optimizer_bytes
        + e.activations_2d_bytes
        + e.activations_points_bytes
        + e.backward_bytes
        + e.data_bytes
        + e.base_bytes;
    e
}

/// `cfg` on a 1×1 grid, which stays 1×1 at every stride: its MACs at one point are its weights.
fn unit_grid(cfg: &ModelConfig) -> ModelConfig {
    ModelConfig { grid: mixing::GridSpec { height: 1, width: 1, ..cfg.grid }, ..cfg.clone() }
}

/// Floats of one scan, by domain.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
struct Counts {
    /// Per point.
    per_point: u64,
    /// On the images, all strides (elements).
    pixels: u64,
    /// On the occupied cells, all strides (elements).
    cells: u64,
    /// The batch's own arrays per point and per scan (4-byte elements).
    data_per_point: u64,
    data_per_scan: u64,
}

/// The layer walk of one scan.
struct Walk<'a> {
    cfg: &'a ModelConfig,
    points: u64,
    c: Counts,
}

impl<'a> Walk<'a> {
    fn new(cfg: &'a ModelConfig, points: u64) -> Self {
        Self { cfg, points, c: Counts::default() }
    }

    /// Pixels of the image at `stride`.
    fn plane(&self, stride: usize) -> u64 {
        let (h, w) = (self.cfg.grid.height.div_ceil(stride), self.cfg.grid.width.div_ceil(stride));
        (h * w) as u64
    }

    /// Occupied cells at `stride`, at most one per point and one per pixel.
    fn cells(&self, stride: usize) -> u64 {
        self.points.min(self.plane(stride))
    }

    /// `n` channels on the image at `stride`.
    fn image(&mut self, stride: usize, n: usize) {
        self.c.pixels += n as u64 * self.plane(stride);
    }

    /// `n` channels per occupied cell at `stride`.
    fn cell(&mut self, stride: usize, n: usize) {
        self.c.cells += n as u64 * self.cells(stride);
    }

    /// `n` channels per point.
    fn point(&mut self, n: usize) {
        self.c.per_point += n as u64;
    }

    /// A conv + BN (+ activation), or a conv with bias: product and output.
    fn conv(&mut self, stride: usize, cout: usize) {
        self.image(stride, 2 * cout);
    }

    /// A linear + BN + ReLU, or a linear with bias: product and output.
    fn linear(&mut self, cout: usize) {
        self.point(2 * cout);
    }

    /// Points max-pooled into the image at `stride`: the image and the argmax per cell.
    fn pool(&mut self, stride: usize, ch: usize) {
        self.image(stride, ch);
        self.cell(stride, ch);
    }

    fn run(mut self) -> Counts {
        let cfg = self.cfg;
        let ch = cfg.channels;
        let enc = &cfg.encoder_channels;
        let classes = cfg.num_classes;
        let levels = cfg.blocks.len();

        // FFE: the input rows and their BN, three linears + BN, the last linear (bias), the
        // max-pooling to cells (rows and argmax), the compression (bias, ReLU), the image.
        match cfg.representation {
            Representation::Frustum => {
                let input = cfg.point_features + 4;
                self.point(2 * input);
                for &cout in enc {
                    self.linear(cout);
                }
                let (last, cc) = (*enc.last().unwrap_or(&0), cfg.compression_channels);
                self.cell(1, 2 * last + 3 * cc);
                self.image(1, cc);
            }
            // The range image.
            Representation::Range => self.image(1, cfg.point_features + 1),
        }
        for &cout in &cfg.stem_channels {
            self.conv(1, cout);
        }
        let stem_out = *cfg.stem_channels.last().unwrap_or(&ch);
        if cfg.point_fusion {
            // Point stem: the image gathered to points, the concatenation, linear + BN.
            self.point(stem_out + stem_out + enc[3]);
            self.linear(ch);
            // Fusion stem: pooled points, the concatenation, conv + BN.
            self.pool(1, ch);
            self.image(1, ch + stem_out);
            self.conv(1, ch);
        }

        let mut cin = cfg.x0_channels();
        let mut stride = 1;
        for (&blocks, &s) in cfg.blocks.iter().zip(&cfg.strides) {
            stride *= s;
            for j in 0..blocks {
                let block_in = if j == 0 { cin } else { ch };
                self.image(stride, 4 * ch);
                if j == 0 && (s != 1 || block_in != ch) {
                    self.conv(stride, ch);
                }
            }
            cin = ch;
            if cfg.point_fusion {
                // Frustum-to-point: gather, concatenation, linear + BN.
                self.point(ch + 2 * ch);
                self.linear(ch);
                // Point-to-frustum: pool, concatenation, conv + BN; attention: 2 convs, Z·A, +Y.
                self.pool(stride, ch);
                self.image(stride, 2 * ch);
                self.conv(stride, ch);
                self.conv(stride, ch);
                self.conv(stride, ch);
                self.image(stride, 2 * ch);
            }
        }

        // Upsampling of every level with a stride to full resolution: rows, then the image.
        let full = self.plane(1);
        for s in cfg.stage_strides() {
            if s > 1 {
                let rows = (cfg.grid.height.div_ceil(s) * cfg.grid.width) as u64;
                self.c.pixels += ch as u64 * (rows + full);
            }
        }
        let fused_2d = if cfg.fusion_head || !cfg.point_fusion {
            self.image(1, cfg.fuse_in_channels());
            for &cout in &cfg.fuse_channels {
                self.conv(1, cout);
            }
            *cfg.fuse_channels.last().unwrap_or(&ch)
        } else {
            ch
        };

        if cfg.point_fusion {
            let q_fused = if cfg.fusion_head {
                self.point(ch * (levels + 1));
                for &cout in &cfg.point_fuse_channels {
                    self.linear(cout);
                }
                *cfg.point_fuse_channels.last().unwrap_or(&ch)
            } else {
                ch
            };
            // FRHead: the fused image gathered, four linear + BN + skip adds, the classifier.
            let widths = [fused_2d, q_fused, enc[2], enc[1], enc[0]];
            self.point(fused_2d);
            for &w in &widths[1..] {
                self.linear(w);
                self.point(w);
            }
            self.linear(classes);
            // Point CE: log-softmax (3 tensors of the logits), the picked values and the mask.
            self.point(3 * classes + 3);
        }

        // Frustum heads (1×1 conv with bias) and their loss terms; the pixel labels.
        let heads = match (cfg.frustum_supervision, cfg.predicts_pixels()) {
            (true, _) => cfg.aux_heads.len(),
            (false, true) => cfg.aux_heads.iter().filter(|&&l| l == 0).count(),
            (false, false) => 0,
        };
        for _ in 0..heads {
            self.conv(1, classes);
            self.image(1, LOSS_PER_HEAD as usize * classes);
        }
        self.image(1, 1);

        // The batch: the scan (x, y, z, i and labels), the feature rows and labels, and at every
        // stride each point's pixel and cell (arrays and tensors) and the points in cell order;
        // each pixel's cell (array and tensor).
        let mut strides = vec![1];
        strides.extend(cfg.stage_strides());
        strides.sort_unstable();
        strides.dedup();
        self.c.data_per_point = 6 + 5 + 5 * strides.len() as u64;
        self.c.data_per_scan = strides.iter().map(|&s| 2 * self.plane(s) + 2 * self.cells(s)).sum();
        self.c
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::DatasetKind;

    fn tiny() -> ModelConfig {
        ModelConfig::frnet_tiny(DatasetKind::SemanticKitti)
    }

    /// A tiny frustum model on a 4×8 grid with one stage at stride 1, counted by hand.
    #[test]
    fn hand_counted_tiny_config() {
        let cfg = ModelConfig {
            grid: mixing::GridSpec { height: 4, width: 8, ..tiny().grid },
            num_classes: 3,
            ignore_index: 2,
            encoder_channels: vec![2, 2, 2, 2],
            compression_channels: 2,
            stem_channels: vec![2],
            channels: 2,
            blocks: vec![1],
            strides: vec![1],
            fuse_channels: vec![2],
            point_fuse_channels: vec![2],
            aux_heads: vec![0],
            ..tiny()
        };
        cfg.validate().unwrap();
        let (n, pixels) = (10u64, 32u64);
        let e = train_step_peak_bytes(&cfg, 1, n as usize);
        // Per point: FFE 2·8 input + 4 linears × 4 = 32; point stem 2 + 4 + 4 = 10; stage
        // fusion 6 + 4 = 10; point fusion cat 4 + linear 4 = 8; FRHead gather 2 + 4 × (4 + 2)
        // + classifier 6 + CE 12 = 44.
        let per_point = 32 + 10 + 10 + 8 + 44;
        assert_eq!(e.activations_points_bytes, 4 * n * per_point);
        // Per pixel: FFE image 2; stem 4; fusion stem pool 2, cat 4, conv 4; block 8; fusion
        // pool 2, cat 4, 3 convs 12, Z·A and +Y 4; fuse cat 4, conv 4; head 6 + loss 72; labels 1.
        let per_pixel = 2 + 4 + (2 + 4 + 4) + 8 + (2 + 4 + 12 + 4) + (4 + 4) + (6 + 72) + 1;
        // Per cell (10 of 32 pixels occupied): FFE rows and argmax 4 + compression 6; the two
        // pools' argmax 2 + 2.
        let per_cell = 4 + 6 + 2 + 2;
        assert_eq!(e.activations_2d_bytes, 4 * (pixels * per_pixel + n * per_cell));
        // Weights: FFE 8·2 + 3·(2·2) + compression 2·2; stem 9·2·2; point stem 4·2; fusion stem
        // 9·4·2; block 2·9·2·2; fusion 4·2 + 9·4·2 + 2·9·2·2; fuse 9·4·2; point fuse 4·2;
        // FRHead 4 × 2·2 + 2·3; head 2·3.
        let weights = 16 + 12 + 4 + 36 + 8 + 72 + 72 + (8 + 72 + 72) + 72 + 8 + 22 + 6;
        assert_eq!(e.params_bytes, 4 * weights);
        assert_eq!(e.optimizer_bytes, 2 * e.grads_bytes);
        let act = (e.activations_2d_bytes + e.activations_points_bytes) as f64;
        assert_eq!(e.backward_bytes, (BACKWARD_FACTOR * act).round() as u64);
        // Data: 6 + 5 + 5 per point at one stride; pixel cells and cell arrays 2 · 32 + 2 · 10.
        assert_eq!(e.data_bytes, 4 * (16 * n + 2 * pixels + 2 * n));
        let parts = e.params_bytes
            + e.grads_bytes
            + e.optimizer_bytes
            + e.activations_2d_bytes
            + e.activations_points_bytes
            + e.backward_bytes
            + e.data_bytes
            + BASE_BYTES;
        assert_eq!(e.total_bytes, parts);
    }

    #[test]
    fn grows_with_points_grid_and_batch() {
        let cfg = tiny();
        let at = |c: &ModelConfig, b, n| train_step_peak_bytes(c, b, n).total_bytes;
        assert!(at(&cfg, 1, 20_000) < at(&cfg, 1, 40_000));
        assert!(at(&cfg, 1, 40_000) < at(&cfg, 1, 130_000));
        let wide =
            ModelConfig { grid: mixing::GridSpec { width: 2 * cfg.grid.width, ..cfg.grid }, ..cfg.clone() };
        assert!(at(&cfg, 1, 50_000) < at(&wide, 1, 50_000));
        assert!(at(&cfg, 1, 50_000) < at(&cfg, 2, 50_000));
        // Activations and data scale with the batch exactly; weights do not.
        let (one, two) = (train_step_peak_bytes(&cfg, 1, 9000), train_step_peak_bytes(&cfg, 2, 9000));
        assert_eq!(two.activations_points_bytes, 2 * one.activations_points_bytes);
        assert_eq!(two.activations_2d_bytes, 2 * one.activations_2d_bytes);
        assert_eq!(two.params_bytes, one.params_bytes);
    }

    #[test]
    fn bigger_presets_need_more() {
        let kitti = DatasetKind::SemanticKitti;
        let gib_of = |name: &str| {
            train_step_peak_bytes(&ModelConfig::preset(name, kitti).unwrap(), 1, 124_668).total_gib()
        };
        let (t, c, f, p) = (gib_of("frnet-tiny"), gib_of("frnet-cpu"), gib_of("fast-frnet"), gib_of("frnet"));
        assert!(t < c && c < f && f < p, "{t} {c} {f} {p}");
        // The range-view baseline has no point branch.
        let rv = train_step_peak_bytes(&ModelConfig::preset("range-view", kitti).unwrap(), 1, 124_668);
        assert_eq!(rv.activations_points_bytes, 0);
    }

    #[test]
    fn teacher_adds_one_copy_of_the_weights() {
        let e = train_step_peak_bytes(&tiny(), 1, 1000);
        let t = e.with_teacher();
        assert_eq!(t.params_bytes, 2 * e.params_bytes);
        assert_eq!(t.total_bytes, e.total_bytes + e.params_bytes);
    }
}
