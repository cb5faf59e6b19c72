//! The Slurm backend against a real Slurm (slurmctld + slurmd + munge, single node:
//! `scripts/local-slurm/start.sh`, which `.ci/run` runs), through the real `disco` binary and
//! real `sbatch`: an array of jobs, `scontrol requeue` mid-job, `scancel` of one task, a
//! worker killed with SIGKILL on the node, and a time limit shorter than the job. Each
//! compares its extracts, histograms, stages and summaries with a local `disco run` of the
//! same jobs, bit for bit.
//!
//! Without a Slurm controller these tests are skipped with a message, unless
//! `DISCO_REQUIRE_SLURM=1` (set by `.ci/run`), where they fail instead. They run one at a time
//! (nextest group `slurm`, `.config/nextest.toml`): the node has 2 CPUs.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

fn bin() -> PathBuf {
    assert_cmd::cargo::cargo_bin("disco")
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Whether a Slurm controller answers; panics when one is required and missing.
fn slurm_up(test: &str) -> bool {
    let up = Command::new("scontrol")
        .arg("ping")
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).contains("is UP"))
        .unwrap_or(false);
    if !up {
        assert!(
            std::env::var("DISCO_REQUIRE_SLURM").as_deref() != Ok("1"),
            "{test}: DISCO_REQUIRE_SLURM=1 but no Slurm controller answers `scontrol ping`"
        );
        eprintln!("SKIPPED {test}: no Slurm controller (`scontrol ping`); start one with `sudo bash scripts/local-slurm/start.sh`");
    }
    up
}

/// A campaign of pure-shear jobs on 200-disc samples (≈ 4.5 s of sample preparation each),
/// one per μ, each loading for `cycles` cycles (≈ 6.7 µs per cycle here). The rate is the
/// slowest `disco check` accepts on 200 discs (slower, the responsive boundary absorbs the
/// shear: `disco_dem::engine::stability::boundary_response`).
fn campaign(dir: &Path, name: &str, mus: &[f64], cycles: u64, slurm: &str) -> PathBuf {
    let f = dir.join(format!("{name}.toml"));
    let mus: Vec<String> = mus.iter().map(|m| m.to_string()).collect();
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
every = 20000
snapshots = 10
[load_paths.shear]
stages = [{{ name = "shear", strain_rate = {{ e12 = 2.0e-7 }}, servo = {{ s11 = "sigma_n", s22 = "sigma_n" }}, end = {{ cycles = {cycles} }}, stop_if_dynamic = false }}]
[[matrix]]
load_path = "shear"
mu = [{}]
{slurm}
"#,
            mus.join(", ")
        ),
    )
    .unwrap();
    f
}

fn disco(args: &[&str]) -> std::process::Output {
    Command::new(bin()).args(args).output().unwrap()
}

fn ok(args: &[&str]) -> String {
    let out = disco(args);
    assert!(out.status.success(), "disco {args:?}: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn status(db: &Path) -> Vec<Value> {
    let out = disco(&["status", "--db", s(db), "--format", "json"]);
    assert!(out.status.success(), "status: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice::<Value>(&out.stdout).unwrap().as_array().unwrap().clone()
}

fn find<'a>(rows: &'a [Value], job: &str) -> &'a Value {
    rows.iter().find(|r| r["job"] == job).unwrap_or_else(|| panic!("no job {job} in {rows:?}"))
}

/// Poll `disco status` (which ingests and asks Slurm) until `done(rows)`.
fn wait_for(db: &Path, what: &str, limit: Duration, done: impl Fn(&[Value]) -> bool) -> Vec<Value> {
    let t0 = Instant::now();
    loop {
        let rows = status(db);
        if done(&rows) {
            return rows;
        }
        assert!(t0.elapsed() < limit, "{what}: not within {limit:?}; status: {rows:#?}");
        std::thread::sleep(Duration::from_millis(500));
    }
}

/// Every job done, and Slurm says its task completed (it may still be finishing when the
/// worker's last result is in).
fn all_done(rows: &[Value]) -> bool {
    rows.iter().all(|r| r["status"] == "done" && r["slurm_state"].as_str().is_some_and(|s| s.starts_with("COMPLETED")))
}

/// A local `disco run` of the same campaign, started now (it runs beside the Slurm tasks).
fn local_reference(c: &Path, db: &Path) -> Child {
    Command::new(bin()).args(["run", s(c), "--db", s(db), "--workers", "1"]).stderr(Stdio::null()).spawn().unwrap()
}

/// The result tables of two databases are identical, byte for byte as CSV.
fn assert_same_results(slurm: &Path, local: &Path, jobs: &[String]) {
    let dir = slurm.parent().unwrap();
    let (ea, eb) = (dir.join("export-slurm"), dir.join("export-local"));
    ok(&["export", "--db", s(slurm), s(&ea)]);
    ok(&["export", "--db", s(local), s(&eb)]);
    for t in ["extracts.csv", "histograms.csv", "stages.csv", "job_summaries.csv"] {
        let (a, b) = (std::fs::read_to_string(ea.join(t)).unwrap(), std::fs::read_to_string(eb.join(t)).unwrap());
        let keep = |x: &str| x.lines().filter(|l| jobs.iter().any(|j| l.starts_with(j.as_str()))).map(String::from).collect::<Vec<_>>();
        let (ka, kb) = (keep(&a), keep(&b));
        assert!(!ka.is_empty() || t == "job_summaries.csv", "{t}: no rows for {jobs:?}");
        assert_eq!(ka, kb, "{t} differs between the Slurm run and the local run");
    }
    // Configuration snapshots (every 10th extract and stage ends): not in the export.
    let snaps = |db: &Path| -> Vec<String> {
        let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
        rt.block_on(async {
            use sqlx::Connection;
            let mut c = sqlx::SqliteConnection::connect(&format!("sqlite://{}?mode=ro", db.display())).await.unwrap();
            let rows: Vec<(String,)> =
                sqlx::query_as("SELECT job || ' ' || cycle || ' ' || stage || ' ' || hex(data) FROM snapshots ORDER BY job, cycle")
                    .fetch_all(&mut c)
                    .await
                    .unwrap();
            rows.into_iter().map(|r| r.0).filter(|r| jobs.iter().any(|j| r.starts_with(j.as_str()))).collect()
        })
    };
    let (sa, sb) = (snaps(slurm), snaps(local));
    assert!(!sa.is_empty(), "the campaign takes snapshots");
    assert_eq!(sa, sb, "snapshots differ between the Slurm run and the local run");
    for j in jobs {
        let out = disco(&["query", "--db", s(slurm), "extracts", "--job", j, "--format", "json"]);
        let rows: Value = serde_json::from_slice(&out.stdout).unwrap();
        let cycles: Vec<u64> = rows.as_array().unwrap().iter().map(|r| r["cycle"].as_u64().unwrap()).collect();
        assert!(cycles.windows(2).all(|w| w[0] < w[1]), "job {j}: extracts unordered or duplicated: {cycles:?}");
    }
}

fn job_ids(c: &Path) -> Vec<String> {
    let out = disco(&["check", s(c), "--format", "json"]);
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    v.as_array().unwrap().iter().map(|r| r["job"].as_str().unwrap().to_string()).collect()
}

/// Wait until the job's worker has written a checkpoint in the run directory (mid-job).
fn wait_for_checkpoint(run: &Path, job: &str, limit: Duration) {
    let dir = run.join("checkpoints").join(job);
    let t0 = Instant::now();
    while std::fs::read_dir(&dir).map(|d| d.flatten().count()).unwrap_or(0) == 0 {
        assert!(t0.elapsed() < limit, "no checkpoint of {job} in {} within {limit:?}", dir.display());
        std::thread::sleep(Duration::from_millis(100));
    }
}

fn slurm_id(rows: &[Value], job: &str) -> String {
    find(rows, job)["slurm"].as_str().expect("the job has a Slurm task").to_string()
}

fn scontrol(args: &[&str]) {
    let out = Command::new("scontrol").args(args).output().unwrap();
    assert!(out.status.success(), "scontrol {args:?}: {}", String::from_utf8_lossy(&out.stderr));
}

fn attempts(run: &Path, job: &str) -> usize {
    std::fs::read_dir(run.join("jobs").join(job).join("attempts")).map(|d| d.count()).unwrap_or(0)
}

#[test]
fn slurm_array_of_four_jobs_matches_a_local_run() {
    if !slurm_up("slurm_array_of_four_jobs_matches_a_local_run") {
        return;
    }
    let d = tempfile::tempdir().unwrap();
    let c = campaign(d.path(), "array4", &[0.1, 0.2, 0.3, 0.5], 300_000, "");
    let (db, local) = (d.path().join("s.sqlite"), d.path().join("l.sqlite"));
    let t0 = Instant::now();
    let msg = ok(&["submit", s(&c), "--db", s(&db), "--backend", "slurm", "--checkpoint-secs", "1"]);
    assert!(msg.contains("submitted array job"), "{msg}");
    let mut reference = local_reference(&c, &local);
    let rows = wait_for(&db, "four array tasks", Duration::from_secs(240), all_done);
    eprintln!("array of 4: submit to done in {:.1} s", t0.elapsed().as_secs_f64());
    // One array: the tasks are <id>_0 … <id>_3.
    let arrays: std::collections::BTreeSet<String> =
        rows.iter().map(|r| r["slurm"].as_str().unwrap().split('_').next().unwrap().to_string()).collect();
    assert_eq!(arrays.len(), 1, "{rows:?}");
    assert!(reference.wait().unwrap().success());
    assert_same_results(&db, &local, &job_ids(&c));
    // Ingesting again (another status) changes nothing: every segment was taken once.
    let before = std::fs::read(d.path().join("export-slurm/extracts.csv")).unwrap();
    status(&db);
    ok(&["export", "--db", s(&db), s(&d.path().join("export-again"))]);
    assert_eq!(before, std::fs::read(d.path().join("export-again/extracts.csv")).unwrap());
    // Submitting a finished campaign again sends nothing.
    let msg = ok(&["submit", s(&c), "--db", s(&db), "--backend", "slurm"]);
    assert!(msg.contains("nothing to submit"), "{msg}");
}

#[test]
fn slurm_requeue_mid_job_resumes_from_its_checkpoint() {
    if !slurm_up("slurm_requeue_mid_job_resumes_from_its_checkpoint") {
        return;
    }
    let d = tempfile::tempdir().unwrap();
    let c = campaign(d.path(), "requeue", &[0.4], 1_500_000, "");
    let (db, local, run) = (d.path().join("s.sqlite"), d.path().join("l.sqlite"), d.path().join("runs/requeue"));
    let job = job_ids(&c).remove(0);
    let t0 = Instant::now();
    ok(&["submit", s(&c), "--db", s(&db), "--backend", "slurm", "--checkpoint-secs", "1"]);
    let mut reference = local_reference(&c, &local);
    wait_for_checkpoint(&run, &job, Duration::from_secs(120));
    let rows = status(&db);
    assert_eq!(find(&rows, &job)["status"], "running", "{rows:#?}");
    // Issue 10: the phase of a job on Slurm shows too (from the worker's progress file).
    let phase = find(&rows, &job)["phase"].clone();
    assert!(phase == "preparing" || phase == "loading", "phase of a running Slurm job: {rows:#?}");
    let sid = slurm_id(&rows, &job);
    scontrol(&["requeue", &sid]);
    let rows = wait_for(&db, "the requeued task", Duration::from_secs(240), all_done);
    eprintln!("requeue: submit to done in {:.1} s", t0.elapsed().as_secs_f64());
    assert!(attempts(&run, &job) >= 2, "the task ran again after the requeue");
    let st = find(&rows, &job)["slurm_state"].as_str().unwrap().to_string();
    assert!(st.contains("requeued"), "Slurm counts the requeue: {st}");
    assert!(reference.wait().unwrap().success());
    assert_same_results(&db, &local, &[job]);
}

#[test]
fn slurm_scancel_of_one_task_interrupts_that_job_only_and_disco_cancel_cancels_its_task() {
    if !slurm_up("slurm_scancel_of_one_task_interrupts_that_job_only_and_disco_cancel_cancels_its_task") {
        return;
    }
    let d = tempfile::tempdir().unwrap();
    // Three jobs on a 2-CPU node: the first two run, the third waits in Slurm's queue.
    let c = campaign(d.path(), "scancel", &[0.2, 0.3, 0.1], 1_000_000, "");
    let (db, run) = (d.path().join("s.sqlite"), d.path().join("runs/scancel"));
    let ids = job_ids(&c);
    // `disco run --backend slurm` waits for the tasks (and ends non-zero: one was stopped).
    let waiting = Command::new(bin())
        .args(["run", s(&c), "--db", s(&db), "--backend", "slurm", "--checkpoint-secs", "1"])
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    wait_for_checkpoint(&run, &ids[0], Duration::from_secs(120));
    let rows = status(&db);
    let sid = slurm_id(&rows, &ids[0]);
    let out = Command::new("scancel").arg(&sid).output().unwrap();
    assert!(out.status.success(), "scancel {sid}: {}", String::from_utf8_lossy(&out.stderr));
    // `disco cancel` of the second: cancelled in the database and in Slurm.
    let msg = ok(&["cancel", "--db", s(&db), &ids[1]]);
    assert!(msg.contains("scancel"), "{msg}");
    let out = waiting.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "disco run reports the stopped job: {err}");
    assert!(err.contains("stopped in Slurm"), "{err}");
    let rows = status(&db);
    let (a, b, c3) = (find(&rows, &ids[0]), find(&rows, &ids[1]), find(&rows, &ids[2]));
    assert_eq!(a["status"], "interrupted", "{rows:#?}");
    assert_eq!(a["slurm_state"], "CANCELLED", "{rows:#?}");
    assert_eq!(b["status"], "cancelled", "{rows:#?}");
    assert_eq!(b["slurm_state"], "CANCELLED", "{rows:#?}");
    assert_eq!(c3["status"], "done", "the others finish: {rows:#?}");
    // The scancelled job checkpointed on the SIGTERM: it can be resumed.
    assert!(std::fs::read_dir(run.join("checkpoints").join(&ids[0])).unwrap().count() > 0);
}

#[test]
fn slurm_worker_killed_on_the_node_is_taken_up_again() {
    if !slurm_up("slurm_worker_killed_on_the_node_is_taken_up_again") {
        return;
    }
    let d = tempfile::tempdir().unwrap();
    let c = campaign(d.path(), "sigkill", &[0.4], 1_500_000, "");
    let (db, local, run) = (d.path().join("s.sqlite"), d.path().join("l.sqlite"), d.path().join("runs/sigkill"));
    let job = job_ids(&c).remove(0);
    let t0 = Instant::now();
    ok(&["submit", s(&c), "--db", s(&db), "--backend", "slurm", "--checkpoint-secs", "1"]);
    let mut reference = local_reference(&c, &local);
    wait_for_checkpoint(&run, &job, Duration::from_secs(120));
    // The worker's pid is in its attempt file (`host:pid slurm <task>`).
    let note = std::fs::read_to_string(run.join("jobs").join(&job).join("attempts/0001")).unwrap();
    let pid = note.split(':').nth(1).and_then(|p| p.split_whitespace().next()).unwrap().to_string();
    let k = Command::new("kill").args(["-KILL", &pid]).status().unwrap();
    assert!(k.success(), "kill -9 {pid}");
    wait_for(&db, "the job after its worker was killed", Duration::from_secs(240), all_done);
    eprintln!("SIGKILL: submit to done in {:.1} s", t0.elapsed().as_secs_f64());
    assert!(attempts(&run, &job) >= 2, "a new worker took the job up");
    assert!(reference.wait().unwrap().success());
    assert_same_results(&db, &local, &[job]);
}

#[test]
fn slurm_time_limit_shorter_than_the_job_checkpoints_requeues_and_completes() {
    if !slurm_up("slurm_time_limit_shorter_than_the_job_checkpoints_requeues_and_completes") {
        return;
    }
    let d = tempfile::tempdir().unwrap();
    // Two minutes per task, the warning 100 s before the end. Slurm looks at time limits
    // only every 30 s, so USR1 comes 20–50 s after a start (a margin close to the limit
    // would let it come 1 s after a start, and each start would gain almost nothing). The
    // job needs ≈ 58 s (4.5 s of sample preparation + 8e6 cycles), so at least one requeue is
    // certain.
    let table = "[slurm]\ntime = \"2\"\nsignal_margin = 100\n";
    let c = campaign(d.path(), "timelimit", &[0.5], 8_000_000, table);
    let (db, local, run) = (d.path().join("s.sqlite"), d.path().join("l.sqlite"), d.path().join("runs/timelimit"));
    let job = job_ids(&c).remove(0);
    let dry = disco(&["submit", s(&c), "--db", s(&db), "--backend", "slurm", "--dry-run"]);
    let script = String::from_utf8_lossy(&dry.stdout);
    assert!(script.contains("#SBATCH --time=2\n") && script.contains("#SBATCH --signal=B:USR1@100\n"), "{script}");
    assert!(!db.exists(), "--dry-run writes nothing");
    let t0 = Instant::now();
    ok(&["submit", s(&c), "--db", s(&db), "--backend", "slurm", "--checkpoint-secs", "30"]);
    let mut reference = local_reference(&c, &local);
    let rows = wait_for(&db, "the time-limited job", Duration::from_secs(600), all_done);
    eprintln!("time limit: submit to done in {:.1} s, {} starts", t0.elapsed().as_secs_f64(), attempts(&run, &job));
    assert!(attempts(&run, &job) >= 2, "the task requeued itself at least once");
    let st = find(&rows, &job)["slurm_state"].as_str().unwrap().to_string();
    assert!(st.starts_with("COMPLETED") && st.contains("requeued"), "{st}");
    let out = std::fs::read_dir(run.join("slurm")).unwrap().flatten().filter(|e| e.path().extension().is_some_and(|x| x == "out"));
    let text: String = out.map(|e| std::fs::read_to_string(e.path()).unwrap()).collect();
    assert!(text.contains("requeueing Slurm task"), "the worker requeued on USR1: {text}");
    assert!(reference.wait().unwrap().success());
    assert_same_results(&db, &local, &[job]);
}
