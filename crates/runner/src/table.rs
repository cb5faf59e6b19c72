//! Row sets printed as JSON (one array of objects, keys in column order), CSV or an aligned
//! terminal table. Every query and `check` produces a [`Table`], so the three formats agree.

use serde_json::Value;

#[derive(Debug, Clone, Default, PartialEq)]
pub struct Table {
    pub columns: Vec<String>,
    pub rows: Vec<Vec<Value>>,
}

/// Output format of a table.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OutFormat {
    Json,
    Csv,
    Table,
}

fn cell_text(v: &Value) -> String {
    match v {
        Value::Null => String::new(),
        Value::String(s) => s.clone(),
        Value::Number(n) => n.to_string(),
        Value::Bool(b) => b.to_string(),
        other => other.to_string(),
    }
}

impl Table {
    pub fn render(&self, f: OutFormat) -> String {
        match f {
            OutFormat::Json => self.to_json(),
            OutFormat::Csv => self.to_csv(),
            OutFormat::Table => self.to_aligned(),
        }
    }

    /// One JSON array of objects; keys in column order, NaN/∞ as null.
    pub fn to_json(&self) -> String {
        let mut out = String::from("[");
        for (i, r) in self.rows.iter().enumerate() {
            out.push_str(if i == 0 { "\n  {" } else { ",\n  {" });
            for (j, (c, v)) in self.columns.iter().zip(r).enumerate() {
                if j > 0 {
                    out.push_str(", ");
                }
                out.push_str(&Value::String(c.clone()).to_string());
                out.push_str(": ");
                out.push_str(&v.to_string());
            }
            out.push('}');
        }
        out.push_str(if self.rows.is_empty() { "]\n" } else { "\n]\n" });
        out
    }

    pub fn to_csv(&self) -> String {
        let mut w = csv::Writer::from_writer(Vec::new());
        let _ = w.write_record(&self.columns);
        for r in &self.rows {
            let _ = w.write_record(r.iter().map(cell_text));
        }
        String::from_utf8(w.into_inner().unwrap_or_default()).unwrap_or_default()
    }

    /// Aligned columns: numbers right-aligned, floats with 4 significant digits.
    pub fn to_aligned(&self) -> String {
        let cells: Vec<Vec<String>> = self
            .rows
            .iter()
            .map(|r| {
                r.iter()
                    .map(|v| match v {
                        Value::Null => "-".to_string(),
                        Value::Number(n) if n.is_f64() => {
                            let x = n.as_f64().unwrap_or(f64::NAN);
                            if x != 0.0 && (x.abs() >= 1e5 || x.abs() < 1e-3) {
                                format!("{x:.3e}")
                            } else {
                                format!("{x:.4}")
                            }
                        }
                        other => cell_text(other),
                    })
                    .collect()
            })
            .collect();
        let mut width: Vec<usize> = self.columns.iter().map(|c| c.chars().count()).collect();
        for r in &cells {
            for (j, c) in r.iter().enumerate() {
                if j < width.len() {
                    width[j] = width[j].max(c.chars().count());
                }
            }
        }
        let mut out = String::new();
        let line = |out: &mut String, items: &[String], right: &dyn Fn(usize) -> bool| {
            let parts: Vec<String> = items
                .iter()
                .enumerate()
                .map(|(j, s)| {
                    let w = width.get(j).copied().unwrap_or(0);
                    if right(j) { format!("{s:>w$}") } else { format!("{s:<w$}") }
                })
                .collect();
            out.push_str(parts.join("  ").trim_end());
            out.push('\n');
        };
        let numeric = |j: usize| {
            self.rows.iter().all(|r| matches!(r.get(j), Some(Value::Number(_)) | Some(Value::Null)))
                && !self.rows.is_empty()
        };
        line(&mut out, &self.columns, &numeric);
        let rule: Vec<String> = width.iter().map(|w| "-".repeat(*w)).collect();
        line(&mut out, &rule, &|_| false);
        for r in &cells {
            line(&mut out, r, &numeric);
        }
        out
    }
}

/// A JSON number from an optional f64 (non-finite → null).
pub fn num(v: Option<f64>) -> Value {
    v.and_then(serde_json::Number::from_f64).map(Value::Number).unwrap_or(Value::Null)
}
