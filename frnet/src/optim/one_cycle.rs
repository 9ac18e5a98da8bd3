//! The one-cycle learning-rate schedule of FRNet (design §7: mmengine `OneCycleLR`, 50 000
//! iterations on SemanticKITTI, 150 000 on nuScenes): cosine warm-up from `max_lr / div_factor`
//! to `max_lr` over the first `pct_start` of the run, then cosine annealing down to
//! `initial_lr / final_div_factor`. No momentum cycling (the authors' config leaves AdamW's
//! betas fixed).

use serde::{Deserialize, Serialize};

use super::{check, ConfigError};

/// The one-cycle schedule's shape; the run length comes separately ([`OneCycle::new`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OneCycleConfig {
    /// Peak learning rate (F: configs/_base_/schedules/onecycle-50k.py, `eta_max=0.01`).
    pub max_lr: f64,
    /// Fraction of the run spent warming up (same file, `pct_start=0.2`: peak at iter 10 000).
    pub pct_start: f64,
    /// `initial_lr = max_lr / div_factor` (same file, `div_factor=25` → 4e-4).
    pub div_factor: f64,
    /// `min_lr = initial_lr / final_div_factor` (same file, `final_div_factor=100` → 4e-6).
    pub final_div_factor: f64,
}

impl Default for OneCycleConfig {
    fn default() -> Self {
        Self { max_lr: 0.01, pct_start: 0.2, div_factor: 25.0, final_div_factor: 100.0 }
    }
}

impl OneCycleConfig {
    /// Checks every field (PyTorch's own checks, plus finiteness), naming the bad one.
    pub fn validate(&self) -> Result<(), ConfigError> {
        check("one_cycle.max_lr", self.max_lr, |v| v > 0.0, "needs a finite learning rate > 0")?;
        check(
            "one_cycle.pct_start",
            self.pct_start,
            |v| (0.0..=1.0).contains(&v),
            "needs 0 <= pct_start <= 1",
        )?;
        check("one_cycle.div_factor", self.div_factor, |v| v > 0.0, "needs a finite factor > 0")?;
        check("one_cycle.final_div_factor", self.final_div_factor, |v| v > 0.0, "needs a finite factor > 0")
    }

    /// The learning rate at step 0: `max_lr / div_factor`.
    pub fn initial_lr(&self) -> f64 {
        self.max_lr / self.div_factor
    }

    /// The learning rate at the last step: `initial_lr / final_div_factor`.
    pub fn min_lr(&self) -> f64 {
        self.initial_lr() / self.final_div_factor
    }
}

/// A one-cycle schedule over a run of `total_steps` optimiser steps.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct OneCycle {
    cfg: OneCycleConfig,
    total_steps: u64,
}

impl OneCycle {
    /// The schedule of a run of `total_steps` steps (numbered `0..total_steps`). The config is
    /// used as given; call [`OneCycleConfig::validate`] first.
    pub fn new(cfg: OneCycleConfig, total_steps: u64) -> Self {
        Self { cfg, total_steps }
    }

    pub fn config(&self) -> &OneCycleConfig {
        &self.cfg
    }

    pub fn total_steps(&self) -> u64 {
        self.total_steps
    }

    /// The (fractional) step at which the warm-up ends and the peak `max_lr` is reached:
    /// `pct_start * total_steps - 1`, as PyTorch (9 999 for 50 000 steps).
    pub fn peak_step(&self) -> f64 {
        self.cfg.pct_start * self.total_steps as f64 - 1.0
    }

    /// The learning rate of 0-based step `step`.
    ///
    /// This is `torch.optim.lr_scheduler.OneCycleLR.get_lr` (identical to mmengine's
    /// `OneCycleParamScheduler._get_value`) with `anneal_strategy='cos'`, `three_phase=False`:
    ///
    /// ```text
    /// phases = [(end = pct_start * total - 1, initial_lr -> max_lr),
    ///           (end = total - 1,             max_lr     -> min_lr)]
    /// start = 0
    /// for i, (end, a, b) in enumerate(phases):
    ///     if step <= end or i == last:
    ///         pct = (step - start) / (end - start)
    ///         return b + (a - b) / 2 * (cos(pi * pct) + 1)
    ///     start = end
    /// ```
    ///
    /// Two deliberate differences, both outside a normal run: steps at or past the last one
    /// (`step >= total - 1`, where PyTorch extrapolates at `step == total` and raises past it)
    /// give the final `min_lr`, and a phase of zero length (PyTorch: `ZeroDivisionError`)
    /// counts as finished.
    pub fn lr_at(&self, step: u64) -> f64 {
        let last = self.total_steps.saturating_sub(1);
        let step = step.min(last) as f64;
        let (initial, max, min) = (self.cfg.initial_lr(), self.cfg.max_lr, self.cfg.min_lr());
        let phases = [(self.peak_step(), initial, max), (last as f64, max, min)];
        let mut start = 0.0;
        for (i, &(end, from, to)) in phases.iter().enumerate() {
            if step <= end || i == phases.len() - 1 {
                let span = end - start;
                let pct = if span > 0.0 { (step - start) / span } else { 1.0 };
                return annealing_cos(from, to, pct);
            }
            start = end;
        }
        unreachable!("the last phase always returns")
    }
}

/// PyTorch's `_annealing_cos`: cosine from `start` (pct 0) to `end` (pct 1).
fn annealing_cos(start: f64, end: f64, pct: f64) -> f64 {
    let cos_out = (std::f64::consts::PI * pct).cos() + 1.0;
    end + (start - end) / 2.0 * cos_out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol * b.abs().max(1e-12)
    }

    #[test]
    fn authors_schedule_known_values() {
        let s = OneCycle::new(OneCycleConfig::default(), 50_000);
        assert!(close(s.lr_at(0), 4e-4, 1e-12), "{}", s.lr_at(0));
        assert!(close(s.lr_at(9999), 1e-2, 1e-12), "{}", s.lr_at(9999));
        assert!(close(s.lr_at(49_999), 4e-6, 1e-12), "{}", s.lr_at(49_999));
        // Phase 2 runs from step 9 999 to 49 999, so 29 999 is its exact middle:
        // cos(pi/2) + 1 = 1 -> min + (max - min) / 2 = 4e-6 + (0.01 - 4e-6) / 2 = 0.005002.
        assert!(close(s.lr_at(29_999), 0.005002, 1e-12), "{}", s.lr_at(29_999));
        // Phase 1 at step 5000: pct = 5000/9999 = 0.5 + 5.0005e-5, cos(pi pct) = -sin(1.5709e-4);
        // lr = 0.01 + (4e-4 - 0.01) / 2 * (1 - 1.570953e-4) = 0.0052007541.
        assert!(close(s.lr_at(5000), 0.005_200_754_1, 1e-8), "{}", s.lr_at(5000));
        // Past the end: the final learning rate.
        assert_eq!(s.lr_at(50_000), s.lr_at(49_999));
        assert_eq!(s.lr_at(u64::MAX), s.lr_at(49_999));
        // nuScenes: 150k steps peak at 29 999.
        let n = OneCycle::new(OneCycleConfig::default(), 150_000);
        assert!(close(n.lr_at(29_999), 1e-2, 1e-12));
        assert_eq!(n.peak_step(), 29_999.0);
    }

    #[test]
    fn monotonic_up_then_down() {
        let s = OneCycle::new(OneCycleConfig::default(), 5000);
        let lrs: Vec<f64> = (0..5000).map(|i| s.lr_at(i)).collect();
        let peak = 999;
        assert!(close(lrs[peak], 1e-2, 1e-12));
        for i in 1..=peak {
            assert!(lrs[i] > lrs[i - 1], "phase 1 not increasing at {i}");
        }
        for i in peak + 1..lrs.len() {
            assert!(lrs[i] < lrs[i - 1], "phase 2 not decreasing at {i}");
        }
        assert!(lrs.iter().all(|&l| (4e-6 * (1.0 - 1e-12)..=1e-2 * (1.0 + 1e-12)).contains(&l)));
    }

    #[test]
    fn degenerate_runs_stay_finite() {
        for total in [0, 1, 2, 3, 5, 7] {
            for pct in [0.0, 0.2, 1.0] {
                let s = OneCycle::new(OneCycleConfig { pct_start: pct, ..Default::default() }, total);
                for step in 0..total + 2 {
                    let lr = s.lr_at(step);
                    assert!(lr.is_finite() && lr > 0.0, "total {total} pct {pct} step {step}: {lr}");
                }
                // With pct_start = 1 the warm-up takes the whole run and the last step is the peak.
                let want = if pct < 1.0 { 4e-6 } else { 1e-2 };
                if total > 1 {
                    assert!(close(s.lr_at(total - 1), want, 1e-9), "total {total} pct {pct}");
                }
            }
        }
    }

    #[test]
    fn config_validation_and_serde() {
        assert_eq!(OneCycleConfig::default().validate(), Ok(()));
        let e = OneCycleConfig { pct_start: 1.5, ..Default::default() }.validate().unwrap_err();
        assert_eq!(e.to_string(), "invalid one_cycle.pct_start = 1.5: needs 0 <= pct_start <= 1");
        let e = OneCycleConfig { max_lr: f64::NAN, ..Default::default() }.validate().unwrap_err();
        assert_eq!(e.field, "one_cycle.max_lr");
        let e = OneCycleConfig { final_div_factor: 0.0, ..Default::default() }.validate().unwrap_err();
        assert_eq!(e.field, "one_cycle.final_div_factor");
        let c: OneCycleConfig = serde_json::from_str(r#"{"max_lr": 0.02}"#).unwrap();
        assert_eq!(c, OneCycleConfig { max_lr: 0.02, ..Default::default() });
        assert!(serde_json::from_str::<OneCycleConfig>(r#"{"max_lr": 0.02, "momentum": 1}"#).is_err());
    }
}
