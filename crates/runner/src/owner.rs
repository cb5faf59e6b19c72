//! A process working on a database: its identity as a lease owner, the lock file that proves
//! it alive, and the health it reports to `disco status`.
//!
//! `<DB>.d/owners/<owner>.lock` is created under a temporary name, locked (`flock`) and only
//! then renamed into place, and it stays locked for the life of the process. The kernel drops
//! the lock when the process ends, however it ends (kill -9, a crash, the OOM killer), and the
//! lock works across pid namespaces (containers sharing the folder), where a `/proc/<pid>`
//! check would call a live process dead. So an owner whose lock can be taken is gone and its
//! jobs are released at once; an owner with no lock file (a process of an older build, a
//! cluster task) is left to its lease.
//!
//! The file's content is the process's health: a JSON record padded to [`RECORD`] bytes and
//! rewritten in place, so updating it needs no new disk blocks (it is written on a full disk
//! too). `disco status` reads the records of live owners and reports the problems in them
//! (database errors being retried).

use std::fs::File;
use std::io;
use std::os::unix::fs::FileExt;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use serde::{Deserialize, Serialize};

/// Size of the health record.
pub const RECORD: usize = 4096;

/// Identity of this process (one pool of it) as a lease owner: `host:pid:nonce`, unique
/// however many pools a process starts.
pub fn owner_id() -> String {
    static POOLS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let host = hostname();
    let n = POOLS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let nonce = (crate::store::now_ms() as u64 ^ ((std::process::id() as u64) << 32)).wrapping_add(n.wrapping_mul(0x9e37_79b9_7f4a_7c15));
    format!("{}:{}:{:x}", host.trim(), std::process::id(), crate::identity::fnv1a64(&nonce.to_le_bytes()) & 0xffff_ffff)
}

pub fn hostname() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname").unwrap_or_default().trim().to_string()
}

/// Owner names read from a database become file names only if they are made of letters,
/// digits and `.:_-`, and do not start with a dot.
pub fn check_owner_id(owner: &str) -> Result<(), String> {
    let ok = !owner.is_empty()
        && owner.len() <= 200
        && !owner.starts_with('.')
        && owner.bytes().all(|b| b.is_ascii_alphanumeric() || b".:_-".contains(&b));
    if ok { Ok(()) } else { Err(format!("`{}` is not a lease owner name", owner.escape_debug())) }
}

/// A database error a worker is retrying.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Problem {
    pub worker: usize,
    /// What it was doing ("claiming a job", "recording the outcome of job …").
    pub what: String,
    pub error: String,
    /// First failure of this run of failures (unix ms) and how many so far.
    pub since_ms: i64,
    pub tries: u32,
}

/// What a live owner says about itself.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Health {
    pub owner: String,
    /// `run` or `daemon`.
    pub mode: String,
    pub workers: usize,
    pub started_ms: i64,
    pub problems: Vec<Problem>,
}

/// This process's lock file; unlocked and deleted when dropped.
pub struct OwnerFile {
    file: File,
    path: PathBuf,
    health: Mutex<Health>,
}

fn lock_path(dir: &Path, owner: &str) -> Result<PathBuf, String> {
    check_owner_id(owner)?;
    Ok(dir.join(format!("{owner}.lock")))
}

impl OwnerFile {
    /// Create and lock `<dir>/<owner>.lock` (see the module documentation).
    pub fn create(dir: &Path, owner: &str, mode: &str, workers: usize) -> io::Result<OwnerFile> {
        std::fs::create_dir_all(dir)?;
        let path = lock_path(dir, owner).map_err(io::Error::other)?;
        let tmp = dir.join(format!(".{owner}.tmp"));
        let file = std::fs::OpenOptions::new().create(true).truncate(true).read(true).write(true).open(&tmp)?;
        file.lock()?;
        file.set_len(RECORD as u64)?;
        std::fs::rename(&tmp, &path)?;
        let health = Health { owner: owner.to_string(), mode: mode.to_string(), workers, started_ms: crate::store::now_ms(), problems: vec![] };
        let f = OwnerFile { file, path, health: Mutex::new(health) };
        f.write();
        Ok(f)
    }

    fn write(&self) {
        let Ok(h) = self.health.lock() else { return };
        let mut h = h.clone();
        let mut json = serde_json::to_vec(&h).unwrap_or_default();
        while json.len() >= RECORD && !h.problems.is_empty() {
            h.problems.pop();
            json = serde_json::to_vec(&h).unwrap_or_default();
        }
        json.resize(RECORD, b' ');
        if let Some(last) = json.last_mut() {
            *last = b'\n';
        }
        let _ = self.file.write_all_at(&json, 0);
    }

    /// Worker `worker` failed at `what` with `error` (again): recorded for `disco status`.
    /// Returns how many times in a row.
    pub fn problem(&self, worker: usize, what: &str, error: &str) -> u32 {
        let tries = {
            let Ok(mut h) = self.health.lock() else { return 0 };
            let now = crate::store::now_ms();
            match h.problems.iter_mut().find(|p| p.worker == worker) {
                Some(p) => {
                    p.tries += 1;
                    p.what = what.to_string();
                    p.error = error.to_string();
                    p.tries
                }
                None => {
                    h.problems.push(Problem { worker, what: what.to_string(), error: error.to_string(), since_ms: now, tries: 1 });
                    1
                }
            }
        };
        self.write();
        tries
    }

    /// Worker `worker` works again.
    pub fn solved(&self, worker: usize) {
        let changed = self.health.lock().map(|mut h| {
            let n = h.problems.len();
            h.problems.retain(|p| p.worker != worker);
            n != h.problems.len()
        });
        if changed.unwrap_or(false) {
            self.write();
        }
    }
}

impl Drop for OwnerFile {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

/// Whether the owner named in the database is still there.
#[derive(Debug, Clone, PartialEq)]
pub enum Liveness {
    /// Its lock is held: alive, with the health it last wrote (if readable).
    Alive(Option<Health>),
    /// Its lock file exists and its lock could be taken: the process is gone.
    Gone,
    /// No lock file (or not a name we use as one): only its lease can tell.
    Unknown,
}

fn read_health(file: &File) -> Option<Health> {
    for _ in 0..3 {
        let mut buf = vec![0u8; RECORD];
        if let Ok(n) = file.read_at(&mut buf, 0)
            && let Ok(h) = serde_json::from_slice::<Health>(buf[..n].trim_ascii())
        {
            return Some(h);
        }
        // A record being rewritten: read again.
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    None
}

/// Test the lock of `owner` in `dir`; a gone owner's file is deleted when `reap`.
pub fn liveness(dir: &Path, owner: &str, reap: bool) -> Liveness {
    let Ok(path) = lock_path(dir, owner) else { return Liveness::Unknown };
    let Ok(file) = File::open(&path) else { return Liveness::Unknown };
    match file.try_lock() {
        Ok(()) => {
            if reap {
                let _ = std::fs::remove_file(&path);
            }
            Liveness::Gone
        }
        Err(std::fs::TryLockError::WouldBlock) => Liveness::Alive(read_health(&file)),
        Err(std::fs::TryLockError::Error(_)) => Liveness::Unknown,
    }
}

/// The health records of the live owners in `dir` (read-only: nothing is deleted).
pub fn live(dir: &Path) -> Vec<Health> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if let Some(owner) = name.strip_suffix(".lock")
            && let Liveness::Alive(Some(h)) = liveness(dir, owner, false)
        {
            out.push(h);
        }
    }
    out.sort_by(|a, b| a.owner.cmp(&b.owner));
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_held_lock_is_alive_a_released_one_gone() {
        let d = tempfile::tempdir().unwrap();
        let f = OwnerFile::create(d.path(), "host:1:ab", "daemon", 2).unwrap();
        assert_eq!(f.problem(1, "claiming a job", "disk full"), 1);
        assert_eq!(f.problem(1, "claiming a job", "disk full"), 2);
        match liveness(d.path(), "host:1:ab", true) {
            Liveness::Alive(Some(h)) => {
                assert_eq!((h.workers, h.problems.len(), h.problems[0].tries), (2, 1, 2));
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(live(d.path()).len(), 1);
        f.solved(1);
        assert!(live(d.path())[0].problems.is_empty());
        // A file left by a process that died (its lock released, the file still there).
        let path = d.path().join("host:1:ab.lock");
        let kept = std::fs::read(&path).unwrap();
        drop(f);
        std::fs::write(&path, kept).unwrap();
        assert_eq!(liveness(d.path(), "host:1:ab", true), Liveness::Gone);
        assert!(!path.exists(), "reaped");
        assert_eq!(liveness(d.path(), "host:2:cd", true), Liveness::Unknown);
        assert_eq!(liveness(d.path(), "../../etc/passwd", true), Liveness::Unknown);
    }
}
