//! The database file itself: what `--db` may name, its schema version, opening it read-only,
//! making it one file again when the last writer leaves, and consistent copies.
//!
//! Checked before anything is created, so a wrong `--db` (a directory, a device, a text file,
//! a read-only folder) gives one error naming the path and leaves nothing behind (no stray
//! `<DB>.d/`). Schema versions are the numbers of `migrations/`: a database older than this
//! build is upgraded when it can be written, and one newer than this build is refused with
//! both numbers rather than misread.

use std::io::Read;
use std::path::{Path, PathBuf};

use sqlx::migrate::Migrator;
use sqlx::sqlite::SqliteConnectOptions;
use sqlx::{Connection, SqliteConnection, SqlitePool};

use crate::store::{Result, StoreError};

/// The migrations this build knows (`migrations/`).
pub static MIGRATOR: Migrator = sqlx::migrate!("../../migrations");

/// The newest schema version this build knows.
pub fn known_version() -> i64 {
    MIGRATOR.iter().map(|m| m.version).max().unwrap_or(0)
}

/// What a command wants of the database.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Intent {
    /// Read it: it must exist.
    Read,
    /// Write it: created if missing, unless `create` is false.
    Write { create: bool },
}

fn bad(db: &Path, msg: impl Into<String>) -> StoreError {
    StoreError::Path(db.to_path_buf(), msg.into())
}

/// What an I/O error means to a user, without the OS error number.
pub fn io_text(e: &std::io::Error) -> String {
    match e.raw_os_error() {
        Some(30) => "read-only file system".into(),
        Some(28) => "no space left on the device".into(),
        _ => {
            let s = e.to_string();
            s.split(" (os error").next().unwrap_or(&s).to_lowercase()
        }
    }
}

/// Check `db` for `intent` before anything is created. Returns whether the file exists.
pub fn check_path(db: &Path, intent: Intent) -> Result<bool> {
    match std::fs::metadata(db) {
        Ok(m) if m.is_dir() => Err(bad(db, "is a directory, not a database file")),
        Ok(m) if !m.is_file() => Err(bad(db, "is not a regular file (a device, a pipe or a socket), not a database file")),
        Ok(m) => {
            let mut head = [0u8; 16];
            let n = std::fs::File::open(db)
                .and_then(|mut f| f.read(&mut head))
                .map_err(|e| bad(db, format!("cannot be read: {}", io_text(&e))))?;
            if m.len() == 0 {
                if intent == Intent::Read {
                    return Err(bad(db, "is empty, not a disco database (`disco submit` or `disco run` makes one)"));
                }
            } else if n < 16 || &head != b"SQLite format 3\0" {
                return Err(bad(db, "is not an SQLite database (not a file disco wrote)"));
            }
            if let Intent::Write { .. } = intent {
                std::fs::OpenOptions::new()
                    .write(true)
                    .open(db)
                    .map_err(|e| bad(db, format!("cannot be written: {}", io_text(&e))))?;
            }
            Ok(true)
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => match intent {
            Intent::Read | Intent::Write { create: false } => Err(StoreError::Missing(db.to_path_buf())),
            Intent::Write { create: true } => {
                if let Some(dir) = db.parent().filter(|p| !p.as_os_str().is_empty()) {
                    std::fs::create_dir_all(dir)
                        .map_err(|e| bad(db, format!("cannot create its folder {}: {}", dir.display(), io_text(&e))))?;
                }
                // Creating the (empty) file is the test that the folder can be written; SQLite
                // makes an empty file a database.
                std::fs::OpenOptions::new()
                    .write(true)
                    .create_new(true)
                    .open(db)
                    .map(|_| false)
                    .or_else(|e| if e.kind() == std::io::ErrorKind::AlreadyExists { Ok(true) } else { Err(e) })
                    .map_err(|e| bad(db, format!("cannot be created: {}", io_text(&e))))
            }
        },
        Err(e) => Err(bad(db, format!("cannot be read: {}", io_text(&e)))),
    }
}

/// Which migrations a database has, against this build's.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Schema {
    /// The version it is complete up to: every known migration up to it is applied.
    pub version: i64,
    /// The newest migration it has that this build does not know (written by a newer build).
    pub unknown: Option<i64>,
    /// Known migrations it lacks (an older build wrote it): it needs an upgrade.
    pub missing: bool,
}

/// The schema of an open database: `Ok(None)` for an empty database (no tables).
pub async fn schema_version(conn: &mut SqliteConnection, db: &Path) -> Result<Option<Schema>> {
    let tables: Vec<String> = sqlx::query_scalar("SELECT name FROM sqlite_master WHERE type = 'table'").fetch_all(&mut *conn).await?;
    if tables.is_empty() {
        return Ok(None);
    }
    if !tables.iter().any(|t| t == "_sqlx_migrations") {
        return Err(bad(db, "is an SQLite database but not a disco one (it has no schema version)"));
    }
    let applied: Vec<i64> = sqlx::query_scalar("SELECT version FROM _sqlx_migrations WHERE success ORDER BY version")
        .fetch_all(&mut *conn)
        .await?;
    let known: Vec<i64> = MIGRATOR.iter().map(|m| m.version).collect();
    let unknown = applied.iter().copied().filter(|v| !known.contains(v)).max();
    let missing = known.iter().any(|v| !applied.contains(v));
    let version = known.iter().copied().take_while(|v| applied.contains(v)).last().unwrap_or(0);
    Ok(Some(Schema { version, unknown, missing }))
}

/// Error if the database was written by a newer build.
pub fn refuse_newer(db: &Path, s: &Schema) -> Result<()> {
    let known = known_version();
    if let Some(v) = s.unknown {
        return Err(StoreError::Schema(
            db.to_path_buf(),
            format!(
                "has schema version {v}, newer than this disco knows ({known}): it was written by a newer \
                 disco; use that one (or a newer build) to read it"
            ),
        ));
    }
    Ok(())
}

fn wal_path(db: &Path) -> PathBuf {
    PathBuf::from(format!("{}-wal", db.display()))
}

fn read_options(db: &Path) -> SqliteConnectOptions {
    crate::store::base_options(db).read_only(true)
}

/// Open a read-only pool on an existing database (what `status`, `query`, `export`, `plot`
/// and `backup` use). A database of an older schema is upgraded first when it can be written;
/// otherwise the error says which version it has and which this build needs.
pub async fn open_read_pool(db: &Path) -> Result<SqlitePool> {
    crate::fsguard::check_local(db).map_err(StoreError::NetworkFs)?;
    check_path(db, Intent::Read)?;
    let (mut conn, opts) = connect_read_only(db).await?;
    let version = schema_version(&mut conn, db).await?;
    let _ = conn.close().await;
    let Some(schema) = version else {
        return Err(bad(db, "is an empty SQLite database, not a disco one"));
    };
    refuse_newer(db, &schema)?;
    let known = known_version();
    if schema.missing {
        let version = schema.version;
        match crate::store::Store::open_existing(db).await {
            Ok(store) => {
                store.close().await?;
                tracing::warn!("upgraded database {} from schema version {version} to {known}", db.display());
            }
            Err(e) => {
                return Err(StoreError::Schema(
                    db.to_path_buf(),
                    format!(
                        "has schema version {version}; this disco needs {known} and could not upgrade it ({e}). Copy \
                         it to a folder that can be written and run `disco status --db COPY` there, which upgrades \
                         it, or use the disco that wrote it"
                    ),
                ));
            }
        }
    }
    sqlx::sqlite::SqlitePoolOptions::new().max_connections(4).connect_with(opts).await.map_err(|e| opening(db, e))
}

/// A read-only connection to `db` that has read it, and the options that made it.
async fn connect_read_only(db: &Path) -> Result<(SqliteConnection, SqliteConnectOptions)> {
    async fn probe(opts: &SqliteConnectOptions) -> std::result::Result<SqliteConnection, sqlx::Error> {
        let mut c = SqliteConnection::connect_with(opts).await?;
        sqlx::query("SELECT COUNT(*) FROM sqlite_master").execute(&mut c).await?;
        Ok(c)
    }
    let opts = read_options(db);
    match probe(&opts).await {
        Ok(c) => Ok((c, opts)),
        // A database left in write-ahead-log mode, cleanly (no `-wal` file: every result is in
        // the main file), in a folder that cannot be written: SQLite cannot make the `-shm`
        // file a WAL reader needs, and nobody can write the database there either, so it is
        // read as the immutable file it is.
        Err(e) if !wal_path(db).exists() => {
            let opts = opts.immutable(true);
            match probe(&opts).await {
                Ok(c) => Ok((c, opts)),
                Err(_) => Err(opening(db, e)),
            }
        }
        Err(e) => Err(opening(db, e)),
    }
}

/// An error opening `db`, with what it most likely means.
pub fn opening(db: &Path, e: sqlx::Error) -> StoreError {
    let text = crate::store::sql_text(&e);
    let dir = db.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let wal = wal_path(db);
    if text.contains("code 14") && wal.exists() {
        return bad(
            db,
            format!(
                "cannot be opened ({text}): it was left in write-ahead-log mode by a process that did not finish \
                 (its {} file holds recent results) and its folder {} cannot be written; open it once where it \
                 can be written, or copy the database with its -wal file",
                wal.display(),
                dir.display()
            ),
        );
    }
    bad(db, format!("cannot be opened: {text}"))
}

/// A consistent single-file copy of `db` at `to` (`VACUUM INTO`): every committed result, the
/// write-ahead log folded in, readable on its own. `to` must not exist. Checkpoint files are
/// not part of it: unfinished jobs in the copy restart from their beginning.
pub async fn backup(pool: &SqlitePool, to: &Path) -> Result<()> {
    if to.exists() {
        return Err(bad(to, "already exists: give a new file name for the copy"));
    }
    if let Some(dir) = to.parent().filter(|p| !p.as_os_str().is_empty())
        && !dir.is_dir()
    {
        return Err(bad(to, format!("cannot be written: its folder {} does not exist", dir.display())));
    }
    let target = to.to_str().ok_or_else(|| bad(to, "is not a UTF-8 path"))?;
    sqlx::query("VACUUM INTO ?").bind(target).execute(pool).await.map_err(|e| bad(to, format!("copy failed: {}", crate::store::sql_text(&e))))?;
    Ok(())
}

/// When the last writer leaves: fold the write-ahead log into the main file and leave the
/// database in rollback-journal mode, so the `.sqlite` file alone holds every result (copied
/// to a laptop, read from a read-only folder). Best effort: while another process has the
/// database open, the log stays (that process folds it in when it leaves).
pub async fn finalize(conn: &mut SqliteConnection) {
    // Others' readers make both wait: not for long (a `disco status` reads in milliseconds;
    // a daemon keeps the database open, and then nothing here can succeed anyway).
    let _ = sqlx::query("PRAGMA busy_timeout = 1000").execute(&mut *conn).await;
    let _ = sqlx::query("PRAGMA wal_checkpoint(TRUNCATE)").execute(&mut *conn).await;
    let _ = sqlx::query("PRAGMA journal_mode = DELETE").execute(&mut *conn).await;
}
