//! What the workers of one pool share, and how they keep talking to a database that fails.

use std::future::Future;
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use sqlx::SqlitePool;

use super::config::{RunConfig, RunReport};
use super::lease::Observer;
use super::progress::Bars;
use super::sink::SampleLocks;
use crate::checkpoint::CheckpointDir;
use crate::executor::Executor;
use crate::owner::OwnerFile;
use crate::queue::{self, JobStatus, Lease, Outcome};
use crate::store::{StoreError, Writer};

/// Longest pause between two tries of a failing database request.
const MAX_PAUSE: Duration = Duration::from_secs(30);

pub(super) struct Shared {
    pub exec: Arc<dyn Executor>,
    pub writer: Writer,
    pub read: SqlitePool,
    pub ckpts: CheckpointDir,
    /// `<DB>.d/logs`.
    pub logs: PathBuf,
    /// `<DB>.d/owners`: the lock files of the processes working on the database.
    pub owners: PathBuf,
    pub cfg: RunConfig,
    /// This process as a lease owner, and its lock file.
    pub owner: String,
    pub owner_file: OwnerFile,
    pub observer: Mutex<Observer>,
    pub report: Mutex<RunReport>,
    pub sample_locks: SampleLocks,
    pub bars: Option<Bars>,
}

impl Shared {
    pub(super) fn stopping(&self) -> bool {
        self.cfg.stop.load(Ordering::SeqCst)
    }

    /// Commit the outcome of our attempt (guarded by its lease) and count it: the job's new
    /// status, `None` if the lease no longer held.
    pub(super) async fn finish(&self, lease: &Lease, outcome: Outcome) -> Result<Option<JobStatus>, StoreError> {
        let status = self.writer.finish(lease, outcome).await?;
        let mut r = self.report.lock().map_err(|_| StoreError::Other("poisoned".into()))?;
        match status {
            None => r.lost += 1,
            Some(JobStatus::Done) => r.done += 1,
            Some(JobStatus::Interrupted) => r.interrupted += 1,
            Some(JobStatus::Queued) => r.retried += 1,
            Some(_) => r.failed += 1,
        }
        Ok(status)
    }

    /// Running jobs of others whose heartbeat has not moved for a whole lease.
    pub(super) async fn stale_leases(&self) -> Result<Vec<(String, i64)>, StoreError> {
        let beats = queue::beats(&self.read, &self.owner).await?;
        Ok(self.observer.lock().map(|mut o| o.stale(beats, self.cfg.lease)).unwrap_or_default())
    }

    /// Run a database request until it succeeds. A worker never ends on a database error:
    /// each failure is logged, written to this process's health record (which `disco status`
    /// reports), and tried again after a pause that doubles from 0.5 s to 30 s. `None` once
    /// the pool is stopping — at once if `give_up_on_stop`, else after `stop_grace`.
    pub(super) async fn persist<T, Fut>(&self, worker: usize, what: &str, give_up_on_stop: bool, mut f: impl FnMut() -> Fut) -> Option<T>
    where
        Fut: Future<Output = Result<T, StoreError>>,
    {
        let mut pause = Duration::from_millis(500);
        let mut stop_seen: Option<Instant> = None;
        loop {
            if give_up_on_stop && self.stopping() {
                return None;
            }
            match f().await {
                Ok(v) => {
                    self.owner_file.solved(worker);
                    return Some(v);
                }
                Err(e) => {
                    let tries = self.owner_file.problem(worker, what, &e.to_string());
                    if self.stopping() {
                        let since = *stop_seen.get_or_insert_with(Instant::now);
                        if give_up_on_stop || since.elapsed() >= self.cfg.stop_grace {
                            tracing::error!("worker {worker}: {what} failed ({tries} times), giving up as the pool stops: {e}");
                            return None;
                        }
                    }
                    tracing::error!("worker {worker}: {what} failed ({tries} times in a row), trying again in {:.1} s: {e}", pause.as_secs_f64());
                    // While stopping, try at least every second until the grace runs out.
                    let p = if self.stopping() { pause.min(Duration::from_secs(1)) } else { pause };
                    super::sleep_or_stop(&self.cfg.stop, p, !give_up_on_stop).await;
                    pause = (pause * 2).min(MAX_PAUSE);
                }
            }
        }
    }
}
