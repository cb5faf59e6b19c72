//! How a pool runs and what it reports.

use std::io::IsTerminal;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

/// How the pool decides it is finished.
#[derive(Debug, Clone)]
pub enum Mode {
    /// `disco run`: until no job in scope is queued, interrupted or running.
    UntilDone,
    /// `disco daemon`: until stopped, polling for new jobs.
    Daemon { poll: Duration },
}

#[derive(Debug, Clone)]
pub struct RunConfig {
    pub workers: usize,
    /// Checkpoint at least this often (wall clock).
    pub checkpoint_secs: f64,
    /// Also checkpoint every this many cycles, if set.
    pub checkpoint_every: Option<u64>,
    /// A running job whose heartbeat we see unchanged for this long (by our monotonic clock)
    /// is taken over; our own jobs stop when no heartbeat got through for this long.
    pub lease: Duration,
    /// Longest time between heartbeats (progress is published at once when the phase changes).
    pub heartbeat: Duration,
    /// After a stop request, how long a job may take to checkpoint and return before it is
    /// left `interrupted` at its last checkpoint and the pool ends without it.
    pub stop_grace: Duration,
    /// Only claim jobs of this campaign.
    pub campaign: Option<String>,
    pub mode: Mode,
    /// Draw progress bars (only sensible when stderr is a terminal).
    pub progress: bool,
    /// Set to stop: running jobs checkpoint and become `interrupted`.
    pub stop: Arc<AtomicBool>,
}

impl Default for RunConfig {
    fn default() -> Self {
        RunConfig {
            workers: std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1),
            checkpoint_secs: 60.0,
            checkpoint_every: None,
            lease: Duration::from_secs(30),
            heartbeat: Duration::from_secs(1),
            stop_grace: Duration::from_secs(15),
            campaign: None,
            mode: Mode::UntilDone,
            progress: std::io::stderr().is_terminal(),
            stop: Arc::new(AtomicBool::new(false)),
        }
    }
}

impl RunConfig {
    pub(super) fn lease_ms(&self) -> i64 {
        self.lease.as_millis() as i64
    }

    pub(super) fn mode_name(&self) -> &'static str {
        match self.mode {
            Mode::UntilDone => "run",
            Mode::Daemon { .. } => "daemon",
        }
    }
}

/// What happened to the attempts this pool ran.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RunReport {
    pub done: usize,
    pub failed: usize,
    pub retried: usize,
    pub interrupted: usize,
    /// Lease lost or cancelled while running: nothing was committed by us.
    pub lost: usize,
}
