//! Writer-side operations of the Slurm backend: submitted tasks, ingested result segments,
//! Slurm's view of the tasks. Each [`SlurmOp`] runs inside one `BEGIN IMMEDIATE` transaction
//! of the store's writer, so a segment's rows and the record that it was ingested commit
//! together: exactly once, across processes, whatever crashes. A segment whose epoch is not
//! its job's current one is refused (recorded as seen, nothing stored): the same fence as the
//! local workers' writes (`queue.rs`).

use sqlx::{Row, SqliteConnection};

use crate::queue;
use crate::segment::{Record, Segment};
use crate::slurm::cli::TaskInfo;
use crate::store;

/// A task in its final state is released at once when its job already has an outcome;
/// one whose worker left none (SIGKILL, node lost) only after this long, so that result files
/// still in flight on a network filesystem (NFS caches directory listings) are not missed.
pub const RELEASE_GRACE_MS: i64 = 30_000;

/// One job handed to one array task.
#[derive(Debug, Clone)]
pub struct Submitted {
    pub job: String,
    pub run_dir: String,
    pub array_job: u64,
    pub task: u32,
}

impl Submitted {
    pub fn slurm_id(&self) -> String {
        format!("{}_{}", self.array_job, self.task)
    }
}

/// A segment read and verified by the follower, with the samples it names.
#[derive(Debug, Clone)]
pub struct SegmentIn {
    pub path: String,
    pub crc: u32,
    pub seg: Segment,
    /// (key, payload) of `Record::Sample`s whose file could be read.
    pub samples: Vec<(String, Vec<u8>)>,
}

#[derive(Debug)]
pub enum SlurmOp {
    /// Reserve a campaign's runnable jobs under `owner` (see [`queue::slurm_reserve`]):
    /// how many.
    Reserve { campaign: String, owner: String, auto: Option<i64> },
    /// Give back what `owner` reserved: how many.
    Unreserve { owner: String },
    /// sbatch accepted these tasks (reserved by `reserved_by`): how many were recorded.
    Submitted { reserved_by: String, tasks: Vec<Submitted> },
    /// Ingest one segment: 1, or 0 if it was ingested before.
    Segment(SegmentIn),
    /// A running attempt's progress file.
    /// `phase` and `stage` as the worker's progress file names them (`None`: unchanged).
    Progress { job: String, cycle: u64, cycles_total: u64, phase: Option<String>, stage: Option<String> },
    /// What squeue/sacct said: (job, slurm id, info); how many jobs were released.
    View { tasks: Vec<(String, String, TaskInfo)> },
}

/// Apply one request; the count it reports (see [`SlurmOp`]).
pub(crate) async fn apply(conn: &mut SqliteConnection, op: &SlurmOp, now: i64) -> Result<u64, sqlx::Error> {
    Ok(match op {
        SlurmOp::Reserve { campaign, owner, auto } => {
            queue::slurm_reserve(conn, campaign, owner, *auto, now).await?
        }
        SlurmOp::Unreserve { owner } => queue::slurm_unreserve(conn, owner, now).await?,
        SlurmOp::Submitted { reserved_by, tasks } => {
            let mut n = 0;
            for t in tasks {
                if !queue::slurm_assign(conn, &t.job, reserved_by, &t.slurm_id(), now).await? {
                    continue;
                }
                sqlx::query(
                    "INSERT INTO slurm_tasks (job, run_dir, slurm_id, array_job, task, submitted_at) VALUES (?,?,?,?,?,?)
                     ON CONFLICT(job) DO UPDATE SET run_dir = excluded.run_dir, slurm_id = excluded.slurm_id,
                       array_job = excluded.array_job, task = excluded.task, submits = slurm_tasks.submits + 1,
                       active = 1, state = NULL, reason = NULL, node = NULL, elapsed = NULL, requeues = 0,
                       submitted_at = excluded.submitted_at, seen_at = NULL, ended_at = NULL",
                )
                .bind(&t.job)
                .bind(&t.run_dir)
                .bind(t.slurm_id())
                .bind(t.array_job as i64)
                .bind(t.task as i64)
                .bind(now)
                .execute(&mut *conn)
                .await?;
                n += 1;
            }
            n
        }
        SlurmOp::Segment(s) => ingest_segment(conn, s, now).await? as u64,
        SlurmOp::Progress { job, cycle, cycles_total, phase, stage } => {
            queue::slurm_progress(conn, job, *cycle, *cycles_total, phase.as_deref(), stage.as_deref(), now).await?;
            0
        }
        SlurmOp::View { tasks } => {
            let mut released = 0;
            for (job, sid, info) in tasks {
                released += apply_view(conn, job, sid, info, now).await? as u64;
            }
            released
        }
    })
}

async fn ingest_segment(conn: &mut SqliteConnection, s: &SegmentIn, now: i64) -> Result<bool, sqlx::Error> {
    let seen: Option<i64> =
        sqlx::query_scalar("SELECT 1 FROM result_segments WHERE path = ?").bind(&s.path).fetch_optional(&mut *conn).await?;
    if seen.is_some() {
        return Ok(false);
    }
    let seg = &s.seg;
    let job = seg.job.as_str();
    let Some(spec) = sqlx::query("SELECT spec, epoch FROM jobs WHERE id = ?").bind(job).fetch_optional(&mut *conn).await? else {
        tracing::warn!(path = %s.path, "result segment of a job this database does not have: skipped");
        return Ok(false);
    };
    let epoch: i64 = spec.try_get("epoch")?;
    if seg.epoch != epoch {
        // The fence: written under an older claim (a task reported ended that wrote on, or a
        // job since claimed by a local worker or submitted again). Its rows are not stored;
        // the path is recorded so that it is not read again.
        tracing::warn!(
            job,
            path = %s.path,
            "result segment of claim {} refused: the job's claim is now {epoch} (another worker holds or held it since)",
            seg.epoch
        );
        record_seen(conn, s, now).await?;
        return Ok(false);
    }
    if seg.seq == 1 {
        // A new attempt: rows after its resume point are from a lost attempt.
        store::trim_after(conn, job, seg.resume_cycle).await?;
        queue::slurm_started(conn, job, now).await?;
    }
    for r in &seg.records {
        match r {
            Record::Extract(e, h) => store::insert_extract(conn, job, e, h).await?,
            Record::Snapshot { cycle, stage, data } => match crate::snapshot::Snapshot::decode(data, *cycle, *stage) {
                Ok(snap) => crate::snapshot::insert(conn, job, &snap, data).await?,
                // Checksummed with its segment, so this is a format from another build.
                Err(e) => tracing::warn!(job, cycle, "snapshot in {} not readable: {e}", s.path),
            },
            Record::Stage(ev) => store::upsert_stage(conn, job, ev).await?,
            Record::Checkpoint { cycle, path, crc, bytes } => {
                store::record_checkpoint(conn, job, *cycle, path, *crc, *bytes, now).await?
            }
            Record::Sample { key } => {
                if let Some((_, data)) = s.samples.iter().find(|(k, _)| k == key) {
                    let spec_json: String = spec.try_get("spec")?;
                    let sample = serde_json::from_str::<crate::spec::JobSpec>(&spec_json)
                        .ok()
                        .and_then(|j| serde_json::to_string(&j.sample).ok())
                        .unwrap_or_default();
                    store::put_sample(conn, key, &sample, data, false, now).await?;
                }
            }
            Record::Progress { cycle, cycles_total } => {
                queue::slurm_progress(conn, job, *cycle, *cycles_total, None, None, now).await?
            }
            Record::End(end) => queue::slurm_end(conn, job, end, now).await?,
        }
    }
    record_seen(conn, s, now).await?;
    Ok(true)
}

/// The segment was read: never again (committed with whatever it stored).
async fn record_seen(conn: &mut SqliteConnection, s: &SegmentIn, now: i64) -> Result<(), sqlx::Error> {
    sqlx::query("INSERT INTO result_segments (path, job, attempt, seq, crc, ingested_at) VALUES (?,?,?,?,?,?)")
        .bind(&s.path)
        .bind(&s.seg.job)
        .bind(s.seg.attempt as i64)
        .bind(s.seg.seq as i64)
        .bind(s.crc as i64)
        .bind(now)
        .execute(&mut *conn)
        .await?;
    Ok(())
}

/// Record Slurm's view of one task; release the job once the task is over. Returns whether
/// it was released.
async fn apply_view(conn: &mut SqliteConnection, job: &str, sid: &str, info: &TaskInfo, now: i64) -> Result<bool, sqlx::Error> {
    let r = sqlx::query(
        "UPDATE slurm_tasks SET state = ?, reason = ?, node = COALESCE(?, node), elapsed = COALESCE(?, elapsed),
           requeues = MAX(requeues, ?), seen_at = ?,
           ended_at = CASE WHEN ? THEN COALESCE(ended_at, ?) ELSE NULL END
         WHERE job = ? AND slurm_id = ? AND active = 1",
    )
    .bind(&info.state)
    .bind(&info.reason)
    .bind(&info.node)
    .bind(&info.elapsed)
    .bind(info.requeues as i64)
    .bind(now)
    .bind(info.is_final())
    .bind(now)
    .bind(job)
    .bind(sid)
    .execute(&mut *conn)
    .await?;
    if r.rows_affected() == 0 || !info.is_final() {
        return Ok(false);
    }
    let row = sqlx::query("SELECT t.ended_at, j.status FROM slurm_tasks t JOIN jobs j ON j.id = t.job WHERE t.job = ?")
        .bind(job)
        .fetch_one(&mut *conn)
        .await?;
    let ended_at: i64 = row.try_get::<Option<i64>, _>("ended_at")?.unwrap_or(now);
    let status: String = row.try_get("status")?;
    if status == "running" && now - ended_at < RELEASE_GRACE_MS {
        return Ok(false);
    }
    let note = format!("Slurm task {sid} ended {} without a result from its worker", info.state);
    queue::slurm_release(conn, job, &queue::slurm_owner(sid), &note, now).await?;
    sqlx::query("UPDATE slurm_tasks SET active = 0 WHERE job = ?").bind(job).execute(&mut *conn).await?;
    Ok(true)
}
