//! The SQLite results database: one writer task, a read-only reader pool.
//!
//! Why one writer: SQLite allows one writer at a time; funnelling every write of this process
//! through one task (an mpsc of `Op`s) means our own writers never contend, extract inserts
//! are batched into few transactions, and ordering is total (extracts sent before a checkpoint
//! are committed before it is recorded). Every write transaction is `BEGIN IMMEDIATE`, so other
//! processes (a second `disco submit`, a daemon) wait on `busy_timeout` instead of failing with
//! a deadlock. WAL mode lets readers (`disco status` while a daemon runs) read without blocking
//! or being blocked.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePool, SqlitePoolOptions, SqliteSynchronous};
use sqlx::{Connection, SqliteConnection};
use tokio::sync::{mpsc, oneshot};

use crate::campaign::Campaign;
use crate::checkpoint::{CheckpointDir, CheckpointMeta};
use crate::queue::{self, Claimed, JobStatus, Outcome};
use crate::results::{Extract, Histogram, StageEvent};
use crate::snapshot::Snapshot;

/// How long a connection waits for another process's lock before giving up.
pub const BUSY_TIMEOUT: Duration = Duration::from_secs(10);

#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("{0}")]
    NetworkFs(String),
    #[error("database {}: {}", .0.display(), .1)]
    Open(PathBuf, String),
    #[error("database {} does not exist", .0.display())]
    Missing(PathBuf),
    #[error("database error: {0}")]
    Sql(#[from] sqlx::Error),
    #[error("database migration: {0}")]
    Migrate(#[from] sqlx::migrate::MigrateError),
    #[error("database writer stopped")]
    WriterGone,
    #[error("{0}")]
    Other(String),
}

pub type Result<T> = std::result::Result<T, StoreError>;

/// Unix time in milliseconds.
pub fn now_ms() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_millis() as i64)
        .unwrap_or(0)
}

/// The writer's answer to an [`Op`]: one variant per kind of request, so a caller never has
/// to guess what a value means (the typed methods of [`Writer`] unwrap it).
#[derive(Debug)]
pub(crate) enum Reply {
    /// A plain write (trim, extract, stage, checkpoint, sample) was committed.
    Written,
    /// [`Op::Submit`]: how many jobs were new.
    Submitted(u64),
    /// [`Op::Claim`]: the job claimed, if any was claimable.
    Claimed(Option<Claimed>),
    /// [`Op::Heartbeat`]: the lease is still ours.
    Heartbeat(bool),
    /// [`Op::Finish`]: the job's new status, `None` if the lease was not ours (nothing changed).
    Finished(Option<JobStatus>),
    /// [`Op::Cancel`]: the status the job had, `None` if there was nothing to cancel.
    Cancelled(Option<JobStatus>),
    /// [`Op::ExpireLeases`]: how many jobs were freed.
    Expired(u64),
    /// [`Op::RetryFailed`]: how many failed jobs were re-queued.
    Requeued(u64),
    /// [`Op::Flush`]: the first failed fire-and-forget write of the job, if any.
    Flushed(Option<String>),
    /// [`Op::Slurm`]: the count the request reports (see `ingest::SlurmOp`).
    Slurm(u64),
}

/// Write operations; each is applied inside a `BEGIN IMMEDIATE` transaction (extract-like ops
/// are batched several per transaction). Sent through the typed methods of [`Writer`].
#[derive(Debug)]
pub(crate) enum Op {
    Submit { campaign: Box<Campaign> },
    Claim { owner: String, lease_ms: i64, campaign: Option<String> },
    Heartbeat { job: String, owner: String, cycle: u64, cycles_total: Option<u64>, lease_ms: i64 },
    /// Delete extracts/histograms after `cycle` (all when `None`): run before an attempt starts.
    TrimAfter { job: String, cycle: Option<u64> },
    Extract { job: String, e: Box<Extract>, h: Vec<Histogram> },
    /// A configuration snapshot (`data` is its encoded blob); sent after its extract.
    Snapshot { job: String, s: Box<Snapshot>, data: Vec<u8> },
    Stage { job: String, ev: StageEvent },
    Checkpoint { meta: CheckpointMeta },
    PutSample { key: String, spec: String, data: Vec<u8> },
    Finish { job: String, owner: String, outcome: Outcome },
    Cancel { job: String },
    /// Expire the leases held by these owners (processes known to be dead).
    ExpireLeases { owners: Vec<String> },
    RetryFailed { campaign: Option<String> },
    /// Slurm backend: tasks submitted, result segments ingested, Slurm's view (`ingest.rs`).
    Slurm(Box<crate::ingest::SlurmOp>),
    /// Barrier: replies once everything sent before it is committed, with the first failed
    /// unacknowledged write of `job`.
    Flush { job: Option<String> },
}

impl Op {
    fn batchable(&self) -> bool {
        matches!(
            self,
            Op::Extract { .. } | Op::Snapshot { .. } | Op::Stage { .. } | Op::Checkpoint { .. } | Op::Flush { .. }
        )
    }
    fn job(&self) -> Option<&str> {
        match self {
            Op::Extract { job, .. } | Op::Snapshot { job, .. } | Op::Stage { job, .. } => Some(job),
            Op::Checkpoint { meta } => Some(&meta.job),
            _ => None,
        }
    }
}

type ReplyTx = oneshot::Sender<std::result::Result<Reply, String>>;

/// Cloneable handle to the writer task. Usable from async code (`call`) and from blocking
/// executor threads (`call_blocking`, `send_blocking`).
#[derive(Clone)]
pub struct Writer {
    tx: mpsc::Sender<(Op, Option<ReplyTx>)>,
}

/// Unwraps the one kind of [`Reply`] a request has; any other is a bug in this file.
fn expect<T>(r: Reply, pick: impl FnOnce(Reply) -> std::result::Result<T, Reply>) -> Result<T> {
    pick(r).map_err(|r| StoreError::Other(format!("database writer answered with an unexpected {r:?}")))
}

/// Typed requests: each sends one `Op` and unwraps its one kind of `Reply`.
impl Writer {
    /// Insert a campaign's jobs (existing ids are left as they are); how many were new.
    pub async fn submit(&self, campaign: &Campaign) -> Result<u64> {
        let r = self.call(Op::Submit { campaign: Box::new(campaign.clone()) }).await?;
        expect(r, |r| if let Reply::Submitted(n) = r { Ok(n) } else { Err(r) })
    }

    /// Claim the next runnable job (of `campaign`, if given) for `owner`.
    pub async fn claim(&self, owner: &str, lease_ms: i64, campaign: Option<&str>) -> Result<Option<Claimed>> {
        let op = Op::Claim { owner: owner.to_string(), lease_ms, campaign: campaign.map(str::to_string) };
        expect(self.call(op).await?, |r| if let Reply::Claimed(c) = r { Ok(c) } else { Err(r) })
    }

    /// Renew `owner`'s lease on `job` and record its progress; false if the lease is no longer
    /// ours (expired and retaken, or the job was cancelled).
    pub async fn heartbeat(&self, job: &str, owner: &str, cycle: u64, cycles_total: Option<u64>, lease_ms: i64) -> Result<bool> {
        let op = Op::Heartbeat { job: job.to_string(), owner: owner.to_string(), cycle, cycles_total, lease_ms };
        expect(self.call(op).await?, |r| if let Reply::Heartbeat(ok) = r { Ok(ok) } else { Err(r) })
    }

    /// Delete a job's results after `cycle` (all when `None`) before an attempt starts.
    pub async fn trim_after(&self, job: &str, cycle: Option<u64>) -> Result<()> {
        let r = self.call(Op::TrimAfter { job: job.to_string(), cycle }).await?;
        expect(r, written)
    }

    /// End `owner`'s attempt at `job`: the new status, `None` if the lease was not ours (then
    /// nothing is written).
    pub async fn finish(&self, job: &str, owner: &str, outcome: Outcome) -> Result<Option<JobStatus>> {
        let op = Op::Finish { job: job.to_string(), owner: owner.to_string(), outcome };
        expect(self.call(op).await?, |r| if let Reply::Finished(s) = r { Ok(s) } else { Err(r) })
    }

    /// Cancel a job that has not finished: the status it had, `None` if there is no such job
    /// or it was already done or cancelled. A running job is stopped by its owner at the next
    /// heartbeat (which fails), checkpointing first.
    pub async fn cancel(&self, job: &str) -> Result<Option<JobStatus>> {
        let r = self.call(Op::Cancel { job: job.to_string() }).await?;
        expect(r, |r| if let Reply::Cancelled(s) = r { Ok(s) } else { Err(r) })
    }

    /// Expire the leases held by these owners (processes known to be dead); how many jobs
    /// were freed.
    pub async fn expire_leases(&self, owners: Vec<String>) -> Result<u64> {
        let r = self.call(Op::ExpireLeases { owners }).await?;
        expect(r, |r| if let Reply::Expired(n) = r { Ok(n) } else { Err(r) })
    }

    /// `--retry-failed`: failed jobs (of `campaign`) back to queued with a fresh attempt
    /// budget; how many.
    pub async fn retry_failed(&self, campaign: Option<&str>) -> Result<u64> {
        let r = self.call(Op::RetryFailed { campaign: campaign.map(str::to_string) }).await?;
        expect(r, |r| if let Reply::Requeued(n) = r { Ok(n) } else { Err(r) })
    }

    /// Wait until every write sent before is committed; the first fire-and-forget write of
    /// `job` that failed, if any.
    pub async fn flush(&self, job: Option<&str>) -> Result<Option<String>> {
        let r = self.call(Op::Flush { job: job.map(str::to_string) }).await?;
        expect(r, flushed)
    }

    /// [`Writer::flush`] from a blocking thread (never from inside the runtime).
    pub fn flush_blocking(&self, job: Option<&str>) -> Result<Option<String>> {
        let r = self.call_blocking(Op::Flush { job: job.map(str::to_string) })?;
        expect(r, flushed)
    }

    /// Store a prepared sample under `key` (one already stored under it is kept), from a
    /// blocking thread.
    pub fn put_sample_blocking(&self, key: &str, spec: &str, data: Vec<u8>) -> Result<()> {
        let r = self.call_blocking(Op::PutSample { key: key.to_string(), spec: spec.to_string(), data })?;
        expect(r, written)
    }
}

impl Writer {
    /// A Slurm-backend request (`ingest.rs`): the count it reports (jobs reserved, tasks
    /// recorded, 1 if a segment was ingested and 0 if it had been before, jobs released).
    pub async fn slurm(&self, op: crate::ingest::SlurmOp) -> Result<u64> {
        let r = self.call(Op::Slurm(Box::new(op))).await?;
        expect(r, |r| if let Reply::Slurm(n) = r { Ok(n) } else { Err(r) })
    }
}

fn written(r: Reply) -> std::result::Result<(), Reply> {
    if let Reply::Written = r { Ok(()) } else { Err(r) }
}

fn flushed(r: Reply) -> std::result::Result<Option<String>, Reply> {
    if let Reply::Flushed(e) = r { Ok(e) } else { Err(r) }
}

impl Writer {
    async fn call(&self, op: Op) -> Result<Reply> {
        let (tx, rx) = oneshot::channel();
        self.tx.send((op, Some(tx))).await.map_err(|_| StoreError::WriterGone)?;
        rx.await.map_err(|_| StoreError::WriterGone)?.map_err(StoreError::Other)
    }

    fn call_blocking(&self, op: Op) -> Result<Reply> {
        let (tx, rx) = oneshot::channel();
        self.tx.blocking_send((op, Some(tx))).map_err(|_| StoreError::WriterGone)?;
        rx.blocking_recv().map_err(|_| StoreError::WriterGone)?.map_err(StoreError::Other)
    }

    /// Fire and forget, from a blocking thread: failures surface at the next
    /// [`Writer::flush`] for that job.
    fn send_blocking(&self, op: Op) -> Result<()> {
        self.tx.blocking_send((op, None)).map_err(|_| StoreError::WriterGone)
    }

    /// Queue an extract and its histograms (fire and forget, see [`Writer::flush`]).
    pub fn extract_blocking(&self, job: &str, e: Extract, h: Vec<Histogram>) -> Result<()> {
        self.send_blocking(Op::Extract { job: job.to_string(), e: Box::new(e), h })
    }

    /// Queue a snapshot (fire and forget; after its extract). Encodes it here, on the
    /// caller's thread.
    pub fn snapshot_blocking(&self, job: &str, s: Snapshot) -> Result<()> {
        let t = std::time::Instant::now();
        let data = s.encode();
        tracing::debug!(cycle = s.cycle, discs = s.discs(), contacts = s.contacts(), bytes = data.len(),
            encode_ms = t.elapsed().as_secs_f64() * 1e3, "snapshot");
        self.send_blocking(Op::Snapshot { job: job.to_string(), s: Box::new(s), data })
    }

    /// Queue a stage event (fire and forget).
    pub fn stage_blocking(&self, job: &str, ev: StageEvent) -> Result<()> {
        self.send_blocking(Op::Stage { job: job.to_string(), ev })
    }

    /// Queue a checkpoint's record (fire and forget).
    pub fn checkpoint_blocking(&self, meta: CheckpointMeta) -> Result<()> {
        self.send_blocking(Op::Checkpoint { meta })
    }
}

/// An open database.
pub struct Store {
    pub path: PathBuf,
    pub writer: Writer,
    /// Read-only pool for queries.
    pub read: SqlitePool,
    writer_task: Option<tokio::task::JoinHandle<()>>,
}

/// `<DB>.d`: checkpoints and logs live next to the database.
pub fn data_dir(db: &Path) -> PathBuf {
    let mut s = db.as_os_str().to_owned();
    s.push(".d");
    PathBuf::from(s)
}

fn base_options(path: &Path) -> SqliteConnectOptions {
    SqliteConnectOptions::new()
        .filename(path)
        .busy_timeout(BUSY_TIMEOUT)
        .foreign_keys(true)
}

/// The schema this build writes (`migrations/`).
static MIGRATOR: sqlx::migrate::Migrator = sqlx::migrate!("../../migrations");

/// Open a read-only pool on an existing database (what `status`/`query` use). A database
/// written by an older build, which lacks some of this build's migrations, is refused with the
/// way to upgrade it rather than read with a missing column: a reader does not migrate, since
/// the older build may still be writing it (and would then refuse to open it).
pub async fn open_read_pool(path: &Path) -> Result<SqlitePool> {
    if !path.is_file() {
        return Err(StoreError::Missing(path.to_path_buf()));
    }
    crate::fsguard::check_local(path).map_err(StoreError::NetworkFs)?;
    let opts = base_options(path).read_only(true);
    let pool = SqlitePoolOptions::new().max_connections(4).connect_with(opts).await?;
    // No migrations table: not a disco database, or an empty file; the query says so.
    if let Ok(applied) = sqlx::query_scalar::<_, i64>("SELECT version FROM _sqlx_migrations WHERE success = 1").fetch_all(&pool).await {
        let missing: Vec<String> = MIGRATOR
            .iter()
            .filter(|m| !applied.contains(&m.version))
            .map(|m| format!("{:04}_{}", m.version, m.description.replace(' ', "_")))
            .collect();
        if !missing.is_empty() {
            pool.close().await;
            return Err(StoreError::Open(
                path.to_path_buf(),
                format!(
                    "written by an older disco: this build's migrations {} are not applied yet; any command \
                     that writes (`disco submit`/`run`/`daemon` on it) applies them, once no older disco is \
                     running on it (or query a copy: `sqlite3 DB \".backup COPY\"`)",
                    missing.join(", ")
                ),
            ));
        }
    }
    Ok(pool)
}

impl Store {
    /// Open (creating and migrating if needed) the database at `path` and start its writer.
    pub async fn open(path: &Path) -> Result<Store> {
        crate::fsguard::check_local(path).map_err(StoreError::NetworkFs)?;
        if let Some(dir) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| StoreError::Open(path.to_path_buf(), e.to_string()))?;
        }
        let opts = base_options(path)
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(SqliteSynchronous::Normal);
        // Creating the file, switching it to WAL and migrating are not safe to race (two
        // `disco submit` at once on a new file fail with "database is locked": the migrator's
        // transactions upgrade read locks, which busy_timeout cannot wait out). An exclusive
        // advisory lock on `<DB>.d/open.lock` serialises that phase across processes.
        let ddir = data_dir(path);
        std::fs::create_dir_all(&ddir).map_err(|e| StoreError::Open(path.to_path_buf(), e.to_string()))?;
        let lock_path = ddir.join("open.lock");
        let lock = tokio::task::spawn_blocking(move || -> std::io::Result<std::fs::File> {
            let f = std::fs::OpenOptions::new().create(true).truncate(false).write(true).open(&lock_path)?;
            f.lock()?;
            Ok(f)
        })
        .await
        .map_err(|e| StoreError::Other(e.to_string()))?
        .map_err(|e| StoreError::Open(path.to_path_buf(), format!("locking {}: {e}", ddir.display())))?;
        let mut conn = SqliteConnection::connect_with(&opts).await?;
        MIGRATOR.run(&mut conn).await?;
        drop(lock);
        let read = SqlitePoolOptions::new()
            .max_connections(4)
            .connect_with(base_options(path).read_only(true))
            .await?;
        let (tx, rx) = mpsc::channel(4096);
        let task = tokio::spawn(writer_loop(conn, rx));
        Ok(Store { path: path.to_path_buf(), writer: Writer { tx }, read, writer_task: Some(task) })
    }

    pub fn checkpoints(&self) -> CheckpointDir {
        CheckpointDir::new(data_dir(&self.path).join("checkpoints"))
    }

    pub fn logs_dir(&self) -> PathBuf {
        data_dir(&self.path).join("logs")
    }

    /// Insert a campaign's jobs (existing ids are left as they are). Returns how many jobs
    /// were new.
    pub async fn submit(&self, c: &Campaign) -> Result<u64> {
        self.writer.submit(c).await
    }

    /// Wait for every queued write, stop the writer, close the pools.
    pub async fn close(mut self) -> Result<()> {
        let _ = self.writer.flush(None).await;
        let Store { writer, read, writer_task, .. } = &mut self;
        let (tx, _) = mpsc::channel(1);
        *writer = Writer { tx };
        if let Some(t) = writer_task.take() {
            let _ = t.await;
        }
        read.close().await;
        Ok(())
    }
}

/// Writes that failed without anyone waiting for the reply, per job.
type Failures = HashMap<String, String>;

async fn writer_loop(mut conn: SqliteConnection, mut rx: mpsc::Receiver<(Op, Option<ReplyTx>)>) {
    let failures = Arc::new(Mutex::new(Failures::new()));
    let mut pending: Option<(Op, Option<ReplyTx>)> = None;
    loop {
        let first = match pending.take() {
            Some(x) => x,
            None => match rx.recv().await {
                Some(x) => x,
                None => break,
            },
        };
        let mut batch = vec![first];
        if batch[0].0.batchable() {
            while batch.len() < 512 {
                match rx.try_recv() {
                    Ok(x) if x.0.batchable() => batch.push(x),
                    Ok(x) => {
                        pending = Some(x);
                        break;
                    }
                    Err(_) => break,
                }
            }
        }
        let res = run_batch(&mut conn, &batch, &failures).await;
        match res {
            Ok(replies) => {
                for ((op, tx), r) in batch.into_iter().zip(replies) {
                    if let Some(tx) = tx {
                        let _ = tx.send(r);
                    } else if let (Err(e), Some(j)) = (r, op.job())
                        && let Ok(mut f) = failures.lock()
                    {
                        f.entry(j.to_string()).or_insert(e);
                    }
                }
            }
            Err(e) => {
                let msg = e.to_string();
                tracing::error!("database write failed: {msg}");
                for (op, tx) in batch {
                    if let Some(tx) = tx {
                        let _ = tx.send(Err(msg.clone()));
                    } else if let Some(j) = op.job()
                        && let Ok(mut f) = failures.lock()
                    {
                        f.entry(j.to_string()).or_insert(msg.clone());
                    }
                }
            }
        }
    }
    let _ = conn.close().await;
}

/// Apply a batch in one IMMEDIATE transaction. Per-op logical results are returned; an SQL
/// error aborts (rolls back) the whole batch.
async fn run_batch(
    conn: &mut SqliteConnection,
    batch: &[(Op, Option<ReplyTx>)],
    failures: &Arc<Mutex<Failures>>,
) -> std::result::Result<Vec<std::result::Result<Reply, String>>, sqlx::Error> {
    sqlx::query("BEGIN IMMEDIATE").execute(&mut *conn).await?;
    let mut out = Vec::with_capacity(batch.len());
    let mut rollback = false;
    for (op, _) in batch {
        match apply(conn, op, failures).await {
            Ok(ApplyResult::Commit(r)) => out.push(Ok(r)),
            Ok(ApplyResult::Rollback(r)) => {
                // Only single-op batches (Finish) ask for a rollback.
                rollback = true;
                out.push(Ok(r));
            }
            Err(e) => {
                let _ = sqlx::query("ROLLBACK").execute(&mut *conn).await;
                return Err(e);
            }
        }
    }
    if rollback {
        sqlx::query("ROLLBACK").execute(&mut *conn).await?;
    } else if let Err(e) = sqlx::query("COMMIT").execute(&mut *conn).await {
        let _ = sqlx::query("ROLLBACK").execute(&mut *conn).await;
        return Err(e);
    }
    Ok(out)
}

pub(crate) enum ApplyResult {
    Commit(Reply),
    Rollback(Reply),
}

async fn apply(
    conn: &mut SqliteConnection,
    op: &Op,
    failures: &Arc<Mutex<Failures>>,
) -> std::result::Result<ApplyResult, sqlx::Error> {
    use ApplyResult::Commit;
    let now = now_ms();
    Ok(match op {
        Op::Submit { campaign } => Commit(Reply::Submitted(queue::submit(conn, campaign, now).await?)),
        Op::Claim { owner, lease_ms, campaign } => {
            Commit(Reply::Claimed(queue::claim(conn, owner, *lease_ms, campaign.as_deref(), now).await?))
        }
        Op::Heartbeat { job, owner, cycle, cycles_total, lease_ms } => Commit(Reply::Heartbeat(
            queue::heartbeat(conn, job, owner, *cycle, *cycles_total, *lease_ms, now).await?,
        )),
        Op::TrimAfter { job, cycle } => {
            trim_after(conn, job, *cycle).await?;
            if let Ok(mut f) = failures.lock() {
                f.remove(job);
            }
            Commit(Reply::Written)
        }
        Op::Extract { job, e, h } => {
            insert_extract(conn, job, e, h).await?;
            Commit(Reply::Written)
        }
        Op::Snapshot { job, s, data } => {
            crate::snapshot::insert(conn, job, s, data).await?;
            Commit(Reply::Written)
        }
        Op::Stage { job, ev } => {
            upsert_stage(conn, job, ev).await?;
            Commit(Reply::Written)
        }
        Op::Checkpoint { meta } => {
            record_checkpoint(conn, &meta.job, meta.cycle, &meta.path.display().to_string(), meta.crc, meta.bytes, now)
                .await?;
            Commit(Reply::Written)
        }
        Op::PutSample { key, spec, data } => {
            put_sample(conn, key, spec, data, now).await?;
            Commit(Reply::Written)
        }
        Op::Slurm(op) => Commit(Reply::Slurm(crate::ingest::apply(conn, op, now).await?)),
        Op::Finish { job, owner, outcome } => {
            match queue::finish(conn, job, owner, outcome, now).await? {
                Some(st) => Commit(Reply::Finished(Some(st))),
                None => ApplyResult::Rollback(Reply::Finished(None)),
            }
        }
        Op::Cancel { job } => Commit(Reply::Cancelled(queue::cancel(conn, job, now).await?)),
        Op::ExpireLeases { owners } => Commit(Reply::Expired(queue::expire_leases(conn, owners).await?)),
        Op::RetryFailed { campaign } => Commit(Reply::Requeued(queue::retry_failed(conn, campaign.as_deref(), now).await?)),
        Op::Flush { job } => {
            let err = job.as_ref().and_then(|j| failures.lock().ok().and_then(|f| f.get(j).cloned()));
            Commit(Reply::Flushed(err))
        }
    })
}

/// Delete a job's rows after `cycle` (all with `None`): before an attempt resumes from the
/// checkpoint at `cycle`, rows past it are from a lost future.
pub(crate) async fn trim_after(conn: &mut SqliteConnection, job: &str, cycle: Option<u64>) -> std::result::Result<(), sqlx::Error> {
    let c = cycle.map(|c| c as i64).unwrap_or(-1);
    sqlx::query("DELETE FROM histograms WHERE job = ? AND cycle > ?").bind(job).bind(c).execute(&mut *conn).await?;
    sqlx::query("DELETE FROM snapshots WHERE job = ? AND cycle > ?").bind(job).bind(c).execute(&mut *conn).await?;
    sqlx::query("DELETE FROM extracts WHERE job = ? AND cycle > ?").bind(job).bind(c).execute(&mut *conn).await?;
    sqlx::query("DELETE FROM stages WHERE job = ? AND start_cycle > ?").bind(job).bind(c).execute(&mut *conn).await?;
    sqlx::query("UPDATE stages SET end_cycle = NULL, end_reason = NULL WHERE job = ? AND end_cycle > ?")
        .bind(job)
        .bind(c)
        .execute(&mut *conn)
        .await?;
    if cycle.is_none() {
        sqlx::query("DELETE FROM checkpoints WHERE job = ?").bind(job).execute(&mut *conn).await?;
    }
    Ok(())
}

/// A stage started (no end yet) or ended: upsert by (job, index), keeping a known end.
pub(crate) async fn upsert_stage(conn: &mut SqliteConnection, job: &str, ev: &StageEvent) -> std::result::Result<(), sqlx::Error> {
    sqlx::query(
        "INSERT INTO stages (job, stage, name, start_cycle, end_cycle, end_reason) VALUES (?,?,?,?,?,?)
         ON CONFLICT(job, stage) DO UPDATE SET name = excluded.name,
           end_cycle = COALESCE(excluded.end_cycle, stages.end_cycle),
           end_reason = COALESCE(excluded.end_reason, stages.end_reason)",
    )
    .bind(job)
    .bind(ev.index as i64)
    .bind(&ev.name)
    .bind(ev.start_cycle as i64)
    .bind(ev.end_cycle.map(|c| c as i64))
    .bind(&ev.end_reason)
    .execute(&mut *conn)
    .await?;
    Ok(())
}

/// Checkpoint metadata, keeping only the newest [`crate::checkpoint::KEEP`] (as the files).
pub(crate) async fn record_checkpoint(
    conn: &mut SqliteConnection,
    job: &str,
    cycle: u64,
    path: &str,
    crc: u32,
    bytes: u64,
    now: i64,
) -> std::result::Result<(), sqlx::Error> {
    sqlx::query("INSERT OR REPLACE INTO checkpoints (job, cycle, path, crc, bytes, created_at) VALUES (?,?,?,?,?,?)")
        .bind(job)
        .bind(cycle as i64)
        .bind(path)
        .bind(crc as i64)
        .bind(bytes as i64)
        .bind(now)
        .execute(&mut *conn)
        .await?;
    sqlx::query(
        "DELETE FROM checkpoints WHERE job = ? AND cycle NOT IN
         (SELECT cycle FROM checkpoints WHERE job = ? ORDER BY cycle DESC LIMIT ?)",
    )
    .bind(job)
    .bind(job)
    .bind(crate::checkpoint::KEEP as i64)
    .execute(&mut *conn)
    .await?;
    Ok(())
}

/// Store a prepared sample (the first one stored under a key stays).
pub(crate) async fn put_sample(
    conn: &mut SqliteConnection,
    key: &str,
    spec: &str,
    data: &[u8],
    now: i64,
) -> std::result::Result<(), sqlx::Error> {
    sqlx::query("INSERT OR IGNORE INTO samples (key, spec, data, created_at) VALUES (?,?,?,?)")
        .bind(key)
        .bind(spec)
        .bind(data)
        .bind(now)
        .execute(&mut *conn)
        .await?;
    Ok(())
}

pub(crate) async fn insert_extract(
    conn: &mut SqliteConnection,
    job: &str,
    e: &Extract,
    h: &[Histogram],
) -> std::result::Result<(), sqlx::Error> {
    use crate::results::EXTRACT_REAL_COLUMNS as C;
    let cols = C.join(", ");
    let qs = vec!["?"; C.len()].join(", ");
    let upd = C.iter().map(|c| format!("{c} = excluded.{c}")).collect::<Vec<_>>().join(", ");
    let sql = format!(
        "INSERT INTO extracts (job, cycle, stage, {cols}, quasi_static) VALUES (?, ?, ?, {qs}, ?)
         ON CONFLICT(job, cycle) DO UPDATE SET stage = excluded.stage, {upd}, quasi_static = excluded.quasi_static"
    );
    let mut q = sqlx::query(sqlx::AssertSqlSafe(sql)).bind(job).bind(e.cycle as i64).bind(e.stage as i64);
    for v in e.reals() {
        q = q.bind(v.filter(|x| x.is_finite()));
    }
    q.bind(e.quasi_static.map(|b| b as i64)).execute(&mut *conn).await?;
    if !h.is_empty() {
        sqlx::query("DELETE FROM histograms WHERE job = ? AND cycle = ?").bind(job).bind(e.cycle as i64).execute(&mut *conn).await?;
    }
    for b in h {
        sqlx::query("INSERT INTO histograms (job, cycle, bin, theta, count, fn_mean, ft_mean, l_mean) VALUES (?,?,?,?,?,?,?,?)")
            .bind(job)
            .bind(e.cycle as i64)
            .bind(b.bin as i64)
            .bind(b.theta)
            .bind(b.count as i64)
            .bind(b.fn_mean)
            .bind(b.ft_mean)
            .bind(b.l_mean)
            .execute(&mut *conn)
            .await?;
    }
    Ok(())
}

/// Read a stored sample blob.
pub async fn get_sample(pool: &SqlitePool, key: &str) -> Result<Option<Vec<u8>>> {
    Ok(sqlx::query_scalar::<_, Vec<u8>>("SELECT data FROM samples WHERE key = ?").bind(key).fetch_optional(pool).await?)
}

/// `PRAGMA integrity_check` result (`"ok"` when healthy).
pub async fn integrity_check(pool: &SqlitePool) -> Result<String> {
    let rows: Vec<String> = sqlx::query_scalar("PRAGMA integrity_check").fetch_all(pool).await?;
    Ok(rows.join("; "))
}
