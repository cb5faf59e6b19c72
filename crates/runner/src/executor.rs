//! The contract between the runner and the code that actually runs a job.
//!
//! The executor is synchronous, CPU-bound code. The runner calls [`Executor::execute`] on a
//! dedicated blocking thread, once per attempt, and gives it a [`JobSink`] through which every
//! result leaves. The sink forwards to the database's single writer task, in order.
//!
//! Rules the executor must follow:
//! 1. Emit extracts with [`JobSink::extract`] in increasing cycle order (and snapshots, with
//!    [`JobSink::snapshot`], after the extract of their cycle). Re-emitting a cycle
//!    (after a resume) replaces the row; rows after the resumed checkpoint's cycle are deleted
//!    by the runner before `execute` is called, so a resume never duplicates or loses a row.
//! 2. Call [`JobSink::wants_checkpoint`] at safe points (between cycles); when it says yes,
//!    serialise the complete state (postcard) and call [`JobSink::checkpoint`]. The sink first
//!    waits until every extract sent so far is committed, then writes the file: so a checkpoint
//!    at cycle C always implies extracts ≤ C are in the database.
//! 3. Poll [`JobSink::should_stop`] regularly (every few hundred cycles at least). When true
//!    (SIGINT/SIGTERM, `disco cancel`, or the lease was lost), checkpoint and return
//!    `Err(JobError::Interrupted)`.
//! 4. On success return the [`JobSummary`]; the runner commits it together with
//!    `status = done` in one transaction.
//! 5. `resume` is the payload of the newest valid checkpoint (or `None`: start from scratch).
//!    A resumed run must produce bit-identical results to an uninterrupted one, so every piece
//!    of state (RNG included) belongs in the checkpoint. A payload that does not decode is
//!    answered with [`JobError::BadCheckpoint`]: the runner sets that checkpoint aside and
//!    calls `execute` again with the next older one (or none).
//! 6. Use `tracing` freely: on the executor thread it goes to `<DB>.d/logs/<job>.log`.
//! 7. Say what the job is doing with [`JobSink::phase`] and how far it is with
//!    [`JobSink::progress`], counted within the phase (`disco status` shows both). Long work
//!    that is not cycles of a test (sample preparation) checkpoints and polls `should_stop`
//!    like the test itself, so SIGTERM never waits for it.

use crate::results::{Extract, Histogram, JobSummary, StageEvent};
use crate::snapshot::Snapshot;
use crate::spec::JobSpec;

/// Why an attempt did not produce a summary.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum JobError {
    /// Stopped on request after checkpointing; the job becomes `interrupted` (or stays
    /// `cancelled`) and does not count as a failed attempt.
    #[error("interrupted")]
    Interrupted,
    /// A deterministic failure (numerical blow-up, invalid sample): the job is `failed`
    /// immediately, with this text, no retry.
    #[error("{0}")]
    Fatal(String),
    /// A possibly transient failure (I/O…): retried until `max_attempts`, then `failed`.
    #[error("{0}")]
    Retryable(String),
    /// The `resume` payload given to `execute` does not decode (a format change, a damaged
    /// file that passed its checksum): the runner resumes from an older checkpoint instead.
    #[error("checkpoint does not decode: {0}")]
    BadCheckpoint(String),
}

/// What a running job is doing: the `phase` column of `disco status`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Phase {
    /// Claimed; choosing the checkpoint to resume from, nothing reported by the executor yet.
    Starting,
    /// Making the prepared sample (placement and compaction).
    Preparing,
    /// Running the test's stages.
    Loading,
    /// Asked to stop (signal, cancel, lost lease): checkpointing.
    Stopping,
}

impl Phase {
    pub const ALL: [Phase; 4] = [Phase::Starting, Phase::Preparing, Phase::Loading, Phase::Stopping];

    /// The stored and printed name.
    pub const fn as_str(self) -> &'static str {
        match self {
            Phase::Starting => "starting",
            Phase::Preparing => "preparing",
            Phase::Loading => "loading",
            Phase::Stopping => "stopping",
        }
    }

    pub fn parse(s: &str) -> Option<Phase> {
        Phase::ALL.into_iter().find(|p| p.as_str() == s)
    }
}

/// Makes a prepared sample; it may checkpoint and poll `should_stop` through the sink it is
/// given (the one [`JobSink::sample`] was called on).
pub type MakeSample<'a> = dyn FnMut(&mut dyn JobSink) -> Result<Vec<u8>, JobError> + 'a;

/// Runs jobs. Implemented by the physics executor (`execute.rs`) and by test executors.
pub trait Executor: Send + Sync + 'static {
    /// Run (or resume from `resume`, the newest valid checkpoint payload) one job to
    /// completion. See the module documentation for the rules.
    fn execute(
        &self,
        job: &JobSpec,
        resume: Option<Vec<u8>>,
        sink: &mut dyn JobSink,
    ) -> Result<JobSummary, JobError>;

    /// Everything about `job` that can be known without running it (the sample's size
    /// distribution, the stages the executor would build, their stability ranges), checked
    /// the way [`Executor::execute`] would: `disco check` calls it (through
    /// `Campaign::check_with`, which turns the error into `file:line:col`), so a job it
    /// accepts does not fail on its settings later. The default accepts every job.
    fn check(&self, _job: &JobSpec) -> Result<(), CheckError> {
        Ok(())
    }
}

/// A job setting the executor refuses, named so the campaign can point at where it was
/// written.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{reason}")]
pub struct CheckError {
    /// Index of the stage (in `JobSpec::stages`) the setting belongs to, if a stage's.
    pub stage: Option<usize>,
    /// The setting as a campaign names it (`beta`, `gain`, `e12`, `sigma_n`, `discs`, …), if
    /// one is to blame.
    pub setting: Option<&'static str>,
    pub reason: String,
}

impl CheckError {
    /// A refusal of the job as a whole.
    pub fn job(reason: impl Into<String>) -> Self {
        CheckError { stage: None, setting: None, reason: reason.into() }
    }
}

/// Where a running job sends its results. All methods are cheap except `checkpoint`
/// (waits for the database, then writes and fsyncs a file) and `sample` on a miss.
pub trait JobSink {
    /// One extract and its histograms (may be empty).
    fn extract(&mut self, e: Extract, h: Vec<Histogram>);

    /// A configuration snapshot at the cycle of an extract already sent (same ordering and
    /// resume rules as extracts; see `snapshot.rs` for when the physics executor takes them).
    fn snapshot(&mut self, s: Snapshot);

    /// Persist the executor's complete state at `cycle`. Errors are reported back so the
    /// executor can decide (normally: return `JobError::Retryable`).
    fn checkpoint(&mut self, cycle: u64, state: Vec<u8>) -> Result<(), JobError>;

    /// Cycles done in the current phase and the best estimate of the phase's total (0:
    /// unknown), for status, progress bars and ETA.
    fn progress(&mut self, cycle: u64, cycles_total: u64);

    /// The job entered `phase`; `stage` says where in it (e.g. `"2/4 hydrostatic servo"`).
    /// Cheap: call it whenever the stage may have changed.
    fn phase(&mut self, phase: Phase, stage: &str) {
        let _ = (phase, stage);
    }

    /// A stage started (`end_cycle: None`) or ended.
    fn stage(&mut self, ev: StageEvent);

    /// Stop requested (signal, cancel, lost lease): checkpoint and return `Interrupted`.
    fn should_stop(&self) -> bool;

    /// Time for a checkpoint at `cycle` (every `--checkpoint-secs` seconds, or every K cycles
    /// when configured), or a stop was requested.
    fn wants_checkpoint(&self, cycle: u64) -> bool;

    /// The prepared sample with `key` (normally `JobSpec::sample_key()`): loaded from the
    /// `samples` table, or made by `make`, stored, and returned. Jobs of one process asking for
    /// the same key wait for a single `make` (and stop waiting when asked to stop).
    fn sample(&mut self, key: &str, make: &mut MakeSample<'_>) -> Result<Vec<u8>, JobError>;

    /// The sample [`JobSink::sample`] returned for `key` does not decode (`why`): make it
    /// again with `make` and store it in place of the stale one.
    fn remake_sample(&mut self, key: &str, why: &str, make: &mut MakeSample<'_>) -> Result<Vec<u8>, JobError>;
}

/// The text of a caught executor panic (`std::panic::catch_unwind`'s payload).
pub fn panic_message(p: &(dyn std::any::Any + Send)) -> String {
    p.downcast_ref::<String>()
        .cloned()
        .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
        .unwrap_or_else(|| "unknown panic".into())
}
