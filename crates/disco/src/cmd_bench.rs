//! `disco bench`: prepare a dense sample, then time C cycles of it; or (`--feature-costs`)
//! time each optional feature of a scene against the bare kernel.

use std::io::Write;
use std::path::Path;
use std::time::Instant;

use anyhow::{Context, bail};
use serde::Serialize;

use disco_dem::World;

#[derive(clap::ValueEnum, Clone, Copy)]
pub enum Format {
    Json,
    Table,
}

/// What `disco bench` was asked to do besides timing.
pub struct Options<'a> {
    pub phases: bool,
    /// Add a shear-like velocity field of this amplitude (contact damping, no global damping), so that
    /// contacts slide and the neighbour list rebuilds while timed.
    pub shake: f64,
    pub write_lammps: Option<&'a Path>,
}

/// Milliseconds per cycle in each phase (`--phases`).
#[derive(Serialize)]
struct Phases {
    forces_ms: f64,
    integrate_ms: f64,
    checks_ms: f64,
    rebuild_ms: f64,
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
    /// Peak resident memory of the process (sample preparation included), MiB.
    peak_rss_mib: Option<f64>,
    /// Bytes per disc of the scene's state (see [`World::memory_bytes`]).
    state_bytes_per_disc: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    phases: Option<Phases>,
    /// The scene's time step, global damping α (1/time), neighbour skin, and friction.
    dt: f64,
    alpha: f64,
    skin: f64,
    mu: f64,
    /// kn·r of the disc types (None if their stiffness is given as kn).
    kn_r: Option<f64>,
    /// FNV-1a digest of every bit of the dynamic state after the run: equal for any thread
    /// count (the determinism check of `scripts/bench.sh`).
    state_digest: String,
}

pub fn run(discs: usize, cycles: u64, threads: usize, seed: u64, format: Format, opts: Options) -> anyhow::Result<()> {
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
    if let Some(path) = opts.write_lammps {
        write_lammps(&w, path).with_context(|| format!("writing {}", path.display()))?;
    }
    if opts.shake > 0.0 {
        for k in 0..w.discs().len() {
            let d = w.discs().kin[k];
            w.set_velocity(k, [d.vx + opts.shake * (d.y * 0.1).sin(), d.vy + opts.shake * (d.x * 0.1).cos()]);
        }
        w.set_contact_damping(1e-7);
        w.set_global_damping(0.0);
        w.prepare();
    }
    let rebuilds0 = w.stats().rebuilds;
    w.set_phase_timing(opts.phases);
    let t1 = Instant::now();
    pool.install(|| w.run(cycles)).context("benchmark run")?;
    let wall_s = t1.elapsed().as_secs_f64();
    let contacts = w.contacts().filter(|c| c.force.fn_ > 0.0).count();
    let n = w.discs().len();
    let phases = w.phase_times().map(|p| {
        let per = |x: f64| 1e3 * x / p.cycles.max(1) as f64;
        Phases { forces_ms: per(p.forces_s), integrate_ms: per(p.integrate_s), checks_ms: per(p.checks_s), rebuild_ms: per(p.rebuild_s) }
    });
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
        peak_rss_mib: peak_rss_mib(),
        state_bytes_per_disc: w.memory_bytes() as f64 / n as f64,
        phases,
        state_digest: format!("{:016x}", w.state_digest()),
        dt: w.params().dt,
        alpha: w.params().alpha,
        skin: w.params().skin,
        mu: w.types().iter().map(|t| t.mu).fold(0.0, f64::max),
        kn_r: match w.types().first().map(|t| t.stiffness) {
            Some(disco_dem::Stiffness::KnR(v)) => Some(v),
            _ => None,
        },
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
            if let Some(m) = r.peak_rss_mib {
                println!("peak memory         {m:.0} MiB  (state {:.0} bytes per disc)", r.state_bytes_per_disc);
            }
            if let Some(p) = &r.phases {
                println!(
                    "ms per cycle        forces {:.4}  integrate {:.4}  checks {:.4}  rebuild {:.4}",
                    p.forces_ms, p.integrate_ms, p.checks_ms, p.rebuild_ms
                );
            }
            println!("state digest        {}", r.state_digest);
        }
    }
    Ok(())
}

/// The process's peak resident set (Linux `VmHWM`), MiB; None elsewhere.
fn peak_rss_mib() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}

/// The scene as a LAMMPS data file (`atom_style sphere`, 2D, periodic box from 0): one atom
/// type per disc type, diameters and positions exact to 1e-12. Masses are set by the input
/// script (`set ... density/disc`), so the density column is a placeholder.
fn write_lammps(w: &World, path: &Path) -> anyhow::Result<()> {
    let disco_dem::Domain::Periodic { lx, ly } = w.domain() else { bail!("only a periodic scene can be written for LAMMPS") };
    let mut f = std::io::BufWriter::new(std::fs::File::create(path)?);
    writeln!(f, "disco dense packing: {} discs, {} types (written by disco bench --write-lammps)\n", w.discs().len(), w.types().len())?;
    writeln!(f, "{} atoms\n{} atom types\n", w.discs().len(), w.types().len())?;
    writeln!(f, "0 {lx:.12} xlo xhi\n0 {ly:.12} ylo yhi\n-0.5 0.5 zlo zhi\n\nAtoms # sphere\n")?;
    for (k, (d, &ty)) in w.discs().kin.iter().zip(&w.discs().ty).enumerate() {
        let (x, y) = (d.x.rem_euclid(lx), d.y.rem_euclid(ly));
        writeln!(f, "{} {} {:.12} 1.0 {x:.12} {y:.12} 0.0", k + 1, ty + 1, 2.0 * d.r)?;
    }
    f.flush()?;
    Ok(())
}

/// Nanoseconds this thread has run on a CPU (Linux's schedstat), so that a timing on a shared
/// machine does not count the time other processes held the core.
fn thread_cpu_ns() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    s.split_whitespace().next()?.parse().ok()
}

#[derive(Serialize)]
struct FeatureRow {
    feature: &'static str,
    detail: &'static str,
    /// Median over rounds of the time per cycle, microseconds (the thread's CPU time where
    /// Linux reports it, else wall time).
    us_per_cycle: f64,
    /// Median over rounds of this scene's time over the bare kernel's in the same round.
    relative: f64,
    min_relative: f64,
    max_relative: f64,
}

/// `--feature-costs`: a 1000-disc flexible-boundary sample, each scene of
/// `disco_dem::prep::bench::feature_scenes` run `cycles` cycles per round, scenes interleaved
/// round after round; prints each scene's time per cycle against the bare kernel's.
pub fn feature_costs(cycles: u64, rounds: usize, seed: u64, format: Format) -> anyhow::Result<()> {
    if rounds == 0 || cycles == 0 {
        bail!("--rounds and --cycles must be at least 1");
    }
    let sizes = disco_dem::prep::sizes::named("thesis-1000").expect("shipped distribution");
    let t = Instant::now();
    let s = disco_dem::prep::sample::prepare(&disco_dem::prep::sample::SampleSpec::thesis(sizes, 0.5, seed)).context("preparing the sample")?;
    eprintln!("sample of {} discs prepared in {:.1} s", s.world.discs().len(), t.elapsed().as_secs_f64());
    const EXTRACT_EVERY: u64 = 2000;
    let mut scenes = disco_dem::prep::bench::feature_scenes(&s, EXTRACT_EVERY)?;
    let bins = 36;
    let mut times = vec![Vec::with_capacity(rounds); scenes.len()];
    let mut extracts = 0usize;
    // The scenes run on this thread (1000 discs stay below the engine's parallel threshold), so
    // its CPU time is what they cost, whatever else the machine runs.
    let clock = if thread_cpu_ns().is_some() { "thread CPU time" } else { "wall time" };
    for _ in 0..rounds {
        for (k, scene) in scenes.iter_mut().enumerate() {
            let t = Instant::now();
            let cpu0 = thread_cpu_ns();
            // An extract is what the runner stores: measurement, fabric analysis, histograms.
            scene.run(cycles, &mut |run, m| {
                let row = disco_runner::execute::extract_row(run, m, bins);
                extracts += std::hint::black_box(row).1.len();
            })?;
            let secs = match (cpu0, thread_cpu_ns()) {
                (Some(a), Some(b)) => (b - a) as f64 * 1e-9,
                _ => t.elapsed().as_secs_f64(),
            };
            times[k].push(secs / cycles as f64);
        }
    }
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let rows: Vec<FeatureRow> = scenes
        .iter()
        .zip(&times)
        .map(|(sc, t)| {
            let rel: Vec<f64> = t.iter().zip(&times[0]).map(|(a, b)| a / b).collect();
            let (lo, hi) = rel.iter().fold((f64::MAX, f64::MIN), |(l, h), &x| (l.min(x), h.max(x)));
            FeatureRow { feature: sc.name, detail: sc.detail, us_per_cycle: 1e6 * median(t.clone()), relative: median(rel), min_relative: lo, max_relative: hi }
        })
        .collect();
    eprintln!("{rounds} rounds of {cycles} cycles per scene, timed by {clock}; {extracts} histogram rows computed");
    match format {
        Format::Json => println!("{}", serde_json::to_string(&rows)?),
        Format::Table => {
            println!("| feature | what runs | µs (CPU) per cycle | × bare kernel (median, min–max over rounds) |");
            println!("|---|---|---|---|");
            for r in &rows {
                println!("| {} | {} | {:.1} | {:.2} ({:.2}–{:.2}) |", r.feature, r.detail, r.us_per_cycle, r.relative, r.min_relative, r.max_relative);
            }
        }
    }
    Ok(())
}
