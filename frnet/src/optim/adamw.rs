//! Decoupled AdamW (Loshchilov & Hutter), the optimiser of FRNet (design §7: lr 0.01, betas
//! (0.9, 0.999), eps 1e-6, weight decay 0.01, no parameter-wise rules), written here rather than
//! taken from candle_nn because its moments must be saved with a checkpoint.
//!
//! The update is `torch.optim.AdamW`'s single-tensor kernel (amsgrad off, not maximising), with
//! a per-parameter step count as PyTorch keeps one:
//!
//! ```text
//! t += 1
//! p *= 1 - lr * wd
//! m += (1 - b1) * (g - m)                 # torch: exp_avg.lerp_(grad, 1 - beta1)
//! v  = b2 * v + (1 - b2) * g * g
//! p -= lr / (1 - b1^t) * m / (sqrt(v) / sqrt(1 - b2^t) + eps)
//! ```
//!
//! Element math is f32 (the parameters' type); the bias corrections and step size are f64
//! scalars. On the CPU (f32 parameters) the moments live in host vectors and one fused pass per
//! parameter updates parameter and moments in place, in parallel over parameters and over
//! fixed 64 Ki-element chunks; other devices or dtypes use candle tensor ops.

use std::collections::HashMap;
use std::sync::Mutex;

use candle_core::backprop::GradStore;
use candle_core::{CpuStorage, DType, Device, InplaceOp2, Layout, Tensor, Var};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::{check, ConfigError};
use crate::checkpoint::{CheckpointError, TensorProblem};

/// Elements per parallel task of the fused CPU update.
const CHUNK: usize = 1 << 16;

/// AdamW hyper-parameters; `Default` is the authors' (design §7).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AdamWConfig {
    /// Base learning rate (F: configs/_base_/schedules/onecycle-50k.py, `lr=0.01`); a schedule
    /// passes its own value to every [`AdamW::step`].
    pub lr: f64,
    /// First-moment decay (same file, `betas=(0.9, 0.999)`).
    pub beta1: f64,
    /// Second-moment decay (same file, `betas=(0.9, 0.999)`).
    pub beta2: f64,
    /// Denominator term (same file, `eps=1e-6`; PyTorch's default would be 1e-8).
    pub eps: f64,
    /// Decoupled weight decay, applied to every parameter, BN and biases too (same file,
    /// `weight_decay=0.01`, no `paramwise_cfg`).
    pub weight_decay: f64,
}

impl Default for AdamWConfig {
    fn default() -> Self {
        Self { lr: 0.01, beta1: 0.9, beta2: 0.999, eps: 1e-6, weight_decay: 0.01 }
    }
}

impl AdamWConfig {
    /// Checks every field (PyTorch's own checks, plus finiteness), naming the bad one.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let unit = |v: f64| (0.0..1.0).contains(&v);
        check("adamw.lr", self.lr, |v| v >= 0.0, "needs a finite learning rate >= 0")?;
        check("adamw.beta1", self.beta1, unit, "needs 0 <= beta1 < 1")?;
        check("adamw.beta2", self.beta2, unit, "needs 0 <= beta2 < 1")?;
        check("adamw.eps", self.eps, |v| v >= 0.0, "needs a finite eps >= 0")?;
        check("adamw.weight_decay", self.weight_decay, |v| v >= 0.0, "needs a finite weight decay >= 0")
    }
}

/// The moments of one parameter.
enum Moments {
    /// CPU f32 parameter: host vectors, updated in place by the fused kernel.
    Host { m: Vec<f32>, v: Vec<f32> },
    /// Any other device or dtype: tensors of the parameter's shape, dtype and device.
    Tensor { m: Tensor, v: Tensor },
}

struct ParamState {
    /// Steps in which this parameter had a gradient (PyTorch's `state['step']`).
    step: u64,
    moments: Moments,
}

/// Decoupled AdamW exactly as `torch.optim.AdamW` (amsgrad off). Parameters without a gradient
/// in a step are skipped entirely: no decay, moments and step count untouched, as PyTorch.
pub struct AdamW {
    cfg: AdamWConfig,
    params: Vec<(String, Var)>,
    states: Vec<ParamState>,
    step: u64,
}

impl AdamW {
    /// Trainable = every var of `varmap` whose name does not end in `running_mean` /
    /// `running_var` (BatchNorm running statistics live in the VarMap too but are not
    /// parameters). Sorted by name for determinism. Moments start at zero. Fails on an invalid
    /// config.
    pub fn new(varmap: &candle_nn::VarMap, cfg: AdamWConfig) -> candle_core::Result<Self> {
        Self::build(varmap, cfg, false)
    }

    /// `new`, optionally forcing the tensor-op path on the CPU too (tests and the timing).
    pub(crate) fn build(
        varmap: &candle_nn::VarMap,
        cfg: AdamWConfig,
        tensor_ops: bool,
    ) -> candle_core::Result<Self> {
        cfg.validate().map_err(|e| candle_core::Error::Msg(e.to_string()))?;
        let mut params: Vec<(String, Var)> = {
            let data = varmap.data().lock().expect("VarMap lock poisoned");
            data.iter()
                .filter(|(name, _)| !(name.ends_with("running_mean") || name.ends_with("running_var")))
                .map(|(name, var)| (name.clone(), var.clone()))
                .collect()
        };
        params.sort_by(|a, b| a.0.cmp(&b.0));
        let states = params
            .iter()
            .map(|(_, p)| {
                let moments = if p.device().is_cpu() && p.dtype() == DType::F32 && !tensor_ops {
                    Moments::Host { m: vec![0.0; p.elem_count()], v: vec![0.0; p.elem_count()] }
                } else {
                    Moments::Tensor { m: p.zeros_like()?, v: p.zeros_like()? }
                };
                Ok(ParamState { step: 0, moments })
            })
            .collect::<candle_core::Result<_>>()?;
        Ok(Self { cfg, params, states, step: 0 })
    }

    /// One update with learning rate `lr` (the schedule's value for this step; `cfg.lr` is only
    /// the default). Parameters without a gradient in `grads` are skipped.
    pub fn step(&mut self, grads: &GradStore, lr: f64) -> candle_core::Result<()> {
        if !(lr.is_finite() && lr >= 0.0) {
            candle_core::bail!("adamw: learning rate {lr} is not a finite value >= 0");
        }
        // Check every gradient first, so a bad one leaves all parameters untouched.
        for (name, p) in &self.params {
            if let Some(g) = grads.get(p.as_tensor()) {
                if g.dims() != p.dims() || g.dtype() != p.dtype() {
                    let (gd, pd) = (g.dtype().as_str(), p.dtype().as_str());
                    candle_core::bail!(
                        "adamw: gradient of {name} is {gd} {:?}, the parameter {pd} {:?}",
                        g.dims(),
                        p.dims()
                    );
                }
            }
        }
        let cfg = self.cfg;
        self.params.par_iter().zip(self.states.par_iter_mut()).try_for_each(|((_, p), state)| {
            let Some(g) = grads.get(p.as_tensor()) else { return Ok(()) };
            state.step += 1;
            let c = Coeffs::new(&cfg, lr, state.step);
            match &mut state.moments {
                Moments::Host { m, v } => {
                    let g = g.contiguous()?;
                    let op = FusedStep { m: Mutex::new(m), v: Mutex::new(v), c };
                    p.as_tensor().inplace_op2(&g, &op)
                }
                Moments::Tensor { m, v } => {
                    let m_new = (&*m + (g - &*m)?.affine(1.0 - c.beta1, 0.0)?)?;
                    let v_new = (v.affine(c.beta2, 0.0)? + g.sqr()?.affine(1.0 - c.beta2, 0.0)?)?;
                    let denom = v_new.sqrt()?.affine(1.0 / c.bc2_sqrt, c.eps)?;
                    let update = (&m_new / denom)?.affine(c.step_size, 0.0)?;
                    p.set(&(p.affine(c.decay, 0.0)? - update)?)?;
                    (*m, *v) = (m_new, v_new);
                    Ok(())
                }
            }
        })?;
        self.step += 1;
        Ok(())
    }

    /// Calls of [`step`](Self::step) so far (restored by [`load_state`](Self::load_state)).
    pub fn step_count(&self) -> u64 {
        self.step
    }

    pub fn config(&self) -> &AdamWConfig {
        &self.cfg
    }

    /// The trained parameters, sorted by name.
    pub fn params(&self) -> &[(String, Var)] {
        &self.params
    }

    /// The optimiser state as named CPU tensors, for safetensors: `exp_avg.<param>` and
    /// `exp_avg_sq.<param>` (the parameter's shape and dtype), `step.<param>` (that parameter's
    /// own step count, PyTorch's `state['step']`) and `step` (calls of `step`). Step counts are
    /// 1-element `i64` tensors, exact far beyond any run length.
    pub fn state_tensors(&self) -> candle_core::Result<HashMap<String, Tensor>> {
        let cpu = Device::Cpu;
        let mut out = HashMap::with_capacity(3 * self.params.len() + 1);
        for ((name, p), state) in self.params.iter().zip(&self.states) {
            let (m, v) = match &state.moments {
                Moments::Host { m, v } => {
                    (Tensor::from_slice(m, p.shape(), &cpu)?, Tensor::from_slice(v, p.shape(), &cpu)?)
                }
                Moments::Tensor { m, v } => (m.to_device(&cpu)?, v.to_device(&cpu)?),
            };
            out.insert(format!("exp_avg.{name}"), m);
            out.insert(format!("exp_avg_sq.{name}"), v);
            out.insert(format!("step.{name}"), step_tensor(state.step)?);
        }
        out.insert("step".to_string(), step_tensor(self.step)?);
        Ok(out)
    }

    /// Restores the state written by [`state_tensors`](Self::state_tensors). Every parameter
    /// must have its three tensors with the right shape and dtype, `step` must be there, and no
    /// other tensor may be; errors name the first offending tensor (by name) and nothing is
    /// changed unless everything checks.
    pub fn load_state(&mut self, tensors: &HashMap<String, Tensor>) -> Result<(), CheckpointError> {
        let step_shape = [1usize];
        let mut expected: Vec<(String, &[usize], DType)> = Vec::with_capacity(3 * self.params.len() + 1);
        for (name, p) in &self.params {
            expected.push((format!("exp_avg.{name}"), p.dims(), p.dtype()));
            expected.push((format!("exp_avg_sq.{name}"), p.dims(), p.dtype()));
            expected.push((format!("step.{name}"), &step_shape, DType::I64));
        }
        expected.push(("step".to_string(), &step_shape, DType::I64));
        let wanted = expected.iter().map(|(n, s, d)| (n.as_str(), (*s, *d)));
        crate::checkpoint::check_tensors(tensors, wanted).map_err(CheckpointError::State)?;

        let (states, step) = self.states_from(tensors).map_err(CheckpointError::State)?;
        self.states = states;
        self.step = step;
        Ok(())
    }

    /// The per-parameter states and the step count held by checked `tensors`.
    fn states_from(
        &self,
        tensors: &HashMap<String, Tensor>,
    ) -> Result<(Vec<ParamState>, u64), TensorProblem> {
        let read_step = |name: &str| -> Result<u64, TensorProblem> {
            let n = tensors[name].to_vec1::<i64>().map_err(|e| TensorProblem::invalid(name, e))?[0];
            u64::try_from(n).map_err(|_| TensorProblem::invalid(name, format!("negative step count {n}")))
        };
        let mut states = Vec::with_capacity(self.params.len());
        for ((name, p), old) in self.params.iter().zip(&self.states) {
            let (mn, vn) = (format!("exp_avg.{name}"), format!("exp_avg_sq.{name}"));
            let moments = match old.moments {
                Moments::Host { .. } => {
                    let host = |n: &str| {
                        tensors[n]
                            .flatten_all()
                            .and_then(|t| t.to_vec1::<f32>())
                            .map_err(|e| TensorProblem::invalid(n, e))
                    };
                    Moments::Host { m: host(&mn)?, v: host(&vn)? }
                }
                Moments::Tensor { .. } => {
                    // A copy, so the optimiser never shares storage with the caller's map.
                    let dev = |n: &str| {
                        let t = tensors[n].to_device(p.device()).and_then(|t| t.copy());
                        t.map_err(|e| TensorProblem::invalid(n, e))
                    };
                    Moments::Tensor { m: dev(&mn)?, v: dev(&vn)? }
                }
            };
            let step = read_step(&format!("step.{name}"))?;
            states.push(ParamState { step, moments });
        }
        Ok((states, read_step("step")?))
    }
}

fn step_tensor(step: u64) -> candle_core::Result<Tensor> {
    Tensor::new(&[step as i64], &Device::Cpu)
}

/// The scalars of one parameter's update, in f64.
#[derive(Debug, Clone, Copy)]
struct Coeffs {
    /// `1 - lr * wd`.
    decay: f64,
    beta1: f64,
    beta2: f64,
    /// `lr / (1 - beta1^t)`.
    step_size: f64,
    /// `sqrt(1 - beta2^t)`.
    bc2_sqrt: f64,
    eps: f64,
}

impl Coeffs {
    fn new(cfg: &AdamWConfig, lr: f64, t: u64) -> Self {
        let t = t as f64;
        Self {
            decay: 1.0 - lr * cfg.weight_decay,
            beta1: cfg.beta1,
            beta2: cfg.beta2,
            step_size: lr / (1.0 - cfg.beta1.powf(t)),
            bc2_sqrt: (1.0 - cfg.beta2.powf(t)).sqrt(),
            eps: cfg.eps,
        }
    }
}

/// The fused CPU update of one f32 parameter (the in-place destination) from its gradient,
/// with the moments borrowed from the optimiser.
struct FusedStep<'a> {
    m: Mutex<&'a mut Vec<f32>>,
    v: Mutex<&'a mut Vec<f32>>,
    c: Coeffs,
}

impl InplaceOp2 for FusedStep<'_> {
    fn name(&self) -> &'static str {
        "adamw-fused-step"
    }

    fn cpu_fwd(
        &self,
        s1: &mut CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<()> {
        let (CpuStorage::F32(p), CpuStorage::F32(g)) = (s1, s2) else {
            candle_core::bail!("adamw: the fused step needs f32 parameter and gradient")
        };
        let (Some((p0, p1)), Some((g0, g1))) = (l1.contiguous_offsets(), l2.contiguous_offsets()) else {
            candle_core::bail!("adamw: the fused step needs contiguous parameter and gradient")
        };
        let (mut m, mut v) = (self.m.lock().expect("moment lock"), self.v.lock().expect("moment lock"));
        let (p, g) = (&mut p[p0..p1], &g[g0..g1]);
        if g.len() != p.len() || m.len() != p.len() || v.len() != p.len() {
            candle_core::bail!("adamw: fused step length mismatch");
        }
        fused_update(p, g, &mut m[..], &mut v[..], &self.c);
        Ok(())
    }
}

/// [`Coeffs`] rounded to f32 once per parameter, as the element math uses them.
#[derive(Clone, Copy)]
struct ElemCoeffs {
    decay: f32,
    w1: f32,
    b2: f32,
    w2: f32,
    step_size: f32,
    bc2_sqrt: f32,
    eps: f32,
}

/// `p, m, v <- AdamW(p, g, m, v)` element by element in f32, as PyTorch's kernel orders it;
/// in parallel over fixed chunks above [`CHUNK`] elements.
fn fused_update(p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32], c: &Coeffs) {
    let k = ElemCoeffs {
        decay: c.decay as f32,
        w1: (1.0 - c.beta1) as f32,
        b2: c.beta2 as f32,
        w2: (1.0 - c.beta2) as f32,
        step_size: c.step_size as f32,
        bc2_sqrt: c.bc2_sqrt as f32,
        eps: c.eps as f32,
    };
    if p.len() <= CHUNK {
        update_chunk(p, g, m, v, k);
    } else {
        p.par_chunks_mut(CHUNK)
            .zip(g.par_chunks(CHUNK))
            .zip(m.par_chunks_mut(CHUNK))
            .zip(v.par_chunks_mut(CHUNK))
            .for_each(|(((p, g), m), v)| update_chunk(p, g, m, v, k));
    }
}

fn update_chunk(p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32], k: ElemCoeffs) {
    for (((p, &g), m), v) in p.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut()) {
        let decayed = *p * k.decay;
        *m += k.w1 * (g - *m);
        *v = *v * k.b2 + k.w2 * g * g;
        let denom = v.sqrt() / k.bc2_sqrt + k.eps;
        *p = decayed - k.step_size * (*m / denom);
    }
}

#[cfg(test)]
#[path = "adamw_tests.rs"]
mod tests;
