//! Small 2×2 tensor helpers, angle wrapping, and the stress invariants (3.40–3.42).

use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// A 2×2 tensor, `t[i][j]` = t_ij with index 0 = x (1), 1 = y (2).
pub type Tensor2 = [[f64; 2]; 2];

/// The zero tensor.
pub const ZERO2: Tensor2 = [[0.0; 2]; 2];

/// `x` wrapped into `[0, period)`. `rem_euclid` can return `period` itself for tiny negative
/// inputs (rounding), which would break the half-open interval the INTERFACE promises.
pub fn wrap(x: f64, period: f64) -> f64 {
    let r = x.rem_euclid(period);
    if r >= period { 0.0 } else { r }
}

/// Smallest distance between two directions that are equivalent modulo `period`.
pub fn angle_distance(x: f64, y: f64, period: f64) -> f64 {
    let d = wrap(x - y, period);
    d.min(period - d)
}

/// Amplitude ≥ 0 and direction in `[0, 2π/order)` of a harmonic `c cos kθ + s sin kθ`
/// written as `amp cos k(θ − dir)`, k = `order`. Choosing the direction this way is what makes
/// the reported amplitudes non-negative (INTERFACE "Conventions for contact data").
pub fn amplitude_direction(c: f64, s: f64, order: u32) -> (f64, f64) {
    let k = f64::from(order);
    let amp = c.hypot(s);
    let dir = if amp == 0.0 {
        0.0
    } else {
        wrap(s.atan2(c) / k, 2.0 * PI / k)
    };
    (amp, dir)
}

/// Sum of two tensors.
pub fn add(a: &Tensor2, b: &Tensor2) -> Tensor2 {
    [
        [a[0][0] + b[0][0], a[0][1] + b[0][1]],
        [a[1][0] + b[1][0], a[1][1] + b[1][1]],
    ]
}

/// `a` times a scalar.
pub fn scale(a: &Tensor2, k: f64) -> Tensor2 {
    [[a[0][0] * k, a[0][1] * k], [a[1][0] * k, a[1][1] * k]]
}

/// Outer product u_i v_j.
pub fn outer(u: [f64; 2], v: [f64; 2]) -> Tensor2 {
    [[u[0] * v[0], u[0] * v[1]], [u[1] * v[0], u[1] * v[1]]]
}

/// Invariants of a 2D stress tensor (tension positive), (3.40–3.42):
/// σn = (σ11+σ22)/2, σt = √(((σ11−σ22)/2)² + σ12²), cos 2θσ = (σ11−σ22)/(2σt),
/// sin 2θσ = σ12/σt. σ12 is the symmetric part (σ12+σ21)/2, because a measured average
/// stress is only symmetric to within the out-of-balance moments.
///
/// Because σt ≥ 0 and stresses are tension positive, θσ is the direction of the algebraically
/// largest (least compressive) principal stress; the most compressive one is at θσ + π/2.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StressInvariants {
    /// Mean stress σn (3.40), negative in compression.
    pub sigma_n: f64,
    /// Deviatoric stress σt ≥ 0 (3.41).
    pub sigma_t: f64,
    /// Principal direction θσ in `[0, π)` (3.42); 0 when σt = 0.
    pub theta_sigma: f64,
    /// Stress ratio a_σ = σt/|σn| ≥ 0, the quantity (3.46–3.47) predict. sin φ = a_σ (5.5).
    pub a_sigma: f64,
}

impl StressInvariants {
    /// Invariants of `s` by (3.40–3.42).
    pub fn of(s: &Tensor2) -> Self {
        let sigma_n = 0.5 * (s[0][0] + s[1][1]);
        let half_diff = 0.5 * (s[0][0] - s[1][1]);
        let shear = 0.5 * (s[0][1] + s[1][0]);
        let (sigma_t, theta_sigma) = amplitude_direction(half_diff, shear, 2);
        StressInvariants {
            sigma_n,
            sigma_t,
            theta_sigma,
            a_sigma: sigma_t / sigma_n.abs(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrap_stays_half_open() {
        assert_eq!(wrap(-1e-300, PI), 0.0);
        assert!((wrap(-0.5, PI) - (PI - 0.5)).abs() < 1e-15);
        assert!((wrap(7.0, PI) - (7.0 - 2.0 * PI)).abs() < 1e-15);
    }

    #[test]
    fn invariants_of_uniaxial_compression() {
        // σ11 = −3 (more compressive), σ22 = −1: σn = −2, σt = 1, the least compressive
        // direction is y so θσ = π/2.
        let inv = StressInvariants::of(&[[-3.0, 0.0], [0.0, -1.0]]);
        assert_eq!(inv.sigma_n, -2.0);
        assert_eq!(inv.sigma_t, 1.0);
        assert!((inv.theta_sigma - PI / 2.0).abs() < 1e-15);
        assert_eq!(inv.a_sigma, 0.5);
        // Pure shear σ12 > 0: θσ = π/4 (docs/method.md §8, path 1).
        let inv = StressInvariants::of(&[[-2.0, 0.5], [0.5, -2.0]]);
        assert!((inv.theta_sigma - PI / 4.0).abs() < 1e-15);
    }

    #[test]
    fn amplitude_direction_makes_amplitude_positive() {
        // −0.3 cos 2θ = 0.3 cos 2(θ − π/2).
        let (amp, dir) = amplitude_direction(-0.3, 0.0, 2);
        assert!((amp - 0.3).abs() < 1e-15 && (dir - PI / 2.0).abs() < 1e-15);
        // order 4: direction in [0, π/2).
        let (amp, dir) = amplitude_direction(0.0, -0.2, 4);
        assert!((amp - 0.2).abs() < 1e-15 && (dir - 3.0 * PI / 8.0).abs() < 1e-15);
    }
}
