//! What a running job is doing, and stopping it in any phase (issue 10, items 8, 9 and 14):
//! `disco status` shows the phase and progress that moves within a second in each; sample
//! preparation is checkpointed and SIGTERM stops it at once; a job spinning at its first
//! cycles is left interrupted, not `running`.

mod common;

use std::time::{Duration, Instant};

use common::*;

const LIMIT: Duration = Duration::from_secs(180);

#[test]
fn status_shows_the_phase_and_progress_that_moves_in_every_phase() {
    let d = tempfile::tempdir().unwrap();
    // A 200-disc sample takes a few seconds to prepare, and about as long to load to εt = 25%:
    // progress is published every second (the heartbeat), so each phase must last several.
    // (To εt = 6% the loading took under a second at a fast hour, and showed one value.)
    let c = campaign(d.path(), "phases", 200, 0.25, "0.5", "");
    let db = d.path().join("p.sqlite");
    let mut run = Proc::start(d.path(), "run", &["run", s(&c), "--db", s(&db), "--workers", "1"]);
    // (phase, cycle, total, stage, when) of each poll while running.
    let mut seen: Vec<(String, i64, Option<i64>, String, Instant)> = Vec::new();
    wait_until("the run to finish", LIMIT, || {
        if let Some(r) = first_job(&db).and_then(|_| status(&db).into_iter().next())
            && r["status"] == "running"
        {
            let phase = r["phase"].as_str().unwrap_or("").to_string();
            let stage = r["stage"].as_str().unwrap_or("").to_string();
            seen.push((phase, r["cycle"].as_i64().unwrap(), r["cycles_total"].as_i64(), stage, Instant::now()));
        }
        !run.running()
    });
    assert!(run.wait(LIMIT).success(), "{}", run.stderr());
    for phase in ["preparing", "loading"] {
        let polls: Vec<_> = seen.iter().filter(|p| p.0 == phase).collect();
        assert!(polls.len() >= 3, "{phase} seen {} times: {seen:?}", polls.len());
        // Progress moves: within any 1.5 s of the phase the cycle count grew.
        let moved = polls.windows(2).filter(|w| w[1].1 > w[0].1).count();
        assert!(moved >= 1, "{phase}: {polls:?}");
        let (first, last) = (polls[0], polls[polls.len() - 1]);
        let mut i = 0;
        while i < polls.len() && polls[i].4.duration_since(first.4) < Duration::from_millis(1500) {
            i += 1;
        }
        if i < polls.len() {
            assert!(polls[i].1 > first.1, "{phase}: no progress within 1.5 s: {polls:?}");
        }
        assert!(last.1 >= first.1, "{phase}: progress never goes back");
        assert!(!first.3.is_empty(), "{phase}: where in the phase is said");
    }
    let loading: Vec<_> = seen.iter().filter(|p| p.0 == "loading").collect();
    let prep_max = seen.iter().filter(|p| p.0 == "preparing").map(|p| p.1).max().unwrap();
    assert!(loading.iter().all(|p| p.2.is_some_and(|t| t >= p.1)), "loading has a total: {loading:?}");
    assert!(loading[0].1 < prep_max, "loading counts its own cycles, not the preparation's");
    let prep_stages: Vec<&str> = seen.iter().filter(|p| p.0 == "preparing").map(|p| p.3.as_str()).collect();
    assert!(prep_stages.iter().all(|s| *s == "placing discs" || s.contains('/')), "placement, then compaction stage k/n: {prep_stages:?}");
    assert!(prep_stages.iter().any(|s| s.starts_with("2/4")), "{prep_stages:?}");
    let st = status(&db);
    assert_eq!((st[0]["status"].as_str(), st[0]["phase"].is_null()), (Some("done"), true));
    // The table shows the phase too.
    let table = String::from_utf8(ok(&["status", "--db", s(&db)]).stdout).unwrap();
    assert!(table.lines().next().unwrap().contains("phase"), "{table}");
}

/// SIGTERM while the preparation is in `part` (its stage label starts with one of
/// `stages`): the run stops at once, the job's own sample is not stored, and the job resumed
/// from the checkpoint of that part equals an uninterrupted one.
fn sigterm_during_preparation(name: &str, stages: &[&str], resumed: &str) {
    let d = tempfile::tempdir().unwrap();
    // 1000 discs: each part of the preparation takes seconds (200 discs, half a second in all).
    let c = campaign(d.path(), name, 1000, 0.004, "0.5", "");
    let want = reference(d.path(), &c).remove(0).1;
    let db = d.path().join("p.sqlite");
    let mut run = Proc::start(d.path(), "run", &["run", s(&c), "--db", s(&db), "--workers", "1", "--checkpoint-secs", "0.2"]);
    let mut job = String::new();
    let mut entered = None;
    wait_until("a checkpoint of the preparation's part", LIMIT, || {
        assert!(run.running(), "{}", run.stderr());
        job = first_job(&db).unwrap_or_default();
        if job.is_empty() {
            return false;
        }
        let st = &status(&db)[0];
        let here = st["phase"] == "preparing" && stages.iter().any(|p| st["stage"].as_str().unwrap_or("").starts_with(p));
        if !here {
            return false;
        }
        // A checkpoint newer than the cycle the part was first seen at, while still in it.
        let entry = *entered.get_or_insert(st["cycle"].as_i64().unwrap_or(0));
        checkpoint_records(&db, &job).first().is_some_and(|&c| c > entry)
    });
    let t0 = Instant::now();
    run.signal("TERM");
    assert!(run.wait(LIMIT).success(), "{}", run.stderr());
    let stop = t0.elapsed();
    assert!(stop < Duration::from_secs(3), "SIGTERM waited {stop:?} for the preparation");
    assert_eq!(statuses(&db), vec!["interrupted"]);
    assert_eq!(
        sql_ints(&db, "SELECT COUNT(*) FROM samples WHERE key NOT LIKE 'frictionless-%'")[0],
        0,
        "stopped before the job's sample was made"
    );
    let mut again = Proc::start(d.path(), "again", &["run", s(&c), "--db", s(&db), "--workers", "1"]);
    assert!(again.wait(LIMIT).success(), "{}", again.stderr());
    let log = std::fs::read_to_string(side(&db, &format!("logs/{job}.log"))).unwrap();
    assert!(log.contains(resumed), "{log}");
    assert_eq!(extracts(&db, &job), want, "resumed mid-preparation, bit-identical");
}

#[test]
fn sigterm_during_sample_preparation_stops_at_once_and_the_resumed_job_equals_an_uninterrupted_one() {
    sigterm_during_preparation("prep", &["1/4", "2/4"], "frictionless stages of the sample resumed from their checkpoint");
}

#[test]
fn sigterm_during_the_friction_stages_of_a_preparation_stops_at_once_and_the_resumed_job_equals_an_uninterrupted_one() {
    sigterm_during_preparation("fric", &["3/4", "4/4", "re-compaction"], "friction stages of the sample resumed from their checkpoint");
}

#[test]
fn a_job_spinning_at_its_first_cycles_stops_on_sigterm_and_is_left_interrupted() {
    let d = tempfile::tempdir().unwrap();
    // kn·r = 1e300: the compaction's cycle budget is astronomical and each stage spins.
    let c = campaign(d.path(), "spin", 30, 0.01, "0.5", "kn_r = 1e300");
    let check = disco(&["check", s(&c)]);
    if !check.status.success() {
        // Refused up front (a validation range): that is the other acceptable answer.
        assert!(stderr(&check).contains("kn_r"), "{}", stderr(&check));
        return;
    }
    let db = d.path().join("k.sqlite");
    let mut run = Proc::start(d.path(), "run", &["run", s(&c), "--db", s(&db), "--workers", "1"]);
    wait_until("the job preparing", LIMIT, || first_job(&db).is_some() && status(&db)[0]["phase"] == "preparing");
    let t0 = Instant::now();
    run.signal("TERM");
    assert!(run.wait(LIMIT).success(), "{}", run.stderr());
    assert!(t0.elapsed() < Duration::from_secs(5), "stopped in {:?}", t0.elapsed());
    assert_eq!(statuses(&db), vec!["interrupted"]);
}

#[test]
fn sigterm_while_ten_thousand_discs_are_placed_stops_at_once() {
    let d = tempfile::tempdir().unwrap();
    // Placing 10 000 discs takes ~5 s (before any cycle).
    let c = campaign(d.path(), "big", 10_000, 0.01, "0.5", "");
    let db = d.path().join("b.sqlite");
    let mut run = Proc::start(d.path(), "run", &["run", s(&c), "--db", s(&db), "--workers", "1"]);
    wait_until("the discs being placed", LIMIT, || {
        first_job(&db).is_some() && status(&db)[0]["stage"] == "placing discs"
    });
    let t0 = Instant::now();
    run.signal("TERM");
    assert!(run.wait(LIMIT).success(), "{}", run.stderr());
    assert!(t0.elapsed() < Duration::from_secs(2), "stopped in {:?}", t0.elapsed());
    assert_eq!(statuses(&db), vec!["interrupted"]);
}
