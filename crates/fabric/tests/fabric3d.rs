//! 3D fabric (2.34–2.47) on synthetic sphere contact sets.
#![allow(clippy::needless_range_loop)]

mod common;

use common::{rms, sample_sphere};
use disco_fabric::{FabricError, axisymmetric, fabric_3d};
use std::f64::consts::PI;

/// Largest |φ_ij − δ_ij/3| of a uniform set of `m` normals.
fn isotropy_error(m: usize, seed: u64) -> f64 {
    let set = sample_sphere(m, seed, |_| 1.0, 1.0);
    let volume = 50.0;
    let f = fabric_3d(&set, Some(volume)).unwrap();
    let r = f.r.unwrap();
    let m_v = m as f64 / volume;
    assert_eq!(f.invariants.r_kk, Some(m_v));
    let mut worst: f64 = 0.0;
    for i in 0..3 {
        for j in 0..3 {
            let target = if i == j { m_v / 3.0 } else { 0.0 };
            // R = m_v δ/3, compared normalised by m_v.
            worst = worst.max(((r[i][j] - target) / m_v).abs());
            assert!((f.normalised[i][j] - r[i][j] / m_v).abs() < 1e-12);
        }
    }
    worst
}

#[test]
fn isotropic_set_has_fabric_m_v_delta_over_three() {
    let small: Vec<f64> = (0..16).map(|s| isotropy_error(1_000, s)).collect();
    let large: Vec<f64> = (0..16).map(|s| isotropy_error(100_000, 100 + s)).collect();
    let (rs, rl) = (rms(&small), rms(&large));
    // sd of a component ≈ √(4/45 / M) ≈ 0.001 at M = 1e5; the worst of 9 is a few times that.
    assert!(rl < 0.004, "rms worst deviation {rl} at M = 1e5");
    assert!(
        (5.0..20.0).contains(&(rs / rl)),
        "ratio {} ({rs} / {rl})",
        rs / rl
    );
    let f = fabric_3d(&sample_sphere(100_000, 7, |_| 1.0, 1.0), None).unwrap();
    assert!(
        f.principal.iter().all(|a| a.abs() < 0.03),
        "{:?}",
        f.principal
    );
    assert!(f.invariants.j2 < 1e-5);
    assert!(f.r.is_none());
}

#[test]
fn axisymmetric_set_satisfies_2_46_and_2_47() {
    // E(Ω) = (1/4π)(1 + a_ij n_i n_j) with a_ij = a1 (3 u_i u_j − δ_ij)/2: axisymmetric about u
    // with principal values a1, −a1/2, −a1/2.
    let u = [1.0 / 3.0, 2.0 / 3.0, 2.0 / 3.0];
    for (a1, seed) in [(0.6, 1), (-0.5, 2)] {
        let e = |n: [f64; 3]| {
            let c = n[0] * u[0] + n[1] * u[1] + n[2] * u[2];
            1.0 + a1 * (3.0 * c * c - 1.0) / 2.0
        };
        let set = sample_sphere(200_000, seed, e, 1.0 + a1.abs());
        let f = fabric_3d(&set, None).unwrap();
        let ax = axisymmetric(&f);
        // (2.42–2.44): the recovered coefficient along the axis is the design's.
        assert!((ax.a_axis - a1).abs() < 0.02, "a1 {a1}: {:?}", f.principal);
        // (2.47): both transverse coefficients are −a1/2.
        for ap in ax.a_perp {
            assert!((ap - ax.a_perp_pred).abs() < 0.02, "a1 {a1}: {:?}", ax);
        }
        // (2.46): a1 = 5 (φ_axis − φ_⊥), with φ measured straight from the tensor along the
        // *design* axis (not the fitted one).
        let phi = f.normalised;
        let mut phi_u = 0.0;
        for i in 0..3 {
            for j in 0..3 {
                phi_u += u[i] * phi[i][j] * u[j];
            }
        }
        let phi_perp = (1.0 - phi_u) / 2.0;
        assert!(
            (5.0 * (phi_u - phi_perp) - a1).abs() < 0.02,
            "a1 {a1}: φ_u {phi_u}"
        );
        assert!((ax.a_axis_from_phi - ax.a_axis).abs() < 1e-12);
        let dot = ax.axis[0] * u[0] + ax.axis[1] * u[1] + ax.axis[2] * u[2];
        assert!(dot.abs() > 0.999, "axis {:?}", ax.axis);
        // The fitted E(Ω) is the design's along and across the axis.
        assert!((f.density(u) * 4.0 * PI - (1.0 + a1)).abs() < 0.03);
        assert!(f.principal.iter().sum::<f64>().abs() < 1e-12);
    }
}

#[test]
fn empty_and_bad_volume_rejected() {
    assert_eq!(fabric_3d(&[], None).unwrap_err(), FabricError::NoContacts);
    let set = sample_sphere(10, 1, |_| 1.0, 1.0);
    assert_eq!(
        fabric_3d(&set, Some(0.0)).unwrap_err(),
        FabricError::BadVolume(0.0)
    );
    // The 2D analysis refuses sphere data rather than silently projecting it.
    assert!(matches!(
        disco_fabric::analyse(&set, 36, None),
        Err(FabricError::NotPlanar { .. })
    ));
}
