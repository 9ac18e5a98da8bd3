//! What one pipeline run did, as serde data that replays without the config.

use serde::{Deserialize, Serialize};

use super::{load, OpKind, PipelineError, ScanSource};
use crate::corrupt::{Corrupt, CorruptPlan};
use crate::error::{Error, Result};
use crate::frustum_mix::{FrustumMix, FrustumMixPlan};
use crate::global::{
    Flip, FlipPlan, Jitter, JitterPlan, Rotate, RotatePlan, Scale, ScalePlan, Translate, TranslatePlan,
};
use crate::instance_copy::{InstanceCopy, InstanceCopyPlan};
use crate::laser_mix::{LaserMix, LaserMixPlan};
use crate::op::{Mixer, Transform};
use crate::polar_mix::{PolarMix, PolarMixPlan};
use crate::range_interp::RangeInterp;
use crate::scan::Scan;
use crate::subsample::{Subsample, SubsamplePlan};

/// One entry per configured step, in order.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PipelinePlan {
    pub steps: Vec<StepPlan>,
}

/// What one step did: its operation's plan (tag `op`, the config's names), or `skipped`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "op", rename_all = "snake_case", deny_unknown_fields)]
pub enum StepPlan {
    Flip(FlipPlan),
    Rotate(RotatePlan),
    Scale(ScalePlan),
    Translate(TranslatePlan),
    Jitter(JitterPlan),
    Subsample(SubsamplePlan),
    FrustumMix(MixPlan<FrustumMixPlan>),
    LaserMix(MixPlan<LaserMixPlan>),
    PolarMix(MixPlan<PolarMixPlan>),
    InstanceCopy(MixPlan<InstanceCopyPlan>),
    /// RangeInterpolation draws nothing: its settings are the plan.
    RangeInterp(RangeInterp),
    Corrupt(CorruptPlan),
    /// The gate drew "no": the scan went through unchanged. `of` names the step's operation,
    /// so a plan still lines up with its config.
    Skipped {
        of: OpKind,
    },
}

/// A mixer's step: which scan of the source was mixed in, and how.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MixPlan<P> {
    /// Index of the other scan in the source.
    pub index: usize,
    /// What the earlier global transforms did to the other scan, in step order.
    pub pre: Vec<StepPlan>,
    /// The mixer's own plan on (current scan, pre-transformed other scan).
    pub mix: P,
}

impl PipelinePlan {
    /// Applies every step's plan to `scan`, loading mixers' scans from `source`: the same
    /// output, bit for bit, as the run that made the plan.
    pub fn replay<S: ScanSource + ?Sized>(&self, scan: &Scan, source: &S) -> Result<Scan, PipelineError> {
        let mut current: Option<Scan> = None;
        for (i, step) in self.steps.iter().enumerate() {
            if !step.is_skipped() {
                let input = current.as_ref().unwrap_or(scan);
                let out = step.apply(input, source).map_err(|error| PipelineError {
                    step: i,
                    op: step.kind(),
                    error,
                })?;
                current = Some(out);
            }
        }
        Ok(current.unwrap_or_else(|| scan.clone()))
    }
}

impl StepPlan {
    pub fn kind(&self) -> OpKind {
        match self {
            StepPlan::Flip(_) => OpKind::Flip,
            StepPlan::Rotate(_) => OpKind::Rotate,
            StepPlan::Scale(_) => OpKind::Scale,
            StepPlan::Translate(_) => OpKind::Translate,
            StepPlan::Jitter(_) => OpKind::Jitter,
            StepPlan::Subsample(_) => OpKind::Subsample,
            StepPlan::FrustumMix(_) => OpKind::FrustumMix,
            StepPlan::LaserMix(_) => OpKind::LaserMix,
            StepPlan::PolarMix(_) => OpKind::PolarMix,
            StepPlan::InstanceCopy(_) => OpKind::InstanceCopy,
            StepPlan::RangeInterp(_) => OpKind::RangeInterp,
            StepPlan::Corrupt(_) => OpKind::Corrupt,
            StepPlan::Skipped { of } => *of,
        }
    }

    pub fn is_skipped(&self) -> bool {
        matches!(self, StepPlan::Skipped { .. })
    }

    /// A mixer's source index and pre-transforms, to rewrite (a trainer's log names its files).
    pub fn source_mut(&mut self) -> Option<(&mut usize, &mut Vec<StepPlan>)> {
        match self {
            StepPlan::FrustumMix(m) => Some((&mut m.index, &mut m.pre)),
            StepPlan::LaserMix(m) => Some((&mut m.index, &mut m.pre)),
            StepPlan::PolarMix(m) => Some((&mut m.index, &mut m.pre)),
            StepPlan::InstanceCopy(m) => Some((&mut m.index, &mut m.pre)),
            _ => None,
        }
    }

    /// Applies this step. Operations' `apply` read only the plan, so defaults do.
    fn apply<S: ScanSource + ?Sized>(&self, scan: &Scan, source: &S) -> Result<Scan> {
        match self {
            StepPlan::Flip(p) => Flip::default().apply(p, scan),
            StepPlan::Rotate(p) => Rotate::default().apply(p, scan),
            StepPlan::Scale(p) => Scale::default().apply(p, scan),
            StepPlan::Translate(p) => Translate::default().apply(p, scan),
            StepPlan::Jitter(p) => Jitter::default().apply(p, scan),
            StepPlan::Subsample(p) => Subsample::default().apply(p, scan),
            StepPlan::FrustumMix(m) => m.apply(&FrustumMix::default(), scan, source),
            StepPlan::LaserMix(m) => m.apply(&LaserMix::default(), scan, source),
            StepPlan::PolarMix(m) => m.apply(&PolarMix::default(), scan, source),
            StepPlan::InstanceCopy(m) => m.apply(&InstanceCopy::default(), scan, source),
            StepPlan::RangeInterp(p) => p.apply(p, scan),
            StepPlan::Corrupt(p) => Corrupt::default().apply(p, scan),
            StepPlan::Skipped { .. } => Ok(scan.clone()),
        }
    }
}

impl<P> MixPlan<P> {
    fn apply<M: Mixer<Plan = P>, S: ScanSource + ?Sized>(
        &self,
        mixer: &M,
        scan: &Scan,
        source: &S,
    ) -> Result<Scan> {
        let mut other = load(source, self.index)?;
        for step in &self.pre {
            if !step.kind().is_global() {
                return Err(Error::Invalid {
                    key: "pre",
                    value: step.kind().name().into(),
                    reason:
                        "a mixer pre-transforms its scan with flip, rotate, scale, translate, jitter, subsample only",
                });
            }
            if !step.is_skipped() {
                other = step.apply(&other, source)?;
            }
        }
        mixer.apply(&self.mix, scan, &other)
    }
}
