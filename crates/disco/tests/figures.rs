//! Every figure and the report, drawn from a real (small) campaign: two 200-disc pure-shear
//! jobs that store snapshots. The SVGs are checked for their parts, the PNGs decoded and
//! looked at (size, ink), and the report is opened in a real headless Chromium, which must
//! load it, lay out every figure, and take a screenshot that is not blank.
//!
//! Chromium is Debian's package (`.ci/run` installs it). Without it the browser test says so
//! and passes, unless DISCO_REQUIRE_BROWSER is set (as `.ci/run` does once it is installed).

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

fn bin() -> PathBuf {
    assert_cmd::cargo::cargo_bin("disco")
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// The campaign's database, run once for all tests of this file.
fn database() -> &'static Path {
    static DB: OnceLock<(tempfile::TempDir, PathBuf)> = OnceLock::new();
    &DB.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let toml = dir.path().join("figs.toml");
        std::fs::write(
            &toml,
            r#"
[campaign]
name = "figs"
seed = 5
fidelity = "draft"
description = "two small shear tests for the figure tests"
[sample]
distribution = "thesis-1000"
discs = 200
[material]
kn_r = 3.75e10
[extract]
every = 1000
snapshots = [0.004]
[load_paths.shear]
stages = [{ name = "shear", strain_rate = { e12 = 1.0e-6 }, servo = { s11 = "sigma_n", s22 = "sigma_n" }, end = { eps_t = 0.012 } }]
[[matrix]]
load_path = "shear"
mu = [0.25, 0.5]
"#,
        )
        .unwrap();
        let db = dir.path().join("figs.sqlite");
        let out = Command::new(bin()).args(["run", s(&toml), "--db", s(&db), "--workers", "2"]).output().unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        (dir, db)
    })
    .1
}

/// `disco ARGS` in a new directory; expects success; returns the directory and the file.
fn draw(args: &[&str], file: &str) -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(bin()).current_dir(dir.path()).args(args).args(["-o", file]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{args:?}: {err}");
    let p = dir.path().join(file);
    assert!(p.is_file(), "{args:?} wrote no {file}: {err}");
    (dir, p)
}

fn texts(svg: &str) -> Vec<String> {
    svg.split("<text").skip(1).filter_map(|t| Some(t[t.find('>')? + 1..t.find("</text>")?].trim().to_string())).collect()
}

/// Width, height and the share of pixels that are not white.
fn png_ink(p: &Path) -> (u32, u32, f64) {
    let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(p).unwrap()));
    let mut r = dec.read_info().unwrap();
    let mut buf = vec![0; r.output_buffer_size().unwrap()];
    let info = r.next_frame(&mut buf).unwrap();
    let ch = info.color_type.samples();
    let px = &buf[..info.buffer_size()];
    let ink = px.chunks(ch).filter(|c| c.iter().take(3).any(|&v| v < 235)).count();
    (info.width, info.height, ink as f64 / (px.len() / ch) as f64)
}

fn job_of(mu: f64) -> String {
    let out = Command::new(bin()).args(["query", "--db", s(database()), "friction-angles", "--format", "json"]).output().unwrap();
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    v.as_array().unwrap().iter().find(|r| r["mu"].as_f64() == Some(mu)).unwrap()["job"].as_str().unwrap().to_string()
}

#[test]
fn rose_diagrams_have_four_quantities_per_extract_with_fits_and_coefficients() {
    let job = job_of(0.5);
    let (_d, p) = draw(&["plot", "--db", s(database()), "rose", "--job", &job, "--eps-t", "0.002,0.01"], "rose.svg");
    let svg = std::fs::read_to_string(&p).unwrap();
    let t = texts(&svg);
    for name in ["E(θ) contact normals", "fn(θ) mean normal force", "|ft(θ)| mean shear force", "μ(θ) = |ft/fn| mobilised (5.2)"] {
        assert_eq!(t.iter().filter(|x| *x == name).count(), 2, "{name} once per column: {t:?}");
    }
    assert_eq!(t.iter().filter(|x| x.starts_with("a = ") && x.contains("θa = ")).count(), 2, "a and θa in each E legend");
    assert_eq!(t.iter().filter(|x| x.starts_with("a_n = ")).count(), 2);
    assert_eq!(t.iter().filter(|x| x.starts_with("εt = ")).count(), 2, "one heading per chosen extract");
    // 36 bins: one wedge per non-empty bin and quantity (f̄n, f̄t, μ̄ skip empty bins).
    let wedges = svg.matches("<polygon").count();
    assert!((4 * 2 * 30..=4 * 2 * 36).contains(&wedges), "{wedges} wedges");

    let (_d, p) = draw(&["plot", "--db", s(database()), "rose", "--job", &job], "rose.png");
    let (w, h, ink) = png_ink(&p);
    assert_eq!(h, 2 * (4 * 350 + 70), "four rows at 2×");
    assert!(w == 2 * 2 * 300 || w == 2 * 3 * 300, "first, peak and last extract (peak and last may coincide): {w}");
    assert!((0.05..0.6).contains(&ink), "ink {ink}");

    let out = Command::new(bin()).args(["plot", "--db", s(database()), "rose", "--job", &job, "--eps-t", "0.5"]).output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("no extracts reaches εt = 0.5"), "{}", String::from_utf8_lossy(&out.stderr));
}

#[test]
fn force_chains_draw_every_disc_and_every_loaded_contact() {
    let job = job_of(0.25);
    let listed = Command::new(bin()).args(["query", "--db", s(database()), "snapshots", "--job", &job, "--format", "json"]).output().unwrap();
    let snaps: serde_json::Value = serde_json::from_slice(&listed.stdout).unwrap();
    let snaps = snaps.as_array().unwrap();
    assert_eq!(snaps.len(), 2, "one past εt = 0.004 and one at the stage end: {snaps:?}");
    // The configuration itself, as tables.
    let q = |extra: &[&str]| -> Vec<serde_json::Value> {
        let out = Command::new(bin()).args(["query", "--db", s(database()), "snapshot", "--job", &job, "--format", "json"]).args(extra).output().unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        serde_json::from_slice::<serde_json::Value>(&out.stdout).unwrap().as_array().unwrap().clone()
    };
    let discs = q(&[]);
    assert_eq!(discs.len(), 200);
    assert!(discs.iter().all(|d| d["r"].as_f64().unwrap() > 0.0));
    let first = snaps[0]["cycle"].as_u64().unwrap().to_string();
    let contacts = q(&["--at", &first, "--contacts"]);
    assert_eq!(contacts.len() as u64, snaps[0]["contacts"].as_u64().unwrap());
    assert!(contacts.iter().all(|c| c["i"].as_u64() < c["j"].as_u64()));
    let (_d, p) = draw(&["plot", "--db", s(database()), "forces", "--job", &job], "f.svg");
    let svg = std::fs::read_to_string(&p).unwrap();
    let t = texts(&svg);
    let note = t.iter().find(|x| x.contains("discs (")).unwrap();
    let loaded: usize = note.split(" loaded contacts").next().unwrap().rsplit(' ').next().unwrap().parse().unwrap();
    assert!(note.starts_with("200 discs"), "{note}");
    // Boundary discs are drawn twice (fill, outline), the others once.
    let nb: usize = note.split('(').nth(1).unwrap().split(' ').next().unwrap().parse().unwrap();
    assert_eq!(svg.matches("<circle").count(), 200 + nb);
    assert_eq!(svg.matches("<polyline").count(), loaded, "one line per loaded contact");
    assert!(loaded > 200, "{loaded} loaded contacts");
    let widths: Vec<u32> = svg
        .split("<polyline")
        .skip(1)
        .map(|x| x.split("stroke-width=\"").nth(1).unwrap().split('"').next().unwrap().parse().unwrap())
        .collect();
    assert_eq!(widths.iter().max(), Some(&7), "the largest force gets the widest line");
    assert!(widths.iter().filter(|w| **w <= 3).count() > loaded / 3, "most contacts carry less than half the largest force");

    let (_d, p) = draw(&["plot", "--db", s(database()), "forces", "--job", &job, "--eps-t", "0.004"], "f.png");
    let (w, _, ink) = png_ink(&p);
    assert_eq!(w, 2 * 860);
    assert!((0.05..0.7).contains(&ink), "ink {ink}");
}

#[test]
fn histories_and_overlays_draw_what_the_extracts_hold() {
    let job = job_of(0.5);
    let (_d, p) = draw(&["plot", "--db", s(database()), "history", "--job", &job], "h.svg");
    let t = texts(&std::fs::read_to_string(&p).unwrap());
    for title in ["Stress ratio", "Volumetric strain", "Anisotropy (3.47)", "Principal directions", "Coordination and void ratio", "Contact density (5.1)"] {
        assert!(t.iter().any(|x| x == title), "{title}: {t:?}");
    }
    for label in ["½(a + a_n + a_t)", "a_σ = |σt/σn| measured", "θa (contact normals)"] {
        assert!(t.iter().any(|x| x == label), "{label}");
    }
    let (_d, p) = draw(&["plot", "--db", s(database()), "history", "--job", &job, "--figure", "anisotropy"], "a.png");
    assert_eq!(png_ink(&p).0, 1600);

    let (_d, p) = draw(&["plot", "--db", s(database()), "overlay", "--y", "sin_phi"], "o.svg");
    let t = texts(&std::fs::read_to_string(&p).unwrap());
    assert!(t.iter().any(|x| x == "μ = 0.25") && t.iter().any(|x| x == "μ = 0.5"), "the legend names the varied μ: {t:?}");
}

/// Run chromium with `args` on `url`, at most 90 s; its stdout (via a file: a DOM dump
/// overflows a pipe that is only read at the end).
fn chromium(profile: &Path, args: &[&str], url: &str) -> Option<String> {
    let stdout = profile.with_extension("stdout");
    let exe = ["chromium", "chromium-browser"].into_iter().find(|c| Command::new(c).arg("--version").output().is_ok_and(|o| o.status.success()))?;
    let mut child = Command::new(exe)
        .args(["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run"])
        .args(["--disable-background-networking", "--disable-component-update", "--disable-sync"])
        .arg(format!("--user-data-dir={}", profile.display()))
        .args(args)
        .arg(url)
        .stdout(Stdio::from(std::fs::File::create(&stdout).unwrap()))
        .stderr(Stdio::null())
        .spawn()
        .ok()?;
    let t0 = Instant::now();
    loop {
        if child.try_wait().unwrap().is_some() {
            break;
        }
        if t0.elapsed() > Duration::from_secs(90) {
            let _ = child.kill();
            panic!("chromium {args:?} did not finish in 90 s");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    Some(std::fs::read_to_string(&stdout).unwrap())
}

#[test]
fn the_report_opens_in_a_real_browser_with_every_figure() {
    let (dir, html) = draw(&["report", "--db", s(database())], "report.html");
    let page = std::fs::read_to_string(&html).unwrap();
    assert!(!page.contains("src=\"http") && !page.contains("href=\"http") && !page.contains("<script"), "self-contained, no scripts");
    assert!(!page.contains("class=\"note missing\""), "a figure is missing: {}", page.split("class=\"note missing\">").nth(1).unwrap_or("").split("</p>").next().unwrap_or(""));
    // Friction angles, one overlay pair, and per job: history, roses, force chains.
    let svgs = page.matches("<svg").count();
    assert_eq!(svgs, 1 + 1 + 2 * 3, "{svgs} figures");
    for needle in ["Campaign figs", "two small shear tests", "How the numbers are obtained", "[extract]", "snapshots = [0.004]"] {
        assert!(page.contains(needle), "{needle}");
    }

    let url = format!("file://{}", html.display());
    let Some(dom) = chromium(&dir.path().join("p1"), &["--dump-dom"], &url) else {
        assert!(std::env::var_os("DISCO_REQUIRE_BROWSER").is_none(), "DISCO_REQUIRE_BROWSER is set but chromium is not installed");
        eprintln!("SKIPPED the browser check: chromium is not installed (apt-get install chromium)");
        return;
    };
    // The browser parsed the page: the same figures are in its DOM, each with its drawing.
    assert_eq!(dom.matches("<svg").count(), svgs, "figures in the browser's DOM");
    assert!(dom.matches("<polygon").count() > 100 && dom.matches("<circle").count() > 400);
    assert!(dom.contains("id=\"method\"") && dom.contains("</html>"));
    let shot = dir.path().join("shot.png");
    chromium(&dir.path().join("p2"), &["--window-size=1280,2000", &format!("--screenshot={}", shot.display())], &url).unwrap();
    let (w, h, ink) = png_ink(&shot);
    assert_eq!((w, h), (1280, 2000));
    assert!(ink > 0.03, "the screenshot is nearly blank (ink {ink})");
}
