//! The mixing step of a semi-supervised batch: each labeled/unlabeled pair becomes two mixed
//! scans, one starting from each source, with one plan drawn per pair.

use mixing::Scan;
use rand::Rng;

use crate::MixerKind;

/// Both mixes of `(labeled, pseudo)`: `(mix(labeled, pseudo), mix(pseudo, labeled))`.
/// `None` for [`MixerKind::None`].
pub fn mix_pair<R: Rng + ?Sized>(
    kind: MixerKind,
    mixers: &Mixers,
    rng: &mut R,
    labeled: &Scan,
    pseudo: &Scan,
) -> Result<Option<(Scan, Scan)>, String> {
    todo!("helper A: {kind:?} {} {} {}", mixers.frustum.grid.height, labeled.len(), pseudo.len() + rng.random::<u8>() as usize)
}

/// The configured mixers: FrustumMix on the model's grid, LaserMix over the sensor's pitch
/// range, PolarMix with its defaults.
#[derive(Debug, Clone)]
pub struct Mixers {
    pub frustum: mixing::FrustumMix,
    pub laser: mixing::LaserMix,
    pub polar: mixing::PolarMix,
}
