//! `experiments params --model PRESET`: parameters per block (design §8) and the analytic
//! forward compute (design §9) of a model preset at its grid.

use std::collections::BTreeMap;

use anyhow::{Context, Result};
use candle_core::Device;
use clap::ValueEnum;
use frnet::bench::build_model;
use frnet::data::DatasetKind;
use frnet::model::flops::forward_macs;
use frnet::model::memory::{gib, train_step_peak_bytes, MemoryEstimate};
use frnet::model::ModelConfig;
use frnet::params::count_parameters;
use frnet::train::memory_check::StepMemory;
use serde_json::json;

/// The benchmark a preset is built for: its grid, FOV and class count.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum Dataset {
    Semantickitti,
    Scribblekitti,
    Semanticposs,
    Nuscenes,
}

impl Dataset {
    pub fn kind(self) -> DatasetKind {
        match self {
            Dataset::Semantickitti => DatasetKind::SemanticKitti,
            Dataset::Scribblekitti => DatasetKind::ScribbleKitti,
            Dataset::Semanticposs => DatasetKind::SemanticPoss,
            Dataset::Nuscenes => DatasetKind::NuScenes,
        }
    }
}

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Model preset: frnet, fast-frnet, frnet-cpu, frnet-tiny, range-view, range-view-cpu.
    #[arg(long)]
    model: String,
    /// Benchmark the preset is configured for (grid, FOV, classes).
    #[arg(long, value_enum, default_value = "semantickitti")]
    dataset: Dataset,
    /// Points per scan for the point-wise part of the compute.
    #[arg(long, default_value_t = 120_000)]
    points: usize,
    /// Scans per training step, for the train-step memory estimate.
    #[arg(long, default_value_t = 1)]
    batch: usize,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    json: bool,
}

/// The preset `name` for `kind`, or an error listing the known names.
pub fn preset(name: &str, kind: DatasetKind) -> Result<ModelConfig> {
    ModelConfig::preset(name, kind).with_context(|| {
        format!("--model {name}: unknown model preset (one of {})", ModelConfig::PRESETS.join(", "))
    })
}

pub fn run(args: Args) -> Result<()> {
    let kind = args.dataset.kind();
    let cfg = preset(&args.model, kind)?;
    let (varmap, _model) =
        build_model(&cfg, 0, &Device::Cpu).with_context(|| format!("building {}", args.model))?;
    let params = count_parameters(&varmap);
    let macs = forward_macs(&cfg, args.points);
    let memory = train_step_peak_bytes(&cfg, args.batch.max(1), args.points);
    let gmac = |block: &str| macs.block(block) as f64 / 1e9;
    if args.json {
        let blocks: BTreeMap<&str, usize> = params.blocks.iter().map(|(b, n)| (b.as_str(), *n)).collect();
        let blocks_gmac: BTreeMap<&str, f64> =
            macs.per_block.iter().map(|(b, _)| (b.as_str(), gmac(b))).collect();
        let v = json!({
            "model": args.model,
            "dataset": kind.name(),
            "grid": [cfg.grid.height, cfg.grid.width],
            "num_classes": cfg.num_classes,
            "total": params.total,
            "blocks": blocks,
            "points": args.points,
            "forward_gmac": macs.gmac(),
            "forward_gflop": macs.gflop(),
            "forward_gmac_2d": macs.two_d as f64 / 1e9,
            "forward_gmac_points": macs.points as f64 / 1e9,
            "mac_per_point": macs.per_point,
            "blocks_gmac": blocks_gmac,
            "train_step_memory": memory,
            "train_step_peak_gib": memory.total_gib(),
        });
        println!("{v}");
        return Ok(());
    }
    println!(
        "{} on {} ({}x{} grid, {} logits), forward compute at {} points",
        args.model,
        kind.name(),
        cfg.grid.height,
        cfg.grid.width,
        cfg.num_classes,
        thousands(args.points as u64)
    );
    println!("{:<30} {:>12} {:>10}", "block", "parameters", "GMAC");
    for (block, n) in &params.blocks {
        println!("{block:<30} {:>12} {:>10.2}", thousands(*n as u64), gmac(block));
    }
    println!("{:<30} {:>12} {:>10.2}", "total", thousands(params.total as u64), macs.gmac());
    println!(
        "forward: {:.1} GFLOP (2D {:.1} GMAC + points {:.1} GMAC = {} MAC/point; convs and linears only)",
        macs.gflop(),
        macs.two_d as f64 / 1e9,
        macs.points as f64 / 1e9,
        thousands(macs.per_point)
    );
    println!("train step, {} scan(s): {} (frnet::model::memory)", args.batch.max(1), memory_parts(&memory));
    Ok(())
}

/// `about 8.7 GiB: weights, gradients and AdamW 0.15, activations 2D 1.26 + points 3.77, …`.
pub fn memory_parts(e: &MemoryEstimate) -> String {
    let weights = e.params_bytes + e.grads_bytes + e.optimizer_bytes;
    format!(
        "about {:.1} GiB: weights, gradients and AdamW {:.2}, activations 2D {:.2} + points {:.2}, \
         backward {:.2}, batch data {:.2}, process {:.2}",
        e.total_gib(),
        gib(weights),
        gib(e.activations_2d_bytes),
        gib(e.activations_points_bytes),
        gib(e.backward_bytes),
        gib(e.data_bytes),
        gib(e.base_bytes)
    )
}

/// The `[resolved.memory]` section of `train --dry-run`: the step the memory check weighs.
pub fn memory_section(need: &StepMemory) -> String {
    format!(
        "[resolved.memory]\n# a training step: {}\nbatch = {}\nscans = {}\npoints_per_scan = {}\ntrain_step_peak_gib = {:.2}\n",
        memory_parts(&need.estimate),
        need.batch,
        need.scans,
        need.points,
        need.estimate.total_gib()
    )
}

/// `10029572` → `10,029,572`.
pub fn thousands(n: u64) -> String {
    let digits = n.to_string();
    let mut out = String::new();
    for (i, ch) in digits.chars().enumerate() {
        if i > 0 && (digits.len() - i).is_multiple_of(3) {
            out.push(',');
        }
        out.push(ch);
    }
    out
}

#[cfg(test)]
mod tests {
    #[test]
    fn thousands_groups_digits() {
        assert_eq!(super::thousands(0), "0");
        assert_eq!(super::thousands(999), "999");
        assert_eq!(super::thousands(10_029_572), "10,029,572");
    }
}
