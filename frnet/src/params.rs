//! Parameter counts per block (design §8): weights, biases and BN affine parameters; BN running
//! statistics are buffers, not parameters, and are not counted.

use std::collections::BTreeMap;

use candle_nn::VarMap;
use serde::Serialize;

/// Parameters per block, in the order of design §8's table, and the total.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ParamReport {
    pub blocks: Vec<(String, usize)>,
    pub total: usize,
}

/// Whether a VarMap variable is a trainable parameter (not a BN running statistic).
pub fn is_parameter(name: &str) -> bool {
    !(name.ends_with(".running_mean") || name.ends_with(".running_var"))
}

/// The block a variable belongs to: `voxel_encoder`, `backbone.<module>`, `decode_head`,
/// `auxiliary_head`.
fn block_of(name: &str) -> String {
    let mut parts = name.split('.');
    let first = parts.next().unwrap_or("");
    match first {
        "backbone" => format!("backbone.{}", parts.next().unwrap_or("")),
        _ => first.to_string(),
    }
}

/// Design §8's row order; blocks not listed (none today) follow alphabetically.
pub const BLOCK_ORDER: [&str; 12] = [
    "voxel_encoder",
    "backbone.stem",
    "backbone.point_stem",
    "backbone.fusion_stem",
    "backbone.res_layers",
    "backbone.point_fusion_layers",
    "backbone.pixel_fusion_layers",
    "backbone.attention_layers",
    "backbone.fuse_layers",
    "backbone.point_fuse_layers",
    "decode_head",
    "auxiliary_head",
];

pub fn count_parameters(varmap: &VarMap) -> ParamReport {
    let mut per: BTreeMap<String, usize> = BTreeMap::new();
    for (name, var) in varmap.data().lock().unwrap().iter() {
        if is_parameter(name) {
            *per.entry(block_of(name)).or_default() += var.elem_count();
        }
    }
    let total = per.values().sum();
    let mut blocks: Vec<(String, usize)> =
        BLOCK_ORDER.iter().filter_map(|b| per.remove(*b).map(|n| (b.to_string(), n))).collect();
    blocks.extend(per);
    ParamReport { blocks, total }
}
