//! Campaigns end to end through the `disco` program: interrupted runs resume bit-identically,
//! the daemon stops cleanly on SIGTERM, and a numerically failing job does not stop the others.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

fn bin() -> PathBuf {
    assert_cmd::cargo::cargo_bin("disco")
}

/// A small campaign: `jobs` pure-shear jobs on a 200-disc sample, long enough (a few
/// seconds) to be interrupted.
fn campaign(dir: &Path, name: &str, mus: &str, extra_path: &str, jobs_extra: &str) -> PathBuf {
    let f = dir.join(format!("{name}.toml"));
    std::fs::write(
        &f,
        format!(
            r#"
[campaign]
name = "{name}"
seed = 11
fidelity = "draft"
[sample]
distribution = "thesis-1000"
discs = 200
[material]
kn_r = 3.75e10
[extract]
every = 2000
[load_paths.shear]
stages = [{{ name = "shear", strain_rate = {{ e12 = 2.0e-7 }}, servo = {{ s11 = "sigma_n", s22 = "sigma_n" }}, end = {{ eps_t = 0.02 }} }}]
{extra_path}
[[matrix]]
load_path = "shear"
mu = [{mus}]
{jobs_extra}
"#
        ),
    )
    .unwrap();
    f
}

fn disco(args: &[&str]) -> std::process::Output {
    Command::new(bin()).args(args).output().unwrap()
}

fn json(args: &[&str]) -> Value {
    let out = disco(args);
    assert!(out.status.success(), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn statuses(db: &Path) -> Vec<(String, String)> {
    json(&["status", "--db", s(db), "--format", "json"])
        .as_array()
        .unwrap()
        .iter()
        .map(|r| (r["job"].as_str().unwrap().to_string(), r["status"].as_str().unwrap().to_string()))
        .collect()
}

fn extracts(db: &Path, job: &str) -> Vec<Value> {
    json(&["query", "--db", s(db), "extracts", "--job", job, "--format", "json"]).as_array().unwrap().clone()
}

/// Wait until some checkpoint file exists under the database's directory.
fn wait_for_checkpoint(db: &Path, child: &mut Child) {
    let dir = PathBuf::from(format!("{}.d/checkpoints", db.display()));
    let t0 = Instant::now();
    loop {
        let found = std::fs::read_dir(&dir).ok().is_some_and(|jobs| {
            jobs.flatten().any(|j| std::fs::read_dir(j.path()).ok().is_some_and(|mut f| f.next().is_some()))
        });
        if found {
            return;
        }
        assert!(child.try_wait().unwrap().is_none(), "the run ended before its first checkpoint");
        assert!(t0.elapsed() < Duration::from_secs(120), "no checkpoint within 120 s");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Every snapshot of a job: (cycle, stage, discs, contacts, blob), read from the database.
fn snapshots(db: &Path, job: &str) -> Vec<(i64, i64, i64, i64, Vec<u8>)> {
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
    rt.block_on(async {
        let url = format!("sqlite://{}?mode=ro", db.display());
        use sqlx::Connection;
        let mut c = sqlx::SqliteConnection::connect(&url).await.unwrap();
        sqlx::query_as("SELECT cycle, stage, discs, contacts, data FROM snapshots WHERE job = ? ORDER BY cycle")
            .bind(job)
            .fetch_all(&mut c)
            .await
            .unwrap()
    })
}

fn integrity_ok(db: &Path) -> bool {
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
    rt.block_on(async {
        let url = format!("sqlite://{}?mode=ro", db.display());
        use sqlx::Connection;
        let mut c = sqlx::SqliteConnection::connect(&url).await.unwrap();
        let (r,): (String,) = sqlx::query_as("PRAGMA integrity_check").fetch_one(&mut c).await.unwrap();
        r == "ok"
    })
}

#[test]
fn a_killed_run_resumes_from_its_checkpoint_and_equals_an_uninterrupted_one() {
    let dir = tempfile::tempdir().unwrap();
    let c = campaign(dir.path(), "resume", "0.5", "", "");
    // Snapshots at every 3rd extract and at the stage's end ride along.
    let text = std::fs::read_to_string(&c).unwrap().replace("every = 2000", "every = 2000\nsnapshots = 3");
    std::fs::write(&c, text).unwrap();
    let (a, b) = (dir.path().join("a.sqlite"), dir.path().join("b.sqlite"));

    let out = disco(&["run", s(&c), "--db", s(&a), "--workers", "1"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));

    let mut child = Command::new(bin())
        .args(["run", s(&c), "--db", s(&b), "--workers", "1", "--checkpoint-secs", "0.05"])
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    wait_for_checkpoint(&b, &mut child);
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    let (job, state) = statuses(&b).remove(0);
    assert_ne!(state, "done", "the kill came after the job had finished");
    let partial = extracts(&b, &job).len();

    let out = disco(&["run", s(&c), "--db", s(&b), "--workers", "1"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(statuses(&b), vec![(job.clone(), "done".to_string())]);
    let (ea, eb) = (extracts(&a, &job), extracts(&b, &job));
    assert!(ea.len() > partial, "the resumed run added extracts ({partial} before)");
    assert_eq!(ea, eb, "extracts of the resumed run equal the uninterrupted run's, bit for bit");
    let cycles: Vec<u64> = eb.iter().map(|r| r["cycle"].as_u64().unwrap()).collect();
    assert!(cycles.windows(2).all(|w| w[0] < w[1]), "no duplicated or unordered extracts");
    let (sa, sb) = (snapshots(&a, &job), snapshots(&b, &job));
    let want: Vec<i64> = cycles.iter().step_by(3).map(|&c| c as i64).chain(cycles.last().map(|&c| c as i64)).collect();
    let mut want = want;
    want.dedup();
    assert_eq!(sb.iter().map(|s| s.0).collect::<Vec<_>>(), want, "every 3rd extract and the stage end, once each");
    assert!(sb.iter().all(|s| s.2 == 200 && s.3 > 200), "200 discs and their contacts");
    assert!(sa == sb, "snapshots of the resumed run equal the uninterrupted run's, byte for byte");
    let listed = json(&["query", "--db", s(&b), "snapshots", "--job", &job, "--format", "json"]);
    assert_eq!(listed.as_array().unwrap().len(), want.len());
    assert!(integrity_ok(&b));

    // Re-running a finished campaign repeats nothing.
    let out = disco(&["run", s(&c), "--db", s(&b)]);
    assert!(out.status.success());
    assert_eq!(extracts(&b, &job), eb);
}

#[test]
fn sigterm_stops_the_daemon_cleanly_and_a_new_daemon_finishes_the_job() {
    let dir = tempfile::tempdir().unwrap();
    let c = campaign(dir.path(), "daemon", "0.25", "", "");
    let db = dir.path().join("d.sqlite");
    let out = disco(&["submit", s(&c), "--db", s(&db)]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(statuses(&db)[0].1, "queued");

    let mut d = Command::new(bin())
        .args(["daemon", "--db", s(&db), "--workers", "1", "--checkpoint-secs", "0.05"])
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    wait_for_checkpoint(&db, &mut d);
    let kill = Command::new("kill").args(["-TERM", &d.id().to_string()]).status().unwrap();
    assert!(kill.success());
    let code = d.wait().unwrap();
    assert!(code.success(), "daemon exit status {code:?}");
    assert_eq!(statuses(&db)[0].1, "interrupted");

    let mut d2 = Command::new(bin()).args(["daemon", "--db", s(&db), "--workers", "1"]).stderr(Stdio::null()).spawn().unwrap();
    let t0 = Instant::now();
    while statuses(&db)[0].1 != "done" {
        assert!(t0.elapsed() < Duration::from_secs(120), "second daemon did not finish the job");
        std::thread::sleep(Duration::from_millis(200));
    }
    Command::new("kill").args(["-TERM", &d2.id().to_string()]).status().unwrap();
    assert!(d2.wait().unwrap().success());
    assert!(integrity_ok(&db));
}

#[test]
fn a_job_that_blows_up_fails_with_its_error_and_the_others_finish() {
    let dir = tempfile::tempdir().unwrap();
    // Settings that would blow up numerically are refused by `check` (the stability ranges);
    // what is left to fail at run time is what no check can know, such as a sample that does
    // not hold its stress: radii 1 and 0.1 (measured to end 40% off its stress).
    std::fs::write(dir.path().join("ratio10.csv"), "radius,count\n1.0,40\n0.1,40\n").unwrap();
    let c = campaign(dir.path(), "blowup", "0.5", "", "[[job]]\ntest = \"fails\"\nload_path = \"shear\"\nsample = \"ratio10.csv\"\nmu = 0.5");
    let db = dir.path().join("f.sqlite");
    let out = disco(&["run", s(&c), "--db", s(&db), "--workers", "2"]);
    assert!(!out.status.success(), "a failed job makes `disco run` exit non-zero");
    let rows = json(&["status", "--db", s(&db), "--format", "json"]);
    let rows = rows.as_array().unwrap();
    assert_eq!(rows.len(), 2);
    let failed: Vec<&Value> = rows.iter().filter(|r| r["status"] == "failed").collect();
    let done: Vec<&Value> = rows.iter().filter(|r| r["status"] == "done").collect();
    assert_eq!((failed.len(), done.len()), (1, 1), "{rows:?}");
    let err = failed[0]["error"].as_str().unwrap();
    assert!(err.contains("cycle"), "the error names the cycle: {err}");
}

#[test]
fn a_killed_daemon_leaves_the_job_to_the_next_daemon_which_matches_an_uninterrupted_run() {
    let dir = tempfile::tempdir().unwrap();
    let c = campaign(dir.path(), "daemon-kill", "0.5", "", "");
    let (a, b) = (dir.path().join("a.sqlite"), dir.path().join("b.sqlite"));
    let out = disco(&["run", s(&c), "--db", s(&a), "--workers", "1"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));

    assert!(disco(&["submit", s(&c), "--db", s(&b)]).status.success());
    let mut d = Command::new(bin())
        .args(["daemon", "--db", s(&b), "--workers", "1", "--checkpoint-secs", "0.05"])
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    wait_for_checkpoint(&b, &mut d);
    d.kill().unwrap(); // SIGKILL: no chance to mark anything
    d.wait().unwrap();
    let (job, state) = statuses(&b).remove(0);
    assert_eq!(state, "running", "a killed daemon leaves its job marked running");

    // The next daemon sees the owner is gone, takes the job up and finishes it.
    let mut d2 = Command::new(bin()).args(["daemon", "--db", s(&b), "--workers", "1"]).stderr(Stdio::null()).spawn().unwrap();
    let t0 = Instant::now();
    while statuses(&b)[0].1 != "done" {
        assert!(t0.elapsed() < Duration::from_secs(120), "second daemon did not finish the job");
        std::thread::sleep(Duration::from_millis(200));
    }
    Command::new("kill").args(["-TERM", &d2.id().to_string()]).status().unwrap();
    assert!(d2.wait().unwrap().success());
    assert_eq!(extracts(&a, &job), extracts(&b, &job), "bit-identical to the uninterrupted run");
    assert!(integrity_ok(&b));
}

/// A sample pulled apart loses its contacts: it becomes dynamic. The first stage does not stop
/// on it (`stop_if_dynamic = false`) but its extracts count, so the second stage stops at its
/// first extract; the job is done, with its data, and the stage says why. (With the global
/// damping of the settings before issue 9, α = 0.03: with today's 0.003 the discs fly apart with
/// a smaller out-of-balance force and the count takes longer to reach.)
#[test]
fn a_job_whose_sample_becomes_dynamic_stops_with_its_data_and_the_reason() {
    let dir = tempfile::tempdir().unwrap();
    let apart = r#"[numerics]
alpha = 0.03
[load_paths.apart]
stages = [
  { name = "pull apart", strain_rate = { e11 = 1.0e-4, e22 = 1.0e-4 }, end = { cycles = 500 }, extract_every = 100, stop_if_dynamic = false },
  { name = "and stop", strain_rate = { e11 = 1.0e-4, e22 = 1.0e-4 }, end = { cycles = 3000 }, extract_every = 100 },
]"#;
    let c = campaign(dir.path(), "apart", "0.5", apart, "");
    let src = std::fs::read_to_string(&c).unwrap().replace("load_path = \"shear\"", "load_path = \"apart\"");
    std::fs::write(&c, src).unwrap();
    let db = dir.path().join("d.sqlite");
    let out = disco(&["run", s(&c), "--db", s(&db), "--workers", "1"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let (job, state) = statuses(&db).remove(0);
    assert_eq!(state, "done");
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
    let stages: Vec<(i64, i64, i64, String)> = rt.block_on(async {
        use sqlx::Connection;
        let mut c = sqlx::SqliteConnection::connect(&format!("sqlite://{}?mode=ro", db.display())).await.unwrap();
        sqlx::query_as("SELECT stage, start_cycle, end_cycle, end_reason FROM stages WHERE job = ? ORDER BY stage")
            .bind(&job)
            .fetch_all(&mut c)
            .await
            .unwrap()
    });
    assert_eq!(stages.len(), 2, "{stages:?}");
    assert_eq!(stages[0].3, "cycles");
    assert!(stages[1].3.starts_with("dynamic (out-of-balance ratio"), "{stages:?}");
    assert_eq!(stages[1].2 - stages[1].1, 100, "stopped at the second stage's first extract: {stages:?}");
    assert_eq!(extracts(&db, &job).len(), 6, "its data stand");
}
