//! The sensor description shared by projection, mixing and the simulator.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// A spinning multi-beam LiDAR's vertical field of view and beam count.
///
/// Angles are in degrees, `fov_up` above the horizon (positive for KITTI's +3°) and `fov_down`
/// below it (negative, −25° for KITTI). The projection uses |up| + |down| as the paper does.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorProfile {
    pub fov_up_deg: f32,
    pub fov_down_deg: f32,
    pub beams: usize,
}

impl SensorProfile {
    /// Velodyne HDL-64E as configured by RangeNet++ and FRNet for SemanticKITTI (+3° / −25°).
    pub fn kitti64() -> Self {
        Self { fov_up_deg: 3.0, fov_down_deg: -25.0, beams: 64 }
    }

    /// nuScenes' 32-beam Velodyne HDL-32E as configured by FRNet (+10° / −30°).
    pub fn nuscenes32() -> Self {
        Self { fov_up_deg: 10.0, fov_down_deg: -30.0, beams: 32 }
    }

    /// SemanticPOSS' 40-beam Hesai Pandora (+7° / −16°).
    pub fn poss40() -> Self {
        Self { fov_up_deg: 7.0, fov_down_deg: -16.0, beams: 40 }
    }

    /// Total vertical field of view in radians, up − down. For the paper's sensors (up ≥ 0 ≥
    /// down) this is eq. (1)'s |φ_up| + |φ_down|, bit for bit; unlike the absolute values it
    /// stays right for a FOV entirely above or below the horizon.
    pub fn fov_rad(&self) -> f32 {
        (self.fov_up_deg - self.fov_down_deg).to_radians()
    }

    /// Checks that the field of view is positive and finite and that there is at least one beam.
    pub fn validate(&self) -> Result<()> {
        if !(self.fov_up_deg.is_finite() && self.fov_down_deg.is_finite()) {
            return Err(Error::Invalid {
                key: "fov",
                value: format!("{}/{}", self.fov_up_deg, self.fov_down_deg),
                reason: "field of view must be finite",
            });
        }
        if self.fov_up_deg <= self.fov_down_deg {
            return Err(Error::Invalid {
                key: "fov",
                value: format!("{}/{}", self.fov_up_deg, self.fov_down_deg),
                reason: "fov_up must lie above fov_down (e.g. +3/-25 for an HDL-64E)",
            });
        }
        if self.fov_up_deg > 90.0 || self.fov_down_deg < -90.0 {
            return Err(Error::Invalid {
                key: "fov",
                value: format!("{}/{}", self.fov_up_deg, self.fov_down_deg),
                reason: "pitch angles lie within -90 and +90 degrees",
            });
        }
        if self.beams == 0 {
            return Err(Error::Invalid {
                key: "beams",
                value: "0".into(),
                reason: "a sensor needs at least one beam",
            });
        }
        Ok(())
    }
}
