//! nuScenes scan lists (datasets.md §2.2): a plain-text list of (points, labels) pairs, built
//! once from the devkit's JSON tables and shared, so training never needs the tables.
//!
//! List format, one scan per line, `#` comments and blank lines ignored:
//! ```text
//! POINTS_PATH [LABELS_PATH | -] [scene=SCENE_NAME] [token=LIDAR_SAMPLE_DATA_TOKEN]
//! ```
//! Relative paths are resolved against the list file's folder; `-` means "no labels". Fields
//! are whitespace-separated, so paths may not contain spaces. `scene=` / `token=` are our
//! extension: they keep `ScanRef::sequence` / `frame` (the token names result files).

use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::Path;

use serde::de::DeserializeOwned;
use serde::Deserialize;

use super::dataset::ScanRef;
use super::error::{DataError, DataResult};
use super::io;

/// Reads a scan list; every points / labels file must exist. Errors name the list file and line.
pub fn read_nuscenes_list(path: &Path) -> DataResult<Vec<ScanRef>> {
    let bytes = io::read_bytes(path)?;
    let text =
        String::from_utf8(bytes).map_err(|e| DataError::format(path, format!("not UTF-8 text: {e}")))?;
    let base = path.parent().unwrap_or(Path::new(""));
    let mut out = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let bad = |why: String| DataError::format(path, format!("line {}: {why}", n + 1));
        let mut fields = line.split_whitespace();
        let points = base.join(fields.next().unwrap_or_default());
        let (mut labels, mut scene, mut token, mut saw_labels) = (None, None, None, false);
        for f in fields {
            if let Some(v) = f.strip_prefix("scene=") {
                scene = Some(v.to_string());
            } else if let Some(v) = f.strip_prefix("token=") {
                token = Some(v.to_string());
            } else if !saw_labels && scene.is_none() && token.is_none() {
                saw_labels = true;
                labels = (f != "-").then(|| base.join(f));
            } else {
                return Err(bad(format!(
                    "unexpected field '{f}' (expected POINTS [LABELS] [scene=..] [token=..])"
                )));
            }
        }
        for (what, p) in [("points", Some(&points)), ("labels", labels.as_ref())] {
            if let Some(p) = p.filter(|p| !p.is_file()) {
                return Err(bad(format!("{what} file {} not found", p.display())));
            }
        }
        let frame = token.unwrap_or_else(|| scan_stem(&points));
        out.push(ScanRef { points, labels, sequence: scene.unwrap_or_default(), frame });
    }
    Ok(out)
}

/// A point file's name without `.pcd.bin` (or its last extension).
fn scan_stem(points: &Path) -> String {
    let name = points.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    match name.strip_suffix(".pcd.bin") {
        Some(s) => s.to_string(),
        None => points.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or(name),
    }
}

/// Writes a scan list (atomically) that [`read_nuscenes_list`] reads back to the same refs.
/// Paths under the list's folder are written relative to it, so the folder can be moved.
pub fn write_nuscenes_list(path: &Path, scans: &[ScanRef]) -> DataResult<()> {
    let base = path.parent().unwrap_or(Path::new(""));
    let field = |p: &Path| -> DataResult<String> {
        // Relative to the list's folder when under it; otherwise a path that still resolves
        // to the same file when joined to that folder (absolute, unless the folder is "").
        let p = match p.strip_prefix(base) {
            Ok(rel) if !base.as_os_str().is_empty() => rel.to_path_buf(),
            _ if base.as_os_str().is_empty() || p.is_absolute() => p.to_path_buf(),
            _ => std::path::absolute(p).map_err(|e| DataError::io(p, e))?,
        };
        let s = p
            .to_str()
            .ok_or_else(|| DataError::format(path, format!("path {} is not UTF-8", p.display())))?;
        let reserved = s == "-" || s.starts_with("scene=") || s.starts_with("token=");
        if s.is_empty() || reserved || s.contains(char::is_whitespace) || s.contains('#') {
            return Err(DataError::format(path, format!("path '{s}' cannot be written in a scan list")));
        }
        Ok(s.to_string())
    };
    let mut text = String::from("# nuScenes scan list: POINTS [LABELS|-] [scene=..] [token=..]\n");
    for s in scans {
        let _ = write!(text, "{}", field(&s.points)?);
        let _ = write!(text, " {}", s.labels.as_deref().map(field).transpose()?.unwrap_or("-".into()));
        for (k, v) in [("scene", &s.sequence), ("token", &s.frame)] {
            if v.contains(char::is_whitespace) || v.contains('#') {
                return Err(DataError::format(path, format!("{k} '{v}' cannot be written in a scan list")));
            }
            if !v.is_empty() {
                let _ = write!(text, " {k}={v}");
            }
        }
        text.push('\n');
    }
    io::atomic_write(path, text.as_bytes())
}

#[derive(Deserialize)]
struct SampleData {
    token: String,
    sample_token: String,
    filename: String,
    #[serde(default)]
    timestamp: i64,
}

#[derive(Deserialize)]
struct Lidarseg {
    sample_data_token: String,
    filename: String,
}

#[derive(Deserialize)]
struct Sample {
    token: String,
    scene_token: String,
}

#[derive(Deserialize)]
struct Scene {
    token: String,
    name: String,
}

/// Reads one devkit JSON table (an array of records); extra fields are ignored.
fn read_table<T: DeserializeOwned>(path: &Path) -> DataResult<Vec<T>> {
    let bytes = io::read_bytes(path)?;
    serde_json::from_slice(&bytes).map_err(|e| DataError::format(path, format!("malformed JSON table: {e}")))
}

/// Builds the scan list of a nuScenes release from `dataroot/<version>/*.json`.
///
/// Keeps the `sample_data` records under `samples/LIDAR_TOP/` (the LIDAR_TOP keyframes; sweeps
/// live under `sweeps/`), pairs each with its `lidarseg.json` record by `sample_data_token`
/// (none when `lidarseg.json` is absent, as for v1.0-test), and names it by scene (via
/// `sample.json` → `scene.json`) and sample_data token. Sorted by scene, timestamp, token.
/// Files are not checked for existence here (nuScenes ships in parts); loading them is.
pub fn nuscenes_list_from_tables(dataroot: &Path, version: &str) -> DataResult<Vec<ScanRef>> {
    let dir = dataroot.join(version);
    let sample_data: Vec<SampleData> = read_table(&dir.join("sample_data.json"))?;
    let samples: Vec<Sample> = read_table(&dir.join("sample.json"))?;
    let scenes: Vec<Scene> = read_table(&dir.join("scene.json"))?;
    let lidarseg_path = dir.join("lidarseg.json");
    let lidarseg: Vec<Lidarseg> =
        if lidarseg_path.exists() { read_table(&lidarseg_path)? } else { Vec::new() };

    let sample_scene: HashMap<&str, &str> =
        samples.iter().map(|s| (s.token.as_str(), s.scene_token.as_str())).collect();
    let scene_name: HashMap<&str, &str> =
        scenes.iter().map(|s| (s.token.as_str(), s.name.as_str())).collect();
    let labels: HashMap<&str, &str> =
        lidarseg.iter().map(|l| (l.sample_data_token.as_str(), l.filename.as_str())).collect();

    let mut rows = Vec::new();
    for sd in sample_data.iter().filter(|sd| sd.filename.starts_with("samples/LIDAR_TOP/")) {
        let scene_token = sample_scene.get(sd.sample_token.as_str()).ok_or_else(|| {
            DataError::format(
                dir.join("sample.json"),
                format!("no sample {} (referenced by sample_data {})", sd.sample_token, sd.token),
            )
        })?;
        let scene = scene_name.get(scene_token).ok_or_else(|| {
            DataError::format(
                dir.join("scene.json"),
                format!("no scene {scene_token} (referenced by sample {})", sd.sample_token),
            )
        })?;
        let scan = ScanRef {
            points: dataroot.join(&sd.filename),
            labels: labels.get(sd.token.as_str()).map(|f| dataroot.join(f)),
            sequence: scene.to_string(),
            frame: sd.token.clone(),
        };
        rows.push((sd.timestamp, scan));
    }
    rows.sort_by(|(ta, a), (tb, b)| (&a.sequence, ta, &a.frame).cmp(&(&b.sequence, tb, &b.frame)));
    Ok(rows.into_iter().map(|(_, s)| s).collect())
}

#[cfg(test)]
#[path = "nuscenes_list_tests.rs"]
mod tests;
