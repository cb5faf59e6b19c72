//! A scene and its calculation cycle: contact forces at x(N) from v(N−½), then (4.14) and
//! (4.3) for every disc ([`crate::engine::cycle`]), neighbour rebuilds and health checks.
//!
//! Determinism: the cycle sums every disc's forces in a fixed order over fixed blocks of
//! discs and folds every reduction over the blocks in order, so a run is bit-identical for
//! any number of rayon threads; a scene restored from its serialised state continues
//! bit-identically.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::engine::contact::{LawParams, PairForce};
use crate::engine::cycle::DampTerms;
use crate::engine::damping::{self, Damping, DampingForm, ReferenceField};
use crate::engine::discs::{Discs, Motion};
use crate::engine::domain::Domain;
use crate::engine::health::{DemError, HealthLimits};
use crate::engine::material::DiscType;
use crate::engine::neighbor::Pairs;
/// Below this many discs the parallel path costs more than it saves.
const PAR_MIN_DISCS: usize = 8192;

/// Scene-wide numerical settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Params {
    /// Time step Δt.
    pub dt: f64,
    /// Global (mass-proportional) damping α of (4.10), 1/time.
    pub alpha: f64,
    /// α damps the velocity relative to the world's reference field (the mean strain field,
    /// [`crate::engine::damping::DampingForm::MeanStrain`]) instead of the absolute velocity.
    pub alpha_relative: bool,
    /// Local non-viscous damping α_l (PFC's, dimensionless, [0, 1)); see [`crate::engine::damping`].
    pub local_alpha: f64,
    /// Viscous contact damping β of (4.7), time.
    pub beta: f64,
    /// Body force per unit mass.
    pub gravity: [f64; 2],
    /// Neighbour-list skin distance (gap below which a pair is listed).
    pub skin: f64,
}

/// When to use rayon inside one scene.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum Parallel {
    /// Parallel when there are several threads and enough discs.
    #[default]
    Auto,
    Never,
    Always,
}

/// What the last cycle saw (cheap by-products of the integrator).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct CycleStats {
    /// Largest disc speed |v(N+½)|.
    pub max_speed: f64,
    /// Neighbour-list rebuilds so far.
    pub rebuilds: u64,
}

/// Wall time spent in each phase of the cycle, accumulated while
/// [`World::set_phase_timing`] is on (for benchmarks; it changes no result).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct PhaseTimes {
    /// Contact forces of every block's pairs (phase 1).
    pub forces_s: f64,
    /// Cross-block terms and the integration (phase 2).
    pub integrate_s: f64,
    /// Health checks (every cycle, and the overlap scan every `check_every` cycles).
    pub checks_s: f64,
    /// Neighbour-list rebuilds and the derived pair data.
    pub rebuild_s: f64,
    /// Cycles timed.
    pub cycles: u64,
}

/// A scene: disc types, discs, their pair list, the domain and the numerical settings.
///
/// The world keeps its own invariants: its fields are private to the crate, and every setter
/// that changes something derived data depend on (types, motion modes, Δt, α, the discs
/// themselves) marks them stale, so they are rebuilt before the next force pass. Callers
/// never refresh anything by hand.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct World {
    pub(crate) types: Vec<DiscType>,
    pub(crate) discs: Discs,
    pub(crate) pairs: Pairs,
    pub(crate) domain: Domain,
    pub(crate) params: Params,
    pub(crate) health: HealthLimits,
    pub(crate) parallel: Parallel,
    /// Cycles done.
    pub(crate) cycle: u64,
    pub(crate) stats: CycleStats,
    /// The velocity field relative damping acts against (set by the apparatus).
    reference: ReferenceField,
    /// Upper bound of any disc's displacement since the last neighbour rebuild.
    disp_bound: f64,
    /// Derived data must be recomputed before the next force pass (always after loading).
    #[serde(skip, default = "stale_after_load")]
    stale: bool,
    /// Phase timing, when on.
    #[serde(skip)]
    timing: Option<PhaseTimes>,
    /// The pair forces kept for measurement (`Pairs::out`) and their bookkeeping: see
    /// [`World::skip_pair_forces_once`].
    #[serde(skip)]
    pair_forces: PairForcesKept,
}

/// Whether the force pass keeps each pair's force for measurement ([`World::contacts`], the
/// out-of-balance ratio), which nothing in the cycle itself reads.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct PairForcesKept {
    /// The next force pass may leave them unwritten.
    skip_next: bool,
    /// The last force pass left them unwritten: they are an older pass's.
    stale: bool,
    /// Every pass keeps them, whatever is asked ([`World::keep_pair_forces`]).
    always: bool,
}

impl World {
    /// An empty scene. Δt is set from the types by [`World::set_time_step_fraction`].
    pub fn new(types: Vec<DiscType>, domain: Domain) -> Result<Self, DemError> {
        for (ty, t) in types.iter().enumerate() {
            t.validate().map_err(|reason| DemError::InvalidType { ty, reason })?;
        }
        let rmin = types.iter().map(|t| t.radius).fold(f64::MAX, f64::min);
        let mut w = World {
            types,
            discs: Discs::default(),
            pairs: Pairs::default(),
            domain,
            params: Params {
                dt: 0.0,
                alpha: 0.0,
                alpha_relative: false,
                local_alpha: 0.0,
                beta: 0.0,
                gravity: [0.0; 2],
                skin: 0.1 * rmin,
            },
            reference: ReferenceField::default(),
            health: HealthLimits::default(),
            parallel: Parallel::Auto,
            cycle: 0,
            stats: CycleStats::default(),
            disp_bound: f64::INFINITY,
            stale: true,
            timing: None,
            pair_forces: PairForcesKept::default(),
        };
        w.set_time_step_fraction(0.2)?;
        Ok(w)
    }

    /// Add a disc at rest; returns its index.
    pub fn add_disc(&mut self, x: f64, y: f64, ty: u32) -> usize {
        assert!((ty as usize) < self.types.len(), "disc type {ty} does not exist");
        self.stale = true;
        self.disp_bound = f64::INFINITY;
        self.discs.push(x, y, ty, &self.types)
    }

    /// The critical time step of (4.15): min over types of 2√(m/k) for k = kn and ks, with the
    /// type that sets it.
    pub fn critical_time_step(&self) -> (f64, usize) {
        let mut best = (f64::MAX, 0);
        for (ty, t) in self.types.iter().enumerate() {
            let k = t.kn().max(t.ks());
            let dt = 2.0 * (t.mass() / k).sqrt();
            if dt < best.0 {
                best = (dt, ty);
            }
        }
        best
    }

    /// Δt = frac × critical step (4.15). Fractions ≥ 1 are refused: they are unstable.
    pub fn set_time_step_fraction(&mut self, frac: f64) -> Result<(), DemError> {
        let (crit, ty) = self.critical_time_step();
        if !(frac > 0.0 && frac.is_finite()) {
            return Err(DemError::InvalidSetting(format!(
                "time-step fraction must be > 0, got {frac}"
            )));
        }
        if frac >= 1.0 {
            return Err(DemError::TimeStepAboveStability { dt: frac * crit, crit, ratio: frac, ty });
        }
        self.params.dt = frac * crit;
        self.stale = true;
        Ok(())
    }

    /// Set Δt directly, without the stability check (for tests of the run-time checks).
    pub fn set_time_step_unchecked(&mut self, dt: f64) {
        self.params.dt = dt;
        self.stale = true;
    }

    /// Set the global damping of (4.10) and its form ([`crate::engine::damping`]); α from the
    /// coefficient and the current critical step.
    pub fn set_damping(&mut self, d: Damping) -> Result<(), DemError> {
        d.validate().map_err(DemError::InvalidSetting)?;
        if d.form == DampingForm::MeanStrain && matches!(self.domain, Domain::Periodic { .. }) {
            return Err(DemError::InvalidSetting(
                "mean-strain damping needs an open scene: the field L(x − c) is not periodic".into(),
            ));
        }
        let (alpha, frame, local) = d.engine(self.critical_time_step().0);
        self.params.alpha = alpha;
        self.params.alpha_relative = frame == DampingForm::MeanStrain;
        self.params.local_alpha = local;
        self.stale = true;
        Ok(())
    }

    /// The field relative damping acts against: v_ref = L (x − centre).
    pub fn set_reference_field(&mut self, rate: [[f64; 2]; 2], centre: [f64; 2]) {
        self.reference = ReferenceField { rate, centre };
    }

    pub fn reference_field(&self) -> &ReferenceField {
        &self.reference
    }

    /// Global damping force and moment on free disc `k` as the last update applied them
    /// ([`crate::engine::damping`]): the viscous part −α m (v − v_ref) at the disc's current
    /// half-step velocity, and the local part −α_l |F| sgn(v) with its last force.
    pub fn damping_force(&self, k: usize) -> [f64; 3] {
        if self.discs.motion[k] != Motion::Free {
            return [0.0; 3];
        }
        let t = &self.types[self.discs.ty[k] as usize];
        let d = &self.discs.kin[k];
        let p = &self.params;
        let (rx, ry, rw) = if p.alpha_relative { self.reference.at(d.x, d.y) } else { (0.0, 0.0, 0.0) };
        let f = self.discs.force[k];
        let (m, i) = (t.mass(), t.inertia());
        [
            -p.alpha * m * (d.vx - rx) + damping::local(p.local_alpha, f[0], d.vx),
            -p.alpha * m * (d.vy - ry) + damping::local(p.local_alpha, f[1], d.vy),
            -p.alpha * i * (d.w - rw) + damping::local(p.local_alpha, f[2], d.w),
        ]
    }

    /// Force a neighbour rebuild before the next cycle.
    fn invalidate_neighbors(&mut self) {
        self.disp_bound = f64::INFINITY;
    }

    /// Set a disc's motion mode.
    pub fn set_motion(&mut self, k: usize, m: Motion) {
        self.discs.motion[k] = m;
        // Only the disc's integration row depends on its motion: fix it in place (the
        // flexible boundary changes a few vertices every hull refresh, and a full refresh —
        // pair laws, slots, cross lists — cost 7% of a Table 5.1 job). Stale data is rebuilt
        // whole by `refresh`, which writes the same row.
        if !self.stale {
            self.discs.integ_row[k] = integ_row(self.discs.ty[k], m);
        }
    }

    /// The friction coefficient μ of every disc type.
    pub fn set_friction(&mut self, mu: f64) {
        for t in &mut self.types {
            t.mu = mu;
        }
        self.stale = true;
    }

    /// The cohesion c of every disc type (|Fs| ≤ μFn + c).
    pub fn set_cohesion(&mut self, c: f64) {
        for t in &mut self.types {
            t.cohesion = c;
        }
        self.stale = true;
    }

    /// Global (mass-proportional) damping α of (4.10), 1/time.
    pub fn set_global_damping(&mut self, alpha: f64) {
        self.params.alpha = alpha;
        self.stale = true;
    }

    /// Local non-viscous damping α_l ([`crate::engine::damping`]), in [0, 1).
    pub fn set_local_damping(&mut self, alpha_l: f64) {
        self.params.local_alpha = alpha_l;
        self.stale = true;
    }

    /// The global damping α that is `fraction` of 2/Δt_crit, the contact frequency √(k/m) of
    /// the disc type that sets the critical step (4.15): how damping is given in settings.
    pub fn damping_of_fraction(&self, fraction: f64) -> f64 {
        let (crit, _) = self.critical_time_step();
        fraction * 2.0 / crit
    }

    /// Viscous contact damping β of (4.7) (read by every force pass; nothing derived).
    pub fn set_contact_damping(&mut self, beta: f64) {
        self.params.beta = beta;
    }

    /// Body force per unit mass (read by every cycle; nothing derived).
    pub fn set_gravity(&mut self, g: [f64; 2]) {
        self.params.gravity = g;
    }

    /// When to use rayon inside this scene (results are the same either way).
    pub fn set_parallel(&mut self, p: Parallel) {
        self.parallel = p;
    }

    /// Limits of the health checks.
    pub fn set_health(&mut self, h: HealthLimits) {
        self.health = h;
    }

    /// Set disc `k`'s velocity v(N−½) (its position and everything derived are unchanged).
    pub fn set_velocity(&mut self, k: usize, v: [f64; 2]) {
        let d = &mut self.discs.kin[k];
        d.vx = v[0];
        d.vy = v[1];
    }

    /// Set disc `k`'s angular velocity ω(N−½), counter-clockwise positive.
    pub fn set_spin(&mut self, k: usize, w: f64) {
        self.discs.kin[k].w = w;
    }

    /// Put the scene in another domain (positions unchanged); the pair list is rebuilt.
    pub fn set_domain(&mut self, domain: Domain) {
        self.domain = domain;
        self.stale = true;
        self.invalidate_neighbors();
    }

    /// Replace the discs (renumbered, tiled…); the pair list starts afresh.
    pub(crate) fn set_discs(&mut self, discs: Discs) {
        self.discs = discs;
        self.pairs = Pairs::default();
        self.stale = true;
        self.invalidate_neighbors();
    }

    pub fn types(&self) -> &[DiscType] {
        &self.types
    }

    pub fn discs(&self) -> &Discs {
        &self.discs
    }

    /// The pair list, with the shear springs and the last force pass.
    pub fn pairs(&self) -> &Pairs {
        &self.pairs
    }

    pub fn domain(&self) -> Domain {
        self.domain
    }

    pub fn params(&self) -> &Params {
        &self.params
    }

    pub fn health(&self) -> &HealthLimits {
        &self.health
    }

    pub fn parallel(&self) -> Parallel {
        self.parallel
    }

    /// Cycles done.
    pub fn cycle(&self) -> u64 {
        self.cycle
    }

    pub fn stats(&self) -> &CycleStats {
        &self.stats
    }

    /// Recompute everything derived from types, motion modes, Δt and α (cheap: O(N + pairs)).
    fn refresh(&mut self) {
        let p = self.params;
        let (c1, den) = damping_factors(p.alpha, p.dt);
        let c2 = p.dt / den;
        let d = &mut self.discs;
        d.integ.clear();
        for t in &self.types {
            d.integ.push([c1, c2 / t.mass(), c2 / t.inertia(), c2]);
            d.integ.push([1.0, 0.0, 0.0, 0.0]);
        }
        d.integ_row.clear();
        for k in 0..d.kin.len() {
            let ty = d.ty[k];
            d.kin[k].r = self.types[ty as usize].radius;
            d.integ_row.push(integ_row(ty, d.motion[k]));
        }
        self.pairs.refresh(&self.discs.kin, &self.discs.ty, &self.types, &self.domain);
        self.stale = false;
    }

    /// Rebuild the neighbour list now (wrapping periodic positions into the cell first).
    pub fn rebuild_neighbors(&mut self) {
        if let Domain::Periodic { lx, ly } = self.domain {
            for k in &mut self.discs.kin {
                k.x = k.x.rem_euclid(lx);
                k.y = k.y.rem_euclid(ly);
            }
        }
        self.pairs.rebuild(&self.discs.kin, &self.domain, self.params.skin);
        self.pairs.refresh(&self.discs.kin, &self.discs.ty, &self.types, &self.domain);
        self.disp_bound = 0.0;
        self.stats.rebuilds += 1;
    }

    /// Make derived data current (called by [`World::step`]; public for measurement code
    /// that reads pair constants before the first cycle).
    pub fn prepare(&mut self) {
        if self.stale {
            self.refresh();
        }
        if self.disp_bound >= 0.5 * self.params.skin {
            self.rebuild_neighbors();
        }
    }

    fn use_parallel(&self) -> bool {
        match self.parallel {
            Parallel::Never => false,
            Parallel::Always => true,
            Parallel::Auto => {
                rayon::current_num_threads() > 1 && self.discs.len() >= PAR_MIN_DISCS
            }
        }
    }

    /// FNV-1a over the bits of every position, velocity, rotation and shear spring: equal
    /// digests for bit-identical runs (the benchmark's check across thread counts).
    pub fn state_digest(&self) -> u64 {
        let mut h: u64 = 0xcbf29ce484222325;
        let mut eat = |x: f64| {
            for b in x.to_bits().to_le_bytes() {
                h = (h ^ b as u64).wrapping_mul(0x100000001b3);
            }
        };
        for k in &self.discs.kin {
            [k.x, k.y, k.vx, k.vy, k.w].into_iter().for_each(&mut eat);
        }
        self.discs.rot.iter().copied().for_each(&mut eat);
        self.pairs.fs.iter().copied().for_each(&mut eat);
        h
    }

    /// Bytes held by the scene's discs and pairs (what a cycle works on).
    pub fn memory_bytes(&self) -> usize {
        self.discs.memory_bytes() + self.pairs.memory_bytes()
    }

    /// Time the phases of every cycle from now on (or stop, and forget the times).
    pub fn set_phase_timing(&mut self, on: bool) {
        self.timing = on.then(PhaseTimes::default);
    }

    /// The phase times accumulated since [`World::set_phase_timing`] was switched on.
    pub fn phase_times(&self) -> Option<PhaseTimes> {
        self.timing
    }

    /// The next cycle's force pass need not keep the pair forces that [`World::contacts`],
    /// [`World::loaded_contacts`], [`World::pair_forces`] and [`World::unbalanced`] read, for
    /// a caller that reads none of them before the cycle after it (a test between two of its
    /// measurements, [`crate::apparatus::test::TestRun`]): their writes are 16 bytes per pair
    /// and cycle that nothing in the cycle reads (measured in one process, keeping them in
    /// every pass against this, one thread: 1.028× the rate at 1000 discs, 1.063× at 1e5,
    /// 1.045× at 1e6; docs/performance.md). Every later pass keeps them
    /// again unless asked anew. Reading them after a pass that skipped them is a bug (a debug
    /// build panics).
    pub fn skip_pair_forces_once(&mut self) {
        self.pair_forces.skip_next = !self.pair_forces.always;
    }

    /// Keep the pair forces in every pass, whatever [`World::skip_pair_forces_once`] asks (to
    /// check that skipping them changes nothing).
    pub fn keep_pair_forces(&mut self, always: bool) {
        self.pair_forces.always = always;
        self.pair_forces.skip_next &= !always;
    }

    /// Each pair's force from the last force pass (in pair order, zero for pairs that did not
    /// touch), what measurements sum.
    pub fn pair_forces(&self) -> &[PairForce] {
        debug_assert!(
            !self.pair_forces.stale,
            "cycle {}: the pair forces were read after a force pass that did not keep them (skip_pair_forces_once)",
            self.cycle
        );
        &self.pairs.out
    }

    /// One calculation cycle.
    pub fn step(&mut self) -> Result<(), DemError> {
        let t0 = self.timing.map(|_| std::time::Instant::now());
        self.prepare();
        if let (Some(t), Some(t0)) = (&mut self.timing, t0) {
            t.rebuild_s += t0.elapsed().as_secs_f64();
            t.cycles += 1;
        }
        let law = LawParams { dt: self.params.dt, beta: self.params.beta };
        let (damp, fric) = (law.beta > 0.0, self.pairs.any_friction);
        let periodic = self.domain.is_periodic();
        let grav = self.params.gravity != [0.0, 0.0];
        let (sum_v2, max_v2) = match (damp, fric, periodic, grav) {
            (false, false, false, false) => self.cycle_with::<false, false, false, false>(law),
            (false, true, false, false) => self.cycle_with::<false, true, false, false>(law),
            (true, false, false, false) => self.cycle_with::<true, false, false, false>(law),
            (true, true, false, false) => self.cycle_with::<true, true, false, false>(law),
            (false, false, true, false) => self.cycle_with::<false, false, true, false>(law),
            (false, true, true, false) => self.cycle_with::<false, true, true, false>(law),
            (true, false, true, false) => self.cycle_with::<true, false, true, false>(law),
            (true, true, true, false) => self.cycle_with::<true, true, true, false>(law),
            (false, false, false, true) => self.cycle_with::<false, false, false, true>(law),
            (false, true, false, true) => self.cycle_with::<false, true, false, true>(law),
            (true, false, false, true) => self.cycle_with::<true, false, false, true>(law),
            (true, true, false, true) => self.cycle_with::<true, true, false, true>(law),
            (false, false, true, true) => self.cycle_with::<false, false, true, true>(law),
            (false, true, true, true) => self.cycle_with::<false, true, true, true>(law),
            (true, false, true, true) => self.cycle_with::<true, false, true, true>(law),
            (true, true, true, true) => self.cycle_with::<true, true, true, true>(law),
        };
        self.cycle += 1;
        let max_speed = max_v2.sqrt();
        self.stats.max_speed = max_speed;
        self.disp_bound += max_speed * self.params.dt;
        let t0 = self.timing.map(|_| std::time::Instant::now());
        let r = self.check(sum_v2);
        if let (Some(t), Some(t0)) = (&mut self.timing, t0) {
            t.checks_s += t0.elapsed().as_secs_f64();
        }
        r
    }

    /// Run `n` cycles, stopping at the first numerical failure. Only the last pass keeps the
    /// pair forces (nothing can read the others': [`World::skip_pair_forces_once`]).
    pub fn run(&mut self, n: u64) -> Result<(), DemError> {
        for k in 0..n {
            if k + 1 < n {
                self.skip_pair_forces_once();
            }
            self.step()?;
        }
        Ok(())
    }

    /// Contact forces then (4.14)/(4.3) over fixed disc blocks (see [`crate::engine::cycle`]);
    /// returns (Σ|v|² + (ωr)², max |v|²).
    fn cycle_with<const DAMP: bool, const FRIC: bool, const PERIODIC: bool, const GRAV: bool>(
        &mut self,
        law: LawParams,
    ) -> (f64, f64) {
        let tasks = if self.use_parallel() { rayon::current_num_threads() } else { 1 };
        let (dt, g) = (self.params.dt, self.params.gravity);
        let p = &self.params;
        let terms = DampTerms { alpha: if p.alpha_relative { p.alpha } else { 0.0 }, field: self.reference, local: p.local_alpha };
        let keep = !std::mem::take(&mut self.pair_forces.skip_next);
        self.pair_forces.stale = !keep;
        let mut clock = Clock::new(&mut self.timing);
        crate::engine::cycle::run::<DAMP, FRIC, PERIODIC, GRAV>(&mut self.discs, &mut self.pairs, law, dt, g, tasks, &terms, keep, &mut clock)
    }

    /// Per-cycle and periodic health checks.
    fn check(&self, sum_v2: f64) -> Result<(), DemError> {
        let cycle = self.cycle;
        if !sum_v2.is_finite() {
            return Err(self.find_non_finite());
        }
        let dt = self.params.dt;
        let lim = self.health.max_step_move;
        if self.stats.max_speed * dt > lim * self.min_radius() {
            // Only then look for the culprit.
            for (k, d) in self.discs.kin.iter().enumerate() {
                let speed = (d.vx * d.vx + d.vy * d.vy).sqrt();
                let moved = speed * dt / d.r;
                if moved > lim {
                    return Err(DemError::Runaway { cycle, disc: k, speed, moved });
                }
            }
        }
        if self.health.check_every > 0 && cycle.is_multiple_of(self.health.check_every) {
            self.check_overlaps()?;
        }
        Ok(())
    }

    fn min_radius(&self) -> f64 {
        self.types.iter().map(|t| t.radius).fold(f64::MAX, f64::min)
    }

    fn find_non_finite(&self) -> DemError {
        let cycle = self.cycle;
        for (k, d) in self.discs.kin.iter().enumerate() {
            let what = if !(d.x.is_finite() && d.y.is_finite()) {
                "position"
            } else if !(d.vx.is_finite() && d.vy.is_finite()) {
                "velocity"
            } else if !d.w.is_finite() {
                "angular velocity"
            } else {
                continue;
            };
            return DemError::NonFinite { cycle, disc: k, what };
        }
        DemError::NonFinite { cycle, disc: 0, what: "velocity sum" }
    }

    /// Largest overlap relative to the smaller radius, over all pairs: the first pair (in pair
    /// order, whatever the thread count) beyond the limit is reported.
    pub fn check_overlaps(&self) -> Result<(), DemError> {
        let limit = self.health.max_overlap;
        let kin = &self.discs.kin;
        let pairs = &self.pairs;
        let ratio = |p: usize| {
            let (i, j) = pairs.keys[p];
            let (a, b) = (&kin[i as usize], &kin[j as usize]);
            let s = pairs.shift(p);
            let (dx, dy) = (b.x - a.x + s[0], b.y - a.y + s[1]);
            (a.r + b.r - (dx * dx + dy * dy).sqrt()) / a.r.min(b.r)
        };
        // A cheap test first, without the square root and the division: ratio > limit means
        // r_a + r_b − limit·min(r_a, r_b) > |d|. It keeps a margin (1e-6 of |d|²) far above the
        // rounding of either form, so it passes every pair beyond the limit and the exact
        // ratio decides.
        // The first pair of `range` beyond the limit, in one loop the compiler inlines (as a
        // closure per pair it was not: 2.9% of an open-plane test's instructions).
        let first_in = |range: std::ops::Range<usize>| -> Option<usize> {
            for p in range {
                let (i, j) = pairs.keys[p];
                let (a, b) = (&kin[i as usize], &kin[j as usize]);
                let s = pairs.shift(p);
                let (dx, dy) = (b.x - a.x + s[0], b.y - a.y + s[1]);
                let t = a.r + b.r - limit * a.r.min(b.r);
                if t > 0.0 && t * t >= (dx * dx + dy * dy) * (1.0 - 1e-6) && ratio(p) > limit {
                    return Some(p);
                }
            }
            None
        };
        // Contiguous ranges, one per thread, each scanned in order: the first pair of the
        // first range that has one is the first in pair order.
        let tasks = if self.use_parallel() { rayon::current_num_threads() } else { 1 };
        let len = pairs.len();
        let range = |t: usize| t * len / tasks..(t + 1) * len / tasks;
        let first = if tasks > 1 { (0..tasks).into_par_iter().filter_map(|t| first_in(range(t))).min() } else { first_in(0..len) };
        match first {
            None => Ok(()),
            Some(p) => {
                let (i, j) = pairs.keys[p];
                Err(DemError::Overlap { cycle: self.cycle, i: i as usize, j: j as usize, ratio: ratio(p), limit })
            }
        }
    }

    /// Pairs currently touching, with their geometry: (i, j, unit normal i→j, distance, force).
    pub fn contacts(&self) -> impl Iterator<Item = Contact> + '_ {
        self.contacts_where(|_| true)
    }

    /// [`World::contacts`] without those whose last force pass left no force (the pairs that
    /// did not touch then): what a sum of contact forces needs, without their geometry.
    pub fn loaded_contacts(&self) -> impl Iterator<Item = Contact> + '_ {
        self.contacts_where(|o| o.fn_ != 0.0 || o.ft != 0.0)
    }

    fn contacts_where<'a>(&'a self, keep: impl Fn(&PairForce) -> bool + 'a) -> impl Iterator<Item = Contact> + 'a {
        let pairs = &self.pairs;
        pairs.keys.iter().zip(self.pair_forces()).enumerate().filter(move |(_, (_, o))| keep(o)).filter_map(move |(p, (&(i, j), o))| {
            let (a, b) = (&self.discs.kin[i as usize], &self.discs.kin[j as usize]);
            let s = pairs.shift(p);
            let (dx, dy) = (b.x - a.x + s[0], b.y - a.y + s[1]);
            let d = (dx * dx + dy * dy).sqrt();
            if d >= a.r + b.r || d == 0.0 {
                return None;
            }
            Some(Contact {
                i: i as usize,
                j: j as usize,
                n: [dx / d, dy / d],
                dist: d,
                overlap: a.r + b.r - d,
                force: *o,
            })
        })
    }

    /// Elastic energy of the contact springs (per unit thickness): Σ ½ kn δ² + ½ Fs²/ks over
    /// the touching pairs, Fs the shear spring (4.4) (dashpots store nothing).
    pub fn elastic_energy(&self) -> f64 {
        let (kin, pairs) = (&self.discs.kin, &self.pairs);
        pairs
            .keys
            .iter()
            .zip(&pairs.slots)
            .zip(&pairs.fs)
            .enumerate()
            .map(|(p, ((&(i, j), slot), &fs))| {
                let (a, b) = (&kin[i as usize], &kin[j as usize]);
                let s = pairs.shift(p);
                let (dx, dy) = (b.x - a.x + s[0], b.y - a.y + s[1]);
                let delta = a.r + b.r - (dx * dx + dy * dy).sqrt();
                if delta <= 0.0 {
                    return 0.0;
                }
                let law = &pairs.laws[slot.law()];
                let shear = if law.ks > 0.0 { 0.5 * fs * fs / law.ks } else { 0.0 };
                0.5 * law.kn * delta * delta + shear
            })
            .sum()
    }

    /// Largest out-of-balance force |ΣF| over free discs, and the largest contact force.
    pub fn unbalanced(&self) -> (f64, f64) {
        let mut fmax = 0.0f64;
        for (f, m) in self.discs.force.iter().zip(&self.discs.motion) {
            if *m == Motion::Free {
                fmax = fmax.max((f[0] * f[0] + f[1] * f[1]).sqrt());
            }
        }
        let cmax = self.pair_forces().iter().map(|o| o.fn_.hypot(o.ft)).fold(0.0, f64::max);
        (fmax, cmax)
    }

    /// Change the periodic cell affinely by strains (exx, eyy): positions and cell scale by
    /// (1 + e). Used to compact periodic packings. O(N), no full refresh.
    pub fn deform_periodic(&mut self, exx: f64, eyy: f64) {
        if let Domain::Periodic { lx, ly } = self.domain {
            let (fx, fy) = (1.0 + exx, 1.0 + eyy);
            for k in &mut self.discs.kin {
                k.x *= fx;
                k.y *= fy;
            }
            let (lx, ly) = (lx * fx, ly * fy);
            self.domain = Domain::Periodic { lx, ly };
            self.pairs.set_cell(&self.domain);
            // Gaps between listed neighbours change by at most strain × cutoff.
            self.disp_bound += (exx.abs() + eyy.abs()) * (2.0 * self.max_radius() + self.params.skin);
        }
    }

    /// Move every free disc affinely by the small strain increment `e` about `centre`:
    /// x_i ← x_i + e_ij (x_j − c_j) (the index order of (4.20)). Velocities are untouched, so
    /// this is a homothetic (or sheared) rescaling of the scene on top of the dynamics, used to
    /// compact a sample uniformly rather than only from its boundary. Prescribed discs follow
    /// their own motion. O(N), no neighbour refresh: the largest displacement joins the skin
    /// bound.
    pub fn deform_affine(&mut self, e: [[f64; 2]; 2], centre: [f64; 2]) {
        let mut moved2 = 0.0f64;
        for (k, m) in self.discs.kin.iter_mut().zip(&self.discs.motion) {
            if *m != crate::engine::discs::Motion::Free {
                continue;
            }
            let (dx, dy) = (k.x - centre[0], k.y - centre[1]);
            let (ux, uy) = (e[0][0] * dx + e[0][1] * dy, e[1][0] * dx + e[1][1] * dy);
            k.x += ux;
            k.y += uy;
            // Squares, one square root: libm's hypot per disc cost 5% of a compaction.
            moved2 = moved2.max(ux * ux + uy * uy);
        }
        self.disp_bound += moved2.sqrt();
    }

    /// Give the prescribed discs `discs` the velocity field v_i = l_ij (x_j − c_j) about
    /// `centre` (the boundary control (4.20)). With `respond`, each disc also responds to its
    /// own resultant force of the last cycle for this one step, by the update (4.14):
    /// v += F Δt/(m(1+αΔt/2)), ω ← ω(1−αΔt/2)/(1+αΔt/2) + M Δt/(I(1+αΔt/2)); without, it
    /// does not spin. The next [`World::step`] moves them with exactly this velocity, which is
    /// also the one the contact law sees (the world computes forces and integrates in one
    /// pass, so last cycle's force is the only one at hand; the one-cycle lag is stable at the
    /// mobility k Δt²/m ≤ 4 frac²). The discs must be [`Motion::Prescribed`].
    pub fn drive(&mut self, discs: &[usize], l: [[f64; 2]; 2], centre: [f64; 2], respond: bool) {
        let (dt, alpha, local) = (self.params.dt, self.params.alpha, self.params.local_alpha);
        let (c1, den) = damping_factors(alpha, dt);
        // Relative damping acts against the field these discs apply.
        self.reference = ReferenceField { rate: l, centre };
        // Δt/(m(1+αΔt/2)) rounds differently from the free discs' (Δt/(1+αΔt/2))/m in
        // `refresh`; it is kept as it is because results are compared bit for bit. Once per
        // type, not per disc: two divisions per boundary disc and cycle were 2% of a test.
        let mobility = |t: &DiscType| (dt / (t.mass() * den), dt / (t.inertia() * den));
        let per_type: Vec<(f64, f64)> =
            if respond && self.types.len() <= discs.len() { self.types.iter().map(mobility).collect() } else { Vec::new() };
        for &k in discs {
            let (vx, vy, spin) = if respond {
                let f = self.discs.force[k];
                let ty = self.discs.ty[k] as usize;
                let (am, ai) = per_type.get(ty).copied().unwrap_or_else(|| mobility(&self.types[ty]));
                // The response has no memory of the last step (v restarts from (4.20)), so only
                // the spin carries damping: viscous through c1, local on the moment.
                let w0 = self.discs.kin[k].w;
                let m = f[2] + damping::local(local, f[2], w0);
                (f[0] * am, f[1] * am, w0 * c1 + m * ai)
            } else {
                (0.0, 0.0, 0.0)
            };
            let d = &mut self.discs.kin[k];
            let (dx, dy) = (d.x - centre[0], d.y - centre[1]);
            d.vx = l[0][0] * dx + l[0][1] * dy + vx;
            d.vy = l[1][0] * dx + l[1][1] * dy + vy;
            d.w = spin;
        }
    }

    fn max_radius(&self) -> f64 {
        self.types.iter().map(|t| t.radius).fold(0.0, f64::max)
    }
}

/// A disc's row of the integration table `Discs::integ`: two rows per type, free then
/// prescribed (its factors are zero: the disc keeps the velocity it is given).
fn integ_row(ty: u32, m: Motion) -> u32 {
    2 * ty + (m == Motion::Prescribed) as u32
}

/// The factors of the damped central-difference update (4.14) for global damping α and step
/// Δt: c1 = (1 − αΔt/2)/(1 + αΔt/2), which multiplies the old velocity, and 1 + αΔt/2, which
/// divides the force term.
fn damping_factors(alpha: f64, dt: f64) -> (f64, f64) {
    let a = 0.5 * alpha * dt;
    ((1.0 - a) / (1.0 + a), 1.0 + a)
}

fn stale_after_load() -> bool {
    true
}

/// Laps of the phase timer (nothing when timing is off).
pub(crate) struct Clock<'a> {
    times: &'a mut Option<PhaseTimes>,
    last: Option<std::time::Instant>,
}

impl<'a> Clock<'a> {
    pub(crate) fn new(times: &'a mut Option<PhaseTimes>) -> Self {
        let last = times.map(|_| std::time::Instant::now());
        Clock { times, last }
    }

    /// Add the time since the last lap to the field `f` picks.
    pub(crate) fn lap(&mut self, f: impl FnOnce(&mut PhaseTimes) -> &mut f64) {
        if let (Some(t), Some(last)) = (self.times.as_mut(), self.last) {
            let now = std::time::Instant::now();
            *f(t) += (now - last).as_secs_f64();
            self.last = Some(now);
        }
    }
}

/// A touching pair as seen by measurement code.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Contact {
    pub i: usize,
    pub j: usize,
    /// Unit normal from i to j.
    pub n: [f64; 2],
    /// Centre distance.
    pub dist: f64,
    pub overlap: f64,
    /// Normal and shear force of the last force pass.
    pub force: PairForce,
}

impl Contact {
    /// The contact force on disc i, −Fn n + Fs t with t = (−n_y, n_x), along the current normal
    /// (j gets the opposite).
    pub fn force_on_i(&self) -> [f64; 2] {
        let (f, n) = (&self.force, self.n);
        [-f.fn_ * n[0] - f.ft * n[1], -f.fn_ * n[1] + f.ft * n[0]]
    }
}
