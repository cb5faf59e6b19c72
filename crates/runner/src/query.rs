//! Read-side queries (read-only pool): status, friction angles, extracts, export to CSV.
//! Each returns a [`Table`] whose columns are the INTERFACE.md keys, in that order.

use std::path::Path;

use serde_json::Value;
use sqlx::sqlite::SqliteRow;
use sqlx::{Row, SqlitePool};

use crate::queue::JobStatus;
use crate::results::EXTRACT_REAL_COLUMNS;
use crate::store::StoreError;
use crate::table::{num, Table};

type R<T> = Result<T, StoreError>;

fn opt_text(r: &SqliteRow, c: &str) -> Value {
    r.try_get::<Option<String>, _>(c).ok().flatten().map(Value::String).unwrap_or(Value::Null)
}
fn opt_real(r: &SqliteRow, c: &str) -> Value {
    num(r.try_get::<Option<f64>, _>(c).ok().flatten())
}
fn opt_int(r: &SqliteRow, c: &str) -> Value {
    r.try_get::<Option<i64>, _>(c).ok().flatten().map(Value::from).unwrap_or(Value::Null)
}

/// The SQL that limits a query on `jobs j` to one campaign's jobs (one `?` to bind), or nothing.
pub(crate) fn scope(campaign: Option<&str>) -> &'static str {
    if campaign.is_some() { " AND j.id IN (SELECT job FROM campaign_jobs WHERE campaign = ?)" } else { "" }
}

/// `disco status` rows: job, status, phase (running jobs: starting, preparing, loading,
/// stopping), cycle and cycles_total (within the phase; of the loading for a finished job),
/// attempts, error (null unless failed), plus test, load_path and stage (where in its phase a
/// running job is) for humans.
pub async fn status(pool: &SqlitePool, campaign: Option<&str>) -> R<Table> {
    let sql = format!(
        "SELECT j.id, j.status, CASE WHEN j.status = 'running' THEN j.phase END AS phase, j.cycle, j.cycles_total,
                j.attempts, j.error, j.test, j.load_path, CASE WHEN j.status = 'running' THEN j.stage END AS stage
         FROM jobs j WHERE 1{} ORDER BY j.seq",
        scope(campaign)
    );
    let mut q = sqlx::query(sqlx::AssertSqlSafe(sql));
    if let Some(c) = campaign {
        q = q.bind(c);
    }
    let rows = q.fetch_all(pool).await?;
    let mut columns: Vec<String> = ["job", "status", "phase", "cycle", "cycles_total", "attempts", "error", "test", "load_path", "stage"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    let slurm = slurm_view(pool).await?;
    if slurm.is_some() {
        columns.extend(["slurm", "slurm_state", "node", "elapsed"].iter().map(|s| s.to_string()));
    }
    Ok(Table {
        columns,
        rows: rows
            .iter()
            .map(|r| {
                let status: String = r.try_get("status").unwrap_or_default();
                let id: String = r.try_get("id").unwrap_or_default();
                let mut row = vec![
                    Value::String(id.clone()),
                    Value::String(status.clone()),
                    opt_text(r, "phase"),
                    opt_int(r, "cycle"),
                    opt_int(r, "cycles_total"),
                    opt_int(r, "attempts"),
                    if JobStatus::parse(&status) == Some(JobStatus::Failed) { opt_text(r, "error") } else { Value::Null },
                    opt_text(r, "test"),
                    opt_text(r, "load_path"),
                    opt_text(r, "stage"),
                ];
                if let Some(m) = &slurm {
                    let cols = m.get(&id).cloned().unwrap_or_default();
                    row.extend(cols.into_iter().map(|c| c.map(Value::String).unwrap_or(Value::Null)));
                }
                row
            })
            .collect(),
    })
}

/// Slurm's last word on each job's task (`slurm`, `slurm_state`, `node`, `elapsed`), or
/// `None` when the database never sent a job to Slurm (the columns are then left out).
async fn slurm_view(pool: &SqlitePool) -> R<Option<std::collections::HashMap<String, [Option<String>; 4]>>> {
    let t: Option<String> = sqlx::query_scalar("SELECT name FROM sqlite_master WHERE type = 'table' AND name = 'slurm_tasks'")
        .fetch_optional(pool)
        .await?;
    if t.is_none() {
        return Ok(None);
    }
    let rows = sqlx::query("SELECT job, slurm_id, state, reason, node, elapsed, requeues FROM slurm_tasks").fetch_all(pool).await?;
    if rows.is_empty() {
        return Ok(None);
    }
    let mut m = std::collections::HashMap::new();
    for r in rows {
        let state: Option<String> = r.try_get("state")?;
        let reason: Option<String> = r.try_get("reason")?;
        let requeues: i64 = r.try_get("requeues")?;
        let mut st = state.map(|s| match &reason {
            Some(x) if s == "PENDING" => format!("{s} ({x})"),
            _ => s,
        });
        if requeues > 0 {
            st = st.map(|s| format!("{s}, requeued {requeues}x"));
        }
        let job: String = r.try_get("job")?;
        m.insert(job, [r.try_get("slurm_id")?, st, r.try_get("node")?, r.try_get("elapsed")?]);
    }
    Ok(Some(m))
}

/// The fidelity preset a job ran at and its measured error band (φ, γ), from its stored spec;
/// no band when the job overrode a knob of its preset.
fn fidelity_of(r: &SqliteRow) -> (Value, Value, Value) {
    let spec: Option<String> = r.try_get("spec").ok().flatten();
    let Some(v) = spec.and_then(|s| serde_json::from_str::<Value>(&s).ok()) else { return (Value::Null, Value::Null, Value::Null) };
    let fidelity = v.get("fidelity").cloned().unwrap_or(Value::Null);
    let band = (|| {
        let f: crate::spec::Fidelity = serde_json::from_value(v.get("fidelity")?.clone()).ok()?;
        let n: crate::numerics::Numerics = serde_json::from_value(v.get("numerics")?.clone()).ok()?;
        n.band(f)
    })();
    (fidelity, num(band.map(|b| b.phi_deg)), num(band.map(|b| b.gamma)))
}

/// One row per job: friction angles and steady-state fabric from `job_summaries`.
pub async fn friction_angles(pool: &SqlitePool, campaign: Option<&str>) -> R<Table> {
    let sql = format!(
        "SELECT j.id, j.test, j.load_path, j.mu, j.kn_r, j.status, j.spec, s.phi_max_deg, s.phi_inf_deg, s.gamma_inf,
                s.e_inf, s.a_inf, s.a_n_inf, s.a_t_inf, s.phi_inf_se_deg, s.eps_t_from, s.eps_t_to,
                s.gamma_inf_all, s.eps_t_peak, s.steady_note
         FROM jobs j LEFT JOIN job_summaries s ON s.job = j.id WHERE 1{} ORDER BY j.seq",
        scope(campaign)
    );
    let mut q = sqlx::query(sqlx::AssertSqlSafe(sql));
    if let Some(c) = campaign {
        q = q.bind(c);
    }
    let rows = q.fetch_all(pool).await?;
    let columns = [
        "job", "test", "load_path", "mu", "phi_mu_deg", "kn_r", "status", "phi_max_deg", "phi_inf_deg", "gamma_inf",
        "e_inf", "a_inf", "a_n_inf", "a_t_inf", "phi_inf_se_deg", "eps_t_from", "eps_t_to", "fidelity",
        "gamma_inf_all", "eps_t_peak", "steady_note", "phi_band_deg", "gamma_band",
    ];
    Ok(Table {
        columns: columns.iter().map(|s| s.to_string()).collect(),
        rows: rows
            .iter()
            .map(|r| {
                let mu = r.try_get::<Option<f64>, _>("mu").ok().flatten();
                let (fidelity, phi_band, gamma_band) = fidelity_of(r);
                vec![
                    opt_text(r, "id"),
                    opt_text(r, "test"),
                    opt_text(r, "load_path"),
                    num(mu),
                    num(mu.map(|m| m.atan().to_degrees())),
                    opt_real(r, "kn_r"),
                    opt_text(r, "status"),
                    opt_real(r, "phi_max_deg"),
                    opt_real(r, "phi_inf_deg"),
                    opt_real(r, "gamma_inf"),
                    opt_real(r, "e_inf"),
                    opt_real(r, "a_inf"),
                    opt_real(r, "a_n_inf"),
                    opt_real(r, "a_t_inf"),
                    opt_real(r, "phi_inf_se_deg"),
                    opt_real(r, "eps_t_from"),
                    opt_real(r, "eps_t_to"),
                    fidelity,
                    opt_real(r, "gamma_inf_all"),
                    opt_real(r, "eps_t_peak"),
                    opt_text(r, "steady_note"),
                    phi_band,
                    gamma_band,
                ]
            })
            .collect(),
    })
}

/// Resolve a user's job reference: exact id, unique id prefix, or test name (unique).
pub async fn resolve_job(pool: &SqlitePool, r: &str) -> R<String> {
    let exact: Option<String> = sqlx::query_scalar("SELECT id FROM jobs WHERE id = ?").bind(r).fetch_optional(pool).await?;
    if let Some(id) = exact {
        return Ok(id);
    }
    let like = format!("{}%", r.replace(['%', '_'], ""));
    for (what, sql) in [
        ("id prefix", "SELECT id FROM jobs WHERE id LIKE ? ORDER BY seq"),
        ("test", "SELECT id FROM jobs WHERE test = ? ORDER BY seq"),
    ] {
        let arg = if what == "test" { r.to_string() } else { like.clone() };
        let ids: Vec<String> = sqlx::query_scalar(sql).bind(arg).fetch_all(pool).await?;
        match ids.len() {
            0 => continue,
            1 => return Ok(ids[0].clone()),
            n => {
                return Err(StoreError::Other(format!(
                    "job `{r}` is ambiguous: {n} jobs match by {what} ({})",
                    ids.join(", ")
                )))
            }
        }
    }
    Err(StoreError::Other(format!("no job `{r}` (give a job id, a unique id prefix or a test name)")))
}

/// Extract rows of one job in cycle order (INTERFACE.md keys).
pub async fn extracts(pool: &SqlitePool, job: &str) -> R<Table> {
    let id = resolve_job(pool, job).await?;
    let sql = format!(
        "SELECT cycle, {}, quasi_static FROM extracts WHERE job = ? ORDER BY cycle",
        EXTRACT_REAL_COLUMNS.join(", ")
    );
    let rows = sqlx::query(sqlx::AssertSqlSafe(sql)).bind(&id).fetch_all(pool).await?;
    let mut columns = vec!["cycle".to_string()];
    columns.extend(EXTRACT_REAL_COLUMNS.iter().map(|s| s.to_string()));
    columns.push("quasi_static".into());
    Ok(Table {
        columns,
        rows: rows
            .iter()
            .map(|r| {
                let mut v = vec![opt_int(r, "cycle")];
                v.extend(EXTRACT_REAL_COLUMNS.iter().map(|c| opt_real(r, c)));
                v.push(
                    r.try_get::<Option<i64>, _>("quasi_static")
                        .ok()
                        .flatten()
                        .map(|b| Value::Bool(b != 0))
                        .unwrap_or(Value::Null),
                );
                v
            })
            .collect(),
    })
}

/// Generic dump of a query as a table (column names from the result).
async fn dump(pool: &SqlitePool, sql: &str, campaign: Option<&str>) -> R<Table> {
    let mut q = sqlx::query(sqlx::AssertSqlSafe(sql.to_string()));
    if let Some(c) = campaign {
        q = q.bind(c);
    }
    let rows = q.fetch_all(pool).await?;
    Ok(rows_table(&rows))
}

/// Rows as a table, columns named by the result, each cell an integer, real, text or null.
fn rows_table(rows: &[SqliteRow]) -> Table {
    use sqlx::Column;
    let columns: Vec<String> = match rows.first() {
        Some(r) => r.columns().iter().map(|c| c.name().to_string()).collect(),
        None => Vec::new(),
    };
    let out = rows
        .iter()
        .map(|r| {
            (0..columns.len())
                .map(|i| {
                    if let Ok(Some(x)) = r.try_get::<Option<i64>, _>(i) {
                        Value::from(x)
                    } else if let Ok(Some(x)) = r.try_get::<Option<f64>, _>(i) {
                        num(Some(x))
                    } else if let Ok(Some(x)) = r.try_get::<Option<String>, _>(i) {
                        Value::String(x)
                    } else {
                        Value::Null
                    }
                })
                .collect()
        })
        .collect();
    Table { columns, rows: out }
}

/// Write `jobs.csv`, `status.csv`, `friction_angles.csv`, `stages.csv`, `extracts.csv`
/// (all jobs, with a `job` column), `histograms.csv` and `job_summaries.csv` into `dir`.
/// Returns the files written.
pub async fn export(pool: &SqlitePool, campaign: Option<&str>, dir: &Path) -> R<Vec<std::path::PathBuf>> {
    std::fs::create_dir_all(dir).map_err(|e| StoreError::Other(format!("{}: {e}", dir.display())))?;
    let sc = if campaign.is_some() { " WHERE job IN (SELECT job FROM campaign_jobs WHERE campaign = ?)" } else { "" };
    let xcols = EXTRACT_REAL_COLUMNS.join(", ");
    let tables: Vec<(&str, Table)> = vec![
        ("status.csv", status(pool, campaign).await?),
        ("friction_angles.csv", friction_angles(pool, campaign).await?),
        (
            "jobs.csv",
            dump(
                pool,
                &format!(
                    "SELECT j.id AS job, j.test, j.load_path, j.mu, j.kn_r, j.status, j.spec FROM jobs j WHERE 1{} ORDER BY j.seq",
                    scope(campaign)
                ),
                campaign,
            )
            .await?,
        ),
        ("stages.csv", dump(pool, &format!("SELECT * FROM stages{sc} ORDER BY job, stage"), campaign).await?),
        (
            "extracts.csv",
            dump(pool, &format!("SELECT job, cycle, stage, {xcols}, quasi_static FROM extracts{sc} ORDER BY job, cycle"), campaign)
                .await?,
        ),
        ("histograms.csv", dump(pool, &format!("SELECT * FROM histograms{sc} ORDER BY job, cycle, bin"), campaign).await?),
        ("job_summaries.csv", dump(pool, &format!("SELECT * FROM job_summaries{sc} ORDER BY job"), campaign).await?),
    ];
    let mut written = Vec::new();
    for (name, t) in tables {
        let p = dir.join(name);
        std::fs::write(&p, t.to_csv()).map_err(|e| StoreError::Other(format!("{}: {e}", p.display())))?;
        written.push(p);
    }
    Ok(written)
}

/// A job as stored: id, test, load path, status and its resolved spec.
#[derive(Debug, Clone)]
pub struct JobRow {
    pub id: String,
    pub test: Option<String>,
    pub load_path: String,
    pub status: String,
    pub spec: crate::spec::JobSpec,
}

/// Every job (of a campaign, if given) in submission order, with its spec.
pub async fn jobs(pool: &SqlitePool, campaign: Option<&str>) -> R<Vec<JobRow>> {
    let sql = format!("SELECT j.id, j.test, j.load_path, j.status, j.spec FROM jobs j WHERE 1{} ORDER BY j.seq", scope(campaign));
    let mut q = sqlx::query(sqlx::AssertSqlSafe(sql));
    if let Some(c) = campaign {
        q = q.bind(c);
    }
    let mut out = Vec::new();
    for r in q.fetch_all(pool).await? {
        let id: String = r.try_get("id")?;
        let spec: String = r.try_get("spec")?;
        let spec = serde_json::from_str(&spec)
            .map_err(|e| StoreError::Other(format!("job {id}: stored spec does not parse: {e}")))?;
        out.push(JobRow { test: r.try_get("test")?, load_path: r.try_get("load_path")?, status: r.try_get("status")?, spec, id });
    }
    Ok(out)
}

/// A stored campaign: name, description, the file's text.
#[derive(Debug, Clone)]
pub struct CampaignRow {
    pub name: String,
    pub description: Option<String>,
    pub path: Option<String>,
    pub source: String,
}

/// Campaigns in the database, oldest submission first.
pub async fn campaigns(pool: &SqlitePool) -> R<Vec<CampaignRow>> {
    let rows = sqlx::query("SELECT name, description, path, source FROM campaigns ORDER BY submitted_at, name").fetch_all(pool).await?;
    rows.iter()
        .map(|r| {
            Ok(CampaignRow {
                name: r.try_get("name")?,
                description: r.try_get("description")?,
                path: r.try_get("path")?,
                source: r.try_get("source")?,
            })
        })
        .collect()
}

/// The stages of a job (resolved id), in order.
pub async fn stages(pool: &SqlitePool, job: &str) -> R<Vec<crate::results::StageEvent>> {
    let rows = sqlx::query("SELECT stage, name, start_cycle, end_cycle, end_reason FROM stages WHERE job = ? ORDER BY stage")
        .bind(job)
        .fetch_all(pool)
        .await?;
    rows.iter()
        .map(|r| {
            Ok(crate::results::StageEvent {
                index: r.try_get::<i64, _>("stage")? as u32,
                name: r.try_get("name")?,
                start_cycle: r.try_get::<i64, _>("start_cycle")? as u64,
                end_cycle: r.try_get::<Option<i64>, _>("end_cycle")?.map(|c| c as u64),
                end_reason: r.try_get("end_reason")?,
            })
        })
        .collect()
}

/// The orientation histogram of a job (resolved id) at an extract's cycle, by bin.
pub async fn histograms(pool: &SqlitePool, job: &str, cycle: u64) -> R<Vec<crate::results::Histogram>> {
    let rows = sqlx::query("SELECT bin, theta, count, fn_mean, ft_mean, l_mean FROM histograms WHERE job = ? AND cycle = ? ORDER BY bin")
        .bind(job)
        .bind(cycle as i64)
        .fetch_all(pool)
        .await?;
    rows.iter()
        .map(|r| {
            Ok(crate::results::Histogram {
                bin: r.try_get::<i64, _>("bin")? as u32,
                theta: r.try_get("theta")?,
                count: r.try_get::<i64, _>("count")? as u64,
                fn_mean: r.try_get("fn_mean")?,
                ft_mean: r.try_get("ft_mean")?,
                l_mean: r.try_get("l_mean")?,
            })
        })
        .collect()
}

/// The stored summary of a job (resolved id) as a one-row table with the columns the
/// database has (empty when the job has none yet).
pub async fn job_summary(pool: &SqlitePool, job: &str) -> R<Table> {
    let rows = sqlx::query("SELECT * FROM job_summaries WHERE job = ?").bind(job).fetch_all(pool).await?;
    Ok(rows_table(&rows))
}

/// A regime an extract should be in, as bounds on extract columns: `column<=value` or
/// `column>=value`, comma-separated (`quasi-static` is [`Regime::QUASI_STATIC`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Regime {
    /// (column, upper bound?, value).
    pub bounds: Vec<(String, bool, f64)>,
}

impl Regime {
    /// Quasi-static shear: inertial number I ≤ 1e-3 (dense granular flow is rate-independent
    /// below it: GDR MiDi 2004, da Cruz et al. 2005) and no more than 5% of |σn| carried by the
    /// global damping's body force.
    pub const QUASI_STATIC: &'static str = "inertial_number<=1e-3,damping_stress_ratio<=0.05";

    pub fn parse(spec: &str) -> Result<Regime, String> {
        let spec = if spec == "quasi-static" { Regime::QUASI_STATIC } else { spec };
        let mut bounds = Vec::new();
        for part in spec.split(',').map(str::trim).filter(|p| !p.is_empty()) {
            let (col, upper, val) = if let Some((c, v)) = part.split_once("<=") {
                (c, true, v)
            } else if let Some((c, v)) = part.split_once(">=") {
                (c, false, v)
            } else {
                return Err(format!("regime bound `{part}`: write COLUMN<=VALUE or COLUMN>=VALUE"));
            };
            let col = col.trim();
            if !EXTRACT_REAL_COLUMNS.contains(&col) {
                return Err(format!("regime bound `{part}`: no extract column `{col}` (columns: {})", EXTRACT_REAL_COLUMNS.join(", ")));
            }
            let v: f64 = val.trim().parse().map_err(|_| format!("regime bound `{part}`: `{}` is not a number", val.trim()))?;
            bounds.push((col.to_string(), upper, v));
        }
        if bounds.is_empty() {
            return Err("an empty regime: give bounds such as inertial_number<=1e-3, or `quasi-static`".into());
        }
        Ok(Regime { bounds })
    }

    /// Append `outside_regime` to an extracts table: null inside, else the bounds broken
    /// (`inertial_number=2.1e-3>1e-3; …`); a missing value breaks nothing.
    pub fn flag(&self, t: &mut Table) {
        let idx: Vec<Option<usize>> = self.bounds.iter().map(|(c, _, _)| t.columns.iter().position(|x| x == c)).collect();
        for row in &mut t.rows {
            let broken: Vec<String> = self
                .bounds
                .iter()
                .zip(&idx)
                .filter_map(|((c, upper, v), i)| {
                    let x = row.get((*i)?)?.as_f64()?;
                    let out = if *upper { x > *v } else { x < *v };
                    out.then(|| format!("{c}={x:.3e}{}{v:e}", if *upper { ">" } else { "<" }))
                })
                .collect();
            row.push(if broken.is_empty() { Value::Null } else { Value::String(broken.join("; ")) });
        }
        t.columns.push("outside_regime".into());
    }
}

#[cfg(test)]
mod regime_tests {
    use super::*;

    #[test]
    fn regime_bounds_flag_the_extracts_outside_and_bad_specs_are_refused() {
        let r = Regime::parse("quasi-static").unwrap();
        assert_eq!(r.bounds.len(), 2);
        let mut t = Table {
            columns: vec!["cycle".into(), "inertial_number".into(), "damping_stress_ratio".into()],
            rows: vec![
                vec![1.into(), num(Some(5e-4)), num(Some(0.01))],
                vec![2.into(), num(Some(2e-3)), num(Some(0.3))],
                vec![3.into(), Value::Null, num(Some(0.01))],
            ],
        };
        r.flag(&mut t);
        assert_eq!(t.columns.last().unwrap(), "outside_regime");
        assert_eq!(t.rows[0][3], Value::Null);
        let s = t.rows[1][3].as_str().unwrap();
        assert!(s.contains("inertial_number=2.000e-3>1e-3") && s.contains("damping_stress_ratio"), "{s}");
        assert_eq!(t.rows[2][3], Value::Null);
        let low = Regime::parse("gamma>=3.5").unwrap();
        assert_eq!(low.bounds, vec![("gamma".to_string(), false, 3.5)]);
        assert!(Regime::parse("speed<=1").unwrap_err().contains("no extract column `speed`"));
        assert!(Regime::parse("gamma=3").unwrap_err().contains("COLUMN<=VALUE"));
        assert!(Regime::parse("gamma<=x").unwrap_err().contains("not a number"));
        assert!(Regime::parse("").is_err());
    }
}
