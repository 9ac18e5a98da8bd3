//! Result files: one `result.json` per finished (cell, seed), written atomically, and
//! `results.jsonl` rebuilt from them; a (cell, seed) is finished iff its result.json parses.

use std::fmt;
use std::marker::PhantomData;
use std::path::{Path, PathBuf};

use frnet::data::io::atomic_write;
use frnet::eval::EvalReport;
use serde::de::{MapAccess, Visitor};
use serde::ser::SerializeMap;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// A JSON object that keeps its key order (classes, axes) through a write and a read.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct OrderedMap<V>(pub Vec<(String, V)>);

impl<V> OrderedMap<V> {
    pub fn get(&self, key: &str) -> Option<&V> {
        self.0.iter().find(|(k, _)| k == key).map(|(_, v)| v)
    }
}

impl<V: Serialize> Serialize for OrderedMap<V> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut m = s.serialize_map(Some(self.0.len()))?;
        for (k, v) in &self.0 {
            m.serialize_entry(k, v)?;
        }
        m.end()
    }
}

impl<'de, V: Deserialize<'de>> Deserialize<'de> for OrderedMap<V> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Vis<V>(PhantomData<V>);
        impl<'de, V: Deserialize<'de>> Visitor<'de> for Vis<V> {
            type Value = OrderedMap<V>;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("an object")
            }
            fn visit_map<A: MapAccess<'de>>(self, mut a: A) -> Result<Self::Value, A::Error> {
                let mut out = Vec::new();
                while let Some((k, v)) = a.next_entry()? {
                    out.push((k, v));
                }
                Ok(OrderedMap(out))
            }
        }
        d.deserialize_map(Vis(PhantomData))
    }
}

/// The scores of one evaluation, fractions in 0..1.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// 3D mIoU over the classes present (mmdet3d), `SegReport::miou_present`.
    pub miou: f64,
    pub miou_sk_api: f64,
    /// mmdet3d `acc_cls`: mean recall over the classes in the ground truth.
    pub macc: f64,
    /// Overall point accuracy.
    pub oacc: f64,
    /// Per-pixel models: mIoU of the 2D image and of points labelled by their own pixel.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub miou_2d: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub miou_nearest: Option<f64>,
}

impl Metrics {
    pub fn of(r: &EvalReport, names: &[&str]) -> Self {
        let p = r.report(names);
        Self {
            miou: p.miou_present,
            miou_sk_api: p.miou_sk_api,
            macc: p.macc_present,
            oacc: p.overall_acc,
            miou_2d: r.pixels.as_ref().map(|m| m.report(names).miou_present),
            miou_nearest: r.nearest.as_ref().map(|m| m.report(names).miou_present),
        }
    }

    /// A metric by its table name (`miou`, ..., `miou_nearest`).
    pub fn get(&self, name: &str) -> Option<f64> {
        match name {
            "miou" => Some(self.miou),
            "miou_sk_api" => Some(self.miou_sk_api),
            "macc" => Some(self.macc),
            "oacc" => Some(self.oacc),
            "miou_2d" => self.miou_2d,
            "miou_nearest" => self.miou_nearest,
            _ => None,
        }
    }
}

/// Training curves: `[step, value]` pairs.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Curve {
    pub loss: Vec<(u64, f64)>,
    pub val: Vec<(u64, f64)>,
    /// Mean-teacher steps: the teacher's mean confidence on unlabeled points, the share of
    /// pseudo-labels kept, and their precision against the unlabeled ground truth where it
    /// exists (empty for supervised runs).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub confidence: Vec<(u64, f64)>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub kept: Vec<(u64, f64)>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub precision: Vec<(u64, f64)>,
}

impl Curve {
    /// The loss of every logged step and the evaluated model's validation mIoU (present
    /// classes), read back from a run's `events.jsonl`, so a resumed cell has its whole curve.
    pub fn from_events(path: &Path) -> Result<Self, String> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let mut curve = Curve::default();
        let mut evaluated: Option<String> = None;
        for line in text.lines() {
            let e: serde_json::Value =
                serde_json::from_str(line).map_err(|e| format!("{}: bad line ({e})", path.display()))?;
            let step = e["step"].as_u64().unwrap_or(0);
            match e["type"].as_str() {
                Some("start") => {
                    let teacher = e["kind"] == "mean_teacher";
                    evaluated = Some(if teacher { "teacher" } else { "student" }.to_string());
                }
                Some("step") => {
                    if let Some(l) = e["loss"]["total"].as_f64().filter(|l| l.is_finite()) {
                        curve.loss.push((step, l));
                    }
                    let semi = &e["semi"];
                    for (key, series) in [
                        ("teacher_confidence", &mut curve.confidence),
                        ("pseudo_kept", &mut curve.kept),
                        ("pseudo_precision", &mut curve.precision),
                    ] {
                        if let Some(v) = semi[key].as_f64().filter(|v| v.is_finite()) {
                            series.push((step, v));
                        }
                    }
                }
                Some("eval") if evaluated.as_deref() == e["model"].as_str() => {
                    if let Some(m) = e["miou_present"].as_f64().filter(|m| m.is_finite()) {
                        curve.val.push((step, m));
                    }
                }
                _ => {}
            }
        }
        Ok(curve)
    }
}

/// What an executor hands back for one (cell, seed).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CellResult {
    pub metrics: Metrics,
    pub per_class: OrderedMap<Option<f64>>,
    pub extra: OrderedMap<Metrics>,
    pub curve: Curve,
    pub steps: u64,
}

/// One `result.json`, and one line of `results.jsonl`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ResultRecord {
    pub cell: String,
    pub index: usize,
    pub seed: u64,
    pub axes: OrderedMap<serde_json::Value>,
    /// The resolved cell document.
    pub config: serde_json::Value,
    pub metrics: Metrics,
    pub per_class: OrderedMap<Option<f64>>,
    pub extra: OrderedMap<Metrics>,
    pub curve: Curve,
    pub steps: u64,
    pub wall_s: f64,
    pub finished_at: u64,
}

impl ResultRecord {
    /// The metrics of evaluation `eval` (`main` or an extra evaluation's name).
    pub fn eval(&self, eval: &str) -> Option<&Metrics> {
        if eval == "main" {
            Some(&self.metrics)
        } else {
            self.extra.get(eval)
        }
    }
}

pub fn result_path(out: &Path, cell: &str, seed: u64) -> PathBuf {
    super::plan::run_dir(out, cell, seed).join("result.json")
}

/// The record at `path` if it exists and parses.
pub fn read_result(path: &Path) -> Option<ResultRecord> {
    let text = std::fs::read_to_string(path).ok()?;
    serde_json::from_str(&text).ok()
}

/// The keys of a config that only shape the presentation or the place of a run: changing them
/// does not invalidate finished results (`robustness` acts through the `extra_eval`s it writes).
const PRESENTATION: [&str; 7] = ["title", "table", "output", "seeds", "scale", "slurm", "robustness"];

/// The extra evaluations score the final checkpoint and leave training alone: a change there
/// re-scores a finished result (see [`stale_evals`]) instead of invalidating it.
const EVALUATION: &str = "extra_eval";

/// What training a record's model depended on: its configuration without the presentation,
/// the place and the extra evaluations (two folders of one grid agree on it cell by cell).
pub fn training_config(config: &serde_json::Value) -> serde_json::Value {
    comparable(config)
}

fn comparable(config: &serde_json::Value) -> serde_json::Value {
    let mut c = config.clone();
    if let Some(o) = c.as_object_mut() {
        for k in PRESENTATION.iter().chain([&EVALUATION]) {
            o.remove(*k);
        }
    }
    c
}

/// The extra evaluations of `config` (the cell document now) that `rec` lacks or scored with
/// other settings, by name. The merged tables are compared as written: spelling out a default
/// (`tta = false`) scores again, a default changed in code does not.
pub fn stale_evals(rec: &ResultRecord, config: &serde_json::Value) -> Vec<String> {
    let Some(now) = config.get(EVALUATION).and_then(|v| v.as_object()) else { return Vec::new() };
    let then = rec.config.get(EVALUATION);
    now.iter()
        .filter(|(name, eval)| {
            rec.extra.get(name).is_none() || then.and_then(|t| t.get(name.as_str())) != Some(eval)
        })
        .map(|(name, _)| name.clone())
        .collect()
}

/// `rec` as the file now has it: only the extra evaluations `config` (the cell document) names,
/// scored with its settings, so a removed or not yet re-scored evaluation shows nowhere.
pub fn current_evals(mut rec: ResultRecord, config: &serde_json::Value) -> ResultRecord {
    let stale = stale_evals(&rec, config);
    let now = config.get(EVALUATION).and_then(|v| v.as_object());
    let keep = |name: &str| now.is_some_and(|n| n.contains_key(name)) && !stale.iter().any(|s| s == name);
    rec.extra.0.retain(|(name, _)| keep(name));
    if let Some(o) = rec.config.as_object_mut() {
        let evals: serde_json::Map<String, serde_json::Value> = now
            .into_iter()
            .flatten()
            .filter(|(name, _)| keep(name))
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect();
        if evals.is_empty() {
            o.remove(EVALUATION);
        } else {
            o.insert(EVALUATION.to_string(), serde_json::Value::Object(evals));
        }
    }
    rec
}

/// `rec` with the extra evaluations `scored` (made under `config`'s settings) in place of
/// any it held under those names.
pub fn with_evals(
    mut rec: ResultRecord,
    scored: Vec<(String, Metrics)>,
    config: &serde_json::Value,
) -> ResultRecord {
    let now = config.get(EVALUATION);
    for (name, m) in scored {
        match rec.extra.0.iter_mut().find(|(k, _)| *k == name) {
            Some(slot) => slot.1 = m,
            None => rec.extra.0.push((name.clone(), m)),
        }
        if let (Some(o), Some(eval)) = (rec.config.as_object_mut(), now.and_then(|n| n.get(&name))) {
            let evals = o.entry(EVALUATION).or_insert_with(|| serde_json::json!({}));
            if let Some(e) = evals.as_object_mut() {
                e.insert(name, eval.clone());
            }
        }
    }
    rec
}

/// The finished record of (cell, seed) under `out`, if any; one made with another
/// configuration is an error.
pub fn finished(
    out: &Path,
    cell: &str,
    seed: u64,
    config: &serde_json::Value,
) -> Result<Option<ResultRecord>, String> {
    let path = result_path(out, cell, seed);
    let Some(rec) = read_result(&path) else { return Ok(None) };
    if comparable(&rec.config) != comparable(config) {
        return Err(format!(
            "cell {cell} seed {seed}: {} was made with another configuration: use another --out, or \
             delete {} to rerun it",
            path.display(),
            path.parent().unwrap_or(out).display()
        ));
    }
    Ok(Some(rec))
}

pub fn write_result(path: &Path, rec: &ResultRecord) -> Result<(), String> {
    let mut bytes = serde_json::to_vec_pretty(rec).map_err(|e| e.to_string())?;
    bytes.push(b'\n');
    atomic_write(path, &bytes).map_err(|e| e.to_string())
}

/// Writes `OUT/results.jsonl`: one line per record, in the order given.
pub fn write_jsonl(out: &Path, records: &[ResultRecord]) -> Result<PathBuf, String> {
    let mut text = String::new();
    for r in records {
        text.push_str(&serde_json::to_string(r).map_err(|e| e.to_string())?);
        text.push('\n');
    }
    let path = out.join("results.jsonl");
    atomic_write(&path, text.as_bytes()).map_err(|e| e.to_string())?;
    Ok(path)
}

/// Every record of a `results.jsonl`; a bad line is an error naming it.
pub fn read_jsonl(path: &Path) -> Result<Vec<ResultRecord>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("reading {}: {e}", path.display()))?;
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| serde_json::from_str(l).map_err(|e| format!("{}: line {}: {e}", path.display(), i + 1)))
        .collect()
}

/// Unix seconds now.
pub fn unix_now() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs())
}
