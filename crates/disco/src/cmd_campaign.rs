//! Campaign commands (`check`, `run`, `submit`, `daemon`, `status`, `cancel`, `query`,
//! `export`, `backup`) as plain functions over `disco_runner`, for `main.rs` to call after
//! parsing arguments. Each builds its own tokio runtime; results go to stdout (one JSON array
//! for `--format json`, nothing else), messages to stderr.

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Instant;

use anyhow::{Context, bail};
use disco_runner::scheduler::{self, Mode, RunConfig};
use disco_runner::queue::{self, JobStatus};
use disco_runner::store::{self, Store};
use disco_runner::{dbfile, owner};
use disco_runner::table::{OutFormat, Table};
use disco_runner::{Campaign, Executor, Fidelity, query};

/// Options of the commands that run a worker pool (`run`, `daemon`).
#[derive(clap::Args, Debug, Clone)]
pub struct PoolArgs {
    /// Parallel jobs (default: the number of cores).
    #[arg(long, value_parser = parse_workers)]
    pub workers: Option<usize>,
    /// Seconds between checkpoints of a running job (default 60; at least 0.01).
    #[arg(long, value_parser = parse_checkpoint_secs)]
    pub checkpoint_secs: Option<f64>,
    /// Seconds a running job's owner may go silent (suspended, hung) before another process
    /// takes the job over (default 30; at least 1).
    #[arg(long, value_parser = parse_lease_secs)]
    pub lease_secs: Option<f64>,
}

fn parse_workers(s: &str) -> Result<usize, String> {
    match s.parse::<usize>() {
        Ok(0) => Err("must be at least 1".into()),
        Ok(n) => Ok(n),
        Err(_) => Err(format!("`{s}` is not a whole number")),
    }
}

fn parse_secs(s: &str, min: f64) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(x) if x.is_finite() && x >= min => Ok(x),
        Ok(_) => Err(format!("must be a finite number of seconds, at least {min}")),
        Err(_) => Err(format!("`{s}` is not a number of seconds")),
    }
}

pub(crate) fn parse_checkpoint_secs(s: &str) -> Result<f64, String> {
    parse_secs(s, 0.01)
}

fn parse_lease_secs(s: &str) -> Result<f64, String> {
    parse_secs(s, 1.0)
}

/// Output format of tables (`--format`).
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    Json,
    Csv,
    Table,
}

impl From<Format> for OutFormat {
    fn from(f: Format) -> OutFormat {
        match f {
            Format::Json => OutFormat::Json,
            Format::Csv => OutFormat::Csv,
            Format::Table => OutFormat::Table,
        }
    }
}

/// `--fidelity` values.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum FidelityArg {
    Draft,
    Standard,
    Reference,
}

impl From<FidelityArg> for Fidelity {
    fn from(f: FidelityArg) -> Fidelity {
        match f {
            FidelityArg::Draft => Fidelity::Draft,
            FidelityArg::Standard => Fidelity::Standard,
            FidelityArg::Reference => Fidelity::Reference,
        }
    }
}

pub(crate) fn runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("starting the async runtime")
}

/// Run a worker pool's command to its end without waiting for an executor thread that did
/// not stop when asked (its job is already left interrupted; the process exit ends it).
fn run_pool<T>(fut: impl std::future::Future<Output = anyhow::Result<T>>) -> anyhow::Result<T> {
    let rt = runtime()?;
    let r = rt.block_on(fut);
    rt.shutdown_timeout(std::time::Duration::from_millis(200));
    r
}

fn print(t: &Table, f: Format) {
    print!("{}", t.render(f.into()));
}

/// `disco check CAMPAIGN.toml`: validate and list the jobs. Touches no database.
pub fn check(path: &Path, format: Format, executor: &dyn Executor) -> anyhow::Result<()> {
    let c = Campaign::load(path, None)?;
    c.check_with(executor)?;
    print(&c.check_table(), format);
    note_repeats(&c);
    if format == Format::Table {
        eprintln!("campaign `{}`: {} job{}", c.name, c.jobs.len(), if c.jobs.len() == 1 { "" } else { "s" });
    }
    Ok(())
}

/// Jobs that will repeat another's results ([`Campaign::repeat_notes`]), on stderr.
fn note_repeats(c: &Campaign) {
    for n in c.repeat_notes() {
        eprintln!("note: {n}");
    }
}

fn pool_config(a: &PoolArgs) -> RunConfig {
    let mut cfg = RunConfig::default();
    if let Some(w) = a.workers {
        cfg.workers = w;
    }
    if let Some(s) = a.checkpoint_secs {
        cfg.checkpoint_secs = s;
    }
    if let Some(s) = a.lease_secs {
        cfg.lease = std::time::Duration::from_secs_f64(s);
        cfg.heartbeat = cfg.heartbeat.min(cfg.lease / 4);
    }
    cfg
}

/// `disco run CAMPAIGN.toml --db DB`: submit (idempotent) and run every job of the campaign
/// to completion in the foreground. Finished jobs are not repeated; interrupted ones resume
/// from their newest valid checkpoint. SIGINT/SIGTERM: running jobs checkpoint, exit 0.
/// Errors (non-zero exit) if jobs of the campaign ended `failed`.
pub fn run(
    path: &Path,
    db: &Path,
    pool: &PoolArgs,
    fidelity_override: Option<FidelityArg>,
    retry_failed: bool,
    executor: Arc<dyn Executor>,
) -> anyhow::Result<()> {
    // Parse first: nothing is written for an invalid file.
    let c = Campaign::load(path, fidelity_override.map(Into::into))?;
    c.check_with(executor.as_ref())?;
    note_repeats(&c);
    run_pool(async move {
        let store = Store::open(db).await?;
        let new = store.submit(&c).await?;
        if retry_failed {
            let n = store.writer.retry_failed(Some(&c.name)).await?;
            eprintln!("re-queued {n} failed jobs");
        }
        eprintln!("campaign `{}`: {} jobs ({new} new) in {}", c.name, c.jobs.len(), db.display());
        let held = disco_runner::slurm::backend::slurm_held_jobs(&store.read, &c.name).await?;
        if held > 0 {
            store.close().await?;
            bail!(
                "{held} jobs of campaign `{}` are held by Slurm tasks: follow them with `disco run {} --db {} --backend slurm` \
                 (or `disco status`), or `disco cancel` them first",
                c.name,
                path.display(),
                db.display()
            );
        }
        let mut cfg = pool_config(pool);
        cfg.campaign = Some(c.name.clone());
        cfg.mode = Mode::UntilDone;
        scheduler::spawn_signal_handler(cfg.stop.clone());
        let stop = cfg.stop.clone();
        let t0 = Instant::now();
        let report = scheduler::run(&store, executor, cfg).await?;
        let by = queue::count_by_status(&store.read, Some(&c.name)).await?;
        store.close().await?;
        let n = |s: JobStatus| by.get(&s).copied().unwrap_or(0);
        eprintln!(
            "{} done, {} failed, {} interrupted, {} cancelled of {} jobs; this run: {} finished in {:.1} s",
            n(JobStatus::Done),
            n(JobStatus::Failed),
            n(JobStatus::Interrupted),
            n(JobStatus::Cancelled),
            by.values().sum::<u64>(),
            report.done,
            t0.elapsed().as_secs_f64()
        );
        if stop.load(Ordering::SeqCst) {
            eprintln!("stopped on signal: run the same command again to continue");
            return Ok(());
        }
        if n(JobStatus::Failed) > 0 {
            bail!(
                "{} jobs failed (see `disco status --db {}`; `--retry-failed` re-runs them)",
                n(JobStatus::Failed),
                db.display()
            );
        }
        Ok(())
    })
}

/// `disco submit CAMPAIGN.toml --db DB`: queue the campaign's jobs (no duplicates).
pub fn submit(path: &Path, db: &Path, executor: &dyn Executor) -> anyhow::Result<()> {
    let c = Campaign::load(path, None)?;
    c.check_with(executor)?;
    note_repeats(&c);
    runtime()?.block_on(async move {
        let store = Store::open(db).await?;
        let new = store.submit(&c).await?;
        store.close().await?;
        eprintln!("campaign `{}`: {} jobs, {new} newly queued", c.name, c.jobs.len());
        Ok(())
    })
}

/// `disco daemon --db DB`: run queued (and interrupted, and orphaned) jobs until
/// SIGINT/SIGTERM, then checkpoint running jobs, mark them interrupted and exit 0.
pub fn daemon(db: &Path, pool: &PoolArgs, executor: Arc<dyn Executor>) -> anyhow::Result<()> {
    run_pool(async move {
        let store = Store::open(db).await?;
        let mut cfg = pool_config(pool);
        cfg.mode = Mode::Daemon { poll: std::time::Duration::from_secs(2) };
        scheduler::spawn_signal_handler(cfg.stop.clone());
        eprintln!("daemon on {} with {} workers (SIGTERM/SIGINT to stop)", db.display(), cfg.workers);
        // Results of jobs sent to Slurm are ingested while the daemon runs, too.
        let follower = crate::cmd_slurm::follow_loop(&store, cfg.stop.clone());
        let (r, ()) = tokio::join!(scheduler::run(&store, executor, cfg), follower);
        let r = r?;
        store.close().await?;
        eprintln!("daemon stopped: {} done, {} failed, {} interrupted", r.done, r.failed, r.interrupted);
        Ok(())
    })
}

/// `disco status --db DB`: one row per job (jobs sent to Slurm: their result files ingested
/// and Slurm's view merged first); on stderr, the database errors the processes working on it
/// are retrying.
pub fn status(db: &Path, format: Format) -> anyhow::Result<()> {
    crate::cmd_slurm::follow_if_slurm(db)?;
    runtime()?.block_on(async move {
        let pool = store::open_read_pool(db).await?;
        let t = query::status(&pool, None).await?;
        pool.close().await;
        print(&t, format);
        for h in owner::live(&store::data_dir(db).join("owners")) {
            for p in &h.problems {
                eprintln!(
                    "warning: disco {} ({}) worker {}: {} has failed {} time{} since {} s ago: {}",
                    h.mode,
                    h.owner,
                    p.worker,
                    p.what,
                    p.tries,
                    if p.tries == 1 { "" } else { "s" },
                    (store::now_ms() - p.since_ms).max(0) / 1000,
                    p.error
                );
            }
        }
        Ok(())
    })
}

/// `disco cancel --db DB JOB` (id, unique id prefix or test name).
pub fn cancel(db: &Path, job: &str) -> anyhow::Result<()> {
    runtime()?.block_on(async move {
        let store = Store::open_existing(db).await?;
        let id = query::resolve_job(&store.read, job).await?;
        let prev = store.writer.cancel(&id).await?;
        let out = match prev {
            Some(prev) => {
                eprintln!("job {id}: {prev} → cancelled");
                crate::cmd_slurm::cancel_task(&store, &id).await
            }
            None => Err(anyhow::anyhow!("job {id} has already finished (done or cancelled)")),
        };
        store.close().await?;
        out
    })
}

/// `disco query --db DB friction-angles`.
pub fn query_friction_angles(db: &Path, format: Format) -> anyhow::Result<()> {
    runtime()?.block_on(async move {
        let pool = store::open_read_pool(db).await?;
        let t = query::friction_angles(&pool, None).await?;
        pool.close().await;
        print(&t, format);
        Ok(())
    })
}

/// `disco query --db DB extracts --job JOB`.
pub fn query_extracts(db: &Path, job: &str, format: Format, regime: Option<&str>) -> anyhow::Result<()> {
    let regime = regime.map(query::Regime::parse).transpose().map_err(|e| anyhow::anyhow!("--regime: {e}"))?;
    runtime()?.block_on(async move {
        let pool = store::open_read_pool(db).await?;
        let mut t = query::extracts(&pool, job).await?;
        pool.close().await;
        if let Some(r) = &regime {
            r.flag(&mut t);
        }
        print(&t, format);
        Ok(())
    })
}

/// `disco query --db DB snapshots --job JOB`: the job's stored configurations.
pub fn query_snapshots(db: &Path, job: &str, format: Format) -> anyhow::Result<()> {
    runtime()?.block_on(async move {
        let pool = store::open_read_pool(db).await?;
        let t = async {
            let id = query::resolve_job(&pool, job).await?;
            disco_runner::snapshot::list(&pool, &id).await
        }
        .await;
        pool.close().await;
        print(&t?, format);
        Ok(())
    })
}

/// `disco query --db DB snapshot --job JOB [--at CYCLE] [--contacts]`: one stored
/// configuration (default the job's last) as a table of discs, or of contacts.
pub fn query_snapshot(db: &Path, job: &str, at: Option<u64>, contacts: bool, format: Format) -> anyhow::Result<()> {
    runtime()?.block_on(async move {
        let pool = store::open_read_pool(db).await?;
        let s = async {
            let id = query::resolve_job(&pool, job).await?;
            let cycle = match at {
                Some(c) => c,
                None => {
                    let list = disco_runner::snapshot::list(&pool, &id).await?;
                    let last = list.rows.last().and_then(|r| r.first()).and_then(|v| v.as_u64());
                    last.ok_or_else(|| store::StoreError::Other(format!("job {id} has no stored configurations (campaign [extract] snapshots)")))?
                }
            };
            disco_runner::snapshot::load(&pool, &id, cycle).await
        }
        .await;
        pool.close().await;
        let s = s?;
        print(&if contacts { s.contacts_table() } else { s.discs_table() }, format);
        Ok(())
    })
}

/// `disco backup --db DB FILE`: a consistent one-file copy.
pub fn backup(db: &Path, file: &Path) -> anyhow::Result<()> {
    runtime()?.block_on(async move {
        let pool = store::open_read_pool(db).await?;
        let r = dbfile::backup(&pool, file).await;
        pool.close().await;
        r?;
        eprintln!("wrote {}", file.display());
        Ok(())
    })
}

/// `disco export --db DB DIR`: every table as CSV files in DIR.
pub fn export(db: &Path, dir: &Path) -> anyhow::Result<()> {
    runtime()?.block_on(async move {
        let pool = store::open_read_pool(db).await?;
        let files = query::export(&pool, None, dir).await?;
        pool.close().await;
        for f in files {
            eprintln!("wrote {}", f.display());
        }
        Ok(())
    })
}
