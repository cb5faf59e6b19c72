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
use crate::executor::{Executor, JobError, JobSink, MakeSample, Phase, panic_message};
use crate::results::{Extract, Histogram, StageEvent};
use crate::rundir::{Claim, RunDir};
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

/// The job's segments of claim `epoch` (unreadable ones skipped).
fn own_segments(run: &RunDir, job: &str, epoch: i64) -> impl Iterator<Item = Segment> {
    segment::list(&run.results(job))
        .into_iter()
        .filter_map(|(_, _, p)| std::fs::read(p).ok().and_then(|b| Segment::decode(&b).ok()))
        .map(|(s, _)| s)
        .filter(move |s| s.epoch == epoch)
}

/// Whether an earlier attempt of this claim already ended the job for good (done or failed).
/// Outcomes of older claims do not count: a failed job submitted again (`--retry-failed`)
/// runs again.
pub fn finished(run: &RunDir, job: &str, epoch: i64) -> bool {
    own_segments(run, job, epoch).any(|s| matches!(s.end(), Some(End::Done { .. } | End::Failed { .. })))
}

/// The checkpoint an attempt resumes from: the newest file that verifies and is one the claim
/// names (the database trusts it) or one a segment of this claim recorded, with the CRC
/// recorded. Any other file (one written after its segment's record was lost, or by a task
/// whose results are refused) is passed over, as the local runner passes over checkpoints
/// without a record: the rows it depends on might not be stored.
pub fn resume_point(run: &RunDir, job: &str, claim: &Claim) -> Option<(u64, Vec<u8>)> {
    let mut trusted = claim.checkpoints.clone();
    for s in own_segments(run, job, claim.epoch) {
        for r in s.records {
            if let Record::Checkpoint { cycle, crc, .. } = r {
                trusted.push((cycle, crc));
            }
        }
    }
    let ckpts = run.checkpoints();
    for (cycle, _) in ckpts.list(job) {
        if !trusted.iter().any(|t| t.0 == cycle) {
            tracing::warn!(job, cycle, "checkpoint has no record of this claim: not used");
            continue;
        }
        match ckpts.load(job, cycle) {
            Ok((payload, crc)) if trusted.contains(&(cycle, crc)) => return Some((cycle, payload)),
            Ok((_, crc)) => tracing::warn!(job, cycle, "checkpoint is not the one recorded (CRC {crc:08x}): using an older one"),
            Err(e) => tracing::warn!(job, cycle, "checkpoint is invalid ({e}): using an older one"),
        }
    }
    None
}

/// Run the job to an outcome (see the module docs). Errors are about the run directory
/// itself (no spec, unwritable): nothing could be recorded.
pub async fn run(exec: Arc<dyn Executor>, cfg: WorkerConfig, flags: StopFlags) -> Result<WorkerExit, String> {
    let spec = cfg.run.read_spec(&cfg.job)?;
    let claim = if cfg.run.claim(&cfg.job).exists() {
        cfg.run.read_claim(&cfg.job)?
    } else {
        // Submitted by a build before the fence: such jobs have epoch 0 after the schema
        // upgrade, and the format-1 segments of their earlier attempts read as epoch 0.
        tracing::warn!(job = %cfg.job, "no claim.json in the run directory (submitted by an older disco): claim 0");
        Claim { epoch: 0, checkpoints: vec![] }
    };
    if finished(&cfg.run, &cfg.job, claim.epoch) {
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
        match run_attempt(&exec, &cfg, &spec, &claim, &flags, attempt, &who).await? {
            Attempt::Retry(e) if tries < MAX_TRIES => {
                tracing::warn!(job = %cfg.job, attempt, "attempt failed, retrying from the newest checkpoint: {e}");
            }
            Attempt::Retry(e) => {
                let error = format!("{e} (after {tries} attempts)");
                let end = vec![Record::End(End::Failed { error: error.clone() })];
                write_end(&cfg, claim.epoch, attempt, u32::MAX, &who, end)?;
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
fn write_end(cfg: &WorkerConfig, epoch: i64, attempt: u32, seq: u32, who: &str, records: Vec<Record>) -> Result<(), String> {
    Segment { job: cfg.job.clone(), epoch, attempt, seq, resume_cycle: None, worker: who.to_string(), records }
        .write(&cfg.run.results(&cfg.job))
        .map(|_| ())
}

async fn run_attempt(
    exec: &Arc<dyn Executor>,
    cfg: &WorkerConfig,
    spec: &JobSpec,
    claim: &Claim,
    flags: &StopFlags,
    attempt: u32,
    who: &str,
) -> Result<Attempt, String> {
    let ckpts = cfg.run.checkpoints();
    let (r2, j2, c2) = (cfg.run.clone(), cfg.job.clone(), claim.clone());
    let resume = tokio::task::spawn_blocking(move || resume_point(&r2, &j2, &c2)).await.ok().flatten();
    let resume_cycle = resume.as_ref().map(|r| r.0);
    let results = cfg.run.results(&cfg.job);
    // Segment 1 names the resume point at once: ingestion trims a lost attempt's rows by it.
    Segment { job: cfg.job.clone(), epoch: claim.epoch, attempt, seq: 1, resume_cycle, worker: who.to_string(), records: vec![] }
        .write(&results)?;
    tracing::info!(job = %cfg.job, attempt, resume = ?resume_cycle, "worker starting job");

    // Progress counts within the executor's phase (as `disco status` shows it).
    let live = Arc::new(Live {
        cycle: AtomicU64::new(0),
        total: AtomicU64::new(0),
        phase: Default::default(),
        changed: AtomicBool::new(false),
    });
    let done = Arc::new(AtomicBool::new(false));
    let ticker = {
        let (live, done, path) = (live.clone(), done.clone(), cfg.run.progress(&cfg.job));
        tokio::spawn(async move {
            let mut last = Instant::now() - Duration::from_secs(10);
            while !done.load(Ordering::SeqCst) {
                // Every 2 s, and at once when the phase changes.
                if live.changed.swap(false, Ordering::SeqCst) || last.elapsed() >= Duration::from_secs(2) {
                    last = Instant::now();
                    let (phase, stage) = live.phase.lock().map(|g| g.clone()).unwrap_or_default();
                    let p = serde_json::json!({
                        "attempt": attempt,
                        "phase": phase.map(|p| p.as_str()),
                        "stage": stage,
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
        epoch: claim.epoch,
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
        Ok(Err(JobError::BadCheckpoint(e))) => {
            // Set the checkpoint aside (kept for inspection as `.bad`): the next try resumes
            // from an older one.
            let c = resume_cycle.unwrap_or(0);
            if let Ok(p) = ckpts.path(&cfg.job, c) {
                let mut bad = p.clone().into_os_string();
                bad.push(".bad");
                let _ = std::fs::rename(&p, bad);
            }
            let why = format!("checkpoint at cycle {c} is invalid (it does not decode: {e}): using an older one");
            tracing::warn!(job = %cfg.job, "{why}");
            return Ok(Attempt::Retry(why));
        }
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
    /// Within the phase, as `disco status` shows it.
    cycle: AtomicU64,
    total: AtomicU64,
    phase: std::sync::Mutex<(Option<Phase>, String)>,
    /// The phase or stage changed since the progress file was written.
    changed: AtomicBool,
}

/// The [`JobSink`] of a worker: rows are buffered and written as a segment before each
/// checkpoint (so the checkpoint never runs ahead of the rows) and at the end.
struct FileSink {
    job: String,
    epoch: i64,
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
            epoch: self.epoch,
            attempt: self.attempt,
            seq: self.seq,
            resume_cycle: None,
            worker: self.who.clone(),
            records: std::mem::take(&mut self.buffer),
        };
        seg.write(&self.run.results(&self.job)).map(|_| ())
    }
}

impl FileSink {
    /// A sample just made: into the run directory (over a stale one), and named in the next
    /// segment.
    fn store_sample(&mut self, key: &str, data: Vec<u8>) -> Result<Vec<u8>, JobError> {
        let path = self.run.sample(key);
        // Jobs of one run sharing a sample may both make it: the same bytes (deterministic),
        // and the rename keeps the file whole.
        crate::atomic_file::write_atomic(&path, &CheckpointDir::encode(key, 0, &data))
            .map_err(|e| JobError::Retryable(format!("storing the sample at {}: {e}", path.display())))?;
        self.buffer.push(Record::Sample { key: key.to_string() });
        tracing::info!(key, "prepared sample stored in the run directory");
        Ok(data)
    }
}

impl JobSink for FileSink {
    fn extract(&mut self, e: Extract, h: Vec<Histogram>) {
        self.buffer.push(Record::Extract(Box::new(e), h));
    }

    fn snapshot(&mut self, s: Snapshot) {
        self.buffer.push(Record::Snapshot { cycle: s.cycle, stage: s.stage, data: s.encode() });
    }

    fn checkpoint(&mut self, cycle: u64, state: Vec<u8>) -> Result<(), JobError> {
        // Order rule: the rows ≤ cycle are durable before the checkpoint exists.
        let (done, total) = (self.live.cycle.load(Ordering::Relaxed), self.live.total.load(Ordering::Relaxed));
        self.buffer.push(Record::Progress { cycle: done, cycles_total: total.max(done) });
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

    fn phase(&mut self, phase: Phase, stage: &str) {
        if let Ok(mut g) = self.live.phase.lock()
            && (g.0 != Some(phase) || g.1 != stage)
        {
            if g.0 != Some(phase) {
                self.live.cycle.store(0, Ordering::Relaxed);
                self.live.total.store(0, Ordering::Relaxed);
            }
            *g = (Some(phase), stage.to_string());
            self.live.changed.store(true, Ordering::SeqCst);
        }
    }

    fn should_stop(&self) -> bool {
        self.flags.stopping()
    }

    fn wants_checkpoint(&self, _cycle: u64) -> bool {
        self.should_stop() || self.last_ckpt.elapsed().as_secs_f64() >= self.checkpoint_secs
    }

    fn sample(&mut self, key: &str, make: &mut MakeSample<'_>) -> Result<Vec<u8>, JobError> {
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
        let data = make(self)?;
        self.store_sample(key, data)
    }

    fn remake_sample(&mut self, key: &str, why: &str, make: &mut MakeSample<'_>) -> Result<Vec<u8>, JobError> {
        tracing::warn!(key, "the stored prepared sample does not decode ({why}): preparing it again to replace it");
        let data = make(self)?;
        self.store_sample(key, data)
    }
}
