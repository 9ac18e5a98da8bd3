//! The expected wall time of the pending cells, printed before a grid runs: per-step and
//! per-validation-scan times measured on the project's 2-core machine (AMD EPYC, AVX2 only;
//! `experiments run` logs, 2026-12-17), a burn-in counted once per split and seed as it is
//! trained, and the synthetic data written at 40 ms a scan. A guide, not a promise: the
//! AVX-512 host is faster, a loaded machine slower; the step bars show the real rate.

use std::collections::HashSet;

use super::exec::CellPlan;

/// Seconds per supervised step, per mean-teacher step and per validation scan.
struct Cost {
    sup: f64,
    teacher: f64,
    val_scan: f64,
}

/// Measured at the CPU scale's point counts (10 000–20 000 per training scan); `None` for a
/// preset nobody has timed on 2 cores at that scale.
fn cost(preset: &str) -> Option<Cost> {
    match preset {
        "frnet-cpu" => Some(Cost { sup: 0.6, teacher: 2.4, val_scan: 0.5 }),
        "range-view-cpu" => Some(Cost { sup: 0.5, teacher: 2.0, val_scan: 0.5 }),
        "frnet-tiny" => Some(Cost { sup: 0.05, teacher: 0.2, val_scan: 0.05 }),
        _ => None,
    }
}

/// Seconds for `pending` (with synthetic data still to write when `fresh_data`), or `None`
/// when a cell's preset has no measured cost.
pub fn expected_seconds(pending: &[CellPlan], fresh_data: bool) -> Option<f64> {
    let mut total = 0.0;
    let mut burn_ins = HashSet::new();
    let mut datasets = HashSet::new();
    for run in pending {
        let cfg = &run.cell.cfg.run;
        let semi = cfg.semi.clone().unwrap_or_default();
        let c = cost(&cfg.model.preset)?;
        let val_scans = cfg.dataset.max_val_scans.unwrap_or(40) as f64;
        // `val_every = 0` validates once, at the end; each `[extra_eval]` (a `[robustness]`
        // table's evaluations included) scores the validation scans once more after training.
        let vals = |steps: u64| match cfg.train.val_every {
            0 => 1.0,
            every => (steps / every).max(1) as f64,
        };
        let extra = run.cell.cfg.extra_eval.len() as f64;
        let per_step = if semi.mixer == semi::MixerKind::None { c.sup } else { c.teacher };
        let rest = cfg.train.steps.saturating_sub(semi.burn_in);
        total += rest as f64 * per_step * cfg.train.batch_size as f64
            + (vals(rest) + extra) * val_scans * c.val_scan;
        let key = (semi.fraction.to_bits(), semi.split_seed, run.seed, semi.burn_in);
        if semi.burn_in > 0 && burn_ins.insert(key) {
            total += semi.burn_in as f64 * c.sup * cfg.train.batch_size as f64 + val_scans * c.val_scan;
        }
        let d = &cfg.dataset;
        if fresh_data && d.synthetic.is_some() && datasets.insert((d.sequences, d.scans_per_sequence)) {
            total += (d.sequences.unwrap_or(11) * d.scans_per_sequence.unwrap_or(40)) as f64 * 0.04;
        }
    }
    Some(total)
}

/// `about 23 min` / `about 1.5 h`.
pub fn human(seconds: f64) -> String {
    if seconds < 90.0 {
        format!("about {seconds:.0} s")
    } else if seconds < 5400.0 {
        format!("about {:.0} min", seconds / 60.0)
    } else {
        format!("about {:.1} h", seconds / 3600.0)
    }
}
