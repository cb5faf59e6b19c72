//! `disco`: the command-line program. It parses arguments and dispatches to the libraries.

mod cmd_bench;
mod cmd_campaign;
mod cmd_fabric;
mod cmd_plot;
mod cmd_slurm;
mod cmd_tradeoff;

use std::path::PathBuf;
use std::sync::Arc;

use disco_runner::PhysicsExecutor;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "disco", version, about = "2D distinct element experiments on disc assemblies")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Time C cycles of a dense sample of N discs.
    Bench {
        #[arg(long, default_value_t = 1000)]
        discs: usize,
        #[arg(long, default_value_t = 20_000)]
        cycles: u64,
        /// Rayon threads inside the scene (results are bit-identical for any count).
        #[arg(long, default_value_t = 1)]
        threads: usize,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        #[arg(long, value_enum, default_value = "table")]
        format: cmd_bench::Format,
        /// Also time each phase of the cycle (forces, integration, checks, rebuilds).
        #[arg(long)]
        phases: bool,
        /// Shake the packing: add a velocity field of this amplitude and contact damping, so
        /// that contacts slide and the neighbour list rebuilds while timed.
        #[arg(long, default_value_t = 0.0)]
        shake: f64,
        /// Write the prepared packing to FILE as a LAMMPS data file (atom_style sphere),
        /// before timing it (scripts/lammps-compare.sh times LAMMPS on it).
        #[arg(long, value_name = "FILE")]
        write_lammps: Option<PathBuf>,
        /// Instead, time each optional feature of a 1000-disc flexible-boundary scene against
        /// the bare kernel (C cycles per scene and round; docs/performance.md).
        #[arg(long)]
        feature_costs: bool,
        /// Rounds of --feature-costs (scenes interleaved in each round).
        #[arg(long, default_value_t = 5)]
        rounds: usize,
    },
    /// Validate a campaign file and list the jobs it expands to.
    Check {
        campaign: PathBuf,
        #[arg(long, value_enum, default_value = "table")]
        format: cmd_campaign::Format,
    },
    /// Run every job of a campaign to completion in the foreground, results into DB.
    /// Re-running continues interrupted jobs from their checkpoints and skips finished ones.
    Run {
        campaign: PathBuf,
        #[arg(long)]
        db: PathBuf,
        #[command(flatten)]
        pool: cmd_campaign::PoolArgs,
        #[arg(long, value_enum)]
        fidelity: Option<cmd_campaign::FidelityArg>,
        /// Re-queue the campaign's failed jobs first.
        #[arg(long)]
        retry_failed: bool,
        /// `slurm`: every job as a Slurm array task; this command waits for them.
        #[arg(long, value_enum, default_value = "local")]
        backend: cmd_slurm::Backend,
        #[command(flatten)]
        slurm: cmd_slurm::SlurmArgs,
    },
    /// Run queued and interrupted jobs of a database until SIGINT/SIGTERM.
    Daemon {
        #[arg(long)]
        db: PathBuf,
        #[command(flatten)]
        pool: cmd_campaign::PoolArgs,
    },
    /// Queue a campaign's jobs in a database (idempotent: known jobs are not duplicated);
    /// with `--backend slurm`, also hand them to Slurm as array tasks.
    Submit {
        campaign: PathBuf,
        #[arg(long)]
        db: PathBuf,
        /// `local`: a `disco daemon` runs them; `slurm`: `sbatch --array`, one task per job.
        #[arg(long, value_enum, default_value = "local")]
        backend: cmd_slurm::Backend,
        /// Seconds between checkpoints of a running task (Slurm; default 300).
        #[arg(long, value_parser = cmd_campaign::parse_checkpoint_secs)]
        checkpoint_secs: Option<f64>,
        #[command(flatten)]
        slurm: cmd_slurm::SlurmArgs,
    },
    /// Run one job of a run directory without the database (what each Slurm task runs):
    /// results go to result files there, for `disco status`/`run` to ingest.
    Worker {
        #[arg(long)]
        run_dir: PathBuf,
        #[arg(long)]
        job: String,
        #[arg(long, default_value_t = 300.0, value_parser = cmd_campaign::parse_checkpoint_secs)]
        checkpoint_secs: f64,
        /// `<array job>_<task>`: requeue this task on Slurm's time-limit warning (SIGUSR1).
        #[arg(long)]
        slurm_task: Option<String>,
    },
    /// List the jobs in a database.
    Status {
        #[arg(long)]
        db: PathBuf,
        #[arg(long, value_enum, default_value = "table")]
        format: cmd_campaign::Format,
    },
    /// Cancel a job (id, unique id prefix or test name).
    Cancel {
        #[arg(long)]
        db: PathBuf,
        job: String,
    },
    /// Result tables.
    Query {
        #[arg(long)]
        db: PathBuf,
        #[command(subcommand)]
        what: QueryWhat,
    },
    /// Draw a figure of the results as an SVG or PNG file.
    Plot {
        #[arg(long)]
        db: PathBuf,
        #[command(subcommand)]
        what: PlotWhat,
    },
    /// One self-contained HTML page of a campaign's results: tables, figures, every job.
    Report {
        #[arg(long)]
        db: PathBuf,
        /// Only this campaign's jobs (default: every job in the database).
        #[arg(long)]
        campaign: Option<String>,
        /// HTML file to write (default: report.html).
        #[arg(short, long)]
        output: Option<PathBuf>,
    },
    /// The speed/accuracy study: per case (load path, μ, kn·r, N) and variant (numerical
    /// settings), mean ± sd over samples of φ_max, the steady-state values and
    /// the late-window (εt 20–30%) values, the paired difference from the case's reference
    /// variant, and the cost (campaigns/tradeoff.toml, scripts/tradeoff.sh).
    Tradeoff {
        #[arg(long)]
        db: PathBuf,
        /// Only this campaign's jobs.
        #[arg(long)]
        campaign: Option<String>,
        #[arg(long, value_enum, default_value = "table")]
        format: cmd_tradeoff::Format,
        /// Quantities of the Markdown table and the plot, comma-separated.
        #[arg(long, value_delimiter = ',', default_value = "phi_max,phi_inf,gamma_inf,e_inf,phi_late,e_late")]
        quantities: Vec<String>,
        /// Also draw cost against the difference from the reference (SVG).
        #[arg(long)]
        plot: Option<PathBuf>,
        /// The case to plot (default: the one with the most variants).
        #[arg(long)]
        case: Option<String>,
        /// The late window of εt the `*_late` values average over (default 0.2,0.3).
        #[arg(long, value_delimiter = ',')]
        late: Vec<f64>,
    },
    /// Export every table of a database as CSV files into a directory.
    Export {
        #[arg(long)]
        db: PathBuf,
        dir: PathBuf,
    },
    /// Copy a database into one new file, consistent even while jobs run (results only:
    /// unfinished jobs in the copy restart from their beginning).
    Backup {
        #[arg(long)]
        db: PathBuf,
        /// The copy to write (must not exist).
        file: PathBuf,
    },
    /// Fabric and contact-force anisotropy of a CSV of contact vectors (nx,ny,fn,ft,l[,nz]).
    Fabric {
        #[arg(long)]
        contacts: PathBuf,
        #[arg(long, default_value_t = 36)]
        bins: usize,
        #[arg(long, value_enum, default_value = "table")]
        format: cmd_fabric::Format,
    },
}

#[derive(Subcommand)]
enum QueryWhat {
    /// One row per job: φ_max and steady-state φ_∞ against interparticle friction.
    FrictionAngles {
        #[arg(long, value_enum, default_value = "table")]
        format: cmd_campaign::Format,
    },
    /// One row per data extract of a job.
    Extracts {
        #[arg(long)]
        job: String,
        #[arg(long, value_enum, default_value = "table")]
        format: cmd_campaign::Format,
        /// Flag extracts outside a regime in an `outside_regime` column: bounds such as
        /// `inertial_number<=1e-3,damping_stress_ratio<=0.05` on any extract column, or
        /// `quasi-static` (exactly those two).
        #[arg(long)]
        regime: Option<String>,
    },
    /// One stored configuration of a job (default its last): its discs (disc, x, y, r,
    /// boundary) or, with --contacts, its touching pairs (i, j, f_n, f_t).
    Snapshot {
        #[arg(long)]
        job: String,
        /// The snapshot at this cycle (see `disco query snapshots`).
        #[arg(long)]
        at: Option<u64>,
        #[arg(long)]
        contacts: bool,
        #[arg(long, value_enum, default_value = "table")]
        format: cmd_campaign::Format,
    },
    /// The configuration snapshots of a job (`[extract] snapshots`): cycle, stage, εt, sizes.
    Snapshots {
        #[arg(long)]
        job: String,
        #[arg(long, value_enum, default_value = "table")]
        format: cmd_campaign::Format,
    },
}

#[derive(Subcommand)]
enum PlotWhat {
    /// φ_max and φ_∞ against φμ = atan μ (degrees), one series per load path (and sample, stiffness).
    FrictionAngles {
        /// File to write, .svg or .png (default: friction-angles.svg).
        #[arg(short, long)]
        output: Option<PathBuf>,
    },
    /// Extract columns of one job against another column (`sin_phi` = |σt/σn| and a few more are derived).
    Extracts {
        #[arg(long)]
        job: String,
        /// Column on the horizontal axis.
        #[arg(long, default_value = "eps_t")]
        x: String,
        /// Column(s) on the vertical axis, comma-separated.
        #[arg(long, value_delimiter = ',', default_value = "sin_phi")]
        y: Vec<String>,
        /// File to write, .svg or .png (default: extracts-JOB.svg).
        #[arg(short, long)]
        output: Option<PathBuf>,
    },
    /// The thesis's history figures of one job: stress ratio, volumetric strain, anisotropy
    /// (3.47), principal directions, γ against e, m_v against γ/(1+e) (5.1).
    History {
        #[arg(long)]
        job: String,
        /// One figure: stress-ratio, volumetric, anisotropy, directions, coordination, density
        /// (default: all of them in one sheet).
        #[arg(long, default_value = "all")]
        figure: String,
        /// File to write, .svg or .png (default: history-JOB.svg).
        #[arg(short, long)]
        output: Option<PathBuf>,
    },
    /// One extract column against another for several jobs, one colour each.
    Overlay {
        /// Jobs (ids, prefixes or test names), comma-separated (default: all, or the campaign's).
        #[arg(long, value_delimiter = ',')]
        jobs: Vec<String>,
        #[arg(long)]
        campaign: Option<String>,
        #[arg(long, default_value = "eps_t")]
        x: String,
        #[arg(long, default_value = "sin_phi")]
        y: String,
        /// File to write, .svg or .png (default: overlay-Y.svg).
        #[arg(short, long)]
        output: Option<PathBuf>,
    },
    /// Rose diagrams of E(θ), f̄n(θ), f̄t(θ), μ̄(θ) with their Fourier fits, one column per
    /// extract (default: the first, the peak of sin φ and the last).
    Rose {
        #[arg(long)]
        job: String,
        /// Extract cycles, comma-separated.
        #[arg(long, value_delimiter = ',')]
        at: Vec<u64>,
        /// Deviatoric strains: the first extract at or past each, comma-separated.
        #[arg(long = "eps-t", value_delimiter = ',')]
        eps_t: Vec<f64>,
        /// File to write, .svg or .png (default: rose-JOB.svg).
        #[arg(short, long)]
        output: Option<PathBuf>,
    },
    /// Force chains of a stored snapshot (default: the job's last one).
    Forces {
        #[arg(long)]
        job: String,
        /// The snapshot at this cycle.
        #[arg(long)]
        at: Option<u64>,
        /// The first snapshot at or past this deviatoric strain.
        #[arg(long = "eps-t")]
        eps_t: Option<f64>,
        /// File to write, .svg or .png (default: forces-JOB.svg).
        #[arg(short, long)]
        output: Option<PathBuf>,
    },
}

fn main() -> std::process::ExitCode {
    // Warnings of the libraries (a checkpoint passed over, a database error being retried)
    // on stderr; `DISCO_LOG=info` (an env-filter) shows more.
    // (sqlx's own "slow statement" warnings are left out: a wait for another process's lock
    // is reported by the runner when it matters.)
    let filter = tracing_subscriber::EnvFilter::try_from_env("DISCO_LOG").unwrap_or_else(|_| "warn,sqlx=error".into());
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_env_filter(filter)
        .with_target(false)
        .without_time()
        .init();
    // User-facing errors print their chain ("what: why"), never a backtrace, whatever
    // RUST_BACKTRACE says; panics keep theirs.
    match dispatch(Cli::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn dispatch(cli: Cli) -> anyhow::Result<()> {
    match cli.cmd {
        Cmd::Bench { discs, cycles, threads, seed, format, phases, shake, write_lammps, feature_costs, rounds } => {
            if feature_costs {
                cmd_bench::feature_costs(cycles, rounds, seed, format)
            } else {
                cmd_bench::run(discs, cycles, threads, seed, format, cmd_bench::Options { phases, shake, write_lammps: write_lammps.as_deref() })
            }
        }
        Cmd::Fabric { contacts, bins, format } => cmd_fabric::run(&contacts, bins, format),
        Cmd::Run { campaign, db, backend: cmd_slurm::Backend::Slurm, pool, retry_failed, slurm, fidelity } => {
            if fidelity.is_some() {
                anyhow::bail!("--fidelity applies to local runs; for Slurm set `fidelity` in the campaign file");
            }
            if pool.workers.is_some() || pool.lease_secs.is_some() {
                anyhow::bail!("--workers and --lease-secs apply to local runs (Slurm runs one task per job)");
            }
            cmd_slurm::run(&campaign, &db, &slurm, pool.checkpoint_secs, retry_failed, &PhysicsExecutor)
        }
        Cmd::Run { campaign, db, pool, fidelity, retry_failed, slurm, .. } => {
            if slurm.is_set() {
                anyhow::bail!("the Slurm options need `--backend slurm`");
            }
            cmd_campaign::run(&campaign, &db, &pool, fidelity, retry_failed, Arc::new(PhysicsExecutor))
        }
        Cmd::Daemon { db, pool } => cmd_campaign::daemon(&db, &pool, Arc::new(PhysicsExecutor)),
        Cmd::Check { campaign, format } => cmd_campaign::check(&campaign, format, &PhysicsExecutor),
        Cmd::Submit { campaign, db, backend: cmd_slurm::Backend::Slurm, checkpoint_secs, slurm } => {
            cmd_slurm::submit(&campaign, &db, &slurm, checkpoint_secs, &PhysicsExecutor)
        }
        Cmd::Submit { campaign, db, checkpoint_secs, slurm, .. } => {
            if slurm.is_set() || checkpoint_secs.is_some() {
                anyhow::bail!("--checkpoint-secs and the Slurm options need `--backend slurm` (a daemon takes its own --checkpoint-secs)");
            }
            cmd_campaign::submit(&campaign, &db, &PhysicsExecutor)
        }
        Cmd::Worker { run_dir, job, checkpoint_secs, slurm_task } => {
            cmd_slurm::worker(&run_dir, &job, checkpoint_secs, slurm_task, Arc::new(PhysicsExecutor))
        }
        Cmd::Status { db, format } => cmd_campaign::status(&db, format),
        Cmd::Cancel { db, job } => cmd_campaign::cancel(&db, &job),
        Cmd::Query { db, what } => match what {
            QueryWhat::FrictionAngles { format } => cmd_campaign::query_friction_angles(&db, format),
            QueryWhat::Extracts { job, format, regime } => cmd_campaign::query_extracts(&db, &job, format, regime.as_deref()),
            QueryWhat::Snapshots { job, format } => cmd_campaign::query_snapshots(&db, &job, format),
            QueryWhat::Snapshot { job, at, contacts, format } => {
                cmd_campaign::query_snapshot(&db, &job, at, contacts, format)
            }
        },
        Cmd::Plot { db, what } => match what {
            PlotWhat::FrictionAngles { output } => cmd_plot::friction_angles(&db, output.as_deref()),
            PlotWhat::Extracts { job, x, y, output } => cmd_plot::extracts(&db, &job, &x, &y, output.as_deref()),
            PlotWhat::History { job, figure, output } => cmd_plot::history(&db, &job, &figure, output.as_deref()),
            PlotWhat::Overlay { jobs, campaign, x, y, output } => {
                cmd_plot::overlay(&db, &jobs, campaign.as_deref(), &x, &y, output.as_deref())
            }
            PlotWhat::Rose { job, at, eps_t, output } => {
                cmd_plot::rose(&db, &job, cmd_plot::pick(&at, &eps_t)?, output.as_deref())
            }
            PlotWhat::Forces { job, at, eps_t, output } => {
                let pick = cmd_plot::pick(&at.into_iter().collect::<Vec<_>>(), &eps_t.into_iter().collect::<Vec<_>>())?;
                cmd_plot::forces(&db, &job, pick, output.as_deref())
            }
        },
        Cmd::Report { db, campaign, output } => cmd_plot::report(&db, campaign.as_deref(), output.as_deref()),
        Cmd::Export { db, dir } => cmd_campaign::export(&db, &dir),
        Cmd::Backup { db, file } => cmd_campaign::backup(&db, &file),
        Cmd::Tradeoff { db, campaign, format, quantities, plot, case, late } => {
            cmd_tradeoff::run(&db, campaign.as_deref(), format, &quantities, plot.as_deref(), case.as_deref(), &late)
        }
    }
}
