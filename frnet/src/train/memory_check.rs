//! The memory check before a run (issue 19): the step's peak from [`crate::model::memory`] for
//! the scans it will see, against the memory this machine has, so that a run that cannot fit is
//! refused with one line instead of being OOM-killed after minutes of data loading.
//!
//! The limit is `loop.memory_limit_gib` when the run file sets it, else the environment's
//! `FRNET_MEMORY_LIMIT_GIB`, else Linux's `MemAvailable` plus what this process holds already
//! (the estimate counts the whole process), capped by the cgroup's `memory.max` where one is
//! set. `loop.memory_check = false` or `FRNET_MEMORY_LIMIT_GIB=off` skips the check.

use crate::data::DatasetKind;
use crate::model::memory::{gib, train_step_peak_bytes, MemoryEstimate};
use crate::model::ModelConfig;

use super::{Budget, BudgetAt, LoopConfig, ScanSet};

/// The environment variable that sets the limit (GiB) or, as `off`, skips the check.
pub const LIMIT_ENV: &str = "FRNET_MEMORY_LIMIT_GIB";

/// How much the training pipeline can grow a scan after the input budget: the mixing partner's
/// regions and RangeInterpolation's created points. Measured ≤ 1.23 with the authors' pipeline on
/// synthetic kitti64 (budgets 2,000 and 20,000, and full 122,577-point scans: ≤ 1.11).
pub const PIPELINE_GROWTH: f64 = 1.3;

/// Points of the largest scan when its file cannot be read, per dataset (KITTI's 64 beams
/// reach about 130,000; a 32-beam nuScenes sweep about 40,000; SemanticPOSS's 40×1,800).
pub fn default_scan_points(kind: DatasetKind) -> usize {
    match kind {
        DatasetKind::SemanticKitti | DatasetKind::ScribbleKitti => 130_000,
        DatasetKind::SemanticPoss => 72_000,
        DatasetKind::NuScenes => 40_000,
    }
}

/// Points of the largest scan of `sets`, from the point files' sizes (16 bytes a point in the
/// KITTI layout, 20 for nuScenes); the dataset's default where a file cannot be read.
pub fn largest_scan(sets: &[&ScanSet]) -> usize {
    let mut most = 0;
    for set in sets {
        let bytes = if set.kind == DatasetKind::NuScenes { 20 } else { 16 };
        for r in &set.refs {
            let n = match std::fs::metadata(&r.points) {
                Ok(m) => (m.len() / bytes) as usize,
                Err(_) => default_scan_points(set.kind),
            };
            most = most.max(n);
        }
    }
    most
}

/// The points of one training scan at the step's input, at most: the largest scan under the
/// budget, grown by the pipeline unless the budget cuts its output.
pub fn step_points(largest: usize, budget: Budget) -> usize {
    match (budget.max_points, budget.at) {
        (Some(m), BudgetAt::Output) => m.min((largest as f64 * PIPELINE_GROWTH).ceil() as usize),
        (Some(m), BudgetAt::Input) => (m.min(largest) as f64 * PIPELINE_GROWTH).ceil() as usize,
        (None, _) => (largest as f64 * PIPELINE_GROWTH).ceil() as usize,
    }
}

/// What one step of a run needs: the estimate and what it was computed for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepMemory {
    pub estimate: MemoryEstimate,
    /// `loop.batch_size`.
    pub batch: usize,
    /// Scans whose training graphs the step holds at once (the batch, or a mean teacher's
    /// labeled, mixed and unlabeled scans).
    pub scans: usize,
    /// Points per scan.
    pub points: usize,
}

impl StepMemory {
    /// A batch of `batch` scans of `points` points on `cfg`.
    pub fn of(cfg: &ModelConfig, batch: usize, points: usize) -> Self {
        Self::holding(cfg, batch, batch, points)
    }

    /// A step of `batch` whose graphs hold `scans` scans at once.
    pub fn holding(cfg: &ModelConfig, batch: usize, scans: usize, points: usize) -> Self {
        Self { estimate: train_step_peak_bytes(cfg, scans, points), batch, scans, points }
    }
}

/// Where the limit came from.
#[derive(Debug, Clone, PartialEq)]
pub enum Limit {
    Config(f64),
    Env(f64),
    /// `MemAvailable` + this process's resident memory (cgroup-capped), in bytes.
    Available(u64),
}

impl Limit {
    pub fn bytes(&self) -> u64 {
        match self {
            Limit::Config(g) | Limit::Env(g) => (g * (1u64 << 30) as f64) as u64,
            Limit::Available(b) => *b,
        }
    }

    /// `22.8 GiB are available` / `loop.memory_limit_gib is 0.1`.
    pub fn describe(&self) -> String {
        match self {
            Limit::Config(g) => format!("loop.memory_limit_gib is {g}"),
            Limit::Env(g) => format!("{LIMIT_ENV} is {g}"),
            Limit::Available(b) => format!("{:.1} GiB are available", gib(*b)),
        }
    }
}

/// The limit of a run with loop settings `lp` and the environment value `env` (`None` when
/// unset); `Ok(None)` when the check is off or the machine's memory is unknown.
pub fn limit(lp: &LoopConfig, env: Option<&str>) -> Result<Option<Limit>, String> {
    if !lp.memory_check {
        return Ok(None);
    }
    if let Some(g) = lp.memory_limit_gib {
        return Ok(Some(Limit::Config(g)));
    }
    match env.map(str::trim) {
        Some("off") => return Ok(None),
        // Set but empty (`FRNET_MEMORY_LIMIT_GIB= cmd`): as if unset.
        Some("") => {}
        Some(v) => {
            let g: f64 = v.parse().map_err(|_| format!("{LIMIT_ENV}={v}: not a number of GiB or `off`"))?;
            if !(g.is_finite() && g > 0.0) {
                return Err(format!("{LIMIT_ENV}={v}: not a positive number of GiB"));
            }
            return Ok(Some(Limit::Env(g)));
        }
        None => {}
    }
    Ok(available_bytes().map(Limit::Available))
}

/// `MemAvailable` plus this process's `VmRSS`, at most what its cgroup's `memory.max` leaves.
pub fn available_bytes() -> Option<u64> {
    let kib = |text: &str, key: &str| -> Option<u64> {
        let line = text.lines().find(|l| l.starts_with(key))?;
        Some(line.split_whitespace().nth(1)?.parse::<u64>().ok()? * 1024)
    };
    let meminfo = std::fs::read_to_string("/proc/meminfo").ok()?;
    let own = std::fs::read_to_string("/proc/self/status").ok().and_then(|s| kib(&s, "VmRSS:")).unwrap_or(0);
    let free = kib(&meminfo, "MemAvailable:")? + own;
    Some(match cgroup_left() {
        Some(left) => free.min(left + own),
        None => free,
    })
}

/// `memory.max − memory.current` of this process's cgroup (v2), where a limit is set.
fn cgroup_left() -> Option<u64> {
    let cg = std::fs::read_to_string("/proc/self/cgroup").ok()?;
    let path = cg.lines().find_map(|l| l.strip_prefix("0::"))?.trim();
    let dir = std::path::Path::new("/sys/fs/cgroup").join(path.trim_start_matches('/'));
    let read = |f: &str| std::fs::read_to_string(dir.join(f)).ok()?.trim().parse::<u64>().ok();
    let (max, current) = (read("memory.max")?, read("memory.current")?);
    // `memory.current` counts the page cache, which the kernel gives back under pressure (a
    // build fills it to the limit): only the rest is in use.
    let stat = std::fs::read_to_string(dir.join("memory.stat")).unwrap_or_default();
    let file = stat.lines().find_map(|l| l.strip_prefix("file ")?.trim().parse::<u64>().ok()).unwrap_or(0);
    Some(max.saturating_sub(current.saturating_sub(file)))
}

/// The one-line refusal when `need` exceeds `limit`; `model` names the run's model.
pub fn refusal(need: &StepMemory, limit: &Limit, model: &str, cfg: &ModelConfig) -> Option<String> {
    (need.estimate.total_bytes > limit.bytes()).then(|| {
        let scans = if need.scans == need.batch { String::new() } else { format!(" ({} scans)", need.scans) };
        format!(
            "a training step needs about {:.1} GiB (model {model}, {}x{} grid, batch {}{scans}, {} points; \
             estimate from frnet::model::memory), but {}; lower dataset.max_points or loop.batch_size, \
             or set loop.memory_limit_gib",
            need.estimate.total_gib(),
            cfg.grid.height,
            cfg.grid.width,
            need.batch,
            need.points,
            limit.describe()
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn step_points_follow_the_budget() {
        let input = |m| Budget { max_points: Some(m), at: BudgetAt::Input };
        let output = |m| Budget { max_points: Some(m), at: BudgetAt::Output };
        assert_eq!(step_points(100_000, input(2000)), 2600);
        assert_eq!(step_points(1000, input(2000)), 1300);
        assert_eq!(step_points(100_000, output(2000)), 2000);
        assert_eq!(step_points(1000, output(2000)), 1300);
        assert_eq!(step_points(100_000, Budget::default()), 130_000);
    }

    #[test]
    fn limits_in_order_of_precedence() {
        let lp = LoopConfig { memory_limit_gib: Some(2.0), ..Default::default() };
        assert_eq!(limit(&lp, Some("5")).unwrap(), Some(Limit::Config(2.0)));
        let lp = LoopConfig::default();
        assert_eq!(limit(&lp, Some(" 5 ")).unwrap(), Some(Limit::Env(5.0)));
        assert_eq!(limit(&lp, Some("off")).unwrap(), None);
        assert!(limit(&lp, Some("lots")).unwrap_err().contains("FRNET_MEMORY_LIMIT_GIB=lots"));
        assert!(limit(&lp, Some("-1")).is_err());
        let off = LoopConfig { memory_check: false, memory_limit_gib: Some(1.0), ..Default::default() };
        assert_eq!(limit(&off, Some("5")).unwrap(), None);
        if std::path::Path::new("/proc/meminfo").exists() {
            assert!(matches!(limit(&lp, None).unwrap(), Some(Limit::Available(b)) if b > 0));
        }
    }

    #[test]
    fn refusal_is_one_line_naming_the_sizes() {
        let cfg = ModelConfig::frnet_tiny(DatasetKind::SemanticKitti);
        let need = StepMemory::of(&cfg, 2, 130_000);
        let small = Limit::Config(0.01);
        let msg = refusal(&need, &small, "frnet-tiny", &cfg).unwrap();
        assert!(!msg.contains('\n'));
        assert!(msg.starts_with("a training step needs about "), "{msg}");
        for part in ["model frnet-tiny, 16x128 grid, batch 2, 130000 points", "loop.memory_limit_gib is 0.01"]
        {
            assert!(msg.contains(part), "{msg}");
        }
        assert_eq!(refusal(&need, &Limit::Config(1000.0), "frnet-tiny", &cfg), None);
        let teacher = StepMemory::holding(&cfg, 1, 4, 2600);
        let msg = refusal(&teacher, &small, "frnet-tiny", &cfg).unwrap();
        assert!(msg.contains("batch 1 (4 scans), 2600 points"), "{msg}");
    }
}
