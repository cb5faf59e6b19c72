//! What the workers of one pool share.

use std::path::PathBuf;
use std::sync::{Arc, Mutex};

use sqlx::SqlitePool;

use super::config::{RunConfig, RunReport};
use super::progress::Bars;
use super::sink::SampleLocks;
use crate::checkpoint::CheckpointDir;
use crate::executor::Executor;
use crate::queue::{JobStatus, Outcome};
use crate::store::{StoreError, Writer};

pub(super) struct Shared {
    pub exec: Arc<dyn Executor>,
    pub writer: Writer,
    pub read: SqlitePool,
    pub ckpts: CheckpointDir,
    /// `<DB>.d/logs`.
    pub logs: PathBuf,
    pub cfg: RunConfig,
    /// This process as a lease owner.
    pub owner: String,
    pub report: Mutex<RunReport>,
    pub sample_locks: SampleLocks,
    pub bars: Option<Bars>,
}

impl Shared {
    /// Commit the outcome of our attempt at `job` (guarded by our lease) and count it: the
    /// job's new status, `None` if the lease was no longer ours.
    pub(super) async fn finish(&self, job: &str, outcome: Outcome) -> Result<Option<JobStatus>, StoreError> {
        let status = self.writer.finish(job, &self.owner, outcome).await?;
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
}
