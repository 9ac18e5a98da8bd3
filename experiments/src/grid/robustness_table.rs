//! The summary's robustness tables, from result records alone: per row its clean score, each
//! corruption's level-mean score, RR against the row's own clean score and CE against the
//! grid's reference row, seed by seed (Robo3D's formulas, `frnet::eval::robustness`), then
//! mean ± sample std over seeds; and the same numbers as `robustness.csv`.

use frnet::eval::robustness::{corruption_error, resilience_rate};
use mixing::corrupt::{Corruption, Level};

use super::config::Compare;
use super::paired::references;
use super::plan::value_text;
use super::results::ResultRecord;
use super::robustness::{eval_name, RobustnessSpec};
use super::summary::{csv_line, mean_std, metric_label, Summary};

/// One corruption's per-seed values of one cell, in %.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PerCorruption {
    pub miou: Vec<f64>,
    pub rr: Vec<f64>,
    pub ce: Vec<f64>,
}

/// One cell's per-seed robustness scores, in %.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CellScores {
    /// Index into `Summary::cells` of the row CE is measured against (itself for a reference).
    pub reference: usize,
    pub clean: Vec<f64>,
    /// In [`protocol`] order.
    pub per: Vec<PerCorruption>,
    /// Seeds with every corruption scored.
    pub mrr: Vec<f64>,
    pub mce: Vec<f64>,
}

/// The corruptions the summary's evaluations score and their levels, in Robo3D's order.
pub fn protocol(summary: &Summary) -> Vec<(Corruption, Vec<Level>)> {
    let names = summary.eval_names();
    Corruption::ALL
        .into_iter()
        .filter_map(|c| {
            let levels: Vec<Level> =
                Level::ALL.into_iter().filter(|&l| names.contains(&eval_name(c, l))).collect();
            (!levels.is_empty()).then_some((c, levels))
        })
        .collect()
}

/// Every cell's scores, in cell order. CE pairs a seed with the same seed of the reference row
/// (`table.compare`, else the first row), as the paired differences do.
pub fn scores(summary: &Summary, spec: &RobustnessSpec) -> Vec<CellScores> {
    let protocol = protocol(summary);
    let metric = &summary.table.metric;
    let refs = references(summary, summary.table.compare.unwrap_or(Compare::First));
    let get = |r: &ResultRecord, eval: &str| r.eval(eval).and_then(|m| m.get(metric)).map(|v| 100.0 * v);
    let levels_of = |r: &ResultRecord, c: Corruption, ls: &[Level]| -> Option<Vec<f64>> {
        ls.iter().map(|&l| get(r, &eval_name(c, l))).collect()
    };
    let mean = |v: &[f64]| 100.0 * v.iter().sum::<f64>() / v.len() as f64;
    summary
        .cells
        .iter()
        .enumerate()
        .map(|(i, cell)| {
            let reference = refs.get(i).copied().flatten().unwrap_or(i);
            let mut out = CellScores {
                reference,
                per: vec![PerCorruption::default(); protocol.len()],
                ..Default::default()
            };
            let mut recs: Vec<&ResultRecord> =
                summary.records.iter().filter(|r| r.cell == cell.name).collect();
            recs.sort_by_key(|r| r.seed);
            let base_name = &summary.cells[reference].name;
            for rec in recs {
                let Some(clean) = get(rec, &spec.eval) else { continue };
                out.clean.push(clean);
                let base = summary.records.iter().find(|r| r.cell == *base_name && r.seed == rec.seed);
                let (mut rrs, mut ces) = (Vec::new(), Vec::new());
                for ((c, ls), slot) in protocol.iter().zip(&mut out.per) {
                    let Some(m) = levels_of(rec, *c, ls) else { continue };
                    slot.miou.push(m.iter().sum::<f64>() / m.len() as f64);
                    let rr = resilience_rate(&m, clean);
                    slot.rr.push(100.0 * rr);
                    rrs.push(rr);
                    if let Some(b) = base.and_then(|b| levels_of(b, *c, ls)) {
                        let ce = corruption_error(&m, &b);
                        slot.ce.push(100.0 * ce);
                        ces.push(ce);
                    }
                }
                if rrs.len() == protocol.len() {
                    out.mrr.push(mean(&rrs));
                }
                if ces.len() == protocol.len() {
                    out.mce.push(mean(&ces));
                }
            }
            out
        })
        .collect()
}

/// Mean ± sample std of values already in %.
fn show(v: &[f64]) -> String {
    match mean_std(v) {
        None => "—".into(),
        Some((m, None)) => format!("{m:.1}"),
        Some((m, Some(s))) => format!("{m:.1} ± {s:.1}"),
    }
}

/// The robustness section of summary.md; empty when no evaluation is a corruption's.
pub fn robustness_md(summary: &Summary, spec: &RobustnessSpec) -> String {
    let protocol = protocol(summary);
    if protocol.is_empty() {
        return String::new();
    }
    let all = scores(summary, spec);
    let rows: Vec<(usize, &CellScores)> =
        all.iter().enumerate().filter(|(_, s)| !s.clean.is_empty()).collect();
    let mut levels: Vec<Level> = protocol.iter().flat_map(|(_, l)| l.clone()).collect();
    levels.sort();
    levels.dedup();
    let level_names: Vec<&str> = levels.iter().map(|l| l.name()).collect();
    let n = protocol.len();
    let metric = metric_label(&summary.table.metric);
    let clean = summary.label(&spec.eval);
    let mut md = format!(
        "\n## Robustness: Robo3D's corruptions ({metric}, %)\n\n\
         Every validation scan corrupted as Robo3D does ({n} corruption{}, levels {}, seed {}), scored \
         as the clean evaluation `{clean}` is. Per corruption: the mean over its levels; RR = Σ_l mIoU_l / \
         (L · clean), against the row's own clean score; CE = Σ_l (100 − mIoU_l) / Σ_l (100 − mIoU_l of \
         the reference row), against the grid's reference row (table.compare, else the first row), not \
         Robo3D's MinkUNet-18, whose SemanticKITTI-C / nuScenes-C scores mean nothing on other data. \
         Seed by seed, then mean ± sample std over seeds; mRR and mCE average the {n} corruption{} \
         here{}. Per-level scores: `summary.csv` (evaluations `CORRUPTION/LEVEL`).\n",
        if n == 1 { "" } else { "s" },
        level_names.join(", "),
        spec.seed,
        if n == 1 { "" } else { "s" },
        if n == 8 { "" } else { " (Robo3D's average all 8)" },
    );
    let names: Vec<&str> = protocol.iter().map(|(c, _)| c.name()).collect();
    let head = |first: &[&str], last: &[&str]| {
        let cols = [first, &names[..], last].concat();
        format!("| row | {} |\n|---|{}\n", cols.join(" | "), "---|".repeat(cols.len()))
    };
    let label = |i: usize| summary.cell_label(&summary.cells[i]);
    md.push_str(&format!("\n### {metric} (%)\n\n"));
    md.push_str(&head(&["clean"], &[]));
    for (i, s) in &rows {
        let per: Vec<String> = s.per.iter().map(|p| show(&p.miou)).collect();
        md.push_str(&format!("| {} | {} | {} |\n", label(*i), show(&s.clean), per.join(" | ")));
    }
    md.push_str("\n### RR (%): against the row's clean score\n\n");
    md.push_str(&head(&[], &["mRR"]));
    for (i, s) in &rows {
        let per: Vec<String> = s.per.iter().map(|p| show(&p.rr)).collect();
        md.push_str(&format!("| {} | {} | {} |\n", label(*i), per.join(" | "), show(&s.mrr)));
    }
    md.push_str("\n### CE (%): against the reference row, seed by seed\n\n");
    md.push_str(&head(&[], &["mCE", "against"]));
    for (i, s) in &rows {
        let per: Vec<String> = s.per.iter().map(|p| show(&p.ce)).collect();
        md.push_str(&format!(
            "| {} | {} | {} | {} |\n",
            label(*i),
            per.join(" | "),
            show(&s.mce),
            label(s.reference)
        ));
    }
    md
}

/// `robustness.csv`: one row per cell, the numbers of [`robustness_md`] (mean and std in %).
pub fn robustness_csv(summary: &Summary, spec: &RobustnessSpec) -> String {
    let protocol = protocol(summary);
    let keys = summary.axis_keys();
    let mut head: Vec<String> = vec!["cell".into()];
    head.extend(keys.iter().map(|(_, n)| n.clone()));
    head.extend(["n_seeds", "reference"].map(String::from));
    let mut stat = |name: &str| head.extend([format!("{name}_mean_pct"), format!("{name}_std_pct")]);
    stat("clean");
    for (c, _) in &protocol {
        for m in ["miou", "rr", "ce"] {
            stat(&format!("{c}.{m}"));
        }
    }
    stat("mrr");
    stat("mce");
    let mut out = csv_line(&head);
    let cells = &summary.cells;
    for (cell, s) in cells.iter().zip(scores(summary, spec)) {
        let mut row = vec![cell.name.clone()];
        row.extend(cell.axes.iter().map(|(_, v)| value_text(v)));
        row.push(s.clean.len().to_string());
        row.push(cells[s.reference].name.clone());
        let mut put = |v: &[f64]| match mean_std(v) {
            Some((m, sd)) => row.extend([format!("{m:.4}"), sd.map_or(String::new(), |x| format!("{x:.4}"))]),
            None => row.extend([String::new(), String::new()]),
        };
        put(&s.clean);
        for p in &s.per {
            put(&p.miou);
            put(&p.rr);
            put(&p.ce);
        }
        put(&s.mrr);
        put(&s.mce);
        out.push_str(&csv_line(&row));
    }
    out
}
