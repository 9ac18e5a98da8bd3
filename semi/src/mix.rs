//! The mixing step of a semi-supervised batch: each labeled/unlabeled pair becomes two mixed
//! scans, one starting from each source, with one plan drawn per pair.

use frnet::data::DatasetKind;
use frnet::model::ModelConfig;
use mixing::{Mixer, Scan};
use rand::Rng;

use crate::MixerKind;

/// Both mixes of `(labeled, pseudo)`: `(mix(labeled, pseudo), mix(pseudo, labeled))`, and the
/// one plan both applied (as JSON; `None` for [`MixerKind::Identity`], which draws none).
/// `None` for [`MixerKind::None`].
///
/// One plan is drawn on `(labeled, pseudo)` and applied both ways, so the two mixes are
/// complementary (LaserMix's mix 1 starts with labeled bands, mix 2 with pseudo-labeled ones).
/// Instance ids are dropped first: pseudo-labeled scans have none, and a mixer needs both
/// scans to carry the same label arrays.
pub fn mix_pair<R: Rng + ?Sized>(
    kind: MixerKind,
    mixers: &Mixers,
    rng: &mut R,
    labeled: &Scan,
    pseudo: &Scan,
) -> Result<Option<MixedPair>, String> {
    let strip = |s: &Scan| Scan { instance: None, ..s.clone() };
    let (a, b) = (strip(labeled), strip(pseudo));
    fn both<M: Mixer, R: Rng + ?Sized>(m: &M, rng: &mut R, a: &Scan, b: &Scan) -> mixing::Result<MixedPair> {
        let plan = m.sample(rng, a, b)?;
        let (first, second) = (m.apply(&plan, a, b)?, m.apply(&plan, b, a)?);
        let plan = Some(serde_json::to_value(&plan).expect("plans serialise"));
        Ok(MixedPair { first, second, plan })
    }
    let out = match kind {
        MixerKind::None => return Ok(None),
        MixerKind::Identity => Ok(MixedPair { first: a, second: b, plan: None }),
        MixerKind::FrustumMix => both(&mixers.frustum, rng, &a, &b),
        MixerKind::LaserMix => both(&mixers.laser, rng, &a, &b),
        MixerKind::PolarMix => both(&mixers.polar, rng, &a, &b),
    };
    out.map(Some).map_err(|e| format!("{}: {e}", kind.name()))
}

/// What [`mix_pair`] made of one pair.
#[derive(Debug, Clone, PartialEq)]
pub struct MixedPair {
    pub first: Scan,
    pub second: Scan,
    pub plan: Option<serde_json::Value>,
}

/// The configured mixers: FrustumMix on the model's grid, LaserMix over the sensor's pitch
/// range with `semi.laser_mix_bands`, PolarMix with its defaults.
#[derive(Debug, Clone)]
pub struct Mixers {
    pub frustum: mixing::FrustumMix,
    pub laser: mixing::LaserMix,
    pub polar: mixing::PolarMix,
}

impl Mixers {
    /// The authors' defaults, placed on `model`'s grid and `dataset`'s sensor.
    pub fn new(model: &ModelConfig, dataset: DatasetKind, laser_bands: &[usize]) -> Self {
        let sensor = dataset.sensor();
        Self {
            frustum: mixing::FrustumMix { grid: model.grid, ..Default::default() },
            laser: mixing::LaserMix {
                fov_up_deg: sensor.fov_up_deg,
                fov_down_deg: sensor.fov_down_deg,
                areas: laser_bands.to_vec(),
            },
            polar: mixing::PolarMix::default(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// A scan of `n` points on distinct rays, all labelled `label` (+ its index mod 3).
    fn scan(n: usize, label: u32, r: f32) -> Scan {
        let pts: Vec<[f32; 4]> = (0..n)
            .map(|i| {
                let yaw = i as f32 * 0.37;
                let z = -2.0 + (i % 11) as f32 * 0.25;
                [r * yaw.cos(), r * yaw.sin(), z, label as f32 / 10.0]
            })
            .collect();
        let labels = (0..n).map(|i| label + (i % 3) as u32).collect();
        Scan::from_xyzi(pts).with_labels(labels, Some(vec![0; n])).unwrap()
    }

    #[test]
    fn mixes_keep_points_and_labels_and_replay() {
        let model = ModelConfig::frnet_tiny(DatasetKind::SemanticKitti);
        let mixers = Mixers::new(&model, DatasetKind::SemanticKitti, &[4, 5, 6, 7, 8]);
        let a = scan(300, 0, 10.0);
        let b = Scan { instance: None, ..scan(250, 4, 13.0) };
        let label_of = |p: &[f32; 4]| {
            let find = |s: &Scan| s.xyzi.iter().position(|q| q == p).map(|i| s.semantic.as_ref().unwrap()[i]);
            find(&a).or_else(|| find(&b))
        };
        let mut none = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        assert!(mix_pair(MixerKind::None, &mixers, &mut none, &a, &b).unwrap().is_none());
        let id = mix_pair(MixerKind::Identity, &mixers, &mut none, &a, &b).unwrap().unwrap();
        assert_eq!(
            (id.first, id.second, id.plan),
            (Scan { instance: None, ..a.clone() }, b.clone(), None),
            "identity: the scans themselves"
        );
        for kind in [MixerKind::FrustumMix, MixerKind::LaserMix, MixerKind::PolarMix] {
            for seed in 0..4 {
                let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
                let MixedPair { first: m1, second: m2, plan } =
                    mix_pair(kind, &mixers, &mut rng, &a, &b).unwrap().unwrap();
                for (m, pasted_from_b) in [(&m1, true), (&m2, false)] {
                    let sem = m.semantic.as_ref().unwrap();
                    for (i, p) in m.xyzi.iter().enumerate() {
                        if m.is_created(i) {
                            // PolarMix's rotated pastes: copies of the second scan's points.
                            assert_eq!(sem[i] >= 4, pasted_from_b, "{kind:?}: pasted label {}", sem[i]);
                            continue;
                        }
                        assert_eq!(label_of(p), Some(sem[i]), "{kind:?} seed {seed}: point {i}");
                    }
                }
                let mut again = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
                let r = mix_pair(kind, &mixers, &mut again, &a, &b).unwrap().unwrap();
                assert_eq!((r.first, r.second), (m1, m2), "{kind:?}: same seed, same mixes");
                assert_eq!(r.plan, plan, "{kind:?}: same seed, same plan");
            }
        }
    }
}
