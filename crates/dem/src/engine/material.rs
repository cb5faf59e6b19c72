//! Disc types: the material and size shared by many discs (docs/method.md §1).
//!
//! Units are the thesis's dimensionless values, used consistently: lengths, forces per unit
//! thickness, stresses = force/length. A disc's mass is per unit thickness, m = ρπr².

use serde::{Deserialize, Serialize};

/// How the normal stiffness of a type is given.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Stiffness {
    /// The product kn·r is constant across sizes (thesis default 3.75e10): kn = knr / r.
    KnR(f64),
    /// kn given directly.
    Kn(f64),
}

/// One disc type. The thesis used up to 20 types, one per radius.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DiscType {
    pub radius: f64,
    pub density: f64,
    pub stiffness: Stiffness,
    /// ks / kn (thesis: 1).
    pub ks_over_kn: f64,
    /// Interparticle friction coefficient μ.
    pub mu: f64,
    /// Cohesion c added to the Coulomb shear limit, |Fs| ≤ μFn + c.
    pub cohesion: f64,
}

impl DiscType {
    /// A thesis-like type: ρ = 1, kn·r = 3.75e10, ks/kn = 1, no cohesion.
    pub fn thesis(radius: f64, mu: f64) -> Self {
        DiscType {
            radius,
            density: 1.0,
            stiffness: Stiffness::KnR(3.75e10),
            ks_over_kn: 1.0,
            mu,
            cohesion: 0.0,
        }
    }

    /// Mass per unit thickness, m = ρπr².
    pub fn mass(&self) -> f64 {
        self.density * std::f64::consts::PI * self.radius * self.radius
    }

    /// Moment of inertia of a uniform disc, I = m r²/2.
    pub fn inertia(&self) -> f64 {
        0.5 * self.mass() * self.radius * self.radius
    }

    /// The disc's own normal stiffness kn.
    pub fn kn(&self) -> f64 {
        match self.stiffness {
            Stiffness::KnR(knr) => knr / self.radius,
            Stiffness::Kn(kn) => kn,
        }
    }

    /// The disc's own shear stiffness ks.
    pub fn ks(&self) -> f64 {
        self.kn() * self.ks_over_kn
    }

    /// Check the type for values that make no physical sense.
    pub fn validate(&self) -> Result<(), String> {
        let k = match self.stiffness {
            Stiffness::KnR(v) | Stiffness::Kn(v) => v,
        };
        let checks: [(bool, &str); 6] = [
            (self.radius > 0.0 && self.radius.is_finite(), "radius must be > 0"),
            (self.density > 0.0 && self.density.is_finite(), "density must be > 0"),
            (k > 0.0 && k.is_finite(), "normal stiffness must be > 0"),
            (self.ks_over_kn >= 0.0 && self.ks_over_kn.is_finite(), "ks/kn must be ≥ 0"),
            (self.mu >= 0.0 && self.mu.is_finite(), "friction coefficient μ must be ≥ 0"),
            (self.cohesion >= 0.0 && self.cohesion.is_finite(), "cohesion must be ≥ 0"),
        ];
        match checks.iter().find(|(ok, _)| !ok) {
            Some((_, msg)) => Err((*msg).to_string()),
            None => Ok(()),
        }
    }
}

/// One cohesionless type per radius of a size distribution ((radius, count) rows), all with
/// the same density, kn·r, ks/kn and friction: how the thesis's samples are made.
pub fn size_family(sizes: &[(f64, usize)], density: f64, kn_r: f64, ks_over_kn: f64, mu: f64) -> Vec<DiscType> {
    sizes
        .iter()
        .map(|&(radius, _)| DiscType { radius, density, stiffness: Stiffness::KnR(kn_r), ks_over_kn, mu, cohesion: 0.0 })
        .collect()
}
