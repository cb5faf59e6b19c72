//! One attempt at one job: claim (done by the pool) → load the newest valid checkpoint →
//! trim the results after it → run the executor on a blocking thread with a [`Sink`] and a
//! lease [`Ticker`] → commit the outcome, guarded by the lease.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use super::joblog::with_job_log;
use super::lease::Ticker;
use super::shared::Shared;
use super::sink::{JobState, Sink};
use crate::executor::JobError;
use crate::queue::{Claimed, JobStatus, Outcome};
use crate::results::JobSummary;
use crate::spec::JobSpec;
use crate::store::StoreError;

/// What the executor's thread returned: its result, or the panic it raised, or why the
/// thread could not be joined.
type Ran = Result<std::thread::Result<Result<JobSummary, JobError>>, tokio::task::JoinError>;

pub(super) async fn run_one(sh: &Arc<Shared>, c: Claimed) -> Result<(), StoreError> {
    let id = c.id.clone();
    let spec: JobSpec = match serde_json::from_str(&c.spec_json) {
        Ok(s) => s,
        Err(e) => {
            sh.finish(&id, Outcome::Failed { error: format!("stored job spec unreadable: {e}"), retry: false }).await?;
            return Ok(());
        }
    };
    // Newest valid checkpoint; extracts after it are from a lost future and are removed.
    let ck = sh.ckpts.clone();
    let jid = id.clone();
    let resume = tokio::task::spawn_blocking(move || ck.load_newest_valid(&jid)).await.ok().flatten();
    let resume_cycle = resume.as_ref().map(|r| r.0);
    sh.writer.trim_after(&id, resume_cycle).await?;
    tracing::info!(job = %id, attempt = c.attempts, resume = ?resume_cycle, "starting job");

    let state = Arc::new(JobState::new(resume_cycle.unwrap_or(0)));
    let bar = sh.bars.as_ref().map(|b| b.job(spec.test.clone().unwrap_or_else(|| id.clone()), spec.load_path.clone()));
    let done = Arc::new(AtomicBool::new(false));
    let ticker = Ticker {
        writer: sh.writer.clone(),
        owner: sh.owner.clone(),
        job: id.clone(),
        lease_ms: sh.cfg.lease_ms(),
        heartbeat: sh.cfg.heartbeat,
        global_stop: sh.cfg.stop.clone(),
        state: state.clone(),
        bar: bar.clone(),
        done: done.clone(),
    }
    .spawn();
    let sink = Sink {
        job: id.clone(),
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
    let ran = execute(sh, spec, resume.map(|r| r.1), sink).await;
    done.store(true, Ordering::SeqCst);
    let _ = ticker.await;
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let outcome = outcome_of(sh, &id, ran, state.cycle.load(Ordering::SeqCst)).await?;
    if let Some(e) = state.write_error.lock().ok().and_then(|g| g.clone()) {
        tracing::warn!(job = %id, "a write failed during the job: {e}");
    }
    let status = sh.finish(&id, outcome).await?;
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
    Ok(())
}

/// Run the executor on a blocking thread, its tracing into the job's log, a panic caught.
async fn execute(sh: &Arc<Shared>, spec: JobSpec, payload: Option<Vec<u8>>, mut sink: Sink) -> Ran {
    let exec = sh.exec.clone();
    let log_dir = sh.logs.clone();
    tokio::task::spawn_blocking(move || {
        with_job_log(&log_dir, &spec.id, || {
            std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| exec.execute(&spec, payload, &mut sink)))
        })
    })
    .await
}

/// The outcome to commit for what the executor returned; a success is one only once
/// everything it sent is committed.
async fn outcome_of(sh: &Shared, id: &str, ran: Ran, cycle: u64) -> Result<Outcome, StoreError> {
    Ok(match ran {
        Ok(Ok(Ok(summary))) => match sh.writer.flush(Some(id)).await? {
            Some(e) => Outcome::Failed { error: format!("storing results failed: {e}"), retry: true },
            None => Outcome::Done { summary: Box::new(summary), cycle },
        },
        Ok(Ok(Err(JobError::Interrupted))) => Outcome::Interrupted { cycle },
        Ok(Ok(Err(JobError::Fatal(e)))) => Outcome::Failed { error: e, retry: false },
        Ok(Ok(Err(JobError::Retryable(e)))) => Outcome::Failed { error: e, retry: true },
        Ok(Err(panic)) => {
            Outcome::Failed { error: format!("executor panicked: {}", crate::executor::panic_message(&*panic)), retry: true }
        }
        Err(e) => Outcome::Failed { error: format!("executor thread failed: {e}"), retry: true },
    })
}
