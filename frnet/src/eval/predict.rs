//! Predicting one scan and scoring a split.

use std::time::Instant;

use candle_core::{Device, Tensor, D};
use mixing::{Cell, Flip, FlipPlan, RangeImage, RangeInterp, Rotate, Scale, Scan, Transform, Translate};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::batch::Batch;
use crate::data::DataError;
use crate::knn::{knn_postprocess, KnnError};
use crate::metrics::{ConfusionMatrix, MetricsError, SegReport};
use crate::model::Frnet;
use crate::train::{subsample, Budget, EvalConfig, ScanSet};

/// Why a prediction or an evaluation failed, its source kept.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error(transparent)]
    Data(#[from] DataError),
    #[error("{}: no labels to score against", .0.display())]
    NoLabels(std::path::PathBuf),
    /// RangeInterpolation or a TTA view.
    #[error(transparent)]
    Augment(#[from] mixing::Error),
    #[error(transparent)]
    Model(#[from] candle_core::Error),
    #[error(transparent)]
    Knn(#[from] KnnError),
    #[error(transparent)]
    Metrics(#[from] MetricsError),
}

/// What a model predicts for one scan.
#[derive(Debug, Clone)]
pub struct Prediction {
    /// One training id per input point (never the ignore id).
    pub labels: Vec<u32>,
    /// Per-pixel models without TTA: each point's own pixel class before KNN (the "2D-to-3D by
    /// nearest pixel" labels of the pilot study).
    pub nearest: Option<Vec<u32>>,
    /// Per-pixel models: (predicted, target) class of every pixel of the view, the 2D score's
    /// input; the target is ignore where a pixel is empty or unlabelled.
    pub pixels: Option<(Vec<u32>, Vec<u32>)>,
}

/// A model with everything needed to predict scans the authors' way.
pub struct Predictor<'a> {
    pub model: &'a Frnet,
    pub eval: EvalConfig,
    /// Test-time RangeInterpolation (Tab. 4 "RI"); `None` switches it off.
    pub interp: Option<RangeInterp>,
    pub device: Device,
}

/// The index of the largest value of `row`, skipping `skip` (the ignore logit, which the
/// authors' argmax can return; we never predict it).
fn argmax_skip(row: &[f32], skip: usize) -> u32 {
    let mut best = if skip == 0 { 1 } else { 0 };
    for (k, &v) in row.iter().enumerate() {
        if k != skip && v > row[best] {
            best = k;
        }
    }
    best as u32
}

/// The TTA views (design §6): no flip, negate x, negate y, both; each with a fresh random
/// rotation, scale and translation in the training ranges.
fn tta_views(scan: &Scan, rng: &mut ChaCha8Rng) -> Result<Vec<Scan>, EvalError> {
    let flips = [(false, false), (true, false), (false, true), (true, true)];
    let rot = Rotate { range: [-std::f64::consts::PI, std::f64::consts::PI] };
    let scale = Scale { range: [0.95, 1.05] };
    let shift = Translate { std: [0.1; 3] };
    let mut views = Vec::new();
    for (x, y) in flips {
        let mut v = Flip::default().apply(&FlipPlan { x, y }, scan)?;
        v = rot.run(rng, &v)?.1;
        v = scale.run(rng, &v)?.1;
        v = shift.run(rng, &v)?.1;
        views.push(v);
    }
    Ok(views)
}

impl Predictor<'_> {
    /// Predicts `scan` (labels, if any, in training ids: they only feed the 2D target).
    /// `seed_index` keys the TTA draws, so a scan's prediction does not depend on its position.
    pub fn predict(&self, scan: &Scan, seed_index: u64) -> Result<Prediction, EvalError> {
        self.predict_input(&self.interpolate(scan)?, seed_index)
    }

    /// The scan as the model meets it: with test-time RangeInterpolation's points added when
    /// the predictor has one.
    pub fn interpolate(&self, scan: &Scan) -> Result<Scan, EvalError> {
        Ok(match &self.interp {
            Some(ri) => ri.run(&mut ChaCha8Rng::seed_from_u64(0), scan)?.1,
            None => scan.clone(),
        })
    }

    /// [`Self::predict`] of a scan already [`Self::interpolate`]d: labels of its measured points.
    pub fn predict_input(&self, input: &Scan, seed_index: u64) -> Result<Prediction, EvalError> {
        let cfg = &self.model.cfg;
        let ignore = cfg.ignore_index as usize;
        let k = cfg.num_classes;
        let originals = input.original_indices();
        let views = if self.eval.tta {
            let mut rng =
                ChaCha8Rng::seed_from_u64(self.eval.seed ^ seed_index.wrapping_mul(0x2545_f491_4f6c_dd1d));
            tta_views(input, &mut rng)?
        } else {
            vec![input.clone()]
        };
        let mut probs = vec![0f32; input.len() * k];
        let mut nearest = None;
        let mut pixels = None;
        let mut knn_labels = None;
        for view in &views {
            let batch = Batch::new(std::slice::from_ref(view), cfg, &self.device)?;
            let logits = self.model.predict_logits(&batch)?;
            let per_point: Tensor = if cfg.predicts_pixels() {
                // [1, K, H, W] → per-pixel softmax → each point reads its pixel.
                let p = candle_nn::ops::softmax(&logits, 1)?;
                let (_, _, h, w) = p.dims4()?;
                let rows = p.squeeze(0).and_then(|t| t.reshape((k, h * w))).and_then(|t| t.t())?;
                let rows = rows.contiguous()?;
                if !self.eval.tta {
                    let flat: Vec<Vec<f32>> = rows.to_vec2()?;
                    let pix_class: Vec<u32> = flat.iter().map(|r| argmax_skip(r, ignore)).collect();
                    let (knn, near) = self.knn(view, &batch, &pix_class, h, w)?;
                    knn_labels = Some(knn);
                    nearest = Some(near);
                    let target = batch.pixel_labels().unwrap_or_else(|| vec![cfg.ignore_index; h * w]);
                    pixels = Some((pix_class, target));
                }
                rows.index_select(batch.cells(1).point_pixel_tensor(), 0)?
            } else {
                candle_nn::ops::softmax(&logits, D::Minus1)?
            };
            let v: Vec<f32> = per_point.flatten_all().and_then(|t| t.to_vec1())?;
            for (a, b) in probs.iter_mut().zip(v) {
                *a += b;
            }
        }
        let all: Vec<u32> = match knn_labels {
            Some(l) => l,
            None => probs.chunks(k).map(|r| argmax_skip(r, ignore)).collect(),
        };
        let pick = |v: &[u32]| originals.iter().map(|&i| v[i]).collect::<Vec<u32>>();
        Ok(Prediction { labels: pick(&all), nearest: nearest.map(|n| pick(&n)), pixels })
    }

    /// RangeNet++ KNN over the view's range image at the model grid, and the nearest-pixel labels.
    fn knn(
        &self,
        view: &Scan,
        batch: &Batch,
        pix_class: &[u32],
        h: usize,
        w: usize,
    ) -> Result<(Vec<u32>, Vec<u32>), EvalError> {
        let cfg = &self.model.cfg;
        let grid = cfg.grid.grid()?;
        // The batch already projected the view (eq. 1); its cells give the range image.
        let cells: Vec<Cell> =
            batch.rows.iter().zip(&batch.cols).map(|(&row, &col)| Cell { row, col }).collect();
        let image = RangeImage::build(&grid, view, &cells);
        let proj_range: Vec<f32> =
            image.range.iter().map(|&r| if r.is_finite() { r } else { -1.0 }).collect();
        let rowcol: Vec<(u32, u32)> = batch.rows.iter().zip(&batch.cols).map(|(&r, &c)| (r, c)).collect();
        let knn = knn_postprocess(
            &self.eval.knn,
            h,
            w,
            &proj_range,
            pix_class,
            &rowcol,
            &batch.ranges,
            cfg.num_classes,
            cfg.ignore_index,
        )?;
        let near = batch
            .rows
            .iter()
            .zip(&batch.cols)
            .map(|(&r, &c)| pix_class[r as usize * w + c as usize])
            .collect();
        Ok((knn, near))
    }
}

/// Scores of a split.
#[derive(Debug, Clone, Serialize)]
pub struct EvalReport {
    pub scans: usize,
    pub seconds: f64,
    /// Point-wise (3D) scores: the main head, or KNN for per-pixel models.
    pub points: ConfusionMatrix,
    /// Per-pixel models: points labelled by their own pixel (no KNN).
    pub nearest: Option<ConfusionMatrix>,
    /// Per-pixel models: the 2D score on the image.
    pub pixels: Option<ConfusionMatrix>,
}

impl EvalReport {
    pub fn report(&self, names: &[&str]) -> SegReport {
        self.points.report(names)
    }
}

/// Predicts and scores every scan of `set` (which must have labels), each in full or, with
/// `eval.max_points`, that many of its points.
pub fn evaluate(p: &Predictor, set: &ScanSet, progress: impl FnMut(usize)) -> Result<EvalReport, EvalError> {
    evaluate_subsampled(p, set, p.eval.budget(), p.eval.seed, progress)
}

/// The ChaCha stream (xor-ed into the seed) of [`evaluate_subsampled`]'s point draw.
pub const EVAL_SUBSAMPLE: u64 = 0x0e7a_15ab_5a3b;

/// [`evaluate`] on at most `budget.max_points` random points of each scan (`None`: all), scan
/// `i` drawn from stream `(seed ^ EVAL_SUBSAMPLE, i)` as training draws its budget: a model
/// trained under `dataset.max_points` then meets the density it learned on. The budget cuts
/// the scan before test-time RangeInterpolation (`input`) or after it (`output`, with the
/// created points); only the measured points among those kept are scored. With
/// `eval.corrupt`, scan `i` is corrupted first ([`crate::eval::EvalCorrupt::apply`]).
pub fn evaluate_subsampled(
    p: &Predictor,
    set: &ScanSet,
    budget: Budget,
    seed: u64,
    mut progress: impl FnMut(usize),
) -> Result<EvalReport, EvalError> {
    let start = Instant::now();
    let classes = set.kind.label_map().num_classes();
    let mut points = ConfusionMatrix::new(classes);
    let (mut nearest, mut pixels) = (None::<ConfusionMatrix>, None::<ConfusionMatrix>);
    for i in 0..set.len() {
        let (stream, k) = (seed ^ EVAL_SUBSAMPLE, i as u64);
        let mut scan = set.load_scan(i)?;
        if let Some(c) = &p.eval.corrupt {
            scan = c.apply(set.kind, k, &scan)?;
        }
        let scan = subsample(scan, budget.input(), stream, k);
        let input = subsample(p.interpolate(&scan)?, budget.output(), stream, k);
        let labels =
            input.semantic.as_ref().ok_or_else(|| EvalError::NoLabels(set.refs[i].points.clone()))?;
        let gt: Vec<u32> = input.original_indices().into_iter().map(|j| labels[j]).collect();
        let pred = p.predict_input(&input, k)?;
        points.update(&gt, &pred.labels)?;
        if let Some(n) = &pred.nearest {
            nearest.get_or_insert_with(|| ConfusionMatrix::new(classes)).update(&gt, n)?;
        }
        if let Some((pp, pt)) = &pred.pixels {
            pixels.get_or_insert_with(|| ConfusionMatrix::new(classes)).update(pt, pp)?;
        }
        progress(i + 1);
    }
    Ok(EvalReport { scans: set.len(), seconds: start.elapsed().as_secs_f64(), points, nearest, pixels })
}
