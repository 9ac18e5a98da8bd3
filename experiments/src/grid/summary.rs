//! `summary.md` (the table shaped by `[table]`, mean ± std over seeds in %), `summary.csv` and
//! the plots, from result records alone.

use std::path::{Path, PathBuf};

use frnet::data::io::atomic_write;

use super::config::{TableSpec, METRICS};
use super::paired::{paired, paired_md, Paired};
use super::plan::value_text;
use super::results::ResultRecord;
use super::robustness::{parse_eval_name, RobustnessSpec};
use super::robustness_table::{robustness_csv, robustness_md};

/// A cell as the summary sees it.
#[derive(Debug, Clone, PartialEq)]
pub struct CellInfo {
    pub index: usize,
    pub name: String,
    /// (full dotted path, value) in axis order.
    pub axes: Vec<(String, serde_json::Value)>,
    /// Names of the extra evaluations.
    pub evals: Vec<String>,
}

/// Everything a summary is made of.
pub struct Summary<'a> {
    pub title: String,
    pub table: TableSpec,
    pub cells: Vec<CellInfo>,
    pub records: &'a [ResultRecord],
    /// The footnote under the table (scale, steps, seeds, date).
    pub note: String,
    /// `[robustness]`: the robustness tables and `robustness.csv`.
    pub robustness: Option<RobustnessSpec>,
}

/// Mean and sample standard deviation (n − 1; `None` for one value).
pub fn mean_std(v: &[f64]) -> Option<(f64, Option<f64>)> {
    if v.is_empty() {
        return None;
    }
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let std = (v.len() > 1).then(|| (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt());
    Some((mean, std))
}

fn pct(v: &[f64]) -> String {
    match mean_std(v) {
        None => "—".into(),
        Some((m, None)) => format!("{:.1}", 100.0 * m),
        Some((m, Some(s))) => format!("{:.1} ± {:.1}", 100.0 * m, 100.0 * s),
    }
}

pub(super) fn metric_label(m: &str) -> &str {
    match m {
        "miou" => "mIoU",
        "miou_sk_api" => "mIoU (SK-API)",
        "macc" => "mAcc",
        "oacc" => "OA",
        "miou_2d" => "mIoU 2D",
        "miou_nearest" => "mIoU nearest",
        other => other,
    }
}

/// One coordinate of a table entry: an axis value, a metric or an evaluation.
#[derive(Debug, Clone, PartialEq)]
enum Coord {
    Axis(String),
    Metric(String),
    Eval(String),
}

impl Summary<'_> {
    pub(super) fn axis_keys(&self) -> Vec<(String, String)> {
        let paths: Vec<String> =
            self.cells.first().map(|c| c.axes.iter().map(|(p, _)| p.clone()).collect()).unwrap_or_default();
        let last = |p: &str| p.rsplit('.').next().unwrap_or(p).to_string();
        paths
            .iter()
            .map(|p| {
                let shared = paths.iter().filter(|q| last(q) == last(p)).count() > 1;
                (p.clone(), if shared { p.clone() } else { last(p) })
            })
            .collect()
    }

    /// `main`, then every extra evaluation of any cell, each once.
    pub(super) fn eval_names(&self) -> Vec<String> {
        let mut v = vec!["main".to_string()];
        for e in self.cells.iter().flat_map(|c| &c.evals) {
            if !v.contains(e) {
                v.push(e.clone());
            }
        }
        v
    }

    pub(super) fn label<'s>(&'s self, text: &'s str) -> &'s str {
        self.table.labels.get(text).map_or(text, String::as_str)
    }

    fn coord_text<'s>(&'s self, c: &'s Coord) -> &'s str {
        match c {
            Coord::Axis(t) | Coord::Eval(t) => self.label(t),
            Coord::Metric(m) => self.table.labels.get(m).map_or(metric_label(m), String::as_str),
        }
    }

    /// The table entries of a cell: (row coords, col coords, metric, eval).
    fn entries(
        &self,
        cell: &CellInfo,
        keys: &[(String, String)],
    ) -> Vec<(Vec<Coord>, Vec<Coord>, String, String)> {
        let (rows, cols) = self.table.shape(keys);
        let uses = |k: &str| rows.iter().chain(&cols).any(|r| r == k);
        let metrics =
            if uses("metric") { self.table.metrics.clone() } else { vec![self.table.metric.clone()] };
        let evals: Vec<String> = if uses("eval") {
            std::iter::once("main".to_string()).chain(cell.evals.clone()).collect()
        } else {
            vec!["main".into()]
        };
        let coord = |k: &str, m: &str, e: &str| -> Coord {
            match k {
                "metric" => Coord::Metric(m.into()),
                "eval" => Coord::Eval(e.into()),
                _ => {
                    let v = keys.iter().position(|(p, n)| p == k || n == k).and_then(|i| cell.axes.get(i));
                    Coord::Axis(v.map_or(String::new(), |(_, v)| value_text(v)))
                }
            }
        };
        let mut out = Vec::new();
        for m in &metrics {
            for e in &evals {
                let r: Vec<Coord> = rows.iter().map(|k| coord(k, m, e)).collect();
                let c: Vec<Coord> = cols.iter().map(|k| coord(k, m, e)).collect();
                out.push((r, c, m.clone(), e.clone()));
            }
        }
        out
    }

    /// The main table in Markdown.
    pub fn table_md(&self) -> Result<String, String> {
        let keys = self.axis_keys();
        let pairs: Vec<(String, Vec<Option<Paired>>)> =
            self.eval_names().into_iter().map(|e| (e.clone(), paired(self, &e))).collect();
        let (rows, cols) = self.table.shape(&keys);
        let mut row_keys: Vec<Vec<Coord>> = Vec::new();
        let mut col_keys: Vec<Vec<Coord>> = Vec::new();
        let mut cells: Vec<(usize, usize, String, usize)> = Vec::new();
        for cell in &self.cells {
            for (r, c, m, e) in self.entries(cell, &keys) {
                let ri = row_keys.iter().position(|x| *x == r).unwrap_or_else(|| {
                    row_keys.push(r);
                    row_keys.len() - 1
                });
                let ci = col_keys.iter().position(|x| *x == c).unwrap_or_else(|| {
                    col_keys.push(c);
                    col_keys.len() - 1
                });
                if let Some(other) = cells.iter().find(|(a, b, _, _)| (*a, *b) == (ri, ci)) {
                    return Err(format!(
                        "table: cells {} and {} fall on the same table entry: put every axis in table.rows or table.cols",
                        self.cells[other.3].name, cell.name
                    ));
                }
                let vals: Vec<f64> = self
                    .records
                    .iter()
                    .filter(|rec| rec.cell == cell.name)
                    .filter_map(|rec| rec.eval(&e).and_then(|x| x.get(&m)))
                    .collect();
                let pos = self.cells.iter().position(|c| c.name == cell.name).unwrap_or(0);
                let of_eval = pairs.iter().find(|(name, _)| *name == e).map(|(_, p)| p);
                let mark = m == self.table.metric
                    && of_eval
                        .and_then(|p| p.get(pos))
                        .and_then(Option::as_ref)
                        .is_some_and(Paired::exceeds_spread);
                cells.push((ri, ci, format!("{}{}", pct(&vals), if mark { " *" } else { "" }), pos));
            }
        }
        let join = |cs: &[Coord]| cs.iter().map(|c| self.coord_text(c)).collect::<Vec<_>>().join(", ");
        let short =
            |k: &String| keys.iter().find(|(p, n)| p == k || n == k).map_or(k.clone(), |(_, n)| n.clone());
        let unit = format!("{} (%)", metric_label(&self.table.metric));
        let mut corner = rows.iter().map(short).collect::<Vec<_>>().join(" / ");
        if !cols.is_empty() {
            corner = format!("{corner} \\ {}", cols.iter().map(short).collect::<Vec<_>>().join(" / "));
        }
        let mut md = format!("| {} |", corner.trim());
        for c in &col_keys {
            md.push_str(&format!(" {} |", if cols.is_empty() { unit.clone() } else { join(c) }));
        }
        md.push_str(&format!("\n|---|{}\n", "---|".repeat(col_keys.len())));
        for (ri, r) in row_keys.iter().enumerate() {
            md.push_str(&format!("| {} |", if rows.is_empty() { unit.clone() } else { join(r) }));
            for ci in 0..col_keys.len() {
                let v =
                    cells.iter().find(|(a, b, _, _)| (*a, *b) == (ri, ci)).map_or("—", |x| x.2.as_str());
                md.push_str(&format!(" {v} |"));
            }
            md.push('\n');
        }
        Ok(md)
    }

    /// Per-class IoU (%) of the main evaluation: one row per cell with results.
    pub fn per_class_md(&self) -> String {
        let Some(first) = self.records.first() else { return String::new() };
        let classes: Vec<&String> = first.per_class.0.iter().map(|(k, _)| k).collect();
        let mut md = format!(
            "| cell | {} |\n|---|{}\n",
            classes.iter().map(|c| c.as_str()).collect::<Vec<_>>().join(" | "),
            "---|".repeat(classes.len())
        );
        for cell in &self.cells {
            let recs: Vec<&ResultRecord> = self.records.iter().filter(|r| r.cell == cell.name).collect();
            if recs.is_empty() {
                continue;
            }
            md.push_str(&format!("| {} |", cell.name));
            for c in &classes {
                let v: Vec<f64> = recs.iter().filter_map(|r| r.per_class.get(c).copied().flatten()).collect();
                md.push_str(&format!(" {} |", pct(&v)));
            }
            md.push('\n');
        }
        md
    }

    /// A cell named by its axis values' labels (`LaserMix, 1%`).
    pub fn cell_label(&self, cell: &CellInfo) -> String {
        let parts: Vec<String> =
            cell.axes.iter().map(|(_, v)| self.label(&value_text(v)).to_string()).collect();
        if parts.is_empty() {
            cell.name.clone()
        } else {
            parts.join(", ")
        }
    }

    pub fn markdown(&self) -> Result<String, String> {
        let mut md = format!("# {}\n\n{}\n{}\n", self.title, self.table_md()?, self.note);
        if self.table.compare.is_some() {
            md.push_str("* the paired difference against the reference row exceeds its spread (below).\n");
        }
        for e in self.eval_names() {
            // A corruption's paired differences are its CE's business, in the robustness table.
            if self.robustness.is_some() && parse_eval_name(&e).is_some() {
                continue;
            }
            md.push_str(&paired_md(self, &e, &paired(self, &e), |c| self.cell_label(c)));
        }
        if let Some(spec) = &self.robustness {
            md.push_str(&robustness_md(self, spec));
        }
        if self.table.per_class {
            md.push_str(&format!("\n## Per-class IoU (%)\n\n{}", self.per_class_md()));
        }
        Ok(md)
    }

    /// One row per cell: name, axes, seeds, then mean and std (%) of every metric of every
    /// evaluation (`EVAL.METRIC` for the extra ones).
    pub fn csv(&self) -> String {
        let keys = self.axis_keys();
        let evals = self.eval_names();
        let mut head: Vec<String> = vec!["cell".into()];
        head.extend(keys.iter().map(|(_, n)| n.clone()));
        head.push("n_seeds".into());
        let pairs: Vec<Vec<Option<Paired>>> = evals.iter().map(|e| paired(self, e)).collect();
        if self.table.compare.is_some() {
            for e in &evals {
                let p = if e == "main" { String::new() } else { format!("{e}.") };
                for h in ["reference", "delta_mean_pp", "delta_std_pp", "agree", "n"] {
                    head.push(format!("{p}paired_{h}"));
                }
            }
        }
        for e in &evals {
            for m in METRICS {
                let p = if e == "main" { m.to_string() } else { format!("{e}.{m}") };
                head.push(format!("{p}_mean_pct"));
                head.push(format!("{p}_std_pct"));
            }
        }
        let mut out = csv_line(&head);
        for cell in &self.cells {
            let recs: Vec<&ResultRecord> = self.records.iter().filter(|r| r.cell == cell.name).collect();
            let mut row = vec![cell.name.clone()];
            row.extend(cell.axes.iter().map(|(_, v)| value_text(v)));
            row.push(recs.len().to_string());
            if self.table.compare.is_some() {
                let pos = self.cells.iter().position(|c| c.name == cell.name).unwrap_or(0);
                for of_eval in &pairs {
                    match of_eval.get(pos).and_then(Option::as_ref) {
                        Some(p) => {
                            let (m, sd) = p.mean_std().unwrap_or((f64::NAN, None));
                            row.push(self.cells[p.reference].name.clone());
                            row.push(format!("{:.4}", 100.0 * m));
                            row.push(sd.map_or(String::new(), |s| format!("{:.4}", 100.0 * s)));
                            row.push(p.agreeing().to_string());
                            row.push(p.diffs.len().to_string());
                        }
                        None => row.extend(std::iter::repeat_n(String::new(), 5)),
                    }
                }
            }
            for e in &evals {
                for m in METRICS {
                    let v: Vec<f64> = recs.iter().filter_map(|r| r.eval(e).and_then(|x| x.get(m))).collect();
                    let (mean, std) = match mean_std(&v) {
                        Some((a, b)) => (
                            format!("{:.4}", 100.0 * a),
                            b.map_or(String::new(), |s| format!("{:.4}", 100.0 * s)),
                        ),
                        None => (String::new(), String::new()),
                    };
                    row.push(mean);
                    row.push(std);
                }
            }
            out.push_str(&csv_line(&row));
        }
        out
    }

    /// One row per (cell, seed): name, axes, seed, then every metric of the main evaluation
    /// (%): the per-seed values behind every mean ± std.
    pub fn seeds_csv(&self) -> String {
        let keys = self.axis_keys();
        let mut head: Vec<String> = vec!["cell".into()];
        head.extend(keys.iter().map(|(_, n)| n.clone()));
        head.push("seed".into());
        head.extend(METRICS.iter().map(|m| format!("{m}_pct")));
        let mut out = csv_line(&head);
        for cell in &self.cells {
            let mut recs: Vec<&ResultRecord> = self.records.iter().filter(|r| r.cell == cell.name).collect();
            recs.sort_by_key(|r| r.seed);
            for r in recs {
                let mut row = vec![cell.name.clone()];
                row.extend(cell.axes.iter().map(|(_, v)| value_text(v)));
                row.push(r.seed.to_string());
                row.extend(
                    METRICS
                        .iter()
                        .map(|m| r.metrics.get(m).map_or(String::new(), |v| format!("{:.4}", 100.0 * v))),
                );
                out.push_str(&csv_line(&row));
            }
        }
        out
    }

    /// Writes summary.md, summary.csv, seeds.csv and the plots; the paths written.
    pub fn write(&self, out: &Path) -> Result<Vec<PathBuf>, String> {
        let md = out.join("summary.md");
        atomic_write(&md, self.markdown()?.as_bytes()).map_err(|e| e.to_string())?;
        let csv = out.join("summary.csv");
        atomic_write(&csv, self.csv().as_bytes()).map_err(|e| e.to_string())?;
        let seeds = out.join("seeds.csv");
        atomic_write(&seeds, self.seeds_csv().as_bytes()).map_err(|e| e.to_string())?;
        let mut paths = vec![md, csv, seeds];
        if let Some(spec) = &self.robustness {
            let path = out.join("robustness.csv");
            atomic_write(&path, robustness_csv(self, spec).as_bytes()).map_err(|e| e.to_string())?;
            paths.push(path);
        }
        paths.extend(super::plots::write_plots(out, self)?);
        Ok(paths)
    }
}

pub(super) fn csv_line(fields: &[String]) -> String {
    let q = |f: &String| {
        if f.contains([',', '"', '\n']) {
            format!("\"{}\"", f.replace('"', "\"\""))
        } else {
            f.clone()
        }
    };
    format!("{}\n", fields.iter().map(q).collect::<Vec<_>>().join(","))
}

/// `YYYY-MM-DD` of unix seconds (UTC).
pub fn date(unix: u64) -> String {
    let days = (unix / 86_400) as i64;
    // Howard Hinnant's civil_from_days.
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!("{y:04}-{m:02}-{d:02}")
}

/// The footnote: scale, steps, seeds, date.
pub fn note(scale: &str, steps: &[u64], seeds: &[u64], unix: u64) -> String {
    let mut steps = steps.to_vec();
    steps.sort_unstable();
    steps.dedup();
    let steps = match (steps.first(), steps.last()) {
        (Some(a), Some(b)) if a == b => format!("{a} steps"),
        (Some(a), Some(b)) => format!("{a}–{b} steps"),
        _ => "no steps".into(),
    };
    let seeds: Vec<String> = seeds.iter().map(u64::to_string).collect();
    format!(
        "Scale `{scale}`, {steps}, seeds {} (mean ± sample std over seeds); — = not run yet. Generated {}.",
        seeds.join(", "),
        date(unix)
    )
}
