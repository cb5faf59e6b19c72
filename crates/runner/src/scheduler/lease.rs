//! Leases: who owns a running job, the ticker that renews the lease (and publishes the job's
//! progress), and taking over the jobs of processes of this host that died.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use indicatif::ProgressBar;
use sqlx::SqlitePool;

use super::sink::JobState;
use crate::queue;
use crate::store::{self, StoreError, Writer};

fn hostname() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname").unwrap_or_default().trim().to_string()
}

/// Identity of this process as a lease owner: `host:pid:nonce`.
pub fn owner_id() -> String {
    let host = hostname();
    let nonce = store::now_ms() as u64 ^ ((std::process::id() as u64) << 32);
    format!("{}:{}:{:x}", host.trim(), std::process::id(), crate::identity::fnv1a64(&nonce.to_le_bytes()) & 0xffff_ffff)
}

/// Leases held by processes of this host that no longer exist (killed -9, crashed) are
/// expired at once instead of waiting out the lease: a re-run after a crash resumes
/// immediately. A reused pid only means we wait for the lease as usual.
pub(super) async fn reap_dead_owners(writer: &Writer, read: &SqlitePool, me: &str) -> Result<(), StoreError> {
    let owners = queue::lease_owners(read).await?;
    let host = hostname();
    let dead: Vec<String> = owners
        .into_iter()
        .filter(|o| {
            let mut it = o.split(':');
            let (h, pid) = (it.next().unwrap_or(""), it.next().and_then(|p| p.parse::<u32>().ok()));
            h == host && !host.is_empty() && o != me
                && pid.is_some_and(|p| p != std::process::id() && !std::path::Path::new(&format!("/proc/{p}")).exists())
        })
        .collect();
    if !dead.is_empty() {
        tracing::warn!(?dead, "taking over jobs of dead processes");
        writer.expire_leases(dead).await?;
    }
    Ok(())
}

/// What the ticker of one running job needs.
pub(super) struct Ticker {
    pub writer: Writer,
    pub owner: String,
    pub job: String,
    pub lease_ms: i64,
    pub heartbeat: Duration,
    /// The pool was asked to stop.
    pub global_stop: Arc<AtomicBool>,
    pub state: Arc<JobState>,
    pub bar: Option<ProgressBar>,
    /// Set when the attempt is over: the ticker ends.
    pub done: Arc<AtomicBool>,
}

impl Ticker {
    /// Every 100 ms: pass a stop request on, move the job's bar; every `heartbeat`: renew the
    /// lease with the job's progress, and stop the job when renewal fails (it was cancelled,
    /// or our lease expired and another process took it).
    pub(super) fn spawn(self) -> tokio::task::JoinHandle<()> {
        tokio::spawn(async move {
            let t = self;
            // First heartbeat after 1 s so `status` shows progress early, then every `heartbeat`.
            let mut last_hb = Instant::now() - t.heartbeat + t.heartbeat.min(Duration::from_secs(1));
            while !t.done.load(Ordering::SeqCst) {
                tokio::time::sleep(Duration::from_millis(100)).await;
                if t.global_stop.load(Ordering::SeqCst) {
                    t.state.stop.store(true, Ordering::SeqCst);
                }
                if let Some(b) = &t.bar {
                    let total = t.state.total.load(Ordering::Relaxed);
                    if total > 0 {
                        b.set_length(total);
                    }
                    b.set_position(t.state.cycle.load(Ordering::Relaxed));
                }
                if last_hb.elapsed() >= t.heartbeat {
                    last_hb = Instant::now();
                    let total = t.state.total.load(Ordering::Relaxed);
                    let cycle = t.state.cycle.load(Ordering::Relaxed);
                    let r = t.writer.heartbeat(&t.job, &t.owner, cycle, (total > 0).then_some(total), t.lease_ms).await;
                    if !matches!(r, Ok(true)) {
                        tracing::warn!(job = %t.job, "lease lost or job cancelled: stopping it");
                        t.state.stop.store(true, Ordering::SeqCst);
                    }
                }
            }
        })
    }
}
