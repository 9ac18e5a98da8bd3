//! One semi-supervised step (design §11): the labeled and unlabeled batches, the teacher's
//! pseudo-labels, the mixed batch, the three losses, the optimiser step and the EMA.

use candle_core::{Device, Tensor, D};
use candle_nn::VarMap;
use frnet::batch::Batch;
use frnet::model::{Frnet, ModelConfig};
use frnet::optim::{clip_grad_norm, AdamW};
use frnet::train::{frnet_loss, sample_index, ScanSet};
use mixing::{Pipeline, Scan};
use rayon::prelude::*;

use super::ema::ema_update;
use crate::mix::{mix_pair, Mixers};
use crate::pseudo_label::pseudo_labels;
use crate::{SemiError, SemiRunConfig};

/// Seed streams, each xor-ed into `loop.seed`: the labeled draws are the supervised
/// Trainer's own (so `fraction = 1` samples as it does), the others are independent of them.
const LABELED_SUBSAMPLE: u64 = 0x005e_ed0f_9017;
const UNLABELED_ORDER: u64 = 0x0a11_ab31_ed00;
const UNLABELED_SUBSAMPLE: u64 = 0x0a11_5ab5_a3b1;
const UNLABELED_VIEW: u64 = 0x0a11_0f1e_3e00;
const MIX: u64 = 0x0003_1c0f_a1a5;

/// The teacher, the student and everything a step reads.
pub(super) struct SemiState {
    pub cfg: SemiRunConfig,
    pub model_cfg: ModelConfig,
    pub student_vars: VarMap,
    pub student: Frnet,
    pub teacher_vars: VarMap,
    /// The teacher over detached parameters and its own BN statistics (shared storage with
    /// `teacher_vars`): its forwards record no graph, and a training-mode forward updates its
    /// running statistics in place.
    pub teacher: Frnet,
    pub optimizer: AdamW,
    pub labeled: ScanSet,
    pub unlabeled: ScanSet,
    /// `augment.train`, with the labeled subset as the mixers' source.
    pub pipeline: Pipeline,
    /// The unsup view of §11 (+ RangeInterpolation per `augment.range_interp`).
    pub view: Pipeline,
    pub mixers: Mixers,
    pub device: Device,
}

/// The numbers of one step.
pub(super) struct StepOut {
    pub loss: f64,
    pub sup: f64,
    pub mix: f64,
    pub consistency: f64,
    pub pseudo_kept: f64,
    pub teacher_confidence: f64,
    pub grad_norm: f64,
}

/// Keeps `max` random points of `scan` (as `Trainer::batch_for_step`).
fn subsample(scan: Scan, max: Option<usize>, seed: u64, k: u64) -> Scan {
    match max.filter(|&m| m < scan.len()) {
        Some(max) => {
            let mut rng = mixing::sample_rng(seed, k);
            let mut keep = rand::seq::index::sample(&mut rng, scan.len(), max).into_vec();
            keep.sort_unstable();
            scan.select(&keep)
        }
        None => scan,
    }
}

/// Mean over rows of the largest probability outside the ignore class.
fn mean_confidence(probs: &[f32], classes: usize, ignore: usize) -> f64 {
    let rows = probs.chunks_exact(classes.max(1));
    let n = rows.len().max(1) as f64;
    let best =
        |r: &[f32]| r.iter().enumerate().filter(|&(k, _)| k != ignore).fold(0f32, |m, (_, &p)| m.max(p));
    rows.map(|r| best(r) as f64).sum::<f64>() / n
}

impl SemiState {
    fn fail(step: u64) -> impl Fn(candle_core::Error) -> SemiError {
        move |e| SemiError::Step { step, what: e.to_string() }
    }

    /// The `loop.batch_size` labeled scans of `step`, augmented by `augment.train`.
    pub fn labeled_scans(&self, step: u64) -> Result<Vec<Scan>, SemiError> {
        let (b, seed) = (self.cfg.train.train.batch_size as u64, self.cfg.train.train.seed);
        (0..b)
            .into_par_iter()
            .map(|j| {
                let k = step * b + j;
                let err = |what: String| SemiError::Step { step, what };
                let scan = self.labeled.load_scan(sample_index(seed, k, self.labeled.len()));
                let scan = subsample(
                    scan.map_err(|e| err(e.to_string()))?,
                    self.cfg.train.data.max_points,
                    seed ^ LABELED_SUBSAMPLE,
                    k,
                );
                let out = self.pipeline.run_sample(seed, k, &scan, &self.labeled);
                Ok(out.map_err(|e| err(format!("augmentation: {e}")))?.1)
            })
            .collect()
    }

    /// The `batch_size · unlabeled_ratio` unlabeled scans of `step`, labels dropped, in the
    /// view teacher and student share.
    pub fn unlabeled_scans(&self, step: u64) -> Result<Vec<Scan>, SemiError> {
        let n = (self.cfg.train.train.batch_size * self.cfg.semi.unlabeled_ratio) as u64;
        let seed = self.cfg.train.train.seed;
        let none: Vec<Scan> = Vec::new();
        (0..n)
            .into_par_iter()
            .map(|j| {
                let k = step * n + j;
                let err = |what: String| SemiError::Step { step, what };
                let i = sample_index(seed ^ UNLABELED_ORDER, k, self.unlabeled.len());
                let mut scan = self.unlabeled.load_scan(i).map_err(|e| err(e.to_string()))?;
                (scan.semantic, scan.instance) = (None, None);
                let scan = subsample(scan, self.cfg.train.data.max_points, seed ^ UNLABELED_SUBSAMPLE, k);
                let out = self.view.run_sample(seed ^ UNLABELED_VIEW, k, &scan, &none);
                Ok(out.map_err(|e| err(format!("unlabeled view: {e}")))?.1)
            })
            .collect()
    }

    fn batch(&self, scans: &[Scan], step: u64) -> Result<Batch, SemiError> {
        Batch::new(scans, &self.model_cfg, &self.device).map_err(Self::fail(step))
    }

    /// Main-head logits of a training-mode forward.
    fn point_logits(model: &Frnet, batch: &Batch, step: u64) -> Result<Tensor, SemiError> {
        let out = model.forward_t(batch, true).map_err(Self::fail(step))?;
        out.points.ok_or_else(|| SemiError::Step { step, what: "the model has no point head".into() })
    }

    /// One optimiser step at learning rate `lr`, then the EMA update of the teacher.
    pub fn train_step(&mut self, step: u64, lr: f64) -> Result<StepOut, SemiError> {
        let fail = Self::fail(step);
        let semi = self.cfg.semi.clone();
        let ignore = self.model_cfg.ignore_index;
        let lab_scans = self.labeled_scans(step)?;
        let mut unl_scans = self.unlabeled_scans(step)?;
        let lab = self.batch(&lab_scans, step)?;
        let unl = self.batch(&unl_scans, step)?;

        // The teacher: training-mode BN (its own statistics move), no graph (detached weights).
        let t_unl = candle_nn::ops::softmax(&Self::point_logits(&self.teacher, &unl, step)?, D::Minus1)
            .and_then(|t| t.detach().contiguous())
            .map_err(&fail)?;
        let probs: Vec<f32> = t_unl.flatten_all().and_then(|t| t.to_vec1()).map_err(&fail)?;
        let labels = pseudo_labels(&probs, self.model_cfg.num_classes, semi.threshold, ignore);
        let kept = labels.iter().filter(|&&l| l != ignore).count() as f64 / labels.len().max(1) as f64;
        let confidence = mean_confidence(&probs, self.model_cfg.num_classes, ignore as usize);
        for (b, scan) in unl_scans.iter_mut().enumerate() {
            scan.semantic = Some(labels[unl.offsets[b]..unl.offsets[b + 1]].to_vec());
        }

        // Supervised loss on the labeled batch (main head and auxiliary frustum heads).
        let out_lab = self.student.forward_t(&lab, true).map_err(&fail)?;
        let (sup, sup_parts) = frnet_loss(&out_lab, &lab, &self.cfg.train.loss, ignore).map_err(&fail)?;
        let mut total = sup;
        let (mut mix_v, mut cons_v) = (0.0, 0.0);

        // The mixed batch: pair i is labeled i mod B with unlabeled i, two mixes per pair.
        if semi.mix_weight > 0.0 {
            let (b, n) = (lab_scans.len(), unl_scans.len() as u64);
            let seed = self.cfg.train.train.seed ^ MIX;
            let mixed: Vec<Scan> = (0..unl_scans.len())
                .into_par_iter()
                .map(|i| {
                    let mut rng = mixing::sample_rng(seed, step * n + i as u64);
                    let pair = mix_pair(semi.mixer, &self.mixers, &mut rng, &lab_scans[i % b], &unl_scans[i]);
                    let pair = pair.map_err(|what| SemiError::Step { step, what })?;
                    let (m1, m2) = pair.ok_or_else(|| SemiError::Step { step, what: "no mixer".into() })?;
                    Ok([m1, m2])
                })
                .collect::<Result<Vec<_>, SemiError>>()?
                .into_iter()
                .flatten()
                .collect();
            let mix_batch = self.batch(&mixed, step)?;
            let out = self.student.forward_t(&mix_batch, true).map_err(&fail)?;
            let (mix, parts) = frnet_loss(&out, &mix_batch, &self.cfg.train.loss, ignore).map_err(&fail)?;
            mix_v = parts.total;
            total = (total + (mix * semi.mix_weight).map_err(&fail)?).map_err(&fail)?;
        }

        // Mean-teacher consistency over the labeled and unlabeled batches (teacher detached).
        if semi.consistency_weight > 0.0 {
            let s_lab = out_lab
                .points
                .clone()
                .ok_or_else(|| SemiError::Step { step, what: "no point head".into() })?;
            let s_unl = Self::point_logits(&self.student, &unl, step)?;
            let t_lab = candle_nn::ops::softmax(&Self::point_logits(&self.teacher, &lab, step)?, D::Minus1)
                .map_err(&fail)?;
            let student =
                candle_nn::ops::softmax(&Tensor::cat(&[&s_lab, &s_unl], 0).map_err(&fail)?, D::Minus1);
            let teacher = Tensor::cat(&[&t_lab, &t_unl], 0).map(|t| t.detach()).map_err(&fail)?;
            let mse = student.and_then(|s| (s - teacher)?.sqr()?.mean_all()).map_err(&fail)?;
            cons_v = mse.to_scalar::<f32>().map_err(&fail)? as f64;
            total = (total + (mse * semi.consistency_weight).map_err(&fail)?).map_err(&fail)?;
        }

        let loss = total.to_scalar::<f32>().map_err(&fail)? as f64;
        if !loss.is_finite() {
            let what = format!(
                "the loss is {loss} (supervised {}, mixed {mix_v}, consistency {cons_v}); stopping",
                sup_parts.total
            );
            return Err(SemiError::Step { step, what });
        }
        let mut grads = total.backward().map_err(&fail)?;
        let max = self.cfg.train.train.grad_clip.unwrap_or(f64::INFINITY);
        let grad_norm = clip_grad_norm(&mut grads, self.optimizer.params(), max).map_err(&fail)?;
        if !grad_norm.is_finite() {
            return Err(SemiError::Step {
                step,
                what: format!("the gradient norm is {grad_norm}; stopping"),
            });
        }
        self.optimizer.step(&grads, lr).map_err(&fail)?;
        ema_update(&self.teacher_vars, &self.student_vars, semi.ema_momentum).map_err(&fail)?;
        Ok(StepOut {
            loss,
            sup: sup_parts.total,
            mix: mix_v,
            consistency: cons_v,
            pseudo_kept: kept,
            teacher_confidence: confidence,
            grad_norm,
        })
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn mean_confidence_skips_the_ignore_class() {
        // Rows' best non-ignore (class 1 ignored) probabilities: 0.1 and 0.5.
        let probs = [0.1, 0.8, 0.1, 0.5, 0.2, 0.3];
        assert!((super::mean_confidence(&probs, 3, 1) - 0.3).abs() < 1e-7);
        assert_eq!(super::mean_confidence(&[], 3, 1), 0.0);
    }
}
