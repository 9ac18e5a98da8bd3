//! Cell names: `key=value` joined by `,` in axis order, sanitised, stable across runs.

use std::path::{Path, PathBuf};

use toml::Value;

use super::plan::Axis;

/// A value as cell-name text: floats shortest round-trip (`0.01`, `1.0`), strings bare, arrays
/// and tables as compact TOML.
pub fn value_text(v: &serde_json::Value) -> String {
    fn inner(v: &serde_json::Value, top: bool) -> String {
        use serde_json::Value as J;
        match v {
            J::Null => "null".into(),
            J::Bool(b) => b.to_string(),
            J::Number(n) if n.is_f64() => format!("{:?}", n.as_f64().unwrap_or(f64::NAN)),
            J::Number(n) => n.to_string(),
            J::String(s) if top => s.clone(),
            J::String(s) => format!("{s:?}"),
            J::Array(a) => format!("[{}]", a.iter().map(|x| inner(x, false)).collect::<Vec<_>>().join(",")),
            J::Object(o) => {
                let parts: Vec<String> = o.iter().map(|(k, x)| format!("{k}={}", inner(x, false))).collect();
                format!("{{{}}}", parts.join(","))
            }
        }
    }
    inner(v, true)
}

pub fn toml_text(v: &Value) -> String {
    value_text(&serde_json::to_value(v).unwrap_or(serde_json::Value::Null))
}

fn sanitize(s: &str) -> String {
    s.chars().map(|c| if c.is_ascii_alphanumeric() || "._=,+-".contains(c) { c } else { '_' }).collect()
}

/// Every cell's name in grid order (first axis slowest); `base` with no axes. Names that
/// sanitising made equal get `+` and a hash of their unsanitised text.
pub fn cell_names(axes: &[Axis]) -> Vec<String> {
    let total: usize = axes.iter().map(|a| a.values.len()).product();
    let raw: Vec<String> = (0..total)
        .map(|index| {
            let mut rem = index;
            let mut parts = vec![String::new(); axes.len()];
            for (k, a) in axes.iter().enumerate().rev() {
                parts[k] = format!("{}={}", a.key, toml_text(&a.values[rem % a.values.len()]));
                rem /= a.values.len();
            }
            if parts.is_empty() {
                "base".to_string()
            } else {
                parts.join(",")
            }
        })
        .collect();
    let clean: Vec<String> = raw.iter().map(|r| sanitize(r)).collect();
    clean
        .iter()
        .zip(&raw)
        .map(|(c, r)| {
            if clean.iter().filter(|x| *x == c).count() > 1 {
                let h = r
                    .bytes()
                    .fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ b as u64).wrapping_mul(0x100_0000_01b3));
                format!("{c}+{:08x}", h as u32)
            } else {
                c.clone()
            }
        })
        .collect()
}

/// Each cell's run folder for `seed`.
pub fn run_dir(out: &Path, cell: &str, seed: u64) -> PathBuf {
    out.join("cells").join(cell).join(format!("seed-{seed}"))
}
