//! The worker pool: claims jobs, runs the executor on blocking threads, keeps leases alive,
//! stops gracefully, shows progress.
//!
//! Per job (`attempt`): claim (a lease with a fresh epoch) → choose the checkpoint to resume
//! from (`resume`) → trim the results after it → run the executor on a blocking thread with a
//! `sink` → commit the outcome, guarded by the lease. A ticker task per job (`lease`) renews
//! the lease every `heartbeat` and publishes the job's phase and progress; when renewal fails
//! (the job was cancelled, or someone else took it over) the executor is told to stop.
//! `signals` turns SIGINT/SIGTERM into that stop for every job; `progress` draws the bars,
//! `joblog` keeps a log per job. Database errors never end a worker: they are retried with a
//! growing pause and reported in this process's health record (`crate::owner`), which
//! `disco status` shows.

mod attempt;
mod config;
pub(crate) mod joblog;
mod lease;
mod progress;
mod resume;
mod shared;
mod signals;
mod sink;

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

pub use config::{Mode, RunConfig, RunReport};
pub use signals::spawn_signal_handler;
pub(crate) use lease::reap_dead_owners;

use crate::executor::Executor;
use sqlx::SqlitePool;

use crate::owner::OwnerFile;
use crate::queue;
use crate::store::{Store, StoreError};
use progress::Bars;
use shared::Shared;

/// Longest pause of a worker after a job stopped because results could not be stored.
const MAX_STORAGE_PAUSE: Duration = Duration::from_secs(30);

/// Run the pool until its [`Mode`] says stop.
pub async fn run(store: &Store, exec: Arc<dyn Executor>, cfg: RunConfig) -> Result<RunReport, StoreError> {
    let bars = if cfg.progress {
        let (total, unfinished) = count_scope(&store.read, cfg.campaign.as_deref()).await?;
        Some(Bars::new(total, total - unfinished))
    } else {
        None
    };
    let owner = crate::owner::owner_id();
    let owners = store.owners_dir();
    let workers = cfg.workers.max(1);
    let owner_file = OwnerFile::create(&owners, &owner, cfg.mode_name(), workers)
        .map_err(|e| StoreError::Other(format!("creating the lock file of this process in {}: {e}", owners.display())))?;
    let sh = Arc::new(Shared {
        exec,
        writer: store.writer.clone(),
        read: store.read.clone(),
        ckpts: store.checkpoints(),
        logs: store.logs_dir(),
        owners,
        owner,
        owner_file,
        observer: Mutex::new(lease::Observer::default()),
        report: Mutex::new(RunReport::default()),
        sample_locks: Arc::new(Mutex::new(HashMap::new())),
        bars,
        cfg,
    });
    lease::reap_dead_owners(&sh.writer, &sh.read, &sh.owner, &sh.owners).await?;
    let mut tasks = Vec::new();
    for w in 1..=workers {
        let sh = sh.clone();
        tasks.push(tokio::spawn(async move { worker(sh, w).await }));
    }
    let mut first_err = None;
    for t in tasks {
        if let Err(e) = t.await {
            first_err.get_or_insert(StoreError::Other(format!("worker panicked: {e}")));
        }
    }
    if let Some(b) = &sh.bars {
        b.finish();
    }
    if let Some(e) = first_err {
        return Err(e);
    }
    let r = sh.report.lock().map(|r| r.clone()).unwrap_or_default();
    Ok(r)
}

/// Jobs in scope: (all, unfinished = queued, running or interrupted).
async fn count_scope(read: &SqlitePool, campaign: Option<&str>) -> Result<(u64, u64), StoreError> {
    let by = queue::count_by_status(read, campaign).await?;
    let unfinished = by.iter().filter(|(s, _)| s.is_unfinished()).map(|(_, n)| n).sum();
    Ok((by.values().sum(), unfinished))
}

/// One worker: claim, run, repeat — until the pool stops (or, for `disco run`, nothing in
/// scope is left to do). It never ends on a database error (see [`Shared::persist`]).
async fn worker(sh: Arc<Shared>, w: usize) {
    let lease_ms = sh.cfg.lease_ms();
    let campaign = sh.cfg.campaign.clone();
    let mut storage_pause = Duration::from_millis(500);
    loop {
        if sh.stopping() {
            return;
        }
        let stale = sh.stale_leases().await.unwrap_or_default();
        let claimed = sh
            .persist(w, "claiming a job", true, || sh.writer.claim(&sh.owner, lease_ms, campaign.as_deref(), stale.clone()))
            .await;
        let Some(claimed) = claimed else { return };
        let Some(c) = claimed else {
            let idle = sh
                .persist(w, "checking for jobs", true, || async {
                    lease::reap_dead_owners(&sh.writer, &sh.read, &sh.owner, &sh.owners).await?;
                    count_scope(&sh.read, campaign.as_deref()).await
                })
                .await;
            let Some((_, unfinished)) = idle else { return };
            let poll = match &sh.cfg.mode {
                Mode::UntilDone if unfinished == 0 => return,
                // Jobs running elsewhere (or in other workers): wait for them, and take them
                // over if their owner goes.
                Mode::UntilDone => Duration::from_millis(500),
                Mode::Daemon { poll } => *poll,
            };
            sleep_or_stop(&sh.cfg.stop, poll, false).await;
            continue;
        };
        let job = c.id.clone();
        match attempt::run_one(&sh, c, w).await {
            None => {
                sh.owner_file.solved(w);
                storage_pause = Duration::from_millis(500);
            }
            Some(trouble) => {
                // The job is interrupted, not failed: wait, then claim again (the disk may
                // have room by then); said in `disco status` meanwhile.
                let what = format!("storing the results of job {job} (it was interrupted; claiming again in {:.0} s)", storage_pause.as_secs_f64());
                sh.owner_file.problem(w, &what, &trouble);
                tracing::error!("worker {w}: {what}: {trouble}");
                sleep_or_stop(&sh.cfg.stop, storage_pause, false).await;
                storage_pause = (storage_pause * 2).min(MAX_STORAGE_PAUSE);
            }
        }
    }
}

/// Sleep `d`, returning early when `stop` is set (unless `through_stop`).
async fn sleep_or_stop(stop: &AtomicBool, d: Duration, through_stop: bool) {
    let end = Instant::now() + d;
    while Instant::now() < end && (through_stop || !stop.load(Ordering::SeqCst)) {
        tokio::time::sleep(Duration::from_millis(50).min(d)).await;
    }
}
