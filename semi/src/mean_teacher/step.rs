//! One mean-teacher step (design §11): the labeled and unlabeled batches, the teacher's
//! pseudo-labels, the mixed batch, the three losses, the optimiser step and the EMA.

use candle_core::{Tensor, D};
use frnet::batch::Batch;
use frnet::model::Frnet;
use frnet::train::{
    frnet_loss, frnet_loss_pseudo, labeled_scans, optimise, plans, sample_index, subsample, MixRecord,
    ScanPlan, SemiParts, StepPlans, StepStats, TrainError,
};
use mixing::Scan;
use rayon::prelude::*;

use super::ema::ema_update;
use super::MeanTeacherStep;
use crate::mix::mix_pair;
use crate::pseudo_label::{pseudo_labels, PseudoStats};

/// Seed streams, each xor-ed into `loop.seed`: the labeled draws are the supervised step's own
/// (so `fraction = 1` samples as it does), the others are independent of them.
const UNLABELED_ORDER: u64 = 0x0a11_ab31_ed00;
const UNLABELED_SUBSAMPLE: u64 = 0x0a11_5ab5_a3b1;
const UNLABELED_VIEW: u64 = 0x0a11_0f1e_3e00;
const MIX: u64 = 0x0003_1c0f_a1a5;

/// Mean over rows of the largest probability outside the ignore class.
fn mean_confidence(probs: &[f32], classes: usize, ignore: usize) -> f64 {
    let rows = probs.chunks_exact(classes.max(1));
    let n = rows.len().max(1) as f64;
    let best =
        |r: &[f32]| r.iter().enumerate().filter(|&(k, _)| k != ignore).fold(0f32, |m, (_, &p)| m.max(p));
    rows.map(|r| best(r) as f64).sum::<f64>() / n
}

/// A step's unlabeled scans, their ground truth (diagnostics only) and the records that replay
/// them (points only: the view runs on scans without labels).
pub(super) struct Unlabeled {
    pub scans: Vec<Scan>,
    pub truth: Option<Vec<u32>>,
    pub plans: Vec<ScanPlan>,
}

fn fail(step: u64) -> impl Fn(candle_core::Error) -> TrainError {
    move |e| TrainError::Step { step, what: e.to_string() }
}

impl MeanTeacherStep {
    /// The `batch_size · unlabeled_ratio` unlabeled scans of `step`, labels dropped, in the
    /// view teacher and student share.
    pub fn unlabeled_scans(&self, step: u64) -> Result<Vec<Scan>, TrainError> {
        Ok(self.unlabeled_batch(step)?.0)
    }

    /// [`Self::unlabeled_scans`] and, when every one has labels on disk, their ground truth
    /// per point in batch order (ignore for points the view created). The ground truth is held
    /// apart from the scans: it only feeds [`PseudoStats`], never a loss.
    pub fn unlabeled_batch(&self, step: u64) -> Result<(Vec<Scan>, Option<Vec<u32>>), TrainError> {
        let built = self.unlabeled_built(step)?;
        Ok((built.scans, built.truth))
    }

    /// [`Self::unlabeled_batch`] and the records that replay its scans.
    pub(super) fn unlabeled_built(&self, step: u64) -> Result<Unlabeled, TrainError> {
        let n = (self.lp.batch_size * self.semi.unlabeled_ratio) as u64;
        let seed = self.lp.seed;
        let ignore = self.model_cfg.ignore_index;
        let none: Vec<Scan> = Vec::new();
        let out = (0..n)
            .into_par_iter()
            .map(|j| {
                let k = step * n + j;
                let err = |what: String| TrainError::Step { step, what };
                let i = sample_index(seed ^ UNLABELED_ORDER, k, self.unlabeled.len());
                let (first, last) = (self.budget.input(), self.budget.output());
                let scan = subsample(self.unlabeled.load_scan(i)?, first, seed ^ UNLABELED_SUBSAMPLE, k);
                let mut scan = Scan { instance: None, ..scan };
                let truth = scan.semantic.take();
                let (plan, out) = self
                    .view
                    .run_sample(seed ^ UNLABELED_VIEW, k, &scan, &none)
                    .map_err(|e| err(format!("unlabeled view: {e}")))?;
                let truth = truth.map(|t| {
                    (0..out.len()).map(|p| if out.is_created(p) { ignore } else { t[p] }).collect::<Vec<_>>()
                });
                // The output budget keeps the same points of the scan and of its truth.
                let (out, truth) = match plans::budget(last, seed ^ UNLABELED_SUBSAMPLE, k) {
                    Some(b) if b.keep < out.len() => {
                        let keep = b.indices(out.len());
                        (out.select(&keep), truth.map(|t| keep.iter().map(|&p| t[p]).collect()))
                    }
                    _ => (out, truth),
                };
                let own = plans::budget(first, seed ^ UNLABELED_SUBSAMPLE, k);
                let files = plans::ScanFiles::of(&self.unlabeled.refs[i], false);
                let mut record = plans::scan_plan("unlabeled", files, own, plan, &[], |_| None);
                record.push_budget(plans::budget(last, seed ^ UNLABELED_SUBSAMPLE, k));
                Ok((out, truth, record))
            })
            .collect::<Result<Vec<_>, TrainError>>()?;
        let truth_known = out.iter().all(|(_, t, _)| t.is_some());
        let truth =
            truth_known.then(|| out.iter().flat_map(|(_, t, _)| t.iter().flatten().copied()).collect());
        let (scans, plans) = out.into_iter().map(|(s, _, r)| (s, r)).unzip();
        Ok(Unlabeled { scans, truth, plans })
    }

    fn batch(&self, scans: &[Scan], step: u64) -> Result<Batch, TrainError> {
        Batch::new(scans, &self.model_cfg, &self.device).map_err(fail(step))
    }

    /// Main-head logits of a training-mode forward.
    fn point_logits(model: &Frnet, batch: &Batch, step: u64) -> Result<Tensor, TrainError> {
        let out = model.forward_t(batch, true).map_err(fail(step))?;
        out.points.ok_or_else(|| TrainError::Step { step, what: "the model has no point head".into() })
    }

    /// The mixed scans of `step`: pair i is labeled i mod B with pseudo-labeled i, two mixes
    /// per pair from one plan, each pair on its own stream; with each pair's record.
    pub(super) fn mixed_scans(
        &self,
        step: u64,
        lab: &[Scan],
        unl: &[Scan],
    ) -> Result<(Vec<Scan>, Vec<MixRecord>), TrainError> {
        let (b, n) = (lab.len(), unl.len() as u64);
        let seed = self.lp.seed ^ MIX;
        let pairs = (0..unl.len())
            .into_par_iter()
            .map(|i| {
                let mut rng = mixing::sample_rng(seed, step * n + i as u64);
                let pair = mix_pair(self.semi.mixer, &self.mixers, &mut rng, &lab[i % b], &unl[i]);
                let pair = pair.map_err(|what| TrainError::Step { step, what })?;
                let pair = pair.ok_or_else(|| TrainError::Step { step, what: "no mixer".into() })?;
                let op = self.semi.mixer.name().to_string();
                let record = pair.plan.map(|plan| MixRecord { op, labeled: i % b, unlabeled: i, plan });
                Ok(([pair.first, pair.second], record))
            })
            .collect::<Result<Vec<_>, TrainError>>()?;
        let (scans, records): (Vec<_>, Vec<_>) = pairs.into_iter().unzip();
        Ok((scans.into_iter().flatten().collect(), records.into_iter().flatten().collect()))
    }

    /// One optimiser step at learning rate `lr`, then the EMA update of the teacher.
    pub fn train_step(&mut self, step: u64, lr: f64) -> Result<StepStats, TrainError> {
        let fail = fail(step);
        let semi = self.semi.clone();
        let ignore = self.model_cfg.ignore_index;
        let sched = semi.scheduled(step.saturating_sub(self.start));
        let (lab_scans, labeled) = labeled_scans(&self.labeled, &self.pipeline, &self.lp, self.budget, step)?;
        let Unlabeled { scans: mut unl_scans, truth, plans: unlabeled } = self.unlabeled_built(step)?;
        let mut plans = StepPlans { labeled, unlabeled, mixed: Vec::new() };
        let lab = self.batch(&lab_scans, step)?;
        let unl = self.batch(&unl_scans, step)?;

        // The teacher: training-mode BN (its own statistics move), no graph (detached weights).
        let t_unl = candle_nn::ops::softmax(&Self::point_logits(&self.teacher, &unl, step)?, D::Minus1)
            .and_then(|t| t.detach().contiguous())
            .map_err(&fail)?;
        let probs: Vec<f32> = t_unl.flatten_all().and_then(|t| t.to_vec1()).map_err(&fail)?;
        let classes = self.model_cfg.num_classes;
        let labels = pseudo_labels(&probs, classes, sched.threshold, ignore);
        let kept = labels.iter().filter(|&&l| l != ignore).count() as f64 / labels.len().max(1) as f64;
        let confidence = mean_confidence(&probs, classes, ignore as usize);
        let stats = PseudoStats::of(&probs, classes, ignore, &labels, truth.as_deref());
        for (b, scan) in unl_scans.iter_mut().enumerate() {
            scan.semantic = Some(labels[unl.offsets[b]..unl.offsets[b + 1]].to_vec());
        }

        // Supervised loss on the labeled batch (main head and auxiliary frustum heads).
        let out_lab = self.student.forward_t(&lab, true).map_err(&fail)?;
        let (sup, sup_parts) = frnet_loss(&out_lab, &lab, &self.loss, ignore).map_err(&fail)?;
        let mut total = sup;
        let (mut mix_v, mut cons_v) = (0.0, 0.0);

        // The mixed batch, on the student.
        if semi.mix_weight > 0.0 {
            let (mixed, records) = self.mixed_scans(step, &lab_scans, &unl_scans)?;
            plans.mixed = records;
            let mix_batch = self.batch(&mixed, step)?;
            let out = self.student.forward_t(&mix_batch, true).map_err(&fail)?;
            // Rejected pseudo-labels are unknown here, not the ignore class (semi/README.md).
            let (mix, parts) = frnet_loss_pseudo(&out, &mix_batch, &self.loss, ignore).map_err(&fail)?;
            mix_v = parts.total;
            total = (total + (mix * semi.mix_weight).map_err(&fail)?).map_err(&fail)?;
        }

        // Mean-teacher consistency over the labeled and unlabeled batches (teacher detached).
        if sched.consistency_weight > 0.0 {
            let s_lab = out_lab
                .points
                .clone()
                .ok_or_else(|| TrainError::Step { step, what: "no point head".into() })?;
            let s_unl = Self::point_logits(&self.student, &unl, step)?;
            let t_lab = candle_nn::ops::softmax(&Self::point_logits(&self.teacher, &lab, step)?, D::Minus1)
                .map_err(&fail)?;
            let student =
                candle_nn::ops::softmax(&Tensor::cat(&[&s_lab, &s_unl], 0).map_err(&fail)?, D::Minus1);
            let teacher = Tensor::cat(&[&t_lab, &t_unl], 0).map(|t| t.detach()).map_err(&fail)?;
            let mse = student.and_then(|s| (s - teacher)?.sqr()?.mean_all()).map_err(&fail)?;
            cons_v = mse.to_scalar::<f32>().map_err(&fail)? as f64;
            total = (total + (mse * sched.consistency_weight).map_err(&fail)?).map_err(&fail)?;
        }

        let describe = || format!("supervised {}, mixed {mix_v}, consistency {cons_v}", sup_parts.total);
        let done = optimise(&total, describe, &mut self.optimizer, self.lp.grad_clip, lr, step)?;
        ema_update(&self.teacher_vars, &self.student_vars, sched.ema_momentum).map_err(&fail)?;
        let points = lab.num_points() + unl.num_points();
        let semi = SemiParts {
            sup: sup_parts.total,
            mix: mix_v,
            consistency: cons_v,
            pseudo_kept: kept,
            teacher_confidence: confidence,
            threshold: sched.threshold as f64,
            consistency_weight: sched.consistency_weight,
            ema_momentum: sched.ema_momentum,
            pseudo_kept_class: stats.kept_by_class,
            pseudo_precision: stats.precision,
            pseudo_recall: stats.recall,
            teacher_accuracy: stats.teacher_accuracy,
        };
        Ok(StepStats {
            loss: frnet::train::LossParts { total: done.loss, ..sup_parts },
            semi: Some(semi),
            grad_norm: done.grad_norm,
            grad_norm_clipped: done.grad_norm_clipped,
            points,
            plans: Some(plans),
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
