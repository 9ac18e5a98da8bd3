//! The operations of `augment` (ten augmentations, six Robo3D corruptions): how their flags narrow each operation's sampling config,
//! and one sample-or-replay step that yields the plan and the augmented scan.
//!
//! A flag narrows the config before sampling (`--direction vertical` → `vertical_p = 1`,
//! `--areas 4` → `areas = [4]`, `--angle A` → `range = [A, A]`) or, where no config field
//! fixes the value, overrides the sampled plan (`--offset`, `--offset-xyz`, `--swap-start/-end`,
//! `--angles`). With every flag of an op given, the plan no longer depends on `--seed`.

use anyhow::{bail, Context, Result};
use frnet::data::DatasetProfile;
use mixing::{
    Direction, Flip, FrustumMix, GridSpec, InstanceCopy, Jitter, LaserMix, Level, Mixer, Paste, PolarMix,
    RangeInterp, Rotate, Scale, Scan, Sector, Transform, Translate,
};
use rand_chacha::rand_core::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde_json::Value;

use super::flags::{Op, OpFlags};
use crate::cmd::{require_positive, GridSize};

/// What an op runs with besides its flags.
pub struct Setup<'a> {
    /// The dataset's grids, ignore id and default classes.
    pub profile: DatasetProfile,
    /// `--grid`, when given.
    pub grid: Option<GridSize>,
    pub seed: u64,
    /// The plan to replay (`--plan`) and the file it came from.
    pub replay: Option<(&'a Value, &'a str)>,
}

/// A finished op: its plan as JSON, the output scan, and the grid the PNG is drawn on.
pub struct Outcome {
    pub plan: Value,
    pub scan: Scan,
    pub view: GridSpec,
}

impl Setup<'_> {
    /// `--grid` over the sensor's FOV, else the dataset's `grid`.
    fn spec(&self, grid: GridSpec) -> GridSpec {
        self.grid.map_or(grid, |g| GridSpec::new(&self.profile.sensor, g.height, g.width))
    }

    /// The frustum grid: `--grid` or the dataset's, over its sensor's FOV.
    pub fn frustum_spec(&self) -> GridSpec {
        self.spec(self.profile.frustum_grid)
    }

    fn range_spec(&self) -> GridSpec {
        self.spec(self.profile.range_grid)
    }

    fn classes(&self, given: &Option<Vec<u32>>, default: &[u32]) -> Result<Vec<u32>> {
        let Some(ids) = given else { return Ok(default.to_vec()) };
        let kind = self.profile.kind;
        let c = kind.label_map().num_classes() as u32;
        if ids.is_empty() {
            bail!("--classes needs at least one training id");
        }
        if let Some(bad) = ids.iter().find(|&&t| t >= c) {
            bail!("--classes: {bad} is not a training id of {kind} (0..={})", c - 1);
        }
        Ok(ids.clone())
    }

    /// Samples (narrowed config, then `adjust`) or replays a plan, then applies it.
    fn run<P: mixing::Plan>(
        &self,
        op: Op,
        sample: impl FnOnce(&mut ChaCha8Rng) -> mixing::Result<P>,
        adjust: impl FnOnce(&mut P),
        apply: impl FnOnce(&P) -> mixing::Result<Scan>,
    ) -> Result<(P, Scan)> {
        let plan = match self.replay {
            Some((v, file)) => {
                P::deserialize(v).with_context(|| format!("--plan {file}: not a {op} plan"))?
            }
            None => {
                let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
                let mut plan = sample(&mut rng).with_context(|| format!("sampling {op}"))?;
                adjust(&mut plan);
                plan
            }
        };
        let out = apply(&plan).with_context(|| format!("applying {op}"))?;
        Ok((plan, out))
    }
}

fn finite(flag: &str, v: f64) -> Result<f64> {
    if !v.is_finite() {
        bail!("{flag} {v} must be a finite number");
    }
    Ok(v)
}

fn done<P: mixing::Plan>((plan, scan): (P, Scan), view: GridSpec) -> Result<Outcome> {
    Ok(Outcome { plan: serde_json::to_value(&plan).context("serialising the plan")?, scan, view })
}

/// Narrows, samples or replays, and applies `op` to `a` (and `b` for mixers; `b` must be
/// `Some` for them). Labels are training ids.
pub fn execute(op: Op, f: &OpFlags, s: &Setup, a: &Scan, b: Option<&Scan>) -> Result<Outcome> {
    let prob = |v: Option<bool>| v.map_or(0.5, |x| if x { 1.0 } else { 0.0 });
    match op {
        Op::Flip => {
            let t = Flip { p_x: prob(f.flip_x), p_y: prob(f.flip_y) };
            done(s.run(op, |r| t.sample(r, a), |_| {}, |p| t.apply(p, a))?, s.frustum_spec())
        }
        Op::Rotate => {
            let mut t = Rotate::default();
            if let Some(v) = f.angle {
                t.range = [finite("--angle", v)?; 2];
            }
            done(s.run(op, |r| t.sample(r, a), |_| {}, |p| t.apply(p, a))?, s.frustum_spec())
        }
        Op::Scale => {
            let mut t = Scale::default();
            if let Some(v) = f.factor {
                t.range = [finite("--factor", v)?; 2];
            }
            done(s.run(op, |r| t.sample(r, a), |_| {}, |p| t.apply(p, a))?, s.frustum_spec())
        }
        Op::Translate => {
            let t = Translate::default();
            let offset = match &f.offset_xyz {
                Some(v) if v.len() == 3 => Some([
                    finite("--offset-xyz", v[0])?,
                    finite("--offset-xyz", v[1])?,
                    finite("--offset-xyz", v[2])?,
                ]),
                Some(v) => bail!("--offset-xyz needs three values X,Y,Z, got {}", v.len()),
                None => None,
            };
            let adjust = |p: &mut mixing::TranslatePlan| offset.into_iter().for_each(|o| p.offset = o);
            done(s.run(op, |r| t.sample(r, a), adjust, |p| t.apply(p, a))?, s.frustum_spec())
        }
        Op::Jitter => {
            let mut t = Jitter::default();
            if let Some(v) = f.std {
                if finite("--std", v)? < 0.0 {
                    bail!("--std {v} must be at least 0");
                }
                t.std = [v; 3];
            }
            done(s.run(op, |r| t.sample(r, a), |_| {}, |p| t.apply(p, a))?, s.frustum_spec())
        }
        Op::RangeInterp => {
            let base = RangeInterp::default();
            let threshold = f.threshold.unwrap_or(base.threshold);
            if !(0.0..=1.0).contains(&threshold) {
                bail!("--threshold {threshold} must lie in [0, 1]");
            }
            let min_valid = f.min_valid.unwrap_or(base.min_valid);
            require_positive("--min-valid", min_valid)?;
            let t = RangeInterp {
                grid: s.range_spec(),
                window: f.window.unwrap_or(base.window),
                min_valid,
                threshold,
                ignore_label: s.profile.ignore_index,
                wrap_columns: f.wrap_columns,
            };
            let (plan, scan) = s.run(op, |r| t.sample(r, a), |_| {}, |p| t.apply(p, a))?;
            let view = plan.grid;
            done((plan, scan), view)
        }
        _ if op.corruption().is_some() => corrupt(op, f, s, a),
        _ => mix(op, f, s, a, b.expect("mixers get scan B")),
    }
}

/// A Robo3D corruption on training ids: its noise label is the dataset's ignore id and its
/// vehicle classes are Robo3D's raw groups mapped through the label map.
fn corrupt(op: Op, f: &OpFlags, s: &Setup, a: &Scan) -> Result<Outcome> {
    let kind = s.profile.kind;
    let set = crate::cmd::robustness::robo3d_set(kind);
    let (c, level) = (op.corruption().expect("a corruption op"), f.level.unwrap_or(Level::Moderate));
    let t = frnet::eval::corrupted::training_corrupt(c, level, set, kind);
    done(s.run(op, |r| t.sample(r, a), |_| {}, |p| t.apply(p, a))?, s.frustum_spec())
}

/// The four mixers.
fn mix(op: Op, f: &OpFlags, s: &Setup, a: &Scan, b: &Scan) -> Result<Outcome> {
    let areas = |flag: &str| -> Result<Option<Vec<usize>>> {
        f.areas.map(|n| require_positive(flag, n).map(|()| vec![n])).transpose()
    };
    match op {
        Op::FrustumMix => {
            let mut m = FrustumMix { grid: s.frustum_spec(), ..FrustumMix::default() };
            match (f.direction, f.offset) {
                (Some(Direction::Vertical), Some(_)) => {
                    bail!("--offset applies to horizontal mixes only, not --direction vertical")
                }
                (Some(Direction::Vertical), None) => m.vertical_p = 1.0,
                (Some(Direction::Horizontal), _) | (None, Some(_)) => m.vertical_p = 0.0,
                (None, None) => {}
            }
            if let Some(o) = f.offset.filter(|&o| o >= m.grid.width) {
                bail!("--offset {o} lies outside the grid's {} columns", m.grid.width);
            }
            if let Some(n) = areas("--areas")? {
                m.vertical_areas = n.clone();
                m.horizontal_areas = n;
            }
            let adjust = |p: &mut mixing::FrustumMixPlan| f.offset.into_iter().for_each(|o| p.offset = o);
            let (plan, scan) = s.run(op, |r| m.sample(r, a, b), adjust, |p| m.apply(p, a, b))?;
            let view = plan.grid;
            done((plan, scan), view)
        }
        Op::LaserMix => {
            let sensor = s.profile.sensor;
            let mut m = LaserMix {
                fov_up_deg: sensor.fov_up_deg,
                fov_down_deg: sensor.fov_down_deg,
                ..LaserMix::default()
            };
            if let Some(n) = areas("--areas")? {
                m.areas = n;
            }
            done(s.run(op, |r| m.sample(r, a, b), |_| {}, |p| m.apply(p, a, b))?, s.frustum_spec())
        }
        Op::PolarMix => {
            let mut m =
                PolarMix { classes: s.classes(&f.classes, s.profile.polar_classes)?, ..PolarMix::default() };
            let sector = match (f.swap_start, f.swap_end) {
                (Some(start), Some(end)) => {
                    finite("--swap-start", start as f64)?;
                    finite("--swap-end", end as f64)?;
                    Some(Sector { start, end })
                }
                (None, None) => None,
                _ => bail!("--swap-start and --swap-end go together"),
            };
            if f.no_swap && sector.is_some() {
                bail!("--no-swap conflicts with --swap-start / --swap-end");
            }
            if f.no_paste && (f.angles.is_some() || f.classes.is_some()) {
                bail!("--no-paste conflicts with --angles / --classes");
            }
            if f.no_swap {
                m.swap_p = 0.0;
            } else if sector.is_some() {
                m.swap_p = 1.0;
            }
            let angles = match &f.angles {
                Some(v) if v.is_empty() => bail!("--angles needs at least one angle"),
                Some(v) => Some(v.iter().map(|&x| finite("--angles", x)).collect::<Result<Vec<f64>>>()?),
                None => None,
            };
            if f.no_paste {
                m.paste_p = 0.0;
            } else if angles.is_some() {
                m.paste_p = 1.0;
            }
            let classes = m.classes.clone();
            let adjust = |p: &mut mixing::PolarMixPlan| {
                if sector.is_some() {
                    p.swap = sector;
                }
                if let Some(angles) = angles {
                    match p.paste.as_mut() {
                        Some(paste) => paste.angles = angles,
                        None => p.paste = Some(Paste { classes, angles }),
                    }
                }
            };
            done(s.run(op, |r| m.sample(r, a, b), adjust, |p| m.apply(p, a, b))?, s.frustum_spec())
        }
        Op::InstanceCopy => {
            let m = InstanceCopy { classes: s.classes(&f.classes, s.profile.instance_classes)? };
            done(s.run(op, |r| m.sample(r, a, b), |_| {}, |p| m.apply(p, a, b))?, s.frustum_spec())
        }
        _ => unreachable!("{op} is not a mixer"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use frnet::data::DatasetKind;

    fn setup_of(kind: DatasetKind) -> Setup<'static> {
        Setup { profile: DatasetProfile::of(kind), grid: None, seed: 0, replay: None }
    }

    #[test]
    fn given_flags_fix_a_global_plan() {
        let a = Scan::from_xyzi(vec![[1.0, 2.0, 3.0, 0.5]]);
        let setup = |seed| Setup { seed, ..setup_of(DatasetKind::SemanticKitti) };
        let f = OpFlags { flip_x: Some(true), flip_y: Some(false), ..OpFlags::default() };
        for seed in 0..8 {
            let out = execute(Op::Flip, &f, &setup(seed), &a, None).unwrap();
            assert_eq!(out.plan, serde_json::json!({"x": true, "y": false}));
            assert_eq!(out.scan.xyzi[0], [-1.0, 2.0, 3.0, 0.5]);
            assert_eq!((out.view.height, out.view.width), (64, 512));
        }
        let f = OpFlags { offset_xyz: Some(vec![1.0, 0.0, -1.0]), ..OpFlags::default() };
        let out = execute(Op::Translate, &f, &setup(3), &a, None).unwrap();
        assert_eq!(out.scan.xyzi[0], [2.0, 2.0, 2.0, 0.5]);
        let f = OpFlags { offset_xyz: Some(vec![1.0]), ..OpFlags::default() };
        assert!(execute(Op::Translate, &f, &setup(3), &a, None).is_err());
        // Replaying the plan gives the same scan; a plan of another op is refused.
        let f = OpFlags::default();
        let first = execute(Op::Rotate, &f, &setup(5), &a, None).unwrap();
        let replay = Setup { replay: Some((&first.plan, "p.json")), ..setup(99) };
        assert_eq!(execute(Op::Rotate, &f, &replay, &a, None).unwrap().scan, first.scan);
        let e = execute(Op::Scale, &f, &replay, &a, None).err().unwrap();
        assert!(format!("{e:#}").starts_with("--plan p.json: not a scale plan"), "{e:#}");
    }

    /// The grids are the profile's; `--grid` replaces the size, over the sensor's FOV.
    #[test]
    fn grids_follow_the_profile_and_grid_flag() {
        for kind in DatasetKind::ALL {
            let p = DatasetProfile::of(kind);
            assert_eq!(
                (setup_of(kind).frustum_spec(), setup_of(kind).range_spec()),
                (p.frustum_grid, p.range_grid)
            );
        }
        let g = setup_of(DatasetKind::NuScenes).range_spec();
        assert_eq!((g.height, g.width, g.fov_up_deg, g.fov_down_deg), (32, 1920, 10.0, -30.0));
        let s = Setup { grid: Some(GridSize { height: 8, width: 16 }), ..setup_of(DatasetKind::NuScenes) };
        let (f, r) = (s.frustum_spec(), s.range_spec());
        assert_eq!((f.height, f.width, r.height, r.width, r.fov_down_deg), (8, 16, 8, 16, -30.0));
    }
}
