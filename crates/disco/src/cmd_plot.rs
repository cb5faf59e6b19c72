//! `disco plot`: read a result table from the database (read-only, as `disco query` does),
//! draw it with `plot.rs` and write the SVG file. Nothing is written on any error.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use disco_runner::{query, store};

use crate::cmd_campaign::runtime;
use crate::plot;

/// The file to write: `output`, or `default` in the current directory. Only `.svg`.
fn output_path(output: Option<&Path>, default: String) -> anyhow::Result<PathBuf> {
    let p = output.map(Path::to_path_buf).unwrap_or_else(|| PathBuf::from(default));
    let svg = p.extension().and_then(|e| e.to_str()).is_some_and(|e| e.eq_ignore_ascii_case("svg"));
    if !svg {
        bail!("{}: only SVG output is supported (give a file name ending in .svg)", p.display());
    }
    Ok(p)
}

fn write(path: &Path, svg: &str) -> anyhow::Result<()> {
    std::fs::write(path, svg).with_context(|| format!("writing {}", path.display()))?;
    eprintln!("wrote {}", path.display());
    Ok(())
}

fn file_name(db: &Path) -> String {
    db.file_name().map(|f| f.to_string_lossy().into_owned()).unwrap_or_else(|| db.display().to_string())
}

/// `disco plot --db DB friction-angles [-o FILE.svg]` (default `friction-angles.svg`).
pub fn friction_angles(db: &Path, output: Option<&Path>) -> anyhow::Result<()> {
    let out = output_path(output, "friction-angles.svg".into())?;
    let t = runtime()?.block_on(async {
        let pool = store::open_read_pool(db).await?;
        let t = query::friction_angles(&pool, None).await;
        pool.close().await;
        t
    })?;
    let svg = plot::friction_angles_svg(&t, &format!("Friction angles, {}", file_name(db)))
        .with_context(|| format!("plotting the friction angles of {}", db.display()))?;
    let inf = t.columns.iter().position(|c| c == "phi_inf_deg");
    if inf.is_some_and(|i| t.rows.iter().all(|r| r.get(i).is_none_or(|v| v.is_null()))) {
        eprintln!("note: no finished job reached a steady state, so there is no φ_∞ series");
    }
    write(&out, &svg)
}

/// `disco plot --db DB extracts --job JOB --x COL --y COL[,COL…] [-o FILE.svg]`
/// (default `extracts-JOB.svg`).
pub fn extracts(db: &Path, job: &str, x: &str, ys: &[String], output: Option<&Path>) -> anyhow::Result<()> {
    let safe: String =
        job.chars().map(|c| if c.is_ascii_alphanumeric() || "-_.".contains(c) { c } else { '_' }).collect();
    let out = output_path(output, format!("extracts-{safe}.svg"))?;
    let (id, t) = runtime()?.block_on(async {
        let pool = store::open_read_pool(db).await?;
        let r = async {
            let id = query::resolve_job(&pool, job).await?;
            let t = query::extracts(&pool, &id).await?;
            Ok::<_, store::StoreError>((id, t))
        }
        .await;
        pool.close().await;
        r
    })?;
    let caption = if id == job { format!("Job {id}") } else { format!("Job {id} ({job})") };
    let svg = plot::extracts_svg(&t, x, ys, &caption).with_context(|| format!("plotting the extracts of job {id}"))?;
    write(&out, &svg)
}
