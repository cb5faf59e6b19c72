//! The job queue: the job states, and every SQL statement on the `jobs` table — the
//! transitions, run inside the writer's IMMEDIATE transactions, and the few reads the pool
//! makes of the queue.
//!
//! ```text
//! queued ──claim──▶ running ──▶ done | failed | cancelled
//!   ▲                  │  └─ graceful stop ─▶ interrupted ──claim──▶ running
//!   └── retryable error (attempts < max) ──┘   lease expired (owner died) ──claim──▶ running
//! ```
//! A claim selects and updates in one `BEGIN IMMEDIATE` transaction, so two processes can
//! never both take a job. Each claim increments the job's `epoch` and hands it out in a
//! [`Lease`]; every later write of the attempt is guarded by `epoch = ours AND status =
//! 'running'` ([`holds`]): a process that lost its lease (taken over, or the job cancelled)
//! changes nothing, however late its writes arrive.
//!
//! Taking a running job over (migration 0006): only when its owner is known to be gone
//! (`expire_leases`, from the owner's lock file) or when the claimer has seen the job's `beat`
//! unchanged for a whole lease on its own monotonic clock (the `stale` list of [`claim`]).
//! `lease_expires` is written for people reading the table, never compared across processes;
//! a running job without one (held by something that does not heartbeat here, such as a
//! cluster task) is never taken over by staleness.
//! States are stored as the lower-case names of [`JobStatus`] (the `CHECK` of
//! `migrations/0001_init.sql`); the SQL below spells them out as literals.

use sqlx::{Row, SqliteConnection, SqlitePool};

use crate::campaign::Campaign;
use crate::plan::JobPlan;
use crate::results::JobSummary;

/// Where a job is in the queue (the `jobs.status` column).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum JobStatus {
    Queued,
    Running,
    /// Stopped gracefully after a checkpoint; the next claim resumes it.
    Interrupted,
    Done,
    Failed,
    Cancelled,
}

impl JobStatus {
    pub const ALL: [JobStatus; 6] = [
        JobStatus::Queued,
        JobStatus::Running,
        JobStatus::Interrupted,
        JobStatus::Done,
        JobStatus::Failed,
        JobStatus::Cancelled,
    ];

    /// The stored text.
    pub const fn as_str(self) -> &'static str {
        match self {
            JobStatus::Queued => "queued",
            JobStatus::Running => "running",
            JobStatus::Interrupted => "interrupted",
            JobStatus::Done => "done",
            JobStatus::Failed => "failed",
            JobStatus::Cancelled => "cancelled",
        }
    }

    pub fn parse(s: &str) -> Option<JobStatus> {
        JobStatus::ALL.into_iter().find(|j| j.as_str() == s)
    }

    /// Still to be run by some worker (queued, running, or interrupted).
    pub fn is_unfinished(self) -> bool {
        matches!(self, JobStatus::Queued | JobStatus::Running | JobStatus::Interrupted)
    }
}

impl std::fmt::Display for JobStatus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// One claim of a job: the fence every write of the attempt carries.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct Lease {
    pub job: String,
    /// The job's `epoch` set by this claim.
    pub epoch: i64,
}

/// A job handed to a worker by [`claim`].
#[derive(Debug, Clone)]
pub struct Claimed {
    pub id: String,
    pub spec_json: String,
    pub attempts: i64,
    pub lease: Lease,
}

/// Progress of a running attempt, published with each heartbeat.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Progress {
    /// `None` until the executor reports (shown as `starting`).
    pub phase: Option<crate::executor::Phase>,
    pub stage: String,
    /// Cycles within the phase, and the phase's estimated total (`None`: unknown).
    pub cycle: u64,
    pub cycles_total: Option<u64>,
}

/// How an attempt ended, for [`finish`].
#[derive(Debug, Clone)]
pub enum Outcome {
    Done { summary: Box<JobSummary>, cycle: u64 },
    /// Stopped after a checkpoint (or abandoned when it did not stop in time); not a failed
    /// attempt.
    Interrupted,
    Failed { error: String, retry: bool },
}

type R<T> = Result<T, sqlx::Error>;

/// The status of `job`, if it exists.
async fn status_of(conn: &mut SqliteConnection, job: &str) -> R<Option<JobStatus>> {
    let s: Option<String> = sqlx::query_scalar("SELECT status FROM jobs WHERE id = ?").bind(job).fetch_optional(&mut *conn).await?;
    s.map(|s| JobStatus::parse(&s).ok_or_else(|| sqlx::Error::Decode(format!("unknown job status `{s}`").into()))).transpose()
}

pub async fn submit(conn: &mut SqliteConnection, c: &Campaign, now: i64) -> R<u64> {
    sqlx::query(
        "INSERT INTO campaigns (name, description, path, source, submitted_at) VALUES (?,?,?,?,?)
         ON CONFLICT(name) DO UPDATE SET description = excluded.description, path = excluded.path,
           source = excluded.source, submitted_at = excluded.submitted_at",
    )
    .bind(&c.name)
    .bind(&c.description)
    .bind(c.path.display().to_string())
    .bind(&c.source)
    .bind(now)
    .execute(&mut *conn)
    .await?;
    let mut new = 0;
    for (pos, j) in c.jobs.iter().enumerate() {
        let spec = serde_json::to_string(j).map_err(|e| sqlx::Error::Protocol(e.to_string()))?;
        let plan = JobPlan::of(j);
        let r = sqlx::query(
            "INSERT OR IGNORE INTO jobs (id, seq, test, load_path, mu, kn_r, spec, cost, sample_keys, status, created_at, updated_at)
             VALUES (?, (SELECT COALESCE(MAX(seq), 0) + 1 FROM jobs), ?, ?, ?, ?, ?, ?, ?, 'queued', ?, ?)",
        )
        .bind(&j.id)
        .bind(&j.test)
        .bind(&j.load_path)
        .bind(j.material.mu)
        .bind(j.material.kn_r)
        .bind(&spec)
        .bind(plan.cost)
        .bind(plan.keys_json())
        .bind(now)
        .bind(now)
        .execute(&mut *conn)
        .await?;
        new += r.rows_affected();
        sqlx::query("INSERT OR REPLACE INTO campaign_jobs (campaign, job, position) VALUES (?,?,?)")
            .bind(&c.name)
            .bind(&j.id)
            .bind(pos as i64)
            .execute(&mut *conn)
            .await?;
    }
    Ok(new)
}

/// Estimate the jobs inserted by a build before migration 0008 (`cost` NULL) from their
/// stored specs; a spec this build cannot read gets cost 0 (claimed last) and no keys.
/// Returns how many jobs were estimated.
pub async fn estimate_missing(conn: &mut SqliteConnection) -> R<u64> {
    let rows = sqlx::query("SELECT id, spec FROM jobs WHERE cost IS NULL").fetch_all(&mut *conn).await?;
    for row in &rows {
        let (id, spec): (String, String) = (row.try_get("id")?, row.try_get("spec")?);
        let plan = serde_json::from_str::<crate::spec::JobSpec>(&spec).map(|j| JobPlan::of(&j));
        let (cost, keys) = plan.as_ref().map_or((0.0, None), |p| (p.cost, Some(p.keys_json())));
        sqlx::query("UPDATE jobs SET cost = ?, sample_keys = ? WHERE id = ? AND cost IS NULL")
            .bind(cost)
            .bind(keys)
            .bind(&id)
            .execute(&mut *conn)
            .await?;
    }
    Ok(rows.len() as u64)
}

const IN_CAMPAIGN: &str = " AND id IN (SELECT job FROM campaign_jobs WHERE campaign = ?)";

/// The job's last attempt advanced: a checkpoint was recorded past the one it resumed from.
const PROGRESSED: &str = "EXISTS (SELECT 1 FROM checkpoints c WHERE c.job = jobs.id AND c.cycle > COALESCE(jobs.resume_cycle, -1))";

/// A running job another process may take over: owner gone (`lease_owner IS NULL`), or its
/// `beat` one the claimer saw unchanged for a lease (`?1`: a JSON array of `[id, beat]`).
const TAKEOVER: &str = "status = 'running' AND (lease_owner IS NULL OR EXISTS (SELECT 1 FROM json_each(?1) s
     WHERE json_extract(s.value, '$[0]') = jobs.id AND json_extract(s.value, '$[1]') = jobs.beat))";

/// The claim order (`?3`: the claimer, a process). First the jobs that would not wait: a job
/// needing a prepared sample (`sample_keys`, migration 0008) that a running job of this
/// process needs too and that is not stored yet would block on that job's preparation
/// (`scheduler::sink`, one maker per key), so it goes after every other runnable job — and is
/// still claimed when it is the only one. Then the longest expected job first (`cost`, LPT:
/// Table 5.1's stiff-disc jobs, 3–6 × the others, came last in campaign order and ended the
/// run on one worker), then campaign order (`seq`). Which worker runs a job never changes
/// its results.
const CLAIM_ORDER: &str = "EXISTS (SELECT 1 FROM json_each(jobs.sample_keys) k
       WHERE k.value NOT IN (SELECT key FROM samples)
         AND k.value IN (SELECT rk.value FROM jobs r, json_each(r.sample_keys) rk
                         WHERE r.status = 'running' AND r.lease_owner = ?3)),
     cost DESC, seq";

/// Claim the next runnable job (queued or interrupted and held by nobody, or running but taken
/// over — see the module documentation) for `owner`, in [`CLAIM_ORDER`]. `stale`: (job,
/// beat) pairs the caller has seen unchanged for a whole lease.
pub async fn claim(
    conn: &mut SqliteConnection,
    owner: &str,
    lease_ms: i64,
    campaign: Option<&str>,
    stale: &[(String, i64)],
    now: i64,
) -> R<Option<Claimed>> {
    let stale_json = serde_json::to_string(&stale.iter().map(|(j, b)| serde_json::json!([j, b])).collect::<Vec<_>>())
        .map_err(|e| sqlx::Error::Protocol(e.to_string()))?;
    let filter = if campaign.is_some() { " AND id IN (SELECT job FROM campaign_jobs WHERE campaign = ?3)" } else { "" };
    // Taken over with no attempt left: the job keeps killing its process without advancing.
    // (Queued and interrupted jobs with an owner are held by a Slurm task or a submission.)
    let sql = format!(
        "UPDATE jobs SET status = 'failed', lease_owner = NULL, lease_expires = NULL, phase = NULL, updated_at = ?2,
           finished_at = ?2,
           error = COALESCE(error || '; ', '') || 'its process died ' || attempts || ' times in a row without reaching a new checkpoint'
         WHERE {TAKEOVER} AND attempts >= max_attempts{filter}"
    );
    let mut q = sqlx::query(sqlx::AssertSqlSafe(sql)).bind(&stale_json).bind(now);
    if let Some(c) = campaign {
        q = q.bind(c);
    }
    q.execute(&mut *conn).await?;

    // Attempts count the starts since the job last advanced: progress in the previous attempt
    // makes this one the first again. Order: see [`CLAIM_ORDER`].
    let filter = if campaign.is_some() { " AND id IN (SELECT job FROM campaign_jobs WHERE campaign = ?4)" } else { "" };
    let sql = format!(
        "SELECT id, spec, CASE WHEN {PROGRESSED} THEN 0 ELSE attempts END AS attempts, epoch FROM jobs
         WHERE ((status IN ('queued', 'interrupted') AND lease_owner IS NULL) OR ({TAKEOVER})){filter}
         ORDER BY {CLAIM_ORDER} LIMIT 1"
    );
    let mut q = sqlx::query(sqlx::AssertSqlSafe(sql)).bind(&stale_json).bind(now).bind(owner);
    if let Some(c) = campaign {
        q = q.bind(c);
    }
    let Some(row) = q.fetch_optional(&mut *conn).await? else { return Ok(None) };
    let id: String = row.try_get("id")?;
    let spec_json: String = row.try_get("spec")?;
    let attempts: i64 = row.try_get::<i64, _>("attempts")? + 1;
    let epoch: i64 = row.try_get::<i64, _>("epoch")? + 1;
    sqlx::query(
        "UPDATE jobs SET status = 'running', lease_owner = ?, lease_expires = ?, heartbeat = ?, epoch = ?, beat = 0,
           attempts = ?, phase = 'starting', stage = NULL, cycle = 0, cycles_total = NULL,
           started_at = COALESCE(started_at, ?), updated_at = ? WHERE id = ?",
    )
    .bind(owner)
    .bind(now + lease_ms)
    .bind(now)
    .bind(epoch)
    .bind(attempts)
    .bind(now)
    .bind(now)
    .bind(&id)
    .execute(&mut *conn)
    .await?;
    Ok(Some(Claimed { lease: Lease { job: id.clone(), epoch }, id, spec_json, attempts }))
}

/// Whether `lease` still holds: the job is running under this claim.
pub async fn holds(conn: &mut SqliteConnection, lease: &Lease) -> R<bool> {
    let n: Option<i64> = sqlx::query_scalar("SELECT 1 FROM jobs WHERE id = ? AND epoch = ? AND status = 'running'")
        .bind(&lease.job)
        .bind(lease.epoch)
        .fetch_optional(&mut *conn)
        .await?;
    Ok(n.is_some())
}

/// Why a write under `lease` was refused (it no longer holds).
pub async fn refusal(conn: &mut SqliteConnection, lease: &Lease) -> R<String> {
    let row = sqlx::query("SELECT status, epoch FROM jobs WHERE id = ?").bind(&lease.job).fetch_optional(&mut *conn).await?;
    Ok(match row {
        None => format!("job {} is no longer in the database", lease.job),
        Some(r) => {
            let (status, epoch): (String, i64) = (r.try_get("status")?, r.try_get("epoch")?);
            if epoch != lease.epoch {
                format!("lease lost: job {} was taken over by another process (claim {epoch}, ours {})", lease.job, lease.epoch)
            } else {
                format!("job {} is {status}", lease.job)
            }
        }
    })
}

/// Renew the lease and publish progress; false if the lease no longer holds.
pub async fn heartbeat(conn: &mut SqliteConnection, lease: &Lease, p: &Progress, lease_ms: i64, now: i64) -> R<bool> {
    let r = sqlx::query(
        "UPDATE jobs SET heartbeat = ?, lease_expires = ?, beat = beat + 1, phase = ?, stage = ?, cycle = ?,
           cycles_total = ?, updated_at = ? WHERE id = ? AND epoch = ? AND status = 'running'",
    )
    .bind(now)
    .bind(now + lease_ms)
    .bind(p.phase.map_or("starting", |p| p.as_str()))
    .bind((!p.stage.is_empty()).then_some(&p.stage))
    .bind(p.cycle as i64)
    .bind(p.cycles_total.map(|c| c as i64))
    .bind(now)
    .bind(&lease.job)
    .bind(lease.epoch)
    .execute(&mut *conn)
    .await?;
    Ok(r.rows_affected() == 1)
}

/// The attempt resumes from the checkpoint at `cycle` (`None`: from the start).
pub async fn resumed_from(conn: &mut SqliteConnection, lease: &Lease, cycle: Option<u64>) -> R<()> {
    sqlx::query("UPDATE jobs SET resume_cycle = ? WHERE id = ? AND epoch = ?")
        .bind(cycle.map(|c| c as i64))
        .bind(&lease.job)
        .bind(lease.epoch)
        .execute(&mut *conn)
        .await?;
    Ok(())
}

/// End an attempt. Returns the job's new status, or `None` (and the caller rolls back) if
/// the lease no longer holds.
pub async fn finish(conn: &mut SqliteConnection, lease: &Lease, outcome: &Outcome, now: i64) -> R<Option<JobStatus>> {
    const GUARD: &str = " WHERE id = ? AND epoch = ? AND status = 'running'";
    let (job, epoch) = (lease.job.as_str(), lease.epoch);
    if !holds(conn, lease).await? {
        return Ok(None);
    }
    let r = match outcome {
        Outcome::Done { summary: s, cycle } => {
            insert_summary(conn, job, s).await?;
            sqlx::query(sqlx::AssertSqlSafe(format!(
                "UPDATE jobs SET status = 'done', error = NULL, lease_owner = NULL, lease_expires = NULL, phase = NULL,
                   stage = NULL, cycle = ?, cycles_total = ?, finished_at = ?, updated_at = ?{GUARD}"
            )))
            .bind(*cycle as i64)
            .bind(*cycle as i64)
            .bind(now)
            .bind(now)
            .bind(job)
            .bind(epoch)
            .execute(&mut *conn)
            .await?
        }
        Outcome::Interrupted => {
            sqlx::query(sqlx::AssertSqlSafe(format!(
                "UPDATE jobs SET status = 'interrupted', attempts = MAX(attempts - 1, 0), lease_owner = NULL,
                   lease_expires = NULL, phase = NULL, updated_at = ?{GUARD}"
            )))
            .bind(now)
            .bind(job)
            .bind(epoch)
            .execute(&mut *conn)
            .await?
        }
        Outcome::Failed { error, retry } => {
            sqlx::query(sqlx::AssertSqlSafe(format!(
                "UPDATE jobs SET status = CASE WHEN ? AND (attempts < max_attempts OR {PROGRESSED}) THEN 'queued' ELSE 'failed' END,
                   error = ?, lease_owner = NULL, lease_expires = NULL, phase = NULL,
                   finished_at = CASE WHEN ? AND (attempts < max_attempts OR {PROGRESSED}) THEN NULL ELSE ? END,
                   updated_at = ?{GUARD}"
            )))
            .bind(*retry)
            .bind(error)
            .bind(*retry)
            .bind(now)
            .bind(now)
            .bind(job)
            .bind(epoch)
            .execute(&mut *conn)
            .await?
        }
    };
    if r.rows_affected() != 1 {
        return Ok(None);
    }
    status_of(conn, job).await
}

/// A job's summary row (committed with `status = done`).
async fn insert_summary(conn: &mut SqliteConnection, job: &str, s: &JobSummary) -> R<()> {
    sqlx::query(
        "INSERT OR REPLACE INTO job_summaries (job, phi_max_deg, phi_inf_deg, gamma_inf, e_inf, a_inf,
           a_n_inf, a_t_inf, eps_t_from, eps_t_to, cycle_from, cycle_to, phi_inf_se_deg, gamma_inf_all,
           eps_t_peak, steady_note) VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?)",
    )
    .bind(job)
    .bind(s.phi_max_deg)
    .bind(s.phi_inf_deg)
    .bind(s.gamma_inf)
    .bind(s.e_inf)
    .bind(s.a_inf)
    .bind(s.a_n_inf)
    .bind(s.a_t_inf)
    .bind(s.eps_t_from)
    .bind(s.eps_t_to)
    .bind(s.cycle_from.map(|c| c as i64))
    .bind(s.cycle_to.map(|c| c as i64))
    .bind(s.phi_inf_se_deg)
    .bind(s.gamma_inf_all)
    .bind(s.eps_t_peak)
    .bind(&s.steady_note)
    .execute(&mut *conn)
    .await?;
    Ok(())
}

/// Cancel a job that has not finished. Returns its previous status, `None` if there is no such
/// job or it was already done/cancelled. A running job is stopped by its owner at the next
/// heartbeat (which fails), checkpointing first.
pub async fn cancel(conn: &mut SqliteConnection, job: &str, now: i64) -> R<Option<JobStatus>> {
    let prev = status_of(conn, job).await?;
    match prev {
        Some(JobStatus::Queued | JobStatus::Running | JobStatus::Interrupted | JobStatus::Failed) => {
            sqlx::query("UPDATE jobs SET status = 'cancelled', phase = NULL, finished_at = ?, updated_at = ? WHERE id = ?")
                .bind(now)
                .bind(now)
                .bind(job)
                .execute(&mut *conn)
                .await?;
            Ok(prev)
        }
        _ => Ok(None),
    }
}

/// `--retry-failed`: failed jobs go back to queued with a fresh attempt budget.
pub async fn retry_failed(conn: &mut SqliteConnection, campaign: Option<&str>, now: i64) -> R<u64> {
    let sql = format!(
        "UPDATE jobs SET status = 'queued', attempts = 0, error = NULL, finished_at = NULL, updated_at = ?
         WHERE status = 'failed'{}",
        if campaign.is_some() { IN_CAMPAIGN } else { "" }
    );
    let mut q = sqlx::query(sqlx::AssertSqlSafe(sql)).bind(now);
    if let Some(c) = campaign {
        q = q.bind(c);
    }
    Ok(q.execute(&mut *conn).await?.rows_affected())
}

/// Release the unfinished jobs of `owners` (processes known to be gone): running ones stay
/// `running` with no owner, which [`claim`] takes over at once; queued and interrupted ones
/// reserved by a submission that died before handing them to Slurm become claimable again.
/// Returns how many jobs were freed.
pub async fn expire_leases(conn: &mut SqliteConnection, owners: &[String]) -> R<u64> {
    let mut n = 0;
    for o in owners {
        n += sqlx::query("UPDATE jobs SET lease_owner = NULL WHERE status IN ('queued', 'running', 'interrupted') AND lease_owner = ?")
            .bind(o)
            .execute(&mut *conn)
            .await?
            .rows_affected();
    }
    Ok(n)
}

/// Owners holding unfinished jobs, Slurm tasks aside (read side): local pools and
/// submissions, each with a lock file that tells whether it is still there.
pub async fn lease_owners(pool: &SqlitePool) -> R<Vec<String>> {
    sqlx::query_scalar(
        "SELECT DISTINCT lease_owner FROM jobs WHERE status IN ('queued', 'running', 'interrupted')
           AND lease_owner IS NOT NULL AND lease_owner NOT LIKE 'slurm:%'",
    )
        .fetch_all(pool)
        .await
}

/// (job, beat) of the running jobs held by others under a lease that can go stale (read
/// side): what a claimer times on its own clock.
pub async fn beats(pool: &SqlitePool, me: &str) -> R<Vec<(String, i64)>> {
    let rows = sqlx::query(
        "SELECT id, beat FROM jobs WHERE status = 'running' AND lease_expires IS NOT NULL
           AND lease_owner IS NOT NULL AND lease_owner != ?",
    )
    .bind(me)
    .fetch_all(pool)
    .await?;
    rows.iter().map(|r| Ok((r.try_get("id")?, r.try_get("beat")?))).collect()
}

/// Jobs of a campaign (or all jobs), by status (read side; statuses with no job are absent).
pub async fn count_by_status(pool: &SqlitePool, campaign: Option<&str>) -> R<std::collections::BTreeMap<JobStatus, u64>> {
    let sql = format!("SELECT status, COUNT(*) FROM jobs WHERE 1{} GROUP BY status", if campaign.is_some() { IN_CAMPAIGN } else { "" });
    let mut q = sqlx::query(sqlx::AssertSqlSafe(sql));
    if let Some(c) = campaign {
        q = q.bind(c);
    }
    let mut out = std::collections::BTreeMap::new();
    for row in q.fetch_all(pool).await? {
        let s: String = row.try_get(0)?;
        let n: i64 = row.try_get(1)?;
        let st = JobStatus::parse(&s).ok_or_else(|| sqlx::Error::Decode(format!("unknown job status `{s}`").into()))?;
        out.insert(st, n as u64);
    }
    Ok(out)
}

// ---------------------------------------------------------------------------------------------
// Jobs held by Slurm tasks (issue 11). While a task exists the job's `lease_owner` is
// `slurm:<array>_<task>` with no expiry: local workers never claim it (their claim needs an
// expired lease or no owner), and only the ingestion of that task's result segments moves it.
// ---------------------------------------------------------------------------------------------

/// Owner string of a job held by a Slurm task.
pub fn slurm_owner(slurm_id: &str) -> String {
    format!("slurm:{slurm_id}")
}

const SLURM_HELD: &str = " AND lease_owner LIKE 'slurm:%' AND status IN ('queued', 'running', 'interrupted')";

/// Reserve the campaign's runnable jobs (queued or interrupted, nobody holding them) for a
/// submission, as `owner`. A reservation is a claim: it increments the job's `epoch`, which
/// the submission hands to the task (`RunDir::write_claim`) and every result segment of the
/// task carries; ingestion refuses segments of any other epoch (an older task, or one whose
/// job was claimed by a local worker after the task was released). `auto`: skip jobs a user cancelled in Slurm or that were submitted
/// `max_submits` times already (what a waiting `disco run` resubmits by itself).
pub async fn slurm_reserve(conn: &mut SqliteConnection, campaign: &str, owner: &str, auto: Option<i64>, now: i64) -> R<u64> {
    let skip = if auto.is_some() {
        " AND id NOT IN (SELECT job FROM slurm_tasks WHERE state = 'CANCELLED' OR submits >= ?4)"
    } else {
        ""
    };
    let sql = format!(
        "UPDATE jobs SET lease_owner = ?1, lease_expires = NULL, epoch = epoch + 1, updated_at = ?2
         WHERE status IN ('queued', 'interrupted') AND lease_owner IS NULL
           AND id IN (SELECT job FROM campaign_jobs WHERE campaign = ?3){skip}"
    );
    let mut q = sqlx::query(sqlx::AssertSqlSafe(sql)).bind(owner).bind(now).bind(campaign);
    if let Some(m) = auto {
        q = q.bind(m);
    }
    Ok(q.execute(&mut *conn).await?.rows_affected())
}

/// Give reserved jobs back (sbatch failed).
pub async fn slurm_unreserve(conn: &mut SqliteConnection, owner: &str, now: i64) -> R<u64> {
    Ok(sqlx::query("UPDATE jobs SET lease_owner = NULL, updated_at = ? WHERE lease_owner = ?")
        .bind(now)
        .bind(owner)
        .execute(&mut *conn)
        .await?
        .rows_affected())
}

/// A reserved job now belongs to its task.
pub async fn slurm_assign(conn: &mut SqliteConnection, job: &str, reserved_by: &str, slurm_id: &str, now: i64) -> R<bool> {
    let r = sqlx::query("UPDATE jobs SET lease_owner = ?, updated_at = ? WHERE id = ? AND lease_owner = ?")
        .bind(slurm_owner(slurm_id))
        .bind(now)
        .bind(job)
        .bind(reserved_by)
        .execute(&mut *conn)
        .await?;
    Ok(r.rows_affected() == 1)
}

/// A worker attempt started (its first result segment was ingested).
pub async fn slurm_started(conn: &mut SqliteConnection, job: &str, now: i64) -> R<()> {
    sqlx::query(sqlx::AssertSqlSafe(format!(
        "UPDATE jobs SET status = 'running', attempts = attempts + 1, started_at = COALESCE(started_at, ?1),
           phase = 'starting', stage = NULL, cycle = 0, cycles_total = NULL,
           heartbeat = ?1, updated_at = ?1 WHERE id = ?2{SLURM_HELD}"
    )))
    .bind(now)
    .bind(job)
    .execute(&mut *conn)
    .await?;
    Ok(())
}

/// Progress of a running attempt: cycles within its phase (`cycles_total` 0: not known), and
/// the phase and stage when the worker said (`None`: unchanged).
pub async fn slurm_progress(
    conn: &mut SqliteConnection,
    job: &str,
    cycle: u64,
    cycles_total: u64,
    phase: Option<&str>,
    stage: Option<&str>,
    now: i64,
) -> R<()> {
    sqlx::query(
        "UPDATE jobs SET cycle = ?, cycles_total = NULLIF(?, 0), phase = COALESCE(?, phase), stage = COALESCE(?, stage),
           heartbeat = ?, updated_at = ?
         WHERE id = ? AND status = 'running' AND lease_owner LIKE 'slurm:%'",
    )
    .bind(cycle as i64)
    .bind(cycles_total as i64)
    .bind(phase)
    .bind(stage.filter(|s| !s.is_empty()))
    .bind(now)
    .bind(now)
    .bind(job)
    .execute(&mut *conn)
    .await?;
    Ok(())
}

/// An attempt's outcome. A job cancelled meanwhile stays cancelled (its rows are kept).
pub async fn slurm_end(conn: &mut SqliteConnection, job: &str, end: &crate::segment::End, now: i64) -> R<()> {
    use crate::segment::End;
    let r = match end {
        End::Done { cycle, .. } => {
            sqlx::query(sqlx::AssertSqlSafe(format!(
                "UPDATE jobs SET status = 'done', error = NULL, cycle = ?1, cycles_total = ?1, finished_at = ?2,
                   updated_at = ?2 WHERE id = ?3{SLURM_HELD}"
            )))
            .bind(*cycle as i64)
            .bind(now)
            .bind(job)
            .execute(&mut *conn)
            .await?
        }
        // A task that requeued itself waits in Slurm's queue to run again: `queued`.
        End::Interrupted { cycle, requeued, .. } => {
            sqlx::query(sqlx::AssertSqlSafe(format!(
                "UPDATE jobs SET status = CASE WHEN ?4 THEN 'queued' ELSE 'interrupted' END,
                   attempts = MAX(attempts - 1, 0), cycle = ?1, updated_at = ?2 WHERE id = ?3{SLURM_HELD}"
            )))
            .bind(*cycle as i64)
            .bind(now)
            .bind(job)
            .bind(*requeued)
            .execute(&mut *conn)
            .await?
        }
        End::Failed { error } => {
            sqlx::query(sqlx::AssertSqlSafe(format!(
                "UPDATE jobs SET status = 'failed', error = ?1, finished_at = ?2, updated_at = ?2 WHERE id = ?3{SLURM_HELD}"
            )))
            .bind(error)
            .bind(now)
            .bind(job)
            .execute(&mut *conn)
            .await?
        }
    };
    if let (End::Done { summary, .. }, 1) = (end, r.rows_affected()) {
        insert_summary(conn, job, summary).await?;
    }
    Ok(())
}

/// The task `owner` ended in Slurm: let go of the job. One still `running` lost its worker
/// without an outcome (killed, node lost): it is `interrupted` (resumable), with `note`.
pub async fn slurm_release(conn: &mut SqliteConnection, job: &str, owner: &str, note: &str, now: i64) -> R<()> {
    sqlx::query(
        "UPDATE jobs SET status = CASE WHEN status = 'running' THEN 'interrupted' ELSE status END,
           error = CASE WHEN status = 'running' THEN ? ELSE error END,
           lease_owner = NULL, lease_expires = NULL, updated_at = ? WHERE id = ? AND lease_owner = ?",
    )
    .bind(note)
    .bind(now)
    .bind(job)
    .bind(owner)
    .execute(&mut *conn)
    .await?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::JobStatus;
    use sqlx::{Connection, SqliteConnection};

    /// A database of this build's schema in memory.
    async fn db() -> SqliteConnection {
        let mut c = SqliteConnection::connect("sqlite::memory:").await.unwrap();
        crate::dbfile::MIGRATOR.run_direct(None, &mut c, false).await.unwrap();
        c
    }

    async fn job(c: &mut SqliteConnection, id: &str, seq: i64, cost: Option<f64>, keys: Option<&str>) {
        sqlx::query(
            "INSERT INTO jobs (id, seq, load_path, mu, kn_r, spec, cost, sample_keys, status, created_at, updated_at)
             VALUES (?, ?, 'p', 0.5, 1.0, '{}', ?, ?, 'queued', 0, 0)",
        )
        .bind(id)
        .bind(seq)
        .bind(cost)
        .bind(keys)
        .execute(&mut *c)
        .await
        .unwrap();
    }

    async fn claim(c: &mut SqliteConnection, owner: &str) -> Option<String> {
        super::claim(c, owner, 60_000, None, &[], 0).await.unwrap().map(|j| j.id)
    }

    async fn stored(c: &mut SqliteConnection, key: &str) {
        sqlx::query("INSERT INTO samples (key, spec, data, created_at) VALUES (?, '{}', x'00', 0)").bind(key).execute(&mut *c).await.unwrap();
    }

    /// Longest expected job first; equal costs, and jobs never estimated, in campaign order.
    #[tokio::test]
    async fn claims_the_longest_job_first_then_in_campaign_order() {
        let mut c = db().await;
        job(&mut c, "a", 1, Some(1.0), None).await;
        job(&mut c, "b", 2, Some(5.0), None).await;
        job(&mut c, "n", 3, None, None).await;
        job(&mut c, "c", 4, Some(5.0), None).await;
        let mut order = Vec::new();
        while let Some(id) = claim(&mut c, "p").await {
            order.push(id);
        }
        assert_eq!(order, ["b", "c", "a", "n"]);
    }

    /// A job needing a sample that a running job of the same process needs and that is not
    /// stored yet (it would wait for that job to make it) goes after every other runnable
    /// job, and is still claimed when it is the only one; other processes are not affected.
    #[tokio::test]
    async fn a_job_whose_sample_this_process_is_making_waits_while_another_is_runnable() {
        let mut c = db().await;
        job(&mut c, "s1", 1, Some(10.0), Some(r#"["base-s","s"]"#)).await;
        job(&mut c, "s2", 2, Some(9.0), Some(r#"["base-s","s"]"#)).await;
        job(&mut c, "u", 3, Some(8.0), Some(r#"["base-s","u"]"#)).await;
        job(&mut c, "t", 4, Some(1.0), Some(r#"["base-t","t"]"#)).await;
        assert_eq!(claim(&mut c, "p").await.as_deref(), Some("s1"));
        // s1 makes `base-s` then `s`: s2 and u would both wait.
        assert_eq!(claim(&mut c, "q").await.as_deref(), Some("s2"), "another process does not wait on this one's locks");
        sqlx::query("UPDATE jobs SET status = 'queued', lease_owner = NULL WHERE id = 's2'").execute(&mut c).await.unwrap();
        stored(&mut c, "base-s").await;
        // The frictionless part is stored: u makes its own sample from it, s2 still waits for `s`.
        assert_eq!(claim(&mut c, "p").await.as_deref(), Some("u"));
        assert_eq!(claim(&mut c, "p").await.as_deref(), Some("t"));
        assert_eq!(claim(&mut c, "p").await.as_deref(), Some("s2"), "the only runnable job is claimed even if it waits");
        assert_eq!(claim(&mut c, "p").await, None);
    }

    /// Once the sample is stored, its jobs are claimed by cost again.
    #[tokio::test]
    async fn a_stored_sample_makes_its_jobs_claimable_by_cost() {
        let mut c = db().await;
        job(&mut c, "s1", 1, Some(10.0), Some(r#"["base-s","s"]"#)).await;
        job(&mut c, "s2", 2, Some(9.0), Some(r#"["base-s","s"]"#)).await;
        job(&mut c, "t", 3, Some(1.0), Some(r#"["base-t","t"]"#)).await;
        assert_eq!(claim(&mut c, "p").await.as_deref(), Some("s1"));
        stored(&mut c, "base-s").await;
        stored(&mut c, "s").await;
        assert_eq!(claim(&mut c, "p").await.as_deref(), Some("s2"));
    }

    /// The stored names are the ones the schema's CHECK constraint allows.
    #[test]
    fn status_names_match_the_schema() {
        let schema = include_str!("../../../migrations/0001_init.sql");
        let names: Vec<&str> = JobStatus::ALL.iter().map(|s| s.as_str()).collect();
        let check = format!("CHECK (status IN ({}))", names.iter().map(|n| format!("'{n}'")).collect::<Vec<_>>().join(","));
        assert!(schema.contains(&check), "{check}");
        for s in JobStatus::ALL {
            assert_eq!(JobStatus::parse(s.as_str()), Some(s));
        }
        assert_eq!(JobStatus::parse("Done"), None);
    }
}
