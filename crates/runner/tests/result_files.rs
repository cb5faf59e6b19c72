//! Result files without Slurm: `disco worker`'s file-backed runs ingested into a database
//! equal a local run, bit for bit; each segment is ingested exactly once (also by two writers
//! racing); a damaged segment holds back its job's later results until it is readable; a lost
//! attempt's rows past its checkpoint are trimmed; a time-limit stop without progress fails.

mod common;

use std::path::Path;
use std::sync::Arc;
use std::time::Duration;

use common::{PrngExec, write_campaign};
use disco_runner::ingest::{SlurmOp, Submitted};
use disco_runner::rundir::RunDir;
use disco_runner::scheduler::{self, Mode, RunConfig};
use disco_runner::segment::{self, End, Record, Segment, StopReason};
use disco_runner::slurm::backend;
use disco_runner::store::Store;
use disco_runner::worker::{self, StopFlags, WorkerConfig, WorkerExit};
use disco_runner::{Campaign, Extract};

fn local_cfg() -> RunConfig {
    RunConfig {
        workers: 1,
        checkpoint_secs: 3600.0,
        checkpoint_every: Some(50),
        heartbeat: Duration::from_millis(200),
        campaign: Some("mech".into()),
        mode: Mode::UntilDone,
        progress: false,
        ..RunConfig::default()
    }
}

fn wcfg(run: &RunDir, job: &str) -> WorkerConfig {
    WorkerConfig { run: run.clone(), job: job.to_string(), checkpoint_secs: 0.005, slurm_task: None }
}

/// Submit the campaign into `db` and hand its jobs to a pretend array (no sbatch): what
/// `backend::submit` records, so that ingestion follows `run`.
async fn sent_to(db: &Path, c: &Campaign, run: &RunDir) -> Store {
    let store = Store::open(db).await.unwrap();
    store.submit(c).await.unwrap();
    let owner = "slurm-submit:test".to_string();
    store.writer.slurm(SlurmOp::Reserve { campaign: c.name.clone(), owner: owner.clone(), auto: None }).await.unwrap();
    let tasks = c
        .jobs
        .iter()
        .enumerate()
        .map(|(i, j)| Submitted { job: j.id.clone(), run_dir: run.root().display().to_string(), array_job: 424242, task: i as u32 })
        .collect();
    store.writer.slurm(SlurmOp::Submitted { reserved_by: owner, tasks }).await.unwrap();
    for j in &c.jobs {
        let spec: String = sqlx::query_scalar("SELECT spec FROM jobs WHERE id = ?").bind(&j.id).fetch_one(&store.read).await.unwrap();
        std::fs::create_dir_all(run.job_dir(&j.id)).unwrap();
        std::fs::write(run.spec(&j.id), spec).unwrap();
        let epoch: i64 = sqlx::query_scalar("SELECT epoch FROM jobs WHERE id = ?").bind(&j.id).fetch_one(&store.read).await.unwrap();
        backend::write_claim(&store.read, run, &j.id, epoch).await.unwrap();
    }
    store
}

async fn dump(store: &Store, sql: &str) -> Vec<String> {
    let rows: Vec<(String,)> = sqlx::query_as(sqlx::AssertSqlSafe(format!("SELECT CAST(({sql}) AS TEXT)"))).fetch_all(&store.read).await.unwrap();
    rows.into_iter().map(|r| r.0).collect()
}

/// Every result row of the database as text (JSON of each row), for exact comparison.
async fn results(store: &Store) -> Vec<String> {
    let mut out = Vec::new();
    for t in ["extracts", "histograms", "stages", "job_summaries"] {
        let cols: Vec<(String,)> = sqlx::query_as(sqlx::AssertSqlSafe(format!("SELECT name FROM pragma_table_info('{t}')")))
            .fetch_all(&store.read)
            .await
            .unwrap();
        let obj = cols.iter().map(|c| format!("'{0}', quote({0})", c.0)).collect::<Vec<_>>().join(", ");
        let rows: Vec<(String,)> =
            sqlx::query_as(sqlx::AssertSqlSafe(format!("SELECT json_object({obj}) FROM {t} ORDER BY 1")))
                .fetch_all(&store.read)
                .await
                .unwrap();
        out.push(format!("{t}: {} rows", rows.len()));
        out.extend(rows.into_iter().map(|r| r.0));
    }
    out
}

async fn local_reference(dir: &Path, c: &Campaign) -> Vec<String> {
    let store = Store::open(&dir.join("local.sqlite")).await.unwrap();
    store.submit(c).await.unwrap();
    scheduler::run(&store, Arc::new(PrngExec { nap: Duration::ZERO }), local_cfg()).await.unwrap();
    let r = results(&store).await;
    store.close().await.unwrap();
    r
}

/// A worker attempt stopped by SIGTERM (as scancel or preemption would) after `after`.
async fn interrupted_after(exec: &Arc<PrngExec>, run: &RunDir, job: &str, after: Duration) {
    let flags = StopFlags::default();
    let f2 = flags.clone();
    let stopper = async move {
        tokio::time::sleep(after).await;
        f2.request(StopReason::Signal);
    };
    let (x, ()) = tokio::join!(worker::run(exec.clone(), wcfg(run, job), flags), stopper);
    assert_eq!(x.unwrap(), WorkerExit::Interrupted { requeued: false });
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn worker_results_ingested_once_equal_a_local_run() {
    let d = tempfile::tempdir().unwrap();
    let (_, c) = write_campaign(d.path(), "[0.1, 0.2]", 300);
    let want = local_reference(d.path(), &c).await;
    let run = RunDir::new(d.path().join("run")).unwrap();
    let store = sent_to(&d.path().join("s.sqlite"), &c, &run).await;
    let exec = Arc::new(PrngExec { nap: Duration::from_millis(1) });
    for j in &c.jobs {
        let x = worker::run(exec.clone(), wcfg(&run, &j.id), StopFlags::default()).await.unwrap();
        assert_eq!(x, WorkerExit::Done);
        assert!(segment::list(&run.results(&j.id)).len() > 2, "segments before checkpoints and at the end");
    }
    // A torn write never counts.
    std::fs::write(run.results(&c.jobs[0].id).join("0009-000001.seg.tmp"), b"half a segme").unwrap();
    // Two writers (two processes' stores) race to ingest: every segment lands once.
    let other = Store::open(&d.path().join("s.sqlite")).await.unwrap();
    let (a, b) = tokio::join!(backend::ingest_all(&store), backend::ingest_all(&other));
    let (a, b) = (a.unwrap(), b.unwrap());
    let files: usize = c.jobs.iter().map(|j| segment::list(&run.results(&j.id)).len()).sum();
    assert_eq!(a.ingested + b.ingested, files, "each segment ingested by exactly one of them");
    assert!(a.warnings.is_empty() && b.warnings.is_empty(), "{:?} {:?}", a.warnings, b.warnings);
    assert_eq!(backend::ingest_all(&store).await.unwrap().ingested, 0, "nothing is ingested twice");
    assert_eq!(results(&store).await, want, "result rows equal the local run's, bit for bit");
    assert_eq!(dump(&store, "SELECT group_concat(status) FROM jobs").await, vec!["done,done".to_string()]);
    // A finished job is not run again by a second start of its task.
    let x = worker::run(exec, wcfg(&run, &c.jobs[0].id), StopFlags::default()).await.unwrap();
    assert_eq!(x, WorkerExit::AlreadyFinished);
    other.close().await.unwrap();
    store.close().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn interrupted_worker_resumes_and_a_lost_attempts_rows_are_trimmed() {
    let d = tempfile::tempdir().unwrap();
    let (_, c) = write_campaign(d.path(), "[0.3]", 400);
    let want = local_reference(d.path(), &c).await;
    let run = RunDir::new(d.path().join("run")).unwrap();
    let store = sent_to(&d.path().join("s.sqlite"), &c, &run).await;
    let job = c.jobs[0].id.clone();
    let exec = Arc::new(PrngExec { nap: Duration::from_millis(2) });

    // Attempt 1: stopped by SIGTERM after a while.
    interrupted_after(&exec, &run, &job, Duration::from_millis(25)).await;
    let (ck, _) = run.checkpoints().load_newest_valid(&job).expect("it checkpointed on the signal");
    assert!(ck < 400, "stopped mid-job (cycle {ck})");
    backend::ingest_all(&store).await.unwrap();
    assert_eq!(dump(&store, "SELECT status FROM jobs").await, vec!["interrupted".to_string()]);

    // A lost attempt: rows past its last checkpoint, then it died (as if SIGKILLed).
    let bogus = Extract { cycle: ck + 5, sigma_n: Some(1.0), ..Default::default() };
    Segment { job: job.clone(), epoch: 1, attempt: 2, seq: 1, resume_cycle: Some(ck), worker: "lost".into(), records: vec![] }
        .write(&run.results(&job))
        .unwrap();
    Segment { job: job.clone(), epoch: 1, attempt: 2, seq: 2, resume_cycle: None, worker: "lost".into(), records: vec![Record::Extract(Box::new(bogus), vec![])] }
        .write(&run.results(&job))
        .unwrap();
    std::fs::write(run.attempts(&job).join("0002"), "lost").unwrap();
    backend::ingest_all(&store).await.unwrap();
    assert_eq!(dump(&store, &format!("SELECT COUNT(*) FROM extracts WHERE cycle = {}", ck + 5)).await, vec!["1".to_string()]);

    // Attempt 3 resumes from the checkpoint; its first segment trims the lost rows.
    let x = worker::run(exec, wcfg(&run, &job), StopFlags::default()).await.unwrap();
    assert_eq!(x, WorkerExit::Done);
    let seg = std::fs::read(run.results(&job).join(Segment::file_name(3, 1))).unwrap();
    assert!(Segment::decode(&seg).unwrap().0.resume_cycle.is_some(), "attempt 3 resumed from a checkpoint");
    backend::ingest_all(&store).await.unwrap();
    assert_eq!(results(&store).await, want, "resumed across attempts, equal to the uninterrupted local run");
    store.close().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_damaged_segment_holds_back_later_results_until_it_is_whole() {
    let d = tempfile::tempdir().unwrap();
    let (_, c) = write_campaign(d.path(), "[0.4]", 300);
    let want = local_reference(d.path(), &c).await;
    let run = RunDir::new(d.path().join("run")).unwrap();
    let store = sent_to(&d.path().join("s.sqlite"), &c, &run).await;
    let job = c.jobs[0].id.clone();
    assert_eq!(worker::run(Arc::new(PrngExec { nap: Duration::from_millis(1) }), wcfg(&run, &job), StopFlags::default()).await.unwrap(), WorkerExit::Done);
    let segs = segment::list(&run.results(&job));
    assert!(segs.len() >= 3);
    let victim = segs[1].2.clone();
    let good = std::fs::read(&victim).unwrap();
    let mut bad = good.clone();
    let k = bad.len() / 2;
    bad[k] ^= 0x20;
    std::fs::write(&victim, &bad).unwrap();
    let r = backend::ingest_all(&store).await.unwrap();
    assert_eq!(r.ingested, 1, "only the segment before the damaged one");
    assert!(r.warnings.iter().any(|w| w.contains("unreadable")), "{:?}", r.warnings);
    assert_ne!(dump(&store, "SELECT status FROM jobs").await, vec!["done".to_string()]);
    std::fs::write(&victim, &good).unwrap();
    let r = backend::ingest_all(&store).await.unwrap();
    assert_eq!(r.ingested, segs.len() - 1);
    assert_eq!(results(&store).await, want);
    store.close().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_time_limit_stop_without_progress_fails_instead_of_requeueing_forever() {
    let d = tempfile::tempdir().unwrap();
    let (_, c) = write_campaign(d.path(), "[0.2]", 400);
    let run = RunDir::new(d.path().join("run")).unwrap();
    let store = sent_to(&d.path().join("s.sqlite"), &c, &run).await;
    let job = c.jobs[0].id.clone();
    let exec = Arc::new(PrngExec { nap: Duration::from_millis(2) });
    interrupted_after(&exec, &run, &job, Duration::from_millis(25)).await;
    // The next start gets the time-limit warning before it can move past its checkpoint.
    let flags = StopFlags::default();
    flags.request(StopReason::TimeLimit);
    let mut cfg = wcfg(&run, &job);
    cfg.slurm_task = Some("0_0".into()); // would requeue, if it had made progress
    let x = worker::run(exec, cfg, flags).await.unwrap();
    let WorkerExit::Failed(e) = x else { panic!("expected a failure, got {x:?}") };
    assert!(e.contains("longer time limit"), "{e}");
    backend::ingest_all(&store).await.unwrap();
    assert_eq!(dump(&store, "SELECT status FROM jobs").await, vec!["failed".to_string()]);
    let last = segment::list(&run.results(&job)).pop().unwrap().2;
    let (seg, _) = Segment::decode(&std::fs::read(last).unwrap()).unwrap();
    assert!(matches!(seg.end(), Some(End::Failed { .. })));
    store.close().await.unwrap();
}

/// The fence: a task Slurm reported ended (NODE_FAIL) whose process wrote on — a segment with
/// rows past its checkpoint and a newer checkpoint — after the job was released and claimed by
/// a local worker, and again after the job was submitted anew. Its rows are refused, its
/// checkpoint is never resumed from, and the job still ends equal to an uninterrupted run.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stale_tasks_segments_and_checkpoints_are_refused_after_the_job_is_claimed_again() {
    use disco_runner::slurm::cli::TaskInfo;
    let d = tempfile::tempdir().unwrap();
    let (_, c) = write_campaign(d.path(), "[0.3]", 400);
    let want = local_reference(d.path(), &c).await;
    let run = RunDir::new(d.path().join("run")).unwrap();
    let store = sent_to(&d.path().join("s.sqlite"), &c, &run).await;
    let job = c.jobs[0].id.clone();
    let exec = Arc::new(PrngExec { nap: Duration::from_millis(2) });
    interrupted_after(&exec, &run, &job, Duration::from_millis(25)).await;
    let (ck, payload) = run.checkpoints().load_newest_valid(&job).unwrap();
    backend::ingest_all(&store).await.unwrap();
    let info = TaskInfo { state: "NODE_FAIL".into(), reason: None, node: None, elapsed: None, requeues: 0 };
    let released = store.writer.slurm(SlurmOp::View { tasks: vec![(job.clone(), "424242_0".into(), info)] }).await.unwrap();
    assert_eq!(released, 1);
    // A local worker claims it (epoch 2 after the submission's 1).
    let claimed = store.writer.claim("host:1:ab", 60_000, None, vec![]).await.unwrap().expect("released: claimable");
    assert_eq!(claimed.lease.epoch, 2);

    // The stale task writes on, under its claim (epoch 1).
    let stale_claim = run.read_claim(&job).unwrap();
    assert_eq!(stale_claim.epoch, 1);
    let meta = run.checkpoints().write(&job, ck + 10, &payload).unwrap();
    let bogus = Extract { cycle: ck + 5, sigma_n: Some(1.0), ..Default::default() };
    std::fs::write(run.attempts(&job).join("0002"), "stale").unwrap();
    let stale = |seq, resume_cycle, records| Segment { job: job.clone(), epoch: 1, attempt: 2, seq, resume_cycle, worker: "stale".into(), records };
    stale(1, Some(ck), vec![]).write(&run.results(&job)).unwrap();
    let ckrec = Record::Checkpoint { cycle: ck + 10, path: meta.path.display().to_string(), crc: meta.crc, bytes: meta.bytes };
    stale(2, None, vec![Record::Extract(Box::new(bogus), vec![]), ckrec]).write(&run.results(&job)).unwrap();
    let before = results(&store).await;
    assert_eq!(backend::ingest_all(&store).await.unwrap().ingested, 0, "refused");
    assert_eq!(results(&store).await, before, "no row of the stale task stored, none of ours trimmed");
    assert_eq!(dump(&store, &format!("SELECT COUNT(*) FROM checkpoints WHERE cycle = {}", ck + 10)).await, vec!["0".to_string()]);
    assert_eq!(dump(&store, "SELECT COUNT(*) FROM result_segments WHERE attempt = 2").await, vec!["2".to_string()], "read once");
    assert_eq!(dump(&store, "SELECT status || ' ' || lease_owner FROM jobs").await, vec!["running host:1:ab".to_string()]);

    // The local worker gives it back; it is submitted again (epoch 3) and its task finishes it
    // from the trusted checkpoint, not the stale one.
    store.writer.finish(&claimed.lease, disco_runner::queue::Outcome::Interrupted).await.unwrap();
    let owner = "slurm-submit:again".to_string();
    store.writer.slurm(SlurmOp::Reserve { campaign: c.name.clone(), owner: owner.clone(), auto: None }).await.unwrap();
    let t = Submitted { job: job.clone(), run_dir: run.root().display().to_string(), array_job: 424243, task: 0 };
    store.writer.slurm(SlurmOp::Submitted { reserved_by: owner, tasks: vec![t] }).await.unwrap();
    backend::write_claim(&store.read, &run, &job, 3).await.unwrap();
    assert_eq!(worker::run(exec, wcfg(&run, &job), StopFlags::default()).await.unwrap(), WorkerExit::Done);
    let seg = std::fs::read(run.results(&job).join(Segment::file_name(3, 1))).unwrap();
    assert_eq!(Segment::decode(&seg).unwrap().0.resume_cycle, Some(ck), "resumed from the trusted checkpoint");
    backend::ingest_all(&store).await.unwrap();
    assert_eq!(dump(&store, "SELECT status FROM jobs").await, vec!["done".to_string()]);
    assert_eq!(results(&store).await, want, "equal to the uninterrupted local run");
    store.close().await.unwrap();
}

/// A submission that died between reserving its jobs and handing them to Slurm (killed while
/// sbatch ran) leaves its lock file unlocked: the next local run releases the reservation and
/// runs the jobs, instead of waiting for them forever.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn jobs_reserved_by_a_submission_that_died_are_released_and_run() {
    use disco_runner::owner::OwnerFile;
    let d = tempfile::tempdir().unwrap();
    let (_, c) = write_campaign(d.path(), "[0.3]", 200);
    let store = Store::open(&d.path().join("s.sqlite")).await.unwrap();
    store.submit(&c).await.unwrap();
    let owner = "slurm-submit:host:1:ab".to_string();
    let lock = OwnerFile::create(&store.owners_dir(), &owner, "submit", 0).unwrap();
    store.writer.slurm(SlurmOp::Reserve { campaign: c.name.clone(), owner: owner.clone(), auto: None }).await.unwrap();
    assert_eq!(dump(&store, "SELECT lease_owner FROM jobs").await, vec![owner.clone()]);
    // The process dies: the kernel drops its lock, the file stays.
    let path = store.owners_dir().join(format!("{owner}.lock"));
    let kept = std::fs::read(&path).unwrap();
    drop(lock);
    std::fs::write(&path, kept).unwrap();
    let run = scheduler::run(&store, Arc::new(PrngExec { nap: Duration::ZERO }), local_cfg());
    let report = tokio::time::timeout(Duration::from_secs(30), run).await.expect("the run did not wait forever").unwrap();
    assert_eq!(report.done, 1, "{report:?}");
    assert_eq!(dump(&store, "SELECT status FROM jobs").await, vec!["done".to_string()]);
    store.close().await.unwrap();
}
