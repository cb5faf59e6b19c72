//! Which checkpoint a job resumes from after a crash (issue 10, items 2, 3 and 12): a
//! checkpoint counts only with its record and its extract rows in the database, one that does
//! not decode is passed over, a stale prepared sample is made again, kills of a job that keeps
//! advancing never fail it, and every checkpoint passed over is said on stderr and in the log.

mod common;

use std::path::{Path, PathBuf};
use std::time::Duration;

use common::*;

const LIMIT: Duration = Duration::from_secs(180);

/// One job of ~2 s of loading with an extract every 1000 cycles.
fn job(dir: &Path) -> PathBuf {
    campaign(dir, "resume", 100, 0.05, "0.5", "")
}

/// Start a run checkpointing every 0.05 s and kill it (SIGKILL) once `n` checkpoints of the
/// loading are recorded (and extracts exist).
fn run_and_kill(dir: &Path, c: &Path, db: &Path, tag: &str, n: usize) -> String {
    let mut p = Proc::start(dir, tag, &["run", s(c), "--db", s(db), "--workers", "1", "--checkpoint-secs", "0.05"]);
    let mut job = String::new();
    wait_until("checkpoints of the loading", LIMIT, || {
        assert!(p.running(), "the run ended before it was killed: {}", p.stderr());
        if job.is_empty() {
            job = first_job(db).unwrap_or_default();
            return false;
        }
        let loading = sql_ints(db, &format!("SELECT COUNT(*) FROM checkpoints WHERE job = '{job}' AND cycle >= (SELECT MIN(cycle) FROM extracts WHERE job = '{job}')"));
        loading[0] as usize >= n
    });
    p.kill9();
    job
}

fn log_of(db: &Path, job: &str) -> String {
    std::fs::read_to_string(side(db, &format!("logs/{job}.log"))).unwrap_or_default()
}

#[test]
fn a_checkpoint_whose_extract_rows_or_record_were_lost_is_not_resumed_from() {
    let d = tempfile::tempdir().unwrap();
    let c = job(d.path());
    let want = reference(d.path(), &c).remove(0).1;
    let db = d.path().join("b.sqlite");
    let job = run_and_kill(d.path(), &c, &db, "killed", 3);
    let ck = checkpoint_records(&db, &job);
    assert!(ck.len() >= 3, "{ck:?}");
    // What a power cut can leave with `synchronous = NORMAL`: the newest checkpoint's record
    // lost, and an extract row below the next one lost while its checkpoint stayed.
    let below = sql_ints(&db, &format!("SELECT MAX(cycle) FROM extracts WHERE job = '{job}' AND cycle <= {}", ck[1]))[0];
    sql(&db, &[
        &format!("DELETE FROM checkpoints WHERE job = '{job}' AND cycle = {}", ck[0]),
        &format!("DELETE FROM histograms WHERE job = '{job}' AND cycle = {below}"),
        &format!("DELETE FROM extracts WHERE job = '{job}' AND cycle = {below}"),
    ]);
    let out = ok(&["run", s(&c), "--db", s(&db), "--workers", "1"]);
    assert_eq!(statuses(&db), vec!["done"]);
    assert_eq!(extracts(&db, &job), want, "no gap: the job resumed from a checkpoint whose rows are all there");
    let err = stderr(&out);
    assert!(err.contains(&format!("checkpoint at cycle {} has no record", ck[0])), "{err}");
    assert!(err.contains(&format!("checkpoint at cycle {} needs the", ck[1])) && err.contains("using an older one"), "{err}");
    let log = log_of(&db, &job);
    assert!(log.contains("has no record") && log.contains("needs the"), "the job log says so too");
    assert!(integrity_ok(&db));
}

#[test]
fn a_checkpoint_that_passes_its_checksum_but_does_not_decode_is_passed_over() {
    let d = tempfile::tempdir().unwrap();
    let c = job(d.path());
    let want = reference(d.path(), &c).remove(0).1;
    let db = d.path().join("b.sqlite");
    let job = run_and_kill(d.path(), &c, &db, "killed", 2);
    let newest = checkpoint_records(&db, &job)[0] as u64;
    // A well-formed file (magic, version, CRC) whose payload is not the executor's state, as
    // after a change of the state's layout, recorded as the newest checkpoint.
    let image = disco_runner::checkpoint::CheckpointDir::encode(&job, newest, b"a payload of another layout");
    std::fs::write(side(&db, &format!("checkpoints/{job}/{newest:012}.ckpt")), &image).unwrap();
    let crc = u32::from_le_bytes(image[image.len() - 4..].try_into().unwrap());
    sql(&db, &[&format!("UPDATE checkpoints SET crc = {crc} WHERE job = '{job}' AND cycle = {newest}")]);
    let out = ok(&["run", s(&c), "--db", s(&db), "--workers", "1"]);
    let err = stderr(&out);
    assert!(err.contains(&format!("checkpoint at cycle {newest} is invalid (it does not decode")) && err.contains("using an older one"), "{err}");
    let st = status(&db);
    assert_eq!((st[0]["status"].as_str(), st[0]["attempts"].as_i64()), (Some("done"), Some(1)), "{st:?}");
    assert_eq!(extracts(&db, &job), want);
    assert!(log_of(&db, &job).contains("does not decode"));
}

#[test]
fn a_stored_sample_that_does_not_decode_is_made_again_and_replaced() {
    let d = tempfile::tempdir().unwrap();
    let c = campaign(d.path(), "first", 60, 0.01, "0.5", "");
    let db = d.path().join("s.sqlite");
    ok(&["run", s(&c), "--db", s(&db), "--workers", "1"]);
    let good = sql_ints(&db, "SELECT length(data) FROM samples ORDER BY key");
    assert_eq!(good.len(), 2, "the job's sample and its frictionless stages");
    // Stale blobs under the same keys (written by a build with another layout).
    sql(&db, &["UPDATE samples SET data = x'0102030405'"]);
    // A second job on the same sample (only its length of test differs).
    let c2 = campaign(d.path(), "second", 60, 0.012, "0.5", "");
    let want = reference(d.path(), &c2).remove(0).1;
    let out = ok(&["run", s(&c2), "--db", s(&db), "--workers", "1"]);
    assert_eq!(statuses(&db), vec!["done", "done"], "{}", stderr(&out));
    assert_eq!(sql_ints(&db, "SELECT length(data) FROM samples ORDER BY key"), good, "the stale blobs were replaced");
    let job = status(&db)[1]["job"].as_str().unwrap().to_string();
    assert_eq!(extracts(&db, &job), want);
    assert!(log_of(&db, &job).contains("does not decode"), "the job log says why the sample was made again");
}

#[test]
fn kills_of_a_job_that_keeps_advancing_never_fail_it_and_a_damaged_checkpoint_is_reported() {
    let d = tempfile::tempdir().unwrap();
    let c = job(d.path());
    let want = reference(d.path(), &c).remove(0).1;
    let db = d.path().join("k.sqlite");
    // Four kill -9 in a row (more than the 3 attempts a job has), each after a new checkpoint.
    let mut job = String::new();
    let mut last = -1;
    for k in 0..4 {
        let mut p = Proc::start(d.path(), &format!("kill{k}"), &["run", s(&c), "--db", s(&db), "--workers", "1", "--checkpoint-secs", "0.05"]);
        wait_until("a new checkpoint", LIMIT, || {
            assert!(p.running(), "run {k} ended before it was killed: {}", p.stderr());
            if job.is_empty() {
                job = first_job(&db).unwrap_or_default();
                return false;
            }
            checkpoint_records(&db, &job).first().is_some_and(|c| *c > last)
        });
        p.kill9();
        last = checkpoint_records(&db, &job)[0];
        let st = status(&db);
        assert_eq!(st[0]["status"], "running", "after kill {k}: {st:?}");
    }
    // The newest checkpoint is damaged on disk (a torn write, a bad sector).
    let path = side(&db, &format!("checkpoints/{job}/{last:012}.ckpt"));
    let b = std::fs::read(&path).unwrap();
    std::fs::write(&path, &b[..b.len() / 2]).unwrap();
    let out = ok(&["run", s(&c), "--db", s(&db), "--workers", "1"]);
    let err = stderr(&out);
    assert!(err.contains(&format!("checkpoint at cycle {last} is invalid")) && err.contains("using an older one"), "{err}");
    assert!(log_of(&db, &job).contains(&format!("checkpoint at cycle {last} is invalid")));
    let st = status(&db);
    assert_eq!((st[0]["status"].as_str(), st[0]["attempts"].as_i64()), (Some("done"), Some(1)), "{st:?}");
    assert_eq!(extracts(&db, &job), want);
}
