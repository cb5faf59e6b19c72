//! The [`JobSink`] an executor sends its results through, and the live state of a running
//! job it shares with the lease ticker.

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use sqlx::SqlitePool;

use crate::checkpoint::CheckpointDir;
use crate::executor::{JobError, JobSink};
use crate::results::{Extract, Histogram, StageEvent};
use crate::snapshot::Snapshot;
use crate::store::{self, Writer};

/// Live state of one running job, shared by the sink (executor thread) and the ticker.
pub(super) struct JobState {
    /// Stop the job (signal, cancel, lost lease).
    pub stop: AtomicBool,
    pub cycle: AtomicU64,
    pub total: AtomicU64,
    /// The first fire-and-forget write that could not even be queued.
    pub write_error: Mutex<Option<String>>,
}

impl JobState {
    pub(super) fn new(cycle: u64) -> JobState {
        JobState { stop: AtomicBool::new(false), cycle: AtomicU64::new(cycle), total: AtomicU64::new(0), write_error: Mutex::new(None) }
    }
}

/// Locks that let one job of this process make a prepared sample while the others that
/// need the same one wait for it.
pub(super) type SampleLocks = Arc<Mutex<HashMap<String, Arc<Mutex<()>>>>>;

/// The [`JobSink`] given to executors.
pub(super) struct Sink {
    pub job: String,
    pub writer: Writer,
    pub read: SqlitePool,
    pub ckpts: CheckpointDir,
    pub state: Arc<JobState>,
    pub global_stop: Arc<AtomicBool>,
    pub checkpoint_secs: f64,
    pub checkpoint_every: Option<u64>,
    pub last_ckpt: Instant,
    pub last_ckpt_cycle: u64,
    pub sample_locks: SampleLocks,
    pub rt: tokio::runtime::Handle,
    /// The job's sample spec as JSON, stored beside a newly made sample for provenance.
    pub sample_spec: String,
}

impl Sink {
    fn note_error(&self, e: impl ToString) {
        if let Ok(mut g) = self.state.write_error.lock() {
            g.get_or_insert(e.to_string());
        }
    }
}

impl JobSink for Sink {
    fn extract(&mut self, e: Extract, h: Vec<Histogram>) {
        self.state.cycle.fetch_max(e.cycle, Ordering::Relaxed);
        if let Err(err) = self.writer.extract_blocking(&self.job, e, h) {
            self.note_error(err);
        }
    }

    fn snapshot(&mut self, s: Snapshot) {
        if let Err(err) = self.writer.snapshot_blocking(&self.job, s) {
            self.note_error(err);
        }
    }

    fn checkpoint(&mut self, cycle: u64, state: Vec<u8>) -> Result<(), JobError> {
        // Ordering rule: extracts ≤ cycle are committed before the checkpoint exists.
        match self.writer.flush_blocking(Some(&self.job)) {
            Ok(Some(e)) => return Err(JobError::Retryable(format!("storing extracts failed: {e}"))),
            Ok(None) => {}
            Err(e) => return Err(JobError::Retryable(e.to_string())),
        }
        let meta = self.ckpts.write(&self.job, cycle, &state).map_err(|e| JobError::Retryable(e.to_string()))?;
        if let Err(e) = self.writer.checkpoint_blocking(meta) {
            self.note_error(e);
        }
        self.last_ckpt = Instant::now();
        self.last_ckpt_cycle = cycle;
        self.state.cycle.fetch_max(cycle, Ordering::Relaxed);
        tracing::debug!(cycle, bytes = state.len(), "checkpoint written");
        Ok(())
    }

    fn progress(&mut self, cycle: u64, cycles_total: u64) {
        self.state.cycle.store(cycle, Ordering::Relaxed);
        self.state.total.store(cycles_total, Ordering::Relaxed);
    }

    fn stage(&mut self, ev: StageEvent) {
        if let Err(e) = self.writer.stage_blocking(&self.job, ev) {
            self.note_error(e);
        }
    }

    fn should_stop(&self) -> bool {
        self.state.stop.load(Ordering::SeqCst) || self.global_stop.load(Ordering::SeqCst)
    }

    fn wants_checkpoint(&self, cycle: u64) -> bool {
        self.should_stop()
            || self.last_ckpt.elapsed().as_secs_f64() >= self.checkpoint_secs
            || self.checkpoint_every.is_some_and(|k| cycle >= self.last_ckpt_cycle + k)
    }

    fn sample(
        &mut self,
        key: &str,
        make: &mut dyn FnMut() -> Result<Vec<u8>, JobError>,
    ) -> Result<Vec<u8>, JobError> {
        let lock = {
            let mut m = self.sample_locks.lock().map_err(|_| JobError::Retryable("sample lock poisoned".into()))?;
            m.entry(key.to_string()).or_default().clone()
        };
        let _g = lock.lock().map_err(|_| JobError::Retryable("sample lock poisoned".into()))?;
        let got = self
            .rt
            .block_on(store::get_sample(&self.read, key))
            .map_err(|e| JobError::Retryable(e.to_string()))?;
        if let Some(b) = got {
            tracing::info!(key, "prepared sample reused");
            return Ok(b);
        }
        let data = make()?;
        self.writer
            .put_sample_blocking(key, &self.sample_spec, data.clone())
            .map_err(|e| JobError::Retryable(e.to_string()))?;
        tracing::info!(key, "prepared sample stored");
        Ok(data)
    }
}
