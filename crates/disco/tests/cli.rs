//! The `disco` program as users and outside checks drive it (INTERFACE.md).

use assert_cmd::Command;
use serde_json::Value;
use std::path::PathBuf;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn disco() -> Command {
    let mut c = Command::cargo_bin("disco").unwrap();
    c.current_dir(root());
    c
}

#[test]
fn bench_prints_one_json_object_with_the_interface_keys() {
    let out = disco().args(["bench", "--discs", "300", "--cycles", "200", "--format", "json"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: Value = serde_json::from_slice(&out.stdout).expect("stdout is one JSON object");
    for k in ["discs", "cycles", "contacts", "threads", "wall_s", "disc_cycles_per_s"] {
        assert!(v.get(k).is_some(), "missing {k}: {v}");
    }
    assert_eq!(v["discs"], 300);
    assert_eq!(v["cycles"], 200);
    let gamma = 2.0 * v["contacts"].as_f64().unwrap() / 300.0;
    assert!(gamma > 3.0 && gamma < 4.5, "dense sample, coordination {gamma}");
}

#[test]
fn bench_rejects_nonsense_arguments() {
    for (n, why) in [("1", "at least 20 discs"), ("2", "at least 20 discs"), ("100000000000", "GB")] {
        let t = std::time::Instant::now();
        let out = disco().args(["bench", "--discs", n, "--format", "json"]).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && err.contains("--discs") && err.contains(why), "--discs {n}: {err}");
        // Refused before anything is allocated (1e11 discs used to hang allocating).
        assert!(t.elapsed() < std::time::Duration::from_secs(10), "--discs {n}: {:?}", t.elapsed());
    }
}

#[test]
fn fabric_reproduces_the_documented_example() {
    let out = disco()
        .args(["fabric", "--contacts", "data/fabric-example.csv", "--format", "json"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["contacts"], 400);
    let near = |k: &str, x: f64| (v[k].as_f64().unwrap() - x).abs() < 5e-7;
    assert!(near("a", 0.400000) && near("a_n", 0.493984) && near("a_t", 0.200552), "{v}");
    assert!(near("f_n0", 1000.073121) && near("theta_a", std::f64::consts::FRAC_PI_6), "{v}");
}

#[test]
fn fabric_names_the_line_of_a_malformed_csv() {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("bad.csv");
    std::fs::write(&f, "nx,ny,fn,ft,l\n1,0,5,0,1\n0,0,5,0,1\n").unwrap();
    let out = disco().args(["fabric", "--contacts"]).arg(&f).args(["--format", "json"]).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("line 3"), "{err}");
    assert!(out.stdout.is_empty());
}

#[test]
fn check_lists_all_sixteen_tests_of_table_5_1() {
    let out = disco().args(["check", "campaigns/table-5-1.toml", "--format", "json"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    let rows = v.as_array().unwrap();
    assert_eq!(rows.len(), 16);
    let tests: Vec<&str> = rows.iter().map(|r| r["test"].as_str().unwrap()).collect();
    for t in ["1003", "1013", "1024", "1031", "501"] {
        assert!(tests.contains(&t), "{t} missing from {tests:?}");
    }
    for r in rows {
        for k in ["job", "test", "load_path", "mu", "kn_r"] {
            assert!(r.get(k).is_some(), "missing {k}");
        }
    }
    // 1003 and 1011 have the same parameters and sample: the check says 1011 repeats 1003. And
    // 1017's first stage is 1003's test: the check says they run it once.
    let err = String::from_utf8_lossy(&out.stderr);
    let notes: Vec<&str> = err.lines().filter(|l| l.starts_with("note: ")).collect();
    assert_eq!(notes.len(), 2, "{err}");
    assert!(notes[0].contains("test 1011") && notes[0].contains("of test 1003"), "{err}");
    assert!(notes[1].contains("test 1003 (job") && notes[1].contains("test 1017 (job") && notes[1].contains("(`shear`)"), "{err}");
}

#[test]
fn a_bad_campaign_gets_file_line_col_and_a_nonzero_exit() {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("bad.toml");
    std::fs::write(&f, "[campaign]\nname = \"x\"\n[material]\nmu = -1\n").unwrap();
    let out = disco().args(["check"]).arg(&f).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("bad.toml:4:"), "{err}");
}
