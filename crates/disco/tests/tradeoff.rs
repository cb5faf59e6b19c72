//! The convergence study's quick mode end to end, as a user runs it: `scripts/tradeoff.sh
//! --quick DB` (campaigns/tradeoff-quick.toml into DB, its Markdown table and the
//! cost-against-error plot), then `disco tradeoff` reads the same DB back as JSON (the
//! reference first, every variant paired with it).

use std::path::PathBuf;
use std::process::Command;

use serde_json::Value;

fn bin() -> PathBuf {
    assert_cmd::cargo::cargo_bin("disco")
}

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

#[test]
fn the_quick_study_runs_and_its_table_pairs_every_variant_with_the_reference() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("q.sqlite");
    let out = Command::new(repo().join("scripts/tradeoff.sh"))
        .args(["--quick", db.to_str().unwrap(), "2"])
        .env("DISCO", bin())
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let md = String::from_utf8(out.stdout).unwrap();
    assert!(md.starts_with("| case | variant |") && md.contains("Δphi_late"), "{md}");
    assert!(md.contains("this run: ") && md.contains("plot: "), "{md}");
    let svg = dir.path().join("q.svg");
    let text = std::fs::read_to_string(&svg).unwrap();
    assert!(text.starts_with("<svg") && text.contains("Cost against error"));
    let out = Command::new(bin())
        .args(["tradeoff", "--db", db.to_str().unwrap(), "--format", "json", "--late", "0.02,0.04"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let rows: Vec<Value> = serde_json::from_slice(&out.stdout).unwrap();
    let names: Vec<&str> = rows.iter().map(|r| r["variant"].as_str().unwrap()).collect();
    assert_eq!(names.len(), 4, "{names:?}");
    assert_eq!(rows[0]["reference"], true);
    assert!(rows.iter().all(|r| r["case"] == "shear mu=0.5 kn_r=3.75e10 N=200" && r["n"] == 2));
    // Cost in disc-cycles follows the settings: against the reference (Δt/2, a quarter of the
    // rate), the campaign's rate at Δt = 0.2 costs about 1/8 (two variants), the draft settings
    // (1.25 Δt, twice the rate) about 1/20 — about, because each job runs until its measured εt
    // reaches 4%, and the servo's share of the strain does not scale with the rate (measured:
    // 0.036, 0.100, 0.104).
    let mut cost: Vec<f64> = rows.iter().map(|r| r["cost_ratio"].as_f64().unwrap()).collect();
    cost.sort_by(f64::total_cmp);
    let bands = [(0.025, 0.06), (0.07, 0.15), (0.07, 0.15), (1.0, 1.0)];
    for (c, (lo, hi)) in cost.iter().zip(bands) {
        assert!((lo..=hi).contains(c), "cost ratios {cost:?}, expected within {bands:?}");
    }
    // Every variant has its late-window difference from the reference, with a standard error.
    for r in &rows[1..] {
        assert!(r["phi_late_delta"].is_number() && r["phi_late_delta_se"].is_number(), "{r}");
    }
    // A bad quantity is refused with the list.
    let out = Command::new(bin()).args(["tradeoff", "--db", db.to_str().unwrap(), "--quantities", "speed"]).output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("unknown quantity `speed`"));
}
