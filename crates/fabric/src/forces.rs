//! Contact-force tensors F_N, F_T from the orientation histogram and the force coefficients
//! f_n0, a_n, θf, a_t, θt, a_ω (3.29–3.38).

use crate::histogram::Histogram;
use crate::tensor::{Tensor2, amplitude_direction};
use serde::{Deserialize, Serialize};

/// The contact-force tensors of a histogram.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ForceTensors {
    /// Contact-force tensor F_N,ij = (1/N_g) Σ_g f̄n n_i n_j, (3.30).
    pub f_n: Tensor2,
    /// Shear-force tensor F_T,ij = (1/N_g) Σ_g f̄t t_i n_j, (3.35).
    pub f_t: Tensor2,
    /// N_g: the number of non-empty bins the averages run over (empty bins have no mean force).
    pub bins_used: usize,
}

/// Force coefficients of f̄n(θ) = f_n0 (1 + a_n cos 2(θ−θf)) and
/// f̄t(θ) = f_n0 (a_w − a_t sin 2(θ−θt)), (3.22–3.23).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ForceCoefficients {
    /// f_n0 = F_N,kk (3.33): orientation average of the bins' mean normal forces.
    pub f_n0: f64,
    /// a_n ≥ 0 from the deviator of F_N (3.31).
    pub a_n: f64,
    /// θf ∈ [0, π) (3.32).
    pub theta_f: f64,
    /// a_t ≥ 0 from the symmetric deviator of F_T (3.37).
    pub a_t: f64,
    /// θt ∈ [0, π) (3.38).
    pub theta_t: f64,
    /// a_ω = (F_T,21 − F_T,12)/F_N,kk (3.36): the orientation-average shear force over f_n0.
    pub a_w: f64,
}

/// F_N (3.30) and F_T (3.35) of `hist`, averaging uniformly over the non-empty bins, each bin at
/// its centre direction. `None` if every bin is empty.
///
/// Uniform weight per orientation (not per contact) is the point: it separates the force
/// anisotropy from the contact-normal anisotropy, which E(θ) already carries.
pub fn force_tensors(hist: &Histogram) -> Option<ForceTensors> {
    let mut f_n = [[0.0; 2]; 2];
    let mut f_t = [[0.0; 2]; 2];
    let mut used = 0usize;
    for bin in &hist.bins {
        let (Some(fnm), Some(ftm)) = (bin.f_n, bin.f_t) else {
            continue;
        };
        used += 1;
        let (s, c) = bin.theta.sin_cos();
        let n = [c, s];
        let t = [-s, c];
        for i in 0..2 {
            for j in 0..2 {
                f_n[i][j] += fnm * n[i] * n[j];
                f_t[i][j] += ftm * t[i] * n[j];
            }
        }
    }
    if used == 0 {
        return None;
    }
    let k = 1.0 / used as f64;
    Some(ForceTensors {
        f_n: f_n.map(|r| r.map(|x| x * k)),
        f_t: f_t.map(|r| r.map(|x| x * k)),
        bins_used: used,
    })
}

/// Coefficients (3.31–3.38) from the force tensors.
///
/// With n = (cos θ, sin θ), t = (−sin θ, cos θ) and the forms (3.22–3.23):
/// F_N,11 − F_N,22 = ½ f_n0 a_n cos 2θf, F_N,12 + F_N,21 = ½ f_n0 a_n sin 2θf;
/// F_T,11 − F_T,22 = ½ f_n0 a_t cos 2θt, F_T,12 + F_T,21 = ½ f_n0 a_t sin 2θt;
/// F_T,21 − F_T,12 = f_n0 a_ω. Dividing by the signed f_n0 keeps the forms exact even for a
/// (cohesive) set with f_n0 < 0; the direction then absorbs the sign.
pub fn force_coefficients(t: &ForceTensors) -> ForceCoefficients {
    let f_n0 = t.f_n[0][0] + t.f_n[1][1];
    let (a_n, theta_f) = amplitude_direction(
        2.0 * (t.f_n[0][0] - t.f_n[1][1]) / f_n0,
        2.0 * (t.f_n[0][1] + t.f_n[1][0]) / f_n0,
        2,
    );
    let (a_t, theta_t) = amplitude_direction(
        2.0 * (t.f_t[0][0] - t.f_t[1][1]) / f_n0,
        2.0 * (t.f_t[0][1] + t.f_t[1][0]) / f_n0,
        2,
    );
    let a_w = (t.f_t[1][0] - t.f_t[0][1]) / f_n0;
    ForceCoefficients {
        f_n0,
        a_n,
        theta_f,
        a_t,
        theta_t,
        a_w,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::histogram::Bin;
    use std::f64::consts::PI;

    /// A histogram whose bins hold exactly the forms (3.22–3.23) recovers their coefficients
    /// exactly (discrete orthogonality of cos 2θ over N ≥ 5 equally spaced bins).
    #[test]
    fn exact_forms_are_recovered() {
        let (f0, an, tf, at, tt, aw) = (7.0, 0.4, 2.5, 0.15, 0.3, 0.05);
        let n = 36;
        let width = 2.0 * PI / n as f64;
        let bins = (0..n)
            .map(|g| {
                let th = (g as f64 + 0.5) * width;
                Bin {
                    theta: th,
                    count: 1,
                    f_n: Some(f0 * (1.0 + an * (2.0 * (th - tf)).cos())),
                    f_t: Some(f0 * (aw - at * (2.0 * (th - tt)).sin())),
                    l: Some(1.0),
                }
            })
            .collect();
        let h = Histogram {
            width,
            total: n,
            bins,
        };
        let c = force_coefficients(&force_tensors(&h).unwrap());
        assert!((c.f_n0 - f0).abs() < 1e-12);
        assert!((c.a_n - an).abs() < 1e-12 && (c.theta_f - tf).abs() < 1e-12);
        assert!((c.a_t - at).abs() < 1e-12 && (c.theta_t - tt).abs() < 1e-12);
        assert!((c.a_w - aw).abs() < 1e-12);
    }
}
