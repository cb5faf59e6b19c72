//! `disco worker`: runs one job of a run directory without the database, as a Slurm task.
//!
//! Everything the job produces goes into result segments ([`crate::segment`]) in the run
//! directory; checkpoints, the prepared sample and the log go there too. The process that owns
//! the database ingests the segments (`ingest.rs`). Signals:
//! - SIGUSR1 (Slurm's warning before the time limit, `--signal=B:USR1@margin`, passed on by the
//!   batch script): checkpoint, write the outcome, then `scontrol requeue` this task, which
//!   Slurm restarts from the top; the next start resumes from the checkpoint. An attempt that
//!   reached no new checkpoint in its whole time slot is reported failed instead of requeued
//!   forever (a longer `--time` is needed).
//! - SIGTERM/SIGINT (scancel, preemption): checkpoint and stop (`interrupted`). Repeated
//!   signals are one request: Slurm signals every process of the task and the batch script
//!   passes them on too.

use std::sync::atomic::{AtomicBool, AtomicU8, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::checkpoint::CheckpointDir;
use crate::executor::{Executor, JobError, JobSink, panic_message};
use crate::results::{Extract, Histogram, StageEvent};
use crate::rundir::RunDir;
use crate::segment::{self, End, Record, Segment, StopReason};
use crate::snapshot::Snapshot;
use crate::spec::JobSpec;

/// Attempts per worker process for `Retryable` errors (as the local runner's `max_attempts`).
pub const MAX_TRIES: u32 = 3;

#[derive(Debug, Clone)]
pub struct WorkerConfig {
    pub run: RunDir,
    pub job: String,
    /// Checkpoint at least this often (wall clock).
    pub checkpoint_secs: f64,
    /// How `scontrol requeue` names this task (`None`: not under Slurm, no requeue).
    pub slurm_task: Option<String>,
}

/// How the worker process ended (its exit code is 0 for all of them: the outcome is in the
/// result segments).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum WorkerExit {
    Done,
    Failed(String),
    Interrupted { requeued: bool },
    /// A previous attempt already finished the job: nothing to do.
    AlreadyFinished,
}

/// Stop requests, set by signal handlers (or tests).
#[derive(Debug, Clone, Default)]
pub struct StopFlags {
    stop: Arc<AtomicBool>,
    /// 0 none, 1 signal, 2 time limit.
    reason: Arc<AtomicU8>,
}

impl StopFlags {
    pub fn request(&self, reason: StopReason) {
        let code = match reason {
            StopReason::Signal => 1,
            StopReason::TimeLimit => 2,
        };
        // The time-limit request wins: requeueing makes Slurm send SIGTERM as well.
        self.reason.fetch_max(code, Ordering::SeqCst);
        self.stop.store(true, Ordering::SeqCst);
    }
    pub fn stopping(&self) -> bool {
        self.stop.load(Ordering::SeqCst)
    }
    pub fn reason(&self) -> StopReason {
        if self.reason.load(Ordering::SeqCst) == 2 { StopReason::TimeLimit } else { StopReason::Signal }
    }
}

/// Route SIGUSR1 → time limit, SIGTERM/SIGINT → stop, every time they come.
pub fn spawn_signal_handlers(flags: StopFlags) -> std::io::Result<()> {
    use tokio::signal::unix::{SignalKind, signal};
    for (kind, reason) in [
        (SignalKind::user_defined1(), StopReason::TimeLimit),
        (SignalKind::terminate(), StopReason::Signal),
        (SignalKind::interrupt(), StopReason::Signal),
    ] {
        let mut s = signal(kind)?;
        let f = flags.clone();
        tokio::spawn(async move {
            while s.recv().await.is_some() {
                tracing::warn!(?reason, "stop requested by signal");
                f.request(reason);
            }
        });
    }
    Ok(())
}

fn hostname() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname").unwrap_or_default().trim().to_string()
}

/// Whether an earlier attempt already ended the job for good (done or failed).
pub fn finished(run: &RunDir, job: &str) -> bool {
    segment::list(&run.results(job)).iter().any(|(_, _, p)| {
        std::fs::read(p)
            .ok()
            .and_then(|b| Segment::decode(&b).ok())
            .is_some_and(|(s, _)| matches!(s.end(), Some(End::Done { .. } | End::Failed { .. })))
    })
}

/// Run the job to an outcome (see the module docs). Errors are about the run directory
/// itself (no spec, unwritable): nothing could be recorded.
pub async fn run(exec: Arc<dyn Executor>, cfg: WorkerConfig, flags: StopFlags) -> Result<WorkerExit, String> {
    let spec = cfg.run.read_spec(&cfg.job)?;
    if finished(&cfg.run, &cfg.job) {
        return Ok(WorkerExit::AlreadyFinished);
    }
    let who = format!(
        "{}:{}{}",
        hostname(),
        std::process::id(),
        cfg.slurm_task.as_ref().map(|t| format!(" slurm {t}")).unwrap_or_default()
    );
    let mut tries = 0;
    loop {
        tries += 1;
        let attempt = cfg.run.claim_attempt(&cfg.job, &who).map_err(|e| format!("claiming an attempt: {e}"))?;
        match run_attempt(&exec, &cfg, &spec, &flags, attempt, &who).await? {
            Attempt::Retry(e) if tries < MAX_TRIES => {
                tracing::warn!(job = %cfg.job, attempt, "attempt failed, retrying from the newest checkpoint: {e}");
            }
            Attempt::Retry(e) => {
                let error = format!("{e} (after {tries} attempts)");
                write_end(&cfg, attempt, u32::MAX, &who, vec![Record::End(End::Failed { error: error.clone() })])?;
                return Ok(WorkerExit::Failed(error));
            }
            Attempt::Exit(x) => return Ok(x),
        }
    }
}

enum Attempt {
    Exit(WorkerExit),
    Retry(String),
}

/// A segment of attempt `attempt` after the sink's last one (`seq = u32::MAX` only for the
/// failure record written after the sink is gone: it sorts last).
fn write_end(cfg: &WorkerConfig, attempt: u32, seq: u32, who: &str, records: Vec<Record>) -> Result<(), String> {
    Segment { job: cfg.job.clone(), attempt, seq, resume_cycle: None, worker: who.to_string(), records }
        .write(&cfg.run.results(&cfg.job))
        .map(|_| ())
}

async fn run_attempt(
    exec: &Arc<dyn Executor>,
    cfg: &WorkerConfig,
    spec: &JobSpec,
    flags: &StopFlags,
    attempt: u32,
    who: &str,
) -> Result<Attempt, String> {
    let ckpts = cfg.run.checkpoints();
    let (c2, j2) = (ckpts.clone(), cfg.job.clone());
    let resume = tokio::task::spawn_blocking(move || c2.load_newest_valid(&j2)).await.ok().flatten();
    let resume_cycle = resume.as_ref().map(|r| r.0);
    let results = cfg.run.results(&cfg.job);
    // Segment 1 names the resume point at once: ingestion trims a lost attempt's rows by it.
    Segment { job: cfg.job.clone(), attempt, seq: 1, resume_cycle, worker: who.to_string(), records: vec![] }
        .write(&results)?;
    tracing::info!(job = %cfg.job, attempt, resume = ?resume_cycle, "worker starting job");

    let live = Arc::new(Live { cycle: AtomicU64::new(resume_cycle.unwrap_or(0)), total: AtomicU64::new(0) });
    let done = Arc::new(AtomicBool::new(false));
    let ticker = {
        let (live, done, path) = (live.clone(), done.clone(), cfg.run.progress(&cfg.job));
        tokio::spawn(async move {
            let mut last = Instant::now() - Duration::from_secs(10);
            while !done.load(Ordering::SeqCst) {
                if last.elapsed() >= Duration::from_secs(2) {
                    last = Instant::now();
                    let p = serde_json::json!({
                        "attempt": attempt,
                        "cycle": live.cycle.load(Ordering::Relaxed),
                        "cycles_total": live.total.load(Ordering::Relaxed),
                        "updated_ms": crate::store::now_ms(),
                    });
                    let _ = crate::atomic_file::write_atomic(&path, p.to_string().as_bytes());
                }
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
        })
    };
    let mut sink = FileSink {
        job: cfg.job.clone(),
        attempt,
        seq: 1,
        who: who.to_string(),
        run: cfg.run.clone(),
        ckpts: ckpts.clone(),
        buffer: Vec::new(),
        live: live.clone(),
        flags: flags.clone(),
        checkpoint_secs: cfg.checkpoint_secs,
        last_ckpt: Instant::now(),
        new_checkpoint: None,
    };
    let (exec, spec2, payload, logs) = (exec.clone(), spec.clone(), resume.map(|r| r.1), cfg.run.logs());
    let res = tokio::task::spawn_blocking(move || {
        let r = crate::scheduler::joblog::with_job_log(&logs, &spec2.id, || {
            std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| exec.execute(&spec2, payload, &mut sink)))
        });
        (r, sink)
    })
    .await;
    done.store(true, Ordering::SeqCst);
    let _ = ticker.await;
    let (res, mut sink) = res.map_err(|e| format!("executor thread failed: {e}"))?;
    let cycle = live.cycle.load(Ordering::SeqCst);
    let progress = Record::Progress { cycle, cycles_total: live.total.load(Ordering::SeqCst).max(cycle) };
    let end = match res {
        Ok(Ok(summary)) => End::Done { summary: Box::new(summary), cycle },
        Ok(Err(JobError::Interrupted)) => {
            let reason = flags.reason();
            // Progress: a checkpoint past the one this attempt started from.
            let advanced = sink.new_checkpoint.is_some_and(|c| resume_cycle.is_none_or(|r| c > r));
            match (reason, advanced, &cfg.slurm_task) {
                (StopReason::TimeLimit, false, _) => End::Failed {
                    error: format!(
                        "the time limit came before this attempt reached a checkpoint (still at cycle {}): \
                         requeueing would repeat it forever; give the tasks a longer time limit",
                        resume_cycle.unwrap_or(0)
                    ),
                },
                (StopReason::TimeLimit, true, Some(_)) => End::Interrupted { cycle, reason, requeued: true },
                _ => End::Interrupted { cycle, reason, requeued: false },
            }
        }
        Ok(Err(JobError::Fatal(e))) => End::Failed { error: e },
        Ok(Err(JobError::Retryable(e))) => return Ok(Attempt::Retry(e)),
        Err(p) => return Ok(Attempt::Retry(format!("executor panicked: {}", panic_message(&*p)))),
    };
    sink.buffer.push(progress);
    sink.buffer.push(Record::End(end.clone()));
    sink.flush()?;
    tracing::info!(job = %cfg.job, attempt, ?end, "worker attempt ended");
    Ok(Attempt::Exit(match end {
        End::Done { .. } => {
            // The outcome is durable: the checkpoints are no longer needed.
            ckpts.remove_job(&cfg.job);
            WorkerExit::Done
        }
        End::Failed { error } => WorkerExit::Failed(error),
        End::Interrupted { requeued, .. } => {
            if requeued && let Some(t) = &cfg.slurm_task {
                requeue(t).await;
            }
            WorkerExit::Interrupted { requeued }
        }
    }))
}

/// `scontrol requeue TASK`. Slurm answers by sending SIGTERM to the whole task (this process
/// and scontrol included), so everything must be durable before; the answer is only logged.
async fn requeue(task: &str) {
    eprintln!("disco worker: checkpointed before the time limit; requeueing Slurm task {task}");
    match tokio::process::Command::new("scontrol").args(["requeue", task]).status().await {
        Ok(s) if s.success() => {}
        Ok(s) => eprintln!("disco worker: scontrol requeue {task} ended with {s}"),
        Err(e) => eprintln!("disco worker: could not run scontrol requeue {task}: {e}"),
    }
}

struct Live {
    cycle: AtomicU64,
    total: AtomicU64,
}

/// The [`JobSink`] of a worker: rows are buffered and written as a segment before each
/// checkpoint (so the checkpoint never runs ahead of the rows) and at the end.
struct FileSink {
    job: String,
    attempt: u32,
    /// Sequence number of the last segment written.
    seq: u32,
    who: String,
    run: RunDir,
    ckpts: CheckpointDir,
    buffer: Vec<Record>,
    live: Arc<Live>,
    flags: StopFlags,
    checkpoint_secs: f64,
    last_ckpt: Instant,
    /// Cycle of the newest checkpoint this attempt wrote.
    new_checkpoint: Option<u64>,
}

impl FileSink {
    fn flush(&mut self) -> Result<(), String> {
        self.seq += 1;
        let seg = Segment {
            job: self.job.clone(),
            attempt: self.attempt,
            seq: self.seq,
            resume_cycle: None,
            worker: self.who.clone(),
            records: std::mem::take(&mut self.buffer),
        };
        seg.write(&self.run.results(&self.job)).map(|_| ())
    }
}

impl JobSink for FileSink {
    fn extract(&mut self, e: Extract, h: Vec<Histogram>) {
        self.live.cycle.fetch_max(e.cycle, Ordering::Relaxed);
        self.buffer.push(Record::Extract(Box::new(e), h));
    }

    fn snapshot(&mut self, s: Snapshot) {
        self.buffer.push(Record::Snapshot { cycle: s.cycle, stage: s.stage, data: s.encode() });
    }

    fn checkpoint(&mut self, cycle: u64, state: Vec<u8>) -> Result<(), JobError> {
        // Order rule: the rows ≤ cycle are durable before the checkpoint exists.
        let total = self.live.total.load(Ordering::Relaxed);
        self.buffer.push(Record::Progress { cycle, cycles_total: total.max(cycle) });
        self.flush().map_err(|e| JobError::Retryable(format!("writing results failed: {e}")))?;
        let meta = self.ckpts.write(&self.job, cycle, &state).map_err(|e| JobError::Retryable(e.to_string()))?;
        self.buffer.push(Record::Checkpoint {
            cycle,
            path: meta.path.display().to_string(),
            crc: meta.crc,
            bytes: meta.bytes,
        });
        self.last_ckpt = Instant::now();
        self.new_checkpoint = Some(cycle);
        self.live.cycle.fetch_max(cycle, Ordering::Relaxed);
        tracing::debug!(cycle, bytes = state.len(), "checkpoint written");
        Ok(())
    }

    fn progress(&mut self, cycle: u64, cycles_total: u64) {
        self.live.cycle.store(cycle, Ordering::Relaxed);
        self.live.total.store(cycles_total, Ordering::Relaxed);
    }

    fn stage(&mut self, ev: StageEvent) {
        self.buffer.push(Record::Stage(ev));
    }

    fn should_stop(&self) -> bool {
        self.flags.stopping()
    }

    fn wants_checkpoint(&self, _cycle: u64) -> bool {
        self.should_stop() || self.last_ckpt.elapsed().as_secs_f64() >= self.checkpoint_secs
    }

    fn sample(
        &mut self,
        key: &str,
        make: &mut dyn FnMut() -> Result<Vec<u8>, JobError>,
    ) -> Result<Vec<u8>, JobError> {
        let path = self.run.sample(key);
        if let Ok(b) = std::fs::read(&path) {
            match CheckpointDir::decode(&b) {
                Ok((k, _, data)) if k == key => {
                    tracing::info!(key, "prepared sample reused from the run directory");
                    return Ok(data);
                }
                _ => tracing::warn!(key, "stored sample {} is damaged: making it again", path.display()),
            }
        }
        let data = make()?;
        // Jobs of one run sharing a sample may both make it: the same bytes (deterministic),
        // and the rename keeps the file whole.
        crate::atomic_file::write_atomic(&path, &CheckpointDir::encode(key, 0, &data))
            .map_err(|e| JobError::Retryable(format!("storing the sample at {}: {e}", path.display())))?;
        self.buffer.push(Record::Sample { key: key.to_string() });
        tracing::info!(key, "prepared sample stored in the run directory");
        Ok(data)
    }
}
