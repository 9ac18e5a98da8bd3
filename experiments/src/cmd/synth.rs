//! `experiments synth`: write the synthetic LiDAR benchmark in the SemanticKITTI layout.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{anyhow, Context, Result};
use frnet::synth::{prepare_output, write_dataset, Prepared, Profile, SynthConfig, SynthInfo};

use super::require_positive;
use crate::progress;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Sensor profile: kitti64 (HDL-64E, +3/-25 deg), nuscenes32 (+10/-30), poss40 (+7/-16).
    #[arg(long, default_value = "kitti64")]
    profile: String,
    /// Output folder; `sequences/SS/{velodyne,labels}` and `synth.toml` are written inside.
    #[arg(long)]
    out: PathBuf,
    /// Number of sequences (each is its own procedurally generated street).
    #[arg(long, default_value_t = 1)]
    sequences: usize,
    /// Scans per sequence; the sensor drives about 1 m between scans.
    #[arg(long, default_value_t = 10)]
    scans_per_sequence: usize,
    /// Seed of the scenes and the sensor noise: same seed, same bytes.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Also write ScribbleKITTI-style `scribbles/` labels (about 8 % of points labelled).
    #[arg(long)]
    scribble: bool,
    /// Number of the first sequence folder (00 by default).
    #[arg(long, default_value_t = 0)]
    first_sequence: usize,
    /// Replace an earlier synthetic dataset of another config in --out (only its
    /// `sequences/` and `synth.toml`). Without it such a folder is an error; a finished dataset
    /// of the same config is always reused as it is.
    #[arg(long)]
    force: bool,
}

pub fn run(args: Args, quiet: bool) -> Result<()> {
    let profile = Profile::from_name(&args.profile).ok_or_else(|| {
        anyhow!("unknown --profile '{}': expected kitti64, nuscenes32 or poss40", args.profile)
    })?;
    require_positive("--sequences", args.sequences)?;
    require_positive("--scans-per-sequence", args.scans_per_sequence)?;
    let cfg = SynthConfig {
        profile,
        sequences: args.sequences,
        scans_per_sequence: args.scans_per_sequence,
        seed: args.seed,
        scribble: args.scribble,
        first_sequence: args.first_sequence,
    };
    let info_path = args.out.join("synth.toml");
    if let Some(info) = generate(&cfg, &args.out, args.force, quiet)? {
        eprintln!(
            "{} already holds these {} scans ({} points); nothing to do (see {})",
            args.out.display(),
            info.scans_written,
            info.points_total,
            info_path.display()
        );
    }
    Ok(())
}

/// Writes the synthetic dataset `cfg` into `out` with a progress bar and a closing line, or
/// returns the info of the finished dataset already there (then nothing is written). Shared by
/// `experiments synth` and the grids' synthetic cache.
pub fn generate(cfg: &SynthConfig, out: &Path, force: bool, quiet: bool) -> Result<Option<SynthInfo>> {
    if let Prepared::UpToDate(info) = prepare_output(cfg, out, force)? {
        return Ok(Some(info));
    }
    let total = (cfg.sequences * cfg.scans_per_sequence) as u64;
    let bar = progress::bar(total, "synth", quiet);
    let start = Instant::now();
    let info = write_dataset(cfg, out, &mut |done, _| bar.set_position(done as u64))
        .with_context(|| format!("writing the synthetic benchmark to {}", out.display()))?;
    bar.finish_and_clear();
    let secs = start.elapsed().as_secs_f64();
    eprintln!(
        "wrote {total} {} scans to {} in {secs:.1} s ({:.0} ms per scan); sensor and class map in {}",
        cfg.profile.name(),
        out.display(),
        1000.0 * secs / total as f64,
        out.join("synth.toml").display()
    );
    debug_assert_eq!(info.scans_written as u64, total);
    Ok(None)
}
