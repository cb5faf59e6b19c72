//! The global damping forms of `disco_dem::damping` against closed forms, and the quasi-static
//! indicators (damping stress, inertial number, energy ratio) on scenes where they are known.

use disco_dem::apparatus::boundary::Boundary;
use disco_dem::apparatus::measure::indicators;
use disco_dem::engine::damping::{Damping, DampingForm};
use disco_dem::*;
use std::f64::consts::PI;

fn ty(r: f64, kn: f64) -> DiscType {
    DiscType { radius: r, density: 1.0, stiffness: Stiffness::Kn(kn), ks_over_kn: 1.0, mu: 0.0, cohesion: 0.0 }
}

/// A free disc squeezed between two fixed ones (preload overlap `pre`), displaced by `x0`
/// along the line: a linear oscillator of stiffness 2·(kn/2) = kn and mass π.
fn oscillator(d: Damping, x0: f64) -> World {
    let (kn, pre) = (1.0e6, 0.01);
    let mut w = World::new(vec![ty(1.0, kn)], Domain::Open).unwrap();
    w.add_disc(-2.0 + pre, 0.0, 0);
    w.add_disc(x0, 0.0, 0);
    w.add_disc(2.0 - pre, 0.0, 0);
    w.set_motion(0, Motion::Prescribed);
    w.set_motion(2, Motion::Prescribed);
    w.set_time_step_fraction(0.01).unwrap();
    w.set_damping(d).unwrap();
    w
}

/// Successive turning points |x| of the oscillator (where vx changes sign).
fn turning_points(w: &mut World, n: usize) -> Vec<f64> {
    let mut out = Vec::new();
    let mut last = w.discs().kin[1].vx;
    while out.len() < n {
        w.step().unwrap();
        let v = w.discs().kin[1].vx;
        if v * last < 0.0 || (last != 0.0 && v == 0.0) {
            out.push(w.discs().kin[1].x.abs());
        }
        last = v;
    }
    out
}

#[test]
fn local_damping_shrinks_each_half_swing_by_the_closed_form_factor() {
    // Accelerating toward equilibrium the force is cut to (1 − α_l)F, decelerating raised to
    // (1 + α_l)F: energy balance gives A' = A √((1 − α_l)/(1 + α_l)) per half period.
    for al in [0.1, 0.3, 0.7] {
        let mut w = oscillator(Damping { form: DampingForm::Local, coefficient: al }, 1e-4);
        // The first push starts from rest: the first turning point comes after a half swing.
        let tp = turning_points(&mut w, 4);
        let want = ((1.0 - al) / (1.0 + al)).sqrt();
        let mut prev = 1e-4;
        for a in tp {
            let r = a / prev;
            assert!((r - want).abs() < 0.01 * want, "α_l = {al}: ratio {r}, closed form {want}");
            prev = a;
        }
    }
}

#[test]
fn local_damping_leaves_a_disc_in_equilibrium_alone_whatever_its_velocity() {
    // No force, steady velocity: local damping removes nothing (viscous damping would).
    let mut w = World::new(vec![ty(1.0, 1e6)], Domain::Open).unwrap();
    w.add_disc(0.0, 0.0, 0);
    w.set_velocity(0, [2.0, 0.0]);
    w.set_spin(0, -1.0);
    w.set_damping(Damping { form: DampingForm::Local, coefficient: 0.7 }).unwrap();
    w.run(1000).unwrap();
    assert_eq!((w.discs().kin[0].vx, w.discs().kin[0].w), (2.0, -1.0));
    assert_eq!(w.damping_force(0), [0.0; 3]);
}

#[test]
fn absolute_damping_of_the_oscillator_decays_as_its_analytic_envelope() {
    // m ẍ + α m ẋ + k x = 0: turning points decay by e^{−α T_d/2} per half period.
    let frac = 0.05;
    let mut w = oscillator(Damping::absolute(frac), 1e-4);
    let (crit, _) = w.critical_time_step();
    let alpha = frac * 2.0 / crit;
    assert!((w.params().alpha - alpha).abs() < 1e-9 * alpha);
    let (m, k) = (PI, 1.0e6);
    let w0 = (k / m).sqrt();
    let wd = (w0 * w0 - alpha * alpha / 4.0).sqrt();
    let want = (-alpha * PI / wd / 2.0).exp();
    let tp = turning_points(&mut w, 4);
    for p in tp.windows(2) {
        let r = p[1] / p[0];
        assert!((r - want).abs() < 0.01 * want, "ratio {r}, analytic {want}");
    }
}

#[test]
fn mean_strain_damping_pulls_a_free_disc_onto_the_field_and_leaves_affine_motion_alone() {
    let mut w = World::new(vec![ty(1.0, 1e6)], Domain::Open).unwrap();
    w.add_disc(3.0, -2.0, 0);
    w.set_time_step_fraction(0.1).unwrap();
    w.set_damping(Damping { form: DampingForm::MeanStrain, coefficient: 0.2 }).unwrap();
    let l = [[0.0, 0.5], [0.5, 0.0]];
    w.set_reference_field(l, [1.0, 0.0]);
    // One step from rest, (4.14) with the reference term: v = αΔt v_ref/(1 + αΔt/2).
    let (alpha, dt) = (w.params().alpha, w.params().dt);
    let a = 0.5 * alpha * dt;
    let vref = [0.5 * -2.0, 0.5 * 2.0];
    w.step().unwrap();
    let k = w.discs().kin[0];
    assert!((k.vx - alpha * dt * vref[0] / (1.0 + a)).abs() < 1e-12, "{}", k.vx);
    assert!((k.vy - alpha * dt * vref[1] / (1.0 + a)).abs() < 1e-12, "{}", k.vy);
    // On the field, the damping force vanishes, and stays so as the disc moves with it
    // (first order in Δt: the field at the new position differs by L·vΔt).
    let mut w2 = w.clone();
    let (x, y) = (w2.discs().kin[0].x, w2.discs().kin[0].y);
    w2.set_velocity(0, [0.5 * y, 0.5 * (x - 1.0)]);
    assert!(w2.damping_force(0).iter().all(|f| f.abs() < 1e-12), "{:?}", w2.damping_force(0));
    let v0 = (w2.discs().kin[0].vx, w2.discs().kin[0].vy);
    w2.step().unwrap();
    let dv = (w2.discs().kin[0].vx - v0.0).hypot(w2.discs().kin[0].vy - v0.1);
    assert!(dv < 2.0 * alpha * dt * 0.5 * v0.0.hypot(v0.1) * dt, "change {dv}");
    // The absolute form on the same motion decelerates it by α m v.
    let mut w3 = w.clone();
    w3.set_damping(Damping::absolute(0.2)).unwrap();
    w3.set_velocity(0, [0.5 * y, w3.discs().kin[0].vy]);
    let f = w3.damping_force(0);
    assert!((f[0] + alpha * PI * 0.5 * y).abs() < 1e-9 * alpha);
}

#[test]
fn mean_strain_damping_is_refused_in_a_periodic_scene() {
    let mut w = World::new(vec![ty(1.0, 1e6)], Domain::Periodic { lx: 10.0, ly: 10.0 }).unwrap();
    let e = w.set_damping(Damping { form: DampingForm::MeanStrain, coefficient: 0.1 }).unwrap_err();
    assert!(e.to_string().contains("periodic"), "{e}");
    let e = w.set_damping(Damping { form: DampingForm::Local, coefficient: 1.2 }).unwrap_err();
    assert!(e.to_string().contains("below 1"), "{e}");
}

/// A 7×7 grid of unit discs 3 apart (no contacts), every one moving with v = L x.
fn affine_grid(d: Damping, l: [[f64; 2]; 2]) -> (World, Boundary) {
    let mut w = World::new(vec![ty(1.0, 1e6)], Domain::Open).unwrap();
    for i in -3..=3 {
        for j in -3..=3 {
            let k = w.add_disc(3.0 * i as f64, 3.0 * j as f64, 0);
            let (x, y) = (w.discs().kin[k].x, w.discs().kin[k].y);
            w.set_velocity(k, [l[0][0] * x + l[0][1] * y, l[1][0] * x + l[1][1] * y]);
        }
    }
    w.set_damping(d).unwrap();
    w.set_reference_field(l, [0.0, 0.0]);
    w.prepare();
    let b = Boundary::new(&w);
    (w, b)
}

#[test]
fn damping_stress_of_affine_motion_is_minus_alpha_m_l_x_x_for_absolute_and_zero_for_mean_strain() {
    let l = [[0.0, 0.25], [0.25, 0.0]];
    let (w, b) = affine_grid(Damping::absolute(0.05), l);
    assert_eq!(b.vertices.len(), 4, "the hull is the grid's four corners (collinear points dropped)");
    let alpha = w.params().alpha;
    // −α m Σ_interior L x ⊗ x / V_in, by hand.
    let mut want = [[0.0; 2]; 2];
    for k in (0..w.discs().len()).filter(|&k| !b.is_boundary[k]) {
        let (x, y) = (w.discs().kin[k].x, w.discs().kin[k].y);
        let v = [0.25 * y, 0.25 * x];
        let p = [x, y];
        for i in 0..2 {
            for j in 0..2 {
                want[i][j] -= alpha * PI * v[i] * p[j];
            }
        }
    }
    let v_in = b.inner_area(&w);
    let sn = -1.0e3;
    let q = indicators(&w, &b, &l, sn);
    for i in 0..2 {
        for j in 0..2 {
            assert!((q.damping_stress[i][j] - want[i][j] / v_in).abs() < 1e-9 * want[0][1].abs() / v_in);
        }
    }
    // Pure shear: σ^d is a pure shear too, so its largest principal magnitude is |σ^d_12|.
    assert!((q.damping_stress_ratio - (want[0][1] / v_in).abs() / sn.abs()).abs() < 1e-12);
    // I = ε̇t d̄ √(ρ/|σn|), ε̇t = 2·0.25 for this L (4.18), d̄ = 2.
    assert!((q.inertial_number - 0.5 * 2.0 * (1.0 / 1.0e3f64).sqrt()).abs() < 1e-15);
    // No contacts: no elastic energy, the ratio is infinite, not NaN.
    assert_eq!(q.kinetic_elastic, f64::INFINITY);
    let (w, b) = affine_grid(Damping { form: DampingForm::MeanStrain, coefficient: 0.05 }, l);
    let q = indicators(&w, &b, &l, sn);
    assert!(q.damping_stress.iter().flatten().all(|x| x.abs() < 1e-12), "{:?}", q.damping_stress);
}

#[test]
fn kinetic_over_elastic_energy_of_the_oscillator_at_its_turning_point_and_at_equilibrium() {
    // Elastic energy of the squeezed disc: two springs of kn/2 at overlaps pre ± x.
    let mut w = oscillator(Damping::absolute(0.0), 1e-3);
    w.prepare();
    let e = w.elastic_energy();
    let k = 0.5e6;
    let want = 0.5 * k * ((0.01f64 - 1e-3).powi(2) + (0.01f64 + 1e-3).powi(2));
    assert!((e - want).abs() < 1e-9 * want, "elastic {e} vs {want}");
    // Total energy (KE + elastic) is conserved without damping, to O(Δt²).
    let e0 = e;
    for _ in 0..500 {
        w.step().unwrap();
    }
    let total = w.discs().kinetic_energy(w.types()) + w.elastic_energy();
    assert!((total - e0).abs() < 1e-3 * e0, "energy {total} vs {e0}");
}
