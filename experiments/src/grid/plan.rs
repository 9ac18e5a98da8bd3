//! From a run file's text to the grid's cells: `--set`s, the scale, the axes in file order,
//! the cartesian product, the cell names, and typed documents with errors naming key and line.

use std::path::Path;

use toml::{Table, Value};

use super::config::{FileKeys, RunConfig, TableSpec};
use super::doc::{self, dotted};
use super::names::cell_names;
pub use super::names::{run_dir, value_text};

/// A value written over the document, and where it came from (`--set k=v`, `[scales.x] line 3`).
#[derive(Debug, Clone)]
struct Override {
    path: Vec<String>,
    value: Value,
    origin: String,
}

/// One axis of the grid.
#[derive(Debug, Clone, PartialEq)]
pub struct Axis {
    pub path: Vec<String>,
    /// The key in cell names: the last segment, or the full path where two axes share it.
    pub key: String,
    pub values: Vec<Value>,
    origin: String,
    /// A `[variants.AXIS]` axis: each value names a table of overrides applied together.
    variants: Option<Table>,
}

/// One cell: its axis values, its resolved document and that document typed.
#[derive(Debug, Clone, PartialEq)]
pub struct Cell {
    pub index: usize,
    pub name: String,
    /// (full dotted path, value), in axis order.
    pub axes: Vec<(String, Value)>,
    pub doc: Table,
    pub cfg: RunConfig,
}

#[derive(Debug, Clone)]
pub struct Plan {
    pub origin: String,
    pub axes: Vec<Axis>,
    pub cells: Vec<Cell>,
}

impl Plan {
    pub fn output(&self) -> &Path {
        self.cells[0].cfg.output()
    }

    pub fn table(&self) -> &TableSpec {
        &self.cells[0].cfg.table
    }

    /// (full path, cell-name key) of every axis.
    pub fn axis_keys(&self) -> Vec<(String, String)> {
        self.axes.iter().map(|a| (dotted(&a.path), a.key.clone())).collect()
    }

    /// Every (cell index, seed) in run order: cells in grid order, each cell's seeds in its
    /// order. Task `k` of a cluster job array is the `k`-th.
    pub fn tasks(&self) -> Vec<(usize, u64)> {
        self.cells.iter().flat_map(|c| c.cfg.seeds.iter().map(move |&s| (c.index, s))).collect()
    }

    /// Task `k` of [`Plan::tasks`].
    pub fn task(&self, k: usize) -> Result<(usize, u64), String> {
        let tasks = self.tasks();
        tasks.get(k).copied().ok_or_else(|| {
            format!(
                "--task {k}: no such task (the grid has {} cell × seed tasks, 0..{})",
                tasks.len(),
                tasks.len()
            )
        })
    }

    /// A cell by name or 0-based index.
    pub fn find(&self, which: &str) -> Result<&Cell, String> {
        if let Some(c) = self.cells.iter().find(|c| c.name == which) {
            return Ok(c);
        }
        match which.parse::<usize>() {
            Ok(i) if i < self.cells.len() => Ok(&self.cells[i]),
            _ => Err(format!(
                "--cell {which}: no such cell (0..{} or one of {})",
                self.cells.len(),
                self.cells.iter().map(|c| c.name.as_str()).collect::<Vec<_>>().join(", ")
            )),
        }
    }
}

/// A TOML syntax error as `FILE: line L, column C: message`.
fn syntax(origin: &str, src: &str, e: &toml::de::Error) -> String {
    match e.span() {
        Some(s) => {
            let (l, c) = doc::line_col(src, s.start);
            format!("{origin}: line {l}, column {c}: {}", e.message().trim())
        }
        None => format!("{origin}: {}", e.message().trim()),
    }
}

fn apply(t: &mut Table, overrides: &[Override]) -> Result<(), String> {
    for o in overrides {
        doc::set(t, &o.path, o.value.clone()).map_err(|e| format!("{}: {e}", o.origin))?;
    }
    Ok(())
}

/// Resolves a run file (see the module docs of `grid`): `sets` are `key.path=value`, `out`
/// replaces `output`.
pub fn resolve(src: &str, origin: &str, sets: &[String], out: Option<&Path>) -> Result<Plan, String> {
    let mut raw: Table = src.parse().map_err(|e| syntax(origin, src, &e))?;
    let mut sets: Vec<Override> = sets
        .iter()
        .map(|s| {
            doc::parse_set(s).map(|(path, value)| Override { path, value, origin: format!("--set {s}") })
        })
        .collect::<Result<_, _>>()?;
    if let Some(o) = out {
        let value = Value::String(o.display().to_string());
        sets.push(Override { path: vec!["output".into()], value, origin: "--out".into() });
    }
    apply(&mut raw, &sets)?;
    let scale = match raw.get("scale") {
        None => "cpu".to_string(),
        Some(Value::String(s)) => s.clone(),
        Some(_) => return Err(format!("{origin}: scale: expected a string")),
    };
    let scales = match raw.get("scales") {
        None => Table::new(),
        Some(Value::Table(t)) => t.clone(),
        Some(_) => return Err(format!("{origin}: scales: expected tables [scales.NAME]")),
    };
    let mut applied = Vec::new();
    match scales.get(&scale) {
        Some(Value::Table(t)) => {
            let mut leaves = Vec::new();
            doc::leaves(t, &mut Vec::new(), &mut leaves);
            for (path, value) in leaves {
                let full: Vec<String> =
                    ["scales".to_string(), scale.clone()].into_iter().chain(path.clone()).collect();
                let line = doc::key_line(src, &full).map_or(String::new(), |l| format!(" line {l}"));
                applied.push(Override { path, value, origin: format!("[scales.{scale}]{line}") });
            }
        }
        Some(_) => return Err(format!("{origin}: [scales.{scale}] must be a table")),
        None if scale == "cpu" => {}
        None => {
            let names: Vec<&str> = scales.keys().map(String::as_str).collect();
            return Err(format!(
                "{origin}: unknown scale '{scale}' (the file defines: {}; \"cpu\" needs no table)",
                if names.is_empty() { "none".to_string() } else { names.join(", ") }
            ));
        }
    }
    apply(&mut raw, &applied)?;
    apply(&mut raw, &sets)?;
    applied.extend(sets.iter().cloned());
    let grid = match raw.remove("grid") {
        None => Table::new(),
        Some(Value::Table(t)) => t,
        Some(_) => return Err(format!("{origin}: grid: expected a table [grid]")),
    };
    raw.remove("scales");
    let variants = match raw.remove("variants") {
        None => Table::new(),
        Some(Value::Table(t)) => t,
        Some(_) => return Err(format!("{origin}: variants: expected tables [variants.AXIS.NAME]")),
    };
    let mut axes = variant_axes(src, origin, &variants)?;
    axes.extend(axes_of(src, origin, &grid, &sets)?);
    check_seed(src, origin, &raw, &applied)?;
    let names = cell_names(&axes);
    let mut cells = Vec::with_capacity(names.len());
    for (index, name) in names.into_iter().enumerate() {
        let mut doc = raw.clone();
        let mut overrides = applied.clone();
        let mut cell_axes = Vec::new();
        let mut rem = index;
        let mut choice = vec![0; axes.len()];
        for (k, a) in axes.iter().enumerate().rev() {
            choice[k] = rem % a.values.len();
            rem /= a.values.len();
        }
        for (a, &c) in axes.iter().zip(&choice) {
            cell_axes.push((dotted(&a.path), a.values[c].clone()));
            let picked = match (&a.variants, &a.values[c]) {
                (Some(table), Value::String(name)) => variant_overrides(src, a, table, name),
                _ => vec![Override {
                    path: a.path.clone(),
                    value: a.values[c].clone(),
                    origin: a.origin.clone(),
                }],
            };
            apply(&mut doc, &picked)?;
            overrides.extend(picked);
        }
        super::robustness::expand(&mut doc).map_err(|e| format!("{origin}: {e} (cell {name})"))?;
        merge_extra_eval(&mut doc);
        let cfg = typed(src, origin, &doc, &overrides).map_err(|e| format!("{e} (cell {name})"))?;
        cells.push(Cell { index, name, axes: cell_axes, doc, cfg });
    }
    let plan = Plan { origin: origin.to_string(), axes, cells };
    for c in &plan.cells {
        if c.cfg.seeds.is_empty() {
            return Err(format!("{origin}: seeds: at least one seed is needed"));
        }
        c.cfg.run.dataset.data_config().map_err(|e| format!("{origin}: {e}"))?;
    }
    plan.table().validate(&plan.axis_keys()).map_err(|e| format!("{origin}: {e}"))?;
    Ok(plan)
}

/// The grid's leaves as axes, in the order they are written (axes added by `--set grid.K=...`
/// last); an axis whose key is `--set` is dropped.
fn axes_of(src: &str, origin: &str, grid: &Table, sets: &[Override]) -> Result<Vec<Axis>, String> {
    let mut leaves = Vec::new();
    doc::leaves(grid, &mut Vec::new(), &mut leaves);
    let mut axes = Vec::new();
    for (path, value) in leaves {
        let full: Vec<String> = std::iter::once("grid".to_string()).chain(path.clone()).collect();
        let from_set = sets.iter().position(|s| s.path.starts_with(&full) || full.starts_with(&s.path));
        let line = doc::key_line(src, &full).unwrap_or(0);
        let where_ = match from_set {
            Some(i) => sets[i].origin.clone(),
            None => format!("[grid] line {line}"),
        };
        let order = match (doc::exact_line(src, &full), from_set) {
            (Some(l), _) => l,
            (None, Some(i)) => usize::MAX / 2 + i,
            (None, None) => line,
        };
        let shadowed = sets.iter().any(|s| {
            s.path.first().is_some_and(|k| k != "grid" && k != "scales")
                && (s.path.starts_with(&path) || path.starts_with(&s.path))
        });
        if shadowed {
            continue;
        }
        let p = dotted(&path);
        if path == ["loop", "seed"] {
            return Err(format!(
                "{origin}: {where_}: loop.seed: not a grid axis (every cell runs every seed of `seeds`)"
            ));
        }
        if ["seeds", "output", "scale", "title", "table"].contains(&path[0].as_str()) {
            return Err(format!("{origin}: {where_}: {p}: not a grid axis (list seeds in `seeds`)"));
        }
        let values = match value {
            Value::Array(v) if !v.is_empty() => v,
            _ => return Err(format!("{origin}: {where_}: {p}: an axis must be a non-empty array of values")),
        };
        let origin = format!("{origin}: {where_}");
        axes.push((order, Axis { path, key: String::new(), values, origin, variants: None }));
    }
    axes.sort_by_key(|(o, _)| *o);
    let mut axes: Vec<Axis> = axes.into_iter().map(|(_, a)| a).collect();
    let lasts: Vec<String> = axes.iter().map(|a| a.path.last().cloned().unwrap_or_default()).collect();
    for (i, a) in axes.iter_mut().enumerate() {
        let shared = lasts.iter().filter(|l| **l == lasts[i]).count() > 1;
        a.key = if shared { dotted(&a.path) } else { lasts[i].clone() };
    }
    Ok(axes)
}

/// `[variants.AXIS.NAME]` tables: one axis per AXIS whose values are the NAMEs, in the order
/// they are written; a cell applies its variant's keys together (a Tab. 4 row sets several).
fn variant_axes(src: &str, origin: &str, variants: &Table) -> Result<Vec<Axis>, String> {
    let mut axes = Vec::new();
    for (axis, names) in variants {
        let path = vec!["variants".to_string(), axis.clone()];
        let Value::Table(names) = names else {
            return Err(format!("{origin}: variants.{axis}: expected tables [variants.{axis}.NAME]"));
        };
        if names.is_empty() || names.values().any(|v| !v.is_table()) {
            return Err(format!("{origin}: variants.{axis}: expected tables [variants.{axis}.NAME]"));
        }
        let line = |n: &String| doc::key_line(src, &[path.clone(), vec![n.clone()]].concat()).unwrap_or(0);
        let mut order: Vec<&String> = names.keys().collect();
        order.sort_by_key(|n| line(n));
        let first = order.first().map_or(0, |n| line(n));
        let values = order.iter().map(|n| Value::String((*n).clone())).collect();
        let axis_origin = format!("{origin}: [variants.{axis}] line {first}");
        let a = Axis { path, key: axis.clone(), values, origin: axis_origin, variants: Some(names.clone()) };
        axes.push((first, a));
    }
    axes.sort_by_key(|(l, _)| *l);
    Ok(axes.into_iter().map(|(_, a)| a).collect())
}

/// The overrides of variant `name` of axis `a`, each naming its line.
fn variant_overrides(src: &str, a: &Axis, table: &Table, name: &str) -> Vec<Override> {
    let Some(Value::Table(t)) = table.get(name) else { return Vec::new() };
    let mut leaves = Vec::new();
    doc::leaves(t, &mut Vec::new(), &mut leaves);
    leaves
        .into_iter()
        .map(|(path, value)| {
            let full = [a.path.clone(), vec![name.to_string()], path.clone()].concat();
            let line = doc::key_line(src, &full).map_or(String::new(), |l| format!(" line {l}"));
            let origin = a.origin.split(": [variants").next().unwrap_or("").to_string();
            Override { path, value, origin: format!("{origin}: [variants.{}.{name}]{line}", a.key) }
        })
        .collect()
}

/// `loop.seed` comes from `seeds`; writing it anywhere is an error naming where.
fn check_seed(src: &str, origin: &str, raw: &Table, applied: &[Override]) -> Result<(), String> {
    let path = doc::split_path("loop.seed");
    if doc::get(raw, &path).is_none() {
        return Ok(());
    }
    let msg = "loop.seed: not allowed in a run file (every cell runs every seed of `seeds`)";
    if let Some(o) = applied.iter().rev().find(|o| path.starts_with(&o.path)) {
        return Err(format!("{origin}: {}: {msg}", o.origin));
    }
    match doc::key_line(src, &path) {
        Some(l) => Err(format!("{origin}: line {l}: {msg}")),
        None => Err(format!("{origin}: {msg}")),
    }
}

/// Every `[extra_eval.NAME]` becomes `[eval]` with that table merged over it.
fn merge_extra_eval(doc: &mut Table) {
    let base = doc.get("eval").and_then(Value::as_table).cloned().unwrap_or_default();
    if let Some(Value::Table(extra)) = doc.get_mut("extra_eval") {
        for (_, v) in extra.iter_mut() {
            if let Value::Table(t) = v {
                let mut merged = base.clone();
                doc::merge(&mut merged, t);
                *t = merged;
            }
        }
    }
}

fn unknown_field(msg: &str) -> Option<&str> {
    let rest = msg.split("unknown field `").nth(1)?;
    rest.split('`').next()
}

/// The document typed; an error names where the bad key came from (an override, or a line of
/// the file).
fn typed(src: &str, origin: &str, doc: &Table, overrides: &[Override]) -> Result<RunConfig, String> {
    let de = RunConfig::from_doc;
    let err = match de(doc) {
        Ok(cfg) => return Ok(cfg),
        Err(e) => e,
    };
    let msg = err.message().trim().to_string();
    let unknown = unknown_field(&msg);
    for o in overrides.iter().rev() {
        if unknown.is_some_and(|f| !o.path.iter().any(|k| k == f)) {
            continue;
        }
        let mut d = doc.clone();
        doc::remove(&mut d, &o.path);
        let culprit = match de(&d) {
            Ok(_) => true,
            Err(e2) => e2.message().trim() != msg && !e2.message().starts_with("missing field"),
        };
        if culprit {
            let o_origin = if o.origin.starts_with(origin) {
                o.origin.clone()
            } else {
                format!("{origin}: {}", o.origin)
            };
            return Err(format!("{o_origin}: `{}`: {msg}", dotted(&o.path)));
        }
    }
    if let Err(fe) = toml::from_str::<FileKeys>(src) {
        let same = match unknown {
            Some(f) => unknown_field(fe.message()) == Some(f),
            None => fe.message().trim() == msg,
        };
        if let (true, Some(span)) = (same, fe.span()) {
            let (l, _) = doc::line_col(src, span.start);
            return Err(format!("{origin}: line {l}: {msg}"));
        }
    }
    match unknown.and_then(|f| doc::line_of_key_named(src, f)) {
        Some(l) => Err(format!("{origin}: line {l}: {msg}")),
        None => Err(format!("{origin}: {msg}")),
    }
}
