//! What `write_dataset` may do with an output folder that already holds files.
//!
//! A finished dataset of the same config is reused as it is (experiment files generate their
//! synthetic data on first use and find it there afterwards); a different or unfinished one of
//! ours is replaced only when asked; a folder with someone else's files is never written into.

use std::fs;
use std::path::Path;

use super::{read_synth_info, SynthConfig, SynthError, SynthInfo, FORMAT_VERSION, INFO_FILE};
use crate::data::DataError;

/// The state of an output folder, as [`prepare_output`] left it.
#[derive(Debug, Clone, PartialEq)]
pub enum Prepared {
    /// Holds a complete dataset of this config and simulator version: nothing to do.
    UpToDate(SynthInfo),
    /// Empty (or cleared): ready for [`super::write_dataset`].
    Ready,
}

/// Checks `out` before generating `cfg` into it.
///
/// With `replace`, an earlier synthetic dataset of another config (or an unfinished one) is
/// deleted first — only its `sequences/` folder and `synth.toml`, never other files.
pub fn prepare_output(cfg: &SynthConfig, out: &Path, replace: bool) -> Result<Prepared, SynthError> {
    if !out.exists() {
        return Ok(Prepared::Ready);
    }
    if !out.is_dir() {
        return Err(SynthError::info(out, "exists and is not a folder"));
    }
    let info_path = out.join(INFO_FILE);
    if !info_path.is_file() {
        let mut entries = fs::read_dir(out).map_err(|e| DataError::io(out, e))?;
        if entries.next().is_none() {
            return Ok(Prepared::Ready);
        }
        return Err(SynthError::info(
            out,
            format!("is not empty and holds no {INFO_FILE}: refusing to write a dataset into it"),
        ));
    }
    let info = read_synth_info(&info_path)?;
    let same = info.config() == *cfg && info.format_version == FORMAT_VERSION;
    if same && info.complete {
        return Ok(Prepared::UpToDate(info));
    }
    if !same && !replace {
        let was = info.config();
        return Err(SynthError::info(
            out,
            format!(
                "holds a synthetic dataset of another config (profile {}, seed {}, {} x {} scans, \
                 scribble {}, format {}): pass --force to replace it, or choose another folder",
                was.profile,
                was.seed,
                was.sequences,
                was.scans_per_sequence,
                was.scribble,
                info.format_version
            ),
        ));
    }
    // Ours, and either unfinished with the same config or to be replaced: clear it.
    let sequences = out.join("sequences");
    if sequences.exists() {
        fs::remove_dir_all(&sequences).map_err(|e| DataError::io(&sequences, e))?;
    }
    fs::remove_file(&info_path).map_err(|e| DataError::io(&info_path, e))?;
    Ok(Prepared::Ready)
}

#[cfg(test)]
mod tests {
    use super::super::{write_dataset, Profile};
    use super::*;

    fn cfg(seed: u64) -> SynthConfig {
        SynthConfig { profile: Profile::Nuscenes32, scans_per_sequence: 1, seed, ..Default::default() }
    }

    #[test]
    fn reuse_replace_and_refuse() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("synth");
        assert_eq!(prepare_output(&cfg(1), &out, false).unwrap(), Prepared::Ready);
        let info = write_dataset(&cfg(1), &out, &mut |_, _| {}).unwrap();
        // Same config: reused.
        assert_eq!(prepare_output(&cfg(1), &out, false).unwrap(), Prepared::UpToDate(info));
        // Another config: refused without replace, cleared with it.
        let e = prepare_output(&cfg(2), &out, false).unwrap_err().to_string();
        assert!(e.contains("another config") && e.contains("seed 1") && e.contains("--force"), "{e}");
        assert!(out.join("sequences/00/velodyne/000000.bin").is_file(), "refusal deletes nothing");
        assert_eq!(prepare_output(&cfg(2), &out, true).unwrap(), Prepared::Ready);
        assert!(!out.join("sequences").exists() && !out.join(INFO_FILE).exists());
        // Someone else's files: never written into.
        fs::create_dir_all(&out).unwrap();
        fs::write(out.join("notes.txt"), "mine").unwrap();
        let e = prepare_output(&cfg(1), &out, true).unwrap_err().to_string();
        assert!(e.contains("refusing") && e.contains("synth"), "{e}");
        assert!(out.join("notes.txt").is_file());
    }

    #[test]
    fn unfinished_run_of_the_same_config_is_redone() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("synth");
        let info = write_dataset(&cfg(1), &out, &mut |_, _| {}).unwrap();
        let mut half = info.clone();
        half.complete = false;
        half.write(&out).unwrap();
        assert_eq!(prepare_output(&cfg(1), &out, false).unwrap(), Prepared::Ready);
    }
}
