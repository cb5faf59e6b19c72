//! Per-job logs: everything an executor traces on its thread goes to `<DB>.d/logs/<job>.log`,
//! and what the runner decides about an attempt (which checkpoint it resumed from and why)
//! is written there too, and to stderr.

use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// The log file of a job; `None` for an id that is not one (it never becomes a path).
fn log_path(dir: &Path, job: &str) -> Option<PathBuf> {
    crate::spec::check_job_id(job).ok().map(|_| dir.join(format!("{job}.log")))
}

/// Run `f` with its `tracing` output appended to the job's log file (or, if the file cannot
/// be opened, wherever the process's subscriber sends it).
pub(crate) fn with_job_log<T>(dir: &Path, job: &str, f: impl FnOnce() -> T) -> T {
    let _ = std::fs::create_dir_all(dir);
    match log_path(dir, job).and_then(|p| std::fs::OpenOptions::new().create(true).append(true).open(p).ok()) {
        Some(file) => {
            let sub = tracing_subscriber::fmt()
                .with_writer(Mutex::new(file))
                .with_ansi(false)
                .with_max_level(tracing::Level::DEBUG)
                .finish();
            tracing::subscriber::with_default(sub, f)
        }
        None => f(),
    }
}

/// A warning about `job` from the runner itself: on stderr (the process's subscriber) and in
/// the job's log.
pub(super) fn warn(dir: &Path, job: &str, msg: &str) {
    tracing::warn!("job {job}: {msg}");
    with_job_log(dir, job, || tracing::warn!("{msg}"));
}

#[cfg(test)]
mod tests {
    #[test]
    fn log_paths_only_for_job_ids() {
        let d = std::path::Path::new("/tmp/logs");
        assert_eq!(super::log_path(d, "0123456789ab"), Some(d.join("0123456789ab.log")));
        assert_eq!(super::log_path(d, "../../etc/x"), None);
    }
}
