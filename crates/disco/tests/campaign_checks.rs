//! What `disco check` refuses, through the real program (issue 10): everything knowable from
//! a campaign file is checked before anything runs or is stored — non-finite values, values
//! outside their stability ranges (with the reason), sizes no machine can hold — and job ids
//! of radii-CSV samples hash the file's contents, wherever `disco` is started.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

use serde_json::Value;

fn bin() -> PathBuf {
    assert_cmd::cargo::cargo_bin("disco")
}

fn disco_in(dir: &Path, args: &[&str]) -> Output {
    Command::new(bin()).current_dir(dir).args(args).output().unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A one-job campaign with `sample`, `material` and a stage of `stage` (inline tables).
fn campaign(sample: &str, material: &str, stage: &str, extra: &str) -> String {
    format!(
        r#"[campaign]
name = "checks"
[sample]
{sample}
[material]
{material}
[load_paths.p]
stages = [{{ {stage} }}]
{extra}
[[matrix]]
load_path = "p"
fidelity = "draft"
"#
    )
}

const SAMPLE: &str = r#"distribution = "thesis-1000"
discs = 50"#;
const SHEAR: &str = r#"name = "shear", strain_rate = { e12 = 5.0e-7 }, servo = { s11 = "sigma_n", s22 = "sigma_n" }, end = { eps_t = 0.03 }"#;

/// `disco check` of `text` written to `c.toml` in a fresh folder: (success, stderr, folder).
fn check(text: &str) -> (bool, String, tempfile::TempDir) {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("c.toml"), text).unwrap();
    let o = disco_in(dir.path(), &["check", "c.toml", "--format", "json"]);
    (o.status.success(), stderr(&o), dir)
}

/// `disco check` refuses `text` with `file:line:col` at the line holding `at`, and every word
/// of `words` in the message.
fn refused(text: &str, at: &str, words: &[&str]) {
    let (ok, err, _dir) = check(text);
    assert!(!ok, "accepted:\n{text}");
    let line = text.lines().position(|l| l.contains(at)).expect("the marker is in the file") + 1;
    assert!(err.contains(&format!("c.toml:{line}:")), "expected c.toml:{line}:…, got: {err}");
    for w in words {
        assert!(err.contains(w), "expected `{w}` in: {err}");
    }
    assert!(!err.contains("panicked") && !err.contains("backtrace"), "{err}");
}

fn ids(out: &Output) -> Vec<String> {
    assert!(out.status.success(), "{}", stderr(out));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    v.as_array().unwrap().iter().map(|r| r["job"].as_str().unwrap().to_string()).collect()
}

// ---- Part 2, item 1: job identity of radii-CSV samples.

fn csv_campaign(dir: &Path, csv: &str) -> PathBuf {
    let text = campaign(&format!("distribution = \"{csv}\""), "mu = 0.5", SHEAR, "");
    let f = dir.join("c.toml");
    std::fs::write(&f, text).unwrap();
    f
}

const RADII: &str = "radius,count\n1.0,30\n0.6,30\n";

#[test]
fn a_csv_sample_has_one_id_wherever_disco_is_started() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("radii.csv"), RADII).unwrap();
    let f = csv_campaign(dir.path(), "radii.csv");
    let here = ids(&disco_in(dir.path(), &["check", "c.toml", "--format", "json"]));
    let abs = f.canonicalize().unwrap();
    let from_root = ids(&disco_in(Path::new("/"), &["check", abs.to_str().unwrap(), "--format", "json"]));
    let sub = dir.path().join("sub");
    std::fs::create_dir(&sub).unwrap();
    let relative = ids(&disco_in(&sub, &["check", "../c.toml", "--format", "json"]));
    assert_eq!(here, from_root);
    assert_eq!(here, relative);
}

#[test]
fn a_csv_sample_is_identified_by_its_contents_not_its_name() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("radii.csv"), RADII).unwrap();
    csv_campaign(dir.path(), "radii.csv");
    let before = ids(&disco_in(dir.path(), &["check", "c.toml", "--format", "json"]));
    // The same radii under another name: the same job.
    std::fs::write(dir.path().join("other.csv"), RADII).unwrap();
    csv_campaign(dir.path(), "other.csv");
    assert_eq!(ids(&disco_in(dir.path(), &["check", "c.toml", "--format", "json"])), before);
    // Edited radii: another job.
    std::fs::write(dir.path().join("other.csv"), "radius,count\n1.0,30\n0.6,31\n").unwrap();
    assert_ne!(ids(&disco_in(dir.path(), &["check", "c.toml", "--format", "json"])), before);
}

#[test]
fn a_daemon_started_elsewhere_runs_a_csv_job_after_the_file_is_gone() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("radii.csv"), "radius,count\n1.0,15\n0.7,15\n").unwrap();
    let text = campaign(
        r#"distribution = "radii.csv""#,
        "mu = 0.5",
        r#"name = "shear", strain_rate = { e12 = 5.0e-7 }, servo = { s11 = "sigma_n", s22 = "sigma_n" }, end = { eps_t = 0.002 }"#,
        "",
    );
    std::fs::write(dir.path().join("c.toml"), text).unwrap();
    let o = disco_in(dir.path(), &["submit", "c.toml", "--db", "r.sqlite"]);
    assert!(o.status.success(), "{}", stderr(&o));
    std::fs::remove_file(dir.path().join("radii.csv")).unwrap();
    let db = dir.path().join("r.sqlite");
    let elsewhere = tempfile::tempdir().unwrap();
    let mut daemon = Command::new(bin())
        .current_dir(elsewhere.path())
        .args(["daemon", "--db", db.to_str().unwrap(), "--workers", "1"])
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let t = Instant::now();
    let status = loop {
        let o = disco_in(elsewhere.path(), &["status", "--db", db.to_str().unwrap(), "--format", "json"]);
        let v: Value = serde_json::from_slice(&o.stdout).unwrap_or(Value::Null);
        let s = v[0]["status"].as_str().unwrap_or("").to_string();
        if s == "done" || s == "failed" || t.elapsed() > Duration::from_secs(120) {
            break (s, v[0]["error"].clone());
        }
        std::thread::sleep(Duration::from_millis(300));
    };
    // SIGTERM: the daemon stops cleanly.
    unsafe_kill_term(daemon.id());
    daemon.wait().unwrap();
    assert_eq!(status.0, "done", "the job needed its CSV: {:?}", status.1);
}

fn unsafe_kill_term(pid: u32) {
    Command::new("kill").args(["-TERM", &pid.to_string()]).status().unwrap();
}

// ---- Part 2, item 13: check accepts what run then fails on.

#[test]
fn non_finite_strain_rates_are_refused_where_they_are_written() {
    for v in ["nan", "inf", "-inf"] {
        let st = SHEAR.replace("e12 = 5.0e-7", &format!("e12 = {v}"));
        refused(&campaign(SAMPLE, "mu = 0.5", &st, ""), "e12 =", &["`e12` must be a finite number"]);
    }
}

#[test]
fn too_few_discs_are_refused_by_check() {
    for n in [1, 2, 3, 10] {
        refused(&campaign(&format!("distribution = \"thesis-1000\"\ndiscs = {n}"), "mu = 0.5", SHEAR, ""), "discs =", &["at least 20 discs"]);
    }
}

#[test]
fn an_unknown_distribution_is_refused_with_the_known_ones() {
    refused(&campaign(r#"distribution = "thesis-100""#, "mu = 0.5", SHEAR, ""), "distribution", &["unknown size distribution", "thesis-1000"]);
}

#[test]
fn bad_radii_csvs_are_refused_with_their_own_line() {
    let cases: [(&[u8], &str); 5] = [
        (b"radius,count\n1.0,30\n\xff\xfe,3\n", "radii.csv:3: not UTF-8"),
        (b"radius,count\n1.0,30\n-1.0,30\n", "radii.csv:3: radius must be a finite number > 0, got -1"),
        (b"radius,count\n1.0,30\nNaN,30\n", "radii.csv:3: radius must be a finite number > 0, got NaN"),
        (b"", "no discs in the distribution"),
        (b"radius,count\n", "no discs in the distribution"),
    ];
    for (bytes, msg) in cases {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("radii.csv"), bytes).unwrap();
        let text = campaign(r#"distribution = "radii.csv""#, "mu = 0.5", SHEAR, "");
        std::fs::write(dir.path().join("c.toml"), &text).unwrap();
        let o = disco_in(dir.path(), &["check", "c.toml"]);
        let err = stderr(&o);
        assert!(!o.status.success(), "accepted {bytes:?}");
        assert!(err.contains("c.toml:4:16") && err.contains(msg), "expected c.toml:4:16 and `{msg}`: {err}");
        // `run` refuses it the same way and stores nothing.
        let o = disco_in(dir.path(), &["run", "c.toml", "--db", "x.sqlite"]);
        assert!(!o.status.success() && stderr(&o).contains(msg));
        assert!(!dir.path().join("x.sqlite").exists(), "a database was created for an invalid campaign");
    }
}

// ---- Part 2, item 7: campaign parsing.

#[test]
fn stage_settings_on_a_use_stage_are_refused_not_dropped() {
    for (key, value) in [("mu", "0.2"), ("relax", "true"), ("extract_every", "100"), ("stop_if_dynamic", "false")] {
        let extra = format!(
            "[load_paths.twice]\n[[load_paths.twice.stages]]\nuse = \"p\"\ntimes = 2\n{key} = {value}\n"
        );
        let text = campaign(SAMPLE, "mu = 0.5", SHEAR, &extra).replace("load_path = \"p\"\n", "load_path = \"twice\"\n");
        refused(&text, &format!("{key} = {value}"), &[&format!("`{key}` on a stage with `use`"), "set it on the stages of load path `p`"]);
    }
}

#[test]
fn non_finite_values_and_zero_times_are_refused() {
    let inf_end = SHEAR.replace("eps_t = 0.03", "eps_t = inf");
    refused(&campaign(SAMPLE, "mu = 0.5", &inf_end, ""), "eps_t = inf", &["`eps_t` must be a finite number"]);
    let inf_gain = SHEAR.replace("s22 = \"sigma_n\" }", "s22 = \"sigma_n\", gain = inf }");
    refused(&campaign(SAMPLE, "mu = 0.5", &inf_gain, ""), "gain = inf", &["`gain` must be a finite number"]);
    let nan_mu = format!("{SHEAR}, mu = nan");
    refused(&campaign(SAMPLE, "mu = 0.5", &nan_mu, ""), "mu = nan", &["`mu` must be a finite number"]);
    refused(&campaign(SAMPLE, "mu = 0.5\nkn_r = inf", SHEAR, ""), "kn_r = inf", &["`kn_r` must be a finite number"]);
    let extra = "[load_paths.none]\n[[load_paths.none.stages]]\nuse = \"p\"\ntimes = 0\n";
    refused(&campaign(SAMPLE, "mu = 0.5", SHEAR, extra), "times = 0", &["`times` must be ≥ 1"]);
}

/// The tables other issues added to a campaign (`[slurm]`, `[extract] snapshots`) are checked
/// by `check` as well, where they are written; valid ones pass.
#[test]
fn slurm_and_snapshot_settings_are_checked_where_they_are_written() {
    let with = |extra: &str| format!("{}{extra}", campaign(SAMPLE, "mu = 0.5", SHEAR, ""));
    for v in ["inf", "nan", "0.0", "-5.0"] {
        refused(&with(&format!("[slurm]\ncheckpoint_secs = {v}\n")), "checkpoint_secs =", &["[slurm]: checkpoint_secs must be a finite number > 0"]);
    }
    refused(&with("[slurm]\ntime = \"forever\"\n"), "time =", &["[slurm]:"]);
    refused(&with("[slurm]\nmem = \"lots\"\n"), "mem =", &["[slurm]:"]);
    refused(&with("[slurm]\nwalltime = \"01:00:00\"\n"), "walltime", &["unknown field `walltime`"]);
    let (ok, err, _d) = check(&with("[slurm]\ntime = \"01:00:00\"\ncheckpoint_secs = 300\nmem = \"2G\"\n"));
    assert!(ok, "a valid [slurm] table is refused: {err}");
    let snap = |v: &str| campaign(SAMPLE, "mu = 0.5", SHEAR, &format!("[extract]\nsnapshots = {v}"));
    refused(&snap("\"bogus\""), "snapshots =", &["`snapshots` must be"]);
    refused(&snap("0"), "snapshots =", &["`snapshots` must be"]);
    refused(&snap("[0.01, nan]"), "snapshots =", &["`snapshots`"]);
    for v in ["\"stage_end\"", "5", "[0.01, 0.02]"] {
        let (ok, err, _d) = check(&snap(v));
        assert!(ok, "snapshots = {v} refused: {err}");
    }
}

// ---- Part 2, item 14: resource bounds, refused before anything is allocated.

#[test]
fn sizes_no_machine_holds_are_refused_at_once() {
    let t = Instant::now();
    refused(&campaign(SAMPLE, "mu = 0.5", SHEAR, "[extract]\nbins = 100000000"), "bins = ", &["`bins` must be ≤ 3600"]);
    refused(&campaign(SAMPLE, "mu = 0.5\nkn_r = 1e300", SHEAR, ""), "kn_r = 1e300", &["× the cycles"]);
    refused(&campaign("distribution = \"thesis-1000\"\ndiscs = 4000000000", "mu = 0.5", SHEAR, ""), "discs =", &["`discs`: 4000000000 discs is above 1000000", "GB", "hours per million cycles"]);
    refused(&campaign("distribution = \"thesis-1000\"\ndiscs = 2000000", "mu = 0.5", SHEAR, ""), "discs =", &["2000000 discs is above 1000000"]);
    refused(&campaign("radii = [{ r = 1.0, n = 4000000000 }]", "mu = 0.5", SHEAR, ""), "radii =", &["add up to 4000000000 discs", "is above 1000000", "GB"]);
    let extra = "[load_paths.many]\n[[load_paths.many.stages]]\nuse = \"p\"\ntimes = 1000000000\n";
    refused(&campaign(SAMPLE, "mu = 0.5", SHEAR, extra), "times = 1000000000", &["expands to 1000000000 stages"]);
    let every = SHEAR.replace("end = {", "extract_every = 1, end = {");
    refused(&campaign(SAMPLE, "mu = 0.5", &every, ""), "extract_every = 1", &["extracts", "max_cycles"]);
    let big = "[[matrix]]\nload_path = \"p\"\nmu = [0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9]\nseed = [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]\n\
               sample_seed = [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]\nk0 = [1.0, 1.1, 1.2, 1.3, 1.4, 1.5, 1.6, 1.7, 1.8, 1.9]\n\
               cohesion = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]\nks_over_kn = [1, 0.9, 0.8, 0.7, 0.6, 0.5, 0.4, 0.3, 0.2, 0.1]\n";
    let (ok, err, _d) = check(&format!("{}{big}", campaign(SAMPLE, "mu = 0.5", SHEAR, "")));
    assert!(!ok && err.contains("c.toml:") && err.contains("expands to 1000000 jobs (10 × 10 × 10 × 1 × 10 × 10 × 10)"), "{err}");
    // All of it without allocating what was asked for.
    assert!(t.elapsed() < Duration::from_secs(20), "{:?}", t.elapsed());
}

#[test]
fn disco_fabric_refuses_an_absurd_bin_count() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("c.csv"), "nx,ny,fn,ft,l\n1,0,1,0,1\n0,1,2,0,1\n").unwrap();
    let o = disco_in(dir.path(), &["fabric", "--contacts", "c.csv", "--bins", "100000000000", "--format", "json"]);
    let err = stderr(&o);
    assert!(!o.status.success() && err.contains("100000000000 histogram bins is more than 1048576"), "{err}");
    assert!(!err.contains("panicked") && !err.contains("memory allocation"), "{err}");
}

// ---- Part 1: stability ranges, each refusal with its reason.

#[test]
fn unstable_damping_and_servo_gain_are_refused_with_the_reason() {
    refused(&campaign(SAMPLE, "mu = 0.5\nbeta = 0.05", SHEAR, ""), "beta = 0.05", &["critical contact damping", "use β ≤"]);
    let g = SHEAR.replace("s22 = \"sigma_n\" }", "s22 = \"sigma_n\", gain = 0.5 }");
    refused(&campaign(SAMPLE, "mu = 0.5", &g, ""), "gain = 0.5", &["overshoots", "per cycle"]);
    refused(&campaign(SAMPLE, "mu = 0.5", &SHEAR.replace("5.0e-7", "2.0e-5"), ""), "e12 = 2.0e-5", &["cannot hold the stress against this rate"]);
    refused(&campaign(&format!("{SAMPLE}\nsigma_n = -2.0e8"), "mu = 0.5", SHEAR, ""), "sigma_n = -2.0e8", &["overlap"]);
    refused(&campaign(&format!("{SAMPLE}\nk0 = 5.0"), "mu = 0.5", SHEAR, ""), "k0 = 5.0", &["outside 0.5–2"]);
    // A stiff material at the thesis's per-cycle rate outruns its servo unless its cycles
    // are scaled: kn·r = 3.75e12 is 18.75 × the gain, and still 1.9 × at `cycles_scale = 10`
    // (√ of the stiffness ratio; measured σn up to 12% off); the refusal names the scale that
    // runs (25), and 30 is accepted.
    let stiff = campaign(SAMPLE, "mu = 0.5\nkn_r = 3.75e12", SHEAR, "");
    refused(&stiff, "e12 = 5.0e-7", &["cycles_scale", "25.00 × the present one"]);
    let scale = |k: &str| stiff.replace("load_path = \"p\"\n", &format!("load_path = \"p\"\ncycles_scale = {k}\n"));
    refused(&scale("10"), "e12 = 5.0e-7", &["cannot hold", "2.50 × the present one"]);
    let (ok, err, _d) = check(&scale("30"));
    assert!(ok, "{err}");
}

/// A Slurm submission is checked as a local run is: nothing reaches sbatch (or the database)
/// that a task would refuse.
#[test]
fn a_slurm_submission_is_refused_like_a_local_run() {
    let dir = tempfile::tempdir().unwrap();
    let text = campaign(SAMPLE, "mu = 0.5\nbeta = 0.05", SHEAR, "");
    std::fs::write(dir.path().join("c.toml"), &text).unwrap();
    for cmd in ["submit", "run"] {
        for extra in [&["--dry-run"][..], &[][..]] {
            let mut args = vec![cmd, "c.toml", "--db", "x.sqlite", "--backend", "slurm"];
            args.extend_from_slice(extra);
            let o = disco_in(dir.path(), &args);
            let err = stderr(&o);
            assert!(!o.status.success() && err.contains("c.toml:8:8") && err.contains("critical contact damping"), "{args:?}: {err}");
            assert!(!dir.path().join("x.sqlite").exists(), "{args:?} created a database");
        }
    }
    let ok = campaign(SAMPLE, "mu = 0.5", SHEAR, "");
    std::fs::write(dir.path().join("c.toml"), &ok).unwrap();
    let o = disco_in(dir.path(), &["submit", "c.toml", "--db", "x.sqlite", "--backend", "slurm", "--dry-run"]);
    assert!(o.status.success() && String::from_utf8_lossy(&o.stdout).contains("#SBATCH"), "{}", stderr(&o));
}

/// The TOML block of the runner README's campaign example.
fn readme_campaign() -> String {
    let readme = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("../runner/README.md")).unwrap();
    let start = readme.find("```toml\n").unwrap() + 8;
    let end = start + readme[start..].find("```").unwrap();
    readme[start..end].to_string()
}

#[test]
fn the_runner_readme_example_passes_check() {
    let text = readme_campaign();
    assert!(text.contains("beta =") && text.contains("gain ="), "the example still shows both settings");
    let (ok, err, _d) = check(&text);
    assert!(ok, "the README's campaign is refused: {err}");
}
