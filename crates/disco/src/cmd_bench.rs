//! `disco bench`: prepare a dense sample, then time C cycles of it.

use std::time::Instant;

use anyhow::{Context, bail};
use serde::Serialize;

#[derive(clap::ValueEnum, Clone, Copy)]
pub enum Format {
    Json,
    Table,
}

#[derive(Serialize)]
struct Report {
    discs: usize,
    cycles: u64,
    /// Loaded contacts at the end of the timed run.
    contacts: usize,
    threads: usize,
    wall_s: f64,
    disc_cycles_per_s: f64,
    prepare_s: f64,
    coordination: f64,
    neighbor_rebuilds: u64,
    pairs: usize,
}

pub fn run(discs: usize, cycles: u64, threads: usize, seed: u64, format: Format) -> anyhow::Result<()> {
    // The sample's own range: fewer than 20 discs do not pack (2 overlapped at once), and
    // the upper bound is memory and time, refused before anything is allocated.
    disco_dem::engine::stability::disc_count(discs).map_err(|e| anyhow::anyhow!("--discs: {}", e.reason))?;
    if threads == 0 {
        bail!("--threads must be at least 1");
    }
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build()?;
    let t0 = Instant::now();
    let mut w = pool.install(|| disco_dem::prep::bench::dense_sample(discs, seed)).context("preparing the sample")?;
    // The neighbour list of a freshly tiled sample is part of its preparation.
    w.prepare();
    let prepare_s = t0.elapsed().as_secs_f64();
    let rebuilds0 = w.stats().rebuilds;
    let t1 = Instant::now();
    pool.install(|| w.run(cycles)).context("benchmark run")?;
    let wall_s = t1.elapsed().as_secs_f64();
    let contacts = w.contacts().filter(|c| c.force.fn_ > 0.0).count();
    let n = w.discs().len();
    let r = Report {
        discs: n,
        cycles,
        contacts,
        threads,
        wall_s,
        disc_cycles_per_s: n as f64 * cycles as f64 / wall_s,
        prepare_s,
        coordination: 2.0 * contacts as f64 / n as f64,
        neighbor_rebuilds: w.stats().rebuilds - rebuilds0,
        pairs: w.pairs().len(),
    };
    match format {
        Format::Json => println!("{}", serde_json::to_string(&r)?),
        Format::Table => {
            println!("discs               {}", r.discs);
            println!("cycles              {}", r.cycles);
            println!("threads             {}", r.threads);
            println!("contacts (loaded)   {}  (coordination {:.2})", r.contacts, r.coordination);
            println!("neighbour pairs     {}  ({} rebuilds while timed)", r.pairs, r.neighbor_rebuilds);
            println!("prepare             {:.2} s", r.prepare_s);
            println!("timed               {:.3} s", r.wall_s);
            println!("disc-cycles/s       {:.3e}", r.disc_cycles_per_s);
        }
    }
    Ok(())
}
