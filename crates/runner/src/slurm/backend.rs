//! Submit, follow and cancel a campaign's Slurm tasks (the database side; the task side is
//! `crate::worker`).
//!
//! Submit: reserve the runnable jobs in the database (so no local worker and no second
//! submit takes them), write their specs into the run directory, `sbatch` one array per at
//! most `MaxArraySize` jobs, then hand each job to its task (`lease_owner = slurm:<id>`). If
//! sbatch fails the reservation is given back.
//!
//! Follow (every few seconds while `disco run --backend slurm` waits, and at each `disco
//! status`): ingest new result segments in order, progress files, then squeue/sacct; a task
//! Slurm reports ended releases its job (one whose worker left no outcome becomes
//! `interrupted`, resumable from its checkpoint).

use std::collections::HashSet;
use std::path::{Path, PathBuf};

use sqlx::{Row, SqlitePool};

use super::cli::{self, SlurmError};
use super::config::SlurmSettings;
use super::script;
use crate::campaign::Campaign;
use crate::checkpoint::CheckpointDir;
use crate::ingest::{SegmentIn, SlurmOp, Submitted};
use crate::rundir::RunDir;
use crate::segment::{self, Record, Segment};
use crate::store::{self, Store, StoreError};

#[derive(Debug, thiserror::Error)]
pub enum BackendError {
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error(transparent)]
    Slurm(#[from] SlurmError),
    #[error("run directory {}: {}", .0.display(), .1)]
    RunDir(PathBuf, String),
}

type R<T> = Result<T, BackendError>;

/// One array submitted.
#[derive(Debug, Clone)]
pub struct ArraySubmitted {
    pub array_job: u64,
    pub script: PathBuf,
    pub jobs: Vec<String>,
}

/// Whether the database has ever sent jobs to Slurm (so `status` needs to follow them).
pub async fn has_slurm_tasks(pool: &SqlitePool) -> Result<bool, StoreError> {
    let t: Option<String> = sqlx::query_scalar("SELECT name FROM sqlite_master WHERE type = 'table' AND name = 'slurm_tasks'")
        .fetch_optional(pool)
        .await?;
    if t.is_none() {
        return Ok(false);
    }
    Ok(sqlx::query_scalar::<_, i64>("SELECT COUNT(*) FROM slurm_tasks").fetch_one(pool).await? > 0)
}

/// The scripts a submission would send, without sending anything (`--dry-run`): the
/// campaign's jobs that are not finished (per the database, if it exists), in arrays of at
/// most `max_array` tasks.
pub fn plan_scripts(s: &SlurmSettings, campaign: &str, jobs: &[String], max_array: usize) -> Vec<(Vec<String>, String)> {
    jobs.chunks(max_array.max(1)).map(|c| (c.to_vec(), script::render(s, campaign, c))).collect()
}

/// Submit the campaign's runnable jobs (already submitted to the database) to Slurm.
/// `auto`: a waiting `disco run` resubmitting on its own (skips jobs cancelled in Slurm and
/// jobs submitted `max_submits` times).
pub async fn submit(store: &Store, c: &Campaign, s: &SlurmSettings, auto: Option<i64>) -> R<Vec<ArraySubmitted>> {
    let run = RunDir::new(&s.run_dir).map_err(|e| BackendError::RunDir(s.run_dir.clone(), e.to_string()))?;
    // The reservation's owner has a lock file like a local pool's: if this process dies before
    // it hands the jobs to their tasks (or gives them back), the next run, daemon or submit
    // sees the lock free and releases them.
    let owner = format!("slurm-submit:{}", crate::owner::owner_id());
    let owners = store.owners_dir();
    let _lock = crate::owner::OwnerFile::create(&owners, &owner, "submit", 0)
        .map_err(|e| StoreError::Other(format!("creating the lock file of this process in {}: {e}", owners.display())))?;
    crate::scheduler::reap_dead_owners(&store.writer, &store.read, &owner, &owners).await?;
    store.writer.slurm(SlurmOp::Reserve { campaign: c.name.clone(), owner: owner.clone(), auto }).await?;
    let rows = sqlx::query("SELECT id, spec, epoch FROM jobs WHERE lease_owner = ? ORDER BY seq")
        .bind(&owner)
        .fetch_all(&store.read)
        .await
        .map_err(StoreError::from)?;
    if rows.is_empty() {
        return Ok(vec![]);
    }
    let result = send(store, c, s, &run, &owner, &rows).await;
    // Whatever was not handed to a task goes back (sbatch failed, or a run-dir error).
    store.writer.slurm(SlurmOp::Unreserve { owner }).await?;
    result
}

async fn send(
    store: &Store,
    c: &Campaign,
    s: &SlurmSettings,
    run: &RunDir,
    owner: &str,
    rows: &[sqlx::sqlite::SqliteRow],
) -> R<Vec<ArraySubmitted>> {
    let rd_err = |e: String| BackendError::RunDir(run.root().to_path_buf(), e);
    let local = store.checkpoints();
    let mut ids = Vec::with_capacity(rows.len());
    for r in rows {
        let id: String = r.try_get("id").map_err(StoreError::from)?;
        let spec: String = r.try_get("spec").map_err(StoreError::from)?;
        let epoch: i64 = r.try_get("epoch").map_err(StoreError::from)?;
        crate::rundir::check_job_id(&id).map_err(rd_err)?;
        // The stored spec, byte for byte: what a local worker would run.
        crate::atomic_file::write_atomic(&run.spec(&id), spec.as_bytes()).map_err(|e| rd_err(e.to_string()))?;
        carry_local_checkpoint(&local, &run.checkpoints(), &id);
        write_claim(&store.read, run, &id, epoch).await?;
        ids.push(id);
    }
    std::fs::create_dir_all(run.slurm()).map_err(|e| rd_err(e.to_string()))?;
    let max_array = cli::max_array_size().await? as usize;
    let stamp = store::now_ms();
    let mut out = Vec::new();
    for (k, (jobs, text)) in plan_scripts(s, &c.name, &ids, max_array).into_iter().enumerate() {
        let path = run.slurm().join(format!("submit-{stamp}-{k}.sh"));
        crate::atomic_file::write_atomic(&path, text.as_bytes()).map_err(|e| rd_err(e.to_string()))?;
        let array_job = cli::sbatch(&path).await?;
        let tasks: Vec<Submitted> = jobs
            .iter()
            .enumerate()
            .map(|(i, j)| Submitted { job: j.clone(), run_dir: run.root().display().to_string(), array_job, task: i as u32 })
            .collect();
        store.writer.slurm(SlurmOp::Submitted { reserved_by: owner.to_string(), tasks }).await?;
        out.push(ArraySubmitted { array_job, script: path, jobs });
    }
    Ok(out)
}

/// Hand the task its claim: the job's epoch, and the checkpoints the database trusts (recorded,
/// with every extract row they depend on still stored), the only ones besides its own it may
/// resume from.
pub async fn write_claim(read: &SqlitePool, run: &RunDir, job: &str, epoch: i64) -> R<()> {
    let mut checkpoints = Vec::new();
    for (cycle, crc, need) in store::checkpoint_records(read, job).await? {
        let have = store::extracts_upto(read, job, cycle).await?;
        if need.is_none_or(|n| have >= n) {
            checkpoints.push((cycle, crc));
        }
    }
    let claim = crate::rundir::Claim { epoch, checkpoints };
    run.write_claim(job, &claim).map_err(|e| BackendError::RunDir(run.root().to_path_buf(), e.to_string()))
}

/// A job that ran locally for a while continues on Slurm from its newest local checkpoint
/// (copied into the run directory if that has none).
fn carry_local_checkpoint(local: &CheckpointDir, shared: &CheckpointDir, job: &str) {
    if !shared.list(job).is_empty() {
        return;
    }
    if let Some((cycle, payload)) = local.load_newest_valid(job)
        && let Err(e) = shared.write(job, cycle, &payload)
    {
        tracing::warn!(job, "could not copy the local checkpoint into the run directory: {e}");
    }
}

/// How long an active task may go unlisted by both squeue and sacct before it is taken as
/// ended (`UNKNOWN`): long beside sacct's lag of seconds, short beside a job.
const UNSEEN_MS: i64 = 120_000;

/// What one follow pass did.
#[derive(Debug, Clone, Default)]
pub struct FollowReport {
    pub ingested: usize,
    pub released: u64,
    /// Damaged segments, Slurm commands that failed: for the user, nothing was lost.
    pub warnings: Vec<String>,
}

/// Ingest every new result segment of every job ever sent to Slurm, then ask Slurm about the
/// active tasks and release the ended ones.
pub async fn follow(store: &Store) -> Result<FollowReport, StoreError> {
    let mut rep = ingest_all(store).await?;
    let active: Vec<(String, String, i64)> =
        sqlx::query_as("SELECT job, slurm_id, COALESCE(seen_at, submitted_at) FROM slurm_tasks WHERE active = 1")
            .fetch_all(&store.read)
            .await?;
    if active.is_empty() {
        return Ok(rep);
    }
    let ids: Vec<String> = active.iter().map(|a| a.1.clone()).collect();
    match cli::task_states(&ids).await {
        Ok(mut states) => {
            let now = store::now_ms();
            // A task Slurm has not answered for in UNSEEN_MS is over, as far as anyone can know.
            let view = active
                .into_iter()
                .filter_map(|(job, sid, seen)| match states.remove(&sid) {
                    Some(i) => Some((job, sid, i)),
                    None => (now - seen > UNSEEN_MS).then(|| (job, sid, cli::TaskInfo::unknown())),
                })
                .collect();
            rep.released = store.writer.slurm(SlurmOp::View { tasks: view }).await?;
            // A task that ended after its results were listed: pick up what it wrote last.
            if rep.released > 0 {
                let more = ingest_all(store).await?;
                rep.ingested += more.ingested;
                rep.warnings.extend(more.warnings);
            }
        }
        Err(e) => rep.warnings.push(format!("could not ask Slurm about the tasks: {e}")),
    }
    Ok(rep)
}

/// The database side of the result files alone: ingest every new segment of every job sent
/// to a run directory (in order, each once), and the progress of running attempts.
pub async fn ingest_all(store: &Store) -> Result<FollowReport, StoreError> {
    let mut rep = FollowReport::default();
    let tasks = sqlx::query("SELECT t.job, t.run_dir, t.active, j.status FROM slurm_tasks t JOIN jobs j ON j.id = t.job")
        .fetch_all(&store.read)
        .await?;
    let done: HashSet<String> = sqlx::query_scalar("SELECT path FROM result_segments").fetch_all(&store.read).await?.into_iter().collect();
    for t in &tasks {
        let job: String = t.try_get("job")?;
        let run_dir: String = t.try_get("run_dir")?;
        let Ok(run) = RunDir::new(&run_dir) else { continue };
        rep.ingested += ingest_job(store, &run, &job, &done, &mut rep.warnings).await?;
        let status: Option<String> =
            sqlx::query_scalar("SELECT status FROM jobs WHERE id = ?").bind(&job).fetch_optional(&store.read).await?;
        if t.try_get::<i64, _>("active")? == 1
            && status.as_deref() == Some("running")
            && let Some((cycle, total, phase, stage)) = read_progress(&run.progress(&job))
        {
            store.writer.slurm(SlurmOp::Progress { job: job.clone(), cycle, cycles_total: total, phase, stage }).await?;
        }
    }
    Ok(rep)
}

/// Ingest a job's new segments in order; stop at the first damaged one (later segments
/// would leave a gap). Returns how many were ingested.
async fn ingest_job(store: &Store, run: &RunDir, job: &str, done: &HashSet<String>, warnings: &mut Vec<String>) -> Result<usize, StoreError> {
    let mut n = 0;
    for (_, _, path) in segment::list(&run.results(job)) {
        let key = path.display().to_string();
        if done.contains(&key) {
            continue;
        }
        let seg = std::fs::read(&path).map_err(|e| e.to_string()).and_then(|b| Segment::decode(&b));
        let (seg, crc) = match seg {
            Ok((s, crc)) if s.job == job => (s, crc),
            Ok((s, _)) => {
                warnings.push(format!("{key} belongs to job {}, not {job}: ignored", s.job));
                continue;
            }
            Err(e) => {
                warnings.push(format!("result segment {key} is unreadable ({e}); later results of job {job} wait for it"));
                break;
            }
        };
        let samples = seg
            .records
            .iter()
            .filter_map(|r| if let Record::Sample { key } = r { Some(key.clone()) } else { None })
            .filter_map(|k| {
                let b = std::fs::read(run.sample(&k)).ok()?;
                let (kk, _, data) = CheckpointDir::decode(&b).ok()?;
                (kk == k).then_some((k, data))
            })
            .collect();
        n += store.writer.slurm(SlurmOp::Segment(SegmentIn { path: key, crc, seg, samples })).await? as usize;
    }
    Ok(n)
}

/// (cycle, cycles_total, phase, stage) of a worker's progress file; a phase name this build
/// does not know is left out.
fn read_progress(p: &Path) -> Option<(u64, u64, Option<String>, Option<String>)> {
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(p).ok()?).ok()?;
    let phase = v.get("phase").and_then(|p| p.as_str()).and_then(crate::executor::Phase::parse).map(|p| p.as_str().to_string());
    let stage = v.get("stage").and_then(|s| s.as_str()).map(str::to_string);
    Some((v.get("cycle")?.as_u64()?, v.get("cycles_total")?.as_u64()?, phase, stage))
}

/// `disco cancel` of a job held by a Slurm task: scancel it (the worker checkpoints on the
/// SIGTERM). Returns the task id, if there was one.
pub async fn cancel_task(pool: &SqlitePool, job: &str) -> R<Option<String>> {
    if !has_slurm_tasks(pool).await? {
        return Ok(None);
    }
    let sid: Option<String> = sqlx::query_scalar("SELECT slurm_id FROM slurm_tasks WHERE job = ? AND active = 1")
        .bind(job)
        .fetch_optional(pool)
        .await
        .map_err(StoreError::from)?;
    if let Some(s) = &sid {
        cli::scancel(std::slice::from_ref(s)).await?;
    }
    Ok(sid)
}

/// Jobs a submission would skip: finished, or held by a task or another submission.
pub async fn not_submittable(pool: &SqlitePool) -> Result<Vec<String>, StoreError> {
    Ok(sqlx::query_scalar("SELECT id FROM jobs WHERE status IN ('done', 'cancelled', 'failed') OR lease_owner IS NOT NULL")
        .fetch_all(pool)
        .await?)
}

/// Unfinished jobs of a campaign held by Slurm tasks (a local run must not wait for them:
/// nobody would ingest their results).
pub async fn slurm_held_jobs(pool: &SqlitePool, campaign: &str) -> Result<i64, StoreError> {
    Ok(sqlx::query_scalar(
        "SELECT COUNT(*) FROM jobs WHERE lease_owner LIKE 'slurm:%' AND status IN ('queued', 'running', 'interrupted')
         AND id IN (SELECT job FROM campaign_jobs WHERE campaign = ?)",
    )
    .bind(campaign)
    .fetch_one(pool)
    .await?)
}

/// Tasks of a campaign's jobs that Slurm has not yet said ended (a cancelled job's task may
/// still be checkpointing).
pub async fn active_tasks(pool: &SqlitePool, campaign: &str) -> Result<i64, StoreError> {
    Ok(sqlx::query_scalar(
        "SELECT COUNT(*) FROM slurm_tasks WHERE active = 1 AND job IN (SELECT job FROM campaign_jobs WHERE campaign = ?)",
    )
    .bind(campaign)
    .fetch_one(pool)
    .await?)
}

/// Unfinished jobs of a campaign that a Slurm task (or a submission) still holds.
pub async fn held_jobs(pool: &SqlitePool, campaign: &str) -> Result<i64, StoreError> {
    Ok(sqlx::query_scalar(
        "SELECT COUNT(*) FROM jobs WHERE lease_owner IS NOT NULL AND status IN ('queued', 'running', 'interrupted')
         AND id IN (SELECT job FROM campaign_jobs WHERE campaign = ?)",
    )
    .bind(campaign)
    .fetch_one(pool)
    .await?)
}
