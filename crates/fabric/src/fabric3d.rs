//! 3D fabric of sphere contact data (thesis ch. 2 and 5.6; docs/method.md §5): the fabric tensor
//! (2.34), its invariants (2.37–2.38), the distribution E(Ω) = (1/4π)(1 + a_ij n_i n_j) with
//! principal coefficients a1..a3 (2.42–2.44), and the axisymmetric relations (2.46–2.47).
//!
//! With φ_ij = R_ij / R_kk and E of that form, φ_ij = ∫ n_i n_j E dΩ = δ_ij/3 + (2/15) a_ij for
//! a traceless a_ij (using ∫ n_i n_j n_k n_l dΩ/4π = (δ_ij δ_kl + δ_ik δ_jl + δ_il δ_jk)/15), so
//! a_ij = (15/2)(φ_ij − δ_ij/3). For a set axisymmetric about axis 1 (a2 = a3), our reading of
//! (2.46–2.47): a1 = 5 (φ1 − φ⊥) and a2 = a3 = −a1/2.

use crate::contact::{ContactVector, validate_finite};
use crate::error::FabricError;
use serde::{Deserialize, Serialize};

/// A 3×3 tensor, `t[i][j]`.
pub type Tensor3 = [[f64; 3]; 3];

/// Invariants of the fabric (2.37–2.38), our reading: the first invariant R_kk (= m_v) and the
/// invariants of the deviator φ' = φ − δ/3 of the normalised fabric φ = R/R_kk.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Invariants3 {
    /// R_kk = m_v when a volume is given.
    pub r_kk: Option<f64>,
    /// J2 = ½ φ'_ij φ'_ij (0 for an isotropic set).
    pub j2: f64,
    /// J3 = det φ'.
    pub j3: f64,
}

/// Fabric of a 3D set of contact vectors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Fabric3 {
    /// Number of contact vectors M_V.
    pub contacts: usize,
    /// R_ij = (1/V) Σ n_i n_j (2.34), with a volume only.
    pub r: Option<Tensor3>,
    /// φ_ij = R_ij / R_kk = (1/M_V) Σ n_i n_j (trace 1; δ_ij/3 when isotropic).
    pub normalised: Tensor3,
    pub invariants: Invariants3,
    /// a_ij = (15/2)(φ_ij − δ_ij/3) (2.42), traceless.
    pub a_ij: Tensor3,
    /// Principal values a1 ≥ a2 ≥ a3 of a_ij (2.43–2.44); they sum to 0.
    pub principal: [f64; 3],
    /// Unit principal directions, `principal_directions[k]` belongs to `principal[k]`.
    pub principal_directions: [[f64; 3]; 3],
}

/// The 3D fabric of `contacts` (nz = 0 where absent), R only with a `volume`.
pub fn fabric_3d(contacts: &[ContactVector], volume: Option<f64>) -> Result<Fabric3, FabricError> {
    if contacts.is_empty() {
        return Err(FabricError::NoContacts);
    }
    if let Some(v) = volume
        && !(v > 0.0 && v.is_finite())
    {
        return Err(FabricError::BadVolume(v));
    }
    validate_finite(contacts)?;
    let mut s = [[0.0; 3]; 3];
    for c in contacts {
        let n = [c.nx, c.ny, c.nz.unwrap_or(0.0)];
        for i in 0..3 {
            for j in 0..3 {
                s[i][j] += n[i] * n[j];
            }
        }
    }
    let m = contacts.len() as f64;
    let kk = s[0][0] + s[1][1] + s[2][2];
    let phi = s.map(|r| r.map(|x| x / kk));
    let mut dev = phi;
    for (i, row) in dev.iter_mut().enumerate() {
        row[i] -= 1.0 / 3.0;
    }
    let j2 = 0.5 * dev.iter().flatten().map(|x| x * x).sum::<f64>();
    let a_ij = dev.map(|r| r.map(|x| 7.5 * x));
    let (principal, principal_directions) = eigen_symmetric(&a_ij);
    Ok(Fabric3 {
        contacts: contacts.len(),
        r: volume.map(|v| s.map(|r| r.map(|x| x / v))),
        normalised: phi,
        invariants: Invariants3 {
            r_kk: volume.map(|v| m / v),
            j2,
            j3: det3(&dev),
        },
        a_ij,
        principal,
        principal_directions,
    })
}

impl Fabric3 {
    /// E(Ω) = (1/4π)(1 + a_ij n_i n_j) (2.42) in direction `n` (unit).
    pub fn density(&self, n: [f64; 3]) -> f64 {
        let mut q = 0.0;
        for i in 0..3 {
            for j in 0..3 {
                q += self.a_ij[i][j] * n[i] * n[j];
            }
        }
        (1.0 + q) / (4.0 * std::f64::consts::PI)
    }
}

/// The axisymmetric reading of a fabric (2.46–2.47).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Axisymmetric {
    /// Symmetry axis: the principal direction whose value differs from the other two.
    pub axis: [f64; 3],
    /// φ along the axis and the mean φ across it.
    pub phi_axis: f64,
    pub phi_perp: f64,
    /// Principal coefficient along the axis, from the eigen-decomposition.
    pub a_axis: f64,
    /// 5 (φ_axis − φ_perp) (2.46): equals `a_axis` for an axisymmetric set.
    pub a_axis_from_phi: f64,
    /// −a_axis/2 (2.47): the predicted value of both transverse coefficients.
    pub a_perp_pred: f64,
    /// The two measured transverse coefficients.
    pub a_perp: [f64; 2],
}

/// Treat `f` as axisymmetric about the principal direction farthest from the other two.
pub fn axisymmetric(f: &Fabric3) -> Axisymmetric {
    let [a1, a2, a3] = f.principal;
    // The distinct value is a1 when a2 ≈ a3 (prolate), else a3 (oblate).
    let (k, p, q) = if (a2 - a3).abs() <= (a1 - a2).abs() {
        (0, 1, 2)
    } else {
        (2, 0, 1)
    };
    let phi_of = |a: f64| 1.0 / 3.0 + 2.0 * a / 15.0;
    let phi_axis = phi_of(f.principal[k]);
    let phi_perp = 0.5 * (phi_of(f.principal[p]) + phi_of(f.principal[q]));
    Axisymmetric {
        axis: f.principal_directions[k],
        phi_axis,
        phi_perp,
        a_axis: f.principal[k],
        a_axis_from_phi: 5.0 * (phi_axis - phi_perp),
        a_perp_pred: -0.5 * f.principal[k],
        a_perp: [f.principal[p], f.principal[q]],
    }
}

fn det3(m: &Tensor3) -> f64 {
    m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
        - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
}

/// Eigenvalues (descending) and unit eigenvectors of a symmetric 3×3 matrix by cyclic Jacobi
/// rotations: unconditionally convergent and accurate for the small, well-scaled fabric tensors.
pub fn eigen_symmetric(m: &Tensor3) -> ([f64; 3], [[f64; 3]; 3]) {
    let mut a = *m;
    let mut v = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let scale = a
        .iter()
        .flatten()
        .map(|x| x * x)
        .sum::<f64>()
        .max(f64::MIN_POSITIVE);
    for _ in 0..64 {
        let off = a[0][1] * a[0][1] + a[0][2] * a[0][2] + a[1][2] * a[1][2];
        if off <= 1e-32 * scale {
            break;
        }
        for (p, q) in [(0, 1), (0, 2), (1, 2)] {
            if a[p][q] == 0.0 {
                continue;
            }
            let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
            let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
            let c = 1.0 / (t * t + 1.0).sqrt();
            let s = t * c;
            for k in 0..3 {
                let (akp, akq) = (a[k][p], a[k][q]);
                a[k][p] = c * akp - s * akq;
                a[k][q] = s * akp + c * akq;
            }
            for k in 0..3 {
                let (apk, aqk) = (a[p][k], a[q][k]);
                a[p][k] = c * apk - s * aqk;
                a[q][k] = s * apk + c * aqk;
            }
            for row in v.iter_mut() {
                let (vkp, vkq) = (row[p], row[q]);
                row[p] = c * vkp - s * vkq;
                row[q] = s * vkp + c * vkq;
            }
        }
    }
    let mut idx = [0usize, 1, 2];
    idx.sort_by(|&i, &j| a[j][j].total_cmp(&a[i][i]));
    let values = idx.map(|i| a[i][i]);
    let vectors = idx.map(|i| [v[0][i], v[1][i], v[2][i]]);
    (values, vectors)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jacobi_solves_a_known_matrix() {
        let m = [[2.0, 1.0, 0.5], [1.0, 3.0, -0.2], [0.5, -0.2, -1.0]];
        let (vals, vecs) = eigen_symmetric(&m);
        assert!(vals[0] >= vals[1] && vals[1] >= vals[2]);
        assert!((vals.iter().sum::<f64>() - 4.0).abs() < 1e-12);
        for k in 0..3 {
            for i in 0..3 {
                let mv: f64 = (0..3).map(|j| m[i][j] * vecs[k][j]).sum();
                assert!((mv - vals[k] * vecs[k][i]).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn three_axes_give_isotropic_fabric() {
        let cs = [
            ContactVector {
                nz: Some(0.0),
                ..ContactVector::new(1.0, 0.0, 1.0, 0.0, 1.0)
            },
            ContactVector {
                nz: Some(0.0),
                ..ContactVector::new(0.0, 1.0, 1.0, 0.0, 1.0)
            },
            ContactVector {
                nz: Some(1.0),
                ..ContactVector::new(0.0, 0.0, 1.0, 0.0, 1.0)
            },
        ];
        let f = fabric_3d(&cs, Some(3.0)).unwrap();
        assert_eq!(f.r.unwrap()[2][2], 1.0 / 3.0);
        assert!(f.invariants.j2.abs() < 1e-15 && f.principal.iter().all(|a| a.abs() < 1e-12));
    }
}
