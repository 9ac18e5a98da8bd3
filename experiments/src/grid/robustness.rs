//! `[robustness]`: Robo3D's protocol inside a grid. The table expands, per cell, into one extra
//! evaluation `CORRUPTION/LEVEL` per corruption × level (the clean evaluation with `corrupt`
//! set, so every finished run is scored from its checkpoint like any `[extra_eval]`), and the
//! summary gains the robustness tables ([`robustness_md`]) and `robustness.csv`.
//!
//! ```toml
//! [robustness]
//! corruptions = "all"        # every corruption this build implements, or a list
//! levels = "all"             # or e.g. ["heavy"]
//! seed = 1205                # the corruptions' draws (Robo3D's seed)
//! eval = "main"              # the clean evaluation they copy and RR divides by
//! ```

use mixing::corrupt::{Corruption, Level};
use serde::{Deserialize, Serialize};
use toml::{Table, Value};

use super::doc;

/// `"all"`, one name, or a list of names.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Names {
    One(String),
    List(Vec<String>),
}

impl Default for Names {
    fn default() -> Self {
        Names::One("all".into())
    }
}

impl Names {
    /// The named values, `all` for every one of `every`; each once, in `every`'s order.
    fn resolve<T: Copy + PartialEq + std::str::FromStr<Err = mixing::Error>>(
        &self,
        key: &str,
        every: &[T],
    ) -> Result<Vec<T>, String> {
        let names: Vec<&str> = match self {
            Names::One(s) if s == "all" => return Ok(every.to_vec()),
            Names::One(s) => vec![s.as_str()],
            Names::List(v) => v.iter().map(String::as_str).collect(),
        };
        let mut picked = Vec::new();
        for n in names {
            picked.push(n.trim().parse::<T>().map_err(|e| format!("{key}: {e}"))?);
        }
        let out: Vec<T> = every.iter().copied().filter(|x| picked.contains(x)).collect();
        if out.is_empty() {
            return Err(format!("{key}: name at least one (or \"all\")"));
        }
        Ok(out)
    }
}

/// The typed `[robustness]` table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobustnessSpec {
    pub corruptions: Names,
    pub levels: Names,
    pub seed: u64,
    /// The clean evaluation: `main` or the name of an `[extra_eval]` (e.g. a training-density
    /// one, where thinning corruptions must be read at the CPU scale; README "Robustness").
    pub eval: String,
}

impl Default for RobustnessSpec {
    fn default() -> Self {
        Self {
            corruptions: Names::default(),
            levels: Names::default(),
            seed: frnet::eval::corrupted::ROBO3D_SEED,
            eval: "main".into(),
        }
    }
}

impl RobustnessSpec {
    /// The corruptions, in Robo3D's order; `all` is the eight.
    pub fn corruptions(&self) -> Result<Vec<Corruption>, String> {
        if self.corruptions == Names::default() {
            return Ok(Corruption::ALL.to_vec());
        }
        self.corruptions.resolve("robustness.corruptions", &Corruption::ALL)
    }

    pub fn levels(&self) -> Result<Vec<Level>, String> {
        self.levels.resolve("robustness.levels", &Level::ALL)
    }
}

/// The extra evaluation of `c` at `l`: Robo3D's folder path, `fog/heavy`, which `--set
/// extra_eval.fog/heavy.KEY=...` addresses (a `.` would split the key).
pub fn eval_name(c: Corruption, l: Level) -> String {
    format!("{c}/{l}")
}

/// The (corruption, level) of an evaluation named by [`eval_name`].
pub fn parse_eval_name(name: &str) -> Option<(Corruption, Level)> {
    let (c, l) = name.split_once('/')?;
    Some((c.parse().ok()?, l.parse().ok()?))
}

/// Writes `[robustness]`'s evaluations into a cell document's `extra_eval` (before `[eval]` is
/// merged under every extra evaluation): the clean evaluation's own keys, `corrupt`, then any
/// `[extra_eval."fog/heavy"]` the file writes over them.
pub fn expand(doc: &mut Table) -> Result<(), String> {
    let Some(v) = doc.get("robustness") else { return Ok(()) };
    let spec: RobustnessSpec =
        v.clone().try_into().map_err(|e: toml::de::Error| format!("robustness: {}", e.message().trim()))?;
    let (corruptions, levels) = (spec.corruptions()?, spec.levels()?);
    let extra = doc.entry("extra_eval").or_insert_with(|| Value::Table(Table::new()));
    let extra = extra.as_table_mut().ok_or("extra_eval: expected tables [extra_eval.NAME]")?;
    let base = match spec.eval.as_str() {
        "main" => Table::new(),
        name => extra.get(name).and_then(Value::as_table).cloned().ok_or_else(|| {
            format!(
                "robustness.eval: no [extra_eval.{name}] in the file (give \"main\" or an extra evaluation)"
            )
        })?,
    };
    for &c in &corruptions {
        for &l in &levels {
            let mut t = base.clone();
            let mut corrupt = Table::new();
            corrupt.insert("corruption".into(), Value::String(c.name().into()));
            corrupt.insert("level".into(), Value::String(l.name().into()));
            corrupt.insert("seed".into(), Value::Integer(spec.seed as i64));
            t.insert("corrupt".into(), Value::Table(corrupt));
            let name = eval_name(c, l);
            if let Some(Value::Table(own)) = extra.get(&name) {
                doc::merge(&mut t, own);
            }
            extra.insert(name, Value::Table(t));
        }
    }
    Ok(())
}
