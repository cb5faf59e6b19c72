//! Checkpoint files: opaque executor state, written atomically with a checksummed header.
//!
//! Layout of `<root>/<job>/<cycle>.ckpt` (all integers little-endian):
//! `b"DISCOCKP"` · version u32 · job-id length u16 · job id · cycle u64 · payload length u64 ·
//! payload · CRC32 (crc32fast) of everything before it. The CRC covers the header too, so any
//! flipped bit or truncation is detected and the previous checkpoint is used instead.
//!
//! Atomicity: write `<cycle>.ckpt.tmp`, fsync it, rename over the final name, fsync the
//! directory. A crash leaves either the old set of files or the new one, never a half file
//! under a final name (a torn `.tmp` is ignored and cleaned up).

use std::fs;
use std::io;
use std::path::{Path, PathBuf};

const MAGIC: &[u8; 8] = b"DISCOCKP";
/// 2: the contact stress (4.16) is averaged over V_in (a run checkpointed under 1 would
/// resume under a different servo measure, so it restarts instead). 3: the test run holds the
/// became-dynamic count and no steady-state window (the layout of the state changed). 4: the
/// engine's stored pair forces are (Fn, Fs) (the world's layout changed). 5: the physics
/// executor's state also covers sample preparation in two parts, its frictionless stages and
/// its friction stages (a `Saved` enum, not the loading state). 6: the strain gauge keeps every
/// disc's centre at its increment's start (arrivals on the boundary are counted from there), so
/// a run checkpointed under 5 restarts rather than resume with the other strain measure.
/// 7: the active control holds strain tracking's correction (`track_cycles`). 8: the loading
/// state holds what a job's shared stages sent (`execute/shared.rs`). Also part of the key of
/// stored shared stages, whose state is a checkpoint's.
pub const VERSION: u32 = 8;
/// How many checkpoints per job are kept (the newest).
pub const KEEP: usize = 3;

#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("checkpoint I/O at {}: {}", .0.display(), .1)]
    Io(PathBuf, io::Error),
    #[error("checkpoint {}: {}", .0.display(), .1)]
    Invalid(PathBuf, String),
    #[error("{0}: refusing to use it as a folder name")]
    BadJobId(String),
}

/// Where a checkpoint was written.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckpointMeta {
    pub job: String,
    pub cycle: u64,
    pub path: PathBuf,
    pub crc: u32,
    pub bytes: u64,
}

/// The checkpoint directory of a database (`<DB>.d/checkpoints`).
#[derive(Debug, Clone)]
pub struct CheckpointDir {
    root: PathBuf,
}

fn io_err(p: &Path) -> impl FnOnce(io::Error) -> CheckpointError + '_ {
    move |e| CheckpointError::Io(p.to_path_buf(), e)
}

impl CheckpointDir {
    pub fn new(root: impl Into<PathBuf>) -> Self {
        CheckpointDir { root: root.into() }
    }

    /// `<root>/<job>`, for a valid job id only ([`crate::spec::check_job_id`]).
    pub fn job_dir(&self, job: &str) -> Result<PathBuf, CheckpointError> {
        crate::spec::check_job_id(job).map_err(CheckpointError::BadJobId)?;
        Ok(self.root.join(job))
    }

    /// The file of the checkpoint of `job` at `cycle`.
    pub fn path(&self, job: &str, cycle: u64) -> Result<PathBuf, CheckpointError> {
        Ok(self.job_dir(job)?.join(format!("{cycle:012}.ckpt")))
    }

    /// Encode the file image of a checkpoint.
    pub fn encode(job: &str, cycle: u64, payload: &[u8]) -> Vec<u8> {
        let mut b = Vec::with_capacity(payload.len() + 64);
        b.extend_from_slice(MAGIC);
        b.extend_from_slice(&VERSION.to_le_bytes());
        b.extend_from_slice(&(job.len() as u16).to_le_bytes());
        b.extend_from_slice(job.as_bytes());
        b.extend_from_slice(&cycle.to_le_bytes());
        b.extend_from_slice(&(payload.len() as u64).to_le_bytes());
        b.extend_from_slice(payload);
        let crc = crc32fast::hash(&b);
        b.extend_from_slice(&crc.to_le_bytes());
        b
    }

    /// Decode and verify a file image; returns (job, cycle, payload).
    pub fn decode(b: &[u8]) -> Result<(String, u64, Vec<u8>), String> {
        let n = b.len();
        if n < 8 + 4 + 2 + 8 + 8 + 4 {
            return Err("truncated header".into());
        }
        if &b[..8] != MAGIC {
            return Err("bad magic".into());
        }
        let (body, crc) = b.split_at(n - 4);
        let crc = u32::from_le_bytes([crc[0], crc[1], crc[2], crc[3]]);
        if crc32fast::hash(body) != crc {
            return Err("checksum mismatch (corrupt or truncated)".into());
        }
        let ver = u32::from_le_bytes(body[8..12].try_into().map_err(|_| "header")?);
        if ver != VERSION {
            return Err(format!("unsupported version {ver}"));
        }
        let jl = u16::from_le_bytes(body[12..14].try_into().map_err(|_| "header")?) as usize;
        let rest = &body[14..];
        if rest.len() < jl + 16 {
            return Err("truncated header".into());
        }
        let job = String::from_utf8(rest[..jl].to_vec()).map_err(|_| "job id not UTF-8")?;
        let cycle = u64::from_le_bytes(rest[jl..jl + 8].try_into().map_err(|_| "header")?);
        let len = u64::from_le_bytes(rest[jl + 8..jl + 16].try_into().map_err(|_| "header")?) as usize;
        let payload = &rest[jl + 16..];
        if payload.len() != len {
            return Err(format!("payload length {} ≠ header {len}", payload.len()));
        }
        Ok((job, cycle, payload.to_vec()))
    }

    /// Write a checkpoint atomically and prune all but the newest [`KEEP`].
    pub fn write(&self, job: &str, cycle: u64, payload: &[u8]) -> Result<CheckpointMeta, CheckpointError> {
        let dir = self.job_dir(job)?;
        fs::create_dir_all(&dir).map_err(io_err(&dir))?;
        let path = self.path(job, cycle)?;
        let image = Self::encode(job, cycle, payload);
        crate::atomic_file::write_atomic(&path, &image).map_err(io_err(&path))?;
        let crc = u32::from_le_bytes(image[image.len() - 4..].try_into().unwrap_or([0; 4]));
        self.prune(job)?;
        Ok(CheckpointMeta { job: job.to_string(), cycle, path, crc, bytes: image.len() as u64 })
    }

    /// Checkpoint files of a job, newest (highest cycle) first.
    pub fn list(&self, job: &str) -> Vec<(u64, PathBuf)> {
        let Ok(dir) = self.job_dir(job) else { return Vec::new() };
        let mut v: Vec<(u64, PathBuf)> = fs::read_dir(dir)
            .into_iter()
            .flatten()
            .flatten()
            .filter_map(|e| {
                let p = e.path();
                let name = p.file_name()?.to_str()?.to_string();
                let cyc = name.strip_suffix(".ckpt")?.parse::<u64>().ok()?;
                Some((cyc, p))
            })
            .collect();
        v.sort_by_key(|x| std::cmp::Reverse(x.0));
        v
    }

    fn prune(&self, job: &str) -> Result<(), CheckpointError> {
        for (_, p) in self.list(job).into_iter().skip(KEEP) {
            fs::remove_file(&p).map_err(io_err(&p))?;
        }
        Ok(())
    }

    /// Read and verify the checkpoint of `job` at `cycle`: its payload and the file's CRC.
    pub fn load(&self, job: &str, cycle: u64) -> Result<(Vec<u8>, u32), CheckpointError> {
        let p = self.path(job, cycle)?;
        let b = fs::read(&p).map_err(io_err(&p))?;
        let (j, c, payload) = Self::decode(&b).map_err(|e| CheckpointError::Invalid(p.clone(), e))?;
        if j != job || c != cycle {
            return Err(CheckpointError::Invalid(p, format!("it is for job {j} at cycle {c}")));
        }
        let crc = u32::from_le_bytes(b[b.len() - 4..].try_into().unwrap_or([0; 4]));
        Ok((payload, crc))
    }

    /// Delete the checkpoint files of `job` after `cycle` (all with `None`): an attempt that
    /// resumes from `cycle` cannot use them, and they would crowd out the older ones kept.
    pub fn remove_after(&self, job: &str, cycle: Option<u64>) {
        for (c, p) in self.list(job) {
            if cycle.is_none_or(|k| c > k) {
                let _ = fs::remove_file(p);
            }
        }
    }

    /// The newest checkpoint that verifies: (cycle, payload). Invalid ones are skipped with a
    /// warning (logged) and left in place for inspection.
    pub fn load_newest_valid(&self, job: &str) -> Option<(u64, Vec<u8>)> {
        for (cyc, p) in self.list(job) {
            match fs::read(&p).map_err(|e| e.to_string()).and_then(|b| Self::decode(&b)) {
                Ok((j, c, payload)) if j == job && c == cyc => return Some((c, payload)),
                Ok((j, c, _)) => {
                    tracing::warn!("checkpoint {} is for job {j} cycle {c}: skipped", p.display())
                }
                Err(e) => tracing::warn!("checkpoint {} is invalid ({e}): using an older one", p.display()),
            }
        }
        None
    }

    /// Delete every checkpoint of a job (after it is done, or to restart it from scratch).
    pub fn remove_job(&self, job: &str) {
        if let Ok(dir) = self.job_dir(job) {
            let _ = fs::remove_dir_all(dir);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_keep_three() {
        let d = tempfile::tempdir().unwrap();
        let c = CheckpointDir::new(d.path());
        for cyc in [10u64, 20, 30, 40, 50] {
            c.write("0000000000a1", cyc, &cyc.to_le_bytes()).unwrap();
        }
        let l = c.list("0000000000a1");
        assert_eq!(l.iter().map(|x| x.0).collect::<Vec<_>>(), vec![50, 40, 30]);
        assert_eq!(c.load_newest_valid("0000000000a1"), Some((50, 50u64.to_le_bytes().to_vec())));
        assert_eq!(c.load_newest_valid("00000000000c"), None);
    }

    #[test]
    fn truncated_newest_falls_back() {
        let d = tempfile::tempdir().unwrap();
        let c = CheckpointDir::new(d.path());
        c.write("00000000000b", 100, b"state-100").unwrap();
        let m = c.write("00000000000b", 200, b"state-200").unwrap();
        let b = fs::read(&m.path).unwrap();
        fs::write(&m.path, &b[..b.len() - 7]).unwrap();
        assert_eq!(c.load_newest_valid("00000000000b"), Some((100, b"state-100".to_vec())));
    }

    #[test]
    fn bit_flip_detected() {
        let d = tempfile::tempdir().unwrap();
        let c = CheckpointDir::new(d.path());
        c.write("00000000000b", 1, b"first").unwrap();
        let m = c.write("00000000000b", 2, b"second-state").unwrap();
        let mut b = fs::read(&m.path).unwrap();
        let k = b.len() - 8;
        b[k] ^= 0x10;
        fs::write(&m.path, &b).unwrap();
        assert!(CheckpointDir::decode(&b).is_err());
        assert_eq!(c.load_newest_valid("00000000000b"), Some((1, b"first".to_vec())));
        // A flipped header bit (the cycle) is caught too.
        let mut b2 = CheckpointDir::encode("j", 7, b"x");
        b2[20] ^= 1;
        assert!(CheckpointDir::decode(&b2).is_err());
    }
}
