//! Jobs of a campaign that begin with the same stages, on the same sample with the same
//! settings, run those stages once (`crates/runner/src/execute/shared.rs`): the others take
//! the rows and the state, and every job's rows are what it gives when it runs alone.

mod common;

use std::path::{Path, PathBuf};
use std::time::Duration;

use common::*;

/// Three jobs on a 200-disc sample: `a` shears to `eps_t`, `b` repeats `a` (another test
/// label), `c` shears the same way and then unloads. Snapshots at εt = 1% and stage ends.
fn campaign(dir: &Path, name: &str, tests: &[&str], eps_t: f64) -> PathBuf {
    let f = dir.join(format!("{name}.toml"));
    let rows: String = tests
        .iter()
        .map(|t| format!("[[job]]\ntest = \"{t}\"\nload_path = \"{}\"\n", if *t == "c" { "shear-unload" } else { "shear" }))
        .collect();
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
mu = 0.5
kn_r = 3.75e10
[extract]
every = 1000
snapshots = [0.01]
[load_paths.shear]
stages = [{{ name = "shear", strain_rate = {{ e12 = 2.0e-7 }}, servo = {{ s11 = "sigma_n", s22 = "sigma_n" }}, end = {{ eps_t = {eps_t} }} }}]
[load_paths.shear-unload]
stages = [
  {{ name = "shear", strain_rate = {{ e12 = 2.0e-7 }}, servo = {{ s11 = "sigma_n", s22 = "sigma_n" }}, end = {{ eps_t = {eps_t} }} }},
  {{ name = "unload", servo = {{ s11 = "sigma_n", s22 = "sigma_n", s12 = 0, ramp_cycles = 2000 }}, end = {{ servo_reached = true, max_cycles = 20000 }} }},
]
{rows}"#
        ),
    )
    .unwrap();
    f
}

/// Everything stored of a job's results, exactly.
fn results(db: &Path, job: &str) -> Vec<String> {
    let mut out = Vec::new();
    for (table, order) in [
        ("extracts", "cycle"),
        ("histograms", "cycle, bin"),
        ("stages", "stage"),
        ("snapshots", "cycle"),
        ("job_summaries", "job"),
    ] {
        let rows = sql_rows(db, &format!("SELECT * FROM {table} WHERE job = '{job}' ORDER BY {order}"));
        assert!(!rows.is_empty(), "{table} of {job}");
        out.push(format!("{table}: {} rows", rows.len()));
        out.extend(rows);
    }
    out
}

/// (test, job id) of a database's jobs.
fn jobs(db: &Path) -> Vec<(String, String)> {
    let rows = sql_rows(db, "SELECT json_extract(spec, '$.test'), id FROM jobs ORDER BY 1");
    rows.iter().map(|r| r.split_once('|').map(|(t, i)| (t.to_string(), i.to_string())).unwrap()).collect()
}

fn log(db: &Path, job: &str) -> String {
    std::fs::read_to_string(side(db, &format!("logs/{job}.log"))).unwrap_or_default()
}

/// Each job alone, one campaign per job, into one database: nothing is shared.
fn alone(dir: &Path, eps_t: f64) -> PathBuf {
    let db = dir.join("alone.sqlite");
    for t in ["a", "b", "c"] {
        ok(&["run", s(&campaign(dir, &format!("alone-{t}"), &[t], eps_t)), "--db", s(&db), "--workers", "1"]);
    }
    db
}

fn same_results(db: &Path, reference: &Path) {
    let (got, want) = (jobs(db), jobs(reference));
    assert_eq!(got, want, "the same job ids");
    for (t, id) in &got {
        let (g, w) = (results(db, id), results(reference, id));
        assert_eq!(g.len(), w.len(), "test {t}: {:?} against {:?}", &g[..1], &w[..1]);
        for (x, y) in g.iter().zip(&w) {
            assert_eq!(x, y, "test {t}");
        }
    }
}

#[test]
fn jobs_that_begin_with_the_same_stages_run_them_once_and_store_what_they_give_alone() {
    let d = tempfile::tempdir().unwrap();
    let f = campaign(d.path(), "shared", &["a", "b", "c"], 0.02);
    let check = stderr(&ok(&["check", s(&f)]));
    assert!(check.contains("test b (job") && check.contains("has the sample and settings of test a"), "{check}");
    assert!(check.contains("begin with the same stage (`shear`)"), "{check}");
    let db = d.path().join("shared.sqlite");
    ok(&["run", s(&f), "--db", s(&db), "--workers", "2"]);
    let ids = jobs(&db);
    let ran: Vec<&str> = ids.iter().filter(|(_, id)| log(&db, id).contains("shared stages run")).map(|(t, _)| t.as_str()).collect();
    let took: Vec<&str> = ids.iter().filter(|(_, id)| log(&db, id).contains("shared stages taken")).map(|(t, _)| t.as_str()).collect();
    assert_eq!((ran.len(), took.len()), (1, 2), "ran {ran:?}, took {took:?}");
    same_results(&db, &alone(d.path(), 0.02));
}

/// The job that runs the shared stages is stopped within them (SIGTERM: it checkpoints),
/// then the run is resumed: it goes on from its checkpoint, with what it had sent, and the
/// others take the whole of it.
#[test]
fn a_job_stopped_within_its_shared_stages_resumes_them_and_the_others_take_all_of_them() {
    let d = tempfile::tempdir().unwrap();
    let eps_t = 0.06;
    let f = campaign(d.path(), "shared", &["a", "b", "c"], eps_t);
    let db = d.path().join("shared.sqlite");
    let mut p = Proc::start(d.path(), "first", &["run", s(&f), "--db", s(&db), "--workers", "1", "--checkpoint-secs", "0.2"]);
    wait_until("a checkpoint past the first extracts of the shared stages", Duration::from_secs(120), || {
        first_job(&db).is_some_and(|_| {
            sql_ints(&db, "SELECT COUNT(*) FROM checkpoints WHERE cycle > (SELECT MIN(cycle) + 3000 FROM extracts)")[0] >= 1
        })
    });
    p.signal("TERM");
    p.wait(Duration::from_secs(60));
    let st = statuses(&db);
    assert!(st.iter().all(|s| s != "done"), "the shared stages were not done when stopped: {st:?}");
    assert_eq!(sql_ints(&db, "SELECT COUNT(*) FROM samples WHERE key LIKE 'stages-%'")[0], 0);
    ok(&["run", s(&f), "--db", s(&db), "--workers", "1"]);
    assert_eq!(statuses(&db), vec!["done"; 3]);
    let ids = jobs(&db);
    let resumed = ids.iter().filter(|(_, id)| log(&db, id).contains("resumed from checkpoint")).count();
    let took = ids.iter().filter(|(_, id)| log(&db, id).contains("shared stages taken")).count();
    assert_eq!((resumed, took), (1, 2));
    same_results(&db, &alone(d.path(), eps_t));
}
