//! The [`JobSink`] an executor sends its results through, and the live state of a running
//! job it shares with the lease ticker.

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use sqlx::SqlitePool;

use crate::checkpoint::CheckpointDir;
use crate::executor::{JobError, JobSink, MakeSample, Phase};
use crate::queue::{Lease, Progress};
use crate::results::{Extract, Histogram, StageEvent};
use crate::snapshot::Snapshot;
use crate::store::{self, Writer};

/// Live state of one running job, shared by the sink (executor thread) and the ticker.
pub(super) struct JobState {
    /// Stop the job (signal, cancel, lost lease).
    pub stop: AtomicBool,
    /// Cycles within the phase, and the phase's estimated total (0: unknown).
    pub cycle: AtomicU64,
    pub total: AtomicU64,
    /// The phase and where in it; `changed` until the ticker has published it.
    pub phase: Mutex<(Option<Phase>, String)>,
    pub changed: AtomicBool,
    /// A write failed for want of storage (the database or the checkpoint folder): the job
    /// stops as interrupted, and the worker waits before claiming again.
    pub storage_error: Mutex<Option<String>>,
}

impl JobState {
    pub(super) fn new() -> JobState {
        JobState {
            stop: AtomicBool::new(false),
            cycle: AtomicU64::new(0),
            total: AtomicU64::new(0),
            phase: Mutex::new((None, String::new())),
            changed: AtomicBool::new(true),
            storage_error: Mutex::new(None),
        }
    }

    /// What the ticker publishes; `stopping` once a stop was asked for.
    pub(super) fn progress(&self) -> Progress {
        let (phase, stage) = self.phase.lock().map(|g| g.clone()).unwrap_or_default();
        let total = self.total.load(Ordering::Relaxed);
        Progress {
            phase: if self.stop.load(Ordering::SeqCst) { Some(Phase::Stopping) } else { phase },
            stage,
            cycle: self.cycle.load(Ordering::Relaxed),
            cycles_total: (total > 0).then_some(total),
        }
    }

    pub(super) fn storage_failed(&self, e: &str) {
        if let Ok(mut g) = self.storage_error.lock() {
            g.get_or_insert_with(|| e.to_string());
        }
    }
}

/// Locks that let one job of this process make a prepared sample while the others that
/// need the same one wait for it.
pub(super) type SampleLocks = Arc<Mutex<HashMap<String, Arc<Mutex<()>>>>>;

/// The [`JobSink`] given to executors.
pub(super) struct Sink {
    pub lease: Lease,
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
    /// The lock of sample `key`, waited for while polling for a stop request.
    fn sample_lock(&self, key: &str) -> Result<Arc<Mutex<()>>, JobError> {
        let mut m = self.sample_locks.lock().map_err(|_| JobError::Retryable("sample lock poisoned".into()))?;
        Ok(m.entry(key.to_string()).or_default().clone())
    }

    fn make_and_store(&mut self, key: &str, make: &mut MakeSample<'_>, replace: bool) -> Result<Vec<u8>, JobError> {
        let data = make(self)?;
        if let Err(e) = self.writer.put_sample_blocking(key, &self.sample_spec, data.clone(), replace) {
            let e = format!("storing the prepared sample failed: {e}");
            self.state.storage_failed(&e);
            return Err(JobError::Retryable(e));
        }
        tracing::info!(key, replace, "prepared sample stored");
        Ok(data)
    }
}

/// Wait for `lock`, giving up (as an interrupted attempt) when the job is asked to stop.
fn wait_for<'a>(lock: &'a Mutex<()>, sink: &Sink) -> Result<std::sync::MutexGuard<'a, ()>, JobError> {
    loop {
        match lock.try_lock() {
            Ok(g) => return Ok(g),
            Err(std::sync::TryLockError::Poisoned(p)) => return Ok(p.into_inner()),
            Err(std::sync::TryLockError::WouldBlock) => {
                if sink.should_stop() {
                    return Err(JobError::Interrupted);
                }
                std::thread::sleep(Duration::from_millis(20));
            }
        }
    }
}

impl JobSink for Sink {
    fn extract(&mut self, e: Extract, h: Vec<Histogram>) {
        if let Err(err) = self.writer.extract_blocking(&self.lease, e, h) {
            self.state.storage_failed(&err.to_string());
        }
    }

    fn snapshot(&mut self, s: Snapshot) {
        if let Err(err) = self.writer.snapshot_blocking(&self.lease, s) {
            self.state.storage_failed(&err.to_string());
        }
    }

    fn checkpoint(&mut self, cycle: u64, state: Vec<u8>) -> Result<(), JobError> {
        // Ordering rule: extracts ≤ cycle are committed (and the lease still holds) before
        // the checkpoint file exists; its record is committed durably after it.
        let failed = match self.writer.flush_blocking(&self.lease) {
            Ok(None) => None,
            Ok(Some(store::Unstored::Refused(why))) => {
                // Taken over or cancelled: nothing more of this attempt is stored.
                tracing::warn!("{why}: stopping");
                self.state.stop.store(true, Ordering::SeqCst);
                return Err(JobError::Interrupted);
            }
            Ok(Some(store::Unstored::Failed(e))) => Some(format!("storing results failed: {e}")),
            Err(e) => Some(e.to_string()),
        };
        if let Some(e) = failed {
            self.state.storage_failed(&e);
            return Err(JobError::Retryable(e));
        }
        let meta = self.ckpts.write(&self.lease.job, cycle, &state).map_err(|e| {
            let e = e.to_string();
            self.state.storage_failed(&e);
            JobError::Retryable(e)
        })?;
        if let Err(e) = self.writer.checkpoint_blocking(&self.lease, meta) {
            self.state.storage_failed(&e.to_string());
        }
        self.last_ckpt = Instant::now();
        self.last_ckpt_cycle = cycle;
        tracing::debug!(cycle, bytes = state.len(), "checkpoint written");
        Ok(())
    }

    fn progress(&mut self, cycle: u64, cycles_total: u64) {
        self.state.cycle.store(cycle, Ordering::Relaxed);
        self.state.total.store(cycles_total, Ordering::Relaxed);
    }

    fn phase(&mut self, phase: Phase, stage: &str) {
        if let Ok(mut g) = self.state.phase.lock()
            && (g.0 != Some(phase) || g.1 != stage)
        {
            if g.0 != Some(phase) {
                tracing::info!(phase = phase.as_str(), "phase");
                self.state.cycle.store(0, Ordering::Relaxed);
                self.state.total.store(0, Ordering::Relaxed);
            }
            *g = (Some(phase), stage.to_string());
            self.state.changed.store(true, Ordering::SeqCst);
        }
    }

    fn stage(&mut self, ev: StageEvent) {
        if let Err(e) = self.writer.stage_blocking(&self.lease, ev) {
            self.state.storage_failed(&e.to_string());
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

    fn sample(&mut self, key: &str, make: &mut MakeSample<'_>) -> Result<Vec<u8>, JobError> {
        let lock = self.sample_lock(key)?;
        let _g = wait_for(&lock, self)?;
        let got = self
            .rt
            .block_on(store::get_sample(&self.read, key))
            .map_err(|e| JobError::Retryable(e.to_string()))?;
        if let Some(b) = got {
            tracing::info!(key, "prepared sample reused");
            return Ok(b);
        }
        self.make_and_store(key, make, false)
    }

    fn remake_sample(&mut self, key: &str, why: &str, make: &mut MakeSample<'_>) -> Result<Vec<u8>, JobError> {
        let lock = self.sample_lock(key)?;
        let _g = wait_for(&lock, self)?;
        tracing::warn!(key, "the stored prepared sample does not decode ({why}): preparing it again to replace it");
        self.make_and_store(key, make, true)
    }
}
