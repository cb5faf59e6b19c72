//! The whole 2D analysis of a set of contact vectors in one call.

use crate::contact::{ContactVector, validate_planar};
use crate::counts::{DirectionCounts, FIVE_DEGREES, direction_counts};
use crate::error::FabricError;
use crate::fabric::{Fabric2, fabric_tensor};
use crate::forces::{ForceTensors, force_coefficients, force_tensors};
use crate::fourier::{Harmonic, harmonics, normal_coefficients};
use crate::frequency::{FORCE_BINS, ForceFrequency, ForceQuantity, force_frequency};
use crate::friction::{FrictionBin, mobilised_friction};
use crate::histogram::{Histogram, histogram};
use crate::predict::{Coefficients, Prediction, StressComparison, compare, predict};
use crate::stress::contact_stress;
use crate::tensor::{StressInvariants, Tensor2};
use serde::Serialize;

/// Highest harmonic order of E(θ) reported in [`Analysis::harmonics`].
pub const MAX_HARMONIC: u32 = 8;

/// Everything this crate computes from a 2D set of contact vectors. The first fields are the
/// INTERFACE keys of `disco fabric` and of the extracts (same names, same meaning); serialised
/// with serde_json, NaN (e.g. a percent error against a zero stress) becomes `null`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Analysis {
    /// Number of contact vectors M_V.
    pub contacts: usize,
    /// The coefficients of anisotropy (a, θa, b, θb, a_n, θf, a_t, θt, a_ω, f_n0, l̄0), flat in
    /// JSON (the INTERFACE keys).
    #[serde(flatten)]
    pub coefficients: Coefficients,
    /// Number of orientation bins used.
    pub bins: usize,
    /// Harmonics of orders 2, 4, 6, 8 (3.17–3.18).
    pub harmonics: Vec<Harmonic>,
    /// Fabric tensor (3.7) and a = 4R_t/R_kk (3.15).
    pub fabric: Fabric2,
    /// F_N (3.30) and F_T (3.35).
    pub force_tensors: ForceTensors,
    pub histogram: Histogram,
    /// Mobilised friction by orientation (5.2) and (3.28).
    pub friction: Vec<FrictionBin>,
    /// Frequency distribution of |f_n| (40 intervals).
    pub force_frequency: ForceFrequency,
    /// Frequency distribution of |f| = √(f_n² + f_t²) (40 intervals).
    pub force_magnitude_frequency: ForceFrequency,
    /// θσ (3.42) of Σ f⊗l, which needs no volume: the principal direction of the stress the
    /// contacts carry (least compressive; the most compressive is θσ + π/2).
    pub contact_theta_sigma: f64,
    /// a_σ = σt/|σn| of Σ f⊗l (volume-free): the measured counterpart of (3.46–3.47).
    pub contact_a_sigma: f64,
    /// Contact vectors within ±5° of that direction (`along`) and of its normal (`across`).
    pub principal_counts: DirectionCounts,
    /// Sample area V, when given.
    pub volume: Option<f64>,
    /// Contact density m_v = M_V / V.
    pub m_v: Option<f64>,
    /// σ = (1/V) Σ f⊗l (4.16), tension positive.
    pub stress: Option<Tensor2>,
    pub stress_invariants: Option<StressInvariants>,
    /// Predictions (3.43–3.49) and the stress from histograms (5.4).
    pub prediction: Option<Prediction>,
}

/// Analyses `contacts` (2D; `nz`, if present, must be 0) with `bins` orientation intervals
/// (36 in the thesis). With the sample area `volume`, also the densities, the stress (4.16) and
/// the predictions. Errors: no contacts, zero bins, a non-positive volume, non-finite or
/// non-planar vectors.
pub fn analyse(
    contacts: &[ContactVector],
    bins: usize,
    volume: Option<f64>,
) -> Result<Analysis, FabricError> {
    if contacts.is_empty() {
        return Err(FabricError::NoContacts);
    }
    if let Some(v) = volume
        && !(v > 0.0 && v.is_finite())
    {
        return Err(FabricError::BadVolume(v));
    }
    validate_planar(contacts)?;
    let hist = histogram(contacts, bins)?;
    let normals = normal_coefficients(contacts);
    // A non-empty set has at least one non-empty bin, so the tensors exist.
    let tensors = force_tensors(&hist).ok_or(FabricError::NoContacts)?;
    let forces = force_coefficients(&tensors);
    let l0 = contacts.iter().map(|c| c.l).sum::<f64>() / contacts.len() as f64;
    let coefficients = Coefficients {
        a: normals.a,
        theta_a: normals.theta_a,
        b: normals.b,
        theta_b: normals.theta_b,
        a_n: forces.a_n,
        theta_f: forces.theta_f,
        a_t: forces.a_t,
        theta_t: forces.theta_t,
        a_w: forces.a_w,
        f_n0: forces.f_n0,
        l0,
    };
    let contact_inv = StressInvariants::of(&contact_stress(contacts, 1.0));
    let contact_theta_sigma = contact_inv.theta_sigma;
    let stress = volume.map(|v| contact_stress(contacts, v));
    Ok(Analysis {
        contacts: contacts.len(),
        coefficients,
        bins,
        harmonics: harmonics(contacts, MAX_HARMONIC),
        fabric: fabric_tensor(contacts, volume),
        force_tensors: tensors,
        friction: mobilised_friction(&hist, &coefficients),
        force_frequency: force_frequency(contacts, FORCE_BINS, ForceQuantity::Normal),
        force_magnitude_frequency: force_frequency(contacts, FORCE_BINS, ForceQuantity::Magnitude),
        contact_theta_sigma,
        contact_a_sigma: contact_inv.a_sigma,
        principal_counts: direction_counts(contacts, contact_theta_sigma, FIVE_DEGREES),
        volume,
        m_v: volume.map(|v| contacts.len() as f64 / v),
        stress,
        stress_invariants: stress.map(|s| StressInvariants::of(&s)),
        prediction: volume.map(|v| predict(&coefficients, &hist, contacts.len(), v)),
        histogram: hist,
    })
}

impl Analysis {
    /// Percent errors of the predictions against a measured stress tensor (tension positive),
    /// e.g. the boundary-controlled sample's measured σ. `None` if the analysis had no volume.
    pub fn compare(&self, measured: &Tensor2) -> Option<StressComparison> {
        self.prediction.as_ref().map(|p| compare(p, measured))
    }
}
