//! Closed-form checks of the contact law and integrator on one, two or three discs.

use disco_dem::*;
use std::f64::consts::PI;

fn ty(r: f64, kn: f64, mu: f64) -> DiscType {
    DiscType { radius: r, density: 1.0, stiffness: Stiffness::Kn(kn), ks_over_kn: 1.0, mu, cohesion: 0.0 }
}

/// Two equal discs approaching head-on at ±1 with contact damping ratio ζ; returns the world
/// after separation, the cycles in contact and Δt.
fn collide(zeta: f64, frac: f64) -> (World, u64, f64) {
    let kn = 1.0e6;
    let mut w = World::new(vec![ty(1.0, kn, 0.0)], Domain::Open).unwrap();
    w.add_disc(-1.05, 0.0, 0);
    w.add_disc(1.05, 0.0, 0);
    w.set_velocity(0, [1.0, 0.0]);
    w.set_velocity(1, [-1.0, 0.0]);
    w.set_time_step_fraction(frac).unwrap();
    // cn = β k with k = kn/2 (series) and m* = m/2: ζ = cn / (2√(m* k)).
    let (m, k) = (PI, kn / 2.0);
    w.set_contact_damping(2.0 * zeta * (m / 2.0 / k).sqrt());
    let mut in_contact = 0;
    for _ in 0..200_000 {
        w.step().unwrap();
        if w.pairs().out.iter().any(|o| o.fn_ > 0.0) {
            in_contact += 1;
        } else if in_contact > 0 {
            break;
        }
    }
    let dt = w.params().dt;
    (w, in_contact, dt)
}

#[test]
fn undamped_head_on_collision_conserves_energy_and_momentum_and_lasts_pi_sqrt_m_over_k() {
    let (w, n, dt) = collide(0.0, 0.01);
    let ke = w.discs().kinetic_energy(w.types());
    let ke0 = PI; // 2 × ½ π 1²
    assert!((ke - ke0).abs() / ke0 < 1e-4, "KE {ke} vs {ke0}");
    let p = w.discs().momentum(w.types());
    assert!(p[0].abs() < 1e-12 && p[1].abs() < 1e-12, "momentum {p:?}");
    let tc = PI * ((PI / 2.0) / (1.0e6 / 2.0)).sqrt();
    let measured = n as f64 * dt;
    assert!((measured - tc).abs() / tc < 0.01, "contact time {measured} vs {tc}");
    assert!(w.discs().kin.iter().all(|k| k.w == 0.0), "head-on and frictionless: no spin");
}

#[test]
fn contact_damping_gives_the_analytic_restitution() {
    for zeta in [0.05f64, 0.2, 0.5] {
        let (w, _, _) = collide(zeta, 0.005);
        let e = -w.discs().kin[0].vx; // rebound over approach speed (1)
        // Spring–dashpot without tension: the contact ends when kδ + cδ̇ = 0, i.e. at
        // ω_d t = π − atan(2ζ√(1−ζ²)/(1−2ζ²)); the rebound speed there is
        // e^{−ζω t} |cos ω_d t − (ζ/√(1−ζ²)) sin ω_d t|.
        let s = (1.0 - zeta * zeta).sqrt();
        let phase = PI - (2.0 * zeta * s).atan2(1.0 - 2.0 * zeta * zeta);
        let x = zeta / s;
        let e_exact = ((-x * phase).exp() * (phase.cos() - x * phase.sin())).abs();
        assert!((e - e_exact).abs() / e_exact < 0.01, "ζ {zeta}: e {e} vs {e_exact}");
    }
}

#[test]
fn a_disc_pressed_onto_a_fixed_one_rests_at_overlap_f_over_k() {
    let kn = 1.0e6;
    let mut w = World::new(vec![ty(1.0, kn, 0.3)], Domain::Open).unwrap();
    w.add_disc(0.0, 0.0, 0);
    w.add_disc(0.0, 2.0, 0);
    w.set_motion(0, Motion::Prescribed);
    let g = 100.0;
    w.set_gravity([0.0, -g]);
    let (crit, _) = w.critical_time_step();
    w.set_global_damping(0.1 * 2.0 / crit);
    w.run(50_000).unwrap();
    let f = PI * g; // m g
    let k = kn / 2.0; // two kn in series
    let overlap = 2.0 - (w.discs().kin[1].y - w.discs().kin[0].y);
    assert!((overlap - f / k).abs() / (f / k) < 1e-6, "overlap {overlap} vs {}", f / k);
    assert_eq!(w.discs().kin[0].y, 0.0, "the fixed disc stays put");
}

/// Disc B rests on a fixed disc A with overlap 0.001 and spins at ω = 0.005 (both prescribed):
/// the shear displacement grows at ω r per unit time while the geometry stays the same.
fn spin_shear(mu: f64, steps: usize) -> (World, Vec<f64>) {
    let mut w = World::new(vec![ty(1.0, 1.0e6, mu)], Domain::Open).unwrap();
    w.add_disc(0.0, 0.0, 0);
    w.add_disc(0.0, 1.999, 0);
    w.set_motion(0, Motion::Prescribed);
    w.set_motion(1, Motion::Prescribed);
    w.set_spin(1, 0.005);
    w.set_time_step_fraction(0.1).unwrap();
    let mut ft = Vec::new();
    for _ in 0..steps {
        w.step().unwrap();
        ft.push(w.pairs().out[0].ft);
    }
    (w, ft)
}

#[test]
fn shear_force_grows_as_ks_ds_then_saturates_at_mu_fn_exactly() {
    let mu = 0.4;
    let (w, ft) = spin_shear(mu, 4000);
    let (ks, dt) = (0.5e6, w.params().dt);
    let fn_ = w.pairs().out[0].fn_;
    assert!((fn_ - 0.5e6 * 0.001).abs() < 1e-6 * fn_);
    // vs = −(ωA rA + ωB rB) = −0.005, so Fs = ks vs N Δt while the contact sticks.
    let mut elastic = 0;
    for (n, f) in ft.iter().enumerate() {
        let expect = -ks * 0.005 * (n + 1) as f64 * dt;
        if expect.abs() < mu * fn_ {
            assert!((f - expect).abs() <= 1e-9 * expect.abs(), "step {n}: {f} vs {expect}");
            elastic += 1;
        } else {
            assert_eq!(*f, -mu * fn_, "step {n}: sliding force sits exactly at the Coulomb limit");
        }
    }
    assert!(elastic > 10 && elastic < ft.len() - 10, "both regimes were seen");
}

#[test]
fn without_friction_there_is_no_shear_force() {
    let (_, ft) = spin_shear(0.0, 500);
    assert!(ft.iter().all(|&f| f == 0.0));
}

#[test]
fn oblique_collision_balances_moments_and_conserves_momentum() {
    let kn = 1.0e7;
    let mut w = World::new(vec![ty(1.0, kn, 0.5), ty(0.6, kn, 0.5)], Domain::Open).unwrap();
    w.add_disc(-2.0, 0.3, 0);
    w.add_disc(2.0, -0.3, 1);
    w.set_velocity(0, [1.0, 0.0]);
    w.set_velocity(1, [-1.5, 0.0]);
    w.set_spin(1, 0.7);
    w.set_time_step_fraction(0.02).unwrap();
    let p0 = w.discs().momentum(w.types());
    let l0 = w.discs().angular_momentum(w.types());
    let w0 = [w.discs().kin[0].w, w.discs().kin[1].w];
    let mut touched = false;
    for _ in 0..100_000 {
        w.step().unwrap();
        let c = w.pairs().out.iter().any(|o| o.fn_ > 0.0);
        touched |= c;
        if touched && !c {
            break;
        }
    }
    assert!(touched);
    let p = w.discs().momentum(w.types());
    assert!((p[0] - p0[0]).abs() < 1e-12 && (p[1] - p0[1]).abs() < 1e-12);
    // Each disc's spin changed by r ∫Fs dt / I with the same ∫Fs dt (4.6).
    let (ia, ib) = (w.types()[0].inertia(), w.types()[1].inertia());
    let ja = (w.discs().kin[0].w - w0[0]) * ia / 1.0;
    let jb = (w.discs().kin[1].w - w0[1]) * ib / 0.6;
    assert!(ja.abs() > 1e-3, "friction acted");
    assert!((ja - jb).abs() < 1e-9 * ja.abs(), "shear impulses {ja} vs {jb}");
    // M = r Fs puts the moment arm at r, not at the overlap midpoint, so angular momentum
    // is conserved up to the overlap's share of the arm (δ/r ~ 1e-3 here).
    let l = w.discs().angular_momentum(w.types());
    assert!((l - l0).abs() / l0.abs() < 2e-3, "L {l} vs {l0}");
}

#[test]
fn global_damping_decays_a_free_disc_as_4_14_predicts() {
    let mut w = World::new(vec![ty(1.0, 1e6, 0.0)], Domain::Open).unwrap();
    w.add_disc(0.0, 0.0, 0);
    w.set_velocity(0, [2.0, 0.0]);
    w.set_spin(0, 3.0);
    w.set_time_step_fraction(0.1).unwrap();
    w.set_global_damping(50.0);
    let n = 1000;
    w.run(n).unwrap();
    let a = 0.5 * w.params().alpha * w.params().dt;
    let factor = ((1.0 - a) / (1.0 + a)).powi(n as i32);
    assert!((w.discs().kin[0].vx - 2.0 * factor).abs() < 1e-12);
    assert!((w.discs().kin[0].w - 3.0 * factor).abs() < 1e-12);
    // And the continuous e^{−αt}, to second order in αΔt.
    let t = n as f64 * w.params().dt;
    assert!((factor - (-50.0 * t).exp()).abs() < 1e-4);
}

#[test]
fn time_step_above_the_stability_limit_is_refused() {
    let mut w = World::new(vec![ty(1.0, 1e6, 0.0)], Domain::Open).unwrap();
    let e = w.set_time_step_fraction(1.5).unwrap_err();
    assert!(matches!(e, DemError::TimeStepAboveStability { .. }));
    assert!(e.to_string().contains("stability limit"), "{e}");
}

#[test]
fn an_unstable_time_step_stops_with_an_error_naming_the_cycle_not_nan() {
    // A disc held on a fixed one by gravity: at 3× the critical step the contact
    // oscillation grows exponentially.
    let mut w = World::new(vec![ty(1.0, 1e6, 0.3)], Domain::Open).unwrap();
    w.add_disc(0.0, 0.0, 0);
    w.add_disc(0.0, 1.999, 0);
    w.set_motion(0, Motion::Prescribed);
    w.set_gravity([0.0, -100.0]);
    let (crit, _) = w.critical_time_step();
    w.set_time_step_unchecked(3.0 * crit);
    let err = w.run(10_000).unwrap_err();
    let msg = err.to_string();
    assert!(msg.starts_with("cycle "), "{msg}");
    assert!(msg.contains("time step too large"), "{msg}");
    assert!(
        matches!(err, DemError::Overlap { .. } | DemError::Runaway { .. }),
        "caught before anything became non-finite: {msg}"
    );
}
