//! The flags of `augment`'s ten operations and which op each belongs to (none applies to
//! `--pipeline`).

use std::fmt;

use anyhow::{bail, Result};
use clap::ValueEnum;
use mixing::{Direction, Window};

/// The operation of one `augment` run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Op {
    /// Mirror x and/or y (each drawn with p = 0.5).
    Flip,
    /// Rotate about z by an angle drawn from U[−π, π).
    Rotate,
    /// Scale x, y, z by a factor drawn from U[0.95, 1.05).
    Scale,
    /// Translate by an offset drawn from N(0, 0.1²) m per axis.
    Translate,
    /// Per-point noise N(0, 0.01²) m per axis, clipped to ±0.05 m.
    Jitter,
    /// FRNet's FrustumMix: swap row bands or column sectors of the frustum grid with --other.
    #[value(name = "frustum_mix", alias = "frustum-mix")]
    FrustumMix,
    /// LaserMix: swap equal-pitch bands with --other.
    #[value(name = "laser_mix", alias = "laser-mix")]
    LaserMix,
    /// PolarMix: swap an azimuth sector with --other, then paste its rotated instances.
    #[value(name = "polar_mix", alias = "polar-mix")]
    PolarMix,
    /// FRNet's InstanceCopy: append every point of --other whose class is in --classes.
    #[value(name = "instance_copy", alias = "instance-copy")]
    InstanceCopy,
    /// FRNet's RangeInterpolation: fill empty range-image pixels from their neighbours.
    #[value(name = "range_interp", alias = "range-interp")]
    RangeInterp,
    /// Robo3D fog (Hahner et al.): attenuate, and move points whose fog echo is stronger (--level).
    Fog,
    /// Robo3D wet ground (Bijelic): darken the ground's returns, delete those under the noise floor (--level).
    #[value(name = "wet_ground", alias = "wet-ground")]
    WetGround,
    /// Robo3D snow (Hahner et al.): snowflakes block beams, echo as ignore points; weak returns deleted (--level).
    Snow,
    /// Robo3D beam missing: delete the points of beams drawn from the middle of the fan (--level).
    #[value(name = "beam_missing", alias = "beam-missing")]
    BeamMissing,
    /// Robo3D cross-sensor: drop a fixed beam pattern, then every second point (--level).
    #[value(name = "cross_sensor", alias = "cross-sensor")]
    CrossSensor,
    /// Robo3D crosstalk: move a share of the points by 3 m noise, label them ignore (--level).
    Crosstalk,
    /// Robo3D incomplete echo: delete most points of every vehicle class (--level).
    #[value(name = "incomplete_echo", alias = "incomplete-echo")]
    IncompleteEcho,
    /// Robo3D motion blur: one global shift plus per-point jitter (--level).
    #[value(name = "motion_blur", alias = "motion-blur")]
    MotionBlur,
}

impl Op {
    pub fn name(self) -> &'static str {
        match self {
            Op::Flip => "flip",
            Op::Rotate => "rotate",
            Op::Scale => "scale",
            Op::Translate => "translate",
            Op::Jitter => "jitter",
            Op::FrustumMix => "frustum_mix",
            Op::LaserMix => "laser_mix",
            Op::PolarMix => "polar_mix",
            Op::InstanceCopy => "instance_copy",
            Op::RangeInterp => "range_interp",
            Op::Fog => "fog",
            Op::WetGround => "wet_ground",
            Op::Snow => "snow",
            Op::BeamMissing => "beam_missing",
            Op::CrossSensor => "cross_sensor",
            Op::Crosstalk => "crosstalk",
            Op::IncompleteEcho => "incomplete_echo",
            Op::MotionBlur => "motion_blur",
        }
    }

    /// The Robo3D corruption this op runs, if it is one.
    pub fn corruption(self) -> Option<mixing::Corruption> {
        let c = match self {
            Op::Fog => mixing::Corruption::Fog,
            Op::WetGround => mixing::Corruption::WetGround,
            Op::Snow => mixing::Corruption::Snow,
            Op::BeamMissing => mixing::Corruption::BeamMissing,
            Op::CrossSensor => mixing::Corruption::CrossSensor,
            Op::Crosstalk => mixing::Corruption::Crosstalk,
            Op::IncompleteEcho => mixing::Corruption::IncompleteEcho,
            Op::MotionBlur => mixing::Corruption::MotionBlur,
            _ => return None,
        };
        Some(c)
    }

    /// Whether the op mixes two scans (needs `--other`).
    pub fn is_mixer(self) -> bool {
        matches!(self, Op::FrustumMix | Op::LaserMix | Op::PolarMix | Op::InstanceCopy)
    }

    /// Whether the op's plan holds its grid (so `--plan` fixes it).
    pub fn plan_has_grid(self) -> bool {
        matches!(self, Op::FrustumMix | Op::RangeInterp)
    }
}

impl fmt::Display for Op {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// The operations' own flags. Each applies to the ops named in its help; giving it to another
/// op, or together with `--plan`, is an error.
#[derive(Debug, Default, clap::Args)]
pub struct OpFlags {
    /// flip: negate x (true) or keep it (false); drawn with p = 0.5 when absent.
    #[arg(long, value_name = "BOOL", help_heading = "Global transform flags")]
    pub flip_x: Option<bool>,
    /// flip: negate y (true) or keep it (false); drawn with p = 0.5 when absent.
    #[arg(long, value_name = "BOOL", help_heading = "Global transform flags")]
    pub flip_y: Option<bool>,
    /// rotate: angle in radians, counter-clockwise about z seen from above.
    #[arg(long, value_name = "RAD", allow_negative_numbers = true, help_heading = "Global transform flags")]
    pub angle: Option<f64>,
    /// scale: factor applied to x, y and z.
    #[arg(long, value_name = "S", allow_negative_numbers = true, help_heading = "Global transform flags")]
    pub factor: Option<f64>,
    /// translate: offset in metres added to x, y, z.
    #[arg(
        long,
        value_name = "X,Y,Z",
        value_delimiter = ',',
        allow_hyphen_values = true,
        help_heading = "Global transform flags"
    )]
    pub offset_xyz: Option<Vec<f64>>,
    /// jitter: standard deviation in metres of the per-point noise on each axis (default 0.01;
    /// the noise itself is drawn from --seed).
    #[arg(long, value_name = "M", allow_negative_numbers = true, help_heading = "Global transform flags")]
    pub std: Option<f64>,

    /// frustum_mix: mix row bands (vertical) or column sectors (horizontal); drawn with p = 0.5.
    #[arg(long, value_name = "DIR", value_parser = parse_direction, help_heading = "Mixer flags")]
    pub direction: Option<Direction>,
    /// frustum_mix: number of bands / sectors (drawn from {3,4,5,6} vertical, {2} horizontal);
    /// laser_mix: number of pitch bands (drawn from {3,4,5,6}).
    #[arg(long, value_name = "N", help_heading = "Mixer flags")]
    pub areas: Option<usize>,
    /// frustum_mix (horizontal, implied when --direction is absent): column where scan A's first
    /// sector starts; sector k covers columns [COL + c_k, COL + c_{k+1}) mod W, odd k from --other.
    #[arg(long, value_name = "COL", help_heading = "Mixer flags")]
    pub offset: Option<usize>,
    /// polar_mix: start of the swapped sector, yaw = −atan2(y, x) in radians (with --swap-end).
    #[arg(long, value_name = "RAD", allow_negative_numbers = true, help_heading = "Mixer flags")]
    pub swap_start: Option<f32>,
    /// polar_mix: end of the swapped sector (points with start < yaw < end come from --other).
    #[arg(long, value_name = "RAD", allow_negative_numbers = true, help_heading = "Mixer flags")]
    pub swap_end: Option<f32>,
    /// polar_mix: no sector swap.
    #[arg(long, help_heading = "Mixer flags")]
    pub no_swap: bool,
    /// polar_mix: rotation angles (radians) of the pasted copies, e.g. 0,2.1,4.2.
    #[arg(
        long,
        value_name = "A,B,..",
        value_delimiter = ',',
        allow_hyphen_values = true,
        help_heading = "Mixer flags"
    )]
    pub angles: Option<Vec<f64>>,
    /// polar_mix: no instance paste.
    #[arg(long, help_heading = "Mixer flags")]
    pub no_paste: bool,
    /// polar_mix / instance_copy: training ids of the pasted / copied classes (defaults per
    /// dataset, see the README).
    #[arg(long, value_name = "IDS", value_delimiter = ',', help_heading = "Mixer flags")]
    pub classes: Option<Vec<u32>>,

    /// range_interp: window around an empty pixel: 1x3 (default), 3x1, 1x5, 5x1, cross3x3,
    /// cross5x5, 3x5, 3x3, 5x5.
    #[arg(long, value_name = "NAME", value_parser = parse_window, help_heading = "range_interp flags")]
    pub window: Option<Window>,
    /// range_interp: share of the votes the winning label needs (default 0.6), else ignore.
    #[arg(long, value_name = "T", help_heading = "range_interp flags")]
    pub threshold: Option<f64>,
    /// range_interp: fewest valid window pixels that make a new point (default 2).
    #[arg(long, value_name = "K", help_heading = "range_interp flags")]
    pub min_valid: Option<usize>,
    /// range_interp: let windows wrap across the 360° seam (the authors do not).
    #[arg(long, help_heading = "range_interp flags")]
    pub wrap_columns: bool,

    /// fog, beam_missing, cross_sensor, crosstalk, incomplete_echo, motion_blur: Robo3D's
    /// severity, light, moderate (default) or heavy.
    #[arg(long, value_name = "LEVEL", value_parser = parse_level, help_heading = "Corruption flags")]
    pub level: Option<mixing::Level>,
}

fn parse_level(s: &str) -> Result<mixing::Level, String> {
    s.parse::<mixing::Level>().map_err(|e| e.to_string())
}

fn parse_direction(s: &str) -> Result<Direction, String> {
    match s {
        "vertical" => Ok(Direction::Vertical),
        "horizontal" => Ok(Direction::Horizontal),
        _ => Err("expected vertical or horizontal".into()),
    }
}

fn parse_window(s: &str) -> Result<Window, String> {
    s.parse::<Window>().map_err(|e| e.to_string())
}

impl OpFlags {
    /// The flags given, each with the ops it applies to.
    fn given(&self) -> Vec<(&'static str, &'static [Op])> {
        use Op::*;
        let corruptions: &[Op] =
            &[Fog, WetGround, Snow, BeamMissing, CrossSensor, Crosstalk, IncompleteEcho, MotionBlur];
        let all: [(&str, bool, &[Op]); 20] = [
            ("--flip-x", self.flip_x.is_some(), &[Flip]),
            ("--flip-y", self.flip_y.is_some(), &[Flip]),
            ("--angle", self.angle.is_some(), &[Rotate]),
            ("--factor", self.factor.is_some(), &[Scale]),
            ("--offset-xyz", self.offset_xyz.is_some(), &[Translate]),
            ("--std", self.std.is_some(), &[Jitter]),
            ("--direction", self.direction.is_some(), &[FrustumMix]),
            ("--areas", self.areas.is_some(), &[FrustumMix, LaserMix]),
            ("--offset", self.offset.is_some(), &[FrustumMix]),
            ("--swap-start", self.swap_start.is_some(), &[PolarMix]),
            ("--swap-end", self.swap_end.is_some(), &[PolarMix]),
            ("--no-swap", self.no_swap, &[PolarMix]),
            ("--angles", self.angles.is_some(), &[PolarMix]),
            ("--no-paste", self.no_paste, &[PolarMix]),
            ("--classes", self.classes.is_some(), &[PolarMix, InstanceCopy]),
            ("--window", self.window.is_some(), &[RangeInterp]),
            ("--threshold", self.threshold.is_some(), &[RangeInterp]),
            ("--min-valid", self.min_valid.is_some(), &[RangeInterp]),
            ("--wrap-columns", self.wrap_columns, &[RangeInterp]),
            ("--level", self.level.is_some(), corruptions),
        ];
        all.into_iter().filter(|(_, set, _)| *set).map(|(f, _, ops)| (f, ops)).collect()
    }

    /// Fails on a flag of another op, or on any op flag when the plan is replayed.
    pub fn check_for(&self, op: Op, replay: bool) -> Result<()> {
        for (flag, ops) in self.given() {
            if replay {
                bail!("{flag} cannot be combined with --plan, which fixes the whole plan");
            }
            if !ops.contains(&op) {
                let names: Vec<&str> = ops.iter().map(|o| o.name()).collect();
                bail!("{flag} does not apply to --op {op} (it is a flag of {})", names.join(", "));
            }
        }
        Ok(())
    }

    /// Fails on any op flag: a `--pipeline` run takes every step's settings from its config.
    pub fn reject_all(&self) -> Result<()> {
        if let Some((flag, ops)) = self.given().first() {
            let names: Vec<&str> = ops.iter().map(|o| o.name()).collect();
            bail!(
                "{flag} is a flag of --op {}; with --pipeline the steps' settings come from the pipeline",
                names.join(", ")
            );
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flags_belong_to_their_ops() {
        let f = OpFlags { areas: Some(4), ..OpFlags::default() };
        f.check_for(Op::FrustumMix, false).unwrap();
        f.check_for(Op::LaserMix, false).unwrap();
        let e = f.check_for(Op::Flip, false).unwrap_err().to_string();
        assert_eq!(e, "--areas does not apply to --op flip (it is a flag of frustum_mix, laser_mix)");
        let e = f.check_for(Op::FrustumMix, true).unwrap_err().to_string();
        assert!(e.contains("--plan"), "{e}");
        OpFlags::default().check_for(Op::Flip, true).unwrap();
        OpFlags::default().reject_all().unwrap();
        let e = f.reject_all().unwrap_err().to_string();
        assert!(e.starts_with("--areas is a flag of --op frustum_mix, laser_mix; with --pipeline"), "{e}");
    }
}
