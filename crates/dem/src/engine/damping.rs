//! Global damping: what (4.10) damps, and the alternatives a campaign can choose.
//!
//! The thesis's DISC damps every disc's *absolute* velocity, c_m = α m, c_I = α I (4.10), in
//! the update (4.14). In a sample that is being sheared the discs follow the mean strain field
//! v ≈ ε̇(x − x_c), so absolute damping is a body force −α m ε̇(x − x_c) that grows with the
//! distance from the centre and resists the deformation itself. Its stress over the sample,
//! σ^d = (1/V) Σ F^d ⊗ (x − x_c) ≈ −ρ α ε̇ ⟨x ⊗ x⟩, is not small: measured on test 1003
//! (1000 discs, α = 0.03·2/Δt_crit, ε̇t = 0.77/time) its largest principal value is 0.30 of
//! |σn| (`examples/knobs.rs`, see DESIGN.md). The forms:
//!
//! - [`DampingForm::Absolute`] (DISC, (4.10)): F^d = −α m v, M^d = −α I ω.
//! - [`DampingForm::MeanStrain`]: viscous damping of the velocity relative to the mean strain
//!   field the apparatus applies, F^d = −α m (v − L(x − x_c)), M^d = −α I (ω − Ω) with
//!   Ω = (L21 − L12)/2 the field's spin (v_i = L_ij x_j, the index order of (4.20)). It damps
//!   the fluctuations only; an affinely deforming sample feels no drag.
//! - [`DampingForm::Local`] (PFC's local non-viscous damping): F^d_i = −α_l |F_i| sgn(v_i)
//!   per component, M^d = −α_l |M| sgn(ω), with F, M the disc's out-of-balance force and
//!   moment and α_l dimensionless in [0, 1). It removes the fraction α_l of the work of the
//!   out-of-balance force on an accelerating disc and none of a disc in equilibrium, whatever
//!   its velocity.
//!
//! The update with both a viscous α (damping v − v_ref, v_ref = 0 for Absolute) and a local
//! α_l, for a free disc of mass m, with a = αΔt/2:
//!
//! ```text
//! v(N+½) = [ v(N−½)(1 − a) + (F + F^l) Δt/m + α Δt v_ref ] / (1 + a),
//! F^l_i = −α_l |F_i| sgn(v_i(N−½)),
//! ```
//!
//! which is (4.14) when v_ref = 0 and α_l = 0 (central differences of m v̇ = F − α m (v − v_ref)
//! + F^l, with v evaluated at the mid-step average). Rotations alike with I, M, ω_ref = Ω.
//!
//! Units: α is 1/time; campaign settings give it as a fraction of 2/Δt_crit (the largest
//! contact frequency, (4.15)), α_l as itself.

use serde::{Deserialize, Serialize};

/// 2×2 tensor, row-major (the apparatus's `Tensor`).
type Tensor = [[f64; 2]; 2];

/// What the global damping acts on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DampingForm {
    /// DISC's mass-proportional damping of the absolute velocity (4.10).
    #[default]
    Absolute,
    /// Mass-proportional damping of the velocity relative to the applied mean strain field.
    MeanStrain,
    /// PFC's local non-viscous damping, proportional to the out-of-balance force.
    Local,
}

impl DampingForm {
    pub fn as_str(self) -> &'static str {
        match self {
            DampingForm::Absolute => "absolute",
            DampingForm::MeanStrain => "mean-strain",
            DampingForm::Local => "local",
        }
    }

    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "absolute" => Some(DampingForm::Absolute),
            "mean-strain" => Some(DampingForm::MeanStrain),
            "local" => Some(DampingForm::Local),
            _ => None,
        }
    }
}

/// A stage's global damping: the form and its coefficient — for the viscous forms a fraction
/// of 2/Δt_crit (so α = coefficient · 2/Δt_crit), for [`DampingForm::Local`] α_l itself.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Damping {
    pub form: DampingForm,
    pub coefficient: f64,
}

impl Damping {
    /// DISC's form with α = `fraction` · 2/Δt_crit.
    pub fn absolute(fraction: f64) -> Self {
        Damping { form: DampingForm::Absolute, coefficient: fraction }
    }

    /// A coefficient the update can apply at all: finite and ≥ 0, and for local damping
    /// α_l < 1 (at 1 or more it would reverse the out-of-balance force). How large a viscous
    /// coefficient may be depends on the time step, so that range is dem's stability rule
    /// (`stability::global_damping`, checked where the step is known); the campaign's ranges
    /// are `stability::loading_damping` and `stability::local_damping`.
    pub fn validate(&self) -> Result<(), String> {
        let c = self.coefficient;
        if !(c.is_finite() && c >= 0.0) {
            return Err(format!("{} damping must be a finite number ≥ 0, got {c}", self.form.as_str()));
        }
        if self.form == DampingForm::Local && c >= 1.0 {
            return Err(format!(
                "local damping α_l must be below 1, got {c}: it removes the fraction α_l of the out-of-balance force's \
                 work, and α_l ≥ 1 would reverse that force"
            ));
        }
        Ok(())
    }

    pub fn engine(&self, crit: f64) -> (f64, DampingForm, f64) {
        match self.form {
            DampingForm::Local => (0.0, DampingForm::Absolute, self.coefficient),
            f => (self.coefficient * 2.0 / crit, f, 0.0),
        }
    }
}

/// The velocity field the [`DampingForm::MeanStrain`] form damps relative to:
/// v_ref(x) = L (x − c), ω_ref = (L21 − L12)/2.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ReferenceField {
    /// Velocity gradient L (1/time), v_i = L_ij x_j.
    pub rate: Tensor,
    pub centre: [f64; 2],
}

impl ReferenceField {
    /// Reference velocity and spin at x.
    #[inline(always)]
    pub fn at(&self, x: f64, y: f64) -> (f64, f64, f64) {
        let (dx, dy) = (x - self.centre[0], y - self.centre[1]);
        let l = &self.rate;
        (l[0][0] * dx + l[0][1] * dy, l[1][0] * dx + l[1][1] * dy, 0.5 * (l[1][0] - l[0][1]))
    }
}

/// The local damping force component −α_l |f| sgn(v) (zero for v = 0).
#[inline(always)]
pub fn local(alpha_l: f64, f: f64, v: f64) -> f64 {
    if v > 0.0 {
        -alpha_l * f.abs()
    } else if v < 0.0 {
        alpha_l * f.abs()
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_are_checked_with_a_reason() {
        assert!(Damping::absolute(0.03).validate().is_ok());
        assert!(Damping { form: DampingForm::Local, coefficient: 0.7 }.validate().is_ok());
        let e = Damping { form: DampingForm::Local, coefficient: 1.0 }.validate().unwrap_err();
        assert!(e.contains("below 1") && e.contains("reverse"), "{e}");
        assert!(Damping { form: DampingForm::MeanStrain, coefficient: 1.5 }.validate().is_ok(), "the step decides");
        let e = Damping { form: DampingForm::MeanStrain, coefficient: -1.5 }.validate().unwrap_err();
        assert!(e.contains("mean-strain") && e.contains("≥ 0"), "{e}");
        assert!(Damping::absolute(-0.1).validate().is_err());
        assert!(Damping::absolute(f64::NAN).validate().is_err());
    }

    #[test]
    fn reference_field_of_pure_shear_has_no_spin_and_a_rotation_has_its_rate() {
        let f = ReferenceField { rate: [[0.0, 0.5], [0.5, 0.0]], centre: [1.0, 1.0] };
        assert_eq!(f.at(3.0, 1.0), (0.0, 1.0, 0.0));
        let r = ReferenceField { rate: [[0.0, -2.0], [2.0, 0.0]], centre: [0.0, 0.0] };
        let (vx, vy, w) = r.at(1.0, 0.0);
        assert_eq!((vx, vy, w), (0.0, 2.0, 2.0), "rigid rotation at ω = 2");
    }

    #[test]
    fn local_damping_opposes_the_velocity_with_the_force_magnitude() {
        assert_eq!(local(0.7, -10.0, 2.0), -7.0);
        assert_eq!(local(0.7, 10.0, -2.0), 7.0);
        assert_eq!(local(0.7, 10.0, 0.0), 0.0);
    }
}
