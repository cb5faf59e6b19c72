//! Queue, lease, resume and concurrency mechanics with a deterministic test executor.

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

mod common;

use common::{PrngExec, write_campaign};
use disco_runner::scheduler::{self, Mode, RunConfig};
use disco_runner::store::{self, Store};
use disco_runner::table::Table;
use disco_runner::{Executor, Extract, JobError, JobSink, JobSpec, JobSummary, query, queue};

fn cfg(workers: usize) -> RunConfig {
    RunConfig {
        workers,
        checkpoint_secs: 3600.0,
        checkpoint_every: Some(50),
        lease: Duration::from_secs(30),
        heartbeat: Duration::from_millis(200),
        stop_grace: Duration::from_secs(10),
        campaign: Some("mech".into()),
        mode: Mode::UntilDone,
        progress: false,
        stop: Arc::new(AtomicBool::new(false)),
    }
}

fn col(t: &Table, name: &str) -> Vec<serde_json::Value> {
    let i = t.columns.iter().position(|c| c == name).unwrap();
    t.rows.iter().map(|r| r[i].clone()).collect()
}

async fn count(store: &Store, sql: &'static str) -> i64 {
    sqlx::query_scalar::<_, i64>(sql).fetch_one(&store.read).await.unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn runs_all_jobs_once_and_queries_them() {
    let d = tempfile::tempdir().unwrap();
    let (_, c) = write_campaign(d.path(), "[0.1, 0.2, 0.3]", 200);
    let db = d.path().join("r.sqlite");
    let store = Store::open(&db).await.unwrap();
    assert_eq!(store.submit(&c).await.unwrap(), 3);
    let exec = Arc::new(PrngExec { nap: Duration::ZERO });
    let r = scheduler::run(&store, exec.clone(), cfg(2)).await.unwrap();
    assert_eq!(r.done, 3);
    let st = query::status(&store.read, None).await.unwrap();
    assert_eq!(col(&st, "status"), vec!["done"; 3]);
    assert_eq!(count(&store, "SELECT COUNT(*) FROM extracts").await, 60);
    assert_eq!(count(&store, "SELECT COUNT(*) FROM histograms").await, 240);
    assert_eq!(count(&store, "SELECT COUNT(*) FROM job_summaries").await, 3);
    assert_eq!(count(&store, "SELECT COUNT(*) FROM samples").await, 1, "jobs of one sample share it");
    assert_eq!(count(&store, "SELECT COUNT(*) FROM stages WHERE end_cycle = 200").await, 3);
    // Re-running does not repeat finished jobs; re-submitting does not duplicate.
    assert_eq!(store.submit(&c).await.unwrap(), 0);
    let r = scheduler::run(&store, exec, cfg(2)).await.unwrap();
    assert_eq!(r.done, 0);
    let fa = query::friction_angles(&store.read, Some("mech")).await.unwrap();
    assert_eq!(fa.columns[..6], ["job", "test", "load_path", "mu", "phi_mu_deg", "kn_r"]);
    let phi_mu: Vec<f64> = col(&fa, "phi_mu_deg").iter().map(|v| v.as_f64().unwrap()).collect();
    assert!((phi_mu[0] - 0.1f64.atan().to_degrees()).abs() < 1e-12);
    assert_eq!(col(&fa, "phi_max_deg")[2].as_f64(), Some(23.0));
    // Extracts by id prefix, in cycle order, with INTERFACE keys.
    let id = c.jobs[0].id.clone();
    let ex = query::extracts(&store.read, &id[..6]).await.unwrap();
    assert_eq!(ex.rows.len(), 20);
    assert_eq!(ex.columns.len(), 44);
    for c in [
        "sigma_b_11",
        "sigma_b_22",
        "sigma_b_12",
        "area",
        "area_in",
        "mean_unbalanced_ratio",
        "gamma_all",
        "inertial_number",
        "damping_stress_ratio",
        "kinetic_elastic",
    ] {
        assert!(ex.columns.iter().any(|x| x == c), "column {c}");
    }
    assert_eq!(ex.columns.last().unwrap(), "quasi_static");
    let cycles: Vec<i64> = col(&ex, "cycle").iter().map(|v| v.as_i64().unwrap()).collect();
    assert!(cycles.windows(2).all(|w| w[0] < w[1]));
    assert_eq!(col(&ex, "sigma_11")[0], serde_json::Value::Null);
    let json: serde_json::Value = serde_json::from_str(&ex.to_json()).unwrap();
    assert_eq!(json.as_array().unwrap().len(), 20);
    assert!(json[0]["quasi_static"].is_boolean());
    assert_eq!(store::integrity_check(&store.read).await.unwrap(), "ok");
    // Done jobs leave no checkpoints behind; export writes CSVs.
    assert!(store.checkpoints().list(&id).is_empty());
    let files = query::export(&store.read, Some("mech"), &d.path().join("out")).await.unwrap();
    let ex_csv = std::fs::read_to_string(files.iter().find(|p| p.ends_with("extracts.csv")).unwrap()).unwrap();
    assert_eq!(ex_csv.lines().count(), 61);
    store.close().await.unwrap();
}

async fn extracts_of(db: &Path, job: &str) -> Table {
    let pool = store::open_read_pool(db).await.unwrap();
    let t = query::extracts(&pool, job).await.unwrap();
    pool.close().await;
    t
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn interrupted_job_resumes_bit_identical_even_with_corrupt_newest_checkpoint() {
    let d = tempfile::tempdir().unwrap();
    let (_, c) = write_campaign(d.path(), "[0.5]", 600);
    let id = c.jobs[0].id.clone();

    // Reference: uninterrupted.
    let ref_db = d.path().join("ref.sqlite");
    let s = Store::open(&ref_db).await.unwrap();
    s.submit(&c).await.unwrap();
    scheduler::run(&s, Arc::new(PrngExec { nap: Duration::ZERO }), cfg(1)).await.unwrap();
    s.close().await.unwrap();
    let reference = extracts_of(&ref_db, &id).await;
    assert_eq!(reference.rows.len(), 60);

    // Interrupted run.
    let db = d.path().join("int.sqlite");
    let s = Store::open(&db).await.unwrap();
    s.submit(&c).await.unwrap();
    let mut conf = cfg(1);
    let stop = conf.stop.clone();
    let exec = Arc::new(PrngExec { nap: Duration::from_millis(5) });
    let h = {
        let exec = exec.clone();
        let conf2 = conf.clone();
        let s_ref = &s;
        async move { scheduler::run(s_ref, exec, conf2).await }
    };
    let stopper = async {
        // Wait until a few checkpoints exist, then stop like SIGTERM would.
        loop {
            tokio::time::sleep(Duration::from_millis(20)).await;
            if s.checkpoints().list(&id).len() >= 3 {
                break;
            }
        }
        stop.store(true, Ordering::SeqCst);
    };
    let (r, _) = tokio::join!(h, stopper);
    let r = r.unwrap();
    assert_eq!(r.interrupted, 1);
    let st = query::status(&s.read, None).await.unwrap();
    assert_eq!(col(&st, "status"), vec!["interrupted"]);
    assert_eq!(col(&st, "attempts")[0].as_i64(), Some(0), "a graceful interrupt is not a failed attempt");
    let ck = s.checkpoints().list(&id);
    assert_eq!(ck.len(), 3, "newest 3 kept");
    let newest = ck[0].0;
    assert!(newest < 600);
    // Corrupt the newest: the resume must fall back to the previous and still be identical.
    let b = std::fs::read(&ck[0].1).unwrap();
    std::fs::write(&ck[0].1, &b[..b.len() / 2]).unwrap();
    // Stale extracts beyond the checkpoint used are trimmed; none duplicated.
    conf.stop = Arc::new(AtomicBool::new(false));
    let r = scheduler::run(&s, Arc::new(PrngExec { nap: Duration::ZERO }), conf).await.unwrap();
    assert_eq!(r.done, 1);
    assert_eq!(store::integrity_check(&s.read).await.unwrap(), "ok");
    s.close().await.unwrap();
    let resumed = extracts_of(&db, &id).await;
    assert_eq!(resumed, reference, "resumed extracts are bit-identical to an uninterrupted run");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stale_or_orphaned_lease_is_taken_over_and_its_holder_fenced_off() {
    let d = tempfile::tempdir().unwrap();
    let (_, c) = write_campaign(d.path(), "[0.1, 0.2]", 100);
    let db = d.path().join("l.sqlite");
    let s = Store::open(&db).await.unwrap();
    s.submit(&c).await.unwrap();
    // A "stalled" process holds job 1, a live one job 2 (both leases by the clock of now).
    let claim = |owner: &'static str, stale: Vec<(String, i64)>| s.writer.claim(owner, 60_000, None, stale);
    let Some(stalled) = claim("stalled", vec![]).await.unwrap() else { panic!() };
    let Some(live) = claim("live", vec![]).await.unwrap() else { panic!() };
    assert_ne!(stalled.id, live.id);
    assert!(claim("early", vec![]).await.unwrap().is_none(), "nothing claimable while both leases hold");
    // A heartbeat moves `beat`: an observer's stale (id, beat) of before no longer matches.
    let p = queue::Progress::default();
    assert!(s.writer.heartbeat(&live.lease, p.clone(), 60_000).await.unwrap());
    assert!(claim("me", vec![(live.id.clone(), 0)]).await.unwrap().is_none(), "a moving heartbeat is never taken over");
    // The stalled one's beat was seen unchanged for a lease: taken over, with a new epoch.
    let Some(again) = claim("me", vec![(stalled.id.clone(), 0)]).await.unwrap() else { panic!("stale lease not taken over") };
    assert_eq!((again.id.as_str(), again.attempts, again.lease.epoch), (stalled.id.as_str(), 2, 2));
    // The stalled owner wakes up: nothing it sends is accepted.
    assert!(!s.writer.heartbeat(&stalled.lease, p.clone(), 60_000).await.unwrap());
    assert!(s.writer.begin(&stalled.lease, None).await.unwrap().unwrap().contains("taken over"));
    let (w, l) = (s.writer.clone(), stalled.lease.clone());
    tokio::task::spawn_blocking(move || w.extract_blocking(&l, Extract { cycle: 10, ..Default::default() }, vec![]).unwrap())
        .await
        .unwrap();
    let refused = s.writer.flush(Some(&stalled.lease)).await.unwrap();
    assert!(matches!(refused, Some(store::Unstored::Refused(_))), "{refused:?}");
    assert_eq!(count(&s, "SELECT COUNT(*) FROM extracts").await, 0, "the stale extract was not stored");
    let fin = s.writer.finish(&stalled.lease, queue::Outcome::Done { summary: Default::default(), cycle: 1 }).await.unwrap();
    assert!(fin.is_none());
    assert_eq!(count(&s, "SELECT COUNT(*) FROM job_summaries").await, 0, "rolled back");
    // Owners known to be gone (their lock files released): their jobs are taken over at once,
    // and a pool finishes both.
    assert_eq!(s.writer.expire_leases(vec!["me".into(), "live".into()]).await.unwrap(), 2);
    let r = scheduler::run(&s, Arc::new(PrngExec { nap: Duration::ZERO }), cfg(2)).await.unwrap();
    assert_eq!(r.done, 2);
    let st = query::status(&s.read, None).await.unwrap();
    assert_eq!(col(&st, "status"), vec!["done"; 2]);
    s.close().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn concurrent_submits_do_not_duplicate() {
    let d = tempfile::tempdir().unwrap();
    let (_, c) = write_campaign(d.path(), "[0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7]", 100);
    let db = d.path().join("s.sqlite");
    // Two stores = two independent write connections, as two `disco submit` processes.
    let (a, b) = tokio::join!(Store::open(&db), Store::open(&db));
    let (a, b) = (a.unwrap(), b.unwrap());
    let (ra, rb) = tokio::join!(a.submit(&c), b.submit(&c));
    assert_eq!(ra.unwrap() + rb.unwrap(), 8);
    assert_eq!(count(&a, "SELECT COUNT(*) FROM jobs").await, 8);
    assert_eq!(count(&a, "SELECT COUNT(DISTINCT seq) FROM jobs").await, 8);
    a.close().await.unwrap();
    b.close().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn readers_never_see_database_is_locked() {
    let d = tempfile::tempdir().unwrap();
    let (_, c) = write_campaign(d.path(), "[0.1, 0.2]", 3000);
    let db = d.path().join("w.sqlite");
    let s = Store::open(&db).await.unwrap();
    s.submit(&c).await.unwrap();
    let mut conf = cfg(2);
    conf.checkpoint_every = Some(100);
    let done = Arc::new(AtomicBool::new(false));
    let readers = (0..3).map(|_| {
        let db = db.clone();
        let done = done.clone();
        tokio::spawn(async move {
            let pool = store::open_read_pool(&db).await.unwrap();
            let mut n = 0;
            while !done.load(Ordering::SeqCst) {
                query::status(&pool, None).await.expect("status while writing");
                query::friction_angles(&pool, None).await.expect("query while writing");
                let _: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM extracts").fetch_one(&pool).await.unwrap();
                n += 1;
            }
            pool.close().await;
            n
        })
    });
    let readers: Vec<_> = readers.collect();
    let r = scheduler::run(&s, Arc::new(PrngExec { nap: Duration::ZERO }), conf).await.unwrap();
    done.store(true, Ordering::SeqCst);
    for h in readers {
        assert!(h.await.unwrap() > 0);
    }
    assert_eq!(r.done, 2);
    assert_eq!(count(&s, "SELECT COUNT(*) FROM extracts").await, 600);
    assert_eq!(store::integrity_check(&s.read).await.unwrap(), "ok");
    s.close().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn failures_retries_cancel() {
    let d = tempfile::tempdir().unwrap();
    // 0.99 blows up (fatal), 0.98 fails transiently, 0.1 works, 0.2 is cancelled before running.
    let (_, c) = write_campaign(d.path(), "[0.1, 0.2, 0.98, 0.99]", 100);
    let db = d.path().join("f.sqlite");
    let s = Store::open(&db).await.unwrap();
    s.submit(&c).await.unwrap();
    let j02 = c.jobs.iter().find(|j| j.material.mu == 0.2).unwrap().id.clone();
    let id = query::resolve_job(&s.read, &j02[..5]).await.unwrap();
    let prev = s.writer.cancel(&id).await.unwrap();
    assert_eq!(prev, Some(queue::JobStatus::Queued));
    let r = scheduler::run(&s, Arc::new(PrngExec { nap: Duration::ZERO }), cfg(2)).await.unwrap();
    assert_eq!((r.done, r.failed, r.retried), (1, 2, 2));
    let st = query::status(&s.read, None).await.unwrap();
    let (status, attempts, error) = (col(&st, "status"), col(&st, "attempts"), col(&st, "error"));
    let rows: Vec<(String, i64, serde_json::Value)> = (0..st.rows.len())
        .map(|i| (status[i].as_str().unwrap().to_string(), attempts[i].as_i64().unwrap(), error[i].clone()))
        .collect();
    assert_eq!(rows[0].0, "done");
    assert_eq!(rows[0].2, serde_json::Value::Null);
    assert_eq!(rows[1].0, "cancelled");
    assert_eq!((rows[2].0.as_str(), rows[2].1), ("failed", 3), "transient failure retried to the bound");
    assert_eq!(rows[2].2, "disk hiccup");
    assert_eq!((rows[3].0.as_str(), rows[3].1), ("failed", 1), "fatal failure not retried");
    assert!(rows[3].2.as_str().unwrap().contains("blow-up"));
    // --retry-failed re-queues only the failed ones.
    let n = s.writer.retry_failed(Some("mech")).await.unwrap();
    assert_eq!(n, 2);
    let st = query::status(&s.read, None).await.unwrap();
    assert_eq!(col(&st, "status"), vec!["done", "cancelled", "queued", "queued"]);
    s.close().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn daemon_stops_on_signal_flag_and_next_daemon_finishes() {
    let d = tempfile::tempdir().unwrap();
    let (_, c) = write_campaign(d.path(), "[0.1]", 400);
    let db = d.path().join("d.sqlite");
    let s = Store::open(&db).await.unwrap();
    s.submit(&c).await.unwrap();
    let mut conf = cfg(1);
    conf.campaign = None;
    conf.mode = Mode::Daemon { poll: Duration::from_millis(50) };
    let stop = conf.stop.clone();
    let id = c.jobs[0].id.clone();
    let stopper = async {
        loop {
            tokio::time::sleep(Duration::from_millis(20)).await;
            if !s.checkpoints().list(&id).is_empty() {
                break;
            }
        }
        stop.store(true, Ordering::SeqCst);
    };
    let (r, _) = tokio::join!(scheduler::run(&s, Arc::new(PrngExec { nap: Duration::from_millis(5) }), conf.clone()), stopper);
    assert_eq!(r.unwrap().interrupted, 1);
    conf.stop = Arc::new(AtomicBool::new(false));
    let stop2 = conf.stop.clone();
    let stopper2 = async {
        loop {
            tokio::time::sleep(Duration::from_millis(20)).await;
            let st = query::status(&s.read, None).await.unwrap();
            if col(&st, "status")[0] == "done" {
                break;
            }
        }
        stop2.store(true, Ordering::SeqCst);
    };
    let (r, _) = tokio::join!(scheduler::run(&s, Arc::new(PrngExec { nap: Duration::ZERO }), conf), stopper2);
    assert_eq!(r.unwrap().done, 1);
    assert_eq!(count(&s, "SELECT COUNT(*) FROM extracts").await, 40);
    s.close().await.unwrap();
}

/// Ignores stop requests: busy for 4 s in something that is not a cycle loop.
struct Deaf;

impl Executor for Deaf {
    fn execute(&self, _job: &JobSpec, _resume: Option<Vec<u8>>, sink: &mut dyn JobSink) -> Result<JobSummary, JobError> {
        sink.phase(disco_runner::Phase::Preparing, "something long");
        std::thread::sleep(Duration::from_secs(4));
        Ok(JobSummary::default())
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_job_that_does_not_stop_when_asked_is_left_interrupted_after_the_grace() {
    let d = tempfile::tempdir().unwrap();
    let (_, c) = write_campaign(d.path(), "[0.1]", 100);
    let db = d.path().join("g.sqlite");
    let s = Store::open(&db).await.unwrap();
    s.submit(&c).await.unwrap();
    let mut conf = cfg(1);
    conf.stop_grace = Duration::from_millis(300);
    let stop = conf.stop.clone();
    let stopper = async {
        loop {
            tokio::time::sleep(Duration::from_millis(20)).await;
            let st = query::status(&s.read, None).await.unwrap();
            if col(&st, "phase")[0] == "preparing" {
                break;
            }
        }
        stop.store(true, Ordering::SeqCst);
    };
    let t0 = std::time::Instant::now();
    let (r, _) = tokio::join!(scheduler::run(&s, Arc::new(Deaf), conf), stopper);
    assert!(t0.elapsed() < Duration::from_millis(2500), "the pool waited {:?} for it", t0.elapsed());
    assert_eq!(r.unwrap().interrupted, 1);
    let st = query::status(&s.read, None).await.unwrap();
    assert_eq!(col(&st, "status"), vec!["interrupted"]);
    let log = std::fs::read_to_string(s.logs_dir().join(format!("{}.log", c.jobs[0].id))).unwrap();
    assert!(log.contains("did not stop within"), "{log}");
}

/// The repository's migrations that `keep` accepts, copied into `dir/migrations` (the schema
/// of an older build).
fn older_migrations(dir: &Path, keep: impl Fn(&str) -> bool) -> std::path::PathBuf {
    let old = dir.join("migrations");
    std::fs::create_dir(&old).unwrap();
    let repo = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../migrations");
    for e in std::fs::read_dir(&repo).unwrap() {
        let e = e.unwrap();
        let name = e.file_name().into_string().unwrap();
        if keep(&name) {
            std::fs::copy(e.path(), old.join(&name)).unwrap();
        }
    }
    old
}

/// A database of the build before issue 9 (every migration but 0004, which main had gained
/// 0005 and 0007 without): a reader upgrades it (it can write there; issue 10's rule, see
/// `dbfile::open_read_pool`), applying 0004 after the later ones, and old rows keep their
/// meaning (γ over every interior disc moves to `gamma_all`).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_older_database_is_upgraded_by_a_reader_and_keeps_its_rows_meaning() {
    use sqlx::Connection;
    let dir = tempfile::tempdir().unwrap();
    let old = older_migrations(dir.path(), |name| !name.starts_with("0004_"));
    let db = dir.path().join("old.sqlite");
    std::fs::File::create(&db).unwrap();
    let mut conn = sqlx::SqliteConnection::connect(&format!("sqlite://{}", db.display())).await.unwrap();
    sqlx::migrate::Migrator::new(old.as_path()).await.unwrap().run(&mut conn).await.unwrap();
    sqlx::query("INSERT INTO jobs (id, seq, load_path, mu, kn_r, spec, status, created_at, updated_at) VALUES ('j', 1, 'p', 0.5, 1.0, '{}', 'done', 0, 0)")
        .execute(&mut conn)
        .await
        .unwrap();
    sqlx::query("INSERT INTO extracts (job, cycle, stage, gamma) VALUES ('j', 10, 0, 3.39)").execute(&mut conn).await.unwrap();
    conn.close().await.unwrap();

    let pool = store::open_read_pool(&db).await.unwrap();
    let (g, all): (Option<f64>, Option<f64>) =
        sqlx::query_as("SELECT gamma, gamma_all FROM extracts WHERE job = 'j'").fetch_one(&pool).await.unwrap();
    assert_eq!((g, all), (None, Some(3.39)));
    let versions: Vec<i64> = sqlx::query_scalar("SELECT version FROM _sqlx_migrations ORDER BY version").fetch_all(&pool).await.unwrap();
    assert!(versions.contains(&4) && versions.contains(&5) && versions.contains(&7), "{versions:?}");
}

fn table_5_1() -> disco_runner::Campaign {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/table-5-1.toml");
    disco_runner::Campaign::load(&p, None).unwrap()
}

/// Table 5.1 is claimed longest expected job first: the stiff-disc test with the most cycles
/// (1024: pure shear with an unload/reload, cycles_scale 3.16) first; the next claim of the
/// same process is not another stiff test (they need the stiff sample 1024's worker is
/// making) but a soft one. Job ids and the
/// display order (`seq`) stay the campaign's.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn table_5_1_is_claimed_longest_first_and_not_onto_a_sample_being_made() {
    let d = tempfile::tempdir().unwrap();
    let c = table_5_1();
    let s = Store::open(&d.path().join("t.sqlite")).await.unwrap();
    s.submit(&c).await.unwrap();
    let by_seq: Vec<(String, String, f64, String)> =
        sqlx::query_as("SELECT id, test, cost, sample_keys FROM jobs ORDER BY seq").fetch_all(&s.read).await.unwrap();
    let ids: Vec<&str> = c.jobs.iter().map(|j| j.id.as_str()).collect();
    assert_eq!(by_seq.iter().map(|r| r.0.as_str()).collect::<Vec<_>>(), ids, "ids and display order are the campaign's");
    let test_of = |id: &str| by_seq.iter().find(|r| r.0 == id).map(|r| r.1.clone()).unwrap();
    let keys_of = |t: &str| -> Vec<String> { serde_json::from_str(&by_seq.iter().find(|r| r.1 == t).unwrap().3).unwrap() };
    // The keys are the ones the physics executor takes: the frictionless part (shared by
    // every μ), then the job's own sample.
    let j1003 = c.jobs.iter().find(|j| j.test.as_deref() == Some("1003")).unwrap();
    assert_eq!(keys_of("1003"), disco_runner::execute::sample_keys(j1003));
    assert!(keys_of("1003")[0].starts_with("frictionless-") && keys_of("1003")[1] == j1003.sample_key());
    assert_eq!(keys_of("1003")[0], keys_of("1007")[0]);
    assert_ne!(keys_of("1003")[1], keys_of("1007")[1]);
    assert_eq!(keys_of("1022"), keys_of("1025"));
    assert_ne!(keys_of("1022")[0], keys_of("1003")[0]);

    let claim = || s.writer.claim("me", 60_000, None, vec![]);
    let first = claim().await.unwrap().unwrap();
    assert_eq!(test_of(&first.id), "1024");
    let second = claim().await.unwrap().unwrap();
    let t2 = test_of(&second.id);
    assert!(!["1022", "1025"].contains(&t2.as_str()), "claimed {t2} while its sample is being made");
    // Costs: every stiff test above every soft one.
    let cost = |t: &str| by_seq.iter().find(|r| r.1 == t).unwrap().2;
    let soft_max = by_seq.iter().filter(|r| !["1022", "1024", "1025"].contains(&r.1.as_str())).map(|r| r.2).fold(0.0, f64::max);
    assert!(cost("1022").min(cost("1025")) > soft_max, "{by_seq:?}");
    assert!(cost("501") < cost("1003"), "500 discs cost less than 1000");
    s.close().await.unwrap();
}

/// A database made at schema version 0007 (before the claim order's columns) opens, and its
/// jobs get the estimate a new insertion would give them.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_version_7_database_opens_and_its_jobs_get_costs() {
    use sqlx::Connection;
    let dir = tempfile::tempdir().unwrap();
    let old = older_migrations(dir.path(), |name| name < "0008_");
    let db = dir.path().join("v7.sqlite");
    std::fs::File::create(&db).unwrap();
    let mut conn = sqlx::SqliteConnection::connect(&format!("sqlite://{}", db.display())).await.unwrap();
    sqlx::migrate::Migrator::new(old.as_path()).await.unwrap().run(&mut conn).await.unwrap();
    let c = table_5_1();
    // Inserted as the 0007 build did; one row with a spec this build cannot read.
    for (seq, j) in c.jobs.iter().enumerate() {
        sqlx::query(
            "INSERT INTO jobs (id, seq, test, load_path, mu, kn_r, spec, status, created_at, updated_at)
             VALUES (?, ?, ?, ?, ?, ?, ?, 'queued', 0, 0)",
        )
        .bind(&j.id)
        .bind(seq as i64 + 1)
        .bind(&j.test)
        .bind(&j.load_path)
        .bind(j.material.mu)
        .bind(j.material.kn_r)
        .bind(serde_json::to_string(j).unwrap())
        .execute(&mut conn)
        .await
        .unwrap();
    }
    sqlx::query("INSERT INTO jobs (id, seq, load_path, mu, kn_r, spec, status, created_at, updated_at) VALUES ('000000000000', 99, 'p', 0.5, 1.0, '{}', 'done', 0, 0)")
        .execute(&mut conn)
        .await
        .unwrap();
    conn.close().await.unwrap();

    let s = Store::open(&db).await.unwrap();
    for j in &c.jobs {
        let (cost, keys): (Option<f64>, Option<String>) =
            sqlx::query_as("SELECT cost, sample_keys FROM jobs WHERE id = ?").bind(&j.id).fetch_one(&s.read).await.unwrap();
        let plan = disco_runner::plan::JobPlan::of(j);
        assert_eq!((cost, keys), (Some(plan.cost), Some(plan.keys_json())), "job {:?}", j.test);
    }
    let (cost, keys): (Option<f64>, Option<String>) =
        sqlx::query_as("SELECT cost, sample_keys FROM jobs WHERE id = '000000000000'").fetch_one(&s.read).await.unwrap();
    assert_eq!((cost, keys), (Some(0.0), None));
    // Re-submitting leaves the jobs as they are; claiming follows the estimates.
    assert_eq!(s.submit(&c).await.unwrap(), 0);
    let first = s.writer.claim("me", 60_000, None, vec![]).await.unwrap().unwrap();
    assert_eq!(c.jobs.iter().find(|j| j.id == first.id).unwrap().test.as_deref(), Some("1024"));
    s.close().await.unwrap();
}
