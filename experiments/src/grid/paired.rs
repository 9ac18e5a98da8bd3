//! Paired comparisons: cells that differ in one axis share their splits and seeds, so the
//! per-seed differences of the table metric are the honest measure of an effect (the seed's
//! own noise cancels). Each cell is compared with its reference along the first row axis
//! (`table.compare`): the mean and sample std of the differences, how many seeds agree in sign,
//! and whether the mean difference exceeds its spread (|mean| > std, with at least 2 seeds).

use super::config::Compare;
use super::summary::{mean_std, CellInfo, Summary};

/// One cell against its reference.
#[derive(Debug, Clone, PartialEq)]
pub struct Paired {
    /// Index (into `Summary::cells`) of the reference cell.
    pub reference: usize,
    /// (seed, cell − reference) for every seed both have, as fractions.
    pub diffs: Vec<(u64, f64)>,
}

impl Paired {
    pub fn mean_std(&self) -> Option<(f64, Option<f64>)> {
        mean_std(&self.diffs.iter().map(|d| d.1).collect::<Vec<_>>())
    }

    /// Seeds whose difference has the sign of the mean.
    pub fn agreeing(&self) -> usize {
        let m = self.mean_std().map_or(0.0, |m| m.0);
        self.diffs.iter().filter(|d| d.1 * m > 0.0).count()
    }

    /// Whether the mean difference exceeds the spread of the differences.
    pub fn exceeds_spread(&self) -> bool {
        matches!(self.mean_std(), Some((m, Some(s))) if m.abs() > s)
    }
}

/// The position in `cell.axes` of the axis named `key` (full path or short name).
fn axis_position(summary: &Summary, key: &str) -> Option<usize> {
    let first = summary.cells.first()?;
    let short = |p: &str| p.rsplit('.').next().unwrap_or(p).to_string();
    first.axes.iter().position(|(p, _)| p == key || short(p) == key)
}

/// Each cell's reference along the first row axis under `compare` (index into
/// `Summary::cells`), in cell order; `None` for a reference itself, or without a row axis.
pub fn references(summary: &Summary, compare: Compare) -> Vec<Option<usize>> {
    let keys: Vec<(String, String)> = summary
        .cells
        .first()
        .map(|c| c.axes.iter().map(|(p, _)| (p.clone(), p.clone())).collect())
        .unwrap_or_default();
    let rows = summary.table.rows.clone().unwrap_or_else(|| summary.table.shape(&keys).0);
    let Some(pos) = rows.first().and_then(|k| axis_position(summary, k)) else {
        return vec![None; summary.cells.len()];
    };
    // The axis's values in the order the cells first show them.
    let mut values: Vec<&serde_json::Value> = Vec::new();
    for c in &summary.cells {
        if let Some((_, v)) = c.axes.get(pos) {
            if !values.contains(&v) {
                values.push(v);
            }
        }
    }
    summary
        .cells
        .iter()
        .map(|cell| {
            let own = &cell.axes.get(pos)?.1;
            let at = values.iter().position(|v| *v == own)?;
            let want = match compare {
                Compare::First if at > 0 => values[0],
                Compare::Previous if at > 0 => values[at - 1],
                _ => return None,
            };
            summary.cells.iter().position(|r| {
                r.axes.iter().enumerate().all(|(i, (p, v))| {
                    let (q, w) = &cell.axes[i];
                    p == q && if i == pos { v == want } else { v == w }
                })
            })
        })
        .collect()
}

/// Every cell's comparison under evaluation `eval` (`main` or an extra one's name; `None` for
/// a reference itself, or with no common seed), in cell order; empty without `table.compare`.
pub fn paired(summary: &Summary, eval: &str) -> Vec<Option<Paired>> {
    let Some(compare) = summary.table.compare else { return Vec::new() };
    let metric = &summary.table.metric;
    let by_seed = |cell: &CellInfo| -> Vec<(u64, f64)> {
        let mut v: Vec<(u64, f64)> = summary
            .records
            .iter()
            .filter(|r| r.cell == cell.name)
            .filter_map(|r| Some((r.seed, r.eval(eval)?.get(metric)?)))
            .collect();
        v.sort_by_key(|x| x.0);
        v
    };
    summary
        .cells
        .iter()
        .zip(references(summary, compare))
        .map(|(cell, reference)| {
            let reference = reference?;
            let theirs = by_seed(&summary.cells[reference]);
            let diffs: Vec<(u64, f64)> = by_seed(cell)
                .into_iter()
                .filter_map(|(s, m)| theirs.iter().find(|t| t.0 == s).map(|t| (s, m - t.1)))
                .collect();
            (!diffs.is_empty()).then_some(Paired { reference, diffs })
        })
        .collect()
}

/// The paired table of evaluation `eval` in Markdown (percentage points), or nothing without
/// `table.compare`.
pub fn paired_md(
    summary: &Summary,
    eval: &str,
    pairs: &[Option<Paired>],
    label: impl Fn(&CellInfo) -> String,
) -> String {
    if pairs.iter().all(Option::is_none) {
        return String::new();
    }
    let against = match summary.table.compare {
        Some(Compare::Previous) => "the previous row",
        _ => "the first row",
    };
    let of = match eval {
        "main" => String::new(),
        e => format!(", evaluation {}", summary.label(e)),
    };
    let mut md = format!(
        "\n## Paired differences against {against} ({}{of}, percentage points)\n\n\
         Per-seed differences on shared splits and seeds: mean ± sample std, the seeds that agree in \
         sign with the mean, and * where |mean| exceeds the std (at least 2 seeds).\n\n\
         | cell | against | Δ (pp) | agree | per seed |\n|---|---|---|---|---|\n",
        summary.table.metric
    );
    for (cell, p) in summary.cells.iter().zip(pairs) {
        let Some(p) = p else { continue };
        let delta = match p.mean_std() {
            Some((m, Some(s))) => format!("{:+.1} ± {:.1}", 100.0 * m, 100.0 * s),
            Some((m, None)) => format!("{:+.1}", 100.0 * m),
            None => "—".into(),
        };
        let mark = if p.exceeds_spread() { " *" } else { "" };
        let seeds: Vec<String> = p.diffs.iter().map(|(s, d)| format!("{s}: {:+.1}", 100.0 * d)).collect();
        md.push_str(&format!(
            "| {} | {} | {delta}{mark} | {}/{} | {} |\n",
            label(cell),
            label(&summary.cells[p.reference]),
            p.agreeing(),
            p.diffs.len(),
            seeds.join(", ")
        ));
    }
    md
}
