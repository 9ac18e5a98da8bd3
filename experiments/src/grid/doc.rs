//! TOML document surgery for run files: dotted paths, `--set` values, key-by-key merges, and
//! finding the line a key was written on (for error messages and the grid's axis order).

use toml::{Table, Value};

/// `semi.mixer` → `["semi", "mixer"]` (quotes and spaces around segments dropped).
pub fn split_path(s: &str) -> Vec<String> {
    s.split('.').map(|p| p.trim().trim_matches('"').trim_matches('\'').to_string()).collect()
}

pub fn dotted(path: &[String]) -> String {
    path.join(".")
}

pub fn get<'a>(t: &'a Table, path: &[String]) -> Option<&'a Value> {
    let (last, init) = path.split_last()?;
    let mut cur = t;
    for k in init {
        cur = cur.get(k)?.as_table()?;
    }
    cur.get(last)
}

/// Sets `path` to `v`, creating the tables on the way; a non-table on the way is an error.
pub fn set(t: &mut Table, path: &[String], v: Value) -> Result<(), String> {
    let (last, init) = path.split_last().ok_or("empty key")?;
    let mut cur = t;
    for (i, k) in init.iter().enumerate() {
        let slot = cur.entry(k.clone()).or_insert_with(|| Value::Table(Table::new()));
        cur = slot.as_table_mut().ok_or_else(|| format!("`{}` is not a table", dotted(&path[..=i])))?;
    }
    cur.insert(last.clone(), v);
    Ok(())
}

pub fn remove(t: &mut Table, path: &[String]) -> Option<Value> {
    let (last, init) = path.split_last()?;
    let mut cur = t;
    for k in init {
        cur = cur.get_mut(k)?.as_table_mut()?;
    }
    cur.remove(last)
}

/// Writes `over` into `base`: tables merge key by key, every other value replaces.
pub fn merge(base: &mut Table, over: &Table) {
    for (k, v) in over {
        match (base.get_mut(k), v) {
            (Some(Value::Table(b)), Value::Table(o)) => merge(b, o),
            _ => {
                base.insert(k.clone(), v.clone());
            }
        }
    }
}

/// The non-table values of `t` (arrays and empty tables included) with their paths.
pub fn leaves(t: &Table, prefix: &mut Vec<String>, out: &mut Vec<(Vec<String>, Value)>) {
    for (k, v) in t {
        prefix.push(k.clone());
        match v {
            Value::Table(sub) if !sub.is_empty() => leaves(sub, prefix, out),
            _ => out.push((prefix.clone(), v.clone())),
        }
        prefix.pop();
    }
}

/// A `--set` value: a TOML value (`5`, `[0,1]`, `"x"`, `{k = 3}`), or else the bare string.
pub fn parse_value(text: &str) -> Value {
    match format!("v = {text}").parse::<Table>() {
        Ok(mut t) if t.len() == 1 => t.remove("v").unwrap_or_else(|| Value::String(text.into())),
        _ => Value::String(text.to_string()),
    }
}

/// `key.path=value` → (path, value).
pub fn parse_set(arg: &str) -> Result<(Vec<String>, Value), String> {
    let (key, value) = arg.split_once('=').ok_or_else(|| format!("--set {arg}: expected key.path=value"))?;
    let path = split_path(key);
    if path.iter().any(String::is_empty) {
        return Err(format!("--set {arg}: `{}` is not a key path", key.trim()));
    }
    Ok((path, parse_value(value.trim())))
}

/// 1-based line and column of byte `offset` of `src`.
pub fn line_col(src: &str, offset: usize) -> (usize, usize) {
    let before = &src[..offset.min(src.len())];
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, col)
}

/// The path a line of `src` defines (a `[header]` or a `key = value` under the current header),
/// with the header the line is under.
fn line_paths(src: &str) -> Vec<(usize, Vec<String>)> {
    let mut header: Vec<String> = Vec::new();
    let mut out = Vec::new();
    for (i, raw) in src.lines().enumerate() {
        let line = raw.trim();
        if let Some(rest) = line.strip_prefix('[') {
            let inner = rest.trim_start_matches('[');
            if let Some(end) = inner.find(']') {
                header = split_path(&inner[..end]);
                out.push((i + 1, header.clone()));
            }
        } else if let Some((k, _)) = line.split_once('=') {
            if line.starts_with(|c: char| c.is_alphanumeric() || "_-\"'".contains(c)) {
                let mut p = header.clone();
                p.extend(split_path(k));
                out.push((i + 1, p));
            }
        }
    }
    out
}

/// The line `path` is written on: its own key or header, else the inline table or header that
/// holds it; `None` when the file does not mention it.
pub fn key_line(src: &str, path: &[String]) -> Option<usize> {
    if let Some(l) = exact_line(src, path) {
        return Some(l);
    }
    line_paths(src).iter().rev().find(|(_, p)| !p.is_empty() && path.starts_with(p)).map(|(l, _)| *l)
}

/// The line of `path`'s own key or header, if the file writes it.
pub fn exact_line(src: &str, path: &[String]) -> Option<usize> {
    line_paths(src).into_iter().find(|(_, p)| p == path).map(|(l, _)| l)
}

/// The first line whose key (last segment) is `name`.
pub fn line_of_key_named(src: &str, name: &str) -> Option<usize> {
    line_paths(src).into_iter().find(|(_, p)| p.last().is_some_and(|k| k == name)).map(|(l, _)| l)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_and_paths() {
        assert_eq!(parse_value("5"), Value::Integer(5));
        assert_eq!(parse_value("smoke"), Value::String("smoke".into()));
        assert_eq!(parse_value("[0,1]"), Value::Array(vec![Value::Integer(0), Value::Integer(1)]));
        assert_eq!(parse_value("0.01"), Value::Float(0.01));
        let (p, v) = parse_set("loop.steps=5").unwrap();
        assert_eq!((p, v), (vec!["loop".to_string(), "steps".to_string()], Value::Integer(5)));
        assert!(parse_set("nokey").is_err());
        let mut t = Table::new();
        set(&mut t, &split_path("a.b.c"), Value::Integer(1)).unwrap();
        assert_eq!(get(&t, &split_path("a.b.c")), Some(&Value::Integer(1)));
        assert!(set(&mut t, &split_path("a.b.c.d"), Value::Integer(1)).is_err());
        assert_eq!(line_col("a\nbc\nd", 4), (2, 3));
    }

    #[test]
    fn finds_lines() {
        let src =
            "title = 'x'\n[semi]\nmixer = 'none'\n[grid]\nsemi.fraction = [0.1]\n[e.k]\nknn = { k = 3 }\n";
        assert_eq!(key_line(src, &split_path("semi.mixer")), Some(3));
        assert_eq!(key_line(src, &split_path("grid.semi.fraction")), Some(5));
        assert_eq!(key_line(src, &split_path("e.k.knn.k")), Some(7));
        assert_eq!(key_line(src, &split_path("semi.other")), Some(2));
        assert_eq!(key_line(src, &split_path("nope")), None);
        assert_eq!(line_of_key_named(src, "mixer"), Some(3));
    }
}
