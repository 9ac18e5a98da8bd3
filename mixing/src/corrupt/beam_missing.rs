//! Beam missing: some lasers return nothing (a dirty or broken emitter), so whole rings vanish.
//! Robo3D draws the beams uniformly with replacement from the middle of the fan (KITTI 4–58,
//! nuScenes 2–28, both ends included: `np.arange(4, 59)`), so the top and bottom rings always survive.

use rand::Rng;

use super::{keep_beams, BeamRule, CorruptPlan, Level, Params, Robo3dSet};
use crate::error::Result;
use crate::scan::Scan;

/// The half-open range of beam ids Robo3D draws from (`np.random.choice(np.arange(4, 59), k)`).
pub(super) fn candidates(set: Robo3dSet) -> std::ops::Range<u32> {
    match set {
        Robo3dSet::Semantickitti => 4..59,
        Robo3dSet::Nuscenes => 2..29,
    }
}

pub(super) fn sample<R: Rng + ?Sized>(rng: &mut R, scan: &Scan, set: Robo3dSet, level: Level) -> CorruptPlan {
    let rule = BeamRule::detect(scan, set.beam_grid());
    let range = candidates(set);
    let beams =
        (0..Params::beam_missing_count(set, level)).map(|_| rng.random_range(range.clone())).collect();
    CorruptPlan::BeamMissing { rule, beams }
}

pub(super) fn apply(scan: &Scan, rule: &BeamRule, beams: &[u32]) -> Result<Scan> {
    Ok(scan.select(&keep_beams(scan, rule, beams)?))
}
