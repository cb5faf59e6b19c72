//! `disco tradeoff`: the speed/accuracy study's table (and its cost-against-error plot) from a
//! database of finished jobs ([`disco_runner::tradeoff`]).

use std::path::Path;

use anyhow::Context;
use disco_runner::table::OutFormat;
use disco_runner::{store, tradeoff};

use crate::cmd_campaign::runtime;

/// Output format of the study table.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    Json,
    Csv,
    Table,
    /// Compact `mean ± sd | Δ ± se` cells of the chosen quantities, for the docs.
    Markdown,
}

pub fn run(
    db: &Path,
    campaign: Option<&str>,
    format: Format,
    quantities: &[String],
    plot_to: Option<&Path>,
    plot_case: Option<&str>,
    late: &[f64],
) -> anyhow::Result<()> {
    let window = match late {
        [] => tradeoff::LATE,
        [a, b] if a < b => (*a, *b),
        _ => anyhow::bail!("--late takes two strains FROM,TO with FROM < TO, e.g. 0.2,0.3"),
    };
    for q in quantities {
        if !tradeoff::QUANTITIES.contains(&q.as_str()) {
            anyhow::bail!("unknown quantity `{q}` (expected one of {})", tradeoff::QUANTITIES.join(", "));
        }
    }
    let logs = store::data_dir(db).join("logs");
    let runs = runtime()?.block_on(async {
        let pool = store::open_read_pool(db).await?;
        let r = tradeoff::runs(&pool, campaign, &logs, window).await;
        pool.close().await;
        r
    })?;
    if runs.is_empty() {
        anyhow::bail!("{}: no finished jobs{}", db.display(), campaign.map_or(String::new(), |c| format!(" in campaign `{c}`")));
    }
    let t = tradeoff::table(&runs);
    let q: Vec<&str> = quantities.iter().map(String::as_str).collect();
    match format {
        Format::Json => print!("{}", t.render(OutFormat::Json)),
        Format::Csv => print!("{}", t.render(OutFormat::Csv)),
        Format::Table => print!("{}", t.render(OutFormat::Table)),
        Format::Markdown => print!("{}", tradeoff::markdown(&t, &q)),
    }
    if let Some(p) = plot_to {
        let fig = disco_plot::tradeoff::cost_error(&t, plot_case, &q).context("plotting the study")?;
        let svg = disco_plot::canvas::svg(&fig).context("plotting the study")?;
        std::fs::write(p, svg).with_context(|| format!("writing {}", p.display()))?;
        eprintln!("wrote {}", p.display());
    }
    Ok(())
}
