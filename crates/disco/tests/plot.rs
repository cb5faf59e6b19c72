//! `disco plot` on a database whose results are known exactly: the jobs are run through the
//! runner's scheduler and store by a test executor that emits fixed extracts and summaries
//! (no physics, well under a second), then the program draws them and the SVG is checked for
//! the axis labels and for one marker per data point at the right place.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use assert_cmd::Command;
use disco_runner::scheduler::{self, Mode, RunConfig};
use disco_runner::{Campaign, Executor, Extract, JobError, JobSink, JobSpec, JobSummary, Store};
use serde_json::Value;

/// Extract k of every job: εt (not proportional to the cycle), σn varying so that σt is not
/// proportional to sin φ = |σt/σn|, and the void ratio.
const EPS_T: [f64; 6] = [0.0, 0.005, 0.012, 0.02, 0.03, 0.04];
const SIN_PHI: [f64; 6] = [0.10, 0.30, 0.38, 0.40, 0.41, 0.40];
const VOID: [f64; 6] = [0.20, 0.205, 0.212, 0.22, 0.224, 0.225];

/// φ_max = base + 20 μ with base 15 on `path-a` and 12 on `path-b`; φ_∞ = φ_max − 4, except
/// at μ = 0.1 where there is no steady state (null).
fn phi_max(path: &str, mu: f64) -> f64 {
    (if path == "path-a" { 15.0 } else { 12.0 }) + 20.0 * mu
}

struct Fixed;

impl Executor for Fixed {
    fn execute(&self, job: &JobSpec, _resume: Option<Vec<u8>>, sink: &mut dyn JobSink) -> Result<JobSummary, JobError> {
        for k in 0..EPS_T.len() {
            let sigma_n = -2.0e6 * (1.0 + 0.1 * k as f64);
            sink.extract(
                Extract {
                    cycle: 10 * k as u64,
                    eps_t: Some(EPS_T[k]),
                    sigma_n: Some(sigma_n),
                    sigma_t: Some(SIN_PHI[k] * sigma_n.abs()),
                    void_ratio: Some(VOID[k]),
                    ..Default::default()
                },
                Vec::new(),
            );
        }
        let max = phi_max(&job.load_path, job.material.mu);
        Ok(JobSummary {
            phi_max_deg: Some(max),
            phi_inf_deg: (job.material.mu != 0.1).then_some(max - 4.0),
            ..Default::default()
        })
    }
}

/// Five done jobs: μ = 0.1, 0.5, 1.0 on `path-a` and μ = 0.5, 1.0 on `path-b`.
fn database(dir: &Path) -> PathBuf {
    let toml = dir.join("plots.toml");
    std::fs::write(
        &toml,
        r#"
[campaign]
name = "plots"
seed = 1
fidelity = "draft"
[sample]
distribution = "thesis-1000"
[load_paths.path-a]
stages = [{ name = "run", end = { cycles = 50 } }]
[load_paths.path-b]
stages = [{ name = "run", end = { cycles = 50 } }]
[[matrix]]
load_path = "path-a"
mu = [0.1, 0.5, 1.0]
[[matrix]]
load_path = "path-b"
mu = [0.5, 1.0]
"#,
    )
    .unwrap();
    let campaign = Campaign::load(&toml, None).unwrap();
    let db = dir.join("plots.sqlite");
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
    rt.block_on(async {
        let store = Store::open(&db).await.unwrap();
        assert_eq!(store.submit(&campaign).await.unwrap(), 5);
        let cfg = RunConfig {
            workers: 1,
            checkpoint_secs: 3600.0,
            checkpoint_every: None,
            lease: Duration::from_secs(30),
            heartbeat: Duration::from_millis(200),
            stop_grace: Duration::from_secs(10),
            campaign: Some("plots".into()),
            mode: Mode::UntilDone,
            progress: false,
            stop: Arc::new(AtomicBool::new(false)),
        };
        let report = scheduler::run(&store, Arc::new(Fixed), cfg).await.unwrap();
        assert_eq!(report.done, 5);
        store.close().await.unwrap();
    });
    db
}

fn disco(cwd: &Path) -> Command {
    let mut c = Command::cargo_bin("disco").unwrap();
    c.current_dir(cwd);
    c
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Runs `disco ARGS` in `cwd`, expects success and "wrote FILE" on stderr, returns the SVG.
fn plot(cwd: &Path, args: &[&str], file: &Path) -> String {
    let out = disco(cwd).args(args).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{args:?}: {err}");
    assert!(err.contains(&format!("wrote {}", file.display())), "{err}");
    let svg = std::fs::read_to_string(cwd.join(file)).unwrap();
    assert!(svg.starts_with("<svg"), "{}", &svg[..svg.len().min(200)]);
    assert!(svg.trim_end().ends_with("</svg>"));
    svg
}

/// (cx, cy, r) of every `<circle>`, in document (drawing) order.
fn circles(svg: &str) -> Vec<(f64, f64, u32)> {
    let attr = |tag: &str, name: &str| -> f64 {
        let from = tag.find(&format!(" {name}=\"")).unwrap() + name.len() + 3;
        tag[from..from + tag[from..].find('"').unwrap()].parse().unwrap()
    };
    svg.split("<circle")
        .skip(1)
        .map(|t| {
            let tag = &t[..t.find("/>").unwrap()];
            (attr(tag, "cx"), attr(tag, "cy"), attr(tag, "r") as u32)
        })
        .collect()
}

/// The trimmed content of every `<text>` element.
fn texts(svg: &str) -> Vec<&str> {
    svg.split("<text").skip(1).filter_map(|t| Some(t[t.find('>')? + 1..t.find("</text>")?].trim())).collect()
}

/// Job ids in submission order (the first is `path-a`, μ = 0.1).
fn job_ids(cwd: &Path, db: &Path) -> Vec<String> {
    let out = disco(cwd).args(["query", "--db", s(db), "friction-angles", "--format", "json"]).output().unwrap();
    assert!(out.status.success());
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    v.as_array().unwrap().iter().map(|r| r["job"].as_str().unwrap().to_string()).collect()
}

fn near(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

#[test]
fn friction_angles_plot_phi_max_and_phi_inf_against_phi_mu_per_load_path() {
    let dir = tempfile::tempdir().unwrap();
    let db = database(dir.path());
    let svg = plot(dir.path(), &["plot", "--db", s(&db), "friction-angles"], Path::new("friction-angles.svg"));

    for text in [
        "interparticle friction angle φμ = atan μ (degrees)",
        "macroscopic friction angle φ (degrees)",
        "φ_max, path-a",
        "φ_∞, path-a",
        "φ_max, path-b",
        "φ_∞, path-b",
    ] {
        assert!(texts(&svg).contains(&text), "no text `{text}` in {:?}", texts(&svg));
    }
    // φ_max: one filled circle per job (5) plus one per legend entry (2); φ_∞: one triangle
    // per job that has it (4: μ = 0.1 has none) plus its legend's (2).
    let c = circles(&svg);
    let data: Vec<(f64, f64)> = c.iter().filter(|c| c.2 == 4).map(|c| (c.0, c.1)).collect();
    assert_eq!(data.len(), 5, "{c:?}");
    assert_eq!(c.iter().filter(|c| c.2 == 3).count(), 2);
    assert_eq!(svg.matches("<polygon").count(), 6);

    // Drawn per path, in φμ order: path-a at μ = 0.1, 0.5, 1.0, then path-b at 0.5, 1.0.
    // Horizontal positions follow atan μ in degrees (not μ), vertical ones φ_max.
    let deg = |mu: f64| mu.atan().to_degrees();
    let (x1, x2, x3) = (data[0].0, data[1].0, data[2].0);
    let want = (deg(0.5) - deg(0.1)) / (deg(1.0) - deg(0.1));
    assert!(near((x2 - x1) / (x3 - x1), want, 0.01), "x spacing {} ≠ {want}", (x2 - x1) / (x3 - x1));
    assert!(near(data[3].0, x2, 0.5) && near(data[4].0, x3, 0.5), "path-b shares the φμ positions");
    let y = |i: usize| data[i].1;
    let px_per_deg = (y(0) - y(2)) / (phi_max("path-a", 1.0) - phi_max("path-a", 0.1));
    assert!(px_per_deg > 5.0, "φ grows upwards: {px_per_deg} px/°");
    for (i, (path, mu)) in [("path-a", 0.5), ("path-b", 0.5), ("path-b", 1.0)].into_iter().enumerate() {
        let i = [1, 3, 4][i];
        let got = (y(0) - y(i)) / px_per_deg;
        let want = phi_max(path, mu) - phi_max("path-a", 0.1);
        assert!(near(got, want, 0.15), "{path} μ={mu}: {got}° above the first point, want {want}°");
    }
}

#[test]
fn extracts_plot_the_chosen_columns_against_the_chosen_column() {
    let dir = tempfile::tempdir().unwrap();
    let db = database(dir.path());
    let job = job_ids(dir.path(), &db).remove(0);
    let svg = plot(
        dir.path(),
        &[
            "plot",
            "--db",
            s(&db),
            "extracts",
            "--job",
            &job,
            "--x",
            "eps_t",
            "--y",
            "sin_phi,void_ratio",
            "-o",
            "h.svg",
        ],
        Path::new("h.svg"),
    );
    for text in ["eps_t", "sin_phi, void_ratio", "sin_phi = |σt/σn|", "void_ratio"] {
        assert!(texts(&svg).contains(&text), "no text `{text}` in {:?}", texts(&svg));
    }
    // One marker per extract and series, one line per series (+ its legend line).
    let c = circles(&svg);
    assert_eq!(c.len(), 12, "{c:?}");
    let mut lines: Vec<usize> = svg
        .split("<polyline")
        .skip(1)
        .filter(|t| t[..t.find("/>").unwrap()].contains("stroke-width=\"2\""))
        .map(|t| {
            let from = t.find("points=\"").unwrap() + 8;
            t[from..from + t[from..].find('"').unwrap()].split_whitespace().count()
        })
        .collect();
    lines.sort();
    assert_eq!(lines, vec![2, 2, 6, 6], "points of the series lines (the 2s are the legend's)");
    // Positions: x follows εt, the first series sin φ = |σt/σn| (not σt), the second e.
    let shape = |v: &[f64], i: usize| (v[i] - v[0]) / (v[3] - v[0]);
    let cx: Vec<f64> = c[..6].iter().map(|c| c.0).collect();
    let sy: Vec<f64> = c[..6].iter().map(|c| -c.1).collect();
    let ey: Vec<f64> = c[6..].iter().map(|c| -c.1).collect();
    for i in 0..6 {
        assert!(near(shape(&cx, i), shape(&EPS_T, i), 0.02), "x of extract {i}");
        assert!(near(shape(&sy, i), shape(&SIN_PHI, i), 0.03), "sin φ of extract {i}");
        assert!(near(shape(&ey, i), shape(&VOID, i), 0.03), "e of extract {i}");
    }
    // One vertical axis for both: e is where sin φ's scale puts it (within a pixel).
    let px = (sy[3] - sy[0]) / (SIN_PHI[3] - SIN_PHI[0]);
    for i in 0..6 {
        let want = sy[0] + px * (VOID[i] - SIN_PHI[0]);
        assert!(near(ey[i], want, 1.5), "e of extract {i} at {} px, want {want}", ey[i]);
    }
}

#[test]
fn extracts_default_to_the_stress_ratio_against_deviatoric_strain_in_a_file_named_after_the_job() {
    let dir = tempfile::tempdir().unwrap();
    let db = database(dir.path());
    let job = job_ids(dir.path(), &db).remove(0);
    let prefix = &job[..6];
    let file = PathBuf::from(format!("extracts-{prefix}.svg"));
    let svg = plot(dir.path(), &["plot", "--db", s(&db), "extracts", "--job", prefix], &file);
    assert!(texts(&svg).contains(&"eps_t") && texts(&svg).contains(&"sin_phi"), "{:?}", texts(&svg));
    assert!(svg.contains(&job), "the caption names the resolved job");
    assert_eq!(circles(&svg).len(), 6);
}

#[test]
fn an_unknown_column_names_it_lists_the_valid_ones_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let db = database(dir.path());
    let job = job_ids(dir.path(), &db).remove(0);
    for (axis, cols) in [("--y", "sin_phi,porosity"), ("--x", "porosity")] {
        let out = disco(dir.path())
            .args(["plot", "--db", s(&db), "extracts", "--job", &job, axis, cols, "-o", "bad.svg"])
            .output()
            .unwrap();
        assert!(!out.status.success());
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("unknown extract column `porosity`"), "{err}");
        let valid = err.split("valid columns: ").nth(1).unwrap_or_else(|| panic!("no list: {err}"));
        for c in ["cycle", "eps_t", "sigma_n", "sigma_t", "void_ratio", "a_n", "quasi_static", "sin_phi"] {
            assert!(valid.split(", ").any(|v| v.trim() == c), "{c} missing from {valid}");
        }
        assert!(!dir.path().join("bad.svg").exists());
    }
}

#[test]
fn a_missing_job_fails_as_disco_query_does_and_so_does_an_unknown_file_type() {
    let dir = tempfile::tempdir().unwrap();
    let db = database(dir.path());
    let query = disco(dir.path()).args(["query", "--db", s(&db), "extracts", "--job", "nosuch"]).output().unwrap();
    let plot = disco(dir.path()).args(["plot", "--db", s(&db), "extracts", "--job", "nosuch"]).output().unwrap();
    assert!(!query.status.success() && !plot.status.success());
    let err = String::from_utf8_lossy(&plot.stderr);
    assert!(err.contains("no job `nosuch`"), "{err}");
    assert_eq!(err, String::from_utf8_lossy(&query.stderr));
    assert!(!dir.path().join("extracts-nosuch.svg").exists());

    let out = disco(dir.path()).args(["plot", "--db", s(&db), "friction-angles", "-o", "fa.pdf"]).output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("ending in .svg or .png"));
    assert!(!dir.path().join("fa.pdf").exists());
}
