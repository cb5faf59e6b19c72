//! Synthetic sets drawn from known E(θ), f̄n(θ), f̄t(θ) recover their coefficients within
//! sampling error, that error shrinks like 1/√M, and rotating a set only shifts its directions.

mod common;

use common::{Design, rms};
use disco_fabric::{
    Analysis, Bin, Histogram, analyse, angle_distance, force_coefficients, force_tensors,
};
use std::f64::consts::PI;

const BINS: usize = 36;

/// The coefficients the histogram method gives for M → ∞ (see `Design::population_bins`).
fn population_target(d: &Design) -> disco_fabric::ForceCoefficients {
    let bins = d
        .population_bins(BINS)
        .into_iter()
        .map(|(theta, f_n, f_t)| Bin {
            theta,
            count: 1,
            f_n: Some(f_n),
            f_t: Some(f_t),
            l: Some(d.l0),
        })
        .collect();
    let h = Histogram {
        width: 2.0 * PI / BINS as f64,
        total: BINS,
        bins,
    };
    force_coefficients(&force_tensors(&h).expect("all bins filled"))
}

/// Errors of one analysis: [a, θa, b, θb, a_n, θf, a_t, θt, a_w, f_n0/target − 1].
fn errors(an: &Analysis, d: &Design, t: &disco_fabric::ForceCoefficients) -> [f64; 10] {
    [
        an.coefficients.a - d.a,
        angle_distance(an.coefficients.theta_a, d.theta_a, PI),
        an.coefficients.b - d.b,
        angle_distance(an.coefficients.theta_b, d.theta_b, PI / 2.0),
        an.coefficients.a_n - t.a_n,
        angle_distance(an.coefficients.theta_f, t.theta_f, PI),
        an.coefficients.a_t - t.a_t,
        angle_distance(an.coefficients.theta_t, t.theta_t, PI),
        an.coefficients.a_w - t.a_w,
        an.coefficients.f_n0 / t.f_n0 - 1.0,
    ]
}

const NAMES: [&str; 10] = [
    "a", "theta_a", "b", "theta_b", "a_n", "theta_f", "a_t", "theta_t", "a_w", "f_n0",
];

fn rms_errors(
    d: &Design,
    t: &disco_fabric::ForceCoefficients,
    m: usize,
    reps: u64,
    seed: u64,
) -> [f64; 10] {
    let all: Vec<[f64; 10]> = (0..reps)
        .map(|r| errors(&analyse(&d.sample(m, seed + r), BINS, None).unwrap(), d, t))
        .collect();
    std::array::from_fn(|k| rms(&all.iter().map(|e| e[k]).collect::<Vec<_>>()))
}

#[test]
fn population_target_is_the_design_up_to_bin_width() {
    // Guards the target itself: the finite bin width may only attenuate the force harmonics
    // by ≈ 1 − sin(w)/w ≈ 0.5 %, and must not move their directions.
    let d = Design::general();
    let t = population_target(&d);
    assert!((t.a_n / d.a_n - 1.0).abs() < 0.015, "a_n target {}", t.a_n);
    assert!((t.a_t / d.a_t - 1.0).abs() < 0.015, "a_t target {}", t.a_t);
    assert!(angle_distance(t.theta_f, d.theta_f, PI) < 2e-3);
    assert!(angle_distance(t.theta_t, d.theta_t, PI) < 2e-3);
    assert!((t.a_w - d.a_w).abs() < 2e-3);
    assert!((t.f_n0 / d.f_n0 - 1.0).abs() < 0.01);
}

#[test]
fn coefficients_recovered_and_error_shrinks_like_inverse_sqrt_m() {
    let d = Design::general();
    let t = population_target(&d);
    let small = rms_errors(&d, &t, 1_000, 24, 100);
    let large = rms_errors(&d, &t, 100_000, 24, 900);
    // Absolute accuracy at M = 1e5: amplitudes to ~0.01, directions to a few hundredths of a
    // radian (θb is the worst: δθ ≈ δb / (4b)).
    let bounds = [
        0.012, 0.02, 0.012, 0.05, 0.01, 0.02, 0.01, 0.03, 0.005, 0.005,
    ];
    for k in 0..10 {
        eprintln!(
            "{:>8}: rms {:.5} at M = 1e3, {:.6} at M = 1e5, ratio {:.2}",
            NAMES[k],
            small[k],
            large[k],
            small[k] / large[k]
        );
        assert!(
            large[k] < bounds[k],
            "{}: rms error {} at M = 1e5 exceeds {}",
            NAMES[k],
            large[k],
            bounds[k]
        );
        // √(1e5/1e3) = 10; 24 replicates estimate each RMS to ≈ 15 %, so [4, 25] is generous
        // yet excludes errors that do not shrink (ratio 1) or a bias (ratio → 1).
        let ratio = small[k] / large[k];
        assert!(
            (4.0..25.0).contains(&ratio),
            "{}: rms {} at 1e3, {} at 1e5, ratio {}",
            NAMES[k],
            small[k],
            large[k],
            ratio
        );
    }
}

#[test]
fn rotation_shifts_directions_and_keeps_amplitudes() {
    let d = Design::general();
    let set = d.sample(20_000, 7);
    let base = analyse(&set, BINS, None).unwrap();
    // A whole number of bins: the histogram is rotated too, so everything is invariant to
    // rounding. An arbitrary angle rebins the contacts: force coefficients then move only within
    // sampling error, contact-normal ones stay exact.
    for (alpha, force_tol) in [
        (7.0 * 2.0 * PI / BINS as f64, 1e-9),
        (0.4321, 0.02),
        (-2.0, 0.02),
    ] {
        let rotated: Vec<_> = set.iter().map(|c| c.rotated(alpha)).collect();
        let r = analyse(&rotated, BINS, None).unwrap();
        assert!(
            (r.coefficients.a - base.coefficients.a).abs() < 1e-12 && (r.coefficients.b - base.coefficients.b).abs() < 1e-12,
            "alpha {alpha}"
        );
        assert!(angle_distance(r.coefficients.theta_a, base.coefficients.theta_a + alpha, PI) < 1e-9);
        assert!(angle_distance(r.coefficients.theta_b, base.coefficients.theta_b + alpha, PI / 2.0) < 1e-9);
        assert!(
            (r.coefficients.a_n - base.coefficients.a_n).abs() < force_tol,
            "alpha {alpha}: a_n {} vs {}",
            r.coefficients.a_n,
            base.coefficients.a_n
        );
        assert!(
            (r.coefficients.a_t - base.coefficients.a_t).abs() < force_tol,
            "alpha {alpha}: a_t {} vs {}",
            r.coefficients.a_t,
            base.coefficients.a_t
        );
        assert!((r.coefficients.a_w - base.coefficients.a_w).abs() < force_tol);
        assert!((r.coefficients.f_n0 / base.coefficients.f_n0 - 1.0).abs() < force_tol);
        let dir_tol = if force_tol < 1e-6 { 1e-9 } else { 0.05 };
        assert!(
            angle_distance(r.coefficients.theta_f, base.coefficients.theta_f + alpha, PI) < dir_tol,
            "alpha {alpha}"
        );
        assert!(
            angle_distance(r.coefficients.theta_t, base.coefficients.theta_t + alpha, PI) < dir_tol,
            "alpha {alpha}"
        );
        // Reported ranges of the INTERFACE.
        for th in [r.coefficients.theta_a, r.coefficients.theta_f, r.coefficients.theta_t] {
            assert!((0.0..PI).contains(&th));
        }
        assert!((0.0..PI / 2.0).contains(&r.coefficients.theta_b));
    }
}

#[test]
fn fabric_tensor_anisotropy_equals_fourier_a() {
    // (3.15) a = 4 R_t / R_kk is the same number as |a_2| of (3.17–3.18).
    let set = Design::general().sample(5_000, 3);
    let r = analyse(&set, BINS, Some(123.0)).unwrap();
    assert!((r.fabric.a - r.coefficients.a).abs() < 1e-12);
    assert!(angle_distance(r.fabric.theta_r, r.coefficients.theta_a, PI) < 1e-9);
    let rr = r.fabric.r.unwrap();
    assert!((rr[0][0] + rr[1][1] - 5_000.0 / 123.0).abs() < 1e-9);
    assert_eq!(r.m_v, Some(5_000.0 / 123.0));
    // The harmonics list starts with a and b.
    assert!(
        (r.harmonics[0].amplitude - r.coefficients.a).abs() < 1e-15
            && (r.harmonics[1].amplitude - r.coefficients.b).abs() < 1e-15
    );
    // Sixth and eighth orders are absent from the design: sampling noise only.
    assert!(r.harmonics[2].amplitude < 0.06 && r.harmonics[3].amplitude < 0.06);
}

#[test]
fn mobilised_friction_follows_the_forms() {
    let d = Design::general();
    let r = analyse(&d.sample(200_000, 11), BINS, None).unwrap();
    for f in &r.friction {
        let truth = (d.f_t(f.theta) / d.f_n(f.theta)).abs();
        let measured = f.measured.expect("every bin filled");
        assert!(
            (measured - truth).abs() < 0.03,
            "θ {}: measured {measured} vs {truth}",
            f.theta
        );
        assert!(
            (f.predicted - truth).abs() < 0.03,
            "θ {}: predicted {} vs {truth}",
            f.theta,
            f.predicted
        );
    }
}
