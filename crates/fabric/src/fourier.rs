//! Fourier coefficients of the contact-normal distribution E(θ), (3.17–3.18).

use crate::contact::ContactVector;
use crate::tensor::amplitude_direction;
use serde::{Deserialize, Serialize};

/// One harmonic of E(θ) of order k = 2n:
/// a_k^c = (2/M_V) Σ cos kθ, a_k^s = (2/M_V) Σ sin kθ  (3.17–3.18),
/// written as `amplitude · cos k(θ − direction)` with amplitude ≥ 0 and direction in
/// `[0, 2π/k)`. E(θ) ≈ (1/2π)(1 + Σ_n amplitude_2n cos 2n(θ − direction_2n)).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Harmonic {
    /// k = 2n.
    pub order: u32,
    /// a_k^c (3.17).
    pub cos: f64,
    /// a_k^s (3.18).
    pub sin: f64,
    pub amplitude: f64,
    pub direction: f64,
}

/// The order-`order` harmonic of the contact normals, (3.17–3.18). Odd orders vanish for sets
/// made of θ, θ+π pairs, but are computed the same way if asked for.
pub fn harmonic(contacts: &[ContactVector], order: u32) -> Harmonic {
    let k = f64::from(order);
    let (mut c, mut s) = (0.0, 0.0);
    for v in contacts {
        let (sn, cs) = (k * v.theta()).sin_cos();
        c += cs;
        s += sn;
    }
    let m = contacts.len() as f64;
    let (c, s) = (2.0 * c / m, 2.0 * s / m);
    let (amplitude, direction) = amplitude_direction(c, s, order);
    Harmonic {
        order,
        cos: c,
        sin: s,
        amplitude,
        direction,
    }
}

/// Harmonics of orders 2, 4, …, `max_order` (the general 2n-order form of (3.17–3.18)).
pub fn harmonics(contacts: &[ContactVector], max_order: u32) -> Vec<Harmonic> {
    (1..=max_order / 2)
        .map(|n| harmonic(contacts, 2 * n))
        .collect()
}

/// The thesis's 4th-order description E(θ) = (1/2π)(1 + a cos 2(θ−θa) + b cos 4(θ−θb)):
/// a = |a_2| with θa ∈ [0, π), b = |a_4| with θb ∈ [0, π/2).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NormalCoefficients {
    pub a: f64,
    pub theta_a: f64,
    pub b: f64,
    pub theta_b: f64,
}

/// a, θa, b, θb of the contact normals from (3.17–3.18).
pub fn normal_coefficients(contacts: &[ContactVector]) -> NormalCoefficients {
    let h2 = harmonic(contacts, 2);
    let h4 = harmonic(contacts, 4);
    NormalCoefficients {
        a: h2.amplitude,
        theta_a: h2.direction,
        b: h4.amplitude,
        theta_b: h4.direction,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn four_vectors_along_axes_have_pure_fourth_harmonic() {
        // Normals at 0, π/2, π, 3π/2: cos 2θ sums to 0, cos 4θ = 1 each → a = 0, b = 2, θb = 0.
        let cs: Vec<_> = (0..4)
            .map(|k| ContactVector::at_angle(k as f64 * PI / 2.0, 1.0, 0.0, 1.0))
            .collect();
        let n = normal_coefficients(&cs);
        assert!(n.a < 1e-12);
        assert!((n.b - 2.0).abs() < 1e-12);
        assert!(n.theta_b < 1e-12 || (PI / 2.0 - n.theta_b) < 1e-12);
        // A pair along 30°: a_2 = 2 cos 2(θ − 30°) → a = 2, θa = π/6.
        let cs = ContactVector::pair([3f64.sqrt(), 1.0], 1.0, 1.0, 1.0, 0.0).unwrap();
        let n = normal_coefficients(&cs);
        assert!((n.a - 2.0).abs() < 1e-12 && (n.theta_a - PI / 6.0).abs() < 1e-12);
        assert_eq!(harmonics(&cs, 8).len(), 4);
    }
}
