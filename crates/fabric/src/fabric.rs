//! The 2D fabric tensor R (3.7) and its anisotropy a = 4 R_t / R_kk (3.15).

use crate::contact::ContactVector;
use crate::tensor::{Tensor2, amplitude_direction};
use serde::{Deserialize, Serialize};

/// Fabric of a 2D set of contact vectors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Fabric2 {
    /// R_ij = (1/V) Σ n_i n_j (3.7); only with a volume (sample area) V.
    pub r: Option<Tensor2>,
    /// R_ij / R_kk = (1/M_V) Σ n_i n_j, which needs no volume; trace 1.
    pub normalised: Tensor2,
    /// R_kk = M_V / V = m_v, the contact density; only with a volume.
    pub r_kk: Option<f64>,
    /// R_t / R_kk with R_t = √(((R11−R22)/2)² + R12²), the deviatoric invariant of R.
    pub r_t_over_r_kk: f64,
    /// a = 4 R_t / R_kk (3.15); equals the Fourier a of (3.17) exactly.
    pub a: f64,
    /// Major principal direction of R in `[0, π)`; equals θa.
    pub theta_r: f64,
}

/// Fabric tensor (3.7) of `contacts` (2D part of the normals), with R only if `volume` is given.
pub fn fabric_tensor(contacts: &[ContactVector], volume: Option<f64>) -> Fabric2 {
    let mut s = [[0.0; 2]; 2];
    for c in contacts {
        let n = c.normal();
        for i in 0..2 {
            for j in 0..2 {
                s[i][j] += n[i] * n[j];
            }
        }
    }
    let m = contacts.len() as f64;
    let normalised = s.map(|row| row.map(|x| x / m));
    let (r_t, theta_r) = amplitude_direction(
        0.5 * (normalised[0][0] - normalised[1][1]),
        normalised[0][1],
        2,
    );
    let kk = normalised[0][0] + normalised[1][1];
    Fabric2 {
        r: volume.map(|v| s.map(|row| row.map(|x| x / v))),
        normalised,
        r_kk: volume.map(|v| m / v),
        r_t_over_r_kk: r_t / kk,
        a: 4.0 * r_t / kk,
        theta_r,
    }
}
