//! The stress–anisotropy relation on synthetic sets: coaxial prediction (3.47), the direct
//! average (4.16) against the forms, and the histogram stress (5.4) against the direct sum.

mod common;

use common::Design;
use disco_fabric::{
    ContactVector, StressInvariants, analyse, angle_distance, contact_stress, histogram,
    histogram_stress,
};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;
use std::f64::consts::PI;

#[test]
fn coaxial_set_predicts_half_sum_of_anisotropies() {
    for (theta, seed) in [(0.5, 1), (2.2, 2)] {
        let d = Design::coaxial(theta);
        let m = 200_000;
        let volume = 1.0e4;
        let r = analyse(&d.sample(m, seed), 36, Some(volume)).unwrap();
        let p = r.prediction.as_ref().unwrap();
        let half_sum = 0.5 * (r.coefficients.a + r.coefficients.a_n + r.coefficients.a_t);
        // (3.47) is ½(a + a_n + a_t) of the measured coefficients, and the general (3.46)
        // agrees with it because the recovered directions are coaxial within sampling error.
        assert!((p.a_sigma_pred_coaxial - half_sum).abs() < 1e-15);
        assert!(
            (p.a_sigma_pred - half_sum).abs() < 0.005,
            "θ {theta}: 3.46 {} vs 3.47 {half_sum}",
            p.a_sigma_pred
        );
        // The design's ½(0.3 + 0.4 + 0.2) = 0.45 (a_n, a_t attenuated ≈ 0.5 % by 36 bins).
        assert!((half_sum - 0.45).abs() < 0.01, "θ {theta}: {half_sum}");

        // The stress actually carried by the contacts (4.16).
        let measured = StressInvariants::of(r.stress.as_ref().unwrap());
        // Against the forms integrated exactly, only sampling error separates them.
        let exact = StressInvariants::of(&p.stress_exact);
        eprintln!(
            "θ {theta}: measured a_σ {:.4}, exact forms {:.4}, (3.46) {:.4}, (3.47) {:.4}",
            measured.a_sigma, exact.a_sigma, p.a_sigma_pred, half_sum
        );
        assert!(
            (measured.a_sigma - exact.a_sigma).abs() < 0.01,
            "θ {theta}: {} vs {}",
            measured.a_sigma,
            exact.a_sigma
        );
        assert!((measured.sigma_n / p.sigma_n_exact - 1.0).abs() < 0.01);
        assert!((exact.sigma_n / p.sigma_n_exact - 1.0).abs() < 1e-12);
        // Against the first-order prediction, second-order terms (≈ a·a_n/2 relative) remain,
        // but the shear term's sign is decisive: ½(a + a_n − a_t) = 0.25 would be far off.
        assert!(
            (measured.a_sigma - 0.45).abs() < 0.05,
            "θ {theta}: measured a_σ {}",
            measured.a_sigma
        );
        assert!((measured.sigma_n / p.sigma_n_pred - 1.0).abs() < 0.08);
        assert!(measured.sigma_n < 0.0, "compression is negative");
        // The most compressive direction is θa, so θσ (least compressive) is θa + π/2.
        assert!(angle_distance(measured.theta_sigma, theta + PI / 2.0, PI) < 0.02);
        assert!(angle_distance(p.theta_sigma_pred, theta + PI / 2.0, PI) < 0.02);
        // Percent errors against the measured tensor, and the ratio (3.48/3.49).
        let cmp = r.compare(r.stress.as_ref().unwrap()).unwrap();
        assert!(cmp.err_a_sigma_pct.abs() < 12.0, "{}", cmp.err_a_sigma_pct);
        assert!(cmp.err_sigma_n_exact_pct.abs() < 1.0);
        let m_ratio = r.stress.unwrap()[1][1] / r.stress.unwrap()[0][0];
        assert!(
            (p.ratio_22_11_pred / m_ratio - 1.0).abs() < 0.12,
            "{} vs {m_ratio}",
            p.ratio_22_11_pred
        );
        assert!((p.ratio_22_11_pred_coaxial / p.ratio_22_11_pred - 1.0).abs() < 0.02);
        // The histogram stress (5.4) of a set with scattered forces is close, not equal.
        assert!((p.sigma_n_hist / measured.sigma_n - 1.0).abs() < 0.01);
        assert!((p.sigma_t_hist / measured.sigma_t - 1.0).abs() < 0.03);
    }
}

#[test]
fn histogram_stress_equals_direct_sum_when_forces_are_bin_means() {
    // Every contact at its bin's centre direction with the bin's forces (lengths vary freely):
    // then Σ_bins (5.4) and Σ_contacts (4.16) are the same sums, to rounding.
    let d = Design::general();
    let bins = 36;
    let w = 2.0 * PI / bins as f64;
    let mut rng = Pcg64::seed_from_u64(42);
    let mut set = Vec::new();
    for g in 0..bins {
        let th = (g as f64 + 0.5) * w;
        let count = (d.e(th) * 4000.0 * w) as usize + rng.random_range(0..5usize);
        for _ in 0..count {
            set.push(ContactVector::at_angle(
                th,
                d.f_n(th),
                d.f_t(th),
                rng.random_range(0.8..1.2),
            ));
        }
    }
    for volume in [1.0, 777.5] {
        let direct = contact_stress(&set, volume);
        let hist = histogram_stress(&histogram(&set, bins).unwrap(), volume);
        for i in 0..2 {
            for j in 0..2 {
                assert!(
                    (direct[i][j] - hist[i][j]).abs() <= 1e-12 * direct[0][0].abs(),
                    "{i}{j}: {} vs {}",
                    direct[i][j],
                    hist[i][j]
                );
            }
        }
        // And the analysis reports the same numbers.
        let r = analyse(&set, bins, Some(volume)).unwrap();
        let p = r.prediction.unwrap();
        let inv = StressInvariants::of(&direct);
        assert!((p.sigma_n_hist / inv.sigma_n - 1.0).abs() < 1e-12);
        assert!((p.sigma_t_hist / inv.sigma_t - 1.0).abs() < 1e-12);
    }
    // Sanity: the sum is not trivially zero, and its asymmetric part is the mean shear force.
    let s = contact_stress(&set, 1.0);
    assert!(s[0][0] < 0.0 && s[1][1] < 0.0);
    let ft_sum: f64 = set.iter().map(|c| c.f_t * c.l).sum();
    assert!(((s[1][0] - s[0][1]) / ft_sum - 1.0).abs() < 1e-12);
}

#[test]
fn principal_counts_see_more_contacts_along_compression() {
    let d = Design::coaxial(0.3);
    let r = analyse(&d.sample(50_000, 9), 36, None).unwrap();
    // θσ of the contact stress is the least compressive direction θa + π/2.
    assert!(angle_distance(r.contact_theta_sigma, 0.3 + PI / 2.0, PI) < 0.03);
    let c = r.principal_counts;
    // Expected fractions within ±5°: (1 ± a)·(10°/180°); a = 0.3.
    let m = 50_000.0 * 10.0 / 180.0;
    assert!((c.across as f64 / (m * 1.3) - 1.0).abs() < 0.1, "{c:?}");
    assert!((c.along as f64 / (m * 0.7) - 1.0).abs() < 0.1, "{c:?}");
    assert_eq!(r.force_frequency.counts.iter().sum::<usize>(), 50_000);
    assert_eq!(r.force_frequency.counts.len(), 40);
}
