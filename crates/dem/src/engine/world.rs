//! A scene and its calculation cycle: contact forces at x(N) from v(N−½), then (4.14) and
//! (4.3) for every disc.
//!
//! Determinism: discs are cut into fixed blocks (a constant, not the thread count); every disc
//! sums its in-block contact forces in pair order, then its cross-block ones in pair order, and
//! every reduction runs over the blocks combined in order. A run is therefore bit-identical for
//! any number of rayon threads, and a scene restored from its serialised state continues
//! bit-identically.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::engine::contact::{LawParams, PairConst, PairForce, force_range};
use crate::engine::discs::{Discs, Kin, Motion};
use crate::engine::domain::Domain;
use crate::engine::health::{DemError, HealthLimits};
use crate::engine::material::DiscType;
use crate::engine::neighbor::{BLOCK, Pairs};
/// Below this many discs the parallel path costs more than it saves.
const PAR_MIN_DISCS: usize = 8192;

/// Scene-wide numerical settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Params {
    /// Time step Δt.
    pub dt: f64,
    /// Global (mass-proportional) damping α of (4.10), 1/time.
    pub alpha: f64,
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
    /// Upper bound of any disc's displacement since the last neighbour rebuild.
    disp_bound: f64,
    /// Derived data must be recomputed before the next force pass (always after loading).
    #[serde(skip, default = "stale_after_load")]
    stale: bool,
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
            params: Params { dt: 0.0, alpha: 0.0, beta: 0.0, gravity: [0.0; 2], skin: 0.1 * rmin },
            health: HealthLimits::default(),
            parallel: Parallel::Auto,
            cycle: 0,
            stats: CycleStats::default(),
            disp_bound: f64::INFINITY,
            stale: true,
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

    /// Force a neighbour rebuild before the next cycle.
    fn invalidate_neighbors(&mut self) {
        self.disp_bound = f64::INFINITY;
    }

    /// Set a disc's motion mode.
    pub fn set_motion(&mut self, k: usize, m: Motion) {
        self.discs.motion[k] = m;
        self.stale = true;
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
        for k in 0..d.kin.len() {
            let t = &self.types[d.ty[k] as usize];
            d.kin[k].r = t.radius;
            d.integ.push(match d.motion[k] {
                Motion::Free => [c1, c2 / t.mass(), c2 / t.inertia(), c2],
                Motion::Prescribed => [1.0, 0.0, 0.0, 0.0],
            });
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

    /// One calculation cycle.
    pub fn step(&mut self) -> Result<(), DemError> {
        self.prepare();
        let law = LawParams { dt: self.params.dt, beta: self.params.beta };
        let (damp, fric) = (law.beta > 0.0, self.pairs.any_friction);
        let grav = self.params.gravity != [0.0, 0.0];
        let (sum_v2, max_v2) = match (damp, fric, grav) {
            (false, false, false) => self.cycle_with::<false, false, false>(law),
            (false, true, false) => self.cycle_with::<false, true, false>(law),
            (true, false, false) => self.cycle_with::<true, false, false>(law),
            (true, true, false) => self.cycle_with::<true, true, false>(law),
            (false, false, true) => self.cycle_with::<false, false, true>(law),
            (false, true, true) => self.cycle_with::<false, true, true>(law),
            (true, false, true) => self.cycle_with::<true, false, true>(law),
            (true, true, true) => self.cycle_with::<true, true, true>(law),
        };
        self.cycle += 1;
        let max_speed = max_v2.sqrt();
        self.stats.max_speed = max_speed;
        self.disp_bound += max_speed * self.params.dt;
        self.check(sum_v2)
    }

    /// Run `n` cycles, stopping at the first numerical failure.
    pub fn run(&mut self, n: u64) -> Result<(), DemError> {
        for _ in 0..n {
            self.step()?;
        }
        Ok(())
    }

    /// Contact forces (moment = r Σ Fs, (4.6)) then (4.14)/(4.3); returns (Σ|v|², max |v|²)
    /// reduced over fixed disc blocks.
    ///
    /// Discs are cut into fixed blocks of [`BLOCK`] discs (independent of the thread count).
    /// Phase 1, per block: the block's pairs (those whose i is in it; pairs are sorted by i)
    /// are computed and scattered into i, and into j when j is in the same block. Phase 2, per
    /// block: each disc adds its cross-block pairs (it is their j) in pair order, then the block
    /// is integrated. Each disc's force is thus a fixed sum — in-block terms in pair order, then
    /// cross-block terms in pair order — whether the blocks run on one thread or many.
    fn cycle_with<const DAMP: bool, const FRIC: bool, const GRAV: bool>(
        &mut self,
        law: LawParams,
    ) -> (f64, f64) {
        let parallel = self.use_parallel();
        let (dt, g) = (self.params.dt, self.params.gravity);
        let d = &mut self.discs;
        let pairs = &mut self.pairs;
        let kin = &d.kin;
        let n = kin.len();
        let bounds = &pairs.block_pairs;
        if n <= BLOCK {
            // One block: phase 1 alone, without the block bookkeeping (same sums).
            let force = &mut d.force;
            force.iter_mut().for_each(|f| *f = [0.0; 3]);
            force_range::<DAMP, FRIC>(&pairs.consts, &mut pairs.fs, &mut pairs.out, kin, law, |_, i, j, f| {
                let a = &mut force[i];
                a[0] += f.fx;
                a[1] += f.fy;
                a[2] += f.ft * kin[i].r;
                let b = &mut force[j];
                b[0] -= f.fx;
                b[1] -= f.fy;
                b[2] += f.ft * kin[j].r;
            });
            return integrate_chunk::<GRAV>(&mut d.kin, &mut d.rot, &d.force, &d.integ, dt, g);
        }
        // Phase 1.
        {
            let consts = split_by(&pairs.consts, bounds);
            let fs = split_by_mut(&mut pairs.fs, bounds);
            let out = split_by_mut(&mut pairs.out, bounds);
            let forces: Vec<&mut [[f64; 3]]> = d.force.chunks_mut(BLOCK).collect();
            let work = |(b, (((c, fs), out), force)): (usize, (((&[PairConst], &mut [f64]), &mut [PairForce]), &mut [[f64; 3]]))| {
                let lo = b * BLOCK;
                let hi = (lo + BLOCK).min(n);
                force.iter_mut().for_each(|f| *f = [0.0; 3]);
                force_range::<DAMP, FRIC>(c, fs, out, kin, law, |_, i, j, f| {
                    let a = &mut force[i - lo];
                    a[0] += f.fx;
                    a[1] += f.fy;
                    a[2] += f.ft * kin[i].r;
                    if j < hi {
                        let bj = &mut force[j - lo];
                        bj[0] -= f.fx;
                        bj[1] -= f.fy;
                        bj[2] += f.ft * kin[j].r;
                    }
                });
            };
            let it = consts.into_iter().zip(fs).zip(out).zip(forces).enumerate();
            if parallel {
                it.collect::<Vec<_>>().into_par_iter().for_each(work);
            } else {
                it.for_each(work);
            }
        }
        // Phase 2 and integration.
        let (out, cross, start) = (&pairs.out, &pairs.cross, &pairs.cross_start);
        let block = |(b, (((k, r), f), c)): (usize, (((&mut [Kin], &mut [f64]), &mut [[f64; 3]]), &[[f64; 4]]))| {
            for (o, fk) in f.iter_mut().enumerate() {
                let disc = b * BLOCK + o;
                let rk = k[o].r;
                for &p in &cross[start[disc] as usize..start[disc + 1] as usize] {
                    let pf: &PairForce = &out[p as usize];
                    fk[0] -= pf.fx;
                    fk[1] -= pf.fy;
                    fk[2] += pf.ft * rk;
                }
            }
            integrate_chunk::<GRAV>(k, r, f, c, dt, g)
        };
        let parts: Vec<(f64, f64)> = if parallel {
            d.kin
                .par_chunks_mut(BLOCK)
                .zip(d.rot.par_chunks_mut(BLOCK))
                .zip(d.force.par_chunks_mut(BLOCK))
                .zip(d.integ.par_chunks(BLOCK))
                .enumerate()
                .map(block)
                .collect()
        } else {
            d.kin
                .chunks_mut(BLOCK)
                .zip(d.rot.chunks_mut(BLOCK))
                .zip(d.force.chunks_mut(BLOCK))
                .zip(d.integ.chunks(BLOCK))
                .enumerate()
                .map(block)
                .collect()
        };
        parts.iter().fold((0.0, 0.0), |(s, m), &(ps, pm)| (s + ps, m.max(pm)))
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
        let ratio = |c: &PairConst| {
            let (a, b) = (&kin[c.i as usize], &kin[c.j as usize]);
            let (dx, dy) = (b.x - a.x + c.sx, b.y - a.y + c.sy);
            (a.r + b.r - (dx * dx + dy * dy).sqrt()) / a.r.min(b.r)
        };
        let consts = &self.pairs.consts;
        let first = if self.use_parallel() {
            consts.par_iter().position_first(|c| ratio(c) > limit)
        } else {
            consts.iter().position(|c| ratio(c) > limit)
        };
        match first {
            None => Ok(()),
            Some(p) => {
                let c = &consts[p];
                Err(DemError::Overlap { cycle: self.cycle, i: c.i as usize, j: c.j as usize, ratio: ratio(c), limit })
            }
        }
    }

    /// Pairs currently touching, with their geometry: (i, j, unit normal i→j, distance, force).
    pub fn contacts(&self) -> impl Iterator<Item = Contact> + '_ {
        self.pairs.consts.iter().zip(&self.pairs.out).filter_map(move |(c, o)| {
            let (a, b) = (&self.discs.kin[c.i as usize], &self.discs.kin[c.j as usize]);
            let (dx, dy) = (b.x - a.x + c.sx, b.y - a.y + c.sy);
            let d = (dx * dx + dy * dy).sqrt();
            if d >= a.r + b.r || d == 0.0 {
                return None;
            }
            Some(Contact {
                i: c.i as usize,
                j: c.j as usize,
                n: [dx / d, dy / d],
                dist: d,
                overlap: a.r + b.r - d,
                force: *o,
            })
        })
    }

    /// Largest out-of-balance force |ΣF| over free discs, and the largest contact force.
    pub fn unbalanced(&self) -> (f64, f64) {
        let mut fmax = 0.0f64;
        for (f, m) in self.discs.force.iter().zip(&self.discs.motion) {
            if *m == Motion::Free {
                fmax = fmax.max((f[0] * f[0] + f[1] * f[1]).sqrt());
            }
        }
        let cmax = self.pairs.out.iter().map(|o| o.fn_.hypot(o.ft)).fold(0.0, f64::max);
        (fmax, cmax)
    }

    /// Change the periodic cell affinely by strains (exx, eyy): positions and cell scale by
    /// (1 + e). Used to compact periodic packings. O(N + pairs), no full refresh.
    pub fn deform_periodic(&mut self, exx: f64, eyy: f64) {
        if let Domain::Periodic { lx, ly } = self.domain {
            let (fx, fy) = (1.0 + exx, 1.0 + eyy);
            for k in &mut self.discs.kin {
                k.x *= fx;
                k.y *= fy;
            }
            let (lx, ly) = (lx * fx, ly * fy);
            self.domain = Domain::Periodic { lx, ly };
            for (c, img) in self.pairs.consts.iter_mut().zip(&self.pairs.img) {
                c.sx = img[0] as f64 * lx;
                c.sy = img[1] as f64 * ly;
            }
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
        let mut moved = 0.0f64;
        for (k, m) in self.discs.kin.iter_mut().zip(&self.discs.motion) {
            if *m != crate::engine::discs::Motion::Free {
                continue;
            }
            let (dx, dy) = (k.x - centre[0], k.y - centre[1]);
            let (ux, uy) = (e[0][0] * dx + e[0][1] * dy, e[1][0] * dx + e[1][1] * dy);
            k.x += ux;
            k.y += uy;
            moved = moved.max(ux.hypot(uy));
        }
        self.disp_bound += moved;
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
        let (dt, alpha) = (self.params.dt, self.params.alpha);
        let (c1, den) = damping_factors(alpha, dt);
        for &k in discs {
            let (vx, vy, spin) = if respond {
                // Δt/(m(1+αΔt/2)) rounds differently from the free discs' (Δt/(1+αΔt/2))/m in
                // `refresh`; it is kept as it is because results are compared bit for bit.
                let t = &self.types[self.discs.ty[k] as usize];
                let f = self.discs.force[k];
                let (am, ai) = (dt / (t.mass() * den), dt / (t.inertia() * den));
                (f[0] * am, f[1] * am, self.discs.kin[k].w * c1 + f[2] * ai)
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

/// `v` cut at the offsets `bounds` (len = blocks + 1).
fn split_by<'a, T>(v: &'a [T], bounds: &[u32]) -> Vec<&'a [T]> {
    bounds.windows(2).map(|w| &v[w[0] as usize..w[1] as usize]).collect()
}

fn split_by_mut<'a, T>(mut v: &'a mut [T], bounds: &[u32]) -> Vec<&'a mut [T]> {
    let mut out = Vec::with_capacity(bounds.len());
    for w in bounds.windows(2) {
        let (head, tail) = v.split_at_mut((w[1] - w[0]) as usize);
        out.push(head);
        v = tail;
    }
    out
}

/// (4.14) and (4.3) for one chunk of discs; returns (Σ|v|² + (ωr)², max |v|²).
#[inline(always)]
fn integrate_chunk<const GRAV: bool>(
    kin: &mut [Kin],
    rot: &mut [f64],
    force: &[[f64; 3]],
    integ: &[[f64; 4]],
    dt: f64,
    g: [f64; 2],
) -> (f64, f64) {
    let (mut sum, mut max) = (0.0f64, 0.0f64);
    for (((k, th), f), c) in kin.iter_mut().zip(rot.iter_mut()).zip(force).zip(integ) {
        let [c1, am, ai, ag] = *c;
        // Work in registers: reading back just-stored fields stalls store forwarding.
        let mut vx = k.vx * c1 + f[0] * am;
        let mut vy = k.vy * c1 + f[1] * am;
        if GRAV {
            vx += g[0] * ag;
            vy += g[1] * ag;
        }
        let w = k.w * c1 + f[2] * ai;
        k.vx = vx;
        k.vy = vy;
        k.w = w;
        k.x += vx * dt;
        k.y += vy * dt;
        *th += w * dt;
        let v2 = vx * vx + vy * vy;
        sum += v2 + w * w * k.r * k.r;
        max = max.max(v2);
    }
    (sum, max)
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
    pub force: PairForce,
}
