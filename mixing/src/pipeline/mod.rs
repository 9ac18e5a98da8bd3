//! Augmentation pipelines: operations chained from a serde config, each run with a
//! probability; `Scan` in, `Scan` out, plus a plan that replays the run exactly.
//!
//! # Config
//! A [`PipelineConfig`] is a list of [`Step`]s. A step is one operation's config, tagged by
//! `op`, plus the probability `p` (default 1) that it runs at all:
//!
//! ```toml
//! [[steps]]
//! op = "flip"
//! p = 1.0
//! p_x = 0.5
//!
//! [[steps]]
//! op = "frustum_mix"
//! vertical_areas = [3, 4, 5, 6]
//! grid = { height = 64, width = 512, fov_up_deg = 3.0, fov_down_deg = -25.0 }
//! ```
//!
//! The ops are `flip`, `rotate`, `scale`, `translate`, `jitter`, `subsample`, `frustum_mix`,
//! `laser_mix`, `polar_mix`, `instance_copy`, `range_interp` and `corrupt` (a Robo3D corruption), their keys those of the config structs
//! ([`Flip`], …). Keys left out take the operation's defaults; unknown keys and unknown ops
//! are errors.
//! [`Pipeline::new`] validates every step before anything runs, so a bad config fails at
//! start-up, not hours into training. The authors' pipelines are presets
//! ([`PipelineConfig::authors_train_kitti`] and friends, design doc §5 and §6).
//!
//! # Random draws
//! [`Pipeline::run`] takes every random value from its one `rng`, step by step, in this order:
//! 1. the step's gate: one uniform `f64`, the step runs if it is below `p`. It is drawn for
//!    every step, even at p = 0 or 1, so the gate's share of the stream never depends on `p`
//!    (`Rng::random_bool` draws nothing at p = 1);
//! 2. a transform samples its plan on the current scan;
//! 3. a mixer draws the other scan's index uniformly from `0..source.len()`, loads it from the
//!    [`ScanSource`], runs it through the pipeline's global transforms (flip, rotate, scale,
//!    translate, jitter, subsample) that come before the mixer — each with its own gate and fresh draws,
//!    as the authors pre-transform the other scan — then samples its plan on the pair.
//!
//! # Replay
//! The [`PipelinePlan`] records every step: its plan, or that its gate skipped it; a mixer's
//! entry holds the other scan's index and pre-transform plans. It is plain serde data, so a
//! trainer can log it, and [`PipelinePlan::replay`] — which needs no config, only the input
//! scan and the same source — reproduces `run`'s output bit for bit. Log it in a format whose
//! floats round-trip exactly: TOML does; serde_json only with its `float_roundtrip` feature
//! (without it about one random `f64` in ten parses back one ulp off).
//!
//! ```
//! use mixing::{Pipeline, PipelineConfig, Scan};
//! use rand::SeedableRng;
//!
//! let pipeline = Pipeline::new(PipelineConfig::authors_train_kitti())?;
//! let scan = |x: f32| Scan::from_xyzi(vec![[x, 1.0, -1.0, 0.5], [-x, 2.0, -0.5, 0.1]]);
//! let scan = |x: f32| scan(x).with_labels(vec![1, 9], None);
//! let (input, others) = (scan(10.0)?, vec![scan(8.0)?, scan(12.0)?]);
//! let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
//! let (plan, out) = pipeline.run(&mut rng, &input, &others)?;
//! let logged = toml::to_string(&plan)?;
//! let plan: mixing::PipelinePlan = toml::from_str(&logged)?;
//! assert_eq!(plan.replay(&input, &others)?, out);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! # Created points
//! RangeInterpolation fills and InstanceCopy pastes are flagged in [`Scan::created`]. At
//! evaluation a trainer keeps the predictions of `scan.original_indices()`. The authors slice
//! the logits back to the first `num_points` instead; that holds for their test pipeline
//! (RangeInterpolation appends) but not after a FrustumMix, which replaces points, so the
//! flags are the general mechanism.

mod plan;
mod presets;
mod step_serde;
#[cfg(test)]
mod tests;

use std::fmt;

use rand::Rng;
use serde::{Deserialize, Serialize};

pub use plan::{MixPlan, PipelinePlan, StepPlan};

use crate::corrupt::Corrupt;
use crate::error::{Error, Result};
use crate::frustum_mix::{Direction, FrustumMix, FrustumMixPlan};
use crate::global::{Flip, Jitter, Rotate, Scale, Translate};
use crate::instance_copy::InstanceCopy;
use crate::laser_mix::{LaserMix, LaserMixPlan};
use crate::op::{check_choices, check_probability, Mixer, Transform};
use crate::polar_mix::PolarMix;
use crate::range_interp::RangeInterp;
use crate::scan::Scan;
use crate::subsample::Subsample;

/// A pipeline as configs store it: the steps, in the order they run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PipelineConfig {
    pub steps: Vec<Step>,
}

/// One operation and the probability that it runs. In serde form the operation's keys and
/// `p` sit side by side in one table (see the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    pub op: Op,
    /// Probability that the step runs (default 1).
    pub p: f64,
}

impl Step {
    /// A step that always runs.
    pub fn new(op: impl Into<Op>) -> Self {
        Self { op: op.into(), p: 1.0 }
    }

    /// The same step, run with probability `p`.
    pub fn with_p(self, p: f64) -> Self {
        Self { p, ..self }
    }
}

/// Every operation a pipeline can run, tagged by `op` in configs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "op", rename_all = "snake_case")]
pub enum Op {
    Flip(Flip),
    Rotate(Rotate),
    Scale(Scale),
    Translate(Translate),
    Jitter(Jitter),
    Subsample(Subsample),
    FrustumMix(FrustumMix),
    LaserMix(LaserMix),
    PolarMix(PolarMix),
    InstanceCopy(InstanceCopy),
    RangeInterp(RangeInterp),
    Corrupt(Corrupt),
}

macro_rules! op_from {
    ($($variant:ident),*) => {$(
        impl From<$variant> for Op {
            fn from(op: $variant) -> Self {
                Op::$variant(op)
            }
        }
    )*};
}
op_from!(
    Flip,
    Rotate,
    Scale,
    Translate,
    Jitter,
    Subsample,
    FrustumMix,
    LaserMix,
    PolarMix,
    InstanceCopy,
    RangeInterp,
    Corrupt
);

impl Op {
    pub fn kind(&self) -> OpKind {
        match self {
            Op::Flip(_) => OpKind::Flip,
            Op::Rotate(_) => OpKind::Rotate,
            Op::Scale(_) => OpKind::Scale,
            Op::Translate(_) => OpKind::Translate,
            Op::Jitter(_) => OpKind::Jitter,
            Op::Subsample(_) => OpKind::Subsample,
            Op::FrustumMix(_) => OpKind::FrustumMix,
            Op::LaserMix(_) => OpKind::LaserMix,
            Op::PolarMix(_) => OpKind::PolarMix,
            Op::InstanceCopy(_) => OpKind::InstanceCopy,
            Op::RangeInterp(_) => OpKind::RangeInterp,
            Op::Corrupt(_) => OpKind::Corrupt,
        }
    }

    /// Checks the config without a scan, naming the bad key; the mixers' and
    /// RangeInterpolation's own plan checks decide what a valid choice is.
    pub fn validate(&self) -> Result<()> {
        match self {
            Op::Flip(f) => f.validate(),
            Op::Rotate(r) => r.validate(),
            Op::Scale(s) => s.validate(),
            Op::Translate(t) => t.validate(),
            Op::Jitter(j) => j.validate(),
            Op::Subsample(s) => s.validate(),
            Op::FrustumMix(m) => {
                m.grid.grid()?;
                check_probability("frustum_mix.vertical_p", m.vertical_p)?;
                let choices = [
                    ("frustum_mix.vertical_areas", &m.vertical_areas, Direction::Vertical),
                    ("frustum_mix.horizontal_areas", &m.horizontal_areas, Direction::Horizontal),
                ];
                for (key, areas, direction) in choices {
                    check_choices(key, areas)?;
                    for &areas in areas {
                        FrustumMixPlan { grid: m.grid, direction, areas, offset: 0 }.cuts()?;
                    }
                }
                Ok(())
            }
            Op::LaserMix(m) => {
                check_choices("laser_mix.areas", &m.areas)?;
                let (fov_up_deg, fov_down_deg) = (m.fov_up_deg, m.fov_down_deg);
                m.areas
                    .iter()
                    .try_for_each(|&areas| LaserMixPlan { fov_up_deg, fov_down_deg, areas }.validate())
            }
            Op::PolarMix(m) => {
                check_probability("polar_mix.swap_p", m.swap_p)?;
                check_probability("polar_mix.paste_p", m.paste_p)
            }
            Op::InstanceCopy(_) => Ok(()),
            Op::RangeInterp(r) => r.validate().map(|_| ()),
            // Every corruption and level is valid; a bad plan fails in `apply`.
            Op::Corrupt(_) => Ok(()),
        }
    }
}

/// The name of an operation, as configs and plans spell it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OpKind {
    Flip,
    Rotate,
    Scale,
    Translate,
    Jitter,
    Subsample,
    FrustumMix,
    LaserMix,
    PolarMix,
    InstanceCopy,
    RangeInterp,
    Corrupt,
}

impl OpKind {
    pub const ALL: [OpKind; 12] = [
        OpKind::Flip,
        OpKind::Rotate,
        OpKind::Scale,
        OpKind::Translate,
        OpKind::Jitter,
        OpKind::Subsample,
        OpKind::FrustumMix,
        OpKind::LaserMix,
        OpKind::PolarMix,
        OpKind::InstanceCopy,
        OpKind::RangeInterp,
        OpKind::Corrupt,
    ];

    pub fn name(self) -> &'static str {
        match self {
            OpKind::Flip => "flip",
            OpKind::Rotate => "rotate",
            OpKind::Scale => "scale",
            OpKind::Translate => "translate",
            OpKind::Jitter => "jitter",
            OpKind::Subsample => "subsample",
            OpKind::FrustumMix => "frustum_mix",
            OpKind::LaserMix => "laser_mix",
            OpKind::PolarMix => "polar_mix",
            OpKind::InstanceCopy => "instance_copy",
            OpKind::RangeInterp => "range_interp",
            OpKind::Corrupt => "corrupt",
        }
    }

    /// Whether a mixer's other scan goes through this step first (the authors' pre-transform;
    /// and a point budget, so that both scans of a mix have one density).
    pub fn is_global(self) -> bool {
        matches!(
            self,
            OpKind::Flip
                | OpKind::Rotate
                | OpKind::Scale
                | OpKind::Translate
                | OpKind::Jitter
                | OpKind::Subsample
        )
    }

    /// Whether the step needs a second scan from the source.
    pub fn is_mixer(self) -> bool {
        matches!(self, OpKind::FrustumMix | OpKind::LaserMix | OpKind::PolarMix | OpKind::InstanceCopy)
    }
}

impl fmt::Display for OpKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// An error of one pipeline step: the crate's [`Error`] with the step's index and operation,
/// e.g. `steps[4] (frustum_mix): invalid frustum_mix.vertical_areas = []: needs at least one
/// choice` (the crate's error keys are `&'static str`, so the index cannot go into the key).
#[derive(Debug, PartialEq, thiserror::Error)]
#[error("steps[{step}] ({op}): {error}")]
pub struct PipelineError {
    pub step: usize,
    pub op: OpKind,
    pub error: Error,
}

/// Where a mixer's second scan comes from: a list of scans in memory, or a trainer's dataset
/// index that loads from disk. `load` returns a plain message, so a trainer's I/O errors need
/// no conversion; the pipeline turns it into [`Error::Source`] with the index.
pub trait ScanSource {
    fn len(&self) -> usize;
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Scan `index`, `0 <= index < len()`, with the labels the pipeline's ops expect.
    fn load(&self, index: usize) -> std::result::Result<Scan, String>;
}

impl ScanSource for [Scan] {
    fn len(&self) -> usize {
        <[Scan]>::len(self)
    }
    fn load(&self, index: usize) -> std::result::Result<Scan, String> {
        self.get(index).cloned().ok_or_else(|| format!("out of range for {} scans", <[Scan]>::len(self)))
    }
}

impl ScanSource for Vec<Scan> {
    fn len(&self) -> usize {
        self.as_slice().len()
    }
    fn load(&self, index: usize) -> std::result::Result<Scan, String> {
        self.as_slice().load(index)
    }
}

/// A validated pipeline, ready to run.
#[derive(Debug, Clone, PartialEq)]
pub struct Pipeline {
    config: PipelineConfig,
}

impl Pipeline {
    /// Validates every step (its `p` and its operation's config) up front.
    pub fn new(config: PipelineConfig) -> Result<Self, PipelineError> {
        for (i, step) in config.steps.iter().enumerate() {
            let named = |error| PipelineError { step: i, op: step.op.kind(), error };
            check_probability("p", step.p).map_err(named)?;
            step.op.validate().map_err(named)?;
        }
        Ok(Self { config })
    }

    pub fn config(&self) -> &PipelineConfig {
        &self.config
    }

    /// Runs every step on `scan` (order of draws: module docs); returns the plan and the output.
    pub fn run<R: Rng + ?Sized, S: ScanSource + ?Sized>(
        &self,
        rng: &mut R,
        scan: &Scan,
        source: &S,
    ) -> Result<(PipelinePlan, Scan), PipelineError> {
        let steps = &self.config.steps;
        let named = |step: usize| move |error| PipelineError { step, op: steps[step].op.kind(), error };
        // Fail before any draw, not only on the runs whose gate happens to open.
        if source.is_empty() {
            if let Some(i) = steps.iter().position(|s| s.op.kind().is_mixer() && s.p > 0.0) {
                return Err(named(i)(Error::Invalid {
                    key: "source",
                    value: "0 scans".into(),
                    reason: "a mixer step draws its second scan from the source",
                }));
            }
        }
        // Every op returns a new scan, so the input is copied only if no step runs.
        let mut current: Option<Scan> = None;
        let mut plans = Vec::with_capacity(steps.len());
        for (i, step) in steps.iter().enumerate() {
            if !gate(rng, step.p) {
                plans.push(StepPlan::Skipped { of: step.op.kind() });
                continue;
            }
            let input = current.as_ref().unwrap_or(scan);
            let (plan, out) = self.run_step(i, rng, input, source).map_err(named(i))?;
            plans.push(plan);
            current = Some(out);
        }
        Ok((PipelinePlan { steps: plans }, current.unwrap_or_else(|| scan.clone())))
    }

    /// Runs on sample `index` of an epoch with the random stream `(seed, index)` of ChaCha8:
    /// every sample gets its own independent stream, so a trainer that augments a batch on
    /// several threads, in any order, gets the same scans as one that goes one by one.
    pub fn run_sample<S: ScanSource + ?Sized>(
        &self,
        seed: u64,
        index: u64,
        scan: &Scan,
        source: &S,
    ) -> Result<(PipelinePlan, Scan), PipelineError> {
        self.run(&mut sample_rng(seed, index), scan, source)
    }

    /// Replays a plan of this pipeline; checks that its steps are this pipeline's steps.
    pub fn apply<S: ScanSource + ?Sized>(
        &self,
        plan: &PipelinePlan,
        scan: &Scan,
        source: &S,
    ) -> Result<Scan, PipelineError> {
        let steps = &self.config.steps;
        let mismatch = (0..steps.len().max(plan.steps.len()))
            .find(|&i| steps.get(i).map(|s| s.op.kind()) != plan.steps.get(i).map(StepPlan::kind));
        if let Some(i) = mismatch {
            let op = steps.get(i).map_or_else(|| plan.steps[i].kind(), |s| s.op.kind());
            let value = plan.steps.get(i).map_or("nothing", |s| s.kind().name()).to_string();
            let reason = "the plan was made by a different pipeline";
            return Err(PipelineError { step: i, op, error: Error::Invalid { key: "plan", value, reason } });
        }
        plan.replay(scan, source)
    }

    /// Samples and applies step `i` on `scan` (its gate has opened).
    fn run_step<R: Rng + ?Sized, S: ScanSource + ?Sized>(
        &self,
        i: usize,
        rng: &mut R,
        scan: &Scan,
        source: &S,
    ) -> Result<(StepPlan, Scan)> {
        match &self.config.steps[i].op {
            Op::Flip(t) => transform(t, rng, scan, StepPlan::Flip),
            Op::Rotate(t) => transform(t, rng, scan, StepPlan::Rotate),
            Op::Scale(t) => transform(t, rng, scan, StepPlan::Scale),
            Op::Translate(t) => transform(t, rng, scan, StepPlan::Translate),
            Op::Jitter(t) => transform(t, rng, scan, StepPlan::Jitter),
            Op::Subsample(t) => transform(t, rng, scan, StepPlan::Subsample),
            Op::RangeInterp(t) => transform(t, rng, scan, StepPlan::RangeInterp),
            Op::Corrupt(t) => transform(t, rng, scan, StepPlan::Corrupt),
            Op::FrustumMix(m) => self.mix(i, m, rng, scan, source, StepPlan::FrustumMix),
            Op::LaserMix(m) => self.mix(i, m, rng, scan, source, StepPlan::LaserMix),
            Op::PolarMix(m) => self.mix(i, m, rng, scan, source, StepPlan::PolarMix),
            Op::InstanceCopy(m) => self.mix(i, m, rng, scan, source, StepPlan::InstanceCopy),
        }
    }

    /// Draws, loads and pre-transforms the other scan of mixer step `i`, then mixes.
    fn mix<M: Mixer, R: Rng + ?Sized, S: ScanSource + ?Sized>(
        &self,
        i: usize,
        mixer: &M,
        rng: &mut R,
        scan: &Scan,
        source: &S,
        wrap: fn(MixPlan<M::Plan>) -> StepPlan,
    ) -> Result<(StepPlan, Scan)> {
        let index = rng.random_range(0..source.len());
        let mut other = load(source, index)?;
        let mut pre = Vec::new();
        for (j, step) in self.config.steps[..i].iter().enumerate() {
            if !step.op.kind().is_global() {
                continue;
            }
            if !gate(rng, step.p) {
                pre.push(StepPlan::Skipped { of: step.op.kind() });
                continue;
            }
            let (plan, out) = self.run_step(j, rng, &other, source)?;
            pre.push(plan);
            other = out;
        }
        let (mix, out) = mixer.run(rng, scan, &other)?;
        Ok((wrap(MixPlan { index, pre, mix }), out))
    }
}

/// The random stream of sample `index` under `seed`: ChaCha8 seeded from `seed`, stream `index`.
pub fn sample_rng(seed: u64, index: u64) -> rand_chacha::ChaCha8Rng {
    use rand::SeedableRng;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(index);
    rng
}

/// The step gate: always one draw, whatever `p` (see the module docs).
fn gate<R: Rng + ?Sized>(rng: &mut R, p: f64) -> bool {
    rng.random::<f64>() < p
}

fn transform<T: Transform, R: Rng + ?Sized>(
    op: &T,
    rng: &mut R,
    scan: &Scan,
    wrap: fn(T::Plan) -> StepPlan,
) -> Result<(StepPlan, Scan)> {
    let (plan, out) = op.run(rng, scan)?;
    Ok((wrap(plan), out))
}

/// Loads scan `index`, checking the range first: a trainer's source need not.
fn load<S: ScanSource + ?Sized>(source: &S, index: usize) -> Result<Scan> {
    let len = source.len();
    if index >= len {
        return Err(Error::Source { index, message: format!("out of range for a source of {len} scans") });
    }
    source.load(index).map_err(|message| Error::Source { index, message })
}
