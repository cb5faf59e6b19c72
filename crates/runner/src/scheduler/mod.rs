//! The worker pool: claims jobs, runs the executor on blocking threads, keeps leases alive,
//! stops gracefully, shows progress.
//!
//! Per job (`attempt`): claim (lease) → load newest valid checkpoint → trim extracts after
//! it → run the executor on a blocking thread with a `sink` → commit the outcome guarded by
//! the lease. A ticker task per job (`lease`) renews the lease every `heartbeat` and
//! publishes progress; when renewal fails (the job was cancelled, or our lease expired and
//! someone else took the job) the executor is told to stop. `signals` turns SIGINT/SIGTERM
//! into that stop for every job; `progress` draws the bars, `joblog` keeps a log per job.

mod attempt;
mod config;
pub(crate) mod joblog;
mod lease;
mod progress;
mod shared;
mod signals;
mod sink;

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

pub use config::{Mode, RunConfig, RunReport};
pub use lease::owner_id;
pub use signals::spawn_signal_handler;

use crate::executor::Executor;
use sqlx::SqlitePool;

use crate::queue;
use crate::store::{Store, StoreError};
use progress::Bars;
use shared::Shared;

/// Run the pool until its [`Mode`] says stop.
pub async fn run(store: &Store, exec: Arc<dyn Executor>, cfg: RunConfig) -> Result<RunReport, StoreError> {
    let bars = if cfg.progress {
        let (total, unfinished) = count_scope(&store.read, cfg.campaign.as_deref()).await?;
        Some(Bars::new(total, total - unfinished))
    } else {
        None
    };
    let sh = Arc::new(Shared {
        exec,
        writer: store.writer.clone(),
        read: store.read.clone(),
        ckpts: store.checkpoints(),
        logs: store.logs_dir(),
        owner: owner_id(),
        report: Mutex::new(RunReport::default()),
        sample_locks: Arc::new(Mutex::new(HashMap::new())),
        bars,
        cfg,
    });
    lease::reap_dead_owners(&sh.writer, &sh.read, &sh.owner).await?;
    let mut tasks = Vec::new();
    for _ in 0..sh.cfg.workers.max(1) {
        let sh = sh.clone();
        tasks.push(tokio::spawn(async move { worker(sh).await }));
    }
    let mut first_err = None;
    for t in tasks {
        match t.await {
            Ok(Ok(())) => {}
            Ok(Err(e)) => {
                first_err.get_or_insert(e);
            }
            Err(e) => {
                first_err.get_or_insert(StoreError::Other(format!("worker panicked: {e}")));
            }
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

async fn worker(sh: Arc<Shared>) -> Result<(), StoreError> {
    let lease_ms = sh.cfg.lease_ms();
    loop {
        if sh.cfg.stop.load(Ordering::SeqCst) {
            return Ok(());
        }
        let Some(c) = sh.writer.claim(&sh.owner, lease_ms, sh.cfg.campaign.as_deref()).await? else {
            lease::reap_dead_owners(&sh.writer, &sh.read, &sh.owner).await?;
            let poll = match &sh.cfg.mode {
                Mode::UntilDone => {
                    if count_scope(&sh.read, sh.cfg.campaign.as_deref()).await?.1 == 0 {
                        return Ok(());
                    }
                    // Jobs running elsewhere (or in other workers): wait for them, and take
                    // them over if their owner dies.
                    Duration::from_millis(500)
                }
                Mode::Daemon { poll } => *poll,
            };
            sleep_or_stop(&sh.cfg.stop, poll).await;
            continue;
        };
        attempt::run_one(&sh, c).await?;
    }
}

async fn sleep_or_stop(stop: &AtomicBool, d: Duration) {
    let end = Instant::now() + d;
    while Instant::now() < end && !stop.load(Ordering::SeqCst) {
        tokio::time::sleep(Duration::from_millis(50).min(d)).await;
    }
}
