//! Wall time spent inside each family of hand-written kernels, so a benchmark can say which
//! share of a training step the convs, the BatchNorms and the frustum operators take, and how
//! much is left to candle's own ops (matmuls of the point MLPs, elementwise ops, copies).
//!
//! Each call also adds its amount of work — FLOPs for the convs (2 × MACs), bytes read and
//! written for the memory-bound BatchNorm and frustum kernels — so the rates the kernels reach
//! inside a real training step can be reported next to their share of it.
//!
//! The counters are process-wide atomics: one `Instant::now` pair per kernel call, which is
//! nothing next to a kernel that touches megabytes.

use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use serde::Serialize;

/// A kernel family.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Kernel {
    ConvForward,
    ConvGradInput,
    ConvGradWeight,
    BatchNormForward,
    BatchNormBackward,
    FrustumForward,
    FrustumBackward,
}

impl Kernel {
    pub const ALL: [Kernel; 7] = [
        Kernel::ConvForward,
        Kernel::ConvGradInput,
        Kernel::ConvGradWeight,
        Kernel::BatchNormForward,
        Kernel::BatchNormBackward,
        Kernel::FrustumForward,
        Kernel::FrustumBackward,
    ];

    /// Whether [`KernelTimes::work`] counts FLOPs (convs) or bytes (the rest).
    pub fn counts_flops(self) -> bool {
        matches!(self, Kernel::ConvForward | Kernel::ConvGradInput | Kernel::ConvGradWeight)
    }

    pub fn name(self) -> &'static str {
        match self {
            Kernel::ConvForward => "conv forward",
            Kernel::ConvGradInput => "conv input gradient",
            Kernel::ConvGradWeight => "conv weight gradient",
            Kernel::BatchNormForward => "BN+act forward",
            Kernel::BatchNormBackward => "BN+act backward",
            Kernel::FrustumForward => "frustum ops forward",
            Kernel::FrustumBackward => "frustum ops backward",
        }
    }
}

static NANOS: [AtomicU64; 7] = [const { AtomicU64::new(0) }; 7];
static CALLS: [AtomicU64; 7] = [const { AtomicU64::new(0) }; 7];
static WORK: [AtomicU64; 7] = [const { AtomicU64::new(0) }; 7];

/// Runs `f`, adding its wall time and `work` (FLOPs or bytes, see [`Kernel::counts_flops`]) to
/// `kernel`'s counters.
#[inline]
pub fn timed<R>(kernel: Kernel, work: u64, f: impl FnOnce() -> R) -> R {
    let _scope = TimedScope::new(kernel, work);
    f()
}

/// Adds the time until it is dropped (and `work`) to `kernel`'s counters; for code with early
/// returns, where [`timed`]'s closure would be awkward.
pub struct TimedScope {
    kernel: Kernel,
    work: u64,
    start: Instant,
}

impl TimedScope {
    #[inline]
    pub fn new(kernel: Kernel, work: u64) -> Self {
        Self { kernel, work, start: Instant::now() }
    }
}

impl Drop for TimedScope {
    fn drop(&mut self) {
        let k = self.kernel as usize;
        NANOS[k].fetch_add(self.start.elapsed().as_nanos() as u64, Ordering::Relaxed);
        CALLS[k].fetch_add(1, Ordering::Relaxed);
        WORK[k].fetch_add(self.work, Ordering::Relaxed);
    }
}

/// The counters at one moment; subtract two with [`KernelTimes::since`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct KernelTimes {
    nanos: [u64; 7],
    calls: [u64; 7],
    work: [u64; 7],
}

impl KernelTimes {
    /// The counters now.
    pub fn now() -> Self {
        let mut t = Self::default();
        for k in 0..7 {
            t.nanos[k] = NANOS[k].load(Ordering::Relaxed);
            t.calls[k] = CALLS[k].load(Ordering::Relaxed);
            t.work[k] = WORK[k].load(Ordering::Relaxed);
        }
        t
    }

    /// What was counted between `earlier` and `self`.
    pub fn since(&self, earlier: &KernelTimes) -> KernelTimes {
        let mut t = *self;
        for k in 0..7 {
            t.nanos[k] -= earlier.nanos[k].min(t.nanos[k]);
            t.calls[k] -= earlier.calls[k].min(t.calls[k]);
            t.work[k] -= earlier.work[k].min(t.work[k]);
        }
        t
    }

    pub fn time(&self, kernel: Kernel) -> Duration {
        Duration::from_nanos(self.nanos[kernel as usize])
    }

    pub fn calls(&self, kernel: Kernel) -> u64 {
        self.calls[kernel as usize]
    }

    /// FLOPs or bytes, see [`Kernel::counts_flops`].
    pub fn work(&self, kernel: Kernel) -> u64 {
        self.work[kernel as usize]
    }

    /// Time of all families together.
    pub fn total(&self) -> Duration {
        Duration::from_nanos(self.nanos.iter().sum())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_calls_and_time_between_snapshots() {
        let before = KernelTimes::now();
        let v = timed(Kernel::FrustumBackward, 1000, || {
            std::thread::sleep(Duration::from_millis(2));
            7
        });
        let d = KernelTimes::now().since(&before);
        assert_eq!(v, 7);
        // Other tests may run kernels concurrently, so only lower bounds hold.
        assert!(d.calls(Kernel::FrustumBackward) >= 1);
        assert!(d.time(Kernel::FrustumBackward) >= Duration::from_millis(2));
        assert!(d.total() >= d.time(Kernel::FrustumBackward));
        assert!(d.work(Kernel::FrustumBackward) >= 1000);
    }
}
