//! Several jobs on one set of axes: one colour per job (never repeated, see
//! [`crate::style::palette`]), the legend naming what differs between them (e.g. `μ = 0.25`
//! for the jobs of a friction sweep).

use disco_runner::query::JobRow;
use disco_runner::table::Table;

use crate::chart::{Grid, Line, Panel};
use crate::history::{self, column_names};
use crate::style::palette;
use crate::{Result, data_err};

/// What tells jobs apart, as (name, value text) pairs: the resolved physics first (a value
/// set in `[material]` is as much the job's as one set in a matrix), then any other campaign
/// parameter.
fn properties(j: &JobRow) -> Vec<(String, String)> {
    let s = &j.spec;
    let mut v = vec![
        ("load_path".to_string(), s.load_path.clone()),
        ("mu".to_string(), format!("{}", s.material.mu)),
        ("kn_r".to_string(), format!("{:e}", s.material.kn_r)),
        ("sample".to_string(), crate::data::sample_label(s)),
        ("fidelity".to_string(), s.fidelity.as_str().to_string()),
    ];
    let known = ["load_path", "mu", "kn_r", "sample", "discs", "k0", "fidelity", "test", "remarks"];
    for (k, val) in &s.params {
        if !known.contains(&k.as_str()) {
            let t = match val {
                serde_json::Value::String(x) => x.clone(),
                other => other.to_string(),
            };
            v.push((k.clone(), t));
        }
    }
    v
}

fn property_label(name: &str, val: &str) -> String {
    match name {
        "mu" => format!("μ = {val}"),
        "kn_r" => format!("kn·r = {val}"),
        "load_path" | "sample" | "fidelity" => val.to_string(),
        _ => format!("{name} = {val}"),
    }
}

/// One legend label per job: the properties whose values differ between the jobs, then the
/// test name; the job id when nothing tells them apart.
pub fn labels(jobs: &[&JobRow]) -> Vec<String> {
    let props: Vec<Vec<(String, String)>> = jobs.iter().map(|j| properties(j)).collect();
    let get = |p: &[(String, String)], k: &str| p.iter().find(|(n, _)| n == k).map(|(_, v)| v.clone());
    let mut names: Vec<String> = props.iter().flatten().map(|(n, _)| n.clone()).collect();
    names.dedup();
    let mut seen = Vec::new();
    names.retain(|n| {
        let fresh = !seen.contains(n);
        seen.push(n.clone());
        fresh
    });
    let varied: Vec<&String> =
        names.iter().filter(|n| props.iter().any(|p| get(p, n) != get(&props[0], n))).collect();
    jobs.iter()
        .zip(&props)
        .map(|(j, p)| {
            let mut parts: Vec<String> = varied.iter().filter_map(|n| get(p, n).map(|v| property_label(n, &v))).collect();
            if let Some(t) = &j.test {
                parts.push(format!("test {t}"));
            }
            if parts.is_empty() { j.id.clone() } else { parts.join(", ") }
        })
        .collect()
}

/// Column `y` against `x` for every job, one line each. `jobs` pairs each job with its
/// extracts table.
pub fn overlay(jobs: &[(&JobRow, &Table)], x: &str, y: &str, title: &str) -> Result<Grid> {
    if jobs.is_empty() {
        return data_err("no jobs to overlay");
    }
    let rows: Vec<&JobRow> = jobs.iter().map(|(j, _)| *j).collect();
    let names = labels(&rows);
    let mut panel = Panel::new(title, history::describe(x), history::describe(y));
    for ((job, t), (label, c)) in jobs.iter().zip(names.into_iter().zip(palette(jobs.len()))) {
        let get = |name: &str| {
            history::values(t, name).ok_or_else(|| {
                crate::PlotError::Data(format!(
                    "unknown extract column `{name}` (job {}); valid columns: {}",
                    job.id,
                    column_names(t).join(", ")
                ))
            })
        };
        let (xs, ys) = (get(x)?, get(y)?);
        let pts: Vec<_> = xs.into_iter().zip(ys).collect();
        panel.lines.push(Line::new(label, c, &pts));
    }
    if !panel.has_data() {
        return data_err(format!("none of the {} jobs has values of `{y}` against `{x}` yet", jobs.len()));
    }
    Ok(Grid::single(panel, (820, 560)))
}
