//! Property-based tests (proptest) of the engine's invariants on random scenes (issue 10):
//! momentum is conserved when nothing drives the boundary; energy never increases with damping
//! and no driving; the stress of a packing in equilibrium is symmetric; the fabric and force
//! coefficients of a sample do not depend on how the sample is turned; and a scene
//! serialised at a random moment continues bit-identically.
//!
//! Scenes are small (10–60 discs) so that every property runs its cases in seconds.

use disco_dem::apparatus::control::{Apparatus, BoundaryMotion, Control};
use disco_dem::apparatus::servo::{Component, Servo, suggested_gain};
use disco_dem::apparatus::stage::{EndCondition, Stage};
use disco_dem::apparatus::test::{Event, TestError, TestRun};
use disco_dem::engine::contact::series;
use disco_dem::engine::stability::max_contact_damping_ratio;
use disco_dem::prep::packing::{PackingSpec, cell_stress, dense_periodic};
use disco_dem::prep::sizes;
use disco_dem::{DiscType, Domain, Stiffness, World};
use disco_fabric::{ContactVector, analyse};
use proptest::prelude::*;

/// `n` cases, or `PROPTEST_CASES` when set (to search harder: `PROPTEST_CASES=2000`).
fn cases(n: u32) -> u32 {
    std::env::var("PROPTEST_CASES").ok().and_then(|s| s.parse().ok()).unwrap_or(n)
}

/// `cases` random cases, no failure files (the minimal failing input is printed instead).
fn config(cases: u32) -> ProptestConfig {
    ProptestConfig { cases, failure_persistence: None, ..ProptestConfig::default() }
}

/// One disc of a random scene: position, velocity, spin, size class.
#[derive(Debug, Clone)]
struct Disc {
    x: f64,
    y: f64,
    v: [f64; 2],
    w: f64,
    ty: u32,
}

/// A random cluster: discs on a jittered grid whose spacing lets neighbours overlap by up to
/// 8% of a radius (under the health limit of 10%), at random velocities and spins.
fn cluster(max: usize) -> impl Strategy<Value = Vec<Disc>> {
    cluster_of(2, max)
}

/// As [`cluster`], with `min` to `max` discs.
fn cluster_of(min: usize, max: usize) -> impl Strategy<Value = Vec<Disc>> {
    (min..=max).prop_flat_map(|n| {
        prop::collection::vec(
            (-0.02f64..0.02, -0.02f64..0.02, -0.5f64..0.5, -0.5f64..0.5, -0.5f64..0.5, 0u32..2),
            n,
        )
        .prop_map(|v| {
            let side = (v.len() as f64).sqrt().ceil() as usize;
            v.into_iter()
                .enumerate()
                .map(|(k, (dx, dy, vx, vy, w, ty))| Disc {
                    // Pitch 1.96 ± 0.04 between centres of discs of radius 1 and 0.9: pairs of
                    // large discs overlap by up to 8% of a radius, small ones do not touch.
                    x: (k % side) as f64 * 1.96 + dx,
                    y: (k / side) as f64 * 1.96 + dy,
                    v: [vx, vy],
                    w,
                    ty,
                })
                .collect()
        })
    })
}

fn types(mu: f64) -> Vec<DiscType> {
    vec![DiscType::thesis(1.0, mu), DiscType::thesis(0.9, mu)]
}

/// A world of `discs` with friction `mu`, contact damping ζ = `zeta` (β = ζ Δt_crit) and
/// global damping `alpha` (fraction of 2/Δt_crit).
fn world(discs: &[Disc], mu: f64, zeta: f64, alpha: f64) -> World {
    let mut w = World::new(types(mu), Domain::Open).unwrap();
    for (k, d) in discs.iter().enumerate() {
        w.add_disc(d.x, d.y, d.ty);
        w.set_velocity(k, d.v);
        w.set_spin(k, d.w);
    }
    let crit = w.critical_time_step().0;
    w.set_contact_damping(zeta * crit);
    w.set_global_damping(w.damping_of_fraction(alpha));
    w
}

fn momentum(w: &World) -> ([f64; 2], f64) {
    let d = w.discs();
    let p = d.momentum(w.types());
    let scale = d.kin.iter().zip(&d.ty).map(|(k, &t)| w.types()[t as usize].mass() * k.vx.hypot(k.vy)).sum::<f64>();
    (p, scale)
}

/// ½ kn δ² over the touching pairs at the current positions (series springs).
fn normal_energy(w: &World) -> f64 {
    let (types, d, pairs) = (w.types(), w.discs(), w.pairs());
    pairs
        .keys
        .iter()
        .map(|&(i, j)| {
            let (a, b) = (&d.kin[i as usize], &d.kin[j as usize]);
            let (ta, tb) = (&types[d.ty[i as usize] as usize], &types[d.ty[j as usize] as usize]);
            let delta = a.r + b.r - (b.x - a.x).hypot(b.y - a.y);
            if delta > 0.0 { 0.5 * series(ta.kn(), tb.kn()) * delta * delta } else { 0.0 }
        })
        .sum()
}

/// ½ Fs²/ks of the shear springs (4.4), as the last force pass left them.
fn shear_energy(w: &World) -> f64 {
    let (types, d, pairs) = (w.types(), w.discs(), w.pairs());
    pairs
        .keys
        .iter()
        .zip(&pairs.fs)
        .map(|(&(i, j), fs)| {
            let ks = series(types[d.ty[i as usize] as usize].ks(), types[d.ty[j as usize] as usize].ks());
            if ks > 0.0 { 0.5 * fs * fs / ks } else { 0.0 }
        })
        .sum()
}

/// Kinetic energy from the velocities on either side of a step, ½ m v(N−½)·v(N+½) (+ the
/// same for spin): with the elastic energy at x(N) this is the leapfrog's conserved energy
/// for linear springs, so any increase is the scheme's, not a rounding of the half steps.
fn kinetic_across(w: &World, before: &[disco_dem::Kin]) -> f64 {
    let (types, d) = (w.types(), w.discs());
    before
        .iter()
        .zip(&d.kin)
        .zip(&d.ty)
        .map(|((a, b), &t)| {
            let t = &types[t as usize];
            0.5 * t.mass() * (a.vx * b.vx + a.vy * b.vy) + 0.5 * t.inertia() * a.w * b.w
        })
        .sum()
}

proptest! {
    #![proptest_config(config(cases(48)))]

    /// With no boundary motion, no global damping and no gravity every contact force acts on
    /// both discs equal and opposite, friction and dashpots included: Σ m v stays put.
    #[test]
    fn momentum_is_conserved_with_no_boundary_motion(discs in cluster(40), mu in 0.0f64..1.0, zeta in 0.0f64..max_contact_damping_ratio(0.2), cycles in 1u64..400) {
        let mut w = world(&discs, mu, zeta, 0.0);
        let (p0, scale) = momentum(&w);
        w.run(cycles).unwrap();
        let (p1, _) = momentum(&w);
        let tol = 1e-12 * scale.max(1e-300) * (cycles as f64).sqrt().max(1.0);
        prop_assert!((p1[0] - p0[0]).abs() <= tol && (p1[1] - p0[1]).abs() <= tol, "Σmv {p0:?} → {p1:?} (tol {tol:e})");
    }

    /// With damping (global, contact, or Coulomb slip, contact damping within its accepted
    /// range) and nothing driving the scene, the total energy never rises above where it
    /// started and ends below it. (Step by step it may rise a little: the explicit dashpot
    /// uses v(N−½), so at a velocity reversal it adds ½ c Δt |v(N+½)| (|v(N−½)| − |v(N+½)|).
    /// Past the range it may rise a lot: this property found ζ = 0.98 raising a sticking
    /// row's energy 56%, which set the range, `stability::max_contact_damping_ratio`.)
    #[test]
    fn energy_never_increases_with_damping_and_no_driving(discs in cluster(30), mu in 0.0f64..1.0, zeta in 0.0f64..max_contact_damping_ratio(0.2), alpha in 0.0f64..0.5, cycles in 2usize..300) {
        prop_assume!(zeta > 0.01 || alpha > 0.01);
        let e = energies(&discs, mu, zeta, alpha, cycles);
        let (e0, end) = (e[0], e[e.len() - 1]);
        let top = e.iter().copied().fold(0.0, f64::max);
        prop_assert!(top <= e0 * (1.0 + 1e-9), "energy rose above its start {e0:e} to {top:e}");
        prop_assert!(end <= e0, "energy ended at {end:e} above its start {e0:e}");
    }

    /// Without any damping or friction the same energy is conserved — exactly for linear
    /// springs; a contact that starts or ends inside a step is integrated across the kink of
    /// its force, an error of order (ωΔt)²: the worst proptest found was 2.1% at the standard
    /// step (f = 0.2) and 2.8e-4 at f = 0.02 over the same time, so the bound here (5e-4 at
    /// f = 0.02) also checks the bookkeeping (overlaps, kinetic energy across the step).
    #[test]
    fn energy_is_conserved_without_damping_or_friction(discs in cluster(30), cycles in 2usize..300) {
        let e = energies_at(&discs, 0.0, 0.0, 0.0, 10 * cycles, 0.02);
        let e0 = e[0];
        let worst = e.iter().map(|x| (x - e0).abs()).fold(0.0, f64::max);
        prop_assert!(worst <= 5e-4 * e0, "energy strayed {worst:e} from {e0:e}");
    }
}

fn energies(discs: &[Disc], mu: f64, zeta: f64, alpha: f64, cycles: usize) -> Vec<f64> {
    energies_at(discs, mu, zeta, alpha, cycles, 0.2)
}

/// The energy after each of `cycles` steps at time-step fraction `frac`: kinetic across the
/// step plus the elastic energy at x(N) (normal overlaps before the step, shear springs of
/// its force pass).
fn energies_at(discs: &[Disc], mu: f64, zeta: f64, alpha: f64, cycles: usize, frac: f64) -> Vec<f64> {
    let mut w = world(discs, mu, zeta, alpha);
    w.set_time_step_fraction(frac).unwrap();
    w.prepare();
    (0..cycles)
        .map(|_| {
            let before = w.discs().kin.clone();
            let normal = normal_energy(&w);
            w.step().unwrap();
            kinetic_across(&w, &before) + normal + shear_energy(&w)
        })
        .collect()
}

/// A small dense periodic packing of `n` discs (thesis sizes), relaxed with friction `mu`.
fn packing(n: usize, mu: f64, seed: u64) -> World {
    let mut spec = PackingSpec::thesis(mu, seed);
    spec.sizes = sizes::scaled(&sizes::named("thesis-1000").unwrap(), n);
    dense_periodic(&spec).unwrap()
}

proptest! {
    #![proptest_config(config(cases(6)))]

    /// A packing in static equilibrium has a symmetric stress: σ12 − σ21 = −(1/V) Σ Fs·d over
    /// contacts ≈ −(1/V) Σ of the discs' moments, which vanish in equilibrium.
    #[test]
    fn the_stress_of_a_packing_in_equilibrium_is_symmetric(n in 40usize..90, mu in 0.1f64..1.0, seed in 0u64..1000) {
        let w = packing(n, mu, seed);
        let s = cell_stress(&w);
        let (fu, fc) = w.unbalanced();
        prop_assert!(fu < 1e-3 * fc, "not in equilibrium: {fu:e} of {fc:e}");
        let asym = (s[0][1] - s[1][0]).abs() / (0.5 * (s[0][0] + s[1][1])).abs();
        prop_assert!(asym < 2e-3, "σ12 − σ21 is {asym:e} of σn: {s:?}");
    }
}

/// The contact vectors of a world as the fabric crate reads them (both sides of each contact).
fn vectors(w: &World) -> Vec<ContactVector> {
    let d = w.discs();
    w.contacts()
        .filter(|c| c.force.fn_ > 0.0)
        .flat_map(|c| {
            let (ri, rj) = (d.kin[c.i].r, d.kin[c.j].r);
            let v = |nx: f64, ny: f64, l: f64| ContactVector { nx, ny, nz: None, f_n: c.force.fn_, f_t: c.force.ft, l, disc: None, other: None };
            [v(c.n[0], c.n[1], ri), v(-c.n[0], -c.n[1], rj)]
        })
        .collect()
}

/// The discs of a periodic packing in the open plane, turned by `th` about the cell's centre,
/// at rest, with friction `mu`.
fn open_copy(p: &World, th: f64, mu: f64) -> World {
    let Domain::Periodic { lx, ly } = p.domain() else { panic!("a periodic packing") };
    let mut w = World::new(p.types().to_vec(), Domain::Open).unwrap();
    w.set_friction(mu);
    let (c, s) = (th.cos(), th.sin());
    let d = p.discs();
    for (k, t) in d.kin.iter().zip(&d.ty) {
        let (x, y) = (k.x.rem_euclid(lx) - 0.5 * lx, k.y.rem_euclid(ly) - 0.5 * ly);
        w.add_disc(c * x - s * y, s * x + c * y, *t);
    }
    w
}

#[allow(dead_code)]
fn rotated(discs: &[Disc], th: f64) -> Vec<Disc> {
    let (c, s) = (th.cos(), th.sin());
    discs
        .iter()
        .map(|d| Disc { x: c * d.x - s * d.y, y: s * d.x + c * d.y, v: [c * d.v[0] - s * d.v[1], s * d.v[0] + c * d.v[1]], ..d.clone() })
        .collect()
}

/// Angles of a coefficient that repeats every `period`: equal modulo it.
fn same_angle(a: f64, b: f64, period: f64) -> bool {
    let d = (a - b).rem_euclid(period);
    d.min(period - d) < 1e-6
}

proptest! {
    #![proptest_config(config(cases(48)))]

    /// A scene serialised at a random moment (shear springs, velocities, neighbour list and
    /// all) and restored continues exactly as the original: bit for bit.
    #[test]
    fn a_scene_restored_from_its_checkpoint_continues_bit_identically(discs in cluster(40), mu in 0.0f64..1.0, zeta in 0.0f64..2.0, alpha in 0.0f64..0.5, before in 0u64..300, after in 1u64..300) {
        let mut w = world(&discs, mu, zeta, alpha);
        w.run(before).unwrap();
        let bytes = postcard::to_allocvec(&w).unwrap();
        let mut restored: World = postcard::from_bytes(&bytes).unwrap();
        w.run(after).unwrap();
        restored.run(after).unwrap();
        prop_assert_eq!(postcard::to_allocvec(&w).unwrap(), postcard::to_allocvec(&restored).unwrap());
        prop_assert_eq!(w.discs().force.clone(), restored.discs().force.clone());
    }
}

proptest! {
    #![proptest_config(config(cases(24)))]

    /// A test (the apparatus straining a random cluster at a random rate, then a servo
    /// driving its mean stress to a random target) serialised between two random slices
    /// continues bit-identically, events and all.
    #[test]
    fn a_test_restored_from_its_checkpoint_continues_bit_identically(discs in cluster_of(9, 40), rate in -1e-6f64..1e-6, target in -3e6f64..-1e6, first_stage in 1u64..1500, every in 1u64..500, before in 0u64..2000, after in 1u64..2000) {
        let mut w = world(&discs, 0.5, 0.1, 0.03);
        let dt = w.params().dt;
        let app = Apparatus::new(&mut w);
        let control = |rate: f64, servos: Vec<Servo>| Control {
            rate: [[0.0, rate / dt], [rate / dt, 0.0]],
            servos,
            gain: suggested_gain(target, 3.75e10, dt),
            integral_cycles: 100, track_cycles: 0,
            motion: BoundaryMotion::Responsive,
            affine: false,
        };
        let stage = |name: &str, control: Control, cycles: u64| Stage {
            name: name.into(),
            control,
            until: vec![EndCondition::Cycles(cycles)],
            max_cycles: 100_000,
            extract_every: every,
            relax: None,
            mu: None,
            damping: None,
            dynamic: None,
        };
        let stages = vec![
            stage("strain", control(rate, vec![]), first_stage),
            stage("servo", control(0.0, vec![Servo::ramp(Component::Mean, target, 500)]), 100_000),
        ];
        let mut run = TestRun::new(w, app, stages, vec![]).unwrap();
        let slices = |run: &mut TestRun, n: u64| -> Result<Vec<Event>, TestError> {
            let mut events = Vec::new();
            let end = run.cycle() + n;
            while run.cycle() < end && run.finished().is_none() {
                events.push(run.advance(end - run.cycle())?);
            }
            Ok(events)
        };
        slices(&mut run, before).unwrap();
        let bytes = postcard::to_allocvec(&run).unwrap();
        let mut restored: TestRun = postcard::from_bytes(&bytes).unwrap();
        let (a, b) = (slices(&mut run, after), slices(&mut restored, after));
        prop_assert_eq!(&a, &b);
        prop_assert_eq!(postcard::to_allocvec(&run).unwrap(), postcard::to_allocvec(&restored).unwrap());
    }
}

proptest! {
    #![proptest_config(config(cases(24)))]

    /// Turning the sample by a whole number of histogram bins (and running it) turns every
    /// direction by that angle and leaves every magnitude — a, b, a_n, a_t, a_ω, f_n0 — as it
    /// was. The sample: a random dense packing taken out of its periodic cell (so its rim is
    /// free and every angle a symmetry), run for a few cycles.
    #[test]
    fn fabric_and_force_coefficients_do_not_depend_on_how_the_sample_is_turned(n in 40usize..80, seed in 0u64..1000, k in 0u32..36, mu in 0.0f64..1.0, cycles in 1u64..12) {
        let th = k as f64 * std::f64::consts::TAU / 36.0;
        let packed = packing(n, 0.5, seed);
        let mut a = open_copy(&packed, 0.0, mu);
        let mut b = open_copy(&packed, th, mu);
        a.run(cycles).unwrap();
        b.run(cycles).unwrap();
        let (va, vb) = (vectors(&a), vectors(&b));
        // Out of its cell the packing expands; a few cycles in it still has most contacts.
        prop_assert!(va.len() >= 8, "a dense packing has contacts: {}", va.len());
        prop_assert_eq!(va.len(), vb.len());
        let (fa, fb) = (analyse(&va, 36, None).unwrap().coefficients, analyse(&vb, 36, None).unwrap().coefficients);
        let close = |x: f64, y: f64| (x - y).abs() <= 1e-7 * (1.0 + x.abs().max(y.abs()));
        for (name, x, y) in [("a", fa.a, fb.a), ("b", fa.b, fb.b), ("a_n", fa.a_n, fb.a_n), ("a_t", fa.a_t, fb.a_t), ("a_w", fa.a_w, fb.a_w)] {
            prop_assert!(close(x, y), "{name}: {x} turned {y}");
        }
        prop_assert!((fa.f_n0 - fb.f_n0).abs() <= 1e-7 * fa.f_n0.abs(), "f_n0 {} vs {}", fa.f_n0, fb.f_n0);
        let pi = std::f64::consts::PI;
        for (name, mag, x, y, period) in [("θa", fa.a, fa.theta_a, fb.theta_a, pi), ("θf", fa.a_n, fa.theta_f, fb.theta_f, pi), ("θt", fa.a_t, fa.theta_t, fb.theta_t, pi), ("θb", fa.b, fa.theta_b, fb.theta_b, pi / 2.0)] {
            // An angle is defined only where its coefficient is not vanishingly small.
            if mag > 1e-6 {
                prop_assert!(same_angle(x + th, y, period), "{name}: {x} + {th} vs {y}");
            }
        }
    }
}

#[test]
fn a_stiffness_type_validates() {
    // The cluster's types are the thesis's (the properties above rely on it).
    assert!(types(0.5).iter().all(|t| t.validate().is_ok() && t.stiffness == Stiffness::KnR(3.75e10)));
}
