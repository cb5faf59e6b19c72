//! Making samples (docs/method.md §7), after DISC's AUTODISC:
//!
//! 1. **Placement.** Discs, in a seeded random order, are placed without overlap at a random
//!    angle and a random *radial distance* (uniform in ρ, not in area) inside a circle, so the
//!    number density falls off as 1/ρ — on purpose, because compaction from the boundary
//!    would otherwise leave a dense rim around a loose core. A disc that finds no room after
//!    many tries widens the circle by 5%.
//! 2. **Geometric pre-compaction.** In passes, every disc (nearest to the centre first) moves
//!    toward the centre by at most a fifth of its radius, stopping short of the first disc it
//!    would touch; a blocked disc slides along the blocker's tangent if that still brings it
//!    closer. Nothing ever overlaps. Passes stop when the discs barely move.
//! 3. **DEM compaction with the apparatus** ([`crate::apparatus::control`], responsive boundary discs),
//!    stages of a [`TestRun`]. In the two frictionless stages the interior discs follow the
//!    applied strain rate too ([`Control::affine`]): compacted from the boundary alone, a
//!    sample of a few thousand discs kept a loose core (4000 discs: σn within 0.3 R at 19%
//!    of the sample's, 38% within 0.5 R); compacted homothetically it is uniform to ~6%
//!    (`cargo run --release -p disco-dem --example boundary_layer -- 1000 4000`, which
//!    prints the profile; [`SampleReport::core_stress_ratio`] records it for every sample).
//!    Mode 1 constant-rate isotropic compaction with μ = 0 until
//!    |σn| reaches 30% of the target; mode 3 hydrostatic servo to σn with μ = 0 (3× the
//!    suggested gain) until within 1% with the void ratio settled (range < 1e-3 over three
//!    extracts spaced 2000·√(N/400) cycles; frictionless packings near jamming relax very
//!    slowly, so this stage stops at a loose balance); then the test's friction with servos
//!    on σ11, σ22 and σ12 = 0 — σ11 = σ22 = σn, or for an anisotropic sample σ22/σ11 = K0
//!    with mean stress σn — until within 0.5% with the void ratio settled; finally the
//!    boundary is frozen and the sample relaxed (10× damping) to an out-of-balance ratio
//!    under 5e-3. If the relaxation cost more than 2% of the target stress (the sample was
//!    still creeping), the last two stages are repeated, at most 4 times.
//!
//! Seeded and reproducible: the same spec gives the bit-identical sample.
//! Units: thesis dimensionless values; stresses tension positive.

#![allow(clippy::needless_range_loop)]

use std::collections::HashMap;

use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::apparatus::measure::{Circle, Measurement, packing, sub_assembly};
use crate::apparatus::control::{Apparatus, BoundaryMotion, Control};
use crate::engine::domain::Domain;
use crate::engine::health::DemError;
use crate::engine::material::DiscType;
use crate::apparatus::servo::{Component, Servo, suggested_gain};
use crate::apparatus::stage::{EndCondition, Relax, Stage};
use crate::apparatus::test::{EndReason, Event, TestError, TestRun};
use crate::engine::world::World;

#[derive(Debug, Clone, Error, PartialEq)]
pub enum SampleError {
    #[error("invalid sample: {0}")]
    Invalid(String),
    #[error(transparent)]
    Dem(#[from] DemError),
    #[error("sample compaction failed: {0}")]
    Test(#[from] TestError),
    #[error("sample compaction stage '{stage}' did not converge in {cycles} cycles ({what})")]
    NotConverged { stage: String, cycles: u64, what: String },
}

/// What sample to make.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SampleSpec {
    /// (radius, count) rows (see [`crate::prep::sizes`]).
    pub sizes: Vec<(f64, usize)>,
    pub density: f64,
    /// kn·r, constant across sizes (thesis 3.75e10).
    pub kn_r: f64,
    pub ks_over_kn: f64,
    /// The test's friction coefficient (used in the last compaction stage).
    pub mu: f64,
    /// Target mean stress, tension positive (thesis −2.0e6).
    pub sigma_n: f64,
    /// σ22/σ11 of the final stage (1 for an isotropic sample).
    pub k0: f64,
    pub seed: u64,
    /// Δt as a fraction of the critical step (4.15).
    pub time_step_fraction: f64,
    /// Global damping α as a fraction of 2/Δt_crit (the smallest disc's contact frequency).
    pub damping: f64,
    /// Cycle limit of each compaction stage, for the thesis material (multiplied by
    /// [`stiffness_scale`] for stiffer ones).
    pub max_cycles: u64,
}

impl SampleSpec {
    /// A thesis-like sample: the named size distribution (scaled to `discs` if given), ρ = 1,
    /// kn·r = 3.75e10, ks/kn = 1, σn = −2.0e6, isotropic.
    pub fn thesis(sizes: Vec<(f64, usize)>, mu: f64, seed: u64) -> Self {
        SampleSpec {
            sizes,
            density: 1.0,
            kn_r: 3.75e10,
            ks_over_kn: 1.0,
            mu,
            sigma_n: -2.0e6,
            k0: 1.0,
            seed,
            time_step_fraction: 0.2,
            damping: 0.01,
            max_cycles: 200_000,
        }
    }

    pub fn validate(&self) -> Result<(), SampleError> {
        let bad = |m: String| Err(SampleError::Invalid(m));
        if self.sizes.iter().map(|s| s.1).sum::<usize>() < 3 {
            return bad("a sample needs at least 3 discs".into());
        }
        if let Some(r) = self.sizes.iter().find(|s| !(s.0 > 0.0 && s.0.is_finite())) {
            return bad(format!("radius must be a finite number > 0, got {}", r.0));
        }
        if !(self.sigma_n < 0.0 && self.sigma_n.is_finite()) {
            return bad(format!("confining stress σn must be compressive (< 0), got {}", self.sigma_n));
        }
        if !(self.k0 > 0.0 && self.k0.is_finite()) {
            return bad(format!("K0 must be > 0, got {}", self.k0));
        }
        if !(self.damping >= 0.0 && self.damping.is_finite()) {
            return bad(format!("damping must be ≥ 0, got {}", self.damping));
        }
        if self.max_cycles == 0 {
            return bad("max_cycles must be > 0".into());
        }
        for t in self.types(self.mu) {
            t.validate().map_err(SampleError::Invalid)?;
        }
        Ok(())
    }

    /// One disc type per size row, with friction `mu`.
    pub fn types(&self, mu: f64) -> Vec<DiscType> {
        crate::engine::material::size_family(&self.sizes, self.density, self.kn_r, self.ks_over_kn, mu)
    }
}

/// What the preparation produced.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SampleReport {
    /// Void ratio e0 and coordination number γ0 of the prepared sample.
    pub e0: f64,
    pub gamma0: f64,
    /// σn of the central circle of half the sample's radius (a sub-assembly) over σn of the
    /// sample: 1 for a uniformly stressed sample, under 1 for a loose core.
    pub core_stress_ratio: f64,
    /// Solid fraction after geometric pre-compaction (discs' area over the hull's).
    pub solid_fraction_geometric: f64,
    /// Cycles of each compaction stage and why it ended (a re-run of the last two stages,
    /// when the relaxed stress was off by more than 2%, adds entries). A stage's relaxation
    /// cycles are not counted (as in [`TestRun::stage_cycles`]), so the frozen-boundary
    /// relaxation stage counts 1.
    pub stage_cycles: Vec<u64>,
    pub stage_ends: Vec<crate::apparatus::test::EndReason>,
    /// The final measurement.
    pub final_state: Measurement,
}

/// A prepared sample: the world (friction = the spec's μ) and its apparatus.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Sample {
    pub world: World,
    pub apparatus: Apparatus,
    pub report: SampleReport,
}

/// Spatial hash of disc centres with square cells.
struct Grid {
    cell: f64,
    map: HashMap<(i64, i64), Vec<usize>>,
}

impl Grid {
    fn new(cell: f64) -> Self {
        Grid { cell, map: HashMap::new() }
    }
    fn key(&self, p: [f64; 2]) -> (i64, i64) {
        ((p[0] / self.cell).floor() as i64, (p[1] / self.cell).floor() as i64)
    }
    fn insert(&mut self, k: usize, p: [f64; 2]) {
        let key = self.key(p);
        self.map.entry(key).or_default().push(k);
    }
    fn remove(&mut self, k: usize, p: [f64; 2]) {
        let key = self.key(p);
        if let Some(v) = self.map.get_mut(&key) {
            v.retain(|&x| x != k);
        }
    }
    /// Discs in the cells within `reach` of p (visited in a fixed order).
    fn near(&self, p: [f64; 2], reach: f64, out: &mut Vec<usize>) {
        out.clear();
        let n = (reach / self.cell).ceil() as i64;
        let (cx, cy) = self.key(p);
        for dy in -n..=n {
            for dx in -n..=n {
                if let Some(v) = self.map.get(&(cx + dx, cy + dy)) {
                    out.extend_from_slice(v);
                }
            }
        }
    }
}

/// Steps 1 and 2: placement and geometric pre-compaction. Returns centres and type indices.
pub fn place(spec: &SampleSpec) -> Result<Placed, SampleError> {
    place_until(spec, &|| false).map(|p| p.expect("never stopped"))
}

/// Disc centres and type indices of a placement.
pub type Placed = (Vec<[f64; 2]>, Vec<u32>);

/// [`place`], giving up (`Ok(None)`) as soon as `stop` says so: placing 10 000 discs takes
/// seconds, 40 000 half a minute (measured), and a runner must be able to stop meanwhile.
pub fn place_until(spec: &SampleSpec, stop: &dyn Fn() -> bool) -> Result<Option<Placed>, SampleError> {
    spec.validate()?;
    let mut rng = Pcg64::seed_from_u64(spec.seed);
    let mut ty: Vec<u32> = Vec::new();
    for (t, &(_, c)) in spec.sizes.iter().enumerate() {
        ty.extend(std::iter::repeat_n(t as u32, c));
    }
    // Random order (Fisher–Yates).
    for i in (1..ty.len()).rev() {
        let j = rng.random_range(0..=i);
        ty.swap(i, j);
    }
    let radius = |t: u32| spec.sizes[t as usize].0;
    let rmax = spec.sizes.iter().map(|s| s.0).fold(0.0, f64::max);
    let solid: f64 = ty.iter().map(|&t| std::f64::consts::PI * radius(t).powi(2)).sum();
    // Generation circle: 25% solid on average over its area.
    let mut rg = (solid / (0.25 * std::f64::consts::PI)).sqrt();
    let mut grid = Grid::new(2.0 * rmax);
    let mut pos: Vec<[f64; 2]> = Vec::with_capacity(ty.len());
    let mut near = Vec::new();
    let fits = |p: [f64; 2], r: f64, pos: &[[f64; 2]], grid: &Grid, near: &mut Vec<usize>| {
        grid.near(p, r + rmax, near);
        near.iter().all(|&j| {
            let q = pos[j];
            let rr = r + radius(ty[j]);
            (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) >= rr * rr
        })
    };
    for k in 0..ty.len() {
        if k % 64 == 0 && stop() {
            return Ok(None);
        }
        let r = radius(ty[k]);
        let mut placed = false;
        for _ in 0..200 {
            for _ in 0..1000 {
                let th = rng.random_range(0.0..std::f64::consts::TAU);
                let rho = rng.random_range(0.0..rg);
                let p = [rho * th.cos(), rho * th.sin()];
                if fits(p, r, &pos, &grid, &mut near) {
                    pos.push(p);
                    grid.insert(k, p);
                    placed = true;
                    break;
                }
            }
            if placed {
                break;
            }
            rg *= 1.05;
        }
        if !placed {
            return Err(SampleError::Invalid(format!("could not place disc {k} of radius {r}")));
        }
    }
    if !precompact(&mut pos, &ty, spec, rmax, stop) {
        return Ok(None);
    }
    Ok(Some((pos, ty)))
}

/// Geometric pre-compaction toward the origin, nearest first, never overlapping.
/// False if `stop` cut it short.
fn precompact(pos: &mut [[f64; 2]], ty: &[u32], spec: &SampleSpec, rmax: f64, stop: &dyn Fn() -> bool) -> bool {
    let radius = |k: usize| spec.sizes[ty[k] as usize].0;
    let n = pos.len();
    let mut grid = Grid::new(2.0 * rmax);
    for (k, &p) in pos.iter().enumerate() {
        grid.insert(k, p);
    }
    let mut near = Vec::new();
    // Free travel of disc k from p along unit d, up to `max`; with the first disc hit.
    let travel = |k: usize, p: [f64; 2], d: [f64; 2], max: f64, pos: &[[f64; 2]], grid: &Grid, near: &mut Vec<usize>| {
        let rk = radius(k);
        grid.near(p, max + rk + rmax, near);
        let mut best = (max, None);
        for &j in near.iter() {
            if j == k {
                continue;
            }
            let q = pos[j];
            let rr = rk + radius(j);
            let m = [p[0] - q[0], p[1] - q[1]];
            let b = m[0] * d[0] + m[1] * d[1];
            let c = m[0] * m[0] + m[1] * m[1] - rr * rr;
            if b >= 0.0 {
                continue; // moving away from j
            }
            let disc = b * b - c;
            if disc < 0.0 {
                continue;
            }
            let t = (-b - disc.sqrt()).max(0.0);
            if t < best.0 {
                best = (t, Some(j));
            }
        }
        best
    };
    let mut order: Vec<usize> = (0..n).collect();
    let mean_r = (0..n).map(radius).sum::<f64>() / n as f64;
    for _pass in 0..400 {
        if stop() {
            return false;
        }
        order.sort_by(|&a, &b| {
            let (pa, pb) = (pos[a], pos[b]);
            (pa[0] * pa[0] + pa[1] * pa[1]).total_cmp(&(pb[0] * pb[0] + pb[1] * pb[1])).then(a.cmp(&b))
        });
        let mut moved = 0.0;
        for &k in &order {
            let p = pos[k];
            let dist = p[0].hypot(p[1]);
            if dist < 1e-9 {
                continue;
            }
            let rk = radius(k);
            let step = (0.2 * rk).min(dist);
            let gap = 1e-6 * rk;
            let d = [-p[0] / dist, -p[1] / dist];
            let (t, hit) = travel(k, p, d, step, pos, &grid, &mut near);
            let mut q = p;
            if t > gap {
                q = [p[0] + (t - gap) * d[0], p[1] + (t - gap) * d[1]];
            } else if let Some(j) = hit {
                // Slide along the blocker's tangent, on the side that approaches the centre.
                let o = pos[j];
                let (nx, ny) = (p[0] - o[0], p[1] - o[1]);
                let nl = nx.hypot(ny);
                let mut tang = [-ny / nl, nx / nl];
                let mut dot = tang[0] * d[0] + tang[1] * d[1];
                if dot < 0.0 {
                    tang = [-tang[0], -tang[1]];
                    dot = -dot;
                }
                if dot > 0.2 {
                    let (t2, _) = travel(k, p, tang, 0.5 * step, pos, &grid, &mut near);
                    if t2 > gap {
                        let c = [p[0] + (t2 - gap) * tang[0], p[1] + (t2 - gap) * tang[1]];
                        // The chord leaves j's contact circle; push back onto it if needed.
                        let (cx, cy) = (c[0] - o[0], c[1] - o[1]);
                        let cl = cx.hypot(cy);
                        let rr = rk + radius(j) + gap;
                        let c = if cl < rr { [o[0] + cx / cl * rr, o[1] + cy / cl * rr] } else { c };
                        if c[0].hypot(c[1]) < dist && no_overlap(k, c, pos, &grid, &mut near, &radius, rmax) {
                            q = c;
                        }
                    }
                }
            }
            if q != p {
                moved += (q[0] - p[0]).hypot(q[1] - p[1]);
                grid.remove(k, p);
                pos[k] = q;
                grid.insert(k, q);
            }
        }
        if moved < 1e-3 * mean_r * n as f64 {
            break;
        }
    }
    true
}

fn no_overlap(
    k: usize,
    p: [f64; 2],
    pos: &[[f64; 2]],
    grid: &Grid,
    near: &mut Vec<usize>,
    radius: &impl Fn(usize) -> f64,
    rmax: f64,
) -> bool {
    let rk = radius(k);
    grid.near(p, rk + rmax, near);
    near.iter().all(|&j| {
        j == k || {
            let rr = rk + radius(j);
            (p[0] - pos[j][0]).powi(2) + (p[1] - pos[j][1]).powi(2) >= rr * rr
        }
    })
}

/// Contact stiffness and density of the thesis material the compaction's cycle budgets were
/// tuned on (kn·r = 3.75e10, ρ = 1).
const REFERENCE_KN_R_OVER_DENSITY: f64 = 3.75e10;

/// How many more cycles a compaction needs than for the thesis material: the ratio of contact
/// frequencies √((kn·r/ρ) / (kn·r/ρ)_thesis), at least 1. Cycle budgets, ramps, extract
/// intervals and the approach strain per cycle are scaled by it, so a stiffer material is
/// compacted over the same physical time (in more, smaller steps) instead of being cut off
/// at the thesis's cycle counts. Measured before this scaling (kn·r = 3.75e11, 1000 discs):
/// the frictionless and friction stages both ran into their 200 000-cycle limits and the
/// sample came out at σn = −5.5e5 instead of −2.0e6, with e0 = 0.26 against 0.19.
pub fn stiffness_scale(spec: &SampleSpec) -> f64 {
    ((spec.kn_r / spec.density) / REFERENCE_KN_R_OVER_DENSITY).sqrt().max(1.0)
}

/// The compaction stages (step 3) for a world with time step `dt`.
pub fn compaction_stages(spec: &SampleSpec, dt: f64) -> Vec<Stage> {
    let sn = spec.sigma_n;
    let gain = suggested_gain(sn, spec.kn_r, dt);
    let motion = BoundaryMotion::Responsive;
    let scale = stiffness_scale(spec);
    let cycles = |n: u64| (n as f64 * scale).round() as u64;
    let approach = -1e-5 / scale / dt;
    let s11 = 2.0 * sn / (1.0 + spec.k0);
    let s22 = spec.k0 * s11;
    // Settling is judged over extracts whose spacing grows with the sample's diameter (the
    // time a disturbance needs to cross it): 2000 cycles for 400 discs.
    let discs: usize = spec.sizes.iter().map(|s| s.1).sum();
    let every = cycles((2000.0 * (discs as f64 / 400.0).sqrt().max(1.0)).round() as u64);
    let stage = |name: &str, control: Control, until: Vec<EndCondition>, mu: f64| Stage {
        name: name.into(),
        control,
        until,
        max_cycles: cycles(spec.max_cycles),
        extract_every: every,
        relax: None,
        mu: Some(mu),
        damping: None,
        dynamic: None,
    };
    vec![
        stage(
            "compaction mode 1 (μ = 0)",
            Control { rate: [[approach, 0.0], [0.0, approach]], servos: vec![], gain, integral_cycles: cycles(1000), track_cycles: 0, motion, affine: true },
            vec![EndCondition::MeanStressMagnitude(0.3 * sn)],
            0.0,
        ),
        stage(
            "hydrostatic servo (μ = 0)",
            // Frictionless compaction tolerates a 3× faster servo (measured: no overshoot).
            Control { rate: [[0.0; 2]; 2], servos: vec![Servo::hold(Component::Mean, sn)], gain: 3.0 * gain, integral_cycles: cycles(1000), track_cycles: 0, motion, affine: true },
            vec![EndCondition::Compacted { tol: 0.01, window: 3, void_tol: 1e-3 }],
            0.0,
        ),
        stage(
            "equilibrium with friction",
            Control {
                rate: [[0.0; 2]; 2],
                servos: vec![
                    Servo::ramp(Component::S11, s11, cycles(2000)),
                    Servo::ramp(Component::S22, s22, cycles(2000)),
                    Servo::hold(Component::S12, 0.0),
                ],
                gain,
                integral_cycles: cycles(1000), track_cycles: 0,
                motion,
                affine: false,
            },
            vec![EndCondition::Compacted { tol: 0.005, window: 3, void_tol: 1e-3 }],
            spec.mu,
        ),
        Stage {
            relax: Some(Relax { damping_factor: 10.0, tol: 5e-3, max_cycles: cycles(50_000) }),
            ..stage(
                "relaxation (boundary frozen)",
                Control { rate: [[0.0; 2]; 2], servos: vec![], gain, integral_cycles: 0, track_cycles: 0, motion, affine: false },
                vec![EndCondition::Cycles(1)],
                spec.mu,
            )
        },
    ]
}

/// A sample after its frictionless stages (placement, pre-compaction, mode 1 and the
/// hydrostatic servo, all with μ = 0): what every sample of the same [`SampleSpec::frictionless_key`]
/// shares, whatever its friction and K0. [`finish`] makes the sample from it.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Frictionless {
    pub world: World,
    pub apparatus: Apparatus,
    pub solid_fraction_geometric: f64,
    pub stage_cycles: Vec<u64>,
    pub stage_ends: Vec<EndReason>,
}

impl SampleSpec {
    /// The spec with what only the friction stages use (μ, K0) left out, as text (`{:?}`
    /// writes every f64 exactly): equal keys, equal [`Frictionless`] states.
    pub fn frictionless_key(&self) -> String {
        format!("{:?}", SampleSpec { mu: 0.0, k0: 1.0, ..self.clone() })
    }
}

/// Make a dense sample (steps 1–3): [`compact_frictionless`] then [`finish`].
pub fn prepare(spec: &SampleSpec) -> Result<Sample, SampleError> {
    finish(spec, compact_frictionless(spec)?)
}

/// Steps 1 and 2 and the frictionless stages of step 3 in one call: a [`Compacting`] run to
/// its end. Fails if the mode-1 approach never reaches its stress; the hydrostatic stage may
/// end at its cycle limit (the report shows it).
pub fn compact_frictionless(spec: &SampleSpec) -> Result<Frictionless, SampleError> {
    let mut c = Compacting::new(spec)?;
    loop {
        if let Some(f) = c.advance(u64::MAX)? {
            return Ok(f);
        }
    }
}

/// The friction stages of step 3 from a [`Frictionless`] state made with the same
/// [`SampleSpec::frictionless_key`], in one call: a [`Finishing`] run to its end.
pub fn finish(spec: &SampleSpec, base: Frictionless) -> Result<Sample, SampleError> {
    let mut f = Finishing::new(spec, base)?;
    loop {
        if let Some(s) = f.advance(u64::MAX)? {
            return Ok(s);
        }
    }
}

/// Re-runs of the last two compaction stages when the relaxed stress is off its target.
const MAX_ROUNDS: u32 = 4;

/// One step of a preparation's test run within a budget of cycles, which it reduces by the
/// cycles run. Like [`TestRun::advance`], nothing depends on how the cycles are sliced.
fn step(run: &mut TestRun, budget: &mut u64) -> Result<Event, SampleError> {
    let before = run.cycle();
    let ev = run.advance(*budget)?;
    *budget = budget.saturating_sub(run.cycle() - before);
    Ok(ev)
}

/// `"k/n name"` of a run's current stage, counted among the preparation's `n` stages from
/// `first` (the two parts of a preparation are two test runs).
fn stage_label(run: &TestRun, first: usize, n: usize) -> String {
    let k = run.stage.min(run.stages.len().saturating_sub(1));
    let name = run.stages.get(k).map_or("", |s| s.name.as_str());
    format!("{}/{n} {name}", first + k + 1)
}

/// The frictionless stages in progress ([`compact_frictionless`] as a resumable state
/// machine): a runner advances it a slice of cycles at a time, checkpoints it (it is
/// serde-serialisable) and stops between slices. Nothing depends on the slicing, so a run
/// stopped, stored and restored gives the bit-identical [`Frictionless`] state.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Compacting {
    run: TestRun,
    names: Vec<String>,
    /// The mode-1 stage's cycle cap as the spec states it (for its error).
    max_cycles: u64,
    solid_fraction_geometric: f64,
    stage_cycles: Vec<u64>,
    stage_ends: Vec<EndReason>,
    /// The latest measurement (for the error of a mode-1 stage that does not converge).
    last: Option<Measurement>,
    /// Both stages have ended: [`Compacting::advance`] only hands out the state.
    complete: bool,
}

impl Compacting {
    /// Placement and geometric pre-compaction (steps 1–2, 0.2 s for 1000 discs), and the
    /// frictionless stages ready to run.
    pub fn new(spec: &SampleSpec) -> Result<Compacting, SampleError> {
        Compacting::new_until(spec, &|| false).map(|c| c.expect("never stopped"))
    }

    /// [`Compacting::new`], giving up (`Ok(None)`) as soon as `stop` says so (placement is
    /// not checkpointed: it is redone, identically, next time).
    pub fn new_until(spec: &SampleSpec, stop: &dyn Fn() -> bool) -> Result<Option<Compacting>, SampleError> {
        let Some((pos, ty)) = place_until(spec, stop)? else { return Ok(None) };
        let mut w = World::new(spec.types(0.0), Domain::Open)?;
        // Renumber in row-major order of a coarse grid, so neighbours are near in memory.
        let cell = 8.0 * spec.sizes.iter().map(|s| s.0).fold(0.0, f64::max);
        let mut perm: Vec<usize> = (0..pos.len()).collect();
        perm.sort_by_key(|&k| (((pos[k][1] / cell).floor() as i64), (pos[k][0] * 1e6) as i64, k));
        for &k in &perm {
            w.add_disc(pos[k][0], pos[k][1], ty[k]);
        }
        w.set_time_step_fraction(spec.time_step_fraction)?;
        w.set_global_damping(w.damping_of_fraction(spec.damping));
        let mut app = Apparatus::new(&mut w);
        let solid_fraction_geometric = w.discs.solid_area() / app.boundary.area;
        app.refresh(&mut w);
        let mut stages = compaction_stages(spec, w.params.dt);
        stages.truncate(2);
        let names: Vec<String> = stages.iter().map(|s| s.name.clone()).collect();
        let run = TestRun::new(w, app, stages, vec![])?;
        Ok(Some(Compacting {
            run,
            names,
            max_cycles: (spec.max_cycles as f64 * stiffness_scale(spec)).round() as u64,
            solid_fraction_geometric,
            stage_cycles: Vec::new(),
            stage_ends: Vec::new(),
            last: None,
            complete: false,
        }))
    }

    /// Cycles run so far.
    pub fn cycle(&self) -> u64 {
        self.run.cycle()
    }

    /// Where the preparation is, for progress displays: `"2/4 hydrostatic servo (μ = 0)"`.
    pub fn stage(&self) -> String {
        stage_label(&self.run, 0, 4)
    }

    /// Run at most `max_cycles` more cycles: `Some(state)` when the frictionless stages are
    /// complete (later calls return it again), `None` when the budget ran out first.
    pub fn advance(&mut self, max_cycles: u64) -> Result<Option<Frictionless>, SampleError> {
        let mut budget = max_cycles;
        while !self.complete && budget > 0 {
            match step(&mut self.run, &mut budget)? {
                Event::Progress => return Ok(None),
                Event::Extract(m) => self.last = Some(*m),
                Event::StageDone { stage, reason } => {
                    self.stage_cycles.push(self.run.stage_cycles);
                    self.stage_ends.push(reason);
                    // The frictionless stage may stop at its cycle limit (the sample is then
                    // less settled, which the report shows); the mode-1 approach must reach
                    // its stress.
                    if reason == EndReason::CycleLimit && stage == 0 {
                        return Err(SampleError::NotConverged {
                            stage: self.names[stage].clone(),
                            cycles: self.max_cycles,
                            what: self.last.as_ref().map_or(String::new(), |m| {
                                format!(
                                    "σ = [{:.4e}, {:.4e}, {:.4e}], out-of-balance ratio {:.2e}",
                                    m.stress[0][0], m.stress[1][1], m.stress[0][1], m.balance.ratio
                                )
                            }),
                        });
                    }
                }
                Event::Finished(_) => self.complete = true,
            }
        }
        Ok(self.complete.then(|| Frictionless {
            world: self.run.world.clone(),
            apparatus: self.run.apparatus.clone(),
            solid_fraction_geometric: self.solid_fraction_geometric,
            stage_cycles: self.stage_cycles.clone(),
            stage_ends: self.stage_ends.clone(),
        }))
    }
}

/// The friction stages in progress ([`finish`] as a resumable state machine, like
/// [`Compacting`]): the test's friction with servos on σ11, σ22 and σ12, then the
/// relaxation, repeated while the relaxed stress is off its target.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Finishing {
    spec: SampleSpec,
    run: TestRun,
    /// 0: the friction stages; k ≥ 1: the k-th re-run of them (at most [`MAX_ROUNDS`]).
    round: u32,
    solid_fraction_geometric: f64,
    stage_cycles: Vec<u64>,
    stage_ends: Vec<EndReason>,
    /// The latest measurement (the sample's final state once the last round ends).
    last: Option<Measurement>,
    /// The last round has ended: [`Finishing::advance`] only hands out the sample.
    complete: bool,
}

impl Finishing {
    /// The friction stages ready to run on `base` (made with the same
    /// [`SampleSpec::frictionless_key`] as `spec`).
    pub fn new(spec: &SampleSpec, base: Frictionless) -> Result<Finishing, SampleError> {
        let Frictionless { world, apparatus, solid_fraction_geometric, stage_cycles, stage_ends } = base;
        let friction = compaction_stages(spec, world.params.dt).split_off(2);
        let run = TestRun::new(world, apparatus, friction, vec![])?;
        Ok(Finishing {
            spec: spec.clone(),
            run,
            round: 0,
            solid_fraction_geometric,
            stage_cycles,
            stage_ends,
            last: None,
            complete: false,
        })
    }

    /// Cycles run so far (the frictionless stages' included).
    pub fn cycle(&self) -> u64 {
        self.run.cycle()
    }

    /// Where the preparation is, for progress displays: `"3/4 equilibrium with friction"`,
    /// or `"re-compaction 1: 3/4 equilibrium with friction"`.
    pub fn stage(&self) -> String {
        let label = stage_label(&self.run, 2, 4);
        if self.round == 0 { label } else { format!("re-compaction {}: {label}", self.round) }
    }

    /// Relative deviation of a measured stress from the spec's target.
    fn off(&self, m: &Measurement) -> f64 {
        let (sn, k0) = (self.spec.sigma_n, self.spec.k0);
        (m.stress[0][0] - 2.0 * sn / (1.0 + k0)).abs().max((m.stress[1][1] - 2.0 * k0 * sn / (1.0 + k0)).abs()) / sn.abs()
    }

    /// Run at most `max_cycles` more cycles: `Some(sample)` when the preparation is complete
    /// (later calls return it again), `None` when the budget ran out first.
    pub fn advance(&mut self, max_cycles: u64) -> Result<Option<Sample>, SampleError> {
        let mut budget = max_cycles;
        while !self.complete && budget > 0 {
            match step(&mut self.run, &mut budget)? {
                Event::Progress => return Ok(None),
                Event::Extract(m) => self.last = Some(*m),
                Event::StageDone { reason, .. } => {
                    // Every round's stages, as `stage_ends` has them (a re-compaction round
                    // was listed by its last stage alone, the relaxation's one cycle).
                    self.stage_cycles.push(self.run.stage_cycles);
                    self.stage_ends.push(reason);
                }
                Event::Finished(_) => {
                    let last = self.last.as_ref().ok_or_else(|| SampleError::Invalid("no final measurement".into()))?;
                    // A sample still creeping when the friction stage ended loses stress when
                    // the boundary is frozen (measured: 40% for 4000 discs). Servo and relax
                    // again until the relaxed stress is within 2% of the target.
                    if self.round < MAX_ROUNDS && self.off(last) >= 0.02 {
                        let again = compaction_stages(&self.spec, self.run.world.params.dt).split_off(2);
                        let (w, a) = (self.run.world.clone(), self.run.apparatus.clone());
                        self.run = TestRun::new(w, a, again, vec![])?;
                        self.round += 1;
                    } else {
                        self.complete = true;
                    }
                }
            }
        }
        if self.complete { self.sample().map(Some) } else { Ok(None) }
    }

    /// The prepared sample, once the last round has ended.
    fn sample(&self) -> Result<Sample, SampleError> {
        let spec = &self.spec;
        let final_state = self.last.clone().ok_or_else(|| SampleError::Invalid("no final measurement".into()))?;
        let (world, apparatus) = (self.run.world.clone(), self.run.apparatus.clone());
        // A sample that never reached its stress is not a sample of the test asked for: fail.
        if self.off(&final_state) > 0.05 {
            return Err(SampleError::NotConverged {
                stage: "relaxation (boundary frozen)".into(),
                cycles: world.cycle,
                what: format!(
                    "the relaxed stress σ = [{:.4e}, {:.4e}] is {:.0}% off the target σn = {:.4e} after {MAX_ROUNDS} \
                     re-compactions (out-of-balance ratio {:.2e}): the packing does not hold its stress once the \
                     boundary is frozen (seen with very few discs, one radius or a radius ratio of 10, K0 far from 1, \
                     and |σn|/kn·r outside the range of `stability::confining_stress`)",
                    final_state.stress[0][0],
                    final_state.stress[1][1],
                    100.0 * self.off(&final_state),
                    spec.sigma_n,
                    final_state.balance.ratio
                ),
            });
        }
        let p = packing(&world, &apparatus.boundary);
        let b = &apparatus.boundary;
        let core = Circle { centre: b.centroid, radius: 0.5 * (b.area / std::f64::consts::PI).sqrt() };
        let core_stress_ratio = sub_assembly(&world, &core).invariants.sigma_n / final_state.stress_inv.sigma_n;
        Ok(Sample {
            report: SampleReport {
                e0: p.void_ratio,
                gamma0: p.gamma,
                core_stress_ratio,
                solid_fraction_geometric: self.solid_fraction_geometric,
                stage_cycles: self.stage_cycles.clone(),
                stage_ends: self.stage_ends.clone(),
                final_state,
            },
            world,
            apparatus,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Serialised and restored between every slice, as a runner's checkpoints do.
    fn restored<T: Serialize + serde::de::DeserializeOwned>(t: &T) -> T {
        postcard::from_bytes(&postcard::to_stdvec(t).unwrap()).unwrap()
    }

    /// Both parts of a preparation advanced in small slices, serialised and restored between
    /// every one, make the bit-identical frictionless state of [`compact_frictionless`] and
    /// the bit-identical outcome of [`finish`] for two μ sharing that state: μ = 0.5 a
    /// sample after a re-compaction round, μ = 0.1 the same refusal (its relaxed stress stays
    /// 6% off).
    #[test]
    fn a_sliced_and_restored_preparation_equals_compact_frictionless_and_finish() {
        let sizes = crate::prep::sizes::scaled(&crate::prep::sizes::named("thesis-1000").unwrap(), 60);
        let spec = SampleSpec::thesis(sizes, 0.5, 5);
        let base = compact_frictionless(&spec).unwrap();
        let mut c = Compacting::new(&spec).unwrap();
        let mut slices = 0;
        let sliced_base = loop {
            c = restored(&c);
            slices += 1;
            if let Some(f) = c.advance(7_919).unwrap() {
                break f;
            }
        };
        assert!(slices > 5, "the frictionless stages were cut {slices} times");
        assert_eq!(postcard::to_stdvec(&sliced_base).unwrap(), postcard::to_stdvec(&base).unwrap());
        assert_eq!(c.advance(1).unwrap().map(|f| f.world.cycle), Some(base.world.cycle), "done stays done");
        let bytes = |s: Result<Sample, SampleError>| s.map(|s| postcard::to_stdvec(&s).unwrap());
        for mu in [0.5, 0.1] {
            let spec = SampleSpec { mu, ..spec.clone() };
            assert_eq!(spec.frictionless_key(), SampleSpec { mu: 0.5, ..spec.clone() }.frictionless_key());
            let whole = finish(&spec, base.clone());
            // The runner finishes from the stored (serialised) frictionless state.
            let mut f = Finishing::new(&spec, restored(&sliced_base)).unwrap();
            let mut slices = 0;
            let sliced = loop {
                f = restored(&f);
                slices += 1;
                match f.advance(3_001) {
                    Ok(None) => {}
                    Ok(Some(s)) => break Ok(s),
                    Err(e) => break Err(e),
                }
            };
            assert!(slices > 5, "μ = {mu}: the friction stages were cut {slices} times");
            if mu == 0.5 {
                let s = whole.as_ref().expect("μ = 0.5 makes a sample");
                assert!(s.report.stage_cycles.len() > 4, "a re-compaction round ran: {:?}", s.report.stage_cycles);
                // Every stage of every round is listed with its end.
                assert_eq!(s.report.stage_cycles.len(), s.report.stage_ends.len(), "{:?}", s.report.stage_cycles);
                assert!(s.report.stage_cycles.iter().filter(|&&c| c > 1).count() > 3, "{:?}", s.report.stage_cycles);
                assert_eq!(f.advance(1).unwrap().map(|s| s.world.cycle), Some(s.world.cycle), "done stays done");
            } else {
                assert!(matches!(whole, Err(SampleError::NotConverged { .. })), "μ = 0.1 is refused: {:?}", whole.as_ref().err());
            }
            assert_eq!(bytes(sliced), bytes(whole), "μ = {mu}");
        }
    }
}
