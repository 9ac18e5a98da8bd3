//! When the loop validates and what it saves: pure functions of the step, so the policy is
//! tested without a model or a file.

use super::LoopConfig;

/// What to save after a step: `best` (the evaluated model improved), `last` (to resume from),
/// `keep` (a `step-NNNNNN` copy that is never overwritten).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Saves {
    pub best: bool,
    pub last: bool,
    pub keep: bool,
}

fn every(n: u64, step: u64) -> bool {
    n > 0 && step.is_multiple_of(n)
}

/// Whether the loop validates after `step` steps (of `total`): every `val_every` and at the end,
/// when there is a validation set.
pub fn validates(step: u64, total: u64, cfg: &LoopConfig, has_val: bool) -> bool {
    has_val && (every(cfg.val_every, step) || step == total)
}

/// What to save after `step` steps: `last` every `checkpoint_every`, at every validation and at
/// the end; `best` when a validation improved on the best so far; `keep` every `keep_every`.
pub fn saves(step: u64, total: u64, cfg: &LoopConfig, validated: bool, improved: bool) -> Saves {
    Saves {
        best: validated && improved,
        last: every(cfg.checkpoint_every, step) || validated || step == total,
        keep: every(cfg.keep_every, step),
    }
}

/// Whether a step event is logged: every `log_every`, the first step and the last.
pub fn logs(step: u64, total: u64, cfg: &LoopConfig) -> bool {
    step.is_multiple_of(cfg.log_every.max(1)) || step == total || step == 1
}

/// The folder name of a kept checkpoint.
pub fn keep_name(step: u64) -> String {
    format!("step-{step:06}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn policy_at_known_steps() {
        let cfg = LoopConfig {
            val_every: 4,
            checkpoint_every: 3,
            keep_every: 5,
            log_every: 2,
            ..Default::default()
        };
        let total = 10;
        let val: Vec<u64> = (1..=total).filter(|&s| validates(s, total, &cfg, true)).collect();
        assert_eq!(val, [4, 8, 10]);
        assert!((1..=total).all(|s| !validates(s, total, &cfg, false)), "no validation set, no validation");
        let last: Vec<u64> = (1..=total)
            .filter(|&s| saves(s, total, &cfg, validates(s, total, &cfg, true), false).last)
            .collect();
        assert_eq!(last, [3, 4, 6, 8, 9, 10]);
        let keep: Vec<u64> = (1..=total).filter(|&s| saves(s, total, &cfg, false, false).keep).collect();
        assert_eq!(keep, [5, 10]);
        assert!(saves(4, total, &cfg, true, true).best);
        assert!(!saves(4, total, &cfg, true, false).best && !saves(5, total, &cfg, false, true).best);
        let logged: Vec<u64> = (1..=total).filter(|&s| logs(s, total, &cfg)).collect();
        assert_eq!(logged, [1, 2, 4, 6, 8, 10]);
        // Zeros switch the periodic parts off: only the end saves and validates.
        let off = LoopConfig { val_every: 0, checkpoint_every: 0, keep_every: 0, ..Default::default() };
        let last: Vec<u64> =
            (1..=7).filter(|&s| saves(s, 7, &off, validates(s, 7, &off, true), true).last).collect();
        assert_eq!(last, [7]);
        assert_eq!(keep_name(42), "step-000042");
    }
}
