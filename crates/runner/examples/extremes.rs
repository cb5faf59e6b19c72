//! The extremes matrix, long version: every case, the table on stdout (Markdown).
//! `cargo run --release -p disco-runner --example extremes [-- --quick] [--only TEXT] [--seed S]`;
//! `scripts/extremes.sh` runs it.
//! `--seed S` sets the campaign seed of the job cases (the sample's realisation; default 3);
//! with `EXTREMES_TRACE=1` each job case prints σn's error at every extract on stderr. The quick cases are also a CI test (`tests/extremes.rs`).

#[path = "../tests/support/extremes.rs"]
mod extremes;

use std::time::Duration;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let quick = args.iter().any(|a| a == "--quick");
    let only = args.iter().position(|a| a == "--only").and_then(|i| args.get(i + 1)).cloned();
    let limit = args.iter().position(|a| a == "--limit").and_then(|i| args.get(i + 1)).and_then(|s| s.parse().ok()).unwrap_or(1800.0);
    if let Some(seed) = args.iter().position(|a| a == "--seed").and_then(|i| args.get(i + 1)).and_then(|s| s.parse().ok()) {
        extremes::set_seed(seed);
    }
    let ctx = extremes::Ctx::new(Duration::from_secs_f64(limit));
    let mut cases = extremes::cases();
    if let Some(o) = &only {
        cases.retain(|c| c.name.contains(o.as_str()) || c.group.contains(o.as_str()));
    }
    let rows = extremes::run_matrix(&cases, !quick, &ctx);
    print!("{}", extremes::table(&rows));
    let bad = rows.iter().filter(|r| !r.ok).count();
    eprintln!("{} cases, {} not as expected", rows.len(), bad);
    if bad > 0 {
        std::process::exit(1);
    }
}
