//! Per-job logs: everything an executor traces on its thread goes to `<DB>.d/logs/<job>.log`.

use std::path::Path;
use std::sync::Mutex;

/// Run `f` with its `tracing` output appended to the job's log file (or, if the file cannot
/// be opened, wherever the process's subscriber sends it).
pub(crate) fn with_job_log<T>(dir: &Path, job: &str, f: impl FnOnce() -> T) -> T {
    let _ = std::fs::create_dir_all(dir);
    match std::fs::OpenOptions::new().create(true).append(true).open(dir.join(format!("{job}.log"))) {
        Ok(file) => {
            let sub = tracing_subscriber::fmt()
                .with_writer(Mutex::new(file))
                .with_ansi(false)
                .with_max_level(tracing::Level::DEBUG)
                .finish();
            tracing::subscriber::with_default(sub, f)
        }
        Err(_) => f(),
    }
}
