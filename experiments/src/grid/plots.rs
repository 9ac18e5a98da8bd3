//! The grid's charts, from result records alone: `plots/learning_curves.png` (validation mIoU
//! against step, one line per cell), `plots/loss.png` (training loss against step) and
//! `plots/bars.png` (the table's metric per cell, mean ± std over seeds) and, for grids with
//! mean-teacher cells, `plots/teacher_confidence.png`, `plots/pseudo_kept.png` and (where the
//! unlabeled ground truth exists) `plots/pseudo_precision.png`.

use std::path::{Path, PathBuf};

use super::results::ResultRecord;
use super::summary::{mean_std, Summary};
use crate::plot::{bar_chart, line_chart, Bar, Series};

/// The record of each cell's lowest seed, in cell order (curves are per run, not averaged).
fn first_seed<'a>(summary: &'a Summary) -> Vec<(&'a str, &'a ResultRecord)> {
    summary
        .cells
        .iter()
        .filter_map(|c| {
            let rec = summary.records.iter().filter(|r| r.cell == c.name).min_by_key(|r| r.seed)?;
            Some((c.name.as_str(), rec))
        })
        .collect()
}

/// Which curve of a record a chart draws.
type SeriesOf = dyn Fn(&ResultRecord) -> &Vec<(u64, f64)>;

pub fn write_plots(out: &Path, summary: &Summary) -> Result<Vec<PathBuf>, String> {
    let dir = out.join("plots");
    let runs = first_seed(summary);
    let curves = |pick: &dyn Fn(&ResultRecord) -> Vec<(f64, f64)>| -> Vec<Series> {
        runs.iter().map(|(name, r)| Series { name: name.to_string(), points: pick(r) }).collect()
    };
    let seed_note = if summary.records.iter().any(|r| r.seed != runs.first().map_or(0, |x| x.1.seed)) {
        " (lowest seed of each cell)"
    } else {
        ""
    };
    let val = curves(&|r| r.curve.val.iter().map(|&(s, m)| (s as f64, 100.0 * m)).collect());
    let loss = curves(&|r| r.curve.loss.iter().map(|&(s, l)| (s as f64, l)).collect());
    let metric = &summary.table.metric;
    let bars: Vec<Bar> = summary
        .cells
        .iter()
        .map(|c| {
            let v: Vec<f64> = summary
                .records
                .iter()
                .filter(|r| r.cell == c.name)
                .filter_map(|r| r.eval("main").and_then(|m| m.get(metric)))
                .collect();
            let (mean, std) = mean_std(&v).unwrap_or((f64::NAN, None));
            Bar { label: c.name.clone(), mean: 100.0 * mean, std: std.map(|s| 100.0 * s) }
        })
        .collect();
    let paths = [dir.join("learning_curves.png"), dir.join("loss.png"), dir.join("bars.png")];
    let title = &summary.title;
    line_chart(&paths[0], &format!("{title}: validation{seed_note}"), "step", "mIoU (%)", &val)
        .and_then(|_| {
            line_chart(&paths[1], &format!("{title}: training loss{seed_note}"), "step", "loss", &loss)
        })
        .and_then(|_| bar_chart(&paths[2], title, &format!("{metric} (%), mean ± std over seeds"), &bars))
        .map_err(|e| e.to_string())?;
    let mut paths = paths.to_vec();
    let semi: [(&str, &str, &SeriesOf); 3] = [
        ("teacher_confidence", "teacher confidence on unlabeled points (%)", &|r| &r.curve.confidence),
        ("pseudo_kept", "pseudo-labels kept (%)", &|r| &r.curve.kept),
        ("pseudo_precision", "kept pseudo-label precision (%)", &|r| &r.curve.precision),
    ];
    for (name, y, pick) in semi {
        let series: Vec<Series> = curves(&|r| pick(r).iter().map(|&(s, v)| (s as f64, 100.0 * v)).collect())
            .into_iter()
            .filter(|s| !s.points.is_empty())
            .collect();
        if series.is_empty() {
            continue;
        }
        let path = dir.join(format!("{name}.png"));
        line_chart(&path, &format!("{title}: {name}{seed_note}"), "step", y, &series)
            .map_err(|e| e.to_string())?;
        paths.push(path);
    }
    Ok(paths)
}
