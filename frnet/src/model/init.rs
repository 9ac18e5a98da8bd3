//! Deterministic initialisation (design §3.5): candle's CPU initialisers draw from an unseeded
//! thread RNG, so every variable is re-drawn here from a ChaCha8 stream keyed by the seed and
//! the variable's name — the same seed gives the same weights whatever the build order.
//!
//! Rules, from the library defaults the authors inherit:
//! - BN: weight 1, bias 0, running mean 0, running var 1.
//! - Classifiers (`conv_seg` of both head types): N(0, 0.01), bias 0 (mmdet3d decode_head).
//! - The two 2D head-fusion convs (mmcv ConvModule): Kaiming normal, fan_out, ReLU gain.
//! - Every other conv / linear: PyTorch's default, weight and bias U(−1/√fan_in, 1/√fan_in).

use std::collections::HashMap;

use candle_core::{Result, Tensor};
use candle_nn::VarMap;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal, Uniform};

/// How one variable is drawn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum InitRule {
    Const(f32),
    Normal(f32),
    Uniform(f32),
}

/// The rule for `name` with `shape`, given every variable's shape (to find a bias's weight and
/// tell BN parameters from layer parameters).
pub fn rule_for(name: &str, shape: &[usize], shapes: &HashMap<String, Vec<usize>>) -> InitRule {
    let (prefix, leaf) = name.rsplit_once('.').unwrap_or(("", name));
    let is_bn = shapes.contains_key(&format!("{prefix}.running_mean"));
    let classifier = prefix.ends_with("conv_seg");
    match leaf {
        "running_mean" => InitRule::Const(0.0),
        "running_var" => InitRule::Const(1.0),
        "weight" if is_bn => InitRule::Const(1.0),
        "bias" if is_bn || classifier => InitRule::Const(0.0),
        "weight" if classifier => InitRule::Normal(0.01),
        "weight" if prefix.contains("fuse_layers.") && shape.len() == 4 => {
            let fan_out = shape[0] * shape[2] * shape[3];
            InitRule::Normal((2.0 / fan_out as f32).sqrt())
        }
        _ => {
            let weight =
                if leaf == "bias" { shapes.get(&format!("{prefix}.weight")) } else { Some(&shape.to_vec()) };
            let fan_in: usize = weight.map(|w| w[1..].iter().product()).unwrap_or(1);
            InitRule::Uniform(1.0 / (fan_in.max(1) as f32).sqrt())
        }
    }
}

/// Stable 64-bit FNV-1a of a name, so streams do not depend on `std`'s hasher.
fn name_hash(name: &str) -> u64 {
    name.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| (h ^ b as u64).wrapping_mul(0x0100_0000_01b3))
}

/// Re-draws every variable of `varmap` by [`rule_for`] from `seed`.
pub fn initialise(varmap: &VarMap, seed: u64) -> Result<()> {
    let data = varmap.data().lock().unwrap();
    let shapes: HashMap<String, Vec<usize>> =
        data.iter().map(|(k, v)| (k.clone(), v.dims().to_vec())).collect();
    for (name, var) in data.iter() {
        let shape = var.dims().to_vec();
        let n: usize = shape.iter().product();
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ name_hash(name));
        let values: Vec<f32> = match rule_for(name, &shape, &shapes) {
            InitRule::Const(c) => vec![c; n],
            InitRule::Normal(std) => {
                let d = Normal::new(0.0, std).map_err(candle_core::Error::wrap)?;
                (0..n).map(|_| d.sample(&mut rng)).collect()
            }
            InitRule::Uniform(b) => {
                let d = Uniform::new_inclusive(-b, b).map_err(candle_core::Error::wrap)?;
                (0..n).map(|_| d.sample(&mut rng)).collect()
            }
        };
        let t = Tensor::from_vec(values, shape, var.device())?.to_dtype(var.dtype())?;
        var.set(&t)?;
    }
    Ok(())
}
