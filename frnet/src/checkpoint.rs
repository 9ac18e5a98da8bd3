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
//! ```
//!
//! The safetensors files are plain `safetensors` (readable by Python's `safetensors`, names as
//! the VarMap holds them).

use std::collections::HashMap;
use std::fs;
use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Tensor};
use serde::{Deserialize, Serialize};

use crate::data::io::atomic_write;
use crate::optim::AdamW;

pub const MODEL_FILE: &str = "model.safetensors";
pub const CONFIG_FILE: &str = "config.json";
pub const OPTIMIZER_FILE: &str = "optimizer.safetensors";
pub const META_FILE: &str = "state.json";
pub const STUDENT_FILE: &str = "student.safetensors";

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
/// previous checkpoint intact as `.<name>.old<pid>` beside it.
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
    let parent = dir.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    fs::create_dir_all(parent).map_err(|e| dir_err(dir, "creating the parent directory", e))?;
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
    // Make the renames durable; not every platform can sync a directory, so this is best effort.
    if let Ok(d) = fs::File::open(parent) {
        let _ = d.sync_all();
    }
    Ok(())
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
    write_safetensors(dir, tmp, MODEL_FILE, &weights(varmap))?;
    for (file, vm) in extra {
        write_safetensors(dir, tmp, file, &weights(vm))?;
    }
    write_json(dir, tmp, CONFIG_FILE, config)?;
    if let Some(opt) = optimizer {
        let state = opt.state_tensors().map_err(|e| file_err(dir, OPTIMIZER_FILE, e))?;
        write_safetensors(dir, tmp, OPTIMIZER_FILE, &state)?;
    }
    write_json(dir, tmp, META_FILE, meta)
}

fn write_safetensors(
    dir: &Path,
    tmp: &Path,
    file: &'static str,
    tensors: &HashMap<String, Tensor>,
) -> Result<(), CheckpointError> {
    let path = tmp.join(file);
    let cpu = tensors
        .iter()
        .map(|(k, t)| Ok((k.clone(), t.to_device(&Device::Cpu)?)))
        .collect::<candle_core::Result<HashMap<_, _>>>()
        .map_err(|e| file_err(dir, file, e))?;
    candle_core::safetensors::save(&cpu, &path).map_err(|e| file_err(dir, file, e))?;
    fs::File::open(&path).and_then(|f| f.sync_all()).map_err(|e| file_err(dir, file, e))
}

fn write_json<T: Serialize + ?Sized>(
    dir: &Path,
    tmp: &Path,
    file: &'static str,
    value: &T,
) -> Result<(), CheckpointError> {
    let mut text = serde_json::to_string_pretty(value).map_err(|e| file_err(dir, file, e))?;
    text.push('\n');
    atomic_write(&tmp.join(file), text.as_bytes()).map_err(|e| file_err(dir, file, e))
}

fn require_dir(dir: &Path) -> Result<(), CheckpointError> {
    if dir.is_dir() {
        Ok(())
    } else {
        Err(CheckpointError::NotFound { dir: dir.to_path_buf() })
    }
}

fn read_json<T: serde::de::DeserializeOwned>(dir: &Path, file: &'static str) -> Result<T, CheckpointError> {
    require_dir(dir)?;
    let text = fs::read_to_string(dir.join(file)).map_err(|e| file_err(dir, file, e))?;
    serde_json::from_str(&text).map_err(|e| file_err(dir, file, format!("cannot parse: {e}")))
}

fn read_safetensors(dir: &Path, file: &'static str) -> Result<HashMap<String, Tensor>, CheckpointError> {
    let bytes = fs::read(dir.join(file)).map_err(|e| file_err(dir, file, e))?;
    candle_core::safetensors::load_buffer(&bytes, &Device::Cpu).map_err(|e| file_err(dir, file, e))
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
    require_dir(dir)?;
    let tensors = read_safetensors(dir, file)?;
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
    require_dir(dir)?;
    if !dir.join(OPTIMIZER_FILE).exists() {
        return Ok(false);
    }
    let tensors = read_safetensors(dir, OPTIMIZER_FILE)?;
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
