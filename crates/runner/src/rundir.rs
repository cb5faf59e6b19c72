//! The run directory of a campaign on a cluster: everything a compute-node worker reads and
//! writes, on the shared filesystem, so that no worker ever opens the SQLite database.
//!
//! ```text
//! <run>/jobs/<job>/spec.json          the JobSpec, written at submit (the worker's only input)
//! <run>/jobs/<job>/claim.json         the submission's claim: epoch, checkpoints it may resume
//! <run>/jobs/<job>/attempts/<n>       one file per worker start, created exclusively
//! <run>/jobs/<job>/results/<n>-<s>.seg result segments of attempt n, in order s (segment.rs)
//! <run>/jobs/<job>/progress.json      cycle / total of the running attempt (rewritten)
//! <run>/checkpoints/<job>/<cycle>.ckpt checkpoints (checkpoint.rs)
//! <run>/samples/<key>.sample          prepared samples, shared by the jobs of the run
//! <run>/logs/<job>.log                the job's log (as `<DB>.d/logs` for local runs)
//! <run>/slurm/*.sh, *.out             the sbatch scripts submitted and Slurm's output
//! ```
//! Every file is written whole with [`crate::atomic_file::write_atomic`].

use std::io;
use std::path::{Path, PathBuf};

use crate::checkpoint::CheckpointDir;
use crate::spec::JobSpec;

/// What a submission hands a job's task besides its spec (`claim.json`, written before sbatch).
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Claim {
    /// The job's epoch after the submission reserved it: every result segment of the task
    /// carries it, and ingestion refuses segments of another epoch.
    pub epoch: i64,
    /// (cycle, CRC) of the checkpoints the database trusts (recorded, with their extract
    /// rows): with those the task's own segments record, the only ones it may resume from. A
    /// checkpoint file written by a task whose results were refused is never resumed from (its
    /// rows are not in the database).
    pub checkpoints: Vec<(u64, u32)>,
}

/// Paths inside a run directory (absolute once [`RunDir::new`] made them so).
#[derive(Debug, Clone, PartialEq)]
pub struct RunDir {
    root: PathBuf,
}

/// A job id is a file name here: refuse anything that could leave the directory.
pub fn check_job_id(job: &str) -> Result<(), String> {
    crate::spec::check_job_id(job)
}

impl RunDir {
    /// `root` made absolute against the current directory (the paths end up in sbatch scripts
    /// that run elsewhere).
    pub fn new(root: impl AsRef<Path>) -> io::Result<RunDir> {
        let root = root.as_ref();
        let root = if root.is_absolute() { root.to_path_buf() } else { std::env::current_dir()?.join(root) };
        Ok(RunDir { root })
    }

    pub fn root(&self) -> &Path {
        &self.root
    }
    pub fn job_dir(&self, job: &str) -> PathBuf {
        self.root.join("jobs").join(job)
    }
    pub fn spec(&self, job: &str) -> PathBuf {
        self.job_dir(job).join("spec.json")
    }
    pub fn claim(&self, job: &str) -> PathBuf {
        self.job_dir(job).join("claim.json")
    }
    pub fn attempts(&self, job: &str) -> PathBuf {
        self.job_dir(job).join("attempts")
    }
    pub fn results(&self, job: &str) -> PathBuf {
        self.job_dir(job).join("results")
    }
    pub fn progress(&self, job: &str) -> PathBuf {
        self.job_dir(job).join("progress.json")
    }
    pub fn checkpoints(&self) -> CheckpointDir {
        CheckpointDir::new(self.root.join("checkpoints"))
    }
    pub fn sample(&self, key: &str) -> PathBuf {
        // Sample keys are ours (spec hash + μ + format); keep them file-name safe anyway.
        let safe: String = key.chars().map(|c| if c.is_ascii_alphanumeric() || "-_.".contains(c) { c } else { '_' }).collect();
        self.root.join("samples").join(format!("{safe}.sample"))
    }
    pub fn logs(&self) -> PathBuf {
        self.root.join("logs")
    }
    pub fn slurm(&self) -> PathBuf {
        self.root.join("slurm")
    }

    /// Write a job's spec (at submit). Rewriting the same spec is harmless.
    pub fn write_spec(&self, spec: &JobSpec) -> io::Result<()> {
        check_job_id(&spec.id).map_err(io::Error::other)?;
        let json = serde_json::to_vec_pretty(spec).map_err(io::Error::other)?;
        crate::atomic_file::write_atomic(&self.spec(&spec.id), &json)
    }

    /// Read a job's spec, checking it is the job asked for.
    pub fn read_spec(&self, job: &str) -> Result<JobSpec, String> {
        check_job_id(job)?;
        let p = self.spec(job);
        let b = std::fs::read(&p).map_err(|e| format!("reading the job spec {}: {e}", p.display()))?;
        let s: JobSpec = serde_json::from_slice(&b).map_err(|e| format!("job spec {}: {e}", p.display()))?;
        if s.id != job {
            return Err(format!("job spec {} is for job {}, not {job}", p.display(), s.id));
        }
        Ok(s)
    }

    /// Write a job's claim (at submit, before sbatch).
    pub fn write_claim(&self, job: &str, claim: &Claim) -> io::Result<()> {
        check_job_id(job).map_err(io::Error::other)?;
        let json = serde_json::to_vec(claim).map_err(io::Error::other)?;
        crate::atomic_file::write_atomic(&self.claim(job), &json)
    }

    /// Read a job's claim.
    pub fn read_claim(&self, job: &str) -> Result<Claim, String> {
        check_job_id(job)?;
        let p = self.claim(job);
        let b = std::fs::read(&p).map_err(|e| format!("reading the job's claim {} (written by disco submit): {e}", p.display()))?;
        serde_json::from_slice(&b).map_err(|e| format!("job claim {}: {e}", p.display()))
    }

    /// Claim the next attempt number of a job: the first `attempts/<n>` that did not exist
    /// (created with O_EXCL, so two starts can never get the same number). `note` is stored in
    /// it (host, pid, Slurm ids) for people reading the directory.
    pub fn claim_attempt(&self, job: &str, note: &str) -> io::Result<u32> {
        let dir = self.attempts(job);
        std::fs::create_dir_all(&dir)?;
        let mut n = self.attempt_numbers(job).into_iter().max().unwrap_or(0) + 1;
        loop {
            match std::fs::OpenOptions::new().write(true).create_new(true).open(dir.join(format!("{n:04}"))) {
                Ok(mut f) => {
                    use std::io::Write;
                    f.write_all(note.as_bytes())?;
                    f.sync_all()?;
                    return Ok(n);
                }
                Err(e) if e.kind() == io::ErrorKind::AlreadyExists => n += 1,
                Err(e) => return Err(e),
            }
        }
    }

    fn attempt_numbers(&self, job: &str) -> Vec<u32> {
        std::fs::read_dir(self.attempts(job))
            .into_iter()
            .flatten()
            .flatten()
            .filter_map(|e| e.file_name().to_str()?.parse::<u32>().ok())
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn attempts_are_numbered_exclusively() {
        let d = tempfile::tempdir().unwrap();
        let r = RunDir::new(d.path()).unwrap();
        assert_eq!(r.claim_attempt("j1", "a").unwrap(), 1);
        assert_eq!(r.claim_attempt("j1", "b").unwrap(), 2);
        assert_eq!(r.claim_attempt("j2", "c").unwrap(), 1);
        assert_eq!(std::fs::read_to_string(r.attempts("j1").join("0002")).unwrap(), "b");
    }

    #[test]
    fn job_ids_cannot_escape() {
        for bad in ["", "../x", "a/b", "a b", ".."] {
            assert!(check_job_id(bad).is_err(), "{bad:?}");
        }
        assert!(check_job_id("0123abcdef45").is_ok());
        let d = tempfile::tempdir().unwrap();
        let r = RunDir::new(d.path()).unwrap();
        assert!(r.read_spec("../../etc").is_err());
    }
}
