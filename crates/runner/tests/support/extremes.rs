//! The extremes matrix (issue 10): scenes at the edges of every setting, each of which must
//! either complete with results inside stated physical bounds, or stop with an error that
//! names its cause (and the cycle) — never NaN, a hang, a panic or a silently wrong number.
//!
//! Shared by the CI test (`tests/extremes.rs`, the quick cases) and the long version
//! (`examples/extremes.rs`, run by `scripts/extremes.sh`), which prints the matrix as a
//! Markdown table: case → outcome.
//!
//! Two kinds of case:
//! - **campaign jobs**: a campaign file (TOML text) parsed by the real parser — a value outside
//!   its stability range is refused there, with the reason — then run by the real executor
//!   ([`PhysicsExecutor`]) into an in-memory sink; the extracts are checked against the bounds.
//!   A *forced* job skips validation (its spec is edited after parsing) to show what the
//!   refused value would do.
//! - **engine scenes**: `disco_dem` directly, for settings a campaign does not expose
//!   (time-step fraction, global damping) and for degenerate scenes (no disc, one disc).

#![allow(dead_code)]

use std::collections::HashMap;
use std::path::Path;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use disco_dem::apparatus::control::{BoundaryMotion, Control};
use disco_dem::apparatus::measure::Measurement;
use disco_dem::apparatus::servo::{Component, Servo, suggested_gain};
use disco_dem::apparatus::stage::{EndCondition, Stage};
use disco_dem::apparatus::test::{Event, TestRun};
use disco_dem::prep::sample::{self, Sample};
use disco_dem::prep::sizes;
use disco_dem::{DiscType, Domain, Stiffness, World};
use disco_runner::executor::MakeSample;
use disco_runner::{Campaign, Executor, Extract, Histogram, JobError, JobSink, JobSpec, PhysicsExecutor, Snapshot, StageEvent};

/// What a case must end with.
#[derive(Debug, Clone, Copy)]
pub enum Expect {
    /// Completes, with every bound met.
    Done,
    /// Refused before running, the reason containing one of these words.
    Refused(&'static [&'static str]),
    /// Stops with an error containing one of these words (and naming a cycle).
    Fails(&'static [&'static str]),
    /// Either completes within bounds or stops with an error naming one of these causes.
    DoneOr(&'static [&'static str]),
    /// A value forced past its range: whatever it does is the refusal's evidence, but never
    /// a panic, a hang or a non-finite number.
    Evidence,
}

/// What a case ended with.
#[derive(Debug, Clone)]
pub enum Outcome {
    Done { measured: String, violated: Vec<String> },
    Refused(String),
    Failed(String),
    /// Ended early by design (the sample became dynamic), its data standing.
    Stopped(String),
    Panicked(String),
    TimedOut(f64),
}

impl Outcome {
    fn text(&self) -> String {
        match self {
            Outcome::Done { measured, violated } if violated.is_empty() => format!("done: {measured}"),
            Outcome::Done { measured, violated } => format!("done, **bounds violated**: {} ({measured})", violated.join("; ")),
            Outcome::Refused(m) => format!("refused: {m}"),
            Outcome::Failed(m) => format!("error: {m}"),
            Outcome::Stopped(m) => format!("stopped: {m}"),
            Outcome::Panicked(m) => format!("**panicked**: {m}"),
            Outcome::TimedOut(s) => format!("**timed out** after {s:.0} s"),
        }
    }
}

/// Bounds a completed loading job's extracts must meet.
#[derive(Debug, Clone, Copy)]
pub struct Bounds {
    /// Largest relative error of σn against the job's target, after the first 3 extracts.
    pub sigma_tol: f64,
    /// Range of φ_max, degrees.
    pub phi: (f64, f64),
    /// Range of the void ratio at every extract.
    pub void_ratio: (f64, f64),
    /// Range of the coordination number γ at every extract.
    pub gamma: (f64, f64),
}

impl Bounds {
    /// A dense sample sheared at μ ≥ 0.25 (small samples are noisy: ±10% in σn).
    pub const SHEAR: Bounds = Bounds { sigma_tol: 0.10, phi: (10.0, 60.0), void_ratio: (0.08, 0.45), gamma: (1.5, 6.0) };
    /// Frictionless discs: little strength.
    pub const FRICTIONLESS: Bounds = Bounds { sigma_tol: 0.10, phi: (0.0, 30.0), void_ratio: (0.08, 0.45), gamma: (1.5, 6.0) };

    fn text(&self) -> String {
        format!(
            "σn within {:.0}%, φ_max {:.0}–{:.0}°, e {}–{}, γ {}–{}",
            100.0 * self.sigma_tol,
            self.phi.0,
            self.phi.1,
            self.void_ratio.0,
            self.void_ratio.1,
            self.gamma.0,
            self.gamma.1
        )
    }
}

/// How a case runs.
pub enum Run {
    /// A campaign file (exactly one job) run by the real executor.
    Job { toml: String, bounds: Bounds },
    /// The same, with the job's spec edited after parsing and not checked (the value would be
    /// refused): what the refused value would do.
    Forced { toml: String, edit: Box<dyn Fn(&mut JobSpec) + Send + Sync>, bounds: Bounds },
    /// An engine scene.
    Scene(Box<dyn Fn(&Ctx) -> Outcome + Send + Sync>, String),
}

pub struct Case {
    pub group: &'static str,
    pub name: String,
    /// Part of the quick (CI) matrix; the long version runs every case.
    pub quick: bool,
    pub expect: Expect,
    pub run: Run,
}

/// One row of the table.
pub struct Row {
    pub group: &'static str,
    pub name: String,
    pub expected: String,
    pub outcome: Outcome,
    pub ok: bool,
    pub seconds: f64,
}

/// Shared between cases: prepared samples (by sample key), and the wall-time limit of a case.
pub struct Ctx {
    samples: Mutex<HashMap<String, Vec<u8>>>,
    scene_samples: Mutex<HashMap<String, Sample>>,
    pub limit: Duration,
}

impl Ctx {
    pub fn new(limit: Duration) -> Self {
        Ctx { samples: Mutex::default(), scene_samples: Mutex::default(), limit }
    }

    /// A prepared thesis-like sample of `n` discs at μ, made once per context.
    pub fn sample(&self, n: usize, mu: f64, seed: u64) -> Result<Sample, String> {
        let key = format!("{n}-{mu}-{seed}");
        if let Some(s) = self.scene_samples.lock().unwrap().get(&key) {
            return Ok(s.clone());
        }
        let sizes = sizes::scaled(&sizes::named("thesis-1000").unwrap(), n);
        let s = sample::prepare(&sample::SampleSpec::thesis(sizes, mu, seed)).map_err(|e| e.to_string())?;
        self.scene_samples.lock().unwrap().insert(key, s.clone());
        Ok(s)
    }
}

/// A sink that keeps everything in memory and stops the job at the case's deadline.
struct MemSink<'a> {
    ctx: &'a Ctx,
    extracts: Vec<Extract>,
    stages: Vec<StageEvent>,
    deadline: Instant,
}

impl JobSink for MemSink<'_> {
    fn extract(&mut self, e: Extract, _h: Vec<Histogram>) {
        self.extracts.push(e);
    }
    fn checkpoint(&mut self, _cycle: u64, _state: Vec<u8>) -> Result<(), JobError> {
        Ok(())
    }
    fn progress(&mut self, _cycle: u64, _total: u64) {}
    fn stage(&mut self, ev: StageEvent) {
        self.stages.push(ev);
    }
    fn snapshot(&mut self, _s: Snapshot) {}
    fn should_stop(&self) -> bool {
        Instant::now() > self.deadline
    }
    fn wants_checkpoint(&self, _cycle: u64) -> bool {
        false
    }
    fn sample(&mut self, key: &str, make: &mut MakeSample<'_>) -> Result<Vec<u8>, JobError> {
        if let Some(b) = self.ctx.samples.lock().unwrap().get(key) {
            return Ok(b.clone());
        }
        self.remake_sample(key, "", make)
    }
    fn remake_sample(&mut self, key: &str, _why: &str, make: &mut MakeSample<'_>) -> Result<Vec<u8>, JobError> {
        let b = make(self)?;
        self.ctx.samples.lock().unwrap().insert(key.to_string(), b.clone());
        Ok(b)
    }
}

/// The campaign seed of the job cases (it picks the sample's realisation); 3 unless
/// `set_seed` (the long version's `--seed`) changed it, to measure an edge over several
/// realisations.
static SEED: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(3);

/// Sets the campaign seed of the job cases built after this call.
pub fn set_seed(seed: u64) {
    SEED.store(seed, std::sync::atomic::Ordering::Relaxed);
}

/// A one-job campaign: `[sample]` and `[material]` lines, one stage, extracts every 500 cycles.
pub fn campaign(sample: &str, material: &str, stage: &str) -> String {
    let seed = SEED.load(std::sync::atomic::Ordering::Relaxed);
    format!(
        r#"[campaign]
name = "extremes"
seed = {seed}
# The settings the extremes matrix was measured with (the standard preset before issue 9).
fidelity = "draft"
[numerics]
alpha = 0.03
[sample]
{sample}
[material]
{material}
[extract]
every = 500
[load_paths.p]
stages = [{{ {stage} }}]
[[matrix]]
load_path = "p"
"#
    )
}

/// The standard pure-shear stage of the matrix: σ11 = σ22 = σn held, εt to 3%.
pub fn shear(rate: &str) -> String {
    format!(r#"name = "shear", strain_rate = {{ e12 = {rate} }}, servo = {{ s11 = "sigma_n", s22 = "sigma_n" }}, end = {{ eps_t = 0.03 }}"#)
}

fn parse(toml: &str) -> Result<JobSpec, String> {
    let c = Campaign::parse(toml, Path::new("case.toml"), None).map_err(|e| e.to_string())?;
    c.check_with(&PhysicsExecutor).map_err(|e| e.to_string())?;
    match c.jobs.as_slice() {
        [j] => Ok(j.clone()),
        _ => Err(format!("the case's campaign has {} jobs, not 1", c.jobs.len())),
    }
}

fn run_job(ctx: &Ctx, job: &JobSpec, bounds: &Bounds) -> Outcome {
    let mut sink = MemSink { ctx, extracts: Vec::new(), stages: Vec::new(), deadline: Instant::now() + ctx.limit };
    match PhysicsExecutor.execute(job, None, &mut sink) {
        Ok(summary) => {
            let dynamic = sink.stages.iter().find_map(|s| s.end_reason.as_ref().filter(|r| r.starts_with("dynamic")).map(|r| (r.clone(), s.end_cycle)));
            if let Some((r, cycle)) = dynamic {
                return Outcome::Stopped(format!("the sample became {r} at cycle {}", cycle.unwrap_or_default()));
            }
            check_extracts(job, &sink.extracts, &sink.stages, summary.phi_max_deg, bounds)
        }
        Err(JobError::Interrupted) => Outcome::TimedOut(ctx.limit.as_secs_f64()),
        Err(e) => Outcome::Failed(e.to_string()),
    }
}

/// The bounds on a finished job's extracts; the measured values for the table.
fn check_extracts(job: &JobSpec, ex: &[Extract], stages: &[StageEvent], phi_max: Option<f64>, b: &Bounds) -> Outcome {
    let mut bad = Vec::new();
    let target = job.sample.sigma_n;
    if ex.is_empty() {
        bad.push("no extracts".to_string());
    }
    for e in ex {
        let core = [e.sigma_11, e.sigma_22, e.sigma_12, e.eps_t, e.void_ratio, e.gamma];
        if core.iter().any(|x| x.is_none_or(|v| !v.is_finite())) {
            bad.push(format!("cycle {}: a stress, strain, void ratio or γ is missing or not finite", e.cycle));
            break;
        }
    }
    let errs: Vec<f64> = ex.iter().filter_map(|e| e.sigma_n).map(|s| (s - target).abs() / target.abs()).collect();
    if std::env::var_os("EXTREMES_TRACE").is_some() {
        let t: Vec<String> = ex.iter().filter_map(|e| Some(format!("{}:{:.1}%@{:.4}", e.cycle, 100.0 * (e.sigma_n? - target).abs() / target.abs(), e.eps_t?))).collect();
        eprintln!("TRACE σn errors: {}", t.join(" "));
    }
    // The first extracts of a long stage carry the start-up transient.
    let skip = if errs.len() >= 10 { 3 } else { 0 };
    let worst = errs.iter().skip(skip).copied().fold(0.0, f64::max);
    if worst > b.sigma_tol {
        bad.push(format!("σn off its target by {:.1}% (limit {:.0}%)", 100.0 * worst, 100.0 * b.sigma_tol));
    }
    let mut sorted = errs.clone();
    sorted.sort_by(f64::total_cmp);
    let median = sorted.get(sorted.len() / 2).copied().unwrap_or(f64::NAN);
    match phi_max {
        Some(p) if p >= b.phi.0 && p <= b.phi.1 => {}
        p => bad.push(format!("φ_max {} outside {:.0}–{:.0}°", p.map_or("none".into(), |x| format!("{x:.1}°")), b.phi.0, b.phi.1)),
    }
    let range = |f: fn(&Extract) -> Option<f64>| {
        ex.iter().filter_map(f).fold((f64::MAX, f64::MIN), |(lo, hi), x| (lo.min(x), hi.max(x)))
    };
    let (e_lo, e_hi) = range(|e| e.void_ratio);
    if e_lo < b.void_ratio.0 || e_hi > b.void_ratio.1 {
        bad.push(format!("void ratio {e_lo:.3}–{e_hi:.3} outside {}–{}", b.void_ratio.0, b.void_ratio.1));
    }
    let (g_lo, g_hi) = range(|e| e.gamma);
    if g_lo < b.gamma.0 || g_hi > b.gamma.1 {
        bad.push(format!("γ {g_lo:.2}–{g_hi:.2} outside {}–{}", b.gamma.0, b.gamma.1));
    }
    let sin_phi_max = ex.iter().filter_map(|e| Some((e.sigma_t? / e.sigma_n?).abs())).fold(0.0, f64::max);
    if sin_phi_max >= 1.0 {
        bad.push(format!("sin φ reached {sin_phi_max:.3}"));
    }
    let end = stages.iter().rev().find_map(|s| s.end_reason.clone()).unwrap_or_default();
    let eps = ex.last().and_then(|e| e.eps_t).unwrap_or(f64::NAN);
    let measured = format!(
        "{} extracts to εt {:.3} ({end}), φ_max {:.1}°, σn within {:.1}% (median {:.1}%), e {e_lo:.3}–{e_hi:.3}, γ {g_lo:.2}–{g_hi:.2}",
        ex.len(),
        eps,
        phi_max.unwrap_or(f64::NAN),
        100.0 * worst,
        100.0 * median
    );
    Outcome::Done { measured, violated: bad }
}

fn run_case(ctx: &Ctx, case: &Case) -> Outcome {
    match &case.run {
        Run::Job { toml, bounds } => match parse(toml) {
            Err(e) => Outcome::Refused(e),
            Ok(job) => run_job(ctx, &job, bounds),
        },
        Run::Forced { toml, edit, bounds } => {
            let c = match Campaign::parse(toml, Path::new("case.toml"), None) {
                Ok(c) => c,
                Err(e) => return Outcome::Refused(format!("(the unedited campaign) {e}")),
            };
            let mut job = c.jobs[0].clone();
            edit(&mut job);
            job.id = job.identity();
            run_job(ctx, &job, bounds)
        }
        Run::Scene(f, _) => f(ctx),
    }
}

fn expected_text(case: &Case) -> String {
    let bounds = match &case.run {
        Run::Job { bounds, .. } | Run::Forced { bounds, .. } => bounds.text(),
        Run::Scene(_, b) => b.clone(),
    };
    match case.expect {
        Expect::Done => format!("done: {bounds}"),
        Expect::Refused(w) => format!("refused ({})", w.join(" / ")),
        Expect::Fails(w) => format!("error ({})", w.join(" / ")),
        Expect::DoneOr(w) => format!("done ({bounds}) or error ({})", w.join(" / ")),
        Expect::Evidence => "forced past its range: anything but a panic, a hang or NaN".into(),
    }
}

fn acceptable(expect: Expect, o: &Outcome) -> bool {
    let has = |m: &str, w: &[&str]| w.iter().any(|k| m.to_lowercase().contains(&k.to_lowercase()));
    let names_cycle = |m: &str| m.contains("cycle");
    match (expect, o) {
        (Expect::Done | Expect::DoneOr(_), Outcome::Done { violated, .. }) => violated.is_empty(),
        (Expect::Refused(w), Outcome::Refused(m)) => has(m, w),
        (Expect::Fails(w) | Expect::DoneOr(w), Outcome::Failed(m) | Outcome::Stopped(m)) => has(m, w) && names_cycle(m),
        (Expect::Evidence, Outcome::Done { violated, .. }) => !violated.iter().any(|v| v.contains("not finite")),
        (Expect::Evidence, Outcome::Failed(m) | Outcome::Stopped(m)) => names_cycle(m),
        _ => false,
    }
}

/// Run `cases` in order (the quick ones only unless `all`), printing each row to stderr as
/// it finishes.
pub fn run_matrix(cases: &[Case], all: bool, ctx: &Ctx) -> Vec<Row> {
    let mut rows = Vec::new();
    for case in cases.iter().filter(|c| all || c.quick) {
        let t = Instant::now();
        let outcome = match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| run_case(ctx, case))) {
            Ok(o) => o,
            Err(p) => Outcome::Panicked(
                p.downcast_ref::<String>().cloned().or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string())).unwrap_or_default(),
            ),
        };
        let ok = acceptable(case.expect, &outcome);
        let row = Row {
            group: case.group,
            name: case.name.clone(),
            expected: expected_text(case),
            outcome,
            ok,
            seconds: t.elapsed().as_secs_f64(),
        };
        eprintln!("{} {} / {}: {} ({:.1} s)", if row.ok { "ok  " } else { "FAIL" }, row.group, row.name, row.outcome.text(), row.seconds);
        rows.push(row);
    }
    rows
}

/// The matrix as a Markdown table.
pub fn table(rows: &[Row]) -> String {
    let mut s = String::from("| group | case | expected | outcome | ok | s |\n|---|---|---|---|---|---|\n");
    for r in rows {
        let cell = |t: &str| t.replace('|', "\\|").replace('\n', " ");
        s.push_str(&format!(
            "| {} | {} | {} | {} | {} | {:.1} |\n",
            r.group,
            cell(&r.name),
            cell(&r.expected),
            cell(&r.outcome.text()),
            if r.ok { "✓" } else { "✗" },
            r.seconds
        ));
    }
    s
}

// ---------------------------------------------------------------------------------------
// Engine scenes.

/// Pure shear of a prepared `n`-disc sample (μ = 0.5) at the thesis's rate (strain 5e-7 per
/// cycle at the standard step) to εt = `to`, after `setup` changed the world; bounds on every
/// measurement.
fn shear_scene(ctx: &Ctx, n: usize, to: f64, damping: f64, setup: impl Fn(&mut World) -> Result<(), String>) -> Outcome {
    let s = match ctx.sample(n, 0.5, 3) {
        Ok(s) => s,
        Err(e) => return Outcome::Failed(e),
    };
    let Sample { mut world, apparatus, .. } = s;
    let crit = world.critical_time_step().0;
    let dt_standard = 0.2 * crit;
    if let Err(e) = setup(&mut world) {
        return Outcome::Refused(e);
    }
    let sigma_n = -2.0e6;
    let dt = world.params().dt;
    // The executor's loading stage of the campaign shear `e12 = 5.0e-7`: σ11 = σ22 = σn held,
    // ε̇12 = 5e-7 per cycle of the standard step; integral time and extract spacing fixed in time.
    let rate = 5e-7 / dt_standard;
    let stage = Stage {
        name: "pure shear".into(),
        control: Control {
            rate: [[0.0, rate], [rate, 0.0]],
            servos: vec![Servo::hold(Component::S11, sigma_n), Servo::hold(Component::S22, sigma_n)],
            gain: suggested_gain(sigma_n, 3.75e10, dt),
            integral_cycles: (1000.0 * dt_standard / dt).round() as u64, track_cycles: 0,
            motion: BoundaryMotion::Responsive,
            affine: false,
        },
        until: vec![EndCondition::DeviatoricStrain(to)],
        max_cycles: 10_000_000,
        extract_every: (2000.0 * dt_standard / dt).round() as u64,
        relax: None,
        mu: None,
        damping: Some(disco_dem::engine::damping::Damping::absolute(damping)),
        dynamic: None,
    };
    let stages = vec![stage];
    let mut run = match TestRun::new(world, apparatus, stages, vec![]) {
        Ok(r) => r,
        Err(e) => return Outcome::Refused(e.to_string()),
    };
    let start = run.cycle();
    let mut ms: Vec<Measurement> = Vec::new();
    let deadline = Instant::now() + ctx.limit;
    loop {
        if Instant::now() > deadline {
            return Outcome::TimedOut(ctx.limit.as_secs_f64());
        }
        match run.advance(10_000) {
            Err(e) => return Outcome::Failed(e.to_string()),
            Ok(Event::Extract(m)) => ms.push(*m),
            Ok(Event::Finished(_)) => break,
            Ok(_) => {}
        }
    }
    let mut bad = Vec::new();
    let worst = ms.iter().skip(3).map(|m| (m.stress_inv.sigma_n - sigma_n).abs() / sigma_n.abs()).fold(0.0, f64::max);
    if worst > 0.1 {
        bad.push(format!("σn off by {:.1}%", 100.0 * worst));
    }
    let finite = ms.iter().all(|m| m.stress.iter().flatten().chain(m.strain.iter().flatten()).all(|x| x.is_finite()));
    if !finite {
        bad.push("a stress or strain is not finite".into());
    }
    let sin_phi = ms.iter().map(|m| (m.stress_inv.sigma_t / m.stress_inv.sigma_n).abs()).fold(0.0, f64::max);
    if !(0.1..0.9).contains(&sin_phi) {
        bad.push(format!("sin φ_max {sin_phi:.3} outside 0.1–0.9"));
    }
    let e = ms.last().map_or(f64::NAN, |m| m.packing.void_ratio);
    if !(0.08..0.45).contains(&e) {
        bad.push(format!("void ratio {e:.3} outside 0.08–0.45"));
    }
    let measured = format!(
        "{} cycles to εt {to}, φ_max {:.1}°, σn within {:.1}%, e {e:.3}",
        run.world.cycle() - start,
        sin_phi.asin().to_degrees(),
        100.0 * worst
    );
    Outcome::Done { measured, violated: bad }
}

const SCENE_BOUNDS: &str = "σn within 10%, sin φ_max 0.1–0.9, e 0.08–0.45, all finite";

fn scene(f: impl Fn(&Ctx) -> Outcome + Send + Sync + 'static, bounds: &str) -> Run {
    Run::Scene(Box::new(f), bounds.to_string())
}

/// Discs at rest or in free flight: nothing may move but what flies, nothing may become NaN.
fn free_scene(n: usize) -> Outcome {
    let mut w = match World::new(vec![DiscType::thesis(1.0, 0.5)], Domain::Open) {
        Ok(w) => w,
        Err(e) => return Outcome::Refused(e.to_string()),
    };
    for k in 0..n {
        w.add_disc(3.0 * k as f64, 0.0, 0);
        w.set_velocity(k, [if k % 2 == 0 { 0.0 } else { 1.0 }, 0.0]);
    }
    let before = w.discs().kin.clone();
    if let Err(e) = w.run(10_000) {
        return Outcome::Failed(e.to_string());
    }
    let t = 10_000.0 * w.params().dt;
    let mut bad = Vec::new();
    for (a, b) in before.iter().zip(&w.discs().kin) {
        if ((b.x - a.x) - a.vx * t).abs() > 1e-9 || b.y != a.y || b.vx != a.vx || b.vy != 0.0 {
            bad.push(format!("disc moved from ({}, {}) to ({}, {})", a.x, a.y, b.x, b.y));
            break;
        }
    }
    Outcome::Done { measured: format!("{n} disc(s), 10 000 cycles, {} pairs", w.pairs().len()), violated: bad }
}

fn material_scene(density: f64, stiffness: f64) -> Outcome {
    let t = DiscType { density, stiffness: Stiffness::KnR(stiffness), ..DiscType::thesis(1.0, 0.5) };
    match World::new(vec![t], Domain::Open) {
        Ok(mut w) => {
            w.add_disc(0.0, 0.0, 0);
            w.add_disc(1.99, 0.0, 0);
            match w.run(1000) {
                Ok(()) => Outcome::Done { measured: "ran".into(), violated: vec!["a zero density or stiffness was accepted".into()] },
                Err(e) => Outcome::Failed(e.to_string()),
            }
        }
        Err(e) => Outcome::Refused(e.to_string()),
    }
}

// ---------------------------------------------------------------------------------------
// The cases.

fn job(group: &'static str, name: impl Into<String>, quick: bool, expect: Expect, toml: String, bounds: Bounds) -> Case {
    Case { group, name: name.into(), quick, expect, run: Run::Job { toml, bounds } }
}

const THESIS: &str = r#"distribution = "thesis-1000""#;

fn forced(group: &'static str, name: impl Into<String>, quick: bool, toml: String, edit: impl Fn(&mut JobSpec) + Send + Sync + 'static) -> Case {
    Case { group, name: name.into(), quick, expect: Expect::Evidence, run: Run::Forced { toml, edit: Box::new(edit), bounds: Bounds::SHEAR } }
}

fn scene_case(group: &'static str, name: impl Into<String>, quick: bool, expect: Expect, bounds: &str, f: impl Fn(&Ctx) -> Outcome + Send + Sync + 'static) -> Case {
    Case { group, name: name.into(), quick, expect, run: scene(f, bounds) }
}

/// A stability range checked as a campaign or the engine would, before anything runs.
fn range(r: Result<(), disco_dem::engine::stability::Refusal>) -> Result<(), String> {
    r.map_err(|e| e.reason)
}

const RUNS: &[&str] = &["non-finite", "overlap", "moved", "servo", "dynamic", "not converge"];

/// The whole matrix, quick cases first within each group.
pub fn cases() -> Vec<Case> {
    use disco_dem::engine::stability;
    let mut v = Vec::new();
    let n = |k: usize| format!("{THESIS}\ndiscs = {k}");
    let mu = |m: f64| format!("mu = {m:?}");
    let std_shear = shear("5.0e-7");
    let std = campaign(&n(50), &mu(0.5), &std_shear);
    let refused = |w: &'static [&'static str]| Expect::Refused(w);

    // Friction.
    v.push(job("μ", "μ = 0", true, Expect::Done, campaign(&n(50), &mu(0.0), &std_shear), Bounds::FRICTIONLESS));
    v.push(job("μ", "μ = 10", true, Expect::Done, campaign(&n(50), &mu(10.0), &std_shear), Bounds::SHEAR));
    v.push(job("μ", "μ = inf", true, refused(&["finite"]), campaign(&n(50), "mu = inf", &std_shear), Bounds::SHEAR));

    // Sample size.
    v.push(job("N", "empty sample (`radii = []`)", true, refused(&["empty"]), campaign("radii = []", &mu(0.5), &std_shear), Bounds::SHEAR));
    for k in [0usize, 1, 2, 10] {
        v.push(job("N", format!("N = {k}"), true, refused(&["discs"]), campaign(&n(k), &mu(0.5), &std_shear), Bounds::SHEAR));
    }
    v.push(forced("N", "N = 10, forced", true, std.clone(), |j| j.sample.discs = Some(10)));
    let small = Bounds { sigma_tol: 0.15, ..Bounds::SHEAR };
    v.push(job("N", "N = 20", true, Expect::Done, campaign(&n(20), &mu(0.5), &std_shear), small));
    v.push(job("N", "N = 50", true, Expect::Done, std.clone(), Bounds::SHEAR));
    for k in [100usize, 1000, 10_000] {
        v.push(job("N", format!("N = {k}"), false, Expect::Done, campaign(&n(k), &mu(0.5), &std_shear), Bounds::SHEAR));
    }
    v.push(job("N", "N = 2 000 000", true, refused(&["discs"]), campaign(&n(2_000_000), &mu(0.5), &std_shear), Bounds::SHEAR));
    for k in [1000usize, 100_000] {
        v.push(scene_case("N", format!("N = {k}, dense periodic packing, 2000 cycles"), k <= 1000, Expect::Done, "no error, |Σmv| ≤ 1e-9 Σm|v|, finite stress", move |_| periodic_scene(k)));
    }
    v.push(scene_case("N", "empty world (0 discs)", true, Expect::Done, "no error, nothing moves", |_| free_scene(0)));
    v.push(scene_case("N", "one disc", true, Expect::Done, "no error, moves only by its velocity", |_| free_scene(1)));
    v.push(scene_case("N", "two discs in free flight", true, Expect::Done, "no error, move only by their velocities", |_| free_scene(2)));

    // Material.
    v.push(scene_case("material", "density 0", true, refused(&["density"]), "refused", |_| material_scene(0.0, 3.75e10)));
    v.push(scene_case("material", "stiffness 0", true, refused(&["stiffness"]), "refused", |_| material_scene(1.0, 0.0)));
    v.push(job("material", "density 0 (campaign)", true, refused(&["density"]), campaign(&n(50), "mu = 0.5\ndensity = 0.0", &std_shear), Bounds::SHEAR));
    v.push(job("material", "kn·r = 0 (campaign)", true, refused(&["kn_r"]), campaign(&n(50), "mu = 0.5\nkn_r = 0.0", &std_shear), Bounds::SHEAR));
    v.push(job("material", "kn·r = 1e300", true, refused(&["cycles"]), campaign(&n(50), "mu = 0.5\nkn_r = 1e300", &std_shear), Bounds::SHEAR));

    // Stiffness kn·r: at the thesis's σn (cycles scaled by √(kn·r / 3.75e10) where ≥ 1), and at
    // the thesis's σn/kn·r (σn scaled with kn·r).
    let stiff = |k: &str, sn: &str, scale: f64, discs: usize| {
        campaign(&format!("{}\nsigma_n = {sn}", n(discs)), &format!("mu = 0.5\nkn_r = {k}"), &std_shear.replace("\"sigma_n\"", sn))
            .replace("load_path = \"p\"\n", &format!("load_path = \"p\"\ncycles_scale = {scale}\n"))
    };
    for (k, sn, scale, expect, quick) in [
        ("3.75e8", "-2.0e6", 1.0, refused(&["overlap"]), true),
        ("3.75e8", "-2.0e4", 1.0, Expect::Done, true),
        ("3.75e9", "-2.0e5", 1.0, Expect::Done, true),
        ("3.75e11", "-2.0e6", 3.1623, Expect::Done, true),
        ("3.75e11", "-2.0e7", 3.1623, refused(&["absorb"]), true),
        // Rate 5e-8 per cycle against the default gain 2.67e-8: 1.9 × (measured over seeds 1–5:
        // σn 7.5–12.1% off, one sample not prepared).
        ("3.75e12", "-2.0e6", 10.0, refused(&["cannot hold"]), false),
        ("3.75e13", "-2.0e6", 31.623, refused(&["compact"]), true),
        ("3.75e13", "-2.0e9", 31.623, refused(&["absorb"]), true),
    ] {
        // Stiff 50-disc samples are noisier (σn 12% off at 3.75e12, median 2%).
        v.push(job("kn·r", format!("kn·r = {k}, σn = {sn}"), quick, expect, stiff(k, sn, scale, 50), Bounds { sigma_tol: 0.15, ..Bounds::SHEAR }));
    }
    v.push(job("kn·r", "kn·r = 3.75e11, σn = −2.0e7, 400 discs", false, Expect::Done, stiff("3.75e11", "-2.0e7", 3.1623, 400), Bounds::SHEAR));
    v.push(job("kn·r", "kn·r = 3.75e12 without cycles_scale", true, refused(&["cycles_scale"]), campaign(&n(50), "mu = 0.5\nkn_r = 3.75e12", &std_shear), Bounds::SHEAR));
    v.push(forced("kn·r", "kn·r = 3.75e11, σn = −2.0e7, forced", false, stiff("3.75e11", "-2.0e6", 3.1623, 50), |j| {
        j.sample.sigma_n = -2.0e7;
        for st in &mut j.stages {
            if let Some(s) = &mut st.servo {
                s.s11 = Some(-2.0e7);
                s.s22 = Some(-2.0e7);
            }
        }
    }));
    v.push(forced("kn·r", "kn·r = 3.75e13, σn = −2.0e6, forced", false, stiff("3.75e11", "-2.0e6", 3.1623, 50), |j| {
        j.material.kn_r = 3.75e13;
        j.cycles_scale = 31.623;
    }));

    // Confining stress σn.
    for (sn, expect, quick) in [
        ("-2.0e4", refused(&["compact"]), true),
        ("-6.0e4", refused(&["compact"]), true),
        // The thesis's rate at the default gain 2.67e-7 is 1.9 × the gain: refused by the rate
        // rule (measured: σn up to 18.7% off); the same σn with a stronger servo is below.
        ("-2.0e5", refused(&["cannot hold"]), true),
        ("-2.0e6", Expect::Done, true),
        ("-3.5e6", refused(&["absorb"]), true),
        ("-6.0e6", refused(&["absorb"]), true),
        ("-2.0e8", refused(&["overlap"]), true),
        ("0.0", refused(&["< 0"]), true),
    ] {
        let st = std_shear.replace("\"sigma_n\"", sn);
        v.push(job("σn", format!("σn = {sn}"), quick, expect, campaign(&format!("{}\nsigma_n = {sn}", n(50)), &mu(0.5), &st), Bounds::SHEAR));
    }
    for (sn, quick) in [(-2.0e4, false), (-3.5e6, true), (-6.0e6, true), (-2.0e7, false), (-2.0e8, true)] {
        v.push(forced("σn", format!("σn = {sn:e}, forced"), quick, std.clone(), move |j| {
            j.sample.sigma_n = sn;
            for st in &mut j.stages {
                if let Some(s) = &mut st.servo {
                    s.s11 = Some(sn);
                    s.s22 = Some(sn);
                }
            }
        }));
    }

    // K0 of the prepared sample.
    for (k0, expect) in [
        ("0.2", refused(&["k0", "0.5–2"])),
        ("0.5", Expect::DoneOr(RUNS)),
        ("1.5", Expect::Done),
        ("2.0", Expect::DoneOr(RUNS)),
        ("5.0", refused(&["0.5–2"])),
    ] {
        v.push(job("K0", format!("K0 = {k0}"), true, expect, campaign(&format!("{}\nk0 = {k0}", n(50)), &mu(0.5), &std_shear), Bounds::SHEAR));
    }
    for (k0, expect) in [("2.0", Expect::DoneOr(RUNS)), ("3.0", refused(&["0.5–2"]))] {
        v.push(job("K0", format!("K0 = {k0}, 400 discs"), false, expect, campaign(&format!("{}\nk0 = {k0}", n(400)), &mu(0.5), &std_shear), Bounds::SHEAR));
    }
    v.push(forced("K0", "K0 = 5, forced", false, std.clone(), |j| j.sample.k0 = 5.0));

    // Radius ratio (inline distributions).
    for (name, radii, quick) in [
        ("1 (monodisperse), 50 discs", "[{ r = 1.0, n = 50 }]", true),
        ("2, 50 discs", "[{ r = 1.0, n = 25 }, { r = 0.5, n = 25 }]", true),
        ("10, 80 discs", "[{ r = 1.0, n = 40 }, { r = 0.1, n = 40 }]", true),
        ("10, 400 discs", "[{ r = 1.0, n = 200 }, { r = 0.1, n = 200 }]", false),
        ("50", "[{ r = 1.0, n = 40 }, { r = 0.02, n = 40 }]", true),
    ] {
        let expect = if name == "50" { refused(&["radius"]) } else { Expect::DoneOr(RUNS) };
        v.push(job("radius ratio", format!("rmax/rmin = {name}"), quick, expect, campaign(&format!("radii = {radii}"), &mu(0.5), &std_shear), Bounds::SHEAR));
    }

    // Time-step fraction (engine scenes on the 50-disc sample; the range, then the run).
    for f in [0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.9, 1.0] {
        let expect = if f <= stability::MAX_TIME_STEP_FRACTION { Expect::Done } else { refused(&["fraction", "critical", "servo"]) };
        v.push(scene_case("Δt", format!("time-step fraction {f}"), true, expect, SCENE_BOUNDS, move |ctx| {
            shear_scene(ctx, 50, 0.03, 0.03, move |w| {
                range(stability::time_step_fraction(f))?;
                w.set_time_step_fraction(f).map_err(|e| e.to_string())
            })
        }));
    }
    for f in [0.4, 0.5, 0.9, 1.05, 1.5] {
        v.push(scene_case("Δt", format!("time-step fraction {f}, forced"), true, Expect::Evidence, "", move |ctx| {
            shear_scene(ctx, 50, 0.03, 0.03, move |w| {
                let crit = w.critical_time_step().0;
                w.set_time_step_unchecked(f * crit);
                Ok(())
            })
        }));
    }

    // Global damping α (fraction of 2/Δt_crit) while shearing, f = 0.2.
    for d in [0.0, 0.03, 0.3, 1.0, 4.9, 6.0, 20.0] {
        let expect = if d * 0.2 < 1.0 { Expect::Done } else { refused(&["reverse"]) };
        v.push(scene_case("α", format!("global damping {d} × 2/Δt_crit"), true, expect, SCENE_BOUNDS, move |ctx| {
            shear_scene(ctx, 50, 0.03, d, move |_| range(stability::global_damping(d, 0.2, 1.0)))
        }));
    }
    for d in [6.0, 20.0] {
        v.push(scene_case("α", format!("global damping {d} × 2/Δt_crit, forced"), true, Expect::Evidence, "", move |ctx| shear_scene(ctx, 50, 0.03, d, |_| Ok(()))));
    }

    // Contact damping β (time units, cn = β kn); ζ = β/Δt_crit with Δt_crit = 8.4e-6 here,
    // accepted up to ζ = 0.367 at the standard step.
    for (b, expect) in [
        ("0.0", Expect::Done),
        ("1.0e-6", Expect::Done),
        ("3.0e-6", Expect::Done),
        ("8.0e-6", refused(&["critical contact damping"])),
        ("0.05", refused(&["critical contact damping"])),
    ] {
        v.push(job("β", format!("β = {b}"), true, expect, campaign(&n(50), &format!("mu = 0.5\nbeta = {b}"), &std_shear), Bounds::SHEAR));
    }
    for b in [8.0e-6, 2.0e-5, 3.0e-5, 1.0e-4, 0.05] {
        v.push(forced("β", format!("β = {b:e}, forced"), true, std.clone(), move |j| j.material.beta = Some(b)));
    }

    // Loading rate (strain per cycle at the standard step).
    for (r, expect) in [
        ("5.0e-7", Expect::Done),
        ("1.0e-6", Expect::Done),
        // The edge: 0.75 × the default gain 2.67e-6 (`stability::MAX_RATE_OVER_GAIN`).
        ("2.0e-6", Expect::Done),
        ("3.0e-6", refused(&["cannot hold"])),
        ("5.0e-6", refused(&["cannot hold"])),
        ("2.0e-5", refused(&["cannot hold"])),
        ("1.0e-2", refused(&["overlap"])),
    ] {
        v.push(job("rate", format!("ε̇12 = {r} per cycle"), true, expect, campaign(&n(50), &mu(0.5), &shear(r)), Bounds::SHEAR));
    }
    // σn = −2e5 at the thesis's rate with stronger servos (rate/gain 1.0, 0.75, 0.5), and at
    // half the rate with the default gain (0.94): the edge of the rate rule on a soft sample.
    for (r, g, expect, quick) in [
        ("5.0e-7", "5.0e-7", refused(&["cannot hold"]), false),
        ("5.0e-7", "6.67e-7", Expect::Done, false),
        ("5.0e-7", "1.0e-6", Expect::Done, true),
        ("2.5e-7", "2.67e-7", refused(&["cannot hold"]), false),
    ] {
        let st = format!(r#"name = "shear", strain_rate = {{ e12 = {r} }}, servo = {{ s11 = -2.0e5, s22 = -2.0e5, gain = {g} }}, end = {{ eps_t = 0.03 }}"#);
        v.push(job("σn", format!("σn = -2.0e5, ε̇12 = {r}, gain {g}"), quick, expect, campaign(&format!("{}\nsigma_n = -2.0e5", n(50)), &mu(0.5), &st), Bounds::SHEAR));
    }
    for r in [3.0e-6, 4.0e-6, 5.0e-6, 2.0e-5, 1.0e-4, 1.0e-3, 1.0e-2] {
        v.push(forced("rate", format!("ε̇12 = {r:e} per cycle, forced"), true, std.clone(), move |j| j.stages[0].strain_rate.e12 = r));
    }
    // Rate dependence below the thesis's rate, and on a larger sample.
    // (At 50 discs the slower rates are refused: the responsive boundary would absorb them.)
    for (k, r) in [(50, "2.5e-7"), (50, "1.25e-7"), (400, "5.0e-7"), (400, "2.5e-7"), (400, "1.25e-7"), (400, "2.0e-6")] {
        let expect = if k == 50 { refused(&["absorb"]) } else { Expect::DoneOr(RUNS) };
        v.push(job("rate", format!("ε̇12 = {r} per cycle, {k} discs"), false, expect, campaign(&n(k), &mu(0.5), &shear(r)), Bounds::SHEAR));
    }
    v.push(job("σn", "σn = -6.0e6, 400 discs", false, Expect::Done, campaign(&format!("{}\nsigma_n = -6.0e6", n(400)), &mu(0.5), &std_shear.replace("\"sigma_n\"", "-6.0e6")), Bounds::SHEAR));
    // Strain control without a servo: biaxial compression, up to where it goes dynamic.
    for (r, quick) in [("-1.0e-6", true), ("-1.0e-4", true), ("-5.0e-4", true)] {
        let st = format!(r#"name = "compress", strain_rate = {{ e11 = {r}, e22 = {r} }}, end = {{ cycles = 20000 }}"#);
        let b = Bounds { sigma_tol: f64::INFINITY, phi: (0.0, 90.0), void_ratio: (0.02, 0.45), gamma: (1.5, 8.0) };
        v.push(job("rate", format!("isotropic compression ε̇ = {r} per cycle, no servo"), quick, Expect::DoneOr(RUNS), campaign(&n(50), &mu(0.5), &st), b));
    }

    // Servo gain (strain per cycle at 100% stress error).
    for (g, expect) in [
        ("1.0e-6", refused(&["too weak"])),
        ("3.0e-6", Expect::Done),
        ("1.0e-5", Expect::Done),
        ("3.0e-5", refused(&["overshoots"])),
        ("0.5", refused(&["overshoots"])),
    ] {
        let st = format!(r#"name = "shear", strain_rate = {{ e12 = 5.0e-7 }}, servo = {{ s11 = "sigma_n", s22 = "sigma_n", gain = {g} }}, end = {{ eps_t = 0.03 }}"#);
        v.push(job("gain", format!("servo gain {g} per cycle"), true, expect, campaign(&n(50), &mu(0.5), &st), Bounds::SHEAR));
    }
    for g in [1.0e-7, 1.0e-6, 3.0e-5, 1.0e-3, 0.5] {
        v.push(forced("gain", format!("servo gain {g:e} per cycle, forced"), true, std.clone(), move |j| {
            if let Some(s) = &mut j.stages[0].servo {
                s.gain = Some(g);
            }
        }));
    }
    v
}

fn periodic_scene(n: usize) -> Outcome {
    let mut w = match disco_dem::prep::bench::dense_sample(n, 1) {
        Ok(w) => w,
        Err(e) => return Outcome::Failed(e.to_string()),
    };
    if let Err(e) = w.run(2000) {
        return Outcome::Failed(e.to_string());
    }
    let d = w.discs();
    let types = w.types();
    let p = d.momentum(types);
    let scale: f64 = d.kin.iter().zip(&d.ty).map(|(k, &t)| types[t as usize].mass() * k.vx.hypot(k.vy)).sum();
    let s = disco_dem::prep::packing::cell_stress(&w);
    let mut bad = Vec::new();
    if p[0].hypot(p[1]) > 1e-9 * scale.max(f64::MIN_POSITIVE) {
        bad.push(format!("momentum {p:?} against Σm|v| = {scale:e}"));
    }
    if !s.iter().flatten().all(|x| x.is_finite()) || s[0][0] >= 0.0 {
        bad.push(format!("stress {s:?}"));
    }
    Outcome::Done { measured: format!("{} discs, {} pairs, σ11 = {:.3e}, |Σmv|/Σm|v| = {:.1e}", d.len(), w.pairs().len(), s[0][0], p[0].hypot(p[1]) / scale), violated: bad }
}
