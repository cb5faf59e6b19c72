//! The worker pool: claims jobs, runs the executor on blocking threads, keeps leases alive,
//! stops gracefully, shows progress.
//!
//! Per job: claim (lease) → load newest valid checkpoint → trim extracts after it → run the
//! executor on a blocking thread with a [`JobSink`] → commit the outcome guarded by the
//! lease. A ticker task per job renews the lease every `heartbeat` and publishes progress;
//! when renewal fails (the job was cancelled, or our lease expired and someone else took the
//! job) the executor is told to stop.

use std::collections::HashMap;
use std::io::IsTerminal;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use indicatif::{MultiProgress, ProgressBar, ProgressStyle};
use sqlx::SqlitePool;

use crate::checkpoint::CheckpointDir;
use crate::executor::{Executor, JobError, JobSink};
use crate::results::{Extract, Histogram, StageEvent};
use crate::spec::JobSpec;
use crate::store::{self, Op, Outcome, Reply, Store, StoreError, Writer};

/// How the pool decides it is finished.
#[derive(Debug, Clone)]
pub enum Mode {
    /// `disco run`: until no job in scope is queued, interrupted or running.
    UntilDone,
    /// `disco daemon`: until stopped, polling for new jobs.
    Daemon { poll: Duration },
}

#[derive(Debug, Clone)]
pub struct RunConfig {
    pub workers: usize,
    /// Checkpoint at least this often (wall clock).
    pub checkpoint_secs: f64,
    /// Also checkpoint every this many cycles, if set.
    pub checkpoint_every: Option<u64>,
    /// A running job whose lease is not renewed for this long is taken up by others.
    pub lease: Duration,
    pub heartbeat: Duration,
    /// Only claim jobs of this campaign.
    pub campaign: Option<String>,
    pub mode: Mode,
    /// Draw progress bars (only sensible when stderr is a terminal).
    pub progress: bool,
    /// Set to stop: running jobs checkpoint and become `interrupted`.
    pub stop: Arc<AtomicBool>,
}

impl Default for RunConfig {
    fn default() -> Self {
        RunConfig {
            workers: std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1),
            checkpoint_secs: 60.0,
            checkpoint_every: None,
            lease: Duration::from_secs(30),
            heartbeat: Duration::from_secs(5),
            campaign: None,
            mode: Mode::UntilDone,
            progress: std::io::stderr().is_terminal(),
            stop: Arc::new(AtomicBool::new(false)),
        }
    }
}

/// What happened to the attempts this pool ran.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RunReport {
    pub done: usize,
    pub failed: usize,
    pub retried: usize,
    pub interrupted: usize,
    /// Lease lost or cancelled while running: nothing was committed by us.
    pub lost: usize,
}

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
async fn reap_dead_owners(sh: &Shared) -> Result<(), StoreError> {
    let owners: Vec<String> =
        sqlx::query_scalar("SELECT DISTINCT lease_owner FROM jobs WHERE status = 'running' AND lease_owner IS NOT NULL")
            .fetch_all(&sh.read)
            .await?;
    let host = hostname();
    let dead: Vec<String> = owners
        .into_iter()
        .filter(|o| {
            let mut it = o.split(':');
            let (h, pid) = (it.next().unwrap_or(""), it.next().and_then(|p| p.parse::<u32>().ok()));
            h == host && !host.is_empty() && *o != sh.owner
                && pid.is_some_and(|p| p != std::process::id() && !std::path::Path::new(&format!("/proc/{p}")).exists())
        })
        .collect();
    if !dead.is_empty() {
        tracing::warn!(?dead, "taking over jobs of dead processes");
        sh.writer.call(Op::ExpireLeases { owners: dead }).await?;
    }
    Ok(())
}

/// Stop `stop` on the first SIGINT/SIGTERM; exit(130) on the second.
pub fn spawn_signal_handler(stop: Arc<AtomicBool>) {
    tokio::spawn(async move {
        let mut n = 0;
        #[cfg(unix)]
        let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).ok();
        loop {
            #[cfg(unix)]
            {
                let t = async {
                    match term.as_mut() {
                        Some(t) => {
                            t.recv().await;
                        }
                        None => std::future::pending::<()>().await,
                    }
                };
                tokio::select! { _ = tokio::signal::ctrl_c() => {}, _ = t => {} }
            }
            #[cfg(not(unix))]
            let _ = tokio::signal::ctrl_c().await;
            n += 1;
            if n == 1 {
                eprintln!("stopping: running jobs checkpoint and become interrupted (signal again to abort)");
                stop.store(true, Ordering::SeqCst);
            } else {
                std::process::exit(130);
            }
        }
    });
}

struct Shared {
    exec: Arc<dyn Executor>,
    writer: Writer,
    read: SqlitePool,
    ckpts: CheckpointDir,
    logs: std::path::PathBuf,
    cfg: RunConfig,
    owner: String,
    report: Mutex<RunReport>,
    sample_locks: Arc<Mutex<HashMap<String, Arc<Mutex<()>>>>>,
    multi: Option<MultiProgress>,
    overall: Option<ProgressBar>,
}

/// Run the pool until its [`Mode`] says stop.
pub async fn run(store: &Store, exec: Arc<dyn Executor>, cfg: RunConfig) -> Result<RunReport, StoreError> {
    let (multi, overall) = if cfg.progress {
        let m = MultiProgress::new();
        let total = count_scope(&store.read, cfg.campaign.as_deref(), false).await?;
        let done = total - count_scope(&store.read, cfg.campaign.as_deref(), true).await?;
        let pb = m.add(ProgressBar::new(total as u64));
        pb.set_style(
            ProgressStyle::with_template("{prefix:>10} [{bar:30}] {pos}/{len} jobs  {elapsed_precise} eta {eta}")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        pb.set_prefix("campaign");
        pb.set_position(done as u64);
        (Some(m), Some(pb))
    } else {
        (None, None)
    };
    let sh = Arc::new(Shared {
        exec,
        writer: store.writer.clone(),
        read: store.read.clone(),
        ckpts: store.checkpoints(),
        logs: store.logs_dir(),
        owner: owner_id(),
        report: Mutex::new(RunReport::default()),
        sample_locks: Arc::new(Mutex::new(HashMap::new())),
        multi,
        overall,
        cfg,
    });
    reap_dead_owners(&sh).await?;
    let mut tasks = Vec::new();
    for w in 0..sh.cfg.workers.max(1) {
        let sh = sh.clone();
        tasks.push(tokio::spawn(async move { worker(sh, w).await }));
    }
    let mut first_err = None;
    for t in tasks {
        match t.await {
            Ok(Ok(())) => {}
            Ok(Err(e)) => {
                first_err.get_or_insert(e);
            }
            Err(e) => {
                first_err.get_or_insert(StoreError::Other(format!("worker panicked: {e}")));
            }
        }
    }
    if let Some(pb) = &sh.overall {
        pb.finish();
    }
    if let Some(e) = first_err {
        return Err(e);
    }
    let r = sh.report.lock().map(|r| r.clone()).unwrap_or_default();
    Ok(r)
}

/// Jobs in scope (`unfinished`: only queued/running/interrupted).
async fn count_scope(pool: &SqlitePool, campaign: Option<&str>, unfinished: bool) -> Result<i64, StoreError> {
    let st = if unfinished { " AND status IN ('queued','running','interrupted')" } else { "" };
    let sql = match campaign {
        Some(_) => format!("SELECT COUNT(*) FROM jobs WHERE id IN (SELECT job FROM campaign_jobs WHERE campaign = ?){st}"),
        None => format!("SELECT COUNT(*) FROM jobs WHERE 1{st}"),
    };
    let mut q = sqlx::query_scalar::<_, i64>(sqlx::AssertSqlSafe(sql));
    if let Some(c) = campaign {
        q = q.bind(c);
    }
    Ok(q.fetch_one(pool).await?)
}

async fn worker(sh: Arc<Shared>, _w: usize) -> Result<(), StoreError> {
    let lease_ms = sh.cfg.lease.as_millis() as i64;
    loop {
        if sh.cfg.stop.load(Ordering::SeqCst) {
            return Ok(());
        }
        let claimed = match sh
            .writer
            .call(Op::Claim { owner: sh.owner.clone(), lease_ms, campaign: sh.cfg.campaign.clone() })
            .await?
        {
            Reply::Claimed(c) => c,
            _ => None,
        };
        let Some(c) = claimed else {
            reap_dead_owners(&sh).await?;
            let poll = match &sh.cfg.mode {
                Mode::UntilDone => {
                    if count_scope(&sh.read, sh.cfg.campaign.as_deref(), true).await? == 0 {
                        return Ok(());
                    }
                    // Jobs running elsewhere (or in other workers): wait for them, and take
                    // them over if their owner dies.
                    Duration::from_millis(500)
                }
                Mode::Daemon { poll } => *poll,
            };
            sleep_or_stop(&sh.cfg.stop, poll).await;
            continue;
        };
        run_one(&sh, c).await?;
    }
}

async fn sleep_or_stop(stop: &AtomicBool, d: Duration) {
    let end = Instant::now() + d;
    while Instant::now() < end && !stop.load(Ordering::SeqCst) {
        tokio::time::sleep(Duration::from_millis(50).min(d)).await;
    }
}

/// Live state of one running job, shared by the sink (executor thread) and the ticker.
struct JobState {
    stop: AtomicBool,
    cycle: AtomicU64,
    total: AtomicU64,
    write_error: Mutex<Option<String>>,
}

async fn run_one(sh: &Arc<Shared>, c: store::Claimed) -> Result<(), StoreError> {
    let id = c.id.clone();
    let lease_ms = sh.cfg.lease.as_millis() as i64;
    let finish = |outcome: Outcome| {
        let sh = sh.clone();
        let id = id.clone();
        async move {
            let status = match sh.writer.call(Op::Finish { job: id.clone(), owner: sh.owner.clone(), outcome }).await? {
                Reply::Text(s) => s,
                _ => None,
            };
            let mut r = sh.report.lock().map_err(|_| StoreError::Other("poisoned".into()))?;
            match status.as_deref() {
                None => r.lost += 1,
                Some("done") => r.done += 1,
                Some("interrupted") => r.interrupted += 1,
                Some("queued") => r.retried += 1,
                Some(_) => r.failed += 1,
            }
            Ok::<Option<String>, StoreError>(status)
        }
    };
    let spec: JobSpec = match serde_json::from_str(&c.spec_json) {
        Ok(s) => s,
        Err(e) => {
            finish(Outcome::Failed { error: format!("stored job spec unreadable: {e}"), retry: false }).await?;
            return Ok(());
        }
    };
    // Newest valid checkpoint; extracts after it are from a lost future and are removed.
    let ck = sh.ckpts.clone();
    let jid = id.clone();
    let resume = tokio::task::spawn_blocking(move || ck.load_newest_valid(&jid)).await.ok().flatten();
    let resume_cycle = resume.as_ref().map(|r| r.0);
    sh.writer.call(Op::TrimAfter { job: id.clone(), cycle: resume_cycle }).await?;
    tracing::info!(job = %id, attempt = c.attempts, resume = ?resume_cycle, "starting job");

    let state = Arc::new(JobState {
        stop: AtomicBool::new(false),
        cycle: AtomicU64::new(resume_cycle.unwrap_or(0)),
        total: AtomicU64::new(0),
        write_error: Mutex::new(None),
    });
    let bar = sh.multi.as_ref().map(|m| {
        let pb = m.add(ProgressBar::new(1));
        pb.set_style(
            ProgressStyle::with_template("{prefix:>10} [{bar:30}] {pos}/{len} cycles {per_sec} eta {eta} {msg}")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        pb.set_prefix(spec.test.clone().unwrap_or_else(|| id.clone()));
        pb.set_message(spec.load_path.clone());
        pb
    });

    // Ticker: heartbeats + progress.
    let done_flag = Arc::new(AtomicBool::new(false));
    let ticker = {
        let sh = sh.clone();
        let state = state.clone();
        let id = id.clone();
        let bar = bar.clone();
        let done_flag = done_flag.clone();
        tokio::spawn(async move {
            // First heartbeat after 1 s so `status` shows progress early, then every `heartbeat`.
            let mut last_hb = Instant::now() - sh.cfg.heartbeat + sh.cfg.heartbeat.min(Duration::from_secs(1));
            while !done_flag.load(Ordering::SeqCst) {
                tokio::time::sleep(Duration::from_millis(100)).await;
                if sh.cfg.stop.load(Ordering::SeqCst) {
                    state.stop.store(true, Ordering::SeqCst);
                }
                if let Some(b) = &bar {
                    let t = state.total.load(Ordering::Relaxed);
                    if t > 0 {
                        b.set_length(t);
                    }
                    b.set_position(state.cycle.load(Ordering::Relaxed));
                }
                if last_hb.elapsed() >= sh.cfg.heartbeat {
                    last_hb = Instant::now();
                    let t = state.total.load(Ordering::Relaxed);
                    let r = sh
                        .writer
                        .call(Op::Heartbeat {
                            job: id.clone(),
                            owner: sh.owner.clone(),
                            cycle: state.cycle.load(Ordering::Relaxed),
                            cycles_total: (t > 0).then_some(t),
                            lease_ms,
                        })
                        .await;
                    if !matches!(r, Ok(Reply::Bool(true))) {
                        tracing::warn!(job = %id, "lease lost or job cancelled: stopping it");
                        state.stop.store(true, Ordering::SeqCst);
                    }
                }
            }
        })
    };

    let mut sink = Sink {
        job: id.clone(),
        writer: sh.writer.clone(),
        read: sh.read.clone(),
        ckpts: sh.ckpts.clone(),
        state: state.clone(),
        global_stop: sh.cfg.stop.clone(),
        checkpoint_secs: sh.cfg.checkpoint_secs,
        checkpoint_every: sh.cfg.checkpoint_every,
        last_ckpt: Instant::now(),
        last_ckpt_cycle: resume_cycle.unwrap_or(0),
        sample_locks: sh.sample_locks.clone(),
        rt: tokio::runtime::Handle::current(),
        sample_spec: serde_json::to_string(&spec.sample).unwrap_or_default(),
    };
    let exec = sh.exec.clone();
    let log_dir = sh.logs.clone();
    let spec2 = spec.clone();
    let payload = resume.map(|r| r.1);
    let res = tokio::task::spawn_blocking(move || {
        let _ = std::fs::create_dir_all(&log_dir);
        let log = std::fs::OpenOptions::new().create(true).append(true).open(log_dir.join(format!("{}.log", spec2.id)));
        let run = move || {
            std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| exec.execute(&spec2, payload, &mut sink)))
        };
        match log {
            Ok(f) => {
                let sub = tracing_subscriber::fmt()
                    .with_writer(Mutex::new(f))
                    .with_ansi(false)
                    .with_max_level(tracing::Level::DEBUG)
                    .finish();
                tracing::subscriber::with_default(sub, run)
            }
            Err(_) => run(),
        }
    })
    .await;
    done_flag.store(true, Ordering::SeqCst);
    let _ = ticker.await;
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let cycle = state.cycle.load(Ordering::SeqCst);
    let outcome = match res {
        Ok(Ok(Ok(summary))) => {
            // Everything the executor sent must be committed before we call it done.
            match sh.writer.call(Op::Flush { job: Some(id.clone()) }).await? {
                Reply::Text(Some(e)) => Outcome::Failed { error: format!("storing results failed: {e}"), retry: true },
                _ => Outcome::Done { summary, cycle },
            }
        }
        Ok(Ok(Err(JobError::Interrupted))) => Outcome::Interrupted { cycle },
        Ok(Ok(Err(JobError::Fatal(e)))) => Outcome::Failed { error: e, retry: false },
        Ok(Ok(Err(JobError::Retryable(e)))) => Outcome::Failed { error: e, retry: true },
        Ok(Err(panic)) => {
            let msg = panic
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_else(|| "unknown panic".into());
            Outcome::Failed { error: format!("executor panicked: {msg}"), retry: true }
        }
        Err(e) => Outcome::Failed { error: format!("executor thread failed: {e}"), retry: true },
    };
    if let Some(e) = state.write_error.lock().ok().and_then(|g| g.clone()) {
        tracing::warn!(job = %id, "a write failed during the job: {e}");
    }
    let status = finish(outcome).await?;
    let applied = status.is_some();
    let is_final = matches!(status.as_deref(), Some("done" | "failed"));
    if status.as_deref() == Some("done") {
        let ck = sh.ckpts.clone();
        let jid = id.clone();
        let _ = tokio::task::spawn_blocking(move || ck.remove_job(&jid)).await;
    }
    if is_final && let Some(pb) = &sh.overall {
        pb.inc(1);
    }
    tracing::info!(job = %id, applied, status = ?status, "job attempt ended");
    Ok(())
}

/// The [`JobSink`] given to executors.
struct Sink {
    job: String,
    writer: Writer,
    read: SqlitePool,
    ckpts: CheckpointDir,
    state: Arc<JobState>,
    global_stop: Arc<AtomicBool>,
    checkpoint_secs: f64,
    checkpoint_every: Option<u64>,
    last_ckpt: Instant,
    last_ckpt_cycle: u64,
    sample_locks: Arc<Mutex<HashMap<String, Arc<Mutex<()>>>>>,
    rt: tokio::runtime::Handle,
    /// The job's sample spec as JSON, stored beside a newly made sample for provenance.
    sample_spec: String,
}

impl Sink {
    fn note_error(&self, e: impl ToString) {
        if let Ok(mut g) = self.state.write_error.lock() {
            g.get_or_insert(e.to_string());
        }
    }
}

impl JobSink for Sink {
    fn extract(&mut self, e: Extract, h: Vec<Histogram>) {
        self.state.cycle.fetch_max(e.cycle, Ordering::Relaxed);
        if let Err(err) = self.writer.send_blocking(Op::Extract { job: self.job.clone(), e, h }) {
            self.note_error(err);
        }
    }

    fn checkpoint(&mut self, cycle: u64, state: Vec<u8>) -> Result<(), JobError> {
        // Ordering rule: extracts ≤ cycle are committed before the checkpoint exists.
        match self.writer.call_blocking(Op::Flush { job: Some(self.job.clone()) }) {
            Ok(Reply::Text(Some(e))) => return Err(JobError::Retryable(format!("storing extracts failed: {e}"))),
            Ok(_) => {}
            Err(e) => return Err(JobError::Retryable(e.to_string())),
        }
        let meta = self.ckpts.write(&self.job, cycle, &state).map_err(|e| JobError::Retryable(e.to_string()))?;
        if let Err(e) = self.writer.send_blocking(Op::Checkpoint { meta }) {
            self.note_error(e);
        }
        self.last_ckpt = Instant::now();
        self.last_ckpt_cycle = cycle;
        self.state.cycle.fetch_max(cycle, Ordering::Relaxed);
        tracing::debug!(cycle, bytes = state.len(), "checkpoint written");
        Ok(())
    }

    fn progress(&mut self, cycle: u64, cycles_total: u64) {
        self.state.cycle.store(cycle, Ordering::Relaxed);
        self.state.total.store(cycles_total, Ordering::Relaxed);
    }

    fn stage(&mut self, ev: StageEvent) {
        if let Err(e) = self.writer.send_blocking(Op::Stage { job: self.job.clone(), ev }) {
            self.note_error(e);
        }
    }

    fn should_stop(&self) -> bool {
        self.state.stop.load(Ordering::SeqCst) || self.global_stop.load(Ordering::SeqCst)
    }

    fn wants_checkpoint(&self, cycle: u64) -> bool {
        self.should_stop()
            || self.last_ckpt.elapsed().as_secs_f64() >= self.checkpoint_secs
            || self.checkpoint_every.is_some_and(|k| cycle >= self.last_ckpt_cycle + k)
    }

    fn sample(
        &mut self,
        key: &str,
        make: &mut dyn FnMut() -> Result<Vec<u8>, JobError>,
    ) -> Result<Vec<u8>, JobError> {
        let lock = {
            let mut m = self.sample_locks.lock().map_err(|_| JobError::Retryable("sample lock poisoned".into()))?;
            m.entry(key.to_string()).or_default().clone()
        };
        let _g = lock.lock().map_err(|_| JobError::Retryable("sample lock poisoned".into()))?;
        let got = self
            .rt
            .block_on(store::get_sample(&self.read, key))
            .map_err(|e| JobError::Retryable(e.to_string()))?;
        if let Some(b) = got {
            tracing::info!(key, "prepared sample reused");
            return Ok(b);
        }
        let data = make()?;
        self.writer
            .call_blocking(Op::PutSample { key: key.to_string(), spec: self.sample_spec.clone(), data: data.clone() })
            .map_err(|e| JobError::Retryable(e.to_string()))?;
        tracing::info!(key, "prepared sample stored");
        Ok(data)
    }
}
