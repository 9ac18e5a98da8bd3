//! The schedules of the mean teacher's phase, as pure functions of the teacher step `t` (steps
//! since the teacher started: after the burn-in, or from step 0). Each is off by default, which
//! is the paper's recipe (LaserMix: full consistency weight, fixed momentum and threshold).

use crate::SemiConfig;

/// Laine & Aila's sigmoid ramp-up `exp(−5 (1 − t/len)²)`, 1 from `t = len` on; 1 throughout
/// for `len = 0`.
pub fn sigmoid_ramp(t: u64, len: u64) -> f64 {
    if len == 0 {
        return 1.0;
    }
    let x = (t as f64 / len as f64).min(1.0);
    (-5.0 * (1.0 - x).powi(2)).exp()
}

/// The student's share of the EMA at teacher step `t`: `max(1/(t + 1), momentum)` with the
/// warm-up (the teacher is the running mean of the students so far until that reaches
/// `momentum`), `momentum` without.
pub fn ema_momentum(t: u64, momentum: f64, warmup: bool) -> f64 {
    if warmup {
        (1.0 / (t as f64 + 1.0)).max(momentum)
    } else {
        momentum
    }
}

/// The pseudo-label threshold at teacher step `t`: `start` moved linearly to `end` over `len`
/// steps, `end` from then on (and throughout when `start` is unset).
pub fn threshold(t: u64, start: Option<f32>, end: f32, len: u64) -> f32 {
    match start {
        Some(s) if t < len => s + (end - s) * (t as f32 / len as f32),
        _ => end,
    }
}

/// The three values at teacher step `t`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scheduled {
    pub consistency_weight: f64,
    pub ema_momentum: f64,
    pub threshold: f32,
}

impl SemiConfig {
    pub fn scheduled(&self, t: u64) -> Scheduled {
        Scheduled {
            consistency_weight: self.consistency_weight * sigmoid_ramp(t, self.consistency_ramp),
            ema_momentum: ema_momentum(t, self.ema_momentum, self.ema_warmup),
            threshold: threshold(t, self.threshold_start, self.threshold, self.threshold_ramp),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_at_known_steps() {
        assert_eq!(sigmoid_ramp(0, 0), 1.0);
        assert!((sigmoid_ramp(0, 100) - (-5.0f64).exp()).abs() < 1e-15);
        assert!((sigmoid_ramp(50, 100) - (-1.25f64).exp()).abs() < 1e-15);
        assert_eq!(sigmoid_ramp(100, 100), 1.0);
        assert_eq!(sigmoid_ramp(1000, 100), 1.0);
        // Warm-up: 1, 1/2, 1/3, ... until the configured momentum.
        assert_eq!(ema_momentum(0, 0.01, true), 1.0);
        assert_eq!(ema_momentum(1, 0.01, true), 0.5);
        assert_eq!(ema_momentum(3, 0.01, true), 0.25);
        assert_eq!(ema_momentum(99, 0.01, true), 0.01);
        assert_eq!(ema_momentum(500, 0.01, true), 0.01);
        assert_eq!(ema_momentum(0, 0.01, false), 0.01);
        assert_eq!(threshold(0, Some(0.5), 0.9, 100), 0.5);
        assert!((threshold(50, Some(0.5), 0.9, 100) - 0.7).abs() < 1e-6);
        assert_eq!(threshold(100, Some(0.5), 0.9, 100), 0.9);
        assert_eq!(threshold(0, None, 0.9, 100), 0.9);
        // The defaults are the paper's: nothing moves.
        let paper = SemiConfig::default();
        for t in [0, 1, 10, 1000] {
            let s = paper.scheduled(t);
            assert_eq!((s.consistency_weight, s.ema_momentum, s.threshold), (250.0, 0.01, 0.9));
        }
    }
}
