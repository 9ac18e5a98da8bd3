//! The two shapes of augmentation: a [`Transform`] of one scan and a [`Mixer`] of two.
//!
//! Every operation separates *sampling* from *applying*. `sample` draws all random choices
//! into a plain serde plan; `apply` is a pure function of the plan and the inputs. So an
//! experiment can log the exact plan it used, replay it byte for byte, and test it.
//! `apply` reads only the plan, never the operation's sampling ranges: a logged plan replays
//! with any instance of the operation (`Default` will do).

use rand::Rng;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::projection::FrustumGrid;
use crate::scan::Scan;
use crate::sensor::SensorProfile;

/// The bound every plan satisfies: cloneable, comparable, serde round-trippable.
pub trait Plan: Clone + std::fmt::Debug + PartialEq + Serialize + DeserializeOwned {}
impl<T: Clone + std::fmt::Debug + PartialEq + Serialize + DeserializeOwned> Plan for T {}

/// An augmentation of one scan (flip, rotate, …, RangeInterpolation).
///
/// # Example
///
/// Sample a plan, log it as JSON, and replay it: the same scan, bit for bit, from any instance.
///
/// ```
/// use mixing::{Jitter, JitterPlan, Scan, Transform};
/// use rand::SeedableRng;
///
/// let scan = Scan::from_xyzi(vec![[10.0, 0.0, -1.0, 0.5], [0.0, 8.0, -1.5, 0.2]])
///     .with_labels(vec![1, 2], None)?;
/// let jitter = Jitter::default();
/// let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(42);
/// let plan = jitter.sample(&mut rng, &scan)?;
/// let out = jitter.apply(&plan, &scan)?;
/// assert_ne!(out.xyzi, scan.xyzi);
///
/// let logged = serde_json::to_string(&plan)?;
/// let back: JitterPlan = serde_json::from_str(&logged)?;
/// assert_eq!(back, plan);
/// let replay = Jitter { std: [0.0; 3], clip: [0.0, 0.0] }.apply(&back, &scan)?; // reads only the plan
/// assert_eq!(replay, out);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub trait Transform {
    type Plan: Plan;
    /// Draws every random choice this operation makes on `scan`.
    fn sample<R: Rng + ?Sized>(&self, rng: &mut R, scan: &Scan) -> Result<Self::Plan>;
    /// Applies a plan; deterministic.
    fn apply(&self, plan: &Self::Plan, scan: &Scan) -> Result<Scan>;
    /// `sample` then `apply`, returning both.
    fn run<R: Rng + ?Sized>(&self, rng: &mut R, scan: &Scan) -> Result<(Self::Plan, Scan)> {
        let plan = self.sample(rng, scan)?;
        let out = self.apply(&plan, scan)?;
        Ok((plan, out))
    }
}

/// An augmentation that mixes scan `b` into scan `a` (FrustumMix, LaserMix, PolarMix,
/// InstanceCopy). The output's points each come from exactly one input point, or are marked
/// created ([`Scan::created`]).
///
/// # Example
///
/// Sample a plan for a pair, log it as JSON, and replay it with a default instance.
///
/// ```
/// use mixing::{FrustumMix, FrustumMixPlan, Mixer, Scan};
/// use rand::SeedableRng;
///
/// let a = Scan::from_xyzi(vec![[10.0, 0.0, 0.0, 0.1], [0.0, 10.0, -3.0, 0.1], [-10.0, 0.0, -1.0, 0.1]])
///     .with_labels(vec![1, 2, 3], None)?;
/// let b = Scan::from_xyzi(vec![[10.0, 1.0, -4.0, 0.9], [0.0, -10.0, 0.5, 0.9], [-9.0, -2.0, -2.0, 0.9]])
///     .with_labels(vec![4, 5, 6], None)?;
/// let mix = FrustumMix { vertical_areas: vec![2, 3], ..FrustumMix::default() };
/// let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
/// let plan = mix.sample(&mut rng, &a, &b)?;
/// let out = mix.apply(&plan, &a, &b)?;
/// // Every output point is one of A's or one of B's.
/// assert!(out.xyzi.iter().all(|p| a.xyzi.contains(p) || b.xyzi.contains(p)));
///
/// let logged = serde_json::to_string(&plan)?;
/// let back: FrustumMixPlan = serde_json::from_str(&logged)?;
/// assert_eq!(FrustumMix::default().apply(&back, &a, &b)?, out);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub trait Mixer {
    type Plan: Plan;
    /// Draws every random choice this operation makes on the pair.
    fn sample<R: Rng + ?Sized>(&self, rng: &mut R, a: &Scan, b: &Scan) -> Result<Self::Plan>;
    /// Applies a plan; deterministic.
    fn apply(&self, plan: &Self::Plan, a: &Scan, b: &Scan) -> Result<Scan>;
    /// `sample` then `apply`, returning both.
    fn run<R: Rng + ?Sized>(&self, rng: &mut R, a: &Scan, b: &Scan) -> Result<(Self::Plan, Scan)> {
        let plan = self.sample(rng, a, b)?;
        let out = self.apply(&plan, a, b)?;
        Ok((plan, out))
    }
}

/// A frustum / range grid as plans and configs store it: size and vertical FOV in degrees.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GridSpec {
    pub height: usize,
    pub width: usize,
    pub fov_up_deg: f32,
    pub fov_down_deg: f32,
}

impl GridSpec {
    /// An H×W grid over `sensor`'s vertical FOV.
    pub fn new(sensor: &SensorProfile, height: usize, width: usize) -> Self {
        Self { height, width, fov_up_deg: sensor.fov_up_deg, fov_down_deg: sensor.fov_down_deg }
    }

    /// The authors' SemanticKITTI frustum grid: 64×512 over +3°/−25°.
    pub fn kitti_frustum() -> Self {
        Self::new(&SensorProfile::kitti64(), 64, 512)
    }

    /// The authors' SemanticKITTI RangeInterpolation grid: 64×2048 over +3°/−25°.
    pub fn kitti_range() -> Self {
        Self::new(&SensorProfile::kitti64(), 64, 2048)
    }

    /// The authors' nuScenes frustum grid: 32×480 over +10°/−30°.
    pub fn nuscenes_frustum() -> Self {
        Self::new(&SensorProfile::nuscenes32(), 32, 480)
    }

    /// The authors' nuScenes RangeInterpolation grid: 32×1920 over +10°/−30°.
    pub fn nuscenes_range() -> Self {
        Self::new(&SensorProfile::nuscenes32(), 32, 1920)
    }

    /// The projection this spec describes (validates size and FOV).
    pub fn grid(&self) -> Result<FrustumGrid> {
        let sensor = SensorProfile { fov_up_deg: self.fov_up_deg, fov_down_deg: self.fov_down_deg, beams: 1 };
        FrustumGrid::new(&sensor, self.height, self.width)
    }
}

/// Checks a probability-like value, naming the key.
pub(crate) fn check_probability(key: &'static str, p: f64) -> Result<()> {
    if (0.0..=1.0).contains(&p) {
        Ok(())
    } else {
        Err(Error::Invalid { key, value: p.to_string(), reason: "must lie in [0, 1]" })
    }
}

/// Draws one entry of a non-empty choice list such as `areas = [3, 4, 5, 6]`.
pub(crate) fn choose<R: Rng + ?Sized, T: Copy + std::fmt::Debug>(
    rng: &mut R,
    key: &'static str,
    choices: &[T],
) -> Result<T> {
    check_choices(key, choices)?;
    Ok(choices[rng.random_range(0..choices.len())])
}

/// Checks that a choice list such as `areas = [3, 4, 5, 6]` is not empty.
pub(crate) fn check_choices<T>(key: &'static str, choices: &[T]) -> Result<()> {
    if choices.is_empty() {
        return Err(Error::Invalid { key, value: "[]".into(), reason: "needs at least one choice" });
    }
    Ok(())
}
