//! The data feed: a dataset split as a lazily-loading, label-mapped scan set (also the mixers'
//! [`ScanSource`]), an epoch-shuffled sampler, and the training pipeline for a model.

use std::path::Path;

use mixing::{Pipeline, RangeInterp, Scan, ScanSource};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use rayon::prelude::*;

use super::plans::{self, ScanPlan};
use super::presets::{self, preset_pipeline};
use super::{AugmentConfig, Budget, DataConfig, LoopConfig, TrainError};
use crate::config_error::ConfigError;
use crate::data::{DataError, DatasetKind, DatasetProfile, ScanRef, Split};
use crate::model::ModelConfig;

/// Scans of one split; `load` maps raw ids to training ids (ignore = the map's ignore index).
#[derive(Debug, Clone)]
pub struct ScanSet {
    pub kind: DatasetKind,
    pub refs: Vec<ScanRef>,
}

impl ScanSet {
    /// Lists `split` (or the config's sequences) under the data root.
    pub fn open(cfg: &DataConfig, split: Split) -> Result<Self, DataError> {
        let (sequences, limit) = match split {
            Split::Train => (&cfg.train_sequences, cfg.max_train_scans),
            _ => (&cfg.val_sequences, cfg.max_val_scans),
        };
        let mut refs = match sequences {
            Some(seqs) => crate::data::list_kitti_layout(&cfg.root, seqs, cfg.dataset.label_dir(split))?,
            None => cfg.dataset.list_split(&cfg.root, split)?,
        };
        if let Some(max) = limit.filter(|&m| m < refs.len()) {
            // Evenly spaced, so a short run still sees the whole sequence.
            let n = refs.len();
            refs = (0..max.max(1)).map(|i| refs[i * n / max.max(1)].clone()).collect();
        }
        Ok(Self { kind: cfg.dataset, refs })
    }

    /// One scan from explicit files (for `eval`/`infer` on a single file).
    pub fn from_refs(kind: DatasetKind, refs: Vec<ScanRef>) -> Self {
        Self { kind, refs }
    }

    pub fn len(&self) -> usize {
        self.refs.len()
    }

    pub fn is_empty(&self) -> bool {
        self.refs.is_empty()
    }

    /// Scan `i` with training ids.
    pub fn load_scan(&self, i: usize) -> Result<Scan, DataError> {
        let mut scan = self.refs[i].load(self.kind)?;
        if let Some(sem) = scan.semantic.as_mut() {
            *sem = self.kind.label_map().to_train_slice(sem);
        }
        Ok(scan)
    }

    /// Whether every scan has a label file.
    pub fn labelled(&self) -> bool {
        self.refs.iter().all(|r| r.labels.is_some())
    }
}

impl ScanSource for ScanSet {
    fn len(&self) -> usize {
        self.refs.len()
    }

    fn load(&self, index: usize) -> Result<Scan, String> {
        self.load_scan(index).map_err(|e| e.to_string())
    }
}

/// Sample `k` of training (step·batch + j): an infinite sampler that reshuffles every epoch
/// (mmengine's InfiniteSampler), deterministic in the seed and resumable from any step.
pub fn sample_index(seed: u64, k: u64, len: usize) -> usize {
    let epoch = k / len as u64;
    let mut order: Vec<usize> = (0..len).collect();
    order.shuffle(&mut ChaCha8Rng::seed_from_u64(seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ epoch));
    order[(k % len as u64) as usize]
}

/// The ChaCha stream (xor-ed into `loop.seed`) of the labeled scans' point subsampling, shared
/// by the supervised and the mean-teacher step so that both draw the same points.
pub const LABELED_SUBSAMPLE: u64 = 0x005e_ed0f_9017;

/// Keeps `max` random points of `scan` (sorted, so the scan order stays), drawn from stream
/// `(seed, k)`: [`mixing::Subsample`] with the plan [`super::plans::budget`] records.
pub fn subsample(scan: Scan, max: Option<usize>, seed: u64, k: u64) -> Scan {
    match super::plans::budget(max, seed, k).filter(|p| p.keep < scan.len()) {
        Some(plan) => scan.select(&plan.indices(scan.len())),
        None => scan,
    }
}

/// The ChaCha stream of the pipeline's source scans' subsampling (mixing partners,
/// InstanceCopy sources): see [`Subsampled`].
pub const SOURCE_SUBSAMPLE: u64 = 0x05ce_5ab5_a3b1;

/// A scan source whose scans are subsampled to `max` points like the primary scan, so that a
/// sample built from several scans has one density (no seam where a mixer pastes a full-density
/// partner into a subsampled scan). Partner `index` of sample `k` draws from stream
/// `(seed, k · 2^32 + index)`.
pub struct Subsampled<'a, S: ScanSource + ?Sized> {
    pub set: &'a S,
    pub max: Option<usize>,
    pub seed: u64,
    pub k: u64,
}

impl<S: ScanSource + ?Sized> ScanSource for Subsampled<'_, S> {
    fn len(&self) -> usize {
        self.set.len()
    }

    fn load(&self, index: usize) -> Result<Scan, String> {
        let scan = self.set.load(index)?;
        Ok(subsample(scan, self.max, self.seed, (self.k << 32) ^ index as u64))
    }
}

/// The `loop.batch_size` labeled scans of `step` from `set` (also the mixers' source), each
/// run through `pipeline` with its own stream, on all cores, under `budget`: each scan and its
/// pipeline's source scans ([`Subsampled`]) subsampled to `max_points` first, or the output
/// subsampled after ([`super::BudgetAt`]). With each scan, the record that replays it through
/// the `labeled` replay pipeline.
pub fn labeled_scans(
    set: &ScanSet,
    pipeline: &Pipeline,
    lp: &LoopConfig,
    budget: Budget,
    step: u64,
) -> Result<(Vec<Scan>, Vec<ScanPlan>), TrainError> {
    let (b, seed) = (lp.batch_size as u64, lp.seed);
    let (first, last) = (budget.input(), budget.output());
    let out = (0..b)
        .into_par_iter()
        .map(|j| {
            let k = step * b + j;
            let i = sample_index(seed, k, set.len());
            let scan = subsample(set.load_scan(i)?, first, seed ^ LABELED_SUBSAMPLE, k);
            let sources = Subsampled { set, max: first, seed: seed ^ SOURCE_SUBSAMPLE, k };
            let (plan, out) = pipeline
                .run_sample(seed, k, &scan, &sources)
                .map_err(|e| TrainError::Step { step, what: format!("augmentation: {e}") })?;
            let out = subsample(out, last, seed ^ LABELED_SUBSAMPLE, k);
            let own = plans::budget(first, seed ^ LABELED_SUBSAMPLE, k);
            let partner =
                |index: usize| plans::budget(first, seed ^ SOURCE_SUBSAMPLE, (k << 32) ^ index as u64);
            let mut record = plans::scan_plan(
                "labeled",
                plans::ScanFiles::of(&set.refs[i], true),
                own,
                plan,
                &set.refs,
                partner,
            );
            record.push_budget(plans::budget(last, seed ^ LABELED_SUBSAMPLE, k));
            Ok((out, record))
        })
        .collect::<Result<Vec<_>, TrainError>>()?;
    Ok(out.into_iter().unzip())
}

/// The authors' test-time RangeInterpolation for `dataset` (design §5.6): 1×3 window on the
/// dataset's range grid ([`DatasetProfile::range_grid`]).
pub fn test_interp(dataset: DatasetKind, ignore: u32) -> RangeInterp {
    presets::authors_interp(&DatasetProfile::of(dataset), ignore)
}

/// [`test_interp`] with `aug`'s window, on `aug.interp_grid` when one is set (a synthetic
/// sensor's own fov).
pub fn test_interp_for(aug: &AugmentConfig, dataset: DatasetKind, ignore: u32) -> RangeInterp {
    presets::run_interp(aug, &DatasetProfile::of(dataset), ignore)
}

/// The training pipeline for `model`: the preset `aug.train` names ([`preset_pipeline`]:
/// the authors', the mean-teacher's global view, none, ...) for `dataset`'s profile, or a
/// pipeline TOML file, which decides for itself (RangeInterpolation included); then
/// `aug.corrupt`'s steps before its closing RangeInterpolation.
pub fn train_pipeline(
    aug: &AugmentConfig,
    dataset: DatasetKind,
    model: &ModelConfig,
) -> Result<Pipeline, ConfigError> {
    let key = |why: String| ConfigError::key("augment.train", why);
    let cfg = match preset_pipeline(&aug.train, &DatasetProfile::of(dataset), model, aug)? {
        Some(cfg) => cfg,
        None => {
            let path = aug.train.as_str();
            let text = std::fs::read_to_string(Path::new(path)).map_err(|e| key(format!("{path}: {e}")))?;
            toml::from_str(&text).map_err(|e| key(format!("{path}: {}", e.message().trim())))?
        }
    };
    let mut cfg = cfg;
    super::insert_corrupt_steps(&mut cfg, aug.corrupt.iter().map(|c| c.step(dataset)).collect());
    Pipeline::new(cfg).map_err(|e| key(e.to_string()))
}
