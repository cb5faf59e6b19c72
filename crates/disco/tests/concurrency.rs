//! Several processes on one database, and a database that fails under them (issue 10, items
//! 4, 5, 6 and 16): cancelling a running job, two runs and two daemons at once, a suspended
//! owner losing its lease, a crafted job id, a database locked by another program, a disk
//! that fills mid-run.

mod common;

use std::path::Path;
use std::time::Duration;

use common::*;

const LIMIT: Duration = Duration::from_secs(180);

fn job_ids(db: &Path) -> Vec<String> {
    status(db).iter().map(|r| r["job"].as_str().unwrap().to_string()).collect()
}

fn extract_count(db: &Path, job: &str) -> i64 {
    sql_ints(db, &format!("SELECT COUNT(*) FROM extracts WHERE job = '{job}'"))[0]
}

#[test]
fn cancelling_a_running_job_stops_it_keeps_its_rows_and_the_daemon_goes_on() {
    let d = tempfile::tempdir().unwrap();
    let c = campaign(d.path(), "cancel", 100, 0.05, "0.5, 0.25", "");
    let db = d.path().join("c.sqlite");
    ok(&["submit", s(&c), "--db", s(&db)]);
    let jobs = job_ids(&db);
    let mut daemon = Proc::start(d.path(), "daemon", &["daemon", "--db", s(&db), "--workers", "1"]);
    wait_until("the first job loading with a few extracts", LIMIT, || {
        let st = status(&db);
        st[0]["phase"] == "loading" && extract_count(&db, &jobs[0]) >= 3
    });
    let out = ok(&["cancel", "--db", s(&db), &jobs[0]]);
    assert!(stderr(&out).contains("running → cancelled"), "{}", stderr(&out));
    let kept = extract_count(&db, &jobs[0]);
    wait_until("the second job to start", LIMIT, || statuses(&db)[1] != "queued");
    assert_eq!(statuses(&db)[0], "cancelled");
    let after = extract_count(&db, &jobs[0]);
    assert!(after >= kept, "rows stored before the cancel are kept ({kept} → {after})");
    wait_until("the second job done", LIMIT, || statuses(&db)[1] == "done");
    assert_eq!(extract_count(&db, &jobs[0]), after, "nothing of the cancelled job is stored once it stopped");
    assert_eq!(statuses(&db), vec!["cancelled", "done"]);
    daemon.signal("TERM");
    assert!(daemon.wait(LIMIT).success(), "{}", daemon.stderr());
}

#[test]
fn two_runs_and_two_daemons_at_once_run_each_job_once() {
    let d = tempfile::tempdir().unwrap();
    let c = campaign(d.path(), "pair", 60, 0.01, "0.1, 0.2, 0.3, 0.4", "");
    let want = reference(d.path(), &c);
    // Two `disco run` of one campaign at once.
    let db = d.path().join("runs.sqlite");
    let mut a = Proc::start(d.path(), "run-a", &["run", s(&c), "--db", s(&db), "--workers", "1"]);
    let mut b = Proc::start(d.path(), "run-b", &["run", s(&c), "--db", s(&db), "--workers", "1"]);
    assert!(a.wait(LIMIT).success(), "{}", a.stderr());
    assert!(b.wait(LIMIT).success(), "{}", b.stderr());
    // Two daemons at once.
    let db2 = d.path().join("daemons.sqlite");
    ok(&["submit", s(&c), "--db", s(&db2)]);
    let mut da = Proc::start(d.path(), "daemon-a", &["daemon", "--db", s(&db2), "--workers", "1"]);
    let mut db_ = Proc::start(d.path(), "daemon-b", &["daemon", "--db", s(&db2), "--workers", "1"]);
    wait_until("every job done", LIMIT, || statuses(&db2).iter().all(|s| s == "done"));
    da.signal("TERM");
    db_.signal("TERM");
    assert!(da.wait(LIMIT).success() && db_.wait(LIMIT).success());
    for db in [&db, &db2] {
        let st = status(db);
        assert!(st.iter().all(|r| r["status"] == "done" && r["attempts"] == 1), "each job claimed once: {st:?}");
        for (job, x) in &want {
            assert_eq!(&extracts(db, job), x, "job {job} equals a single run's");
        }
        assert!(integrity_ok(db));
    }
}

#[test]
fn a_suspended_owner_loses_its_job_and_cannot_write_over_the_one_that_took_it() {
    let d = tempfile::tempdir().unwrap();
    // 1000 discs: the preparation takes seconds (200 discs, half a second).
    let c = campaign(d.path(), "lease", 1000, 0.004, "0.5", "");
    let want = reference(d.path(), &c).remove(0).1;
    let db = d.path().join("l.sqlite");
    ok(&["submit", s(&c), "--db", s(&db)]);
    let job = job_ids(&db).remove(0);
    let args = ["daemon", "--db", s(&db), "--workers", "1", "--lease-secs", "2", "--checkpoint-secs", "0.3"];
    let mut a = Proc::start(d.path(), "a", &args);
    // Suspended while it prepares the sample (it writes little then: a heartbeat every 0.5 s),
    // after a checkpoint of it.
    wait_until("the job preparing, checkpointed", LIMIT, || {
        status(&db)[0]["phase"] == "preparing" && !checkpoint_records(&db, &job).is_empty()
    });
    // The owner is suspended (a laptop lid, SIGSTOP, a hung filesystem): alive, silent.
    a.signal("STOP");
    let mut b = Proc::start(d.path(), "b", &args);
    // A process suspended inside one of its (millisecond) write transactions holds SQLite's
    // write lock, and nobody can write until it resumes: then let it run a moment and
    // suspend it again.
    let epoch = || sql_ints(&db, &format!("SELECT epoch FROM jobs WHERE id = '{job}'"))[0];
    for round in 0.. {
        let t0 = std::time::Instant::now();
        while epoch() < 2 && t0.elapsed() < Duration::from_secs(12) {
            std::thread::sleep(Duration::from_millis(50));
        }
        if epoch() >= 2 {
            break;
        }
        assert!(round < 5, "the second daemon never took the job over: {}", b.stderr());
        a.signal("CONT");
        std::thread::sleep(Duration::from_millis(20));
        a.signal("STOP");
    }
    // The first wakes up while the second runs the job: everything it sends is refused.
    a.signal("CONT");
    wait_until("the job done", LIMIT, || statuses(&db)[0] == "done");
    a.signal("TERM");
    b.signal("TERM");
    assert!(a.wait(LIMIT).success(), "{}", a.stderr());
    assert!(b.wait(LIMIT).success(), "{}", b.stderr());
    assert!(a.stderr().contains("taken over"), "the first daemon was told: {}", a.stderr());
    let st = status(&db);
    assert_eq!(st[0]["attempts"], 1, "a takeover of a job that advanced is not a failed attempt: {st:?}");
    assert_eq!(extracts(&db, &job), want, "one uninterrupted history, no rows from the stale owner");
    assert!(integrity_ok(&db));
}

#[test]
fn a_crafted_job_id_in_the_database_never_becomes_a_path() {
    let d = tempfile::tempdir().unwrap();
    let c = campaign(d.path(), "ids", 30, 0.01, "0.5", "");
    let db = d.path().join("i.sqlite");
    ok(&["submit", s(&c), "--db", s(&db)]);
    // `<DB>.d/checkpoints/../../victim` and `<DB>.d/logs/../../victim.log` are outside the
    // side folder.
    let victim = d.path().join("victim");
    std::fs::create_dir(&victim).unwrap();
    std::fs::write(victim.join("precious.txt"), "keep me").unwrap();
    sql(&db, &[
        "INSERT INTO jobs (id, seq, load_path, mu, kn_r, spec, status, created_at, updated_at)
           SELECT '../../victim', 0, load_path, mu, kn_r, spec, 'queued', 0, 0 FROM jobs",
        "INSERT INTO campaign_jobs (campaign, job, position) VALUES ('ids', '../../victim', 9)",
    ]);
    let before: Vec<String> = tree(d.path()).into_iter().filter(|p| !p.starts_with("i.sqlite")).collect();
    let out = disco(&["run", s(&c), "--db", s(&db), "--workers", "1"]);
    assert!(!out.status.success(), "the crafted job fails the run");
    let st = status(&db);
    let crafted = st.iter().find(|r| r["job"] == "../../victim").unwrap();
    assert_eq!(crafted["status"], "failed");
    assert!(crafted["error"].as_str().unwrap().contains("is not a job id"), "{crafted}");
    assert!(st.iter().any(|r| r["job"] != "../../victim" && r["status"] == "done"), "the genuine job ran: {st:?}");
    assert_eq!(std::fs::read_to_string(victim.join("precious.txt")).unwrap(), "keep me");
    let after: Vec<String> = tree(d.path()).into_iter().filter(|p| !p.starts_with("i.sqlite")).collect();
    assert_eq!(after, before, "nothing outside the database and its side folder was touched");
}

#[test]
fn a_daemon_whose_claims_fail_keeps_every_worker_says_so_in_status_and_runs_on() {
    let d = tempfile::tempdir().unwrap();
    let db = d.path().join("k.sqlite");
    // Jobs of seconds each (the issue-12 engine runs 100 discs to 3% in well under a second).
    let c = campaign(d.path(), "locked", 200, 0.06, "0.5, 0.25", "");
    let mut daemon = Proc::start(d.path(), "daemon", &["daemon", "--db", s(&db), "--workers", "2"]);
    wait_until("the daemon up", LIMIT, || side(&db, "owners").read_dir().is_ok_and(|mut r| r.next().is_some()));
    // Another program holds the write lock longer than the 10 s SQLite waits for it: every
    // claim of the idle daemon fails.
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
    let report = rt.block_on(async {
        use sqlx::Connection;
        let mut c = sqlx::SqliteConnection::connect(&format!("sqlite://{}", db.display())).await.unwrap();
        sqlx::query("BEGIN EXCLUSIVE").execute(&mut c).await.unwrap();
        let mut seen = String::new();
        let t0 = std::time::Instant::now();
        while t0.elapsed() < Duration::from_secs(60) && seen.matches("claiming a job has failed").count() < 2 {
            tokio::time::sleep(Duration::from_millis(300)).await;
            seen = stderr(&disco(&["status", "--db", s(&db)]));
        }
        sqlx::query("ROLLBACK").execute(&mut c).await.unwrap();
        seen
    });
    assert!(
        report.matches("claiming a job has failed").count() == 2 && report.contains("database is locked"),
        "status reports both workers' trouble: {report}\nthe daemon said: {}",
        daemon.stderr()
    );
    assert!(daemon.stderr().contains("trying again"), "{}", daemon.stderr());
    // Both workers are still there: two jobs run at once.
    ok(&["submit", s(&c), "--db", s(&db)]);
    let mut both = false;
    wait_until("both jobs done", LIMIT, || {
        let st = statuses(&db);
        both |= st.iter().filter(|s| *s == "running").count() == 2;
        st.iter().all(|s| s == "done")
    });
    assert!(both, "the two jobs ran side by side");
    assert!(!stderr(&disco(&["status", "--db", s(&db)])).contains("warning"), "the trouble is over");
    daemon.signal("TERM");
    assert!(daemon.wait(LIMIT).success(), "{}", daemon.stderr());
}

#[test]
fn a_disk_that_fills_mid_run_pauses_the_run_which_finishes_once_there_is_room() {
    let d = tempfile::tempdir().unwrap();
    let Some(fs) = Tmpfs::mount(d.path(), "small", "6m") else { return };
    let c = campaign(d.path(), "full", 100, 0.05, "0.5", "");
    let want = reference(d.path(), &c).remove(0).1;
    let db = fs.dir.join("f.sqlite");
    let mut run = Proc::start(d.path(), "run", &["run", s(&c), "--db", s(&db), "--workers", "1", "--checkpoint-secs", "0.2"]);
    let mut job = String::new();
    wait_until("the job loading, checkpointed", LIMIT, || {
        job = first_job(&db).unwrap_or_default();
        !job.is_empty() && status(&db)[0]["phase"] == "loading" && !checkpoint_records(&db, &job).is_empty()
    });
    let stored = extract_count(&db, &job);
    // Fill the disk.
    let filler = fs.dir.join("filler");
    {
        use std::io::Write;
        let mut f = std::fs::File::create(&filler).unwrap();
        let chunk = vec![0u8; 1 << 16];
        while f.write_all(&chunk).is_ok() {}
        let _ = f.sync_all();
    }
    wait_until("the run to report that it cannot store results", LIMIT, || {
        assert!(run.running(), "the run ended on a full disk: {}", run.stderr());
        run.stderr().contains("trying again") || run.stderr().contains("claiming again")
    });
    let report = stderr(&disco(&["status", "--db", s(&db)]));
    assert!(report.contains("warning: disco run"), "status reports it: {report}");
    assert!(extract_count(&db, &job) >= stored, "what was stored stays");
    std::fs::remove_file(&filler).unwrap();
    assert!(run.wait(LIMIT).success(), "{}", run.stderr());
    assert_eq!(statuses(&db), vec!["done"]);
    assert_eq!(extracts(&db, &job), want, "nothing lost, nothing duplicated");
    assert!(integrity_ok(&db));
}
