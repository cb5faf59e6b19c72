//! The Slurm backend's commands: `submit`/`run --backend slurm`, `worker` (what each array
//! task runs), and the follow pass `status`, `cancel` and `daemon` make. The decisions are in
//! `disco_runner::slurm`; this file parses, prints and waits.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use disco_runner::slurm::backend;
use disco_runner::slurm::config::{self, SlurmFlags, SlurmSettings};
use disco_runner::store::{self, Store};
use disco_runner::worker::{self, StopFlags, WorkerConfig, WorkerExit};
use disco_runner::{Campaign, Executor, query};

use crate::cmd_campaign::runtime;

/// Where jobs run.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Backend {
    /// Worker threads of this process (`run`) or of a `disco daemon` (`submit`).
    #[default]
    Local,
    /// One Slurm array task per job (`sbatch`), results through the run directory.
    Slurm,
}

/// Flags of `--backend slurm` (each overrides the campaign's `[slurm]` table).
#[derive(clap::Args, Debug, Clone, Default)]
pub struct SlurmArgs {
    /// Slurm partition (sbatch --partition).
    #[arg(long, help_heading = "Slurm")]
    partition: Option<String>,
    #[arg(long, help_heading = "Slurm")]
    account: Option<String>,
    #[arg(long, help_heading = "Slurm")]
    qos: Option<String>,
    /// CPUs per task; also the worker's thread count.
    #[arg(long, help_heading = "Slurm")]
    cpus_per_task: Option<u32>,
    /// Memory per task (sbatch --mem, e.g. 2G).
    #[arg(long, help_heading = "Slurm")]
    mem: Option<String>,
    /// Time limit per task (sbatch --time); longer jobs checkpoint and requeue themselves.
    #[arg(long, help_heading = "Slurm")]
    time: Option<String>,
    /// Seconds of warning before the time limit (--signal=B:USR1@S, default 120).
    #[arg(long, help_heading = "Slurm")]
    signal_margin: Option<u32>,
    /// Run directory on the shared filesystem (default: runs/<campaign> beside the campaign).
    #[arg(long, help_heading = "Slurm")]
    run_dir: Option<PathBuf>,
    /// At most this many tasks at once (--array=…%N).
    #[arg(long, help_heading = "Slurm")]
    max_parallel: Option<u32>,
    /// The disco binary the tasks run (default: this one; it must be visible on the nodes).
    #[arg(long, help_heading = "Slurm")]
    disco_bin: Option<PathBuf>,
    /// An extra `#SBATCH` line, e.g. --sbatch=--constraint=skylake (repeatable).
    #[arg(long = "sbatch", help_heading = "Slurm", allow_hyphen_values = true)]
    sbatch: Vec<String>,
    /// Print the sbatch script(s) and submit nothing.
    #[arg(long, help_heading = "Slurm")]
    dry_run: bool,
}

impl SlurmArgs {
    /// Whether any Slurm option was given (they need `--backend slurm`).
    pub fn is_set(&self) -> bool {
        self.dry_run || !self.sbatch.is_empty() || self.flags(None).partition.is_some() || {
            let f = self.flags(None);
            f.account.is_some() || f.qos.is_some() || f.cpus_per_task.is_some() || f.mem.is_some() || f.time.is_some()
                || f.signal_margin.is_some() || f.max_parallel.is_some() || f.run_dir.is_some() || f.disco.is_some()
        }
    }

    fn flags(&self, checkpoint_secs: Option<f64>) -> SlurmFlags {
        SlurmFlags {
            partition: self.partition.clone(),
            account: self.account.clone(),
            qos: self.qos.clone(),
            cpus_per_task: self.cpus_per_task,
            mem: self.mem.clone(),
            time: self.time.clone(),
            signal_margin: self.signal_margin,
            checkpoint_secs,
            max_parallel: self.max_parallel,
            run_dir: self.run_dir.clone(),
            disco: self.disco_bin.clone(),
            sbatch: self.sbatch.clone(),
        }
    }
}

fn settings(c: &Campaign, a: &SlurmArgs, checkpoint_secs: Option<f64>) -> anyhow::Result<SlurmSettings> {
    config::resolve(c.slurm.as_ref(), &a.flags(checkpoint_secs), &c.path, &c.name).map_err(anyhow::Error::msg)
}

/// `--dry-run`: the scripts for the campaign's unfinished jobs (per the database, if it
/// exists); nothing is written anywhere.
fn dry_run(c: &Campaign, s: &SlurmSettings, db: &Path) -> anyhow::Result<()> {
    let finished: std::collections::HashSet<String> = if db.is_file() {
        runtime()?.block_on(async {
            let pool = store::open_read_pool(db).await?;
            let ids = backend::not_submittable(&pool).await?;
            pool.close().await;
            anyhow::Ok(ids.into_iter().collect())
        })?
    } else {
        Default::default()
    };
    let jobs: Vec<String> = c.jobs.iter().map(|j| j.id.clone()).filter(|j| !finished.contains(j)).collect();
    if jobs.is_empty() {
        eprintln!("campaign `{}`: nothing to submit (every job is finished or already held by a task)", c.name);
        return Ok(());
    }
    let scripts = backend::plan_scripts(s, &c.name, &jobs, 1000);
    for (_, text) in &scripts {
        print!("{text}");
    }
    use std::io::Write;
    std::io::stdout().flush()?;
    eprintln!(
        "dry run: {} sbatch script{} for {} job{} (arrays of at most 1000 here; the cluster's MaxArraySize decides at submit); nothing was written",
        scripts.len(),
        if scripts.len() == 1 { "" } else { "s" },
        jobs.len(),
        if jobs.len() == 1 { "" } else { "s" }
    );
    Ok(())
}

async fn submit_and_report(store: &Store, c: &Campaign, s: &SlurmSettings, auto: Option<i64>) -> anyhow::Result<usize> {
    let arrays = backend::submit(store, c, s, auto).await?;
    let mut n = 0;
    for a in &arrays {
        n += a.jobs.len();
        eprintln!(
            "submitted array job {} ({} task{}; script {})",
            a.array_job,
            a.jobs.len(),
            if a.jobs.len() == 1 { "" } else { "s" },
            a.script.display()
        );
    }
    Ok(n)
}

/// Load the campaign and its settings; `None` when `--dry-run` printed the scripts instead.
fn prepare(
    path: &Path,
    db: &Path,
    a: &SlurmArgs,
    checkpoint_secs: Option<f64>,
    executor: &dyn Executor,
) -> anyhow::Result<Option<(Campaign, SlurmSettings)>> {
    let c = Campaign::load(path, None)?;
    // The same validation as a local run: nothing reaches sbatch that a task would refuse.
    c.check_with(executor)?;
    let s = settings(&c, a, checkpoint_secs)?;
    for w in s.warnings() {
        eprintln!("warning: {w}");
    }
    if a.dry_run {
        dry_run(&c, &s, db)?;
        return Ok(None);
    }
    Ok(Some((c, s)))
}

/// Open the database and queue the campaign's jobs in it (`--retry-failed` first re-queues).
async fn open_and_queue(db: &Path, c: &Campaign, s: &SlurmSettings, retry_failed: bool) -> anyhow::Result<Store> {
    let store = Store::open(db).await?;
    let new = store.submit(c).await?;
    if retry_failed {
        store.writer.retry_failed(Some(&c.name)).await?;
    }
    eprintln!("campaign `{}`: {} jobs ({new} new) in {}; run directory {}", c.name, c.jobs.len(), db.display(), s.run_dir.display());
    Ok(store)
}

/// `disco submit CAMPAIGN --db DB --backend slurm`.
pub fn submit(path: &Path, db: &Path, a: &SlurmArgs, checkpoint_secs: Option<f64>, executor: &dyn Executor) -> anyhow::Result<()> {
    let Some((c, s)) = prepare(path, db, a, checkpoint_secs, executor)? else { return Ok(()) };
    runtime()?.block_on(async {
        let store = open_and_queue(db, &c, &s, false).await?;
        let n = submit_and_report(&store, &c, &s, None).await?;
        if n == 0 {
            eprintln!("nothing to submit: every job is finished or already held by a Slurm task");
        } else {
            eprintln!("follow with `disco status --db {}`", db.display());
        }
        store.close().await?;
        Ok(())
    })
}

/// Times a waiting `disco run --backend slurm` hands a job to sbatch before giving up on it
/// (a task that died without a result: node lost, OOM, its worker killed too often).
pub const MAX_SUBMITS: i64 = 3;

/// How long a waiting `disco run` waits, once no job is held, for Slurm to say that the
/// remaining tasks ended.
const TASK_END_WAIT: Duration = Duration::from_secs(60);

/// `disco run CAMPAIGN --db DB --backend slurm`: submit, then follow until every job of the
/// campaign is finished or stuck; SIGINT stops waiting (the tasks go on).
pub fn run(
    path: &Path,
    db: &Path,
    a: &SlurmArgs,
    checkpoint_secs: Option<f64>,
    retry_failed: bool,
    executor: &dyn Executor,
) -> anyhow::Result<()> {
    let Some((c, s)) = prepare(path, db, a, checkpoint_secs, executor)? else { return Ok(()) };
    runtime()?.block_on(async {
        let store = open_and_queue(db, &c, &s, retry_failed).await?;
        let t0 = Instant::now();
        submit_and_report(&store, &c, &s, None).await?;
        let stop = Arc::new(AtomicBool::new(false));
        {
            let stop = stop.clone();
            tokio::spawn(async move {
                let _ = tokio::signal::ctrl_c().await;
                stop.store(true, Ordering::SeqCst);
            });
        }
        let mut last = String::new();
        let mut tasks_left_since: Option<Instant> = None;
        let counts = loop {
            let rep = backend::follow(&store).await?;
            for w in &rep.warnings {
                eprintln!("warning: {w}");
            }
            let st = query::status(&store.read, Some(&c.name)).await?;
            let si = st.columns.iter().position(|c| c == "status").unwrap_or(1);
            let n = |x: &str| st.rows.iter().filter(|r| r[si] == x).count();
            let line = format!(
                "{} done, {} running, {} queued, {} interrupted, {} failed, {} cancelled of {}",
                n("done"),
                n("running"),
                n("queued"),
                n("interrupted"),
                n("failed"),
                n("cancelled"),
                st.rows.len()
            );
            if line != last {
                eprintln!("[{:>6.1} s] {line}", t0.elapsed().as_secs_f64());
                last = line;
            }
            let held = backend::held_jobs(&store.read, &c.name).await?;
            // A task may outlive its job's record (a cancelled job's worker still
            // checkpointing): wait until Slurm says it ended, so that status shows its end —
            // but not for ever if Slurm cannot tell (no accounting, sacct down).
            let tasks = backend::active_tasks(&store.read, &c.name).await?;
            if held == 0 && tasks > 0 {
                let since = *tasks_left_since.get_or_insert_with(Instant::now);
                if since.elapsed() < TASK_END_WAIT && !stop.load(Ordering::SeqCst) {
                    tokio::time::sleep(Duration::from_secs(2)).await;
                    continue;
                }
                eprintln!("warning: Slurm has not said that {tasks} tasks ended; not waiting for them any longer");
            } else {
                tasks_left_since = None;
            }
            if held == 0 {
                // Nothing in Slurm: resubmit what a dead task left behind, or finish.
                if n("queued") + n("interrupted") > 0 && submit_and_report(&store, &c, &s, Some(MAX_SUBMITS)).await? > 0 {
                    continue;
                }
                break (n("done"), n("failed"), n("interrupted") + n("queued"), st.rows.len());
            }
            if stop.load(Ordering::SeqCst) {
                eprintln!("stopped waiting; the Slurm tasks go on (follow them with `disco status --db {}`)", db.display());
                store.close().await?;
                return Ok(());
            }
            tokio::time::sleep(Duration::from_secs(2)).await;
        };
        store.close().await?;
        let (done, failed, left, total) = counts;
        eprintln!("{done} of {total} jobs done in {:.1} s", t0.elapsed().as_secs_f64());
        if failed > 0 {
            bail!("{failed} jobs failed (see `disco status --db {}`)", db.display());
        }
        if left > 0 {
            bail!(
                "{left} jobs were stopped in Slurm (scancel, or their task died {MAX_SUBMITS} times) and are not finished; \
                 `disco submit {} --db {} --backend slurm` sends them again",
                path.display(),
                db.display()
            );
        }
        Ok(())
    })
}

/// One follow pass if the database ever used Slurm (for `status`). Returns false if it never
/// did (nothing to do, and the database is not opened for writing).
pub fn follow_if_slurm(db: &Path) -> anyhow::Result<bool> {
    runtime()?.block_on(async {
        let pool = store::open_read_pool(db).await?;
        let any = backend::has_slurm_tasks(&pool).await?;
        pool.close().await;
        if !any {
            return Ok(false);
        }
        let store = Store::open(db).await?;
        let rep = backend::follow(&store).await?;
        for w in &rep.warnings {
            eprintln!("warning: {w}");
        }
        store.close().await?;
        Ok(true)
    })
}

/// After `disco cancel` marked the job cancelled: scancel its task, if it has one.
pub async fn cancel_task(store: &Store, job: &str) -> anyhow::Result<()> {
    if let Some(sid) = backend::cancel_task(&store.read, job).await? {
        eprintln!("job {job}: Slurm task {sid} cancelled (scancel); it checkpoints before it stops");
    }
    Ok(())
}

/// The daemon's Slurm duty: follow every 10 s while it runs, through its own store (one
/// writer per process).
pub async fn follow_loop(store: &Store, stop: Arc<AtomicBool>) {
    while !stop.load(Ordering::SeqCst) {
        let r = async {
            if backend::has_slurm_tasks(&store.read).await? {
                backend::follow(store).await?;
            }
            anyhow::Ok(())
        }
        .await;
        if let Err(e) = r {
            tracing::warn!("following Slurm tasks: {e:#}");
        }
        for _ in 0..100 {
            if stop.load(Ordering::SeqCst) {
                return;
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    }
}

/// `disco worker --run-dir RUN --job JOB`: what an array task runs. Exit 0 whenever the
/// outcome was recorded in the run directory (done, failed, interrupted, requeued).
pub fn worker(run_dir: &Path, job: &str, checkpoint_secs: f64, slurm_task: Option<String>, exec: Arc<dyn Executor>) -> anyhow::Result<()> {
    // The task's CPUs, not the node's: results are identical for any thread count.
    let threads = std::env::var("SLURM_CPUS_PER_TASK").ok().and_then(|v| v.parse::<usize>().ok()).unwrap_or(1).max(1);
    let _ = rayon::ThreadPoolBuilder::new().num_threads(threads).build_global();
    let run = disco_runner::rundir::RunDir::new(run_dir).context("run directory")?;
    let cfg = WorkerConfig { run, job: job.to_string(), checkpoint_secs: checkpoint_secs.max(0.0), slurm_task };
    runtime()?.block_on(async move {
        let flags = StopFlags::default();
        worker::spawn_signal_handlers(flags.clone()).context("installing signal handlers")?;
        let exit = worker::run(exec, cfg, flags).await.map_err(anyhow::Error::msg)?;
        match exit {
            WorkerExit::Done => eprintln!("disco worker: job {job} done"),
            WorkerExit::AlreadyFinished => eprintln!("disco worker: job {job} had already finished"),
            WorkerExit::Failed(e) => eprintln!("disco worker: job {job} failed: {e}"),
            WorkerExit::Interrupted { requeued } => {
                eprintln!("disco worker: job {job} checkpointed and stopped{}", if requeued { " (requeued)" } else { "" })
            }
        }
        Ok(())
    })
}
