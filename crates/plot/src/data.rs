//! What the figures read from a results database (read-only pool): the runner's tables by
//! name, a sample label per job for grouping, the extracts a rose figure shows, snapshots.

use disco_runner::query::{self, JobRow};
use disco_runner::spec::JobSpec;
use disco_runner::table::Table;
use disco_runner::{Snapshot, snapshot};
use serde_json::Value;
use sqlx::SqlitePool;

use crate::history::{JobFacts, values};
use crate::rose::{Coefficients, Column};
use crate::style::number;
use crate::{Result, data_err};

/// A short name of a job's sample, for telling samples apart in a legend: the distribution,
/// its disc count when scaled, and K0 when anisotropic.
pub fn sample_label(spec: &JobSpec) -> String {
    let s = &spec.sample;
    let mut out = s.source.clone();
    if let Some(n) = s.discs {
        out.push_str(&format!(" ×{n}"));
    }
    if s.k0 != 1.0 {
        out.push_str(&format!(", K0 = {}", s.k0));
    }
    out
}

/// The `friction-angles` table with a `sample` column (see [`sample_label`]).
pub async fn friction_table(pool: &SqlitePool, campaign: Option<&str>) -> Result<Table> {
    let mut t = query::friction_angles(pool, campaign).await?;
    let jobs = query::jobs(pool, campaign).await?;
    let ij = t.columns.iter().position(|c| c == "job");
    t.columns.push("sample".into());
    for r in &mut t.rows {
        let id = ij.and_then(|i| r.get(i)).and_then(Value::as_str).unwrap_or_default().to_string();
        let label = jobs.iter().find(|j| j.id == id).map(|j| sample_label(&j.spec));
        r.push(label.map(Value::String).unwrap_or(Value::Null));
    }
    Ok(t)
}

/// Steady-state facts of a job for its history figures, read by column name (a database
/// without `phi_inf_se_deg` simply has no error band).
pub async fn facts(pool: &SqlitePool, job: &str) -> Result<JobFacts> {
    let t = query::job_summary(pool, job).await?;
    let get = |c: &str| t.columns.iter().position(|x| x == c).and_then(|i| t.rows.first()?.get(i)).and_then(number);
    Ok(JobFacts {
        phi_inf_deg: get("phi_inf_deg"),
        phi_inf_se_deg: get("phi_inf_se_deg"),
        eps_t_window: get("eps_t_from").zip(get("eps_t_to")),
    })
}

/// Which extracts (or snapshots) a figure shows.
#[derive(Debug, Clone, PartialEq, Default)]
pub enum Pick {
    /// The figure's default.
    #[default]
    Default,
    /// These cycles exactly.
    Cycles(Vec<u64>),
    /// The first row at or past each deviatoric strain εt.
    EpsT(Vec<f64>),
}

/// Row indices of `t` (extract-like: `cycle` and `eps_t` columns) chosen by `pick`;
/// `default` gives the rows of [`Pick::Default`].
pub fn pick_rows(t: &Table, pick: &Pick, what: &str, default: impl Fn(&Table) -> Vec<usize>) -> Result<Vec<usize>> {
    if t.rows.is_empty() {
        return data_err(format!("the job has no {what} yet"));
    }
    let cycles: Vec<Option<f64>> = values(t, "cycle").unwrap_or_default();
    let eps: Vec<Option<f64>> = values(t, "eps_t").unwrap_or_default();
    let mut out = Vec::new();
    match pick {
        Pick::Default => out = default(t),
        Pick::Cycles(cs) => {
            for &c in cs {
                match cycles.iter().position(|x| *x == Some(c as f64)) {
                    Some(i) => out.push(i),
                    None => {
                        let near = cycles.iter().flatten().min_by(|a, b| (*a - c as f64).abs().total_cmp(&(*b - c as f64).abs()));
                        return data_err(format!(
                            "the job has no {what} at cycle {c}{}",
                            near.map(|n| format!(" (nearest: cycle {n})")).unwrap_or_default()
                        ));
                    }
                }
            }
        }
        Pick::EpsT(xs) => {
            for &x in xs {
                match eps.iter().position(|e| e.is_some_and(|e| e >= x)) {
                    Some(i) => out.push(i),
                    None => {
                        let top = eps.iter().flatten().copied().fold(f64::NEG_INFINITY, f64::max);
                        return data_err(format!("no {what} reaches εt = {x} (the largest is εt = {})", crate::style::short(top)));
                    }
                }
            }
        }
    }
    out.dedup();
    Ok(out)
}

/// Default rose extracts: the first, the peak of sin φ, and the last (distinct ones).
pub fn default_rose_rows(t: &Table) -> Vec<usize> {
    let n = t.rows.len();
    let sin = values(t, "sin_phi").unwrap_or_default();
    let peak = sin.iter().enumerate().filter_map(|(i, v)| v.map(|v| (i, v))).max_by(|a, b| a.1.total_cmp(&b.1)).map(|p| p.0);
    let mut v = vec![0];
    v.extend(peak);
    v.push(n - 1);
    v.sort();
    v.dedup();
    v
}

/// Heading of an extract row: its εt (percent) and cycle.
pub fn row_title(t: &Table, i: usize) -> String {
    let get = |c: &str| values(t, c).and_then(|v| v.get(i).copied().flatten());
    let eps = get("eps_t").map(|e| format!("εt = {:.2}%", 100.0 * e)).unwrap_or_else(|| "εt unknown".into());
    match get("cycle") {
        Some(c) => format!("{eps} (cycle {c})"),
        None => eps,
    }
}

/// The rose columns of rows `rows` of a job's extracts.
pub async fn rose_columns(pool: &SqlitePool, job: &str, t: &Table, rows: &[usize]) -> Result<Vec<Column>> {
    let mut out = Vec::new();
    for &i in rows {
        let get = |c: &str| values(t, c).and_then(|v| v.get(i).copied().flatten());
        let cycle = get("cycle").unwrap_or(0.0) as u64;
        let c = Coefficients {
            a: get("a"),
            theta_a: get("theta_a"),
            b: get("b"),
            theta_b: get("theta_b"),
            f_n0: get("f_n0"),
            a_n: get("a_n"),
            theta_f: get("theta_f"),
            a_t: get("a_t"),
            theta_t: get("theta_t"),
            a_w: get("a_w"),
        };
        out.push(Column { title: row_title(t, i), bins: query::histograms(pool, job, cycle).await?, c });
    }
    Ok(out)
}

/// The snapshot of a job chosen by `pick` (default: the last one).
pub async fn pick_snapshot(pool: &SqlitePool, job: &JobRow, pick: &Pick) -> Result<(Snapshot, String)> {
    let list = snapshot::list(pool, &job.id).await?;
    if list.rows.is_empty() {
        return data_err(format!(
            "job {} has no stored configurations; add `snapshots = \"stage_end\"` (or a list of strains) to the campaign's [extract] table and run it again (its jobs then get new ids)",
            job.id
        ));
    }
    let rows = pick_rows(&list, pick, "snapshot", |t| vec![t.rows.len() - 1])?;
    let i = rows[0];
    let cycle = values(&list, "cycle").and_then(|v| v[i]).unwrap_or(0.0) as u64;
    Ok((snapshot::load(pool, &job.id, cycle).await?, row_title(&list, i)))
}

/// A job's caption name: its test and load path, or its id.
pub fn job_name(j: &JobRow) -> String {
    match &j.test {
        Some(t) => format!("test {t} ({}, μ = {})", j.load_path, j.spec.material.mu),
        None => format!("job {} ({}, μ = {})", j.id, j.load_path, j.spec.material.mu),
    }
}
