//! The physics executor: a [`JobSpec`] becomes a prepared sample and a `disco_dem` test, run
//! in slices between which it checkpoints; every extract carries the fabric and force
//! anisotropy analysis of `disco_fabric`.
//!
//! Rates and cycle counts. Campaign strain rates are strain per cycle at the standard time
//! step (0.2 of the critical step (4.15)) of soft discs; `cycles_scale` (e.g. √10 for stiff
//! discs) divides them, and the job's numerical settings ([`crate::numerics::Numerics`], its
//! fidelity preset with the campaign's overrides) change the time step and the loading rate.
//! So the physical rate per unit time of a stage is
//!   ε̇ = rate / (0.2 Δt_crit) / cycles_scale × rate_factor,
//! and every cycle count (end conditions, ramps, extract intervals) is multiplied by
//!   (0.2 / dt_fraction) × cycles_scale / rate_factor,
//! so a stage covers the same strain, with the same number of extracts, at every setting.
//!
//! Determinism: the whole test state (`TestRun`: world, apparatus, stage position, pending
//! events) plus the extracts kept for the summary is the checkpoint; the test does not depend
//! on how its cycles are sliced, so a resumed job equals an uninterrupted one bit for bit.
//! Sample preparation is checkpointed the same way (its frictionless stages, a
//! [`Compacting`], or its friction stages, a [`Finishing`], in progress), so a kill during it
//! loses at most `--checkpoint-secs` of it and SIGTERM stops it within a slice.
//!
//! Stages that a job shares with others of its campaign (the same sample, settings and first
//! stages) are run once and taken by the others with their state: `shared.rs`.
//!
//! Progress (`disco status`): phase `preparing` counts the preparation's cycles (its total is
//! not known in advance: stages end on conditions), phase `loading` counts the test's cycles
//! from its start against the estimate of its stages.

use serde::{Deserialize, Serialize};

use disco_dem::apparatus::measure::{Measurement, contact_vectors, strain_invariants};
use disco_dem::engine::damping::Damping;
use disco_dem::apparatus::control::BoundaryMotion;
use disco_dem::prep::sample::{self, Compacting, Finishing, Frictionless, Sample};
use disco_dem::apparatus::servo::{Component, Servo, suggested_gain};
use disco_dem::apparatus::stage::{EndCondition, OnDynamic, Relax, Stage};
use disco_dem::apparatus::test::{EndReason, Event, TestRun};
use disco_dem::apparatus::control::Control;
use disco_dem::prep::sizes;
use disco_dem::engine::stability::{self, Refusal};
use disco_dem::{Domain, World};
use disco_fabric::ContactVector;

use crate::executor::{CheckError, Executor, JobError, JobSink, MakeSample, Phase};
use crate::results::{Extract, Histogram, JobSummary, StageEvent};
use crate::numerics::{self, FRAC_RATES};
use crate::snapshot::{self, Snapshot};
use crate::spec::{JobSpec, SAMPLE_FORMAT, StageSpec};
use crate::summary::summarise;

mod shared;
use shared::Sent;

/// Cycles per slice between checks of `should_stop`/`wants_checkpoint`, for 1000 discs or
/// fewer; larger samples take slices of [`SLICE_DISC_CYCLES`] disc-cycles (~0.1–0.2 s), so a
/// stop is never far away.
const SLICE: u64 = 500;
const SLICE_DISC_CYCLES: u64 = 500_000;
/// Time-step fraction the campaign's per-cycle rates refer to (and samples are made at).
const FRAC_STANDARD: f64 = FRAC_RATES;
/// Default disc density (thesis units).
const DENSITY: f64 = 1.0;
/// Servo integral time, cycles.
const SERVO_INTEGRAL_CYCLES: u64 = 1000;
/// Stage cycle cap when the campaign gives none.
const DEFAULT_MAX_CYCLES: u64 = 20_000_000;
/// Most extracts one job may store, counted up to each stage's cycle cap: the executor keeps
/// them for the summary and in every checkpoint (~0.7 kB each in memory, ~0.4 kB in a
/// checkpoint), so a million is 0.7 GB.
const MAX_EXTRACTS: u64 = 1_000_000;
/// Most histogram rows (extracts × bins) one job may store (~50 bytes each in the database).
const MAX_HISTOGRAM_ROWS: u64 = 50_000_000;

/// The test's state that is checkpointed.
#[derive(Serialize, Deserialize)]
struct State {
    run: TestRun,
    /// Extracts so far (for the summary at the end).
    extracts: Vec<Extract>,
    /// Cycle at which the loading (the first stage) started: the sample's age.
    load_start: u64,
    /// Cycle at which the current stage started.
    stage_start: u64,
    /// Best estimate of the job's total cycles.
    cycles_total: u64,
    /// What the job sent through its sink since its loading started, while it runs stages it
    /// shares with other jobs (`Some`), for them to send again ([`shared`]).
    sent: Option<Vec<Sent>>,
}

impl State {
    /// Send `item` through `sink`, and record it while the job runs shared stages.
    fn send(&mut self, sink: &mut dyn JobSink, item: Sent) -> Result<(), JobError> {
        match &mut self.sent {
            Some(log) => {
                item.clone().send(sink)?;
                log.push(item);
                Ok(())
            }
            None => item.send(sink),
        }
    }

    /// Send a snapshot (recorded encoded, as the database stores it).
    fn send_snapshot(&mut self, sink: &mut dyn JobSink, s: Snapshot) {
        match &mut self.sent {
            Some(log) => {
                log.push(Sent::Snapshot { cycle: s.cycle, stage: s.stage, data: s.encode() });
                sink.snapshot(s);
            }
            None => sink.snapshot(s),
        }
    }
}

/// A checkpoint's payload: the preparation of the job's sample in progress (its frictionless
/// stages, or its friction stages), or the test.
#[derive(Deserialize)]
enum Saved {
    Compacting(Box<Compacting>),
    Finishing(Box<Finishing>),
    Loading(Box<State>),
}

/// [`Saved`] by reference, for writing (the same encoding).
#[derive(Serialize)]
enum SavedRef<'a> {
    Compacting(&'a Compacting),
    Finishing(&'a Finishing),
    Loading(&'a State),
}

/// Where a checkpointed preparation resumes.
enum Resume {
    Compacting(Compacting),
    Finishing(Finishing),
}

fn save(s: SavedRef<'_>) -> Result<Vec<u8>, JobError> {
    postcard::to_stdvec(&s).map_err(fatal)
}

/// Cycles per slice for a sample of `discs`.
fn slice_for(discs: usize) -> u64 {
    (SLICE_DISC_CYCLES / discs.max(1) as u64).clamp(10, SLICE)
}

/// Runs jobs with the disco DEM engine.
#[derive(Debug, Default, Clone, Copy)]
pub struct PhysicsExecutor;

fn fatal(e: impl std::fmt::Display) -> JobError {
    JobError::Fatal(e.to_string())
}

/// Size distribution of a job's sample.
fn sizes_of(job: &JobSpec) -> Result<Vec<(f64, usize)>, JobError> {
    let s = &job.sample;
    let rows = if let Some(r) = &s.radii {
        r.iter().map(|c| (c.r, c.n as usize)).collect()
    } else if let Some(p) = &s.path {
        let text = std::fs::read_to_string(p).map_err(|e| fatal(format!("{}: {e}", p.display())))?;
        sizes::parse(&text).map_err(|e| fatal(format!("{}: {e}", p.display())))?
    } else {
        sizes::named(&s.source).map_err(fatal)?
    };
    Ok(match s.discs {
        Some(n) => sizes::scaled(&rows, n as usize),
        None => rows,
    })
}

/// The sample a job starts from: prepared at the standard step whatever the job's fidelity
/// (a static packing does not depend on the step it was made with, and sharing it keeps
/// fidelities comparable); the job's own step is set after loading.
fn sample_spec(job: &JobSpec) -> Result<sample::SampleSpec, JobError> {
    let mut spec = sample::SampleSpec::thesis(sizes_of(job)?, job.prep_mu(), job.sample.seed);
    spec.density = job.material.density.unwrap_or(DENSITY);
    spec.kn_r = job.material.kn_r;
    spec.ks_over_kn = job.material.ks_over_kn;
    spec.sigma_n = job.sample.sigma_n;
    spec.k0 = job.sample.k0;
    spec.time_step_fraction = FRAC_STANDARD;
    spec.validate().map_err(fatal)?;
    Ok(spec)
}

/// Prepared sample of a job, shared through the store by jobs with the same
/// [`JobSpec::sample_key`], made in two parts as `disco_dem` makes it: the frictionless
/// stages, which depend on neither μ nor K0 (most of a preparation's cycles), are stored on
/// their own and shared more widely, by every job whose sample differs only in those; the
/// friction stages finish the job's sample from them. Each part runs in slices between which
/// it checkpoints (resuming `resume`, a part checkpointed before) and stops when asked. A
/// stored sample or frictionless state that does not decode is made again and replaced.
fn prepared_sample(job: &JobSpec, sink: &mut dyn JobSink, resume: Option<Resume>) -> Result<Sample, JobError> {
    let spec = sample_spec(job)?;
    let key = job.sample_key();
    let base_key = frictionless_key(&spec);
    let slice = slice_for(spec.sizes.iter().map(|s| s.1).sum());
    let (mut compacting, mut finishing) = match resume {
        Some(Resume::Compacting(c)) => (Some(c), None),
        Some(Resume::Finishing(f)) => (None, Some(f)),
        None => (None, None),
    };
    let mut make_base = |sink: &mut dyn JobSink| -> Result<Vec<u8>, JobError> {
        let t = std::time::Instant::now();
        let mut c = match compacting.take() {
            Some(c) => {
                tracing::info!(cycle = c.cycle(), "frictionless stages of the sample resumed from their checkpoint");
                c
            }
            None => {
                sink.phase(Phase::Preparing, "placing discs");
                let stop = || sink.should_stop();
                match Compacting::new_until(&spec, &stop).map_err(fatal)? {
                    Some(c) => c,
                    None => return Err(JobError::Interrupted),
                }
            }
        };
        let f = in_slices(sink, &mut c, slice)?;
        tracing::info!(stage_cycles = ?f.stage_cycles, wall_s = t.elapsed().as_secs_f64(), "frictionless stages of the sample");
        postcard::to_stdvec(&f).map_err(fatal)
    };
    let mut make = |sink: &mut dyn JobSink| -> Result<Vec<u8>, JobError> {
        let t = std::time::Instant::now();
        let mut f = match finishing.take() {
            Some(f) => {
                tracing::info!(cycle = f.cycle(), "friction stages of the sample resumed from their checkpoint");
                f
            }
            None => Finishing::new(&spec, stored(sink, &base_key, &mut make_base)?).map_err(fatal)?,
        };
        let c0 = f.cycle();
        let s = in_slices(sink, &mut f, slice)?;
        tracing::info!(
            e0 = s.report.e0,
            gamma0 = s.report.gamma0,
            core_stress_ratio = s.report.core_stress_ratio,
            stage_cycles = ?s.report.stage_cycles,
            cycles = s.world.cycle() - c0,
            wall_s = t.elapsed().as_secs_f64(),
            "prepared sample"
        );
        postcard::to_stdvec(&s).map_err(fatal)
    };
    stored(sink, &key, &mut make)
}

/// Key of the frictionless part of a sample (`samples.key`), shared by every sample that
/// differs only in μ or K0.
fn frictionless_key(spec: &sample::SampleSpec) -> String {
    format!("frictionless-{}-v{SAMPLE_FORMAT}", crate::identity::hash_hex(&spec.frictionless_key(), 16))
}

/// The prepared-sample keys `job` takes, in order (the frictionless part and the job's sample
/// [`prepared_sample`] takes, then its shared stages if it has any), known before it runs:
/// the claim order keeps a worker off a job whose sample another worker of the process is
/// still making (`queue::claim`). A sample this executor would refuse yields its
/// [`JobSpec::sample_key`] alone.
pub fn sample_keys(job: &JobSpec) -> Vec<String> {
    let mut keys = match sample_spec(job) {
        Ok(spec) => vec![frictionless_key(&spec), job.sample_key()],
        Err(_) => vec![job.sample_key()],
    };
    // Then the stages it shares with other jobs, stored like a sample ([`shared`]).
    keys.extend(job.shared_stages.map(|k| shared::store_key(job, k)));
    keys
}

/// Number of discs of `job`'s sample, if its size distribution resolves.
pub fn disc_count(job: &JobSpec) -> Option<usize> {
    sizes_of(job).ok().map(|s| s.iter().map(|c| c.1).sum())
}

/// What the store holds under `key` (made by `make` if nothing is), decoded; made again and
/// replaced if it does not decode (a stale blob of an older build).
fn stored<T: serde::de::DeserializeOwned>(sink: &mut dyn JobSink, key: &str, make: &mut MakeSample<'_>) -> Result<T, JobError> {
    let bytes = sink.sample(key, make)?;
    match postcard::from_bytes(&bytes) {
        Ok(t) => Ok(t),
        Err(e) => {
            let bytes = sink.remake_sample(key, &e.to_string(), make)?;
            postcard::from_bytes(&bytes).map_err(|e| fatal(format!("the prepared sample `{key}` does not decode: {e}")))
        }
    }
}

/// One part of a sample preparation as the executor runs it.
trait Part {
    type Made;
    fn cycle(&self) -> u64;
    fn stage(&self) -> String;
    fn saved(&self) -> SavedRef<'_>;
    fn advance(&mut self, cycles: u64) -> Result<Option<Self::Made>, sample::SampleError>;
}

impl Part for Compacting {
    type Made = Frictionless;
    fn cycle(&self) -> u64 {
        Compacting::cycle(self)
    }
    fn stage(&self) -> String {
        Compacting::stage(self)
    }
    fn saved(&self) -> SavedRef<'_> {
        SavedRef::Compacting(self)
    }
    fn advance(&mut self, cycles: u64) -> Result<Option<Frictionless>, sample::SampleError> {
        Compacting::advance(self, cycles)
    }
}

impl Part for Finishing {
    type Made = Sample;
    fn cycle(&self) -> u64 {
        Finishing::cycle(self)
    }
    fn stage(&self) -> String {
        Finishing::stage(self)
    }
    fn saved(&self) -> SavedRef<'_> {
        SavedRef::Finishing(self)
    }
    fn advance(&mut self, cycles: u64) -> Result<Option<Sample>, sample::SampleError> {
        Finishing::advance(self, cycles)
    }
}

/// Run a part of the preparation to its end, `slice` cycles at a time: between slices it
/// reports its stage and cycles, checkpoints when the sink wants one, and stops (after a
/// checkpoint) when asked.
fn in_slices<P: Part>(sink: &mut dyn JobSink, p: &mut P, slice: u64) -> Result<P::Made, JobError> {
    loop {
        sink.phase(Phase::Preparing, &p.stage());
        let cycle = p.cycle();
        if sink.should_stop() {
            sink.checkpoint(cycle, save(p.saved())?)?;
            return Err(JobError::Interrupted);
        }
        if sink.wants_checkpoint(cycle) {
            sink.checkpoint(cycle, save(p.saved())?)?;
        }
        if let Some(made) = p.advance(slice).map_err(fatal)? {
            return Ok(made);
        }
        sink.progress(p.cycle(), 0);
    }
}

/// The dem stage for one campaign stage.
fn stage_of(job: &JobSpec, st: &StageSpec, dt_standard: f64, dt: f64) -> Stage {
    let num = &job.numerics;
    let scale = job.cycles_scale.max(f64::MIN_POSITIVE);
    let per_time = num.rate_factor / (dt_standard * scale);
    let cycles = |n: u64| ((n as f64) * (FRAC_STANDARD / num.dt_fraction) * scale / num.rate_factor).round().max(1.0) as u64;
    let r = st.strain_rate;
    let rate = [[r.e11 * per_time, r.e12 * per_time], [r.e12 * per_time, r.e22 * per_time]];
    let mut servos = Vec::new();
    let mut gain = suggested_gain(job.sample.sigma_n, job.material.kn_r, dt) * num.servo_gain;
    if let Some(s) = &st.servo {
        let ramp = s.ramp_cycles.map(cycles);
        let servo = |c: Component, t: f64| match ramp {
            Some(n) if n > 0 => Servo::ramp(c, t, n),
            _ => Servo::hold(c, t),
        };
        for (c, t) in [(Component::S11, s.s11), (Component::S22, s.s22), (Component::S12, s.s12), (Component::Mean, s.mean)] {
            if let Some(t) = t {
                servos.push(servo(c, t));
            }
        }
        if let Some(g) = s.gain {
            // A campaign's gain is per cycle at the standard step, like its rates, but it is not a
            // loading rate: `rate_factor` does not weaken the servo.
            gain = g / (dt_standard * scale) * num.servo_gain;
        }
    }
    let mut until = Vec::new();
    let e = st.end;
    if let Some(x) = e.eps_t {
        until.push(EndCondition::DeviatoricStrain(x));
    }
    if let Some(x) = e.d_eps_t {
        until.push(EndCondition::StageDeviatoricStrain(x));
    }
    if let Some(n) = e.cycles {
        until.push(EndCondition::Cycles(cycles(n)));
    }
    if e.steady_state {
        // Judged by the executor with the summary's rule (it needs a_n from the full
        // analysis), so the stage ends exactly when φ_∞ becomes defined.
        until.push(EndCondition::External);
    }
    if e.servo_reached {
        until.push(EndCondition::StressReached { tol: 0.01 });
    }
    let max_cycles = e.max_cycles.map(cycles).unwrap_or(DEFAULT_MAX_CYCLES);
    if until.is_empty() {
        // Only a cycle cap was given: the stage runs to it.
        until.push(EndCondition::Cycles(max_cycles));
    }
    let every = st.extract_every.or(job.extract.every).unwrap_or(2000);
    Stage {
        name: st.name.clone(),
        control: Control {
            rate,
            servos,
            gain,
            integral_cycles: cycles(SERVO_INTEGRAL_CYCLES),
            track_cycles: if num.track_cycles == 0 { 0 } else { cycles(num.track_cycles) },
            // DISC's mode: boundary discs get ε̇(x − x_c), then respond to their own forces.
            // Measured (campaigns/pure-shear.toml, 1000 discs, to εt = 10%): sin φ peaks at
            // 0.45 (εt 3.3%) and falls to 0.39, σn within 0.7%, θσ at 0.77–0.79. Prescribed
            // boundary velocities instead keep the out-of-balance ratio at 0.001–0.01 but
            // over-constrain the sample (measured before V_in and homothetic compaction): sin φ
            // climbs to 0.63 by εt = 10% with no steady state (a_n > 1), and 400 discs fail
            // with an overlap error at 8.5%.
            motion: BoundaryMotion::Responsive,
            // Tests load through the boundary only, as DISC did.
            affine: false,
        },
        until,
        max_cycles,
        extract_every: cycles(every),
        relax: (st.relax || job.extract.relax).then(Relax::default),
        mu: st.mu,
        damping: Some(Damping { form: num.damping, coefficient: num.alpha }),
        // Whether the sample became dynamic is judged by the test (dem's DynamicRule, at
        // extracts, counted across stages); the stage says whether that stops the test.
        dynamic: st.stop_if_dynamic.then_some(OnDynamic::Stop),
    }
}

/// The job's time step set on `world` (its fidelity's fraction of the critical step), and the
/// dem stages of its load path, validated.
fn stages_for(job: &JobSpec, world: &mut World) -> Result<Vec<Stage>, JobError> {
    world.set_time_step_fraction(job.numerics.dt_fraction).map_err(fatal)?;
    let (crit, _) = world.critical_time_step();
    let dt_standard = FRAC_STANDARD * crit;
    let dt = world.params().dt;
    let stages: Vec<Stage> = job.stages.iter().map(|s| stage_of(job, s, dt_standard, dt)).collect();
    for s in &stages {
        // dt-dependent quantities were computed with the world's Δt; per-time rates too.
        s.validate().map_err(fatal)?;
    }
    Ok(stages)
}

fn new_state(job: &JobSpec, sink: &mut dyn JobSink, resume: Option<Resume>) -> Result<State, JobError> {
    if job.stages.is_empty() {
        return Err(fatal("the job has no stages"));
    }
    let Sample { mut world, apparatus, .. } = prepared_sample(job, sink, resume)?;
    world.set_friction(job.material.mu);
    world.set_cohesion(job.material.cohesion);
    world.set_contact_damping(job.material.beta.unwrap_or(0.0));
    let stages = stages_for(job, &mut world)?;
    let start = world.cycle();
    let run = TestRun::new(world, apparatus, stages, vec![]).map_err(fatal)?;
    Ok(State { run, extracts: Vec::new(), load_start: start, stage_start: start, cycles_total: expected_end(job, start), sent: None })
}

/// The cycle the loading is expected to end at, from its start: the claim order's estimate
/// of its cycles ([`crate::plan::loading_cycles`], one rule for both).
fn expected_end(job: &JobSpec, start: u64) -> u64 {
    start + (crate::plan::loading_cycles(job).round() as u64).max(1)
}

/// Density and mean diameter of a scene's discs (for the inertial number).
fn mean_density_and_diameter(w: &disco_dem::World) -> (f64, f64) {
    let (mut m, mut a, mut d) = (0.0, 0.0, 0.0);
    for &t in &w.discs().ty {
        let t = &w.types()[t as usize];
        m += t.mass();
        a += std::f64::consts::PI * t.radius * t.radius;
        d += 2.0 * t.radius;
    }
    let n = w.discs().len().max(1) as f64;
    (if a > 0.0 { m / a } else { 0.0 }, d / n)
}

fn opt(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

/// One extract row and its histogram from a measurement and the contacts it was taken on.
/// What the runner stores for one extract: the measurement's row with the fabric and
/// force-anisotropy analysis of its contact vectors, and the histograms.
pub fn extract_row(run: &TestRun, m: &Measurement, bins: usize) -> (Extract, Vec<Histogram>) {
    let mut e = Extract {
        cycle: m.cycle,
        stage: m.stage as u32,
        eps_n: opt(m.strain_inv.eps_n),
        eps_t: opt(m.strain_inv.eps_t),
        eps_w: opt(m.strain_inv.eps_w),
        sigma_11: opt(m.stress[0][0]),
        sigma_22: opt(m.stress[1][1]),
        sigma_12: opt(m.stress[0][1]),
        sigma_n: opt(m.stress_inv.sigma_n),
        sigma_t: opt(m.stress_inv.sigma_t),
        theta_sigma: opt(m.stress_inv.theta_sigma),
        gamma: opt(m.packing.gamma),
        gamma_all: opt(m.packing.gamma_all),
        inertial_number: opt(m.indicators.inertial_number),
        damping_stress_ratio: opt(m.indicators.damping_stress_ratio),
        kinetic_elastic: opt(m.indicators.kinetic_elastic),
        m_v: opt(m.packing.m_v),
        void_ratio: opt(m.packing.void_ratio),
        l0: opt(m.packing.l0),
        max_unbalanced_ratio: opt(m.balance.ratio),
        mean_unbalanced_ratio: opt(m.balance.mean_ratio),
        sigma_b_11: opt(m.boundary_stress[0][0]),
        sigma_b_22: opt(m.boundary_stress[1][1]),
        sigma_b_12: opt(m.boundary_stress[0][1]),
        area: opt(m.packing.volume),
        area_in: opt(m.packing.volume_in),
        quasi_static: Some(m.balance.quasi_static),
        ..Default::default()
    };
    let vectors: Vec<ContactVector> = contact_vectors(&run.world, &run.apparatus.boundary)
        .iter()
        .map(|c| ContactVector {
            nx: c.nx,
            ny: c.ny,
            nz: None,
            f_n: c.fn_,
            f_t: c.ft,
            l: c.l,
            disc: Some(c.disc as u64),
            other: Some(c.other as u64),
        })
        .collect();
    let mut hist = Vec::new();
    match disco_fabric::analyse(&vectors, bins, Some(m.packing.volume_in)) {
        Ok(a) => {
            let c = &a.coefficients;
            e.f_n0 = opt(c.f_n0);
            e.a = opt(c.a);
            e.theta_a = opt(c.theta_a);
            e.b = opt(c.b);
            e.theta_b = opt(c.theta_b);
            e.a_n = opt(c.a_n);
            e.theta_f = opt(c.theta_f);
            e.a_t = opt(c.a_t);
            e.theta_t = opt(c.theta_t);
            e.a_w = opt(c.a_w);
            if let Some(p) = &a.prediction {
                e.sigma_n_pred = opt(p.sigma_n_pred);
                e.sigma_t_pred = opt(p.sigma_t_pred);
                e.a_sigma_pred = opt(p.a_sigma_pred);
                e.sigma_n_hist = opt(p.sigma_n_hist);
                e.sigma_t_hist = opt(p.sigma_t_hist);
            }
            if let Some(c) = a.compare(&m.stress) {
                e.err_sigma_n_pct = opt(c.err_sigma_n_pct);
                e.err_sigma_t_pct = opt(c.err_sigma_t_pct);
                e.err_a_sigma_pct = opt(c.err_a_sigma_pct);
            }
            hist = a
                .histogram
                .bins
                .iter()
                .enumerate()
                .map(|(k, b)| Histogram {
                    bin: k as u32,
                    theta: b.theta,
                    count: b.count as u64,
                    fn_mean: b.f_n,
                    ft_mean: b.f_t,
                    l_mean: b.l,
                })
                .collect();
        }
        Err(err) => tracing::warn!(cycle = m.cycle, %err, "no fabric analysis at this extract"),
    }
    (e, hist)
}

fn stage_name(run: &TestRun, k: usize) -> String {
    run.stages.get(k).map_or_else(String::new, |s| s.name.clone())
}

fn reason_text(run: &TestRun, stage: usize, r: EndReason) -> String {
    match r {
        EndReason::Condition(k) => match run.stages.get(stage).and_then(|s| s.until.get(k)) {
            Some(EndCondition::Cycles(_)) => "cycles".into(),
            Some(EndCondition::DeviatoricStrain(_)) => "eps_t".into(),
            Some(EndCondition::StageDeviatoricStrain(_)) => "d_eps_t".into(),
            Some(EndCondition::External) => "steady_state".into(),
            Some(EndCondition::StressReached { .. }) | Some(EndCondition::Equilibrium { .. }) => "servo_reached".into(),
            Some(other) => format!("{other:?}"),
            None => "condition".into(),
        },
        EndReason::CycleLimit => "max_cycles".into(),
        EndReason::Dynamic { ratio } => format!("dynamic (out-of-balance ratio {ratio:.3})"),
    }
}

/// Run the test's stages to its end, or (`until` = k) to the end of its stage k − 1: the
/// loading's loop, in slices between which it checkpoints, sending every extract, snapshot
/// and stage event through `sink` ([`State::send`]).
fn run_stages(
    job: &JobSpec,
    st: &mut State,
    sink: &mut dyn JobSink,
    bins: usize,
    until: Option<usize>,
    t0: std::time::Instant,
) -> Result<(), JobError> {
    let slice = slice_for(st.run.world.discs().len());
    let n_stages = st.run.stages.len();
    loop {
        let cycle = st.run.cycle();
        let k = st.run.stage.min(n_stages.saturating_sub(1));
        sink.phase(Phase::Loading, &format!("{}/{n_stages} {}", k + 1, stage_name(&st.run, k)));
        // With the phase (which resets the counts): a status never shows the loading without
        // its total while the first slice runs (seconds on a loaded machine).
        sink.progress(cycle - st.load_start, st.cycles_total.max(cycle) - st.load_start);
        if sink.should_stop() {
            sink.checkpoint(cycle, save(SavedRef::Loading(st))?)?;
            return Err(JobError::Interrupted);
        }
        if sink.wants_checkpoint(cycle) {
            sink.checkpoint(cycle, save(SavedRef::Loading(st))?)?;
        }
        // The engine names the cause and the (test's) cycle; the job's stage is said here.
        let ev = st.run.advance(slice).map_err(|e| {
            let k = st.run.stage;
            fatal(format!(
                "stage {} '{}', {} cycles into it: {e}",
                k + 1,
                stage_name(&st.run, k),
                st.run.cycle().saturating_sub(st.stage_start)
            ))
        })?;
        match ev {
            Event::Progress => {}
            Event::Extract(m) => {
                let (e, h) = extract_row(&st.run, &m, bins);
                st.extracts.push(e.clone());
                st.send(sink, Sent::Extract(Box::new(e), h))?;
                if snapshot::due_at_extract(&job.extract.snapshots, &st.extracts) {
                    let s = Snapshot::capture(&st.run, m.cycle, m.stage as u32);
                    st.send_snapshot(sink, s);
                }
                // Steady state (the summary's rule over this stage's extracts so far), unless
                // the test ended the stage at this extract itself.
                let external = st.run.stages.get(m.stage).and_then(|s| s.until.iter().position(|u| *u == EndCondition::External));
                if let Some(k) = external
                    && st.run.stage == m.stage
                    && summarise(&st.extracts, &job.steady).phi_inf_deg.is_some()
                {
                    st.run.end_stage_external(k).map_err(fatal)?;
                }
            }
            Event::StageDone { stage, reason } => {
                let now = st.run.cycle();
                if reason == EndReason::CycleLimit && job.stages.get(stage).is_some_and(|s| s.end.max_cycles.is_none()) {
                    // The user gave no cap, so this is not an end they asked for.
                    let eps = st.extracts.last().and_then(|e| e.eps_t).unwrap_or(f64::NAN);
                    return Err(fatal(format!(
                        "cycle {now}: stage '{}' ran into the cap of {DEFAULT_MAX_CYCLES} cycles (no `max_cycles` given) \
                         before its end condition, at εt = {eps:.4}: the loading does not progress",
                        stage_name(&st.run, stage)
                    )));
                }
                // The state is still that of the stage's last extract.
                if snapshot::due_at_stage_end(&job.extract.snapshots, &st.extracts, now) {
                    let s = Snapshot::capture(&st.run, now, stage as u32);
                    st.send_snapshot(sink, s);
                }
                if let EndReason::Dynamic { ratio } = reason {
                    tracing::warn!(cycle = now, ratio, "test stopped: the sample became dynamic");
                }
                tracing::info!(stage, cycles = now - st.stage_start, wall_s = t0.elapsed().as_secs_f64(), "stage done");
                let ended = StageEvent {
                    index: stage as u32,
                    name: stage_name(&st.run, stage),
                    start_cycle: st.stage_start,
                    end_cycle: Some(now),
                    end_reason: Some(reason_text(&st.run, stage, reason)),
                };
                st.send(sink, Sent::Stage(ended))?;
                st.stage_start = now;
                if until == Some(stage + 1) {
                    // The next stage (if the job has one) is the job's own: its start is sent
                    // after the shared stages, by every job that has them.
                    return Ok(());
                }
                if stage + 1 < st.run.stages.len() && !matches!(reason, EndReason::Dynamic { .. }) {
                    let next = next_stage(st, stage + 1);
                    st.send(sink, Sent::Stage(next))?;
                }
            }
            Event::Finished(_) => return Ok(()),
        }
        let now = st.run.cycle();
        st.cycles_total = st.cycles_total.max(now);
        sink.progress(now - st.load_start, st.cycles_total - st.load_start);
    }
}

/// The start of stage `k`, now.
fn next_stage(st: &State, k: usize) -> StageEvent {
    StageEvent { index: k as u32, name: stage_name(&st.run, k), start_cycle: st.run.cycle(), end_cycle: None, end_reason: None }
}

impl Executor for PhysicsExecutor {
    /// The job's settings against their stability ranges ([`stability`]) at the job's own
    /// time step, with the conversions `execute` uses; then the sample and the stages on a
    /// world of the sample's disc types, validated as `execute` validates them; and the
    /// number of extracts the job can store. Nothing is prepared or run.
    fn check(&self, job: &JobSpec) -> Result<(), CheckError> {
        let at = |stage: Option<usize>, setting: &'static str| move |r: Refusal| CheckError { stage, setting: Some(setting), reason: r.reason };
        let named = |r: Refusal| CheckError { stage: None, setting: Some(r.setting), reason: r.reason };
        if job.stages.is_empty() {
            return Err(CheckError::job("the job has no stages"));
        }
        let m = &job.material;
        let density = m.density.unwrap_or(DENSITY);
        stability::stiffness(m.kn_r, density).map_err(named)?;
        stability::friction(m.mu).map_err(named)?;
        stability::confining_stress(job.sample.sigma_n, m.kn_r, density).map_err(named)?;
        stability::k0(job.sample.k0).map_err(named)?;
        let sizes = sizes_of(job).map_err(|e| CheckError { stage: None, setting: Some("sample"), reason: e.to_string() })?;
        let n: usize = sizes.iter().map(|s| s.1).sum();
        let counted = if job.sample.discs.is_some() { "discs" } else { "sample" };
        stability::disc_count(n).map_err(at(None, counted))?;
        let (r_min, r_max) = sizes.iter().fold((f64::MAX, 0.0f64), |(a, b), s| (a.min(s.0), b.max(s.0)));
        stability::radius_ratio(r_min, r_max).map_err(at(None, "radii"))?;
        let spec = sample_spec(job).map_err(|e| CheckError { stage: None, setting: Some("sample"), reason: e.to_string() })?;
        let mut world = World::new(spec.types(m.mu), Domain::Open).map_err(|e| CheckError::job(e.to_string()))?;
        let (crit, _) = world.critical_time_step();
        let num = &job.numerics;
        num.validate().map_err(|reason| CheckError { stage: None, setting: Some("numerics"), reason })?;
        stability::contact_damping(m.beta.unwrap_or(0.0), crit, num.dt_fraction).map_err(named)?;
        stability::time_step_fraction(num.dt_fraction).map_err(named)?;
        if num.damping != numerics::DampingForm::Local {
            stability::global_damping(num.alpha, num.dt_fraction, Relax::default().damping_factor).map_err(named)?;
        }
        let stages = stages_for(job, &mut world).map_err(|e| CheckError::job(e.to_string()))?;
        let dt = world.params().dt;
        let (rho, d_mean) = mean_density_and_diameter(&world);
        let (mut extracts, bins) = (0u64, u64::from(job.extract.bins.max(1)));
        for (k, st) in stages.iter().enumerate() {
            let c = &st.control;
            let gain = c.gain * dt;
            if !c.servos.is_empty() {
                let normal: Vec<f64> = c.servos.iter().filter(|s| s.component.is_normal()).map(|s| s.target.abs()).collect();
                let sigma = if normal.is_empty() { job.sample.sigma_n.abs() } else { normal.iter().sum::<f64>() / normal.len() as f64 };
                stability::servo_gain(gain, sigma, m.kn_r).map_err(at(Some(k), "gain"))?;
            }
            let r = c.rate;
            let (key, rate) = [("e11", r[0][0]), ("e22", r[1][1]), ("e12", r[0][1])]
                .into_iter()
                .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))
                .expect("three components");
            let servo_gain = (!c.servos.is_empty()).then_some(gain);
            stability::loading_rate(rate * dt, servo_gain).map_err(at(Some(k), key))?;
            if !c.servos.is_empty() {
                stability::boundary_response(job.sample.sigma_n, m.kn_r, num.dt_fraction, rate * dt, n).map_err(at(Some(k), key))?;
            }
            let i = numerics::inertial_number(strain_invariants(&c.rate).eps_t, d_mean, rho, job.sample.sigma_n);
            stability::inertial_number(i).map_err(at(Some(k), key))?;
            // Its cycle cap (or a cycle count that ends it) bounds what a stage can store,
            // whatever else ends it.
            let longest = st.until.iter().filter_map(|u| if let EndCondition::Cycles(n) = u { Some(*n) } else { None }).fold(st.max_cycles, u64::min);
            let stored = longest / st.extract_every.max(1) + 1;
            extracts = extracts.saturating_add(stored);
            if extracts > MAX_EXTRACTS || extracts.saturating_mul(bins) > MAX_HISTOGRAM_ROWS {
                return Err(CheckError {
                    stage: Some(k),
                    setting: Some("extract_every"),
                    reason: format!(
                        "the job could store {extracts} extracts ({} histogram rows at {bins} bins) by stage `{}` (an extract every \
                         {} cycles for up to {longest} cycles): more than {MAX_EXTRACTS} extracts or {MAX_HISTOGRAM_ROWS} rows; extract \
                         less often, or give the stage a `max_cycles`",
                        extracts.saturating_mul(bins),
                        st.name,
                        st.extract_every
                    ),
                });
            }
        }
        Ok(())
    }

    fn execute(&self, job: &JobSpec, resume: Option<Vec<u8>>, sink: &mut dyn JobSink) -> Result<JobSummary, JobError> {
        let bins = (job.extract.bins as usize).max(1);
        let saved = match resume {
            Some(bytes) => Some(postcard::from_bytes::<Saved>(&bytes).map_err(|e| JobError::BadCheckpoint(e.to_string()))?),
            None => None,
        };
        let mut st: State = match saved {
            Some(Saved::Loading(s)) => {
                tracing::info!(cycle = s.run.cycle(), "resumed from checkpoint");
                *s
            }
            prep => {
                let resume = match prep {
                    Some(Saved::Compacting(c)) => Some(Resume::Compacting(*c)),
                    Some(Saved::Finishing(f)) => Some(Resume::Finishing(*f)),
                    _ => None,
                };
                let s = new_state(job, sink, resume)?;
                sink.stage(StageEvent {
                    index: 0,
                    name: stage_name(&s.run, 0),
                    start_cycle: s.stage_start,
                    end_cycle: None,
                    end_reason: None,
                });
                s
            }
        };
        // Wall time of the loading alone (the sample is ready), for the job log.
        let (t0, c0) = (std::time::Instant::now(), st.run.cycle());
        let taken = match job.shared_stages {
            Some(k) => shared::run_or_take(job, &mut st, sink, bins, k, t0)?,
            None => 0,
        };
        run_stages(job, &mut st, sink, bins, None, t0)?;
        let now = st.run.cycle();
        sink.progress(now - st.load_start, now - st.load_start);
        // Cycles run since this process took the job up (if it resumed one), without those
        // taken from another job's run of shared stages.
        tracing::info!(cycles = now - c0 - taken, taken, wall_s = t0.elapsed().as_secs_f64(), "loading finished");
        Ok(summarise(&st.extracts, &job.steady))
    }
}
