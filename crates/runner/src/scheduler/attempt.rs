//! One attempt at one job: claim (done by the pool) → choose the checkpoint to resume from
//! → trim the results after it → run the executor on a blocking thread with a [`Sink`] and a
//! lease [`Ticker`] → commit the outcome, guarded by the lease.

use std::collections::HashSet;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use super::joblog::{self, with_job_log};
use super::lease::Ticker;
use super::resume;
use super::shared::Shared;
use super::sink::{JobState, Sink};
use crate::executor::JobError;
use crate::queue::{Claimed, JobStatus, Lease, Outcome};
use crate::results::JobSummary;
use crate::spec::JobSpec;

/// How the executor's thread ended.
enum Ran {
    Returned(Result<Box<JobSummary>, JobError>),
    Panicked(String),
    /// Asked to stop, it did not return within `stop_grace`: left behind (its later writes
    /// are refused, its lease being given up).
    Abandoned,
    ThreadFailed(String),
}

/// Run one claimed job. `Some(error)` when the attempt stopped because its results could not
/// be stored (the job is then interrupted, and the worker should wait before claiming again).
pub(super) async fn run_one(sh: &Arc<Shared>, c: Claimed, worker: usize) -> Option<String> {
    let lease = c.lease.clone();
    let id = c.id.clone();
    // A job id from the database becomes folder and file names only once it is known to be one.
    if let Err(e) = crate::spec::check_job_id(&id) {
        let error = format!("{e}: the database holds a job id this program does not make; refusing to run it");
        tracing::error!("{error}");
        finish(sh, worker, &lease, Outcome::Failed { error, retry: false }).await;
        return None;
    }
    let spec: JobSpec = match serde_json::from_str(&c.spec_json) {
        Ok(s) => s,
        Err(e) => {
            finish(sh, worker, &lease, Outcome::Failed { error: format!("stored job spec unreadable: {e}"), retry: false }).await;
            return None;
        }
    };
    let state = Arc::new(JobState::new());
    let bar = sh.bars.as_ref().map(|b| b.job(spec.test.clone().unwrap_or_else(|| id.clone()), spec.load_path.clone()));
    let done = Arc::new(AtomicBool::new(false));
    let ticker = Ticker {
        writer: sh.writer.clone(),
        lease: lease.clone(),
        lease_len: sh.cfg.lease,
        heartbeat: sh.cfg.heartbeat,
        global_stop: sh.cfg.stop.clone(),
        state: state.clone(),
        bar: bar.clone(),
        done: done.clone(),
    }
    .spawn();
    let ran = run_from_checkpoints(sh, worker, &lease, &spec, c.attempts, &state).await;
    done.store(true, Ordering::SeqCst);
    let _ = ticker.await;
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let ran = ran?;
    let outcome = outcome_of(sh, &lease, ran, &state).await;
    let storage = state.storage_error.lock().ok().and_then(|g| g.clone());
    let status = finish(sh, worker, &lease, outcome).await.flatten();
    if status == Some(JobStatus::Done) {
        let ck = sh.ckpts.clone();
        let jid = id.clone();
        let _ = tokio::task::spawn_blocking(move || ck.remove_job(&jid)).await;
    }
    if matches!(status, Some(JobStatus::Done | JobStatus::Failed))
        && let Some(b) = &sh.bars
    {
        b.job_finished();
    }
    tracing::info!(job = %id, applied = status.is_some(), status = ?status.map(JobStatus::as_str), "job attempt ended");
    if status == Some(JobStatus::Interrupted) { storage } else { None }
}

/// Record the outcome, retrying on database errors; `None` if it could not be recorded before
/// the pool stopped (the job stays `running` under our lease, which the next process takes
/// over at once since our lock file goes with us).
async fn finish(sh: &Shared, worker: usize, lease: &Lease, outcome: Outcome) -> Option<Option<JobStatus>> {
    let what = format!("recording the outcome of job {}", lease.job);
    sh.persist(worker, &what, false, || sh.finish(lease, outcome.clone())).await
}

/// Choose a checkpoint, trim, run; again from an older checkpoint when the executor cannot
/// decode the one it was given. `None` if the attempt could not start (lease lost, or the
/// pool stopped while the database failed).
async fn run_from_checkpoints(
    sh: &Arc<Shared>,
    worker: usize,
    lease: &Lease,
    spec: &JobSpec,
    attempts: i64,
    state: &Arc<JobState>,
) -> Option<Ran> {
    let id = &lease.job;
    let mut skip = HashSet::new();
    loop {
        let what = format!("choosing the checkpoint job {id} resumes from");
        let (resume, notes) = sh.persist(worker, &what, true, || resume::choose(sh, id, &skip)).await?;
        for n in &notes {
            joblog::warn(&sh.logs, id, n);
        }
        let resume_cycle = resume.as_ref().map(|r| r.cycle);
        let what = format!("starting job {id}");
        if let Some(why) = sh.persist(worker, &what, true, || sh.writer.begin(lease, resume_cycle)).await? {
            tracing::warn!(job = %id, "{why}: not started");
            return None;
        }
        // Checkpoint files past the resume point are unusable now (their records are gone).
        let ck = sh.ckpts.clone();
        let jid = id.clone();
        let _ = tokio::task::spawn_blocking(move || ck.remove_after(&jid, resume_cycle)).await;
        tracing::info!(job = %id, attempt = attempts, resume = ?resume_cycle, "starting job");
        let sink = Sink {
            lease: lease.clone(),
            writer: sh.writer.clone(),
            read: sh.read.clone(),
            ckpts: sh.ckpts.clone(),
            state: state.clone(),
            global_stop: sh.cfg.stop.clone(),
            checkpoint_secs: sh.cfg.checkpoint_secs,
            checkpoint_every: sh.cfg.checkpoint_every,
            last_ckpt: Instant::now(),
            last_ckpt_cycle: resume_cycle.unwrap_or(0),
            sample_locks: sh.sample_locks.clone(),
            rt: tokio::runtime::Handle::current(),
            sample_spec: serde_json::to_string(&spec.sample).unwrap_or_default(),
        };
        let ran = execute(sh, spec.clone(), resume.map(|r| r.payload), sink, state).await;
        match (ran, resume_cycle) {
            (Ran::Returned(Err(JobError::BadCheckpoint(e))), Some(cycle)) => {
                joblog::warn(&sh.logs, id, &format!("checkpoint at cycle {cycle} is invalid (it does not decode: {e}): using an older one"));
                skip.insert(cycle);
            }
            (ran, _) => return Some(ran),
        }
    }
}

/// Run the executor on a blocking thread, its tracing into the job's log, a panic caught;
/// once a stop is asked for, wait at most `stop_grace` for it.
async fn execute(sh: &Arc<Shared>, spec: JobSpec, payload: Option<Vec<u8>>, mut sink: Sink, state: &JobState) -> Ran {
    let exec = sh.exec.clone();
    let log_dir = sh.logs.clone();
    let mut handle = tokio::task::spawn_blocking(move || {
        with_job_log(&log_dir, &spec.id, || {
            std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| exec.execute(&spec, payload, &mut sink)))
        })
    });
    let mut stop_seen: Option<Instant> = None;
    loop {
        tokio::select! {
            r = &mut handle => return match r {
                Ok(Ok(r)) => Ran::Returned(r.map(Box::new)),
                Ok(Err(panic)) => Ran::Panicked(crate::executor::panic_message(&*panic)),
                Err(e) => Ran::ThreadFailed(e.to_string()),
            },
            _ = tokio::time::sleep(std::time::Duration::from_millis(100)) => {
                if state.stop.load(Ordering::SeqCst) || sh.stopping() {
                    let since = *stop_seen.get_or_insert_with(Instant::now);
                    if since.elapsed() >= sh.cfg.stop_grace {
                        return Ran::Abandoned;
                    }
                }
            }
        }
    }
}

/// The outcome to commit for what the executor returned; a success is one only once
/// everything it sent is committed. Storage failures interrupt the job (they are not its
/// fault and must not use up its attempts).
async fn outcome_of(sh: &Shared, lease: &Lease, ran: Ran, state: &JobState) -> Outcome {
    let storage_failed = state.storage_error.lock().map(|g| g.is_some()).unwrap_or(false);
    match ran {
        Ran::Returned(Ok(summary)) => match sh.writer.flush(Some(lease)).await {
            Ok(None) => Outcome::Done { summary, cycle: state.cycle.load(Ordering::SeqCst) },
            // Refused (the lease is gone): the finish is refused too.
            Ok(Some(crate::store::Unstored::Refused(_))) => Outcome::Interrupted,
            Ok(Some(crate::store::Unstored::Failed(e))) => {
                state.storage_failed(&format!("storing results failed: {e}"));
                Outcome::Interrupted
            }
            Err(e) => {
                state.storage_failed(&e.to_string());
                Outcome::Interrupted
            }
        },
        Ran::Returned(Err(JobError::Interrupted)) => Outcome::Interrupted,
        Ran::Returned(Err(JobError::Fatal(e))) => Outcome::Failed { error: e, retry: false },
        Ran::Returned(Err(JobError::Retryable(_))) if storage_failed => Outcome::Interrupted,
        Ran::Returned(Err(JobError::Retryable(e))) => Outcome::Failed { error: e, retry: true },
        Ran::Returned(Err(JobError::BadCheckpoint(e))) => {
            Outcome::Failed { error: format!("the executor found a checkpoint it was not given: {e}"), retry: false }
        }
        Ran::Panicked(msg) => Outcome::Failed { error: format!("executor panicked: {msg}"), retry: true },
        Ran::Abandoned => {
            joblog::warn(
                &sh.logs,
                &lease.job,
                &format!(
                    "did not stop within {:.0} s of being asked to: left interrupted at its last checkpoint",
                    sh.cfg.stop_grace.as_secs_f64()
                ),
            );
            Outcome::Interrupted
        }
        Ran::ThreadFailed(e) => Outcome::Failed { error: format!("executor thread failed: {e}"), retry: true },
    }
}
