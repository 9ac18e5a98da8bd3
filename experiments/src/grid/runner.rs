//! The grid loop: validate every cell, write `grid.toml`, skip finished (cell, seed)s, run the
//! rest one by one, and after each write its result, `results.jsonl` and the summary.

use std::path::{Path, PathBuf};
use std::time::Instant;

use frnet::data::io::atomic_write;
use indicatif::{MultiProgress, ProgressBar};
use serde::{Deserialize, Serialize};

use super::config::TableSpec;
use super::exec::{CellPlan, Executor, Progress};
use super::plan::{run_dir, Cell, Plan};
use super::results::{
    current_evals, finished, result_path, stale_evals, unix_now, with_evals, write_jsonl, write_result,
    ResultRecord,
};
use super::summary::{note, CellInfo, Summary};
use crate::progress;

/// A (cell, seed) that failed; its error is also in the run folder's `error.txt`.
#[derive(Debug, Clone, PartialEq)]
pub struct Failure {
    pub cell: String,
    pub seed: u64,
    pub error: String,
}

/// What a grid run did.
#[derive(Debug)]
pub struct RunOutcome {
    pub ran: usize,
    pub skipped: usize,
    /// Finished (cell, seed)s whose new or changed extra evaluations were scored.
    pub rescored: usize,
    /// The (cell, seed)s that failed; the others ran to the end.
    pub failed: Vec<Failure>,
    /// The Markdown table.
    pub table: String,
    /// results.jsonl, summary.md, summary.csv and the plots.
    pub files: Vec<PathBuf>,
}

pub fn cell_json(cell: &Cell) -> serde_json::Value {
    serde_json::to_value(&cell.doc).unwrap_or(serde_json::Value::Null)
}

fn info(cell: &Cell) -> CellInfo {
    CellInfo {
        index: cell.index,
        name: cell.name.clone(),
        axes: cell
            .axes
            .iter()
            .map(|(k, v)| (k.clone(), serde_json::to_value(v).unwrap_or_default()))
            .collect(),
        evals: cell.cfg.extra_eval.keys().cloned().collect(),
    }
}

/// One line per cell: index, name, seeds, what it runs, done/pending.
pub fn dry_run(plan: &Plan) -> String {
    let out = plan.output();
    let mut text = String::new();
    for c in &plan.cells {
        let cfg = &c.cfg;
        let semi = cfg.semi();
        let now = cell_json(c);
        // `run` refuses a result made with another configuration; say so before it starts.
        let (mut records, mut foreign) = (Vec::<ResultRecord>::new(), 0);
        for &s in &cfg.seeds {
            match finished(out, &c.name, s, &now) {
                Ok(Some(r)) => records.push(r),
                Ok(None) => {}
                Err(_) => foreign += 1,
            }
        }
        let mut state = match records.len() {
            0 => "pending".to_string(),
            d if d == cfg.seeds.len() => "done".to_string(),
            d => format!("{d}/{} seeds done", cfg.seeds.len()),
        };
        if foreign > 0 {
            state.push_str(&format!(
                ", {foreign} made with another configuration (`run` refuses: use another --out)"
            ));
        }
        let stale = records.iter().filter(|r| !stale_evals(r, &now).is_empty()).count();
        if stale > 0 {
            state.push_str(&format!(", {stale} to score with a new or changed extra_eval"));
        }
        let seeds: Vec<String> = cfg.seeds.iter().map(u64::to_string).collect();
        // A supervised cell's mixer is its pipeline's (Fig. 9), not the mean teacher's.
        let how = match &cfg.run.semi {
            Some(_) => format!("mixer {}, fraction {}", semi.mixer.name(), semi.fraction),
            None => {
                let a = &cfg.run.augment;
                let ri = if a.range_interp { format!(", RI {}", a.interp_window) } else { String::new() };
                format!("supervised, augment {} (mixer {}{ri})", a.train, a.mixer)
            }
        };
        text.push_str(&format!(
            "{:>3}  {}  seeds [{}]: preset {}, {how}, {} steps, {}  [{state}]\n",
            c.index,
            c.name,
            seeds.join(","),
            cfg.run.model.preset,
            cfg.run.train.steps,
            cfg.run.dataset.summary()
        ));
    }
    let pending: Vec<CellPlan> = plan
        .cells
        .iter()
        .flat_map(|c| c.cfg.seeds.iter().map(move |&s| (c, s)))
        .filter(|(c, s)| super::results::read_result(&result_path(out, &c.name, *s)).is_none())
        .map(|(cell, seed)| CellPlan { cell, seed, dir: out })
        .collect();
    if let Some(s) = super::estimate::expected_seconds(&pending, true) {
        let runs = pending.len();
        text.push_str(&format!(
            "expected: {} for {runs} pending runs on a 2-core AMD EPYC\n",
            super::estimate::human(s)
        ));
    }
    text
}

#[derive(Serialize, Deserialize)]
struct GridFile {
    title: String,
    output: PathBuf,
    scale: String,
    /// The axes' full paths in grid order (each cell's `axes` table is sorted).
    #[serde(default)]
    axes: Vec<String>,
    cells: Vec<GridCell>,
}

#[derive(Serialize, Deserialize)]
struct GridCell {
    #[serde(default)]
    index: usize,
    name: String,
    #[serde(default)]
    axes: toml::Table,
    config: toml::Table,
}

fn write_grid_toml(plan: &Plan) -> Result<(), String> {
    let first = &plan.cells[0].cfg;
    let cells = plan
        .cells
        .iter()
        .map(|c| GridCell {
            index: c.index,
            name: c.name.clone(),
            axes: c.axes.iter().cloned().collect(),
            config: c.doc.clone(),
        })
        .collect();
    let file = GridFile {
        title: first.title.clone(),
        output: first.output().clone(),
        scale: first.scale.clone(),
        axes: plan.cells[0].axes.iter().map(|(p, _)| p.clone()).collect(),
        cells,
    };
    let text = toml::to_string(&file).map_err(|e| format!("grid.toml: {e}"))?;
    atomic_write(&plan.output().join("grid.toml"), text.as_bytes()).map_err(|e| e.to_string())
}

/// The plan a results folder's `grid.toml` records: every cell's resolved document, typed
/// again, with `output` set to `dir` (the folder may have been moved or copied).
fn read_grid_toml(dir: &Path) -> Result<Plan, String> {
    let path = dir.join("grid.toml");
    let text = std::fs::read_to_string(&path).map_err(|e| format!("reading {}: {e}", path.display()))?;
    let mut file: GridFile =
        toml::from_str(&text).map_err(|e| format!("{}: {}", path.display(), one_line(&e)))?;
    if file.axes.is_empty() {
        // Written before grid.toml kept the order: a finished record has it.
        let seeds =
            |c: &GridCell| c.config.get("seeds").and_then(|v| v.as_array()).cloned().unwrap_or_default();
        file.axes = file
            .cells
            .iter()
            .flat_map(|c| seeds(c).into_iter().filter_map(|s| s.as_integer()).map(move |s| (c, s as u64)))
            .find_map(|(c, s)| super::results::read_result(&result_path(dir, &c.name, s)))
            .map(|r| r.axes.0.into_iter().map(|(k, _)| k).collect())
            .unwrap_or_default();
    }
    let mut cells = Vec::new();
    for c in file.cells {
        let mut doc = c.config;
        doc.insert("output".into(), toml::Value::String(dir.to_string_lossy().into_owned()));
        let cfg = super::config::RunConfig::from_doc(&doc)
            .map_err(|e| format!("{}: cell {}: {}", path.display(), c.name, one_line(&e)))?;
        let mut axes: Vec<(String, toml::Value)> = c.axes.into_iter().collect();
        axes.sort_by_key(|(p, _)| file.axes.iter().position(|a| a == p).unwrap_or(usize::MAX));
        cells.push(Cell { index: c.index, name: c.name, axes, doc, cfg });
    }
    if cells.is_empty() {
        return Err(format!("{}: no cells", path.display()));
    }
    Ok(Plan { origin: path.display().to_string(), axes: Vec::new(), cells })
}

fn one_line(e: &dyn std::fmt::Display) -> String {
    e.to_string().split_whitespace().collect::<Vec<_>>().join(" ")
}

/// Rebuilds results.jsonl (grid order) and the summary from the finished results on disk.
fn refresh(plan: &Plan) -> Result<(String, Vec<PathBuf>), String> {
    // One writer at a time, so a worker that read the results before another's newest cannot
    // write its older table over the newer one.
    let lock_path = plan.output().join(".summary.lock");
    let lock = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&lock_path)
        .and_then(|f| f.lock().map(|()| f))
        .map_err(|e| format!("locking {}: {e}", lock_path.display()))?;
    let records = collect(plan)?;
    let jsonl = write_jsonl(plan.output(), &records)?;
    let done = summarise_plan(plan, &records, jsonl);
    drop(lock);
    done
}

/// The plan's finished records in grid order, as the current file shows them.
fn collect(plan: &Plan) -> Result<Vec<ResultRecord>, String> {
    let out = plan.output();
    let mut records = Vec::new();
    for c in &plan.cells {
        let now = cell_json(c);
        for &s in &c.cfg.seeds {
            if let Some(r) = finished(out, &c.name, s, &now)? {
                let mut r = current_evals(r, &now);
                // Presentation keys follow the current file, so `report` shows the same table.
                if let (Some(o), Some(now)) = (r.config.as_object_mut(), now.as_object()) {
                    for k in ["title", "table", "robustness"] {
                        match now.get(k) {
                            Some(v) => o.insert(k.to_string(), v.clone()),
                            None => o.remove(k),
                        };
                    }
                }
                records.push(r);
            }
        }
    }
    Ok(records)
}

fn summarise_plan(
    plan: &Plan,
    records: &[ResultRecord],
    jsonl: PathBuf,
) -> Result<(String, Vec<PathBuf>), String> {
    let out = plan.output();
    let first = &plan.cells[0].cfg;
    let steps: Vec<u64> = plan.cells.iter().map(|c| c.cfg.run.train.steps).collect();
    let summary = Summary {
        title: first.title.clone(),
        table: first.table.clone(),
        cells: plan.cells.iter().map(info).collect(),
        records,
        note: note(&first.scale, &steps, &first.seeds, unix_now()),
        robustness: first.robustness.clone(),
    };
    let mut files = vec![jsonl];
    files.extend(summary.write(out)?);
    Ok((summary.table_md()?, files))
}

/// Which (cell, seed)s [`run_grid`] runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Select<'a> {
    All,
    /// One cell's seeds, by name or index (`--cell`).
    Cell(&'a str),
    /// One (cell, seed) of [`Plan::tasks`] (`--task`, a job array's task id).
    Task(usize),
}

/// Runs the grid's selected (cell, seed)s with `exec`.
pub fn run_grid(
    plan: &Plan,
    exec: &mut dyn Executor,
    only: Select,
    quiet: bool,
) -> Result<RunOutcome, String> {
    let selected: Vec<(usize, u64)> = match only {
        Select::All => plan.tasks(),
        Select::Cell(which) => {
            let c = plan.find(which)?;
            c.cfg.seeds.iter().map(|&s| (c.index, s)).collect()
        }
        Select::Task(k) => vec![plan.task(k)?],
    };
    for c in &plan.cells {
        exec.validate(c).map_err(|e| format!("{}: cell {}: {e}", plan.origin, c.name))?;
    }
    let out = plan.output().to_path_buf();
    // A result of another configuration anywhere in the grid fails before anything runs.
    for c in &plan.cells {
        for &s in &c.cfg.seeds {
            finished(&out, &c.name, s, &cell_json(c))?;
        }
    }
    let dirs: Vec<(usize, u64, PathBuf)> =
        selected.iter().map(|&(i, s)| (i, s, run_dir(&out, &plan.cells[i].name, s))).collect();
    let mut pending = Vec::new();
    let mut rescore = Vec::new();
    for (i, s, dir) in &dirs {
        let cell = &plan.cells[*i];
        let now = cell_json(cell);
        match finished(&out, &cell.name, *s, &now)? {
            None => pending.push(CellPlan { cell, seed: *s, dir }),
            Some(rec) => {
                let names = stale_evals(&rec, &now);
                if !names.is_empty() {
                    rescore.push((CellPlan { cell, seed: *s, dir }, rec, names));
                }
            }
        }
    }
    write_grid_toml(plan)?;
    let skipped = dirs.len() - pending.len();
    if !quiet && !pending.is_empty() {
        if let Some(s) = super::estimate::expected_seconds(&pending, true) {
            eprintln!(
                "{} runs to go: expected {} on a 2-core AMD EPYC (measured step times; other machines differ)",
                pending.len(),
                super::estimate::human(s)
            );
        }
    }
    let mut to_prepare = pending.clone();
    to_prepare.extend(rescore.iter().map(|r| r.0));
    exec.prepare(&to_prepare)?;
    let multi = MultiProgress::new();
    let cells_bar = multi.add(progress::bar((pending.len() + rescore.len()) as u64, "cells", quiet));
    let step_bar = if quiet || cells_bar.is_hidden() {
        ProgressBar::hidden()
    } else {
        multi.add(progress::bar(0, "steps", quiet))
    };
    let prog = Progress { bar: step_bar };
    let mut failed = Vec::new();
    // A finished run's new or changed `[extra_eval]`: scored from its final checkpoint.
    let mut rescored = 0;
    for (run, rec, names) in rescore {
        // Another worker scoring it has it claimed; it will write the result.
        let _claim = match frnet::claim::claim(run.dir, CLAIM_STALE) {
            Ok(frnet::claim::Claimed::Mine(c)) => c,
            Ok(frnet::claim::Claimed::Held(_)) => {
                cells_bar.inc(1);
                continue;
            }
            Err(e) => return Err(format!("claiming {}: {e}", run.dir.display())),
        };
        // Another worker may have scored it between the scan and the claim.
        let now = cell_json(run.cell);
        let rec = finished(&out, &run.cell.name, run.seed, &now)?.unwrap_or(rec);
        let names = stale_evals(&rec, &now).into_iter().filter(|n| names.contains(n)).collect::<Vec<_>>();
        if names.is_empty() {
            cells_bar.inc(1);
            continue;
        }
        cells_bar.set_message(format!("{} seed {}: scoring {}", run.cell.name, run.seed, names.join(", ")));
        let error_file = run.dir.join("error.txt");
        match exec.evaluate_extra(&run, &names) {
            Ok(scored) => {
                let rec = with_evals(rec, scored, &cell_json(run.cell));
                write_result(&run.dir.join("result.json"), &rec)?;
                let _ = std::fs::remove_file(&error_file);
                rescored += 1;
            }
            Err(error) => {
                // The result stays as it was; without the evaluation in the table.
                let error = format!(
                    "scoring extra_eval {}: {error} (the result is kept; drop the evaluation from the file, or delete {} to train it again)",
                    names.join(", "),
                    run.dir.display()
                );
                atomic_write(&error_file, format!("{error}\n").as_bytes()).map_err(|e| e.to_string())?;
                prog.println(format!("cell {} seed {} failed: {error}", run.cell.name, run.seed));
                failed.push(Failure { cell: run.cell.name.clone(), seed: run.seed, error });
            }
        }
        cells_bar.inc(1);
    }
    if rescored > 0 {
        refresh(plan)?;
    }
    // Each run is claimed first (`frnet::claim`): another worker on this folder may hold it,
    // or have finished it since the scan above. Held runs are waited for after the others and
    // taken over if their worker dies.
    let mut ran = 0;
    let mut elsewhere = 0;
    let mut queue: Vec<CellPlan> = pending;
    let mut first_pass = true;
    let started = std::time::SystemTime::now();
    while !queue.is_empty() {
        if !first_pass {
            std::thread::sleep(CLAIM_POLL);
        }
        let mut held = Vec::new();
        for run in queue {
            let now = cell_json(run.cell);
            if finished(&out, &run.cell.name, run.seed, &now)?.is_some() {
                elsewhere += 1;
                cells_bar.inc(1);
                continue;
            }
            if failed_since(run.dir, started) {
                // Failed in another worker while this one waited: its error.txt says why.
                let error = std::fs::read_to_string(run.dir.join("error.txt")).unwrap_or_default();
                let error = format!("failed in another worker: {}", error.trim());
                failed.push(Failure { cell: run.cell.name.clone(), seed: run.seed, error });
                cells_bar.inc(1);
                continue;
            }
            let claim = match frnet::claim::claim(run.dir, CLAIM_STALE) {
                Ok(frnet::claim::Claimed::Mine(c)) => c,
                Ok(frnet::claim::Claimed::Held(who)) => {
                    if first_pass {
                        prog.println(format!(
                            "cell {} seed {}: held by {who}; waiting for it after the others",
                            run.cell.name, run.seed
                        ));
                    }
                    held.push(run);
                    continue;
                }
                Err(e) => return Err(format!("claiming {}: {e}", run.dir.display())),
            };
            if finished(&out, &run.cell.name, run.seed, &now)?.is_some() {
                elsewhere += 1;
                cells_bar.inc(1);
                continue;
            }
            if train_one(plan, exec, &run, &prog, &cells_bar, &mut failed)? {
                ran += 1;
            }
            drop(claim);
            cells_bar.inc(1);
        }
        queue = held;
        first_pass = false;
    }
    prog.bar.finish_and_clear();
    cells_bar.finish_and_clear();
    let (table, files) = refresh(plan)?;
    Ok(RunOutcome { ran, skipped: skipped + elsewhere, rescored, failed, table, files })
}

/// A run claim whose heartbeat is this old is taken over (a killed worker of another host; one
/// of this host is noticed at once).
const CLAIM_STALE: std::time::Duration = std::time::Duration::from_secs(120);
/// How often a worker looks again at runs other workers hold.
const CLAIM_POLL: std::time::Duration = std::time::Duration::from_secs(1);

/// Whether `dir/error.txt` was written after `since`.
fn failed_since(dir: &Path, since: std::time::SystemTime) -> bool {
    std::fs::metadata(dir.join("error.txt")).and_then(|m| m.modified()).is_ok_and(|t| t >= since)
}

/// Trains one claimed run and writes its result (or its error.txt); `true` when it finished.
fn train_one(
    plan: &Plan,
    exec: &mut dyn Executor,
    run: &CellPlan,
    prog: &Progress,
    cells_bar: &ProgressBar,
    failed: &mut Vec<Failure>,
) -> Result<bool, String> {
    cells_bar.set_message(format!("{} seed {}", run.cell.name, run.seed));
    let start = Instant::now();
    let error_file = run.dir.join("error.txt");
    let result = match exec.run_cell(run, prog) {
        Ok(r) => r,
        Err(error) => {
            // Recorded beside the run, the others go on; a rerun tries the cell again.
            let _ = std::fs::create_dir_all(run.dir);
            atomic_write(&error_file, format!("{error}\n").as_bytes()).map_err(|e| e.to_string())?;
            prog.println(format!("cell {} seed {} failed: {error}", run.cell.name, run.seed));
            failed.push(Failure { cell: run.cell.name.clone(), seed: run.seed, error });
            return Ok(false);
        }
    };
    if error_file.exists() {
        let _ = std::fs::remove_file(&error_file);
    }
    let rec = ResultRecord {
        cell: run.cell.name.clone(),
        index: run.cell.index,
        seed: run.seed,
        axes: super::results::OrderedMap(info(run.cell).axes),
        config: cell_json(run.cell),
        metrics: result.metrics,
        per_class: result.per_class,
        extra: result.extra,
        curve: result.curve,
        steps: result.steps,
        wall_s: start.elapsed().as_secs_f64(),
        finished_at: unix_now(),
    };
    write_result(&run.dir.join("result.json"), &rec)?;
    refresh(plan)?;
    Ok(true)
}

/// `experiments report DIR`: the summary again from the folder alone. With `DIR/grid.toml`
/// (every grid run writes it) it is rebuilt from each (cell, seed)'s `result.json`, as `run`
/// rebuilds it, so the tasks of a job array, each of which rewrote results.jsonl as it ended,
/// leave one whole table; without it, from `DIR/results.jsonl`.
pub fn report(dir: &Path) -> Result<(String, Vec<PathBuf>), String> {
    match folder_plan(dir)? {
        Some(plan) => refresh(&plan),
        None => summarise(dir, super::results::read_jsonl(&dir.join("results.jsonl"))?),
    }
}

/// The plan of a results folder's `grid.toml` when it has one and `cells/`; `None` to read its
/// results.jsonl instead (no grid.toml, or one an older version wrote with keys this one no
/// longer reads, beside a results.jsonl).
fn folder_plan(dir: &Path) -> Result<Option<Plan>, String> {
    if !(dir.join("grid.toml").is_file() && dir.join("cells").is_dir()) {
        return Ok(None);
    }
    match read_grid_toml(dir) {
        Ok(plan) => Ok(Some(plan)),
        Err(_) if dir.join("results.jsonl").is_file() => Ok(None),
        Err(e) => Err(e),
    }
}

/// `experiments report DIR... --out MERGED`: one table from the results of the same grid run in
/// several folders (copied back from several machines). Each folder's finished (cell, seed)s are
/// read as `report` reads them; a cell whose configuration differs between folders is refused,
/// and a (cell, seed) finished in two folders is taken from the first.
pub fn merge(dirs: &[PathBuf], out: &Path) -> Result<(String, Vec<PathBuf>), String> {
    let same = |a: &Path, b: &Path| match (a.canonicalize(), b.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    };
    if let Some(d) = dirs.iter().find(|d| same(d, out)) {
        return Err(format!(
            "report --out {}: is one of the folders merged; merge into a new folder",
            d.display()
        ));
    }
    let mut records: Vec<ResultRecord> = Vec::new();
    let mut origin: Vec<(String, serde_json::Value, PathBuf)> = Vec::new();
    for dir in dirs {
        let recs = match folder_plan(dir)? {
            Some(plan) => collect(&plan)?,
            None => super::results::read_jsonl(&dir.join("results.jsonl"))?,
        };
        for r in recs {
            let key = super::results::training_config(&r.config);
            match origin.iter().find(|(c, _, _)| *c == r.cell) {
                Some((_, k, first)) if *k != key => {
                    return Err(format!(
                    "cell {}: {} and {} hold it with different configurations; merge only runs of one grid",
                    r.cell,
                    first.display(),
                    dir.display()
                ))
                }
                Some(_) => {}
                None => origin.push((r.cell.clone(), key, dir.clone())),
            }
            if !records.iter().any(|o| o.cell == r.cell && o.seed == r.seed) {
                records.push(r);
            }
        }
    }
    std::fs::create_dir_all(out).map_err(|e| format!("creating {}: {e}", out.display()))?;
    records.sort_by_key(|r| (r.index, r.seed));
    let mut files = vec![write_jsonl(out, &records)?];
    let (table, more) = summarise(out, records)?;
    files.extend(more);
    Ok((table, files))
}

/// The summary of `records` alone (cells and evaluations as the records give them).
fn summarise(dir: &Path, mut records: Vec<ResultRecord>) -> Result<(String, Vec<PathBuf>), String> {
    records.sort_by_key(|r| (r.index, r.seed));
    let mut cells: Vec<CellInfo> = Vec::new();
    // Every cell lists every evaluation any record has, as the grid's file gives them to all.
    let mut evals: Vec<String> = Vec::new();
    for (k, _) in records.iter().flat_map(|r| &r.extra.0) {
        if !evals.contains(k) {
            evals.push(k.clone());
        }
    }
    for r in &records {
        if !cells.iter().any(|c| c.name == r.cell) {
            cells.push(CellInfo {
                index: r.index,
                name: r.cell.clone(),
                axes: r.axes.0.clone(),
                evals: evals.clone(),
            });
        }
    }
    let last = records.iter().max_by_key(|r| r.finished_at);
    let config = last.map(|r| r.config.clone()).unwrap_or_default();
    let table: TableSpec = match config.get("table") {
        Some(t) => serde_json::from_value(t.clone()).map_err(|e| format!("{}: table: {e}", dir.display()))?,
        None => Default::default(),
    };
    let robustness = match config.get("robustness") {
        Some(t) => Some(
            serde_json::from_value(t.clone()).map_err(|e| format!("{}: robustness: {e}", dir.display()))?,
        ),
        None => None,
    };
    let title = config.get("title").and_then(|t| t.as_str()).unwrap_or_default().to_string();
    let scale = config.get("scale").and_then(|t| t.as_str()).unwrap_or("cpu").to_string();
    let steps: Vec<u64> = records.iter().map(|r| r.steps).collect();
    let mut seeds: Vec<u64> = records.iter().map(|r| r.seed).collect();
    seeds.sort_unstable();
    seeds.dedup();
    let stamp = last.map_or(unix_now(), |r| r.finished_at);
    let note = note(&scale, &steps, &seeds, stamp);
    let summary = Summary { title, table, cells, records: &records, note, robustness };
    let files = summary.write(dir)?;
    Ok((summary.table_md()?, files))
}
