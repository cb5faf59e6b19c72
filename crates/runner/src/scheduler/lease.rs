//! Leases: the ticker that renews our lease and publishes the job's progress, and how other
//! owners' leases are judged — an owner whose lock file shows it gone is released at once
//! ([`crate::owner`]); one that is alive but silent (suspended, hung, its clock jumped) is
//! taken over once its heartbeat has not moved for a whole lease on *our* monotonic clock
//! ([`Observer`]). Wall clocks of two processes are never compared.

use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use indicatif::ProgressBar;
use sqlx::SqlitePool;

use super::sink::JobState;
use crate::owner::{self, Liveness};
use crate::queue::{self, Lease};
use crate::store::{StoreError, Writer};

/// Release the jobs of owners whose lock file shows they are gone (killed -9, crashed): a
/// re-run after a crash resumes at once instead of waiting out the lease, and jobs reserved by
/// a submission that died before sbatch answered can be run or submitted again.
pub(crate) async fn reap_dead_owners(writer: &Writer, read: &SqlitePool, me: &str, owners_dir: &Path) -> Result<(), StoreError> {
    let owners = queue::lease_owners(read).await?;
    let dead: Vec<String> = owners
        .into_iter()
        .filter(|o| o != me && owner::liveness(owners_dir, o, true) == Liveness::Gone)
        .collect();
    if !dead.is_empty() {
        tracing::warn!("taking over the jobs of processes that ended without finishing them: {}", dead.join(", "));
        writer.expire_leases(dead).await?;
    }
    Ok(())
}

/// How long we have seen each running job's heartbeat counter unchanged.
#[derive(Debug, Default)]
pub(super) struct Observer {
    seen: HashMap<String, (i64, Instant)>,
}

impl Observer {
    /// Update with the current (job, beat) pairs; return those unchanged for `lease`.
    pub(super) fn stale(&mut self, beats: Vec<(String, i64)>, lease: Duration) -> Vec<(String, i64)> {
        let now = Instant::now();
        let mut next = HashMap::with_capacity(beats.len());
        let mut stale = Vec::new();
        for (job, beat) in beats {
            let since = match self.seen.get(&job) {
                Some(&(b, t)) if b == beat => t,
                _ => now,
            };
            if now.duration_since(since) >= lease {
                stale.push((job.clone(), beat));
            }
            next.insert(job, (beat, since));
        }
        self.seen = next;
        stale
    }
}

/// What the ticker of one running job needs.
pub(super) struct Ticker {
    pub writer: Writer,
    pub lease: Lease,
    pub lease_len: Duration,
    pub heartbeat: Duration,
    /// The pool was asked to stop.
    pub global_stop: Arc<AtomicBool>,
    pub state: Arc<JobState>,
    pub bar: Option<ProgressBar>,
    /// Set when the attempt is over: the ticker ends.
    pub done: Arc<AtomicBool>,
}

impl Ticker {
    /// Every 100 ms: pass a stop request on, move the job's bar; at once when the phase
    /// changed and at least every `heartbeat`: renew the lease with the job's progress. The job
    /// is stopped when renewal fails (it was cancelled, or taken over), and when no renewal
    /// got through for a whole lease (by the monotonic clock: others may have taken it).
    pub(super) fn spawn(self) -> tokio::task::JoinHandle<()> {
        tokio::spawn(async move {
            let t = self;
            let mut last_beat = Instant::now() - t.heartbeat;
            let mut last_ok = Instant::now();
            let mut stopping = false;
            let lease_ms = t.lease_len.as_millis() as i64;
            while !t.done.load(Ordering::SeqCst) {
                tokio::time::sleep(Duration::from_millis(100)).await;
                if t.global_stop.load(Ordering::SeqCst) {
                    t.state.stop.store(true, Ordering::SeqCst);
                }
                let p = t.state.progress();
                if let Some(b) = &t.bar {
                    if let Some(total) = p.cycles_total {
                        b.set_length(total);
                    }
                    b.set_position(p.cycle);
                    b.set_message(format!("{} {}", p.phase.map_or("starting", |p| p.as_str()), p.stage));
                }
                let now_stopping = t.state.stop.load(Ordering::SeqCst);
                let changed = t.state.changed.swap(false, Ordering::SeqCst) || now_stopping != stopping;
                stopping = now_stopping;
                if changed || last_beat.elapsed() >= t.heartbeat {
                    last_beat = Instant::now();
                    match t.writer.heartbeat(&t.lease, p, lease_ms).await {
                        Ok(true) => last_ok = Instant::now(),
                        Ok(false) => {
                            tracing::warn!(job = %t.lease.job, "the job was cancelled or taken over by another process: stopping it");
                            t.state.stop.store(true, Ordering::SeqCst);
                        }
                        Err(e) => {
                            tracing::warn!(job = %t.lease.job, "heartbeat failed: {e}");
                            if last_ok.elapsed() >= t.lease_len && !t.state.stop.swap(true, Ordering::SeqCst) {
                                tracing::warn!(
                                    job = %t.lease.job,
                                    "no heartbeat got through for {:.0} s: stopping the job (another process may take it over)",
                                    t.lease_len.as_secs_f64()
                                );
                            }
                        }
                    }
                }
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_heartbeat_is_stale_only_after_a_whole_lease_unchanged() {
        let mut o = Observer::default();
        let lease = Duration::from_millis(60);
        assert!(o.stale(vec![("a".into(), 1), ("b".into(), 7)], lease).is_empty());
        std::thread::sleep(Duration::from_millis(70));
        // `a` moved (its owner beats), `b` did not.
        assert_eq!(o.stale(vec![("a".into(), 2), ("b".into(), 7)], lease), vec![("b".to_string(), 7)]);
        std::thread::sleep(Duration::from_millis(70));
        assert_eq!(o.stale(vec![("a".into(), 2)], lease), vec![("a".to_string(), 2)]);
        assert!(o.stale(vec![("b".into(), 7)], lease).is_empty(), "forgotten jobs start over");
    }
}
