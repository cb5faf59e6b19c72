//! The numerical settings of a job — every knob that is a choice of the method rather than of
//! the material — their presets (`fidelity = "draft" | "standard" | "reference"`, chosen by the
//! convergence study, `docs/numerics.md`) and the presets' measured error bands. The ranges in
//! which each knob is stable are dem's (`disco_dem::engine::stability`, their one owner);
//! [`Numerics::validate`] asks it.
//!
//! A job records the preset it started from and the resolved settings (both part of its id), so
//! `disco query` can say how each row was computed, and a campaign may override any single knob
//! of a preset (`[numerics]`, or per job).

use serde::{Deserialize, Serialize};

pub use disco_dem::engine::damping::DampingForm;

use crate::spec::Fidelity;

/// The numerical knobs of a job, resolved.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Numerics {
    /// What global damping acts on while loading ([`DampingForm`]).
    pub damping: DampingForm,
    /// Its coefficient: for the viscous forms a fraction of 2/Δt_crit (α = alpha · 2/Δt_crit,
    /// (4.10), (4.15)), for `local` PFC's α_l.
    pub alpha: f64,
    /// Δt as a fraction of the critical step (4.15).
    pub dt_fraction: f64,
    /// Multiplier on the campaign's strain rates (2 = twice as fast, half the cycles).
    pub rate_factor: f64,
    /// Multiplier on the servo gain (the suggested gain, or the campaign's).
    pub servo_gain: f64,
    /// Strain tracking time in the campaign's cycles (scaled as every cycle count is; 0: off,
    /// DISC's open-loop boundary): the boundary is driven so that the sample's measured strain
    /// follows the prescribed rate (`disco_dem::apparatus::control::Control::track_cycles`).
    /// Left out of the spec when 0, so the ids of jobs without it are unchanged.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub track_cycles: u64,
}

fn is_zero(n: &u64) -> bool {
    *n == 0
}

/// The presets' strain tracking time (campaign cycles; 2000 cycles of the thesis's pure-shear
/// rate are εt = 0.2%). Measured (1000 discs, sample 1, to εt = 10%, docs/numerics.md): open
/// loop, the sample strained at 63% of the prescribed rate in pure shear and 11% in biaxial
/// compression at `standard`'s step (42% at `reference`'s), and the two presets disagreed
/// (compression: max sin φ 0.341 against 0.399); tracked, both strain at the prescribed rate
/// and agree (0.416 against 0.418), in 9× fewer cycles for standard's compression.
pub const PRESET_TRACK_CYCLES: u64 = 2000;

/// Shortest strain tracking time, in the campaign's cycles: 10 control updates (the
/// correction is recomputed every 10 cycles from the measured strain).
pub const MIN_TRACK_CYCLES: u64 = 100;

/// Time-step fraction the campaign's per-cycle rates and cycle counts refer to.
pub const FRAC_RATES: f64 = 0.2;

impl Numerics {
    /// The settings of a preset. Chosen from the convergence study (`scripts/tradeoff.sh`,
    /// `docs/numerics.md`; the second study, with the corrected strain gauge and strain
    /// tracking, which every preset uses): `reference` is the most careful setting run on 5
    /// samples (no global damping, Δt = 0.1, a quarter of the campaign's rates); `standard` the
    /// cheapest setting whose φ and γ were within the seed scatter of `reference` on both load
    /// paths (α = 0.003 or 0 make no difference there); `draft` the cheapest within the draft
    /// budget (|Δφ| ≤ 2°, |Δγ| ≤ 0.15, |Δe| ≤ 0.015): the thesis's rate without global damping
    /// (with α = 0.003 biaxial compression was +2.2 ± 0.8° off).
    pub fn preset(f: Fidelity) -> Numerics {
        let n = |damping, alpha, dt_fraction, rate_factor| Numerics {
            damping,
            alpha,
            dt_fraction,
            rate_factor,
            servo_gain: 1.0,
            track_cycles: PRESET_TRACK_CYCLES,
        };
        match f {
            Fidelity::Draft => n(DampingForm::Absolute, 0.0, FRAC_RATES, 1.0),
            Fidelity::Standard => n(DampingForm::Absolute, 0.003, FRAC_RATES, 0.25),
            Fidelity::Reference => n(DampingForm::Absolute, 0.0, 0.1, 0.25),
        }
    }

    /// The measured error band of `f`'s preset, for a job that ran at it exactly (`None` when
    /// the job overrode a knob: the study did not measure that combination).
    pub fn band(&self, f: Fidelity) -> Option<ErrorBand> {
        (*self == Numerics::preset(f)).then(|| ErrorBand::of(f))
    }

    /// Check every knob against its stable range: the ranges are dem's
    /// (`disco_dem::engine::stability`, their one owner); the servo gain's range is checked on
    /// the gain itself where the stage is built (`stability::servo_gain`), contact damping there
    /// too (`stability::contact_damping`), since both depend on the sample.
    pub fn validate(&self) -> Result<(), String> {
        use disco_dem::engine::stability;
        match self.damping {
            DampingForm::Local => stability::local_damping(self.alpha),
            _ => stability::loading_damping(self.alpha, self.dt_fraction),
        }
        .map_err(|r| format!("alpha = {}: {}", self.alpha, r.reason))?;
        stability::time_step_fraction(self.dt_fraction).map_err(|r| format!("dt_fraction = {}: {}", self.dt_fraction, r.reason))?;
        for (name, v) in [("rate_factor", self.rate_factor), ("servo_gain", self.servo_gain)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{name} = {v}: must be a finite number > 0"));
            }
        }
        if self.track_cycles != 0 && self.track_cycles < MIN_TRACK_CYCLES {
            return Err(format!(
                "track_cycles = {}: 0 (off) or at least {MIN_TRACK_CYCLES}: the correction is recomputed every 10 cycles from the \
                 measured strain, and a shorter tracking time would chase its noise",
                self.track_cycles
            ));
        }
        Ok(())
    }
}

/// How far a preset's φ and γ lie from the reference's: |mean paired difference| + 2 standard
/// errors (over samples), rounded up, the larger of the study's two load paths at μ = 0.5
/// (1000 soft discs, the mean over εt = 20–30%); for `reference`, the same against half its
/// rate (the slowest run). `docs/numerics.md` has the runs (`scripts/tradeoff.sh`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ErrorBand {
    /// Half-width for a friction angle (degrees).
    pub phi_deg: f64,
    /// Half-width for the coordination number γ (DISC's count).
    pub gamma: f64,
}

impl ErrorBand {
    pub fn of(f: Fidelity) -> ErrorBand {
        match f {
            Fidelity::Draft => ErrorBand { phi_deg: DRAFT_BAND.0, gamma: DRAFT_BAND.1 },
            Fidelity::Standard => ErrorBand { phi_deg: STANDARD_BAND.0, gamma: STANDARD_BAND.1 },
            Fidelity::Reference => ErrorBand { phi_deg: REFERENCE_BAND.0, gamma: REFERENCE_BAND.1 },
        }
    }
}

/// Measured (2026-12-15, second study, `disco tradeoff` on its database, docs/numerics.md),
/// over εt = 20–30%, 1000 discs, μ = 0.5, 5 samples, the larger of pure shear and biaxial
/// compression: draft against reference Δφ = −0.59 ± 0.41° (shear) and +0.48 ± 0.43°
/// (compression), Δγ = −0.082 ± 0.004 and −0.117 ± 0.005; standard Δφ = −0.98 ± 0.18° and
/// +0.34 ± 0.49°, Δγ = +0.005 ± 0.006 and −0.000 ± 0.003; reference against half its rate
/// (3 samples) Δφ = +0.55 ± 1.11° and +0.30 ± 0.38°, Δγ = −0.039 ± 0.005 and −0.037 ± 0.010
/// (the reference's γ is not converged in the rate; its band adds to the others' for their
/// distance from the slowest run).
const DRAFT_BAND: (f64, f64) = (1.5, 0.13);
const STANDARD_BAND: (f64, f64) = (1.4, 0.02);
const REFERENCE_BAND: (f64, f64) = (2.8, 0.06);

/// Inertial number of a deviatoric strain rate `eps_t_rate` (1/time) for discs of mean
/// diameter `d_mean` and density `rho` at mean stress `sigma_n`: I = ε̇t d̄ √(ρ/|σn|).
pub fn inertial_number(eps_t_rate: f64, d_mean: f64, rho: f64, sigma_n: f64) -> f64 {
    eps_t_rate * d_mean * (rho / sigma_n.abs()).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_are_inside_their_ranges_and_ordered_by_cost() {
        let [d, s, r] = [Fidelity::Draft, Fidelity::Standard, Fidelity::Reference].map(Numerics::preset);
        for n in [d, s, r] {
            n.validate().unwrap();
        }
        // Cycles per unit strain ∝ 1/(dt_fraction · rate_factor).
        let cost = |n: Numerics| 1.0 / (n.dt_fraction * n.rate_factor);
        assert!(cost(d) < cost(s) && cost(s) < cost(r));
        assert!(cost(r) / cost(d) >= 5.0, "draft is at least 5× cheaper than reference");
    }

    #[test]
    fn a_job_at_a_preset_has_its_band_and_an_overridden_one_none() {
        for f in [Fidelity::Draft, Fidelity::Standard, Fidelity::Reference] {
            let b = Numerics::preset(f).band(f).unwrap();
            assert!(b.phi_deg > 0.0 && b.gamma > 0.0 && b.phi_deg.is_finite());
            assert_eq!(Numerics { alpha: 0.01, ..Numerics::preset(f) }.band(f), None);
        }
        // Draft's knobs under another preset's name are not that preset.
        assert_eq!(Numerics::preset(Fidelity::Draft).band(Fidelity::Standard), None);
        // γ: standard is measured tighter than draft (the rate sets γ).
        assert!(ErrorBand::of(Fidelity::Standard).gamma < ErrorBand::of(Fidelity::Draft).gamma);
    }

    #[test]
    fn out_of_range_knobs_say_why_with_dem_s_ranges() {
        let s = Numerics::preset(Fidelity::Standard);
        let e = Numerics { dt_fraction: 0.7, ..s }.validate().unwrap_err();
        assert!(e.starts_with("dt_fraction = 0.7") && e.contains("servo"), "{e}");
        let e = Numerics { damping: DampingForm::Local, alpha: 1.0, ..s }.validate().unwrap_err();
        assert!(e.starts_with("alpha = 1") && e.contains("reverse"), "{e}");
        let e = Numerics { alpha: 0.5, ..s }.validate().unwrap_err();
        assert!(e.contains("body force"), "{e}");
        // The update's own limit, αΔt/2 < 1, is dem's too.
        let e = Numerics { alpha: 0.2, dt_fraction: 0.3, ..s }.validate();
        assert!(e.is_ok(), "{e:?}");
        assert!(Numerics { alpha: 0.0, ..s }.validate().is_ok());
        assert!(Numerics { rate_factor: 0.0, ..s }.validate().is_err());
        assert!(Numerics { servo_gain: -1.0, ..s }.validate().is_err());
        let e = Numerics { track_cycles: 50, ..s }.validate().unwrap_err();
        assert!(e.starts_with("track_cycles = 50") && e.contains("at least 100"), "{e}");
        assert!(Numerics { track_cycles: 0, ..s }.validate().is_ok(), "0 is DISC's open loop");
    }

    #[test]
    fn open_loop_jobs_keep_their_ids_and_tracked_ones_record_the_knob() {
        // track_cycles = 0 is left out of the spec, so a job without tracking hashes as before
        // the knob existed; any other value is in it.
        let open = Numerics { track_cycles: 0, ..Numerics::preset(Fidelity::Standard) };
        let j = serde_json::to_value(open).unwrap();
        assert!(j.get("track_cycles").is_none(), "{j}");
        let tracked = serde_json::to_value(Numerics::preset(Fidelity::Standard)).unwrap();
        assert_eq!(tracked["track_cycles"], PRESET_TRACK_CYCLES);
        let back: Numerics = serde_json::from_value(j).unwrap();
        assert_eq!(back, open);
    }

    #[test]
    fn inertial_number_of_the_shipped_rate() {
        // ε̇t = 1e-6 per cycle of Δt = 0.2 · 6.47e-6 (thesis-1000's smallest disc): 0.77/time;
        // d̄ = 2, ρ = 1, σn = −2e6: I = 1.1e-3.
        let i = inertial_number(1e-6 / (0.2 * 6.47e-6), 2.0, 1.0, -2.0e6);
        assert!((i - 1.09e-3).abs() < 1e-5, "{i}");
    }
}
