//! Benchmark samples: a dense thesis-like periodic patch (log-normal sizes, μ = 0.5, σn =
//! −2.0e6, coordination about 4), tiled when large so preparation stays in seconds.

use crate::apparatus::control::{BoundaryMotion, Control};
use crate::apparatus::measure::Measurement;
use crate::apparatus::servo::{Component, Servo, suggested_gain};
use crate::apparatus::stage::{EndCondition, Stage};
use crate::apparatus::test::{Event, TestError, TestRun};
use crate::engine::domain::Domain;
use crate::engine::health::DemError;
use crate::engine::world::World;
use crate::prep::packing::{PackingSpec, dense_periodic, tile};
use crate::prep::sample::Sample;
use crate::prep::sizes;

/// Patch size and tiling for about `n` discs: the smallest k with k² | n and n/k² ≤ 1000, so
/// n = 1e3, 1e4, 1e5 are met exactly (1000, 4×2500→16×625, 100×1000).
pub fn tiling(n: usize) -> (usize, usize) {
    let n = n.max(2);
    for k in 1..=((n as f64).sqrt() as usize) {
        if n.is_multiple_of(k * k) && n / (k * k) <= 1000 {
            return (n / (k * k), k);
        }
    }
    let k = ((n as f64 / 1000.0).sqrt().ceil() as usize).max(1);
    (n.div_ceil(k * k), k)
}

/// A dense periodic sample of about `n` discs (exactly `n` when [`tiling`] finds a square
/// divisor), deterministic for a seed.
pub fn dense_sample(n: usize, seed: u64) -> Result<World, DemError> {
    let (patch, k) = tiling(n);
    let thesis = sizes::named("thesis-1000").expect("shipped distribution parses");
    let mut spec = PackingSpec::thesis(0.5, seed);
    spec.sizes = sizes::scaled(&thesis, patch);
    let w = dense_periodic(&spec)?;
    Ok(if k > 1 { tile(&w, k, k) } else { w })
}

/// One scene of the feature-cost benchmark: a prepared flexible-boundary sample with one
/// optional feature switched on (or the bare kernel), to be run for some cycles and timed.
pub struct FeatureScene {
    pub name: &'static str,
    pub detail: &'static str,
    pub run: SceneRun,
}

/// What a scene runs each cycle.
pub enum SceneRun {
    /// The engine's cycle alone (boundary discs held where they are).
    World(Box<World>),
    /// The apparatus's cycle (and its stage's measurements and extracts).
    Test(Box<TestRun>),
}

impl FeatureScene {
    /// Run `cycles` cycles; `extract` sees every data extract of a test scene.
    pub fn run(&mut self, cycles: u64, extract: &mut dyn FnMut(&TestRun, &Measurement)) -> Result<(), TestError> {
        match &mut self.run {
            SceneRun::World(w) => Ok(w.run(cycles)?),
            SceneRun::Test(t) => {
                let mut left = cycles;
                while left > 0 {
                    let before = t.cycle();
                    if let Event::Extract(m) = t.advance(left)? {
                        extract(t, &m);
                    }
                    left -= (t.cycle() - before).min(left);
                }
                Ok(())
            }
        }
    }
}

/// The feature-cost scenes on a prepared sample: the bare kernel (μ = 0, no contact damping,
/// open plane, boundary discs held), each kernel feature alone, then the apparatus's
/// features on top of friction (which a test always has): the flexible boundary, its
/// servo, and extracts every `extract_every` cycles.
pub fn feature_scenes(s: &Sample, extract_every: u64) -> Result<Vec<FeatureScene>, DemError> {
    let kernel = |mu: f64, coh: f64, beta: f64, periodic: bool| -> Box<World> {
        let mut w = s.world.clone();
        w.set_friction(mu);
        w.set_cohesion(coh);
        w.set_contact_damping(beta);
        if periodic {
            // The same discs in a periodic cell four times their extent: no pair crosses its
            // edge, so the pairs are the open plane's and only the periodic code path differs.
            let (mut lo, mut hi) = ([f64::MAX; 2], [f64::MIN; 2]);
            for k in &w.discs.kin {
                (lo[0], lo[1], hi[0], hi[1]) = (lo[0].min(k.x), lo[1].min(k.y), hi[0].max(k.x), hi[1].max(k.y));
            }
            let l = 4.0 * (hi[0] - lo[0]).max(hi[1] - lo[1]);
            for k in &mut w.discs.kin {
                k.x += 0.5 * l - 0.5 * (lo[0] + hi[0]);
                k.y += 0.5 * l - 0.5 * (lo[1] + hi[1]);
            }
            w.set_domain(Domain::Periodic { lx: l, ly: l });
        }
        Box::new(w)
    };
    let mean_force = {
        let (sum, n) = s.world.contacts().fold((0.0, 0usize), |(a, n), c| (a + c.force.fn_, n + (c.force.fn_ > 0.0) as usize));
        sum / n.max(1) as f64
    };
    let dt = s.world.params.dt;
    let sn = s.report.final_state.stress_inv.sigma_n;
    let kn_r = match s.world.types[0].stiffness {
        crate::engine::material::Stiffness::KnR(v) => v,
        crate::engine::material::Stiffness::Kn(kn) => kn * s.world.types[0].radius,
    };
    let test = |servos: bool, every: u64| -> Result<Box<TestRun>, DemError> {
        let servos = if servos { vec![Servo::hold(Component::S11, sn), Servo::hold(Component::S22, sn)] } else { vec![] };
        let stage = Stage {
            name: "hold".into(),
            control: Control {
                rate: [[0.0; 2]; 2],
                servos,
                gain: suggested_gain(sn, kn_r, dt),
                integral_cycles: 1000, track_cycles: 0,
                motion: BoundaryMotion::Responsive,
                affine: false,
            },
            until: vec![EndCondition::Cycles(u64::MAX / 2)],
            max_cycles: u64::MAX / 2,
            extract_every: if every > 0 { every } else { u64::MAX / 2 },
            relax: None,
            mu: None,
            damping: None,
            dynamic: None,
        };
        Ok(Box::new(TestRun::new(s.world.clone(), s.apparatus.clone(), vec![stage], vec![])?))
    };
    let mu = s.world.types[0].mu.max(0.5);
    Ok(vec![
        FeatureScene { name: "bare kernel", detail: "μ = 0, no contact damping, open plane, boundary discs held", run: SceneRun::World(kernel(0.0, 0.0, 0.0, false)) },
        FeatureScene { name: "friction", detail: "μ = 0.5: shear springs (4.4) and the Coulomb limit", run: SceneRun::World(kernel(mu, 0.0, 0.0, false)) },
        FeatureScene { name: "contact damping", detail: "β = 0.1 Δt: normal and shear dashpots (4.7)", run: SceneRun::World(kernel(0.0, 0.0, 0.1 * dt, false)) },
        FeatureScene { name: "cohesion", detail: "c = 1% of the mean normal force, μ = 0 (the friction code path)", run: SceneRun::World(kernel(0.0, 0.01 * mean_force, 0.0, false)) },
        FeatureScene { name: "periodic cell", detail: "the same discs in a periodic cell (shift per pair)", run: SceneRun::World(kernel(0.0, 0.0, 0.0, true)) },
        FeatureScene { name: "flexible boundary", detail: "μ = 0.5 + responsive boundary discs (4.20), hull every 10 cycles", run: SceneRun::Test(test(false, 0)?) },
        FeatureScene { name: "servo", detail: "flexible boundary + servos on σ11, σ22 ((4.16) every 10 cycles)", run: SceneRun::Test(test(true, 0)?) },
        FeatureScene { name: "extracts", detail: "servo + a full extract every 2000 cycles", run: SceneRun::Test(test(true, extract_every)?) },
    ])
}

#[cfg(test)]
mod tests {
    #[test]
    fn tiling_meets_round_sizes_exactly() {
        assert_eq!(super::tiling(1000), (1000, 1));
        assert_eq!(super::tiling(10_000), (625, 4));
        assert_eq!(super::tiling(100_000), (1000, 10));
        let (p, k) = super::tiling(99_991);
        assert!(p * k * k >= 99_991 && p <= 1000);
    }
}
