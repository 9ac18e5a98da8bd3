//! Training checkpoints (design §7: validate every 1000 iterations and keep the best mIoU):
//! a directory holding the weights, the model config, the optimiser state and the run position,
//! saved atomically and loaded with every tensor name, shape and dtype checked first.
//!
//! ```text
//! <dir>/model.safetensors      every VarMap variable by name, BN running stats included
//! <dir>/config.json            the model config (pretty JSON)
//! <dir>/optimizer.safetensors  AdamW::state_tensors (optional)
//! <dir>/state.json             CheckpointMeta (with how to evaluate the model: `eval`)
//! <dir>/student.safetensors    a mean-teacher run's student (model.safetensors is its teacher)
//! <dir>/SHA256SUMS             the SHA-256 of each file above, written last
//! ```
//!
//! The safetensors files are plain `safetensors` (readable by Python's `safetensors`, names as
//! the VarMap holds them).
//!
//! `SHA256SUMS` is in `sha256sum`'s own format (`<64 hex>  <file>` a line), so
//! `cd <dir> && sha256sum -c SHA256SUMS` checks a checkpoint by hand. Every read here checks
//! the bytes it parses against it first, and the directory against its list (no listed file
//! missing, no checkpoint file unlisted; other files, such as a user's notes, are left alone), so a truncated or altered checkpoint is an error naming the file,
//! not a model with wrong weights. Checkpoints written before SHA256SUMS existed have none and
//! load unchecked, as they always did.
//!
//! A save killed between its two renames leaves no `<dir>` but the previous checkpoint as
//! `.<name>.old<pid>` beside it; every read goes through [`locate`], which puts it back.

use std::collections::HashMap;
use std::fs;
use std::io;
use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Tensor};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::data::io::atomic_write;
use crate::optim::AdamW;

pub const MODEL_FILE: &str = "model.safetensors";
pub const CONFIG_FILE: &str = "config.json";
pub const OPTIMIZER_FILE: &str = "optimizer.safetensors";
pub const META_FILE: &str = "state.json";
pub const STUDENT_FILE: &str = "student.safetensors";
/// The SHA-256 of every other file of the checkpoint, in `sha256sum`'s format.
pub const SUMS_FILE: &str = "SHA256SUMS";

/// How the run scored the model it saved, so `eval` and `infer` score it the same way by default:
/// the dataset kind (and with it the class map), the class names, and the test-time
/// RangeInterpolation (window and grid; `null` when the run validated without one).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalSpec {
    pub dataset: crate::data::DatasetKind,
    pub classes: Vec<String>,
    pub interp: Option<mixing::RangeInterp>,
}

/// Where a run stands when its checkpoint is written (`state.json`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CheckpointMeta {
    /// Optimiser steps done (the next step to run).
    pub step: u64,
    /// The run's planned length, so a resumed run keeps its schedule.
    pub total_steps: u64,
    /// The best validation metric so far (`null` before the first evaluation).
    pub best_metric: Option<f64>,
    /// Which metric `best_metric` is (`"miou"`).
    pub metric_name: String,
    /// Anything else the trainer wants back on resume (RNG state, data position); `null` if none.
    #[serde(default)]
    pub extra: serde_json::Value,
    /// Bytes of the run's `events.jsonl` when this checkpoint was written: a resumed run cuts
    /// the file back to them, so its events read as one uninterrupted run.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub events_bytes: Option<u64>,
    /// How to evaluate the saved model (absent in checkpoints written before it existed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub eval: Option<EvalSpec>,
}

/// What is wrong with one tensor of a checkpoint, against what the model (or optimiser) holds.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TensorProblem {
    /// A variable has no tensor in the file (`more` further ones are missing too).
    #[error("missing tensor {name}{}", and_more(*more))]
    Missing { name: String, more: usize },
    /// The file has a tensor no variable takes (`more` further ones too).
    #[error("unexpected tensor {name} (the model has no such variable){}", and_more(*more))]
    Unexpected { name: String, more: usize },
    #[error("tensor {name} has shape {got:?}, the model expects {want:?}")]
    Shape { name: String, got: Vec<usize>, want: Vec<usize> },
    #[error("tensor {name} has dtype {got}, the model expects {want}")]
    DType { name: String, got: &'static str, want: &'static str },
    /// The tensor has the right name, shape and dtype but cannot be used.
    #[error("tensor {name}: {reason}")]
    Invalid { name: String, reason: String },
}

fn and_more(more: usize) -> String {
    if more == 0 {
        String::new()
    } else {
        format!(" (and {more} more)")
    }
}

impl TensorProblem {
    pub(crate) fn invalid(name: &str, reason: impl std::fmt::Display) -> Self {
        Self::Invalid { name: name.to_string(), reason: one_line(reason) }
    }
}

/// A checkpoint could not be saved or loaded; one line naming the directory, the file and the
/// tensor where it applies.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("checkpoint {}: no such directory", dir.display())]
    NotFound { dir: PathBuf },
    /// Reading, writing or parsing one file of the checkpoint failed.
    #[error("checkpoint {}: {file}: {reason}", dir.display())]
    File { dir: PathBuf, file: &'static str, reason: String },
    /// A tensor of `file` does not fit the model or optimiser.
    #[error("checkpoint {}: {file}: {problem}", dir.display())]
    Tensor { dir: PathBuf, file: &'static str, problem: TensorProblem },
    /// A file disagrees with SHA256SUMS (or SHA256SUMS itself is malformed): `file` may be one
    /// the checkpoint should not hold, so it is not a `&'static str`.
    #[error("checkpoint {}: {file}: {reason}", dir.display())]
    Integrity { dir: PathBuf, file: String, reason: String },
    /// Creating or swapping the checkpoint directory failed.
    #[error("checkpoint {}: {reason}", dir.display())]
    Dir { dir: PathBuf, reason: String },
    /// [`AdamW::load_state`] on tensors that do not fit (no file involved).
    #[error("optimizer state: {0}")]
    State(TensorProblem),
}

/// The first line of an error's message (candle appends a backtrace when RUST_BACKTRACE is set).
pub(crate) fn one_line(e: impl std::fmt::Display) -> String {
    e.to_string().lines().next().unwrap_or_default().trim().to_string()
}

fn file_err(dir: &Path, file: &'static str, e: impl std::fmt::Display) -> CheckpointError {
    CheckpointError::File { dir: dir.to_path_buf(), file, reason: one_line(e) }
}

fn dir_err(dir: &Path, what: &str, e: impl std::fmt::Display) -> CheckpointError {
    CheckpointError::Dir { dir: dir.to_path_buf(), reason: format!("{what}: {}", one_line(e)) }
}

/// Checks `tensors` against the wanted `(name, shape, dtype)`s: first missing names, then
/// shape / dtype mismatches, then unexpected names, each reported for the first name in sorted
/// order. Shared with [`AdamW::load_state`].
pub(crate) fn check_tensors<'a>(
    tensors: &HashMap<String, Tensor>,
    wanted: impl Iterator<Item = (&'a str, (&'a [usize], DType))>,
) -> Result<(), TensorProblem> {
    let mut wanted: Vec<_> = wanted.collect();
    wanted.sort_by(|a, b| a.0.cmp(b.0));
    let missing: Vec<&str> = wanted.iter().map(|w| w.0).filter(|n| !tensors.contains_key(*n)).collect();
    if let Some(first) = missing.first() {
        return Err(TensorProblem::Missing { name: first.to_string(), more: missing.len() - 1 });
    }
    for &(name, (dims, dtype)) in &wanted {
        let t = &tensors[name];
        if t.dims() != dims {
            let (got, want) = (t.dims().to_vec(), dims.to_vec());
            return Err(TensorProblem::Shape { name: name.to_string(), got, want });
        }
        if t.dtype() != dtype {
            let (got, want) = (t.dtype().as_str(), dtype.as_str());
            return Err(TensorProblem::DType { name: name.to_string(), got, want });
        }
    }
    let known: std::collections::HashSet<&str> = wanted.iter().map(|w| w.0).collect();
    let mut extra: Vec<&String> = tensors.keys().filter(|k| !known.contains(k.as_str())).collect();
    extra.sort();
    if let Some(first) = extra.first() {
        return Err(TensorProblem::Unexpected { name: first.to_string(), more: extra.len() - 1 });
    }
    Ok(())
}

/// Saves a checkpoint directory (layout in the module docs). Atomic: everything is written into
/// a sibling temporary directory first, which is then swapped in (an existing checkpoint is
/// renamed away, the new one renamed in, the old one removed), so a crash never leaves a
/// half-written checkpoint under `dir`. A crash between the two renames leaves no `dir` but the
/// previous checkpoint intact as `.<name>.old<pid>` beside it, which [`locate`] puts back. Once
/// the new checkpoint is in, the `.tmp`/`.old` siblings that killed writers left are removed.
pub fn save_checkpoint<C: Serialize>(
    dir: &Path,
    varmap: &candle_nn::VarMap,
    config: &C,
    optimizer: Option<&AdamW>,
    meta: &CheckpointMeta,
) -> Result<(), CheckpointError> {
    save_checkpoint_with(dir, varmap, &[], config, optimizer, meta)
}

/// [`save_checkpoint`] with further weight files beside `model.safetensors` (a mean-teacher
/// run's student as `student.safetensors`), in the same atomic swap.
pub fn save_checkpoint_with<C: Serialize>(
    dir: &Path,
    varmap: &candle_nn::VarMap,
    extra: &[(&'static str, &candle_nn::VarMap)],
    config: &C,
    optimizer: Option<&AdamW>,
    meta: &CheckpointMeta,
) -> Result<(), CheckpointError> {
    let name = dir
        .file_name()
        .ok_or_else(|| dir_err(dir, "cannot save", "the path has no final directory name"))?
        .to_string_lossy()
        .into_owned();
    if dir.exists() && !dir.is_dir() {
        return Err(dir_err(dir, "cannot save", "the path exists and is not a directory"));
    }
    let parent = parent_of(dir);
    fs::create_dir_all(parent).map_err(|e| dir_err(dir, "creating the parent directory", e))?;
    // A save killed between its renames: put that checkpoint back first, so that this save swaps
    // it away like any previous one and, should this one fail, it is still there.
    if !dir.exists() {
        locate(dir)?;
    }
    let pid = std::process::id();
    let tmp = parent.join(format!(".{name}.tmp{pid}"));
    let old = parent.join(format!(".{name}.old{pid}"));
    for stale in [&tmp, &old] {
        if stale.exists() {
            fs::remove_dir_all(stale).map_err(|e| dir_err(stale, "removing a stale directory", e))?;
        }
    }
    fs::create_dir(&tmp).map_err(|e| dir_err(&tmp, "creating", e))?;
    if let Err(e) = write_contents(dir, &tmp, varmap, extra, config, optimizer, meta) {
        let _ = fs::remove_dir_all(&tmp);
        return Err(e);
    }
    // Swap: old away, new in, old removed.
    let had_old = dir.exists();
    if had_old {
        if let Err(e) = fs::rename(dir, &old) {
            let _ = fs::remove_dir_all(&tmp);
            return Err(dir_err(dir, "moving the previous checkpoint away", e));
        }
    }
    if let Err(e) = fs::rename(&tmp, dir) {
        if had_old {
            let _ = fs::rename(&old, dir);
        }
        let _ = fs::remove_dir_all(&tmp);
        return Err(dir_err(dir, "moving the new checkpoint in", e));
    }
    if had_old {
        fs::remove_dir_all(&old).map_err(|e| dir_err(&old, "removing the previous checkpoint", e))?;
    }
    remove_stale(parent, &name);
    sync_dir(parent);
    Ok(())
}

fn parent_of(dir: &Path) -> &Path {
    dir.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."))
}

/// Makes renames in `dir` durable; not every platform can sync a directory, so best effort.
fn sync_dir(dir: &Path) {
    if let Ok(d) = fs::File::open(dir) {
        let _ = d.sync_all();
    }
}

/// The writer's pid of `entry` when it is `.<name>.<kind><pid>` (kind `tmp` or `old`).
fn sibling_pid(entry: &std::ffi::OsStr, name: &str, kind: &str) -> Option<u32> {
    let rest =
        entry.to_str()?.strip_prefix('.')?.strip_prefix(name)?.strip_prefix('.')?.strip_prefix(kind)?;
    if rest.is_empty() || !rest.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    rest.parse().ok()
}

/// Whether `pid` is another process still running here (Linux `/proc`; elsewhere never): the
/// `.tmp`/`.old` siblings of a live writer are its save in progress, not debris to clean up.
fn writer_alive(pid: u32) -> bool {
    if pid == std::process::id() {
        return false;
    }
    // A zombie its parent has not reaped yet is gone; the state follows the closing parenthesis.
    let stat = fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    let state = stat.rsplit_once(')').and_then(|(_, rest)| rest.split_whitespace().next());
    !matches!(state, None | Some("Z") | Some("X"))
}

/// Removes the `.<name>.tmp*` / `.<name>.old*` directories that killed writers left beside the
/// checkpoint; called once the new checkpoint is in, so never the only whole copy. Best effort:
/// debris that will not go does not fail a save that succeeded.
fn remove_stale(parent: &Path, name: &str) {
    let Ok(entries) = fs::read_dir(parent) else { return };
    for entry in entries.flatten() {
        let n = entry.file_name();
        let pid = sibling_pid(&n, name, "tmp").or_else(|| sibling_pid(&n, name, "old"));
        if pid.is_some_and(|p| !writer_alive(p)) {
            let _ = fs::remove_dir_all(entry.path());
        }
    }
}

/// Writes the checkpoint files into `tmp`; errors name the final `dir`.
fn write_contents<C: Serialize>(
    dir: &Path,
    tmp: &Path,
    varmap: &candle_nn::VarMap,
    extra: &[(&'static str, &candle_nn::VarMap)],
    config: &C,
    optimizer: Option<&AdamW>,
    meta: &CheckpointMeta,
) -> Result<(), CheckpointError> {
    let weights = |vm: &candle_nn::VarMap| -> HashMap<String, Tensor> {
        let data = vm.data().lock().expect("VarMap lock poisoned");
        data.iter().map(|(k, v)| (k.clone(), v.as_tensor().clone())).collect()
    };
    // (file, SHA-256 in hex) of each file written, for SHA256SUMS.
    let mut sums = vec![(MODEL_FILE, write_safetensors(dir, tmp, MODEL_FILE, &weights(varmap))?)];
    for (file, vm) in extra {
        sums.push((file, write_safetensors(dir, tmp, file, &weights(vm))?));
    }
    sums.push((CONFIG_FILE, write_json(dir, tmp, CONFIG_FILE, config)?));
    if let Some(opt) = optimizer {
        let state = opt.state_tensors().map_err(|e| file_err(dir, OPTIMIZER_FILE, e))?;
        sums.push((OPTIMIZER_FILE, write_safetensors(dir, tmp, OPTIMIZER_FILE, &state)?));
    }
    sums.push((META_FILE, write_json(dir, tmp, META_FILE, meta)?));
    // Last, so a SHA256SUMS means every file it lists was written whole.
    let text: String = sums.iter().map(|(file, hex)| format!("{hex}  {file}\n")).collect();
    atomic_write(&tmp.join(SUMS_FILE), text.as_bytes()).map_err(|e| dir_err(dir, SUMS_FILE, e))
}

fn sha256_hex(bytes: &[u8]) -> String {
    format!("{:x}", Sha256::digest(bytes))
}

/// Writes `tensors` as `file` in `tmp`; its SHA-256 is of the bytes read back from the file.
fn write_safetensors(
    dir: &Path,
    tmp: &Path,
    file: &'static str,
    tensors: &HashMap<String, Tensor>,
) -> Result<String, CheckpointError> {
    let path = tmp.join(file);
    let cpu = tensors
        .iter()
        .map(|(k, t)| Ok((k.clone(), t.to_device(&Device::Cpu)?)))
        .collect::<candle_core::Result<HashMap<_, _>>>()
        .map_err(|e| file_err(dir, file, e))?;
    candle_core::safetensors::save(&cpu, &path).map_err(|e| file_err(dir, file, e))?;
    fs::File::open(&path).and_then(|f| f.sync_all()).map_err(|e| file_err(dir, file, e))?;
    fs::read(&path).map(|bytes| sha256_hex(&bytes)).map_err(|e| file_err(dir, file, e))
}

/// Writes `value` as pretty JSON `file` in `tmp`; returns its SHA-256.
fn write_json<T: Serialize + ?Sized>(
    dir: &Path,
    tmp: &Path,
    file: &'static str,
    value: &T,
) -> Result<String, CheckpointError> {
    let mut text = serde_json::to_string_pretty(value).map_err(|e| file_err(dir, file, e))?;
    text.push('\n');
    atomic_write(&tmp.join(file), text.as_bytes()).map_err(|e| file_err(dir, file, e))?;
    Ok(sha256_hex(text.as_bytes()))
}

/// Where the checkpoint `dir` is: `dir` itself when it is a directory; else, when a save was
/// killed between its two renames, the whole previous checkpoint it left beside `dir` as
/// `.<name>.old<pid>` (whole: its SHA256SUMS verifies; of several, the one with the highest
/// `state.json` step), renamed back to `dir`, or read where it lies while its writer still runs
/// (it is mid-swap) or the rename fails. `None` when there is no checkpoint. Every read here
/// goes through it; callers that ask "is there a checkpoint to resume?" should too.
pub fn locate(dir: &Path) -> Result<Option<PathBuf>, CheckpointError> {
    if dir.is_dir() {
        return Ok(Some(dir.to_path_buf()));
    }
    let Some(name) = dir.file_name().map(|n| n.to_string_lossy().into_owned()) else {
        return Ok(None);
    };
    if dir.exists() {
        return Ok(None);
    }
    let parent = parent_of(dir);
    let entries = match fs::read_dir(parent) {
        Ok(entries) => entries,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(dir_err(dir, "looking for a previous checkpoint beside it", e)),
    };
    let mut best: Option<(u64, PathBuf, u32)> = None;
    for entry in entries.flatten() {
        let Some(pid) = sibling_pid(&entry.file_name(), &name, "old") else { continue };
        let path = entry.path();
        let Some(step) = whole_step(&path) else { continue };
        if best.as_ref().is_none_or(|b| (step, &path) > (b.0, &b.1)) {
            best = Some((step, path, pid));
        }
    }
    let Some((_, old, pid)) = best else { return Ok(None) };
    if writer_alive(pid) {
        return Ok(Some(old));
    }
    match fs::rename(&old, dir) {
        Ok(()) => {
            sync_dir(parent);
            Ok(Some(dir.to_path_buf()))
        }
        // Another reader (or a save) put a checkpoint there first.
        Err(_) if dir.is_dir() => Ok(Some(dir.to_path_buf())),
        Err(_) => Ok(Some(old)),
    }
}

/// The `state.json` step of the checkpoint in `dir` when it has a SHA256SUMS that every file
/// matches; `None` otherwise (a checkpoint without SHA256SUMS cannot show it is whole).
fn whole_step(dir: &Path) -> Option<u64> {
    let sums = checked_sums(dir).ok()??;
    let mut step = None;
    for (file, hex) in &sums {
        let bytes = fs::read(dir.join(file)).ok()?;
        if sha256_hex(&bytes) != *hex {
            return None;
        }
        if file == META_FILE {
            step = serde_json::from_slice::<CheckpointMeta>(&bytes).ok().map(|m| m.step);
        }
    }
    step
}

fn resolve(dir: &Path) -> Result<PathBuf, CheckpointError> {
    locate(dir)?.ok_or_else(|| CheckpointError::NotFound { dir: dir.to_path_buf() })
}

fn integrity(dir: &Path, file: &str, reason: impl Into<String>) -> CheckpointError {
    CheckpointError::Integrity { dir: dir.to_path_buf(), file: file.to_string(), reason: reason.into() }
}

/// Parses SHA256SUMS: `(file, lowercase hex)` a line, as `sha256sum` writes them (`  ` or, from
/// `sha256sum -b`, ` *` between); a plain file name each, listed once.
fn parse_sums(text: &str) -> Result<Vec<(String, String)>, String> {
    let mut sums: Vec<(String, String)> = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let bad = || format!("malformed: line {} is not `<64 hex digits>  <file>`", i + 1);
        let (hex, rest) = line.split_at_checked(64).ok_or_else(bad)?;
        let file = rest.strip_prefix("  ").or_else(|| rest.strip_prefix(" *")).ok_or_else(bad)?;
        let plain = !file.is_empty() && file != "." && file != ".." && !file.contains(['/', '\\']);
        if !hex.bytes().all(|b| b.is_ascii_hexdigit()) || !plain {
            return Err(bad());
        }
        if sums.iter().any(|(f, _)| f == file) {
            return Err(format!("malformed: line {} lists {file} a second time", i + 1));
        }
        sums.push((file.to_string(), hex.to_ascii_lowercase()));
    }
    if sums.is_empty() {
        return Err("malformed: lists no file".into());
    }
    Ok(sums)
}

/// SHA256SUMS of the checkpoint in `dir`, checked against the directory: every listed file there,
/// every checkpoint file there (model, config, optimizer, state, student) listed. `None` for a checkpoint saved before SHA256SUMS existed.
fn checked_sums(dir: &Path) -> Result<Option<Vec<(String, String)>>, CheckpointError> {
    let bytes = match fs::read(dir.join(SUMS_FILE)) {
        Ok(bytes) => bytes,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(integrity(dir, SUMS_FILE, one_line(e))),
    };
    let text = std::str::from_utf8(&bytes).map_err(|_| integrity(dir, SUMS_FILE, "malformed: not text"))?;
    let sums = parse_sums(text).map_err(|e| integrity(dir, SUMS_FILE, e))?;
    if let Some((file, _)) = sums.iter().find(|(file, _)| !dir.join(file).is_file()) {
        return Err(integrity(dir, file, "listed in SHA256SUMS but missing"));
    }
    let mut unlisted = Vec::new();
    for entry in fs::read_dir(dir).map_err(|e| dir_err(dir, "listing", e))? {
        let name = entry.map_err(|e| dir_err(dir, "listing", e))?.file_name().to_string_lossy().into_owned();
        // Only the checkpoint's own file names: a user's notes beside them do not stop a load.
        let own = [MODEL_FILE, CONFIG_FILE, OPTIMIZER_FILE, META_FILE, STUDENT_FILE].contains(&name.as_str());
        if own && !sums.iter().any(|(file, _)| *file == name) {
            unlisted.push(name);
        }
    }
    unlisted.sort();
    if let Some(file) = unlisted.first() {
        return Err(integrity(dir, file, "not listed in SHA256SUMS (not saved with the checkpoint)"));
    }
    Ok(Some(sums))
}

/// The bytes of `file` of the checkpoint in `dir` (a resolved one), checked against its
/// SHA256SUMS when it has one: read once, and what is checked is what the caller parses.
/// `None` when `optional` and the file is neither there nor listed.
fn read_checked(dir: &Path, file: &'static str, optional: bool) -> Result<Option<Vec<u8>>, CheckpointError> {
    let sums = checked_sums(dir)?;
    let listed = sums.as_ref().and_then(|s| s.iter().find(|(f, _)| f == file));
    let bytes = match fs::read(dir.join(file)) {
        Ok(bytes) => bytes,
        Err(e) if optional && listed.is_none() && e.kind() == io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(file_err(dir, file, e)),
    };
    match (&sums, listed) {
        (None, _) => {}
        (Some(_), None) => {
            return Err(integrity(dir, file, "not listed in SHA256SUMS (not saved with the checkpoint)"))
        }
        (Some(_), Some((_, hex))) if sha256_hex(&bytes) != *hex => {
            let n = bytes.len();
            let why = format!("does not match its SHA-256 in SHA256SUMS (truncated or altered; {n} bytes)");
            return Err(integrity(dir, file, why));
        }
        (Some(_), Some(_)) => {}
    }
    Ok(Some(bytes))
}

fn read_json<T: serde::de::DeserializeOwned>(dir: &Path, file: &'static str) -> Result<T, CheckpointError> {
    let dir = resolve(dir)?;
    let bytes = read_checked(&dir, file, false)?.unwrap_or_default();
    serde_json::from_slice(&bytes).map_err(|e| file_err(&dir, file, format!("cannot parse: {e}")))
}

fn read_safetensors(
    dir: &Path,
    file: &'static str,
    bytes: &[u8],
) -> Result<HashMap<String, Tensor>, CheckpointError> {
    candle_core::safetensors::load_buffer(bytes, &Device::Cpu).map_err(|e| file_err(dir, file, e))
}

/// The model config saved with the checkpoint (`config.json`).
pub fn read_config<C: serde::de::DeserializeOwned>(dir: &Path) -> Result<C, CheckpointError> {
    read_json(dir, CONFIG_FILE)
}

/// The run position saved with the checkpoint (`state.json`).
pub fn read_meta(dir: &Path) -> Result<CheckpointMeta, CheckpointError> {
    read_json(dir, META_FILE)
}

/// Fills every variable of `varmap` (which the caller has built with the model) from
/// `model.safetensors`. A variable without a tensor, a tensor without a variable, and a shape or
/// dtype mismatch are errors naming the tensor; unlike `VarMap::load`, everything is checked
/// before the first variable is set, so a failed load changes nothing.
pub fn load_weights(dir: &Path, varmap: &candle_nn::VarMap) -> Result<(), CheckpointError> {
    load_weights_from(dir, MODEL_FILE, varmap)
}

/// [`load_weights`] from another weight file of the checkpoint (`student.safetensors`).
pub fn load_weights_from(
    dir: &Path,
    file: &'static str,
    varmap: &candle_nn::VarMap,
) -> Result<(), CheckpointError> {
    let dir = &resolve(dir)?;
    let bytes = read_checked(dir, file, false)?.unwrap_or_default();
    let tensors = read_safetensors(dir, file, &bytes)?;
    let data = varmap.data().lock().expect("VarMap lock poisoned");
    let wanted = data.iter().map(|(k, v)| (k.as_str(), (v.dims(), v.dtype())));
    check_tensors(&tensors, wanted).map_err(|problem| CheckpointError::Tensor {
        dir: dir.to_path_buf(),
        file,
        problem,
    })?;
    for (name, var) in data.iter() {
        let t = tensors[name].to_device(var.device()).map_err(|e| file_err(dir, file, e))?;
        var.set(&t).map_err(|e| CheckpointError::Tensor {
            dir: dir.to_path_buf(),
            file,
            problem: TensorProblem::invalid(name, e),
        })?;
    }
    Ok(())
}

/// Restores `optimizer` from `optimizer.safetensors`; `Ok(false)` (and `optimizer` untouched)
/// when the checkpoint has no optimizer file.
pub fn load_optimizer(dir: &Path, optimizer: &mut AdamW) -> Result<bool, CheckpointError> {
    let dir = &resolve(dir)?;
    let Some(bytes) = read_checked(dir, OPTIMIZER_FILE, true)? else { return Ok(false) };
    let tensors = read_safetensors(dir, OPTIMIZER_FILE, &bytes)?;
    optimizer.load_state(&tensors).map_err(|e| match e {
        CheckpointError::State(problem) => {
            CheckpointError::Tensor { dir: dir.to_path_buf(), file: OPTIMIZER_FILE, problem }
        }
        other => other,
    })?;
    Ok(true)
}

#[cfg(test)]
#[path = "checkpoint_tests.rs"]
mod tests;
