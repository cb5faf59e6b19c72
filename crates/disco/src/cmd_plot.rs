//! `disco plot` and `disco report`: read what a figure needs from the database (read-only, as
//! `disco query` does), draw it with `disco-plot`, write the file. Nothing is written on any
//! error.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use disco_plot::canvas::{self, Figure, Format};
use disco_plot::data::{self, Pick};
use disco_plot::{forces, friction, history, overlay, report, rose};
use disco_runner::{query, store};
use sqlx::SqlitePool;

use crate::cmd_campaign::runtime;

/// The file to write: `output`, or `default` in the current directory; `.svg` or `.png`.
fn output_path(output: Option<&Path>, default: String) -> anyhow::Result<(PathBuf, Format)> {
    let p = output.map(Path::to_path_buf).unwrap_or_else(|| PathBuf::from(default));
    match Format::of_path(&p) {
        Some(f) => Ok((p, f)),
        None => bail!("{}: give a file name ending in .svg or .png", p.display()),
    }
}

fn write(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    std::fs::write(path, bytes).with_context(|| format!("writing {}", path.display()))?;
    eprintln!("wrote {}", path.display());
    Ok(())
}

fn draw(fig: &impl Figure, out: &Path, format: Format) -> anyhow::Result<()> {
    let r = canvas::render(fig, format)?;
    write(out, r.bytes())
}

fn file_name(db: &Path) -> String {
    db.file_name().map(|f| f.to_string_lossy().into_owned()).unwrap_or_else(|| db.display().to_string())
}

/// A job reference as a file-name part.
fn safe(job: &str) -> String {
    job.chars().map(|c| if c.is_ascii_alphanumeric() || "-_.".contains(c) { c } else { '_' }).collect()
}

/// Run `f` on a read-only pool of `db`, closing it after.
fn with_pool<T>(db: &Path, f: impl AsyncFnOnce(&SqlitePool) -> anyhow::Result<T>) -> anyhow::Result<T> {
    runtime()?.block_on(async {
        let pool = store::open_read_pool(db).await?;
        let r = f(&pool).await;
        pool.close().await;
        r
    })
}

/// A job by reference, with its row.
async fn job_row(pool: &SqlitePool, job: &str) -> anyhow::Result<query::JobRow> {
    let id = query::resolve_job(pool, job).await?;
    let jobs = query::jobs(pool, None).await?;
    jobs.into_iter().find(|j| j.id == id).with_context(|| format!("job {id} vanished"))
}

/// `--at` / `--eps-t` as a [`Pick`].
pub fn pick(at: &[u64], eps_t: &[f64]) -> anyhow::Result<Pick> {
    Ok(match (at.is_empty(), eps_t.is_empty()) {
        (true, true) => Pick::Default,
        (false, true) => Pick::Cycles(at.to_vec()),
        (true, false) => Pick::EpsT(eps_t.to_vec()),
        (false, false) => bail!("give --at or --eps-t, not both"),
    })
}

/// `disco plot --db DB friction-angles [-o FILE]` (default `friction-angles.svg`).
pub fn friction_angles(db: &Path, output: Option<&Path>) -> anyhow::Result<()> {
    let (out, format) = output_path(output, "friction-angles.svg".into())?;
    let t = with_pool(db, async |pool| Ok(data::friction_table(pool, None).await?))?;
    let fig = friction::friction_angles(&t, &format!("Friction angles, {}", file_name(db)))
        .with_context(|| format!("plotting the friction angles of {}", db.display()))?;
    let inf = t.columns.iter().position(|c| c == "phi_inf_deg");
    if inf.is_some_and(|i| t.rows.iter().all(|r| r.get(i).is_none_or(|v| v.is_null()))) {
        eprintln!("note: no finished job reached a steady state, so there is no φ_∞ series");
    }
    draw(&fig, &out, format)
}

/// `disco plot --db DB extracts --job JOB --x COL --y COL[,COL…] [-o FILE]`
/// (default `extracts-JOB.svg`).
pub fn extracts(db: &Path, job: &str, x: &str, ys: &[String], output: Option<&Path>) -> anyhow::Result<()> {
    let (out, format) = output_path(output, format!("extracts-{}.svg", safe(job)))?;
    let (id, t) = with_pool(db, async |pool| {
        let id = query::resolve_job(pool, job).await?;
        Ok((id.clone(), query::extracts(pool, &id).await?))
    })?;
    let caption = if id == job { format!("Job {id}") } else { format!("Job {id} ({job})") };
    let fig = history::extracts(&t, x, ys, &caption).with_context(|| format!("plotting the extracts of job {id}"))?;
    draw(&fig, &out, format)
}

/// `disco plot --db DB history --job JOB [--figure NAME] [-o FILE]` (default
/// `history-JOB.svg`): all history figures, or one.
pub fn history(db: &Path, job: &str, which: &str, output: Option<&Path>) -> anyhow::Result<()> {
    let (out, format) = output_path(output, format!("history-{}.svg", safe(job)))?;
    let (row, t, facts) = with_pool(db, async |pool| {
        let row = job_row(pool, job).await?;
        let t = query::extracts(pool, &row.id).await?;
        let facts = data::facts(pool, &row.id).await?;
        Ok((row, t, facts))
    })?;
    let name = data::job_name(&row);
    let fig = if which == "all" { history::sheet(&t, &facts, &name) } else { history::named(&t, which, &facts, &name) }
        .with_context(|| format!("plotting the history of job {}", row.id))?;
    draw(&fig, &out, format)
}

/// `disco plot --db DB overlay [--jobs J,…] [--campaign NAME] [--x COL] [--y COL] [-o FILE]`
/// (default `overlay-Y.svg`): one line per job.
pub fn overlay(
    db: &Path,
    jobs: &[String],
    campaign: Option<&str>,
    x: &str,
    y: &str,
    output: Option<&Path>,
) -> anyhow::Result<()> {
    let (out, format) = output_path(output, format!("overlay-{}.svg", safe(y)))?;
    let (rows, tables) = with_pool(db, async |pool| {
        let all = query::jobs(pool, campaign).await?;
        let mut rows = Vec::new();
        if jobs.is_empty() {
            rows = all;
        } else {
            for j in jobs {
                let id = query::resolve_job(pool, j).await?;
                rows.extend(all.iter().find(|r| r.id == id).cloned());
            }
        }
        let mut tables = Vec::new();
        for r in &rows {
            tables.push(query::extracts(pool, &r.id).await?);
        }
        Ok((rows, tables))
    })?;
    let pairs: Vec<_> = rows.iter().zip(&tables).collect();
    let what = format!("{} against {}", history::describe(y), history::describe(x));
    let title = match campaign {
        Some(c) => format!("{what}, campaign {c}"),
        None => format!("{what}, {}", file_name(db)),
    };
    let fig = overlay::overlay(&pairs, x, y, &title).context("plotting the overlay")?;
    draw(&fig, &out, format)
}

/// `disco plot --db DB rose --job JOB [--at C,…|--eps-t X,…] [-o FILE]` (default `rose-JOB.svg`).
pub fn rose(db: &Path, job: &str, pick: Pick, output: Option<&Path>) -> anyhow::Result<()> {
    let (out, format) = output_path(output, format!("rose-{}.svg", safe(job)))?;
    let (row, cols) = with_pool(db, async |pool| {
        let row = job_row(pool, job).await?;
        let t = query::extracts(pool, &row.id).await?;
        let rows = data::pick_rows(&t, &pick, "extracts", data::default_rose_rows)?;
        let cols = data::rose_columns(pool, &row.id, &t, &rows).await?;
        Ok((row, cols))
    })?;
    let fig = rose::Roses::new(format!("Rose diagrams, {}", data::job_name(&row)), cols, Some(row.spec.material.mu))
        .with_context(|| format!("plotting the rose diagrams of job {}", row.id))?;
    draw(&fig, &out, format)
}

/// `disco plot --db DB forces --job JOB [--at C|--eps-t X] [-o FILE]` (default `forces-JOB.svg`).
pub fn forces(db: &Path, job: &str, pick: Pick, output: Option<&Path>) -> anyhow::Result<()> {
    let (out, format) = output_path(output, format!("forces-{}.svg", safe(job)))?;
    let (row, snap, at) = with_pool(db, async |pool| {
        let row = job_row(pool, job).await?;
        let (s, at) = data::pick_snapshot(pool, &row, &pick).await?;
        Ok((row, s, at))
    })?;
    let fig = forces::ForceChains::new(format!("Force chains, {}, {at}", data::job_name(&row)), snap)
        .with_context(|| format!("plotting the force chains of job {}", row.id))?;
    draw(&fig, &out, format)
}

/// `disco report --db DB [--campaign NAME] [-o FILE.html]` (default `report.html`).
pub fn report(db: &Path, campaign: Option<&str>, output: Option<&Path>) -> anyhow::Result<()> {
    let out = output.map(Path::to_path_buf).unwrap_or_else(|| PathBuf::from("report.html"));
    let ext_ok = out.extension().and_then(|e| e.to_str()).is_some_and(|e| e.eq_ignore_ascii_case("html") || e.eq_ignore_ascii_case("htm"));
    if !ext_ok {
        bail!("{}: the report is HTML (give a file name ending in .html)", out.display());
    }
    let t0 = std::time::Instant::now();
    let data = with_pool(db, async |pool| Ok(report::gather(pool, &file_name(db), campaign).await?))?;
    let html = report::render(&data).context("writing the report")?;
    write(&out, html.as_bytes())?;
    eprintln!("{} jobs, {:.1} MB, {:.2} s", data.jobs.len(), html.len() as f64 / 1e6, t0.elapsed().as_secs_f64());
    Ok(())
}
