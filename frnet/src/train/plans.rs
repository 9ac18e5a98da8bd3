//! What each step trained on, as plans that `experiments augment --plan` replays: every step
//! writes a `plans` event to `events.jsonl` (issue 20), and the run folder holds the pipelines
//! those plans line up with (`replay/<role>.toml`).
//!
//! A scan's plan is its point budget (a [`mixing::Subsample`] step, when `data.max_points`
//! is set) followed by the pipeline's own plan, or that plan followed by the budget
//! (`max_points_at = "output"`); a mixer's partner carries its own budget as
//! the first of its pre-transforms. The plan's source indices are rewritten to positions in
//! the record's `others` list, so the record names exactly the files a replay needs. Each
//! record has `op = "pipeline"` and a `plan`: the record itself is a `--plan` file.

use std::path::{Path, PathBuf};

use mixing::{Pipeline, PipelineConfig, PipelinePlan, Step, StepPlan, Subsample, SubsamplePlan};
use serde::{Deserialize, Serialize};

use super::Budget;
use crate::data::ScanRef;

/// A scan's files, as `experiments augment --input/--labels` (or `--other/--other-labels`) take
/// them. `labels` is absent where the step trained on points alone (the unlabeled view).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScanFiles {
    pub points: PathBuf,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub labels: Option<PathBuf>,
}

impl ScanFiles {
    /// `r`'s files, with its labels when `labels`.
    pub fn of(r: &ScanRef, labels: bool) -> Self {
        Self { points: r.points.clone(), labels: r.labels.clone().filter(|_| labels) }
    }
}

/// How one scan of a step was built: `plan` (a [`PipelinePlan`] of the run's
/// `replay/<pipeline>.toml`) on `input`, its mixers drawing from `others` in order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScanPlan {
    /// Always `"pipeline"`, so that the record is an `experiments augment --pipeline` plan.
    pub op: String,
    /// The role of the replay pipeline: `labeled` or `unlabeled`.
    pub pipeline: String,
    pub input: ScanFiles,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub others: Vec<ScanFiles>,
    pub plan: PipelinePlan,
}

impl ScanPlan {
    /// Appends the output budget's plan (`dataset.max_points_at = "output"`), if any.
    pub fn push_budget(&mut self, last: Option<SubsamplePlan>) {
        if let Some(b) = last {
            self.plan.steps.push(StepPlan::Subsample(b));
        }
    }
}

/// A mean-teacher mix: labeled scan `labeled` and pseudo-labeled scan `unlabeled` of the step
/// (as built by their [`ScanPlan`]s), mixed by `op` with `plan` both ways.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MixRecord {
    /// The mixer, as `experiments augment --op` names it.
    pub op: String,
    pub labeled: usize,
    pub unlabeled: usize,
    pub plan: serde_json::Value,
}

/// Everything one step's batches were built from.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StepPlans {
    pub labeled: Vec<ScanPlan>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub unlabeled: Vec<ScanPlan>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub mixed: Vec<MixRecord>,
}

/// The pipeline a role's plans replay through: `pipeline` behind a [`Subsample`] step when a
/// point budget applies to its input, in front of one when it applies to its output.
pub fn replay_pipeline(pipeline: &Pipeline, budget: Budget) -> PipelineConfig {
    let mut steps = Vec::with_capacity(pipeline.config().steps.len() + 1);
    if let Some(max_points) = budget.input() {
        steps.push(Step::new(Subsample { max_points }));
    }
    steps.extend(pipeline.config().steps.iter().cloned());
    if let Some(max_points) = budget.output() {
        steps.push(Step::new(Subsample { max_points }));
    }
    PipelineConfig { steps }
}

/// Writes `replay/<role>.toml` for each role under `out` (atomically).
pub fn write_replay_pipelines(
    out: &Path,
    pipelines: &[(&str, PipelineConfig)],
) -> Result<(), super::TrainError> {
    let dir = out.join("replay");
    std::fs::create_dir_all(&dir).map_err(|cause| super::TrainError::Io { path: dir.clone(), cause })?;
    for (role, config) in pipelines {
        let text = toml::to_string(config)
            .map_err(|e| super::TrainError::Step { step: 0, what: format!("replay/{role}.toml: {e}") })?;
        crate::data::io::atomic_write(&dir.join(format!("{role}.toml")), text.as_bytes())?;
    }
    Ok(())
}

/// A budget drawn as `subsample(scan, max, seed, stream)` draws it.
pub fn budget(max: Option<usize>, seed: u64, stream: u64) -> Option<SubsamplePlan> {
    max.map(|keep| SubsamplePlan { seed, stream, keep })
}

/// The record of one scan: `own` budget, then `plan`; each mixer's partner `index` of `set`
/// becomes a position in `others`, with `partner(index)` as its first pre-transform.
pub fn scan_plan(
    role: &str,
    input: ScanFiles,
    own: Option<SubsamplePlan>,
    mut plan: PipelinePlan,
    set: &[ScanRef],
    partner: impl Fn(usize) -> Option<SubsamplePlan>,
) -> ScanPlan {
    let mut others: Vec<(usize, ScanFiles)> = Vec::new();
    for step in &mut plan.steps {
        if let Some((index, pre)) = step.source_mut() {
            let at = match others.iter().position(|(i, _)| i == index) {
                Some(at) => at,
                None => {
                    others.push((*index, ScanFiles::of(&set[*index], true)));
                    others.len() - 1
                }
            };
            if let Some(b) = partner(*index) {
                pre.insert(0, StepPlan::Subsample(b));
            }
            *index = at;
        }
    }
    if let Some(own) = own {
        plan.steps.insert(0, StepPlan::Subsample(own));
    }
    let others = others.into_iter().map(|(_, f)| f).collect();
    ScanPlan { op: "pipeline".into(), pipeline: role.into(), input, others, plan }
}
