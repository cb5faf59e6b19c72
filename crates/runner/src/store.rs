//! The SQLite results database: one writer task, a read-only reader pool.
//!
//! Why one writer: SQLite allows one writer at a time; funnelling every write of this process
//! through one task (an mpsc of `Op`s) means our own writers never contend, extract inserts
//! are batched into few transactions, and ordering is total (extracts sent before a checkpoint
//! are committed before it is recorded). Every write transaction is `BEGIN IMMEDIATE`, so other
//! processes (a second `disco submit`, a daemon) wait on `busy_timeout` instead of failing with
//! a deadlock. WAL mode lets readers (`disco status` while a daemon runs) read without blocking
//! or being blocked.
//!
//! Fencing: every write of an attempt carries its [`Lease`]; one whose lease no longer holds
//! (the job was taken over or cancelled) is refused, not applied (`queue::holds`).
//!
//! Durability: the database runs `synchronous = NORMAL` (a commit reaches the log, not the
//! disk), except for a batch that records a checkpoint or an outcome, which commits with
//! `synchronous = FULL`: its fsync makes everything before it durable too. So a checkpoint
//! is recorded only once the extract rows it depends on are on disk, and a resume trusts a
//! checkpoint file only if its record is in the database (`scheduler/resume.rs`).

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePool, SqlitePoolOptions, SqliteSynchronous};
use sqlx::{Connection, SqliteConnection};
use tokio::sync::{mpsc, oneshot};

use crate::campaign::Campaign;
use crate::checkpoint::{CheckpointDir, CheckpointMeta};
use crate::dbfile::{self, Intent};
use crate::queue::{self, Claimed, JobStatus, Lease, Outcome, Progress};
use crate::results::{Extract, Histogram, StageEvent};
use crate::snapshot::Snapshot;

/// How long a connection waits for another process's lock before giving up.
pub const BUSY_TIMEOUT: Duration = Duration::from_secs(10);

#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("{0}")]
    NetworkFs(String),
    /// The path given as the database is not usable.
    #[error("database {}: {}", .0.display(), .1)]
    Path(PathBuf, String),
    #[error("database {} does not exist", .0.display())]
    Missing(PathBuf),
    /// The database's schema version does not fit this build.
    #[error("database {}: {}", .0.display(), .1)]
    Schema(PathBuf, String),
    #[error("database error: {0}")]
    Sql(String),
    #[error("database writer stopped")]
    WriterGone,
    #[error("{0}")]
    Other(String),
}

/// The text of a database error, once (sqlx's own `Display` repeats its source).
pub fn sql_text(e: &sqlx::Error) -> String {
    match e {
        sqlx::Error::Database(d) => match d.code() {
            Some(c) => format!("{} (SQLite code {c})", d.message()),
            None => d.message().to_string(),
        },
        sqlx::Error::Migrate(m) => m.to_string(),
        other => other.to_string(),
    }
}

impl From<sqlx::Error> for StoreError {
    fn from(e: sqlx::Error) -> Self {
        StoreError::Sql(sql_text(&e))
    }
}

impl From<sqlx::migrate::MigrateError> for StoreError {
    fn from(e: sqlx::migrate::MigrateError) -> Self {
        StoreError::Sql(format!("migration: {e}"))
    }
}

pub type Result<T> = std::result::Result<T, StoreError>;

/// Unix time in milliseconds.
pub fn now_ms() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_millis() as i64)
        .unwrap_or(0)
}

/// Why fire-and-forget writes of an attempt were not stored (answered by [`Writer::flush`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Unstored {
    /// The database failed to write them (disk full, I/O error…).
    Failed(String),
    /// Refused: the attempt's lease no longer holds (taken over, or the job cancelled).
    Refused(String),
}

impl std::fmt::Display for Unstored {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Unstored::Failed(e) | Unstored::Refused(e) => f.write_str(e),
        }
    }
}

/// The writer's answer to an [`Op`]: one variant per kind of request, so a caller never has
/// to guess what a value means (the typed methods of [`Writer`] unwrap it).
#[derive(Debug)]
pub(crate) enum Reply {
    /// A plain write (extract, stage, checkpoint, sample) was committed.
    Written,
    /// [`Op::Submit`]: how many jobs were new.
    Submitted(u64),
    /// [`Op::Claim`]: the job claimed, if any was claimable.
    Claimed(Option<Claimed>),
    /// [`Op::Heartbeat`]: the lease still holds.
    Heartbeat(bool),
    /// [`Op::Begin`]: `None` if the attempt may start, else why its lease no longer holds.
    Begun(Option<String>),
    /// [`Op::Finish`]: the job's new status, `None` if the lease no longer held (nothing
    /// changed).
    Finished(Option<JobStatus>),
    /// [`Op::Cancel`]: the status the job had, `None` if there was nothing to cancel.
    Cancelled(Option<JobStatus>),
    /// [`Op::ExpireLeases`]: how many jobs were freed.
    Expired(u64),
    /// [`Op::RetryFailed`]: how many failed jobs were re-queued.
    Requeued(u64),
    /// [`Op::Flush`]: the first failed (or refused) fire-and-forget write of the lease, if any.
    Flushed(Option<Unstored>),
    /// [`Op::Slurm`]: the count the request reports (see `ingest::SlurmOp`).
    Slurm(u64),
}

/// Write operations; each is applied inside a `BEGIN IMMEDIATE` transaction (extract-like ops
/// are batched several per transaction). Sent through the typed methods of [`Writer`].
#[derive(Debug)]
pub(crate) enum Op {
    Submit { campaign: Box<Campaign> },
    Claim { owner: String, lease_ms: i64, campaign: Option<String>, stale: Vec<(String, i64)> },
    Heartbeat { lease: Lease, progress: Progress, lease_ms: i64 },
    /// An attempt starts from the checkpoint at `resume` (`None`: from the beginning): delete
    /// the results and checkpoint records after it.
    Begin { lease: Lease, resume: Option<u64> },
    Extract { lease: Lease, e: Box<Extract>, h: Vec<Histogram> },
    /// A configuration snapshot (`data` is its encoded blob); sent after its extract.
    Snapshot { lease: Lease, s: Box<Snapshot>, data: Vec<u8> },
    Stage { lease: Lease, ev: StageEvent },
    Checkpoint { lease: Lease, meta: CheckpointMeta },
    /// Store a prepared sample; `replace` one already stored under the key (it was stale).
    PutSample { key: String, spec: String, data: Vec<u8>, replace: bool },
    Finish { lease: Lease, outcome: Outcome },
    Cancel { job: String },
    /// Release the jobs held by these owners (processes known to be gone).
    ExpireLeases { owners: Vec<String> },
    RetryFailed { campaign: Option<String> },
    /// Slurm backend: tasks submitted, result segments ingested, Slurm's view (`ingest.rs`).
    Slurm(Box<crate::ingest::SlurmOp>),
    /// Barrier: replies once everything sent before it is committed, with the first failed
    /// unacknowledged write of `lease` (or why the lease no longer holds).
    Flush { lease: Option<Lease> },
    /// Stop the writer: fold the log into the database file and close the connection.
    Close,
}

impl Op {
    fn batchable(&self) -> bool {
        matches!(
            self,
            Op::Extract { .. } | Op::Snapshot { .. } | Op::Stage { .. } | Op::Checkpoint { .. } | Op::Flush { .. }
        )
    }
    fn lease(&self) -> Option<&Lease> {
        match self {
            Op::Extract { lease, .. } | Op::Snapshot { lease, .. } | Op::Stage { lease, .. } | Op::Checkpoint { lease, .. } => {
                Some(lease)
            }
            _ => None,
        }
    }
    /// Commits of this op must be on disk before anything acts on them.
    fn durable(&self) -> bool {
        matches!(self, Op::Checkpoint { .. } | Op::Finish { .. })
    }
}

type ReplyTx = oneshot::Sender<std::result::Result<Reply, String>>;
/// What each op of a batch did: its reply, or why it was not applied.
type OpResults = Vec<std::result::Result<Reply, Unstored>>;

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

    /// Claim the next runnable job (of `campaign`, if given) for `owner`. `stale`: running
    /// jobs (id, beat) whose heartbeat the caller has seen unchanged for a whole lease.
    pub async fn claim(&self, owner: &str, lease_ms: i64, campaign: Option<&str>, stale: Vec<(String, i64)>) -> Result<Option<Claimed>> {
        let op = Op::Claim { owner: owner.to_string(), lease_ms, campaign: campaign.map(str::to_string), stale };
        expect(self.call(op).await?, |r| if let Reply::Claimed(c) = r { Ok(c) } else { Err(r) })
    }

    /// Renew the lease and publish the job's progress; false if the lease no longer holds
    /// (taken over, or the job was cancelled).
    pub async fn heartbeat(&self, lease: &Lease, progress: Progress, lease_ms: i64) -> Result<bool> {
        let op = Op::Heartbeat { lease: lease.clone(), progress, lease_ms };
        expect(self.call(op).await?, |r| if let Reply::Heartbeat(ok) = r { Ok(ok) } else { Err(r) })
    }

    /// The attempt starts from the checkpoint at `resume`: results and checkpoint records
    /// after it are deleted. `Some(why)` if the lease no longer holds (nothing was changed).
    pub async fn begin(&self, lease: &Lease, resume: Option<u64>) -> Result<Option<String>> {
        let r = self.call(Op::Begin { lease: lease.clone(), resume }).await?;
        expect(r, |r| if let Reply::Begun(x) = r { Ok(x) } else { Err(r) })
    }

    /// End an attempt: the job's new status, `None` if the lease no longer held (then nothing
    /// is written).
    pub async fn finish(&self, lease: &Lease, outcome: Outcome) -> Result<Option<JobStatus>> {
        let op = Op::Finish { lease: lease.clone(), outcome };
        expect(self.call(op).await?, |r| if let Reply::Finished(s) = r { Ok(s) } else { Err(r) })
    }

    /// Cancel a job that has not finished: the status it had, `None` if there is no such job
    /// or it was already done or cancelled. A running job is stopped by its owner at the next
    /// heartbeat (which fails); nothing it sends afterwards is stored.
    pub async fn cancel(&self, job: &str) -> Result<Option<JobStatus>> {
        let r = self.call(Op::Cancel { job: job.to_string() }).await?;
        expect(r, |r| if let Reply::Cancelled(s) = r { Ok(s) } else { Err(r) })
    }

    /// Release the jobs held by these owners (processes known to be gone); how many jobs were
    /// freed.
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
    /// `lease` that failed or was refused, if any.
    pub async fn flush(&self, lease: Option<&Lease>) -> Result<Option<Unstored>> {
        let r = self.call(Op::Flush { lease: lease.cloned() }).await?;
        expect(r, flushed)
    }

    /// [`Writer::flush`] from a blocking thread (never from inside the runtime).
    pub fn flush_blocking(&self, lease: &Lease) -> Result<Option<Unstored>> {
        let r = self.call_blocking(Op::Flush { lease: Some(lease.clone()) })?;
        expect(r, flushed)
    }

    /// Store a prepared sample under `key`, from a blocking thread. One already stored under
    /// it is kept, unless `replace` (it was found stale).
    pub fn put_sample_blocking(&self, key: &str, spec: &str, data: Vec<u8>, replace: bool) -> Result<()> {
        let r = self.call_blocking(Op::PutSample { key: key.to_string(), spec: spec.to_string(), data, replace })?;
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

fn flushed(r: Reply) -> std::result::Result<Option<Unstored>, Reply> {
    if let Reply::Flushed(e) = r { Ok(e) } else { Err(r) }
}

impl Writer {
    async fn call(&self, op: Op) -> Result<Reply> {
        let (tx, rx) = oneshot::channel();
        self.tx.send((op, Some(tx))).await.map_err(|_| StoreError::WriterGone)?;
        rx.await.map_err(|_| StoreError::WriterGone)?.map_err(StoreError::Sql)
    }

    fn call_blocking(&self, op: Op) -> Result<Reply> {
        let (tx, rx) = oneshot::channel();
        self.tx.blocking_send((op, Some(tx))).map_err(|_| StoreError::WriterGone)?;
        rx.blocking_recv().map_err(|_| StoreError::WriterGone)?.map_err(StoreError::Sql)
    }

    /// Fire and forget, from a blocking thread: failures surface at the next
    /// [`Writer::flush`] for that lease.
    fn send_blocking(&self, op: Op) -> Result<()> {
        self.tx.blocking_send((op, None)).map_err(|_| StoreError::WriterGone)
    }

    /// Queue an extract and its histograms (fire and forget, see [`Writer::flush`]).
    pub fn extract_blocking(&self, lease: &Lease, e: Extract, h: Vec<Histogram>) -> Result<()> {
        self.send_blocking(Op::Extract { lease: lease.clone(), e: Box::new(e), h })
    }

    /// Queue a snapshot (fire and forget; after its extract). Encodes it here, on the
    /// caller's thread.
    pub fn snapshot_blocking(&self, lease: &Lease, s: Snapshot) -> Result<()> {
        let t = std::time::Instant::now();
        let data = s.encode();
        tracing::debug!(cycle = s.cycle, discs = s.discs(), contacts = s.contacts(), bytes = data.len(),
            encode_ms = t.elapsed().as_secs_f64() * 1e3, "snapshot");
        self.send_blocking(Op::Snapshot { lease: lease.clone(), s: Box::new(s), data })
    }

    /// Queue a stage event (fire and forget).
    pub fn stage_blocking(&self, lease: &Lease, ev: StageEvent) -> Result<()> {
        self.send_blocking(Op::Stage { lease: lease.clone(), ev })
    }

    /// Queue a checkpoint's record (fire and forget; committed durably, see the module
    /// documentation).
    pub fn checkpoint_blocking(&self, lease: &Lease, meta: CheckpointMeta) -> Result<()> {
        self.send_blocking(Op::Checkpoint { lease: lease.clone(), meta })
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

pub(crate) fn base_options(path: &Path) -> SqliteConnectOptions {
    SqliteConnectOptions::new()
        .filename(path)
        .busy_timeout(BUSY_TIMEOUT)
        .foreign_keys(true)
}

/// Open a read-only pool on an existing database (see [`dbfile::open_read_pool`]).
pub async fn open_read_pool(path: &Path) -> Result<SqlitePool> {
    dbfile::open_read_pool(path).await
}

impl Store {
    /// Open (creating and migrating if needed) the database at `path` and start its writer.
    pub async fn open(path: &Path) -> Result<Store> {
        Store::open_with(path, Intent::Write { create: true }).await
    }

    /// Open an existing database (migrating it if needed); [`StoreError::Missing`] if there
    /// is none (`disco cancel` never creates one).
    pub async fn open_existing(path: &Path) -> Result<Store> {
        Store::open_with(path, Intent::Write { create: false }).await
    }

    async fn open_with(path: &Path, intent: Intent) -> Result<Store> {
        crate::fsguard::check_local(path).map_err(StoreError::NetworkFs)?;
        let existed = dbfile::check_path(path, intent)?;
        if existed {
            // Read-only first: a database of a newer schema, or an SQLite file that is not a
            // disco database, is refused before anything (its side folder, its journal mode)
            // is made or changed.
            let mut ro = SqliteConnection::connect_with(&base_options(path).read_only(true))
                .await
                .map_err(|e| dbfile::opening(path, e))?;
            let v = dbfile::schema_version(&mut ro, path).await;
            let _ = ro.close().await;
            if let Some(v) = v? {
                dbfile::refuse_newer(path, &v)?;
            }
        }
        let ddir = data_dir(path);
        if let Err(e) = std::fs::create_dir_all(&ddir) {
            if !existed {
                let _ = std::fs::remove_file(path);
            }
            return Err(StoreError::Path(
                path.to_path_buf(),
                format!("cannot create its side folder {}: {}", ddir.display(), dbfile::io_text(&e)),
            ));
        }
        let opts = base_options(path)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(SqliteSynchronous::Normal);
        // Creating the file, switching it to WAL and migrating are not safe to race (two
        // `disco submit` at once on a new file fail with "database is locked": the migrator's
        // transactions upgrade read locks, which busy_timeout cannot wait out). An exclusive
        // advisory lock on `<DB>.d/open.lock` serialises that phase across processes.
        let lock_path = ddir.join("open.lock");
        let lock = tokio::task::spawn_blocking(move || -> std::io::Result<std::fs::File> {
            let f = std::fs::OpenOptions::new().create(true).truncate(false).write(true).open(&lock_path)?;
            f.lock()?;
            Ok(f)
        })
        .await
        .map_err(|e| StoreError::Other(e.to_string()))?
        .map_err(|e| StoreError::Path(path.to_path_buf(), format!("locking {}: {}", ddir.display(), dbfile::io_text(&e))))?;
        let mut conn = SqliteConnection::connect_with(&opts).await.map_err(|e| dbfile::opening(path, e))?;
        // `run_direct` rather than `run`: the latter's `Acquire` bound makes every future that
        // opens a store non-`Send` (sqlx's own workaround for the compiler's inference).
        dbfile::MIGRATOR.run_direct(None, &mut conn, false).await?;
        // Jobs of an older build get their claim-order estimate (migration 0008) once.
        let mut tx = conn.begin().await?;
        let estimated = queue::estimate_missing(&mut tx).await?;
        tx.commit().await?;
        if estimated > 0 {
            tracing::info!(jobs = estimated, "estimated the cost of jobs inserted by an older build");
        }
        drop(lock);
        let read = SqlitePoolOptions::new()
            .max_connections(4)
            .connect_with(base_options(path).read_only(true))
            .await
            .map_err(|e| dbfile::opening(path, e))?;
        let (tx, rx) = mpsc::channel(4096);
        let task = tokio::spawn(writer_loop(conn, rx));
        Ok(Store { path: path.to_path_buf(), writer: Writer { tx }, read, writer_task: Some(task) })
    }

    /// Lock files of the processes working on this database (`owner.rs`).
    pub fn owners_dir(&self) -> PathBuf {
        data_dir(&self.path).join("owners")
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

    /// Wait for every queued write, close the pools, and leave the database one file when no
    /// other process has it open ([`dbfile::finalize`]). Writes still sent afterwards (by an
    /// executor abandoned at shutdown) fail.
    pub async fn close(mut self) -> Result<()> {
        let _ = self.writer.flush(None).await;
        self.read.close().await;
        let _ = self.writer.call(Op::Close).await;
        if let Some(t) = self.writer_task.take() {
            let _ = t.await;
        }
        Ok(())
    }
}

/// Writes that failed or were refused without anyone waiting for the reply, per attempt.
type Failures = HashMap<Lease, Unstored>;

/// What one op did: committed with the batch, refused (the batch goes on without it), or —
/// only for single-op batches — rolled back.
pub(crate) enum ApplyResult {
    Commit(Reply),
    Refused(String),
    Rollback(Reply),
}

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
        if matches!(first.0, Op::Close) {
            dbfile::finalize(&mut conn).await;
            let _ = conn.close().await;
            if let Some(tx) = first.1 {
                let _ = tx.send(Ok(Reply::Written));
            }
            return;
        }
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
                        let _ = tx.send(r.map_err(|why| why.to_string()));
                    } else if let (Err(why), Some(l)) = (r, op.lease())
                        && let Ok(mut f) = failures.lock()
                    {
                        f.entry(l.clone()).or_insert(why);
                    }
                }
            }
            Err(e) => {
                let msg = sql_text(&e);
                tracing::error!("database write failed: {msg}");
                for (op, tx) in batch {
                    if let Some(tx) = tx {
                        let _ = tx.send(Err(msg.clone()));
                    } else if let Some(l) = op.lease()
                        && let Ok(mut f) = failures.lock()
                    {
                        f.entry(l.clone()).or_insert(Unstored::Failed(msg.clone()));
                    }
                }
            }
        }
    }
    dbfile::finalize(&mut conn).await;
    let _ = conn.close().await;
}

/// Apply a batch in one IMMEDIATE transaction (durable if one of its ops must be). Per-op
/// logical results are returned; an SQL error aborts (rolls back) the whole batch.
async fn run_batch(
    conn: &mut SqliteConnection,
    batch: &[(Op, Option<ReplyTx>)],
    failures: &Arc<Mutex<Failures>>,
) -> std::result::Result<OpResults, sqlx::Error> {
    let durable = batch.iter().any(|(op, _)| op.durable());
    if durable {
        sqlx::query("PRAGMA synchronous = FULL").execute(&mut *conn).await?;
    }
    let r = run_transaction(conn, batch, failures).await;
    if durable {
        sqlx::query("PRAGMA synchronous = NORMAL").execute(&mut *conn).await?;
    }
    r
}

async fn run_transaction(
    conn: &mut SqliteConnection,
    batch: &[(Op, Option<ReplyTx>)],
    failures: &Arc<Mutex<Failures>>,
) -> std::result::Result<OpResults, sqlx::Error> {
    sqlx::query("BEGIN IMMEDIATE").execute(&mut *conn).await?;
    let mut out = Vec::with_capacity(batch.len());
    let mut rollback = false;
    for (op, _) in batch {
        match apply(conn, op, failures).await {
            Ok(ApplyResult::Commit(r)) => out.push(Ok(r)),
            Ok(ApplyResult::Refused(why)) => out.push(Err(Unstored::Refused(why))),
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

async fn apply(
    conn: &mut SqliteConnection,
    op: &Op,
    failures: &Arc<Mutex<Failures>>,
) -> std::result::Result<ApplyResult, sqlx::Error> {
    use ApplyResult::{Commit, Refused};
    let now = now_ms();
    if let Some(lease) = op.lease()
        && !queue::holds(conn, lease).await?
    {
        return Ok(Refused(queue::refusal(conn, lease).await?));
    }
    Ok(match op {
        Op::Submit { campaign } => Commit(Reply::Submitted(queue::submit(conn, campaign, now).await?)),
        Op::Claim { owner, lease_ms, campaign, stale } => {
            Commit(Reply::Claimed(queue::claim(conn, owner, *lease_ms, campaign.as_deref(), stale, now).await?))
        }
        Op::Heartbeat { lease, progress, lease_ms } => {
            Commit(Reply::Heartbeat(queue::heartbeat(conn, lease, progress, *lease_ms, now).await?))
        }
        Op::Begin { lease, resume } => {
            if !queue::holds(conn, lease).await? {
                return Ok(Commit(Reply::Begun(Some(queue::refusal(conn, lease).await?))));
            }
            trim_after(conn, &lease.job, *resume).await?;
            queue::resumed_from(conn, lease, *resume).await?;
            if let Ok(mut f) = failures.lock() {
                f.retain(|l, _| l.job != lease.job);
            }
            Commit(Reply::Begun(None))
        }
        Op::Extract { lease, e, h } => {
            insert_extract(conn, &lease.job, e, h).await?;
            Commit(Reply::Written)
        }
        Op::Stage { lease, ev } => {
            upsert_stage(conn, &lease.job, ev).await?;
            Commit(Reply::Written)
        }
        Op::Snapshot { lease, s, data } => {
            crate::snapshot::insert(conn, &lease.job, s, data).await?;
            Commit(Reply::Written)
        }
        Op::Checkpoint { lease, meta } => {
            record_checkpoint(conn, &lease.job, meta.cycle, &meta.path.display().to_string(), meta.crc, meta.bytes, now)
                .await?;
            Commit(Reply::Written)
        }
        Op::PutSample { key, spec, data, replace } => {
            put_sample(conn, key, spec, data, *replace, now).await?;
            Commit(Reply::Written)
        }
        Op::Slurm(op) => Commit(Reply::Slurm(crate::ingest::apply(conn, op, now).await?)),
        Op::Finish { lease, outcome } => match queue::finish(conn, lease, outcome, now).await? {
            Some(st) => {
                if let Ok(mut f) = failures.lock() {
                    f.remove(lease);
                }
                Commit(Reply::Finished(Some(st)))
            }
            None => ApplyResult::Rollback(Reply::Finished(None)),
        },
        Op::Cancel { job } => Commit(Reply::Cancelled(queue::cancel(conn, job, now).await?)),
        Op::ExpireLeases { owners } => Commit(Reply::Expired(queue::expire_leases(conn, owners).await?)),
        Op::RetryFailed { campaign } => Commit(Reply::Requeued(queue::retry_failed(conn, campaign.as_deref(), now).await?)),
        Op::Flush { lease } => {
            let mut err = lease.as_ref().and_then(|l| failures.lock().ok().and_then(|f| f.get(l).cloned()));
            if let Some(l) = lease
                && err.is_none()
                && !queue::holds(conn, l).await?
            {
                err = Some(Unstored::Refused(queue::refusal(conn, l).await?));
            }
            Commit(Reply::Flushed(err))
        }
        Op::Close => Commit(Reply::Written),
    })
}

/// Delete a job's rows after `cycle` (all with `None`), and the records of checkpoints after
/// it: before an attempt resumes from the checkpoint at `cycle`, they are from a lost future.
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
    sqlx::query("DELETE FROM checkpoints WHERE job = ? AND cycle > ?").bind(job).bind(c).execute(&mut *conn).await?;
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

/// A checkpoint's record, with the number of extract rows at or below its cycle (what a resume
/// checks is still there), keeping only the newest [`crate::checkpoint::KEEP`] (as the files).
pub(crate) async fn record_checkpoint(
    conn: &mut SqliteConnection,
    job: &str,
    cycle: u64,
    path: &str,
    crc: u32,
    bytes: u64,
    now: i64,
) -> std::result::Result<(), sqlx::Error> {
    sqlx::query(
        "INSERT OR REPLACE INTO checkpoints (job, cycle, path, crc, bytes, created_at, extracts)
         VALUES (?1, ?2, ?3, ?4, ?5, ?6, (SELECT COUNT(*) FROM extracts WHERE job = ?1 AND cycle <= ?2))",
    )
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

/// Store a prepared sample: the first one stored under a key stays, unless `replace`.
pub(crate) async fn put_sample(
    conn: &mut SqliteConnection,
    key: &str,
    spec: &str,
    data: &[u8],
    replace: bool,
    now: i64,
) -> std::result::Result<(), sqlx::Error> {
    let verb = if replace { "INSERT OR REPLACE" } else { "INSERT OR IGNORE" };
    sqlx::query(sqlx::AssertSqlSafe(format!("{verb} INTO samples (key, spec, data, created_at) VALUES (?,?,?,?)")))
        .bind(key)
        .bind(spec)
        .bind(data)
        .bind(now)
        .execute(&mut *conn)
        .await?;
    Ok(())
}

/// The checkpoint records of a job, newest first: (cycle, crc, extract rows at or below it
/// when recorded; `None` for records older than migration 0006).
pub async fn checkpoint_records(pool: &SqlitePool, job: &str) -> Result<Vec<(u64, u32, Option<u64>)>> {
    let rows: Vec<(i64, i64, Option<i64>)> =
        sqlx::query_as("SELECT cycle, crc, extracts FROM checkpoints WHERE job = ? ORDER BY cycle DESC")
            .bind(job)
            .fetch_all(pool)
            .await?;
    Ok(rows.into_iter().map(|(c, crc, n)| (c as u64, crc as u32, n.map(|n| n as u64))).collect())
}

/// Extract rows of a job at or below `cycle`.
pub async fn extracts_upto(pool: &SqlitePool, job: &str, cycle: u64) -> Result<u64> {
    let n: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM extracts WHERE job = ? AND cycle <= ?")
        .bind(job)
        .bind(cycle as i64)
        .fetch_one(pool)
        .await?;
    Ok(n as u64)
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
