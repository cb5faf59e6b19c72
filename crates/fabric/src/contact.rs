//! The contact vector, the unit of every statistic in this crate, and its construction from a
//! physical contact between two discs.

use crate::error::FabricError;
use crate::tensor::wrap;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// One contact vector: the contact as seen from one of the two touching particles.
///
/// * `nx, ny` (and `nz` for sphere data): unit normal from this particle's centre toward the
///   contact point. The tangent is t = (−ny, nx) (2D only).
/// * `f_n`: normal force, **positive in compression**.
/// * `f_t`: shear force **on this particle**, positive along +t.
/// * `l`: length of the contact vector (centre to contact), so the branch vector is l·n.
///
/// The force on the particle at the contact is therefore f = −f_n n + f_t t
/// (compression pushes the particle away from the contact), see [`ContactVector::force`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ContactVector {
    pub nx: f64,
    pub ny: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub nz: Option<f64>,
    #[serde(rename = "fn")]
    pub f_n: f64,
    #[serde(rename = "ft")]
    pub f_t: f64,
    pub l: f64,
    /// Id of the particle this vector belongs to, when known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub disc: Option<u64>,
    /// Id of the particle on the other side of the contact, when known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub other: Option<u64>,
}

/// A physical contact between particles A and B, as an engine knows it. Each becomes two contact
/// vectors through [`from_pairs`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PhysicalContact {
    /// Id of disc A (the normal points from A toward B).
    pub a: u64,
    /// Id of disc B.
    pub b: u64,
    /// Normal from A's centre toward B's centre (need not be unit; it is normalised).
    pub normal: [f64; 2],
    /// Length of A's contact vector (the disc engine uses the radius r_A, docs/method.md §4).
    pub l_a: f64,
    /// Length of B's contact vector (r_B).
    pub l_b: f64,
    /// Normal force, positive in compression.
    pub f_n: f64,
    /// Shear force on A along t_A = (−n_y, n_x).
    pub f_t: f64,
}

impl ContactVector {
    /// A 2D contact vector without ids.
    pub fn new(nx: f64, ny: f64, f_n: f64, f_t: f64, l: f64) -> Self {
        ContactVector {
            nx,
            ny,
            nz: None,
            f_n,
            f_t,
            l,
            disc: None,
            other: None,
        }
    }

    /// A 2D contact vector at angle `theta` (radians) from the x axis.
    pub fn at_angle(theta: f64, f_n: f64, f_t: f64, l: f64) -> Self {
        Self::new(theta.cos(), theta.sin(), f_n, f_t, l)
    }

    /// The same vector carrying particle ids.
    pub fn with_ids(mut self, disc: u64, other: u64) -> Self {
        self.disc = Some(disc);
        self.other = Some(other);
        self
    }

    /// The two contact vectors of one physical contact between A and B.
    ///
    /// `normal` points from A to B; `f_n` is the normal force (positive in compression), `f_t`
    /// the shear force on A along t_A = (−n_y, n_x); `l_a`, `l_b` the contact-vector lengths.
    /// B's vector has n_B = −n and t_B = −t; the force on B is −(force on A) =
    /// f_n n − f_t t = −f_n n_B + f_t t_B, so **both vectors carry the same `f_n` and `f_t`**,
    /// at angles θ and θ + π. That is why f̄n(θ) and f̄t(θ) are π-periodic.
    pub fn pair(
        normal: [f64; 2],
        l_a: f64,
        l_b: f64,
        f_n: f64,
        f_t: f64,
    ) -> Result<[ContactVector; 2], FabricError> {
        let len = normal[0].hypot(normal[1]);
        if len == 0.0 || !len.is_finite() {
            return Err(FabricError::ZeroNormal);
        }
        let (nx, ny) = (normal[0] / len, normal[1] / len);
        Ok([
            Self::new(nx, ny, f_n, f_t, l_a),
            Self::new(-nx, -ny, f_n, f_t, l_b),
        ])
    }

    /// The two contact vectors of the contact between disc A (centre `centre_a`, radius `r_a`)
    /// and disc B, with contact-vector lengths equal to the radii, as the stress average
    /// (4.16) (docs/method.md §4) uses them. `f_n`, `f_t` as in [`ContactVector::pair`].
    pub fn pair_from_discs(
        centre_a: [f64; 2],
        r_a: f64,
        centre_b: [f64; 2],
        r_b: f64,
        f_n: f64,
        f_t: f64,
    ) -> Result<[ContactVector; 2], FabricError> {
        Self::pair(
            [centre_b[0] - centre_a[0], centre_b[1] - centre_a[1]],
            r_a,
            r_b,
            f_n,
            f_t,
        )
    }

    /// Orientation θ of the normal in `[0, 2π)`.
    pub fn theta(&self) -> f64 {
        wrap(self.ny.atan2(self.nx), 2.0 * PI)
    }

    /// Unit normal (2D part).
    pub fn normal(&self) -> [f64; 2] {
        [self.nx, self.ny]
    }

    /// Unit tangent t = (−ny, nx).
    pub fn tangent(&self) -> [f64; 2] {
        [-self.ny, self.nx]
    }

    /// The force on the particle at this contact, f = −f_n n + f_t t.
    pub fn force(&self) -> [f64; 2] {
        let t = self.tangent();
        [
            -self.f_n * self.nx + self.f_t * t[0],
            -self.f_n * self.ny + self.f_t * t[1],
        ]
    }

    /// The branch vector l = l n from the centre to the contact.
    pub fn branch(&self) -> [f64; 2] {
        [self.l * self.nx, self.l * self.ny]
    }

    /// The vector rotated by `alpha` about the z axis (forces ride along with the normal).
    pub fn rotated(&self, alpha: f64) -> Self {
        let (s, c) = alpha.sin_cos();
        ContactVector {
            nx: c * self.nx - s * self.ny,
            ny: s * self.nx + c * self.ny,
            ..*self
        }
    }

    fn is_finite(&self) -> bool {
        self.nx.is_finite()
            && self.ny.is_finite()
            && self.nz.is_none_or(f64::is_finite)
            && self.f_n.is_finite()
            && self.f_t.is_finite()
            && self.l.is_finite()
    }
}

/// Both contact vectors of every physical contact, A's first, carrying the disc ids
/// (A's vector: `disc = a, other = b`; B's: the reverse). See [`ContactVector::pair`] for the
/// sign conventions.
pub fn from_pairs(contacts: &[PhysicalContact]) -> Result<Vec<ContactVector>, FabricError> {
    let mut out = Vec::with_capacity(2 * contacts.len());
    for c in contacts {
        let [va, vb] = ContactVector::pair(c.normal, c.l_a, c.l_b, c.f_n, c.f_t)?;
        out.push(va.with_ids(c.a, c.b));
        out.push(vb.with_ids(c.b, c.a));
    }
    Ok(out)
}

/// Checks every vector is finite and, for the 2D analysis, in the plane. Vectors whose `nz` is
/// present but below 1e-9 count as planar, so 2D data written by a 3D-capable exporter pass.
pub(crate) fn validate_planar(contacts: &[ContactVector]) -> Result<(), FabricError> {
    for (index, c) in contacts.iter().enumerate() {
        if !c.is_finite() {
            return Err(FabricError::NonFinite { index });
        }
        if let Some(nz) = c.nz
            && nz.abs() > 1e-9
        {
            return Err(FabricError::NotPlanar { index, nz });
        }
    }
    Ok(())
}

/// Checks every vector is finite (3D analysis).
pub(crate) fn validate_finite(contacts: &[ContactVector]) -> Result<(), FabricError> {
    match contacts.iter().position(|c| !c.is_finite()) {
        Some(index) => Err(FabricError::NonFinite { index }),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pair_forces_are_equal_and_opposite() {
        let [a, b] =
            ContactVector::pair_from_discs([0.0, 0.0], 1.0, [0.0, 3.0], 2.0, 5.0, -1.5).unwrap();
        let (fa, fb) = (a.force(), b.force());
        assert!((fa[0] + fb[0]).abs() < 1e-15 && (fa[1] + fb[1]).abs() < 1e-15);
        // n = (0,1): compression pushes A down (−y); t_A = (−1, 0) so f_t = −1.5 pushes A to +x.
        assert_eq!(fa, [1.5, -5.0]);
        assert_eq!((a.l, b.l), (1.0, 2.0));
        assert!((b.theta() - 1.5 * PI).abs() < 1e-15);
    }

    #[test]
    fn zero_normal_is_rejected() {
        assert_eq!(
            ContactVector::pair_from_discs([1.0, 1.0], 1.0, [1.0, 1.0], 1.0, 1.0, 0.0),
            Err(FabricError::ZeroNormal)
        );
    }
}
