//! The supervised burn-in every arm of a comparison shares (the usual small-budget protocol of
//! semi-supervised detection and segmentation, e.g. Unbiased Teacher): the first
//! `semi.burn_in` steps of the run are supervised steps on the labeled split, trained once per
//! (split, seed, model, burn-in settings) and cached; Sup.-only continues from them with the
//! supervised step and every mixer's mean teacher starts its student and teacher from them.
//!
//! The burn-in *is* the first W steps of the Sup.-only run of the same file (the same
//! learning-rate schedule over `loop.steps`, the same draws), so Sup.-only with a burn-in is
//! bit for bit Sup.-only without one, and the arms differ only after step W.
//!
//! The cache key is a hash of the burn-in's identity: the run file with `[semi]` reduced to
//! the split and the bookkeeping keys (output, validation cadence) normalised, plus the
//! labeled list itself. The identity is stored as `burn_in.toml` beside the checkpoint and
//! compared on reuse; a burn-in killed midway resumes from its `last` checkpoint.

use std::path::{Path, PathBuf};

use frnet::checkpoint::{read_meta, META_FILE};
use frnet::train::Observer;

use crate::{MixerKind, SemiConfig, SemiError, SemiRun, SemiRunConfig};

/// A burn-in claim whose heartbeat is this old is taken over (see `frnet::claim`).
const CLAIM_STALE: std::time::Duration = std::time::Duration::from_secs(120);

/// What a burn-in's folder holds besides the run: its identity.
pub const IDENTITY_FILE: &str = "burn_in.toml";

/// FNV-1a, 64 bits: a stable name for an identity text (not a security hash; the text itself
/// is compared on reuse).
fn fnv1a(text: &str) -> u64 {
    text.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| (h ^ b as u64).wrapping_mul(0x0100_0000_01b3))
}

/// The supervised run a burn-in trains, its identity text, and its folder under the cache.
pub fn plan(cfg: &SemiRunConfig, labeled_list: &str) -> Result<(SemiRunConfig, String), SemiError> {
    let semi = cfg.semi.clone().unwrap_or_default();
    let mut run = cfg.clone();
    run.semi = Some(SemiConfig {
        mixer: MixerKind::None,
        fraction: semi.fraction,
        split_seed: semi.split_seed,
        split_dir: semi.split_dir.clone(),
        ..SemiConfig::default()
    });
    // Bookkeeping that does not change the weights: validate once, at the burn-in's end.
    run.train.val_every = 0;
    run.train.checkpoint_every = 0;
    run.train.keep_every = 0;
    run.output = PathBuf::new();
    let text = toml::to_string_pretty(&run).map_err(|e| frnet::config_error::ConfigError::key("semi", e))?;
    let identity = format!(
        "# burn-in: the first {} supervised steps of\n{text}\n# labeled split\n# {}\n",
        semi.burn_in,
        labeled_list.trim_end().replace('\n', "\n# ")
    );
    let cache = semi.burn_in_cache.clone().unwrap_or_else(|| cfg.output.join("burn_in"));
    run.output = cache.join(format!("{:016x}", fnv1a(&identity)));
    Ok((run, identity))
}

/// The burn-in checkpoint of `cfg` (its `last` after `semi.burn_in` steps), trained now unless
/// the cache holds it; events of a training burn-in go to `obs` as well as to its folder.
pub fn ensure(cfg: &SemiRunConfig, labeled_list: &str, obs: &mut dyn Observer) -> Result<PathBuf, SemiError> {
    let steps = cfg.semi.as_ref().map_or(0, |s| s.burn_in);
    let (run, identity) = plan(cfg, labeled_list)?;
    let dir = run.output.clone();
    let last = dir.join("checkpoints").join("last");
    let id_path = dir.join(IDENTITY_FILE);
    let file = |path: &Path, e: &dyn std::fmt::Display| SemiError::File {
        path: path.to_path_buf(),
        what: e.to_string(),
    };
    match std::fs::read_to_string(&id_path) {
        Ok(saved) if saved != identity => {
            let what = "holds another burn-in (a hash collision); remove the folder".to_string();
            return Err(SemiError::File { path: id_path, what });
        }
        Ok(_) => {}
        Err(_) => {
            std::fs::create_dir_all(&dir).map_err(|e| file(&dir, &e))?;
            frnet::data::io::atomic_write(&id_path, identity.as_bytes()).map_err(|e| file(&id_path, &e))?;
        }
    }
    // `last` as a kill mid-save may have left it (its previous copy beside it): `locate`.
    let found =
        |last: &Path| frnet::checkpoint::locate(last).ok().flatten().filter(|d| d.join(META_FILE).is_file());
    // Done only where `last` itself is (restored): an old copy read in place belongs to a live
    // writer, which is about to remove it; wait for that writer's claim instead.
    let done = |last: &Path| {
        found(last).filter(|d| d.as_path() == last && read_meta(d).is_ok_and(|m| m.step >= steps))
    };
    // Several grid workers may reach one burn-in: one trains it, the others wait for it.
    if let Some(done) = done(&last) {
        return Ok(done);
    }
    let _claim = frnet::claim::claim_when_free(&dir, CLAIM_STALE, std::time::Duration::from_secs(2))
        .map_err(|e| file(&dir, &e))?;
    if let Some(done) = done(&last) {
        return Ok(done);
    }
    let mut sr = SemiRun::new(run)?;
    sr.train_loop.stop_at(steps);
    if let Some(started) = found(&last) {
        sr.resume(&started)?;
    }
    sr.run(obs)?;
    Ok(last)
}

#[cfg(test)]
mod tests {
    #[test]
    fn fnv1a_known_answers() {
        // The published FNV-1a 64 test vectors.
        assert_eq!(super::fnv1a(""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(super::fnv1a("a"), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(super::fnv1a("foobar"), 0x8594_4171_f739_67e8);
    }
}
