//! Stress predicted from the anisotropy coefficients (3.43–3.49) and percent errors against a
//! measured stress.
//!
//! Derivation in this crate's sign convention (f_n > 0 in compression, f_t on the particle along
//! t = (−n_y, n_x), stress tension positive). With l̄ independent of θ the average stress of the
//! continuous forms is
//!
//! σ_ij = m_v l0 ∫ (−f̄n(θ) n_i n_j + f̄t(θ) t_i n_j) E(θ) dθ.
//!
//! Keeping terms of first order in the coefficients, with σn = −m_v l0 f_n0 / 2 (3.44):
//!
//! (σ11 − σ22)/2 + i σ12 = σn · ½ (a e^{2iθa} + a_n e^{2iθf} − a_t e^{2iθt}),
//!
//! so a_σ = σt/|σn| = ½ |a e^{2iθa} + a_n e^{2iθf} − a_t e^{2iθt}| (3.46). The minus in front of
//! a_t is the sign convention's: with f̄t = f_n0 (a_w − a_t sin 2(θ−θt)) and t = (−n_y, n_x),
//! shear forces that *resist* the deformation (the physical case) put θt a quarter turn from θa.
//! So "coaxial" here means θa = θf = θt − π/2 (mod π) — all three along the most compressive
//! principal direction, which is θσ + π/2 in the tension-positive invariants (3.42) — and then
//! a_σ = ½ (a + a_n + a_t) (3.47).
//!
//! Our reading of (3.48/3.49): σ22/σ11 of the first-order tensor, general (3.48), and in the
//! coaxial form (1 − A cos 2θa)/(1 + A cos 2θa), A = ½(a + a_n + a_t) (3.49).

use crate::histogram::Histogram;
use crate::stress::histogram_stress;
use crate::tensor::{StressInvariants, Tensor2};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// The coefficients of the thesis's forms, the INTERFACE keys:
/// E(θ) = (1/2π)(1 + a cos 2(θ−θa) + b cos 4(θ−θb)),
/// f̄n(θ) = f_n0 (1 + a_n cos 2(θ−θf)), f̄t(θ) = f_n0 (a_w − a_t sin 2(θ−θt)); l0 = mean length.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Coefficients {
    pub a: f64,
    pub theta_a: f64,
    pub b: f64,
    pub theta_b: f64,
    pub a_n: f64,
    pub theta_f: f64,
    pub a_t: f64,
    pub theta_t: f64,
    pub a_w: f64,
    pub f_n0: f64,
    pub l0: f64,
}

impl Coefficients {
    /// E(θ) (3.17 truncated at 4th order).
    pub fn e(&self, theta: f64) -> f64 {
        (1.0 + self.a * (2.0 * (theta - self.theta_a)).cos()
            + self.b * (4.0 * (theta - self.theta_b)).cos())
            / (2.0 * PI)
    }
    /// f̄n(θ) (3.22).
    pub fn f_n(&self, theta: f64) -> f64 {
        self.f_n0 * (1.0 + self.a_n * (2.0 * (theta - self.theta_f)).cos())
    }
    /// f̄t(θ) (3.23).
    pub fn f_t(&self, theta: f64) -> f64 {
        self.f_n0 * (self.a_w - self.a_t * (2.0 * (theta - self.theta_t)).sin())
    }
    /// a_σ = ½ |a e^{2iθa} + a_n e^{2iθf} − a_t e^{2iθt}| (3.46), needing no volume.
    pub fn a_sigma(&self) -> f64 {
        let (xr, xi) = self.deviator_factor();
        xr.hypot(xi)
    }
    /// a_σ = ½ (a + a_n + a_t) (3.47), the coaxial form.
    pub fn a_sigma_coaxial(&self) -> f64 {
        0.5 * (self.a + self.a_n + self.a_t)
    }
    /// The complex deviator factor X = ½(a e^{2iθa} + a_n e^{2iθf} − a_t e^{2iθt}) as (re, im).
    fn deviator_factor(&self) -> (f64, f64) {
        let (sa, ca) = (2.0 * self.theta_a).sin_cos();
        let (sf, cf) = (2.0 * self.theta_f).sin_cos();
        let (st, ct) = (2.0 * self.theta_t).sin_cos();
        (
            0.5 * (self.a * ca + self.a_n * cf - self.a_t * ct),
            0.5 * (self.a * sa + self.a_n * sf - self.a_t * st),
        )
    }
}

/// Stress predicted from the coefficients and the stress from the histograms.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Prediction {
    /// Sample area V used.
    pub volume: f64,
    /// Contact density m_v = M_V / V.
    pub m_v: f64,
    /// Mean contact length l0.
    pub l0: f64,
    /// σn ≈ −m_v l0 f_n0 / 2 (3.44), negative in compression.
    pub sigma_n_pred: f64,
    /// σn = −(m_v l0 f_n0 / 2)(1 + ½ a a_n cos 2(θa − θf)) (3.43), exact for the forms.
    pub sigma_n_exact: f64,
    /// σt ≈ |σn| a_σ (3.45), with a_σ the general (3.46).
    pub sigma_t_pred: f64,
    /// a_σ = ½ |a e^{2iθa} + a_n e^{2iθf} − a_t e^{2iθt}| (3.46).
    pub a_sigma_pred: f64,
    /// a_σ = ½ (a + a_n + a_t) (3.47), valid when coaxial (see the module docs).
    pub a_sigma_pred_coaxial: f64,
    /// θσ of the first-order predicted tensor, same definition as (3.42).
    pub theta_sigma_pred: f64,
    /// σ22/σ11 of the first-order predicted tensor (3.48).
    pub ratio_22_11_pred: f64,
    /// σ22/σ11 = (1 − A cos 2θa)/(1 + A cos 2θa), A = ½(a+a_n+a_t) (3.49).
    pub ratio_22_11_pred_coaxial: f64,
    /// First-order predicted tensor σn (δ_ij + deviator) from (3.44, 3.46).
    pub stress_pred: Tensor2,
    /// The tensor of the continuous forms integrated exactly (all products of coefficients
    /// kept, b included), by trapezoidal quadrature, exact for these trigonometric polynomials.
    pub stress_exact: Tensor2,
    /// Stress from the histograms alone (5.4).
    pub stress_hist: Tensor2,
    /// σn of `stress_hist`.
    pub sigma_n_hist: f64,
    /// σt of `stress_hist`.
    pub sigma_t_hist: f64,
}

/// Predictions for a set with coefficients `c`, histogram `hist` (for (5.4)) and `contacts`
/// contact vectors in sample area `volume`.
pub fn predict(c: &Coefficients, hist: &Histogram, contacts: usize, volume: f64) -> Prediction {
    let m_v = contacts as f64 / volume;
    let sigma_n_pred = -0.5 * m_v * c.l0 * c.f_n0;
    let sigma_n_exact =
        sigma_n_pred * (1.0 + 0.5 * c.a * c.a_n * (2.0 * (c.theta_a - c.theta_f)).cos());
    let (xr, xi) = c.deviator_factor();
    let a_sigma_pred = c.a_sigma();
    let a_sigma_pred_coaxial = c.a_sigma_coaxial();
    let stress_pred = [
        [sigma_n_pred * (1.0 + xr), sigma_n_pred * xi],
        [sigma_n_pred * xi, sigma_n_pred * (1.0 - xr)],
    ];
    let inv = StressInvariants::of(&stress_pred);
    let cos2a = (2.0 * c.theta_a).cos();
    let hist_stress = histogram_stress(hist, volume);
    let hist_inv = StressInvariants::of(&hist_stress);
    Prediction {
        volume,
        m_v,
        l0: c.l0,
        sigma_n_pred,
        sigma_n_exact,
        sigma_t_pred: sigma_n_pred.abs() * a_sigma_pred,
        a_sigma_pred,
        a_sigma_pred_coaxial,
        theta_sigma_pred: inv.theta_sigma,
        ratio_22_11_pred: stress_pred[1][1] / stress_pred[0][0],
        ratio_22_11_pred_coaxial: (1.0 - a_sigma_pred_coaxial * cos2a)
            / (1.0 + a_sigma_pred_coaxial * cos2a),
        stress_pred,
        stress_exact: exact_stress(c, m_v),
        stress_hist: hist_stress,
        sigma_n_hist: hist_inv.sigma_n,
        sigma_t_hist: hist_inv.sigma_t,
    }
}

/// σ_ij = m_v l0 ∫ (−f̄n n_i n_j + f̄t t_i n_j) E dθ. The integrand is a trigonometric
/// polynomial of degree ≤ 8, which the K-point trapezoidal rule integrates exactly for K > 8.
fn exact_stress(c: &Coefficients, m_v: f64) -> Tensor2 {
    const K: usize = 64;
    let mut s = [[0.0; 2]; 2];
    for k in 0..K {
        let th = 2.0 * PI * k as f64 / K as f64;
        let (sn, cs) = th.sin_cos();
        let (n, t) = ([cs, sn], [-sn, cs]);
        let (fnm, ftm, e) = (c.f_n(th), c.f_t(th), c.e(th));
        for i in 0..2 {
            for j in 0..2 {
                s[i][j] += (-fnm * n[i] + ftm * t[i]) * n[j] * e;
            }
        }
    }
    let w = m_v * c.l0 * 2.0 * PI / K as f64;
    s.map(|r| r.map(|x| x * w))
}

/// 100 (predicted − measured)/|measured|; NaN (JSON null) when the measured value is 0.
pub fn percent_error(predicted: f64, measured: f64) -> f64 {
    if measured == 0.0 {
        return f64::NAN;
    }
    100.0 * (predicted - measured) / measured.abs()
}

/// A prediction set against a measured stress tensor (tension positive).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StressComparison {
    /// σn, σt, θσ, a_σ of the measured tensor (3.40–3.42).
    pub measured: StressInvariants,
    /// Measured σ22/σ11.
    pub ratio_22_11: f64,
    /// σn (3.44) vs measured.
    pub err_sigma_n_pct: f64,
    /// σn (3.43) vs measured.
    pub err_sigma_n_exact_pct: f64,
    /// σt (3.45) vs measured.
    pub err_sigma_t_pct: f64,
    /// a_σ (3.46) vs measured σt/|σn|.
    pub err_a_sigma_pct: f64,
    /// a_σ (3.47) vs measured.
    pub err_a_sigma_coaxial_pct: f64,
    /// σ22/σ11 (3.48) vs measured.
    pub err_ratio_pct: f64,
    /// σ22/σ11 (3.49) vs measured.
    pub err_ratio_coaxial_pct: f64,
    /// σn of (5.4) vs measured.
    pub err_sigma_n_hist_pct: f64,
    /// σt of (5.4) vs measured.
    pub err_sigma_t_hist_pct: f64,
}

/// Percent errors of every prediction in `p` against the `measured` stress tensor.
pub fn compare(p: &Prediction, measured: &Tensor2) -> StressComparison {
    let m = StressInvariants::of(measured);
    let ratio = measured[1][1] / measured[0][0];
    StressComparison {
        measured: m,
        ratio_22_11: ratio,
        err_sigma_n_pct: percent_error(p.sigma_n_pred, m.sigma_n),
        err_sigma_n_exact_pct: percent_error(p.sigma_n_exact, m.sigma_n),
        err_sigma_t_pct: percent_error(p.sigma_t_pred, m.sigma_t),
        err_a_sigma_pct: percent_error(p.a_sigma_pred, m.a_sigma),
        err_a_sigma_coaxial_pct: percent_error(p.a_sigma_pred_coaxial, m.a_sigma),
        err_ratio_pct: percent_error(p.ratio_22_11_pred, ratio),
        err_ratio_coaxial_pct: percent_error(p.ratio_22_11_pred_coaxial, ratio),
        err_sigma_n_hist_pct: percent_error(p.sigma_n_hist, m.sigma_n),
        err_sigma_t_hist_pct: percent_error(p.sigma_t_hist, m.sigma_t),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn coaxial(theta: f64) -> Coefficients {
        Coefficients {
            a: 0.3,
            theta_a: theta,
            b: 0.1,
            theta_b: 0.2,
            a_n: 0.4,
            theta_f: theta,
            a_t: 0.2,
            theta_t: theta + PI / 2.0,
            a_w: 0.0,
            f_n0: 10.0,
            l0: 1.0,
        }
    }

    #[test]
    fn coaxial_general_equals_coaxial_form() {
        for th in [0.0, 0.4, 1.3, 2.9] {
            let c = coaxial(th);
            assert!((c.a_sigma() - 0.45).abs() < 1e-12);
            assert!((c.a_sigma_coaxial() - 0.45).abs() < 1e-12);
            // Put θt on θa instead: the shear term then subtracts.
            let c = Coefficients { theta_t: th, ..c };
            assert!((c.a_sigma() - 0.25).abs() < 1e-12);
        }
    }

    #[test]
    fn exact_quadrature_matches_closed_form_mean_stress() {
        // The trace of the integrated tensor is the closed form (3.43).
        let c = coaxial(0.7);
        let h = Histogram {
            width: 2.0 * PI,
            total: 0,
            bins: vec![],
        };
        let p = predict(&c, &h, 100, 50.0);
        let sn = 0.5 * (p.stress_exact[0][0] + p.stress_exact[1][1]);
        assert!((sn - p.sigma_n_exact).abs() < 1e-12 * sn.abs());
        assert!((p.sigma_n_pred + 0.5 * 2.0 * 1.0 * 10.0).abs() < 1e-12);
        // Its deviator agrees with the first-order one up to second-order terms only.
        let inv = StressInvariants::of(&p.stress_exact);
        assert!((inv.a_sigma - 0.45).abs() < 0.1, "{}", inv.a_sigma);
        // Most compressive direction of the prediction is θa, so θσ = θa + π/2.
        assert!((p.theta_sigma_pred - (0.7 + PI / 2.0)).abs() < 1e-12);
        assert!(percent_error(1.0, 0.0).is_nan());
        assert!((percent_error(-0.9, -1.0) - 10.0).abs() < 1e-12);
    }
}
