//! Collating scans into one network input (design §7 "batches of several scans"): points are
//! concatenated with a batch index, frustum images are stacked, and the cell indexing of every
//! stride the network needs is built once on the host.

use candle_core::{Device, Result, Tensor};
use mixing::{RangeImage, Scan};

use crate::loss::frustum_votes;
use crate::model::{ModelConfig, Representation};
use crate::ops::FrustumIndex;

/// The one-point-per-pixel input of the range-view baseline.
#[derive(Debug, Clone)]
pub struct RangeInput {
    /// `[B, 5, H, W]`: range, x, y, z, intensity of the nearest point; 0 where empty.
    pub image: Tensor,
    /// Global index of the point that owns each pixel, `u32::MAX` for an empty pixel.
    pub owner: Vec<u32>,
    /// Range of the owning point, −1 for an empty pixel (RangeNet++'s convention).
    pub range: Vec<f32>,
}

/// A batch of scans ready for [`crate::model::Frnet::forward_t`].
#[derive(Debug, Clone)]
pub struct Batch {
    pub batch_size: usize,
    /// Scan `b` holds points `offsets[b]..offsets[b + 1]`.
    pub offsets: Vec<usize>,
    /// `[N, F]` point features (x, y, z, intensity).
    pub points: Tensor,
    /// Stride-1 frustum row and column of every point (eq. 1).
    pub rows: Vec<u32>,
    pub cols: Vec<u32>,
    /// Training ids per point (ignore = the config's ignore index), when every scan has labels.
    pub labels: Option<Vec<u32>>,
    /// Points made by RangeInterpolation or pasting; their predictions are not scored.
    pub created: Vec<bool>,
    /// Range of every point.
    pub ranges: Vec<f32>,
    indices: Vec<FrustumIndex>,
    range: Option<RangeInput>,
    num_classes: usize,
    ignore_index: u32,
}

impl Batch {
    /// Collates `scans` (semantic labels already in training ids) for a model with `cfg`.
    pub fn new(scans: &[Scan], cfg: &ModelConfig, device: &Device) -> Result<Self> {
        if scans.is_empty() {
            candle_core::bail!("a batch needs at least one scan");
        }
        let grid = cfg.grid.grid().map_err(candle_core::Error::wrap)?;
        let (h, w) = (grid.height, grid.width);
        let mut offsets = vec![0];
        let (mut feats, mut rows, mut cols, mut batch, mut created, mut ranges) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let with_labels = scans.iter().all(|s| s.semantic.is_some());
        let mut labels = Vec::new();
        let mut range_image = Vec::new();
        let (mut owner, mut owner_range) = (Vec::new(), Vec::new());
        for (b, scan) in scans.iter().enumerate() {
            if scan.is_empty() {
                candle_core::bail!("scan {b} of the batch has no points");
            }
            let base = *offsets.last().unwrap();
            let cells = grid.project_scan(scan);
            for (i, (p, c)) in scan.xyzi.iter().zip(&cells).enumerate() {
                feats.extend_from_slice(&p[..cfg.point_features.min(4)]);
                rows.push(c.row);
                cols.push(c.col);
                batch.push(b as u32);
                created.push(scan.is_created(i));
                ranges.push(scan.range(i));
            }
            if with_labels {
                let sem = scan.semantic.as_ref().unwrap();
                if let Some(&bad) = sem.iter().find(|&&l| l as usize >= cfg.num_classes) {
                    candle_core::bail!(
                        "scan {b}: label {bad} is not a training id below {}",
                        cfg.num_classes
                    );
                }
                labels.extend_from_slice(sem);
            }
            if cfg.representation == Representation::Range {
                let img = RangeImage::build(&grid, scan, &cells);
                let mut chans = vec![0f32; 5 * h * w];
                for (pix, o) in img.owner.iter().enumerate() {
                    match o {
                        Some(i) => {
                            let p = scan.xyzi[*i as usize];
                            let vals = [img.range[pix], p[0], p[1], p[2], p[3]];
                            for (k, v) in vals.iter().enumerate() {
                                chans[k * h * w + pix] = *v;
                            }
                            owner.push(base as u32 + i);
                            owner_range.push(img.range[pix]);
                        }
                        None => {
                            owner.push(u32::MAX);
                            owner_range.push(-1.0);
                        }
                    }
                }
                range_image.extend(chans);
            }
            offsets.push(base + scan.len());
        }
        if cfg.point_features != 4 {
            candle_core::bail!(
                "model.point_features = {}: scans carry x, y, z, intensity (4)",
                cfg.point_features
            );
        }
        let n = rows.len();
        let points = Tensor::from_vec(feats, (n, 4), device)?;
        let mut strides = vec![1];
        for s in cfg.stage_strides() {
            if !strides.contains(&s) {
                strides.push(s);
            }
        }
        let indices = strides
            .iter()
            .map(|&s| FrustumIndex::new(&batch, &rows, &cols, scans.len(), (h, w), s, device))
            .collect::<Result<Vec<_>>>()?;
        let range = if cfg.representation == Representation::Range {
            let image = Tensor::from_vec(range_image, (scans.len(), 5, h, w), device)?;
            Some(RangeInput { image, owner, range: owner_range })
        } else {
            None
        };
        Ok(Self {
            batch_size: scans.len(),
            offsets,
            points,
            rows,
            cols,
            labels: with_labels.then_some(labels),
            created,
            ranges,
            indices,
            range,
            num_classes: cfg.num_classes,
            ignore_index: cfg.ignore_index,
        })
    }

    pub fn num_points(&self) -> usize {
        self.rows.len()
    }

    /// The cell indexing at `stride` (1 or a stage's cumulative stride).
    pub fn cells(&self, stride: usize) -> &FrustumIndex {
        self.indices.iter().find(|i| i.stride == stride).expect("stride indexed by Batch::new")
    }

    /// The range-view input; an error for a frustum model's batch.
    pub fn range_image(&self) -> Result<&Tensor> {
        self.range
            .as_ref()
            .map(|r| &r.image)
            .ok_or_else(|| candle_core::Error::msg("batch has no range image"))
    }

    pub fn range_input(&self) -> Option<&RangeInput> {
        self.range.as_ref()
    }

    /// Per-point training ids as a `u32 [N]` tensor.
    pub fn label_tensor(&self) -> Result<Option<Tensor>> {
        let dev = self.points.device();
        self.labels.as_ref().map(|l| Tensor::from_slice(l, l.len(), dev)).transpose()
    }

    /// The 2D target `[B·H·W]` of the frustum heads: the majority vote of each cell's labels for
    /// frustum models (design §2), the owning point's label for the range view; empty pixels are
    /// ignored.
    pub fn pixel_labels(&self) -> Option<Vec<u32>> {
        self.pixel_labels_voting(true)
    }

    /// [`Self::pixel_labels`]; with `ignore_votes = false` ignore points abstain from the frustum
    /// vote ([`frustum_votes`]), as on mixed scans with rejected pseudo-labels.
    pub fn pixel_labels_voting(&self, ignore_votes: bool) -> Option<Vec<u32>> {
        let labels = self.labels.as_ref()?;
        Some(match &self.range {
            Some(r) => r
                .owner
                .iter()
                .map(|&o| if o == u32::MAX { self.ignore_index } else { labels[o as usize] })
                .collect(),
            None => {
                let idx = self.cells(1);
                frustum_votes(
                    labels,
                    &idx.point_pixel,
                    idx.num_pixels(),
                    self.num_classes,
                    self.ignore_index,
                    ignore_votes,
                )
            }
        })
    }

    /// [`Self::pixel_labels`] as a `u32 [B, H, W]` tensor.
    pub fn pixel_label_tensor(&self) -> Result<Option<Tensor>> {
        self.pixel_label_tensor_voting(true)
    }

    /// [`Self::pixel_labels_voting`] as a `u32 [B, H, W]` tensor.
    pub fn pixel_label_tensor_voting(&self, ignore_votes: bool) -> Result<Option<Tensor>> {
        let idx = self.cells(1);
        let shape = (self.batch_size, idx.height, idx.width);
        let labels = self.pixel_labels_voting(ignore_votes);
        labels.map(|l| Tensor::from_vec(l, shape, self.points.device())).transpose()
    }
}
