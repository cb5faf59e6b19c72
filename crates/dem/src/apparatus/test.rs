//! A numerical test as a resumable state machine: a prepared sample, a list of stages
//! ([`crate::apparatus::stage`]), and extracts of measurements ([`crate::apparatus::measure`]).
//!
//! [`TestRun::advance`] runs at most a given number of cycles and returns at the first event
//! (an extract, a stage's end, the test's end). All state — the world, the apparatus, the
//! stage index, pending events, a relaxation in progress — is in the serde-serialisable
//! `TestRun`, and nothing depends on how the cycles are split between calls, so a run that is
//! serialised between calls and restored continues bit-identically.
//!
//! Stage cadence: the apparatus updates its control (hull, strain increment, stress, servo
//! rate) every `apparatus.update_every` cycles of a stage; end conditions are checked then
//! (compaction, and whether the sample became dynamic, at extracts: [`DynamicRule`] is judged
//! here and nowhere else). Stresses tension positive; rates per unit time.

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::apparatus::measure::{Circle, Measurement, Tensor, balance, indicators, measure, strain_invariants};
use crate::apparatus::control::{ActiveControl, Apparatus};
use crate::engine::health::DemError;
use crate::engine::stability::{MIN_COORDINATION, ServoWatch};
use crate::apparatus::stage::{DynamicRule, EndCondition, OnDynamic, Stage};
use crate::engine::world::World;

#[derive(Debug, Clone, Error, PartialEq)]
pub enum TestError {
    #[error(transparent)]
    Dem(#[from] DemError),
    #[error(
        "cycle {cycle}, stage {stage}: the sample became dynamic (out-of-balance ratio {ratio:.3e} above {limit:.3e} at {extracts} extracts in a row)"
    )]
    Dynamic { cycle: u64, stage: usize, ratio: f64, limit: f64, extracts: u32 },
    /// A loading stage's extract found fewer than [`MIN_COORDINATION`] loaded contacts per
    /// disc: the sample is no longer a packing, so its stresses mean nothing.
    #[error(
        "cycle {cycle}, stage {stage}: the sample lost its contact network: {gamma:.2} loaded contacts per disc (a packing \
         has at least {MIN_COORDINATION}); the loading or the servo tore it apart"
    )]
    NetworkLost { cycle: u64, stage: usize, gamma: f64 },
    /// See [`ServoWatch`].
    #[error(
        "cycle {cycle}, stage {stage}: the servo cannot hold its target: {component:?} = {measured:.4e} against {target:.4e} \
         ({:.0}% off since cycle {since}); {cause}", 100.0 * error
    )]
    ServoLost { cycle: u64, stage: usize, since: u64, component: crate::apparatus::servo::Component, target: f64, measured: f64, error: f64, cause: String },
}

/// Why a stage ended.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum EndReason {
    /// End condition number k of the stage's `until` list was met.
    Condition(usize),
    /// The stage's `max_cycles` ran out first.
    CycleLimit,
    /// The sample became dynamic (with [`OnDynamic::Stop`]); `ratio` is the out-of-balance
    /// ratio at the extract that decided it.
    Dynamic { ratio: f64 },
}

/// Why the test finished.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum FinishReason {
    Completed,
    /// Stopped in stage `stage` because it became dynamic.
    Dynamic { stage: usize },
}

/// What [`TestRun::advance`] reports.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Event {
    /// The cycle budget of the call ran out.
    Progress,
    /// A data extract.
    Extract(Box<Measurement>),
    /// Stage `stage` ended.
    StageDone { stage: usize, reason: EndReason },
    /// The test is over (returned again by every later call).
    Finished(FinishReason),
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
enum Phase {
    Running,
    /// Relaxing before an extract; `end` is the stage's end reason if the stage ends after it.
    Relaxing { cycles: u64, end: Option<EndReason> },
}

/// An extract is due after stage cycle `sc`.
fn extract_due(st: &Stage, sc: u64) -> bool {
    st.extract_every > 0 && sc.is_multiple_of(st.extract_every)
}

/// The end condition, a cycle count, that stage cycle `sc` meets.
fn cycles_end(st: &Stage, sc: u64) -> Option<usize> {
    st.until.iter().position(|u| matches!(u, EndCondition::Cycles(n) if sc >= *n))
}

/// A running test.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TestRun {
    pub world: World,
    pub apparatus: Apparatus,
    pub stages: Vec<Stage>,
    /// Sub-assembly circles measured at every extract.
    pub subs: Vec<Circle>,
    /// Index of the current stage (== stages.len() when finished).
    pub stage: usize,
    /// Cycles run in the current stage (relaxation cycles not counted).
    pub stage_cycles: u64,
    active: Option<ActiveControl>,
    stage_strain0: Tensor,
    phase: Phase,
    pending: VecDeque<Event>,
    /// Void ratio at each extract of the current stage (for [`EndCondition::Compacted`]).
    void_ratios: Vec<f64>,
    /// When the sample counts as dynamic.
    dynamic: DynamicRule,
    /// Extracts in a row, up to now, at which the out-of-balance ratio exceeded the rule's.
    dynamic_run: u32,
    /// Global damping (viscous α, local α_l) outside relaxation.
    base_alpha: f64,
    /// Whether the current stage's servo holds its target.
    servo_watch: ServoWatch,
    #[serde(default)]
    base_local: f64,
    finished: Option<FinishReason>,
    /// Derived world data are current (false after deserialisation).
    #[serde(skip)]
    ready: bool,
}

impl TestRun {
    /// A test of `stages` on a prepared sample; strain is measured from now.
    pub fn new(mut world: World, mut apparatus: Apparatus, stages: Vec<Stage>, subs: Vec<Circle>) -> Result<Self, DemError> {
        if stages.is_empty() {
            return Err(DemError::InvalidSetting("a test needs at least one stage".into()));
        }
        for s in &stages {
            s.validate()?;
            if let Some(d) = s.damping {
                // What begin_stage will do, checked now (e.g. mean-strain damping in a periodic scene).
                world.clone().set_damping(d)?;
            }
        }
        for c in &subs {
            if !(c.radius > 0.0 && c.radius.is_finite()) {
                return Err(DemError::InvalidSetting(format!("sub-assembly radius must be > 0, got {}", c.radius)));
            }
        }
        // Derived data (pair constants) must exist before the first measurement, also for a
        // world just loaded from a checkpoint.
        world.prepare();
        apparatus.refresh(&mut world);
        apparatus.gauge = crate::apparatus::measure::StrainGauge::new(&world, &apparatus.boundary);
        let (base_alpha, base_local) = (world.params.alpha, world.params.local_alpha);
        Ok(TestRun {
            world,
            apparatus,
            stages,
            subs,
            stage: 0,
            stage_cycles: 0,
            active: None,
            stage_strain0: [[0.0; 2]; 2],
            phase: Phase::Running,
            pending: VecDeque::new(),
            void_ratios: Vec::new(),
            dynamic: DynamicRule::default(),
            dynamic_run: 0,
            base_alpha,
            servo_watch: Default::default(),
            base_local,
            finished: None,
            ready: true,
        })
    }

    /// Use `rule` instead of [`DynamicRule::default`] to judge whether the sample became
    /// dynamic (what each stage then does is its [`Stage::dynamic`]).
    pub fn with_dynamic_rule(mut self, rule: DynamicRule) -> Result<Self, DemError> {
        if rule.ratio.is_nan() || rule.ratio <= 0.0 || rule.extracts == 0 {
            return Err(DemError::InvalidSetting(format!(
                "the became-dynamic rule needs a ratio > 0 and at least one extract, got {rule:?}"
            )));
        }
        self.dynamic = rule;
        Ok(self)
    }

    /// The test has finished.
    pub fn finished(&self) -> Option<FinishReason> {
        self.finished
    }

    /// Total cycles so far.
    pub fn cycle(&self) -> u64 {
        self.world.cycle
    }

    /// Measure now (refreshes the boundary).
    pub fn measure_now(&mut self) -> Measurement {
        self.world.prepare();
        self.apparatus.refresh(&mut self.world);
        let mut m = measure(&self.world, &self.apparatus.boundary, &self.apparatus.gauge, &self.subs);
        m.stage = self.stage.min(self.stages.len().saturating_sub(1));
        m.applied_rate = self.apparatus.rate;
        m.indicators = indicators(&self.world, &self.apparatus.boundary, &m.applied_rate, m.stress_inv.sigma_n);
        m
    }

    fn begin_stage(&mut self) {
        let st = &self.stages[self.stage];
        if let Some(mu) = st.mu {
            self.world.set_friction(mu);
        }
        if let Some(d) = st.damping {
            // Checked by TestRun::new, so this cannot fail.
            self.world.set_damping(d).expect("stage damping checked when the test was made");
            (self.base_alpha, self.base_local) = (self.world.params.alpha, self.world.params.local_alpha);
        }
        let control = st.control.clone();
        self.apparatus.set_motion(&mut self.world, control.motion);
        self.apparatus.affine = control.affine;
        self.apparatus.refresh(&mut self.world);
        let a = ActiveControl::begin(control, 0, &self.apparatus.stress);
        self.apparatus.rate = a.rate(&self.apparatus.stress, 0);
        self.active = Some(a);
        self.stage_cycles = 0;
        self.stage_strain0 = self.apparatus.gauge.eps;
        self.void_ratios.clear();
        // A servo that holds stresses while a strain rate is prescribed is judged from the
        // start; a stage driven by its servo alone (a compaction, an unload) is not watched.
        let loads = st.control.rate.iter().flatten().any(|&r| r != 0.0);
        self.servo_watch =
            if loads && !st.control.servos.is_empty() { ServoWatch::holding() } else { ServoWatch::default() };
    }

    /// Run at most `max_cycles` cycles, returning at the first event.
    pub fn advance(&mut self, max_cycles: u64) -> Result<Event, TestError> {
        if !self.ready {
            // After loading: derived data (pair constants, adjacency) must exist before the
            // next measurement; prepare() does now what the next cycle would have done.
            self.world.prepare();
            self.ready = true;
        }
        if let Some(e) = self.pending.pop_front() {
            return Ok(e);
        }
        if let Some(r) = self.finished {
            return Ok(Event::Finished(r));
        }
        let mut done = 0u64;
        loop {
            if self.active.is_none() {
                self.begin_stage();
            }
            if done >= max_cycles {
                return Ok(Event::Progress);
            }
            match self.phase {
                Phase::Running => self.run_cycle()?,
                Phase::Relaxing { cycles, end } => self.relax_cycle(cycles, end)?,
            }
            done += 1;
            if let Some(e) = self.pending.pop_front() {
                return Ok(e);
            }
        }
    }

    /// Run until the test finishes, handing every event to `sink`.
    pub fn run_to_end(&mut self, mut sink: impl FnMut(&Event)) -> Result<FinishReason, TestError> {
        loop {
            let e = self.advance(u64::MAX)?;
            sink(&e);
            if let Event::Finished(r) = e {
                return Ok(r);
            }
        }
    }

    /// Whether the boundary is refreshed after stage cycle `sc` (its stress (4.16) measured,
    /// the servo and the end conditions judged).
    fn refresh_due(&self, sc: u64) -> bool {
        sc.is_multiple_of(self.apparatus.update_every)
    }

    /// Whether anything after stage cycle `sc` reads the pair forces of its pass: a refresh,
    /// an extract, or the stage's end by a cycle count or its cap (then a snapshot may be
    /// taken). Relaxation cycles are not judged here: they always keep them.
    fn reads_pair_forces_after(&self, sc: u64) -> bool {
        let st = &self.stages[self.stage];
        self.refresh_due(sc) || extract_due(st, sc) || sc >= st.max_cycles || cycles_end(st, sc).is_some()
    }

    fn run_cycle(&mut self) -> Result<(), TestError> {
        if !self.reads_pair_forces_after(self.stage_cycles + 1) {
            // The next reads follow a cycle that keeps them (`World::skip_pair_forces_once`).
            self.world.skip_pair_forces_once();
        }
        self.apparatus.cycle(&mut self.world)?;
        self.stage_cycles += 1;
        let sc = self.stage_cycles;
        let st = &self.stages[self.stage];
        let mut end: Option<EndReason> = None;
        if self.refresh_due(sc) {
            self.apparatus.refresh(&mut self.world);
            let every = self.apparatus.update_every;
            let active = self.active.as_mut().expect("stage begun");
            let stress = self.apparatus.stress;
            active.integrate(&stress, sc, every);
            let e = self.apparatus.gauge.eps;
            let strain = [0, 1].map(|i| [0, 1].map(|j| e[i][j] - self.stage_strain0[i][j]));
            active.track(&strain, sc, self.world.params.dt);
            self.apparatus.rate = active.rate(&stress, sc);
            if !active.control.servos.is_empty() && active.ramps_done(sc) {
                let span = (2 * active.control.integral_cycles).max(20 * every);
                if let Some(since) = self.servo_watch.observe(active.final_error(&stress), self.world.cycle, span) {
                    return Err(self.servo_lost(since));
                }
            }
            end = self.check_end(sc).map(EndReason::Condition);
        } else if let Some(k) = cycles_end(st, sc) {
            end = Some(EndReason::Condition(k));
        }
        if end.is_none() && sc >= st.max_cycles {
            end = Some(EndReason::CycleLimit);
        }
        if end.is_some()
            && let Some(since) = self.servo_watch.off_since()
        {
            // A stage shorter than the watch's span still may not end off its target.
            return Err(self.servo_lost(since));
        }
        if end.is_some() || extract_due(st, sc) {
            self.request_extract(end)?;
        }
        Ok(())
    }

    /// The error of a servo that lost its target since cycle `since`, with its likely cause.
    fn servo_lost(&self, since: u64) -> TestError {
        let stress = self.apparatus.stress;
        let active = self.active.as_ref().expect("stage begun");
        let (component, target, measured, error) = active.worst(&stress).expect("a servo");
        let gamma = crate::apparatus::measure::packing(&self.world, &self.apparatus.boundary).gamma;
        let cause = if gamma < 1.0 {
            format!("the sample lost its contact network ({gamma:.2} loaded contacts per disc)")
        } else if measured.abs() > target.abs() {
            "the sample is more compressed than the servo can relax: the loading rate outruns the servo's gain, or the gain \
             is so high that it oscillates"
                .to_string()
        } else {
            "the sample is less compressed than the servo can load: the loading rate outruns the servo's gain, or the gain \
             is too low"
                .to_string()
        };
        TestError::ServoLost { cycle: self.world.cycle, stage: self.stage, since, component, target, measured, error, cause }
    }

    fn check_end(&self, sc: u64) -> Option<usize> {
        let st = &self.stages[self.stage];
        let active = self.active.as_ref()?;
        let stress = &self.apparatus.stress;
        let eps = &self.apparatus.gauge.eps;
        st.until.iter().position(|u| match *u {
            EndCondition::Cycles(n) => sc >= n,
            EndCondition::DeviatoricStrain(e) => strain_invariants(eps).eps_t >= e,
            EndCondition::StageDeviatoricStrain(e) => {
                let d = [
                    [eps[0][0] - self.stage_strain0[0][0], eps[0][1] - self.stage_strain0[0][1]],
                    [eps[1][0] - self.stage_strain0[1][0], eps[1][1] - self.stage_strain0[1][1]],
                ];
                strain_invariants(&d).eps_t >= e
            }
            EndCondition::MeanStressMagnitude(s) => (0.5 * (stress[0][0] + stress[1][1])).abs() >= s.abs(),
            EndCondition::StressReached { tol } => active.ramps_done(sc) && active.final_error(stress) < tol,
            EndCondition::Equilibrium { tol, unbalanced } => {
                active.ramps_done(sc)
                    && active.final_error(stress) < tol
                    && balance(&self.world, &self.apparatus.boundary).ratio < unbalanced
            }
            EndCondition::Compacted { .. } | EndCondition::External => false,
        })
    }

    fn request_extract(&mut self, end: Option<EndReason>) -> Result<(), TestError> {
        if self.stages[self.stage].relax.is_some() {
            self.apparatus.set_frozen(&mut self.world, true);
            let f = self.stages[self.stage].relax.map_or(1.0, |r| r.damping_factor);
            // Viscous α × f; local α_l moves toward 1 by the same factor (1 − α_l → (1 − α_l)/f).
            self.world.set_global_damping(self.base_alpha * f);
            if self.base_local > 0.0 {
                self.world.set_local_damping(1.0 - (1.0 - self.base_local) / f.max(1.0));
            }
            self.phase = Phase::Relaxing { cycles: 0, end };
            Ok(())
        } else {
            self.extract(end)
        }
    }

    fn relax_cycle(&mut self, cycles: u64, end: Option<EndReason>) -> Result<(), TestError> {
        self.apparatus.cycle(&mut self.world)?;
        let cycles = cycles + 1;
        let r = self.stages[self.stage].relax.unwrap_or_default();
        let check = cycles.is_multiple_of(self.apparatus.update_every);
        if check {
            // Keep the boundary set current (a disc squeezed out joins the frozen boundary).
            self.apparatus.refresh(&mut self.world);
        }
        let done = cycles >= r.max_cycles
            || (check && balance(&self.world, &self.apparatus.boundary).ratio < r.tol);
        if done {
            self.world.set_global_damping(self.base_alpha);
            self.world.set_local_damping(self.base_local);
            self.apparatus.set_frozen(&mut self.world, false);
            self.phase = Phase::Running;
            self.extract(end)
        } else {
            self.phase = Phase::Relaxing { cycles, end };
            Ok(())
        }
    }

    /// Take an extract, judge the conditions decided at extracts (became dynamic, which
    /// overrides any other end; compaction), and end the stage if one is met.
    fn extract(&mut self, mut end: Option<EndReason>) -> Result<(), TestError> {
        let m = self.measure_now();
        if self.servo_watch.watched() && m.packing.gamma < MIN_COORDINATION {
            return Err(TestError::NetworkLost { cycle: self.world.cycle, stage: self.stage, gamma: m.packing.gamma });
        }
        let st = &self.stages[self.stage];
        let ratio = m.balance.ratio;
        self.dynamic_run = if ratio > self.dynamic.ratio { self.dynamic_run + 1 } else { 0 };
        if self.dynamic_run >= self.dynamic.extracts {
            match st.dynamic {
                Some(OnDynamic::Stop) => end = Some(EndReason::Dynamic { ratio }),
                Some(OnDynamic::Fail) => {
                    return Err(TestError::Dynamic {
                        cycle: self.world.cycle,
                        stage: self.stage,
                        ratio,
                        limit: self.dynamic.ratio,
                        extracts: self.dynamic_run,
                    });
                }
                None => {}
            }
        }
        self.void_ratios.push(m.packing.void_ratio);
        if end.is_none() {
            for (k, u) in st.until.iter().enumerate() {
                if let EndCondition::Compacted { tol, window, void_tol } = *u
                    && self.void_ratios.len() >= window
                    && self.active.as_ref().is_some_and(|a| a.ramps_done(self.stage_cycles) && a.final_error(&m.stress) < tol)
                {
                    let w = &self.void_ratios[self.void_ratios.len() - window..];
                    let (lo, hi) = w.iter().fold((f64::MAX, f64::MIN), |(a, b), &e| (a.min(e), b.max(e)));
                    if hi - lo < void_tol {
                        end = Some(EndReason::Condition(k));
                        break;
                    }
                }
            }
        }
        self.pending.push_back(Event::Extract(Box::new(m)));
        if let Some(reason) = end {
            self.close_stage(reason);
        }
        Ok(())
    }

    /// End the current stage for `reason`: queue `StageDone` (and `Finished` after the last
    /// stage or when it became dynamic) and move on.
    fn close_stage(&mut self, reason: EndReason) {
        self.pending.push_back(Event::StageDone { stage: self.stage, reason });
        self.active = None;
        if matches!(reason, EndReason::Dynamic { .. }) {
            let r = FinishReason::Dynamic { stage: self.stage };
            self.stage = self.stages.len();
            self.finished = Some(r);
            self.pending.push_back(Event::Finished(r));
        } else if self.stage + 1 >= self.stages.len() {
            self.stage = self.stages.len();
            self.finished = Some(FinishReason::Completed);
            self.pending.push_back(Event::Finished(FinishReason::Completed));
        } else {
            self.stage += 1;
        }
    }

    /// Go on with `stages` after the stages run so far, which must be their first ones, stage
    /// for stage. The test must be between two stages: its last `advance` returned the
    /// [`Event::StageDone`] of stage k − 1 (or the `Finished` after it). It then continues at
    /// stage k of `stages` exactly as a test made with `stages` would, because nothing of a
    /// stage's run depends on the stages after it (the next stage begins at the next
    /// `advance`). A test that became dynamic stays finished, and so does one given no stage
    /// beyond those it ran. This is how a job whose stages begin with another job's starts
    /// from that job's state at their end (the runner's shared stages).
    pub fn continue_with(&mut self, stages: Vec<Stage>) -> Result<(), DemError> {
        let between = self.active.is_none()
            && self.phase == Phase::Running
            && self.pending.iter().all(|e| matches!(e, Event::Finished(_)));
        let done = match self.finished {
            Some(FinishReason::Dynamic { stage }) => stage + 1,
            _ => self.stage.min(self.stages.len()),
        };
        if !between || done == 0 || done > stages.len() || self.stages[..done] != stages[..done] {
            return Err(DemError::InvalidSetting(format!(
                "a test can go on only between two stages, with stages whose first {done} are the ones it ran \
                 (it is {}at a stage's end; {} stages given)",
                if between && done > 0 { "" } else { "not " },
                stages.len()
            )));
        }
        match self.finished {
            Some(FinishReason::Dynamic { .. }) => self.stage = stages.len(),
            _ if done < stages.len() => {
                self.finished = None;
                self.pending.clear();
                self.stage = done;
            }
            _ => {
                self.finished = Some(FinishReason::Completed);
                self.stage = done;
            }
        }
        self.stages = stages;
        Ok(())
    }

    /// End the running stage now because its end condition `k` — an
    /// [`EndCondition::External`] — was judged met by the caller on data the test does not
    /// compute itself (e.g. a steady state that involves the full force-anisotropy analysis).
    /// Call it between [`TestRun::advance`] calls, normally right after an extract.
    pub fn end_stage_external(&mut self, k: usize) -> Result<(), DemError> {
        let ok = self.finished.is_none()
            && self.stages.get(self.stage).and_then(|s| s.until.get(k)) == Some(&EndCondition::External)
            && self.phase == Phase::Running;
        if !ok {
            return Err(DemError::InvalidSetting(format!(
                "stage {} has no external end condition {k} to end on (or is not running)",
                self.stage
            )));
        }
        self.close_stage(EndReason::Condition(k));
        Ok(())
    }
}
