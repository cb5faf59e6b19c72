//! Stages of a numerical test: a boundary-control setting, when to stop, and when to extract
//! data (METHOD §3, §6). A test is a list of stages run by [`crate::apparatus::test::TestRun`].
//!
//! Stresses are tension positive (σn = −2.0e6 is the thesis's confining stress); strain rates
//! are per unit time (see [`crate::apparatus::control`]).
//!
//! Load paths (our reading of the thesis's Figure 5.4, METHOD §6) as stage lists:
//! - Path 1, pure shear: servos hold σ11 = σ22 = σn, prescribed ε̇12 = ε̇21 > 0
//!   ([`pure_shear`]). With the (3.42) formula and tension positive, θσ is the direction of
//!   the least compressive principal stress, and ε̇12 > 0 puts it at π/4 (most compressive at
//!   3π/4).
//! - Path 2, biaxial compression: σ11 held, ε̇22 < 0 ([`biaxial`]): the most compressive
//!   direction is x2 (π/2); θσ by (3.42) with tension positive is then 0.
//! - Path 3, biaxial extension: σ11 held, ε̇22 > 0 ([`biaxial`] with a positive rate): the
//!   most compressive direction is x1.
//! - Path 4: pure shear at constant mean stress σn ([`pure_shear_mean`]: servo on σn only)
//!   from a special sample (e.g. a K0 = 1.5 anisotropic one, made by [`crate::prep::sample`]): the
//!   principal direction rotates toward π/4 as the shear develops.
//! - Unload/reload ([`unload_reload`]): shear to εt₁, servo back to σ = σn·I, shear again.

use serde::{Deserialize, Serialize};

use crate::apparatus::control::{BoundaryMotion, Control};
use crate::engine::health::DemError;
use crate::apparatus::servo::{Component, Servo};

/// When a stage ends. A stage lists several; the first one met ends it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum EndCondition {
    /// This many cycles in the stage.
    Cycles(u64),
    /// Total deviatoric strain εt (4.18) since the test began reaches this value.
    DeviatoricStrain(f64),
    /// Deviatoric strain of the strain accumulated during this stage reaches this value.
    StageDeviatoricStrain(f64),
    /// |σn| reaches |value| (e.g. the end of a constant-rate compaction).
    MeanStressMagnitude(f64),
    /// All servo ramps are done and every servo component is within `tol` (relative) of its
    /// final target.
    StressReached { tol: f64 },
    /// StressReached and the largest out-of-balance ratio (out-of-balance disc force over the
    /// largest contact force) is below `unbalanced`.
    Equilibrium { tol: f64, unbalanced: f64 },
    /// Steady state under continued shear, see [`SteadyRule`] (checked at extracts).
    SteadyState(SteadyRule),
    /// Compaction done (checked at extracts): every servo within `tol` of its final target
    /// and the void ratio's range over the last `window` extracts below `void_tol`.
    Compacted { tol: f64, window: usize, void_tol: f64 },
    /// Never met by the test itself: the caller ends the stage with
    /// [`crate::apparatus::test::TestRun::end_stage_external`] (e.g. the runner's steady-state rule,
    /// which needs the full force-anisotropy analysis).
    External,
}

/// Steady-state rule: over the last `window` extracts of the stage, the ranges (max − min) of
/// coordination γ, void ratio e, contact anisotropy a and sin φ = σt/|σn| (5.5) are all below
/// their tolerances. φ_∞ is then the mean of φ over that window.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SteadyRule {
    pub window: usize,
    pub gamma_tol: f64,
    pub void_tol: f64,
    pub a_tol: f64,
    pub sin_phi_tol: f64,
}

impl Default for SteadyRule {
    fn default() -> Self {
        SteadyRule { window: 6, gamma_tol: 0.05, void_tol: 0.005, a_tol: 0.02, sin_phi_tol: 0.02 }
    }
}

/// What to do when the sample becomes dynamic.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum OnDynamic {
    /// Finish the test (its data so far stand).
    Stop,
    /// Fail the test with an error.
    Fail,
}

/// "Became dynamic": the out-of-balance ratio exceeds `ratio` at a control update.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DynamicRule {
    pub ratio: f64,
    pub action: OnDynamic,
}

/// Relaxation before an extract (METHOD §3): freeze the boundary, multiply the global damping
/// by `damping_factor`, cycle until the out-of-balance ratio is below `tol` or `max_cycles`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Relax {
    pub damping_factor: f64,
    pub tol: f64,
    pub max_cycles: u64,
}

impl Default for Relax {
    fn default() -> Self {
        Relax { damping_factor: 10.0, tol: 0.05, max_cycles: 2000 }
    }
}

/// One stage of a test.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Stage {
    pub name: String,
    pub control: Control,
    /// The stage ends at the first of these that is met.
    pub until: Vec<EndCondition>,
    /// Hard limit on the stage's cycles (the stage ends with [`crate::apparatus::test::EndReason::CycleLimit`]).
    pub max_cycles: u64,
    /// Extract data every this many cycles of the stage (0: only at the stage's end). An
    /// extract is always taken when the stage ends.
    pub extract_every: u64,
    pub relax: Option<Relax>,
    /// Friction coefficient for every disc type from this stage on (None: unchanged).
    pub mu: Option<f64>,
    /// Global damping α from this stage on, as a fraction of 2/Δt_crit (the smallest disc's
    /// contact frequency; None: unchanged).
    #[serde(default)]
    pub damping: Option<f64>,
    pub dynamic: Option<DynamicRule>,
}

impl Stage {
    pub fn validate(&self) -> Result<(), DemError> {
        let bad = |m: String| Err(DemError::InvalidSetting(format!("stage '{}': {m}", self.name)));
        self.control.validate().map_err(|e| DemError::InvalidSetting(format!("stage '{}': {e}", self.name)))?;
        if self.until.is_empty() {
            return bad("no end condition".into());
        }
        if self.max_cycles == 0 {
            return bad("max_cycles must be > 0".into());
        }
        if let Some(mu) = self.mu
            && !(mu >= 0.0 && mu.is_finite())
        {
            return bad(format!("friction coefficient must be ≥ 0, got {mu}"));
        }
        if let Some(d) = self.damping
            && !(d >= 0.0 && d.is_finite())
        {
            return bad(format!("damping must be ≥ 0, got {d}"));
        }
        for u in &self.until {
            let ok = match *u {
                EndCondition::Cycles(n) => n > 0,
                EndCondition::DeviatoricStrain(e) | EndCondition::StageDeviatoricStrain(e) => e > 0.0 && e.is_finite(),
                EndCondition::MeanStressMagnitude(s) => s.is_finite() && s != 0.0,
                EndCondition::StressReached { tol } => tol > 0.0,
                EndCondition::Equilibrium { tol, unbalanced } => tol > 0.0 && unbalanced > 0.0,
                EndCondition::SteadyState(r) => r.window >= 2,
                EndCondition::Compacted { tol, window, void_tol } => tol > 0.0 && window >= 2 && void_tol > 0.0,
                EndCondition::External => true,
            };
            if !ok {
                return bad(format!("end condition {u:?} is out of range"));
            }
        }
        if let Some(r) = self.relax
            && !(r.damping_factor > 0.0 && r.tol > 0.0)
        {
            return bad("relaxation needs damping factor > 0 and tolerance > 0".into());
        }
        Ok(())
    }
}

/// Settings shared by the stage helpers.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Loading {
    /// Servo gain g (1/time); see [`suggested_gain`].
    pub gain: f64,
    /// Servo integral time in cycles (see [`Control::integral_cycles`]).
    pub integral_cycles: u64,
    pub motion: BoundaryMotion,
    pub extract_every: u64,
    pub max_cycles: u64,
    pub relax: Option<Relax>,
    pub dynamic: Option<DynamicRule>,
    /// Global damping for the stages (fraction of 2/Δt_crit; None: keep the sample's).
    pub damping: Option<f64>,
}

impl Loading {
    /// The boundary control of a stage: strain rate `rate` and `servos` with these settings.
    pub fn control(&self, rate: crate::apparatus::measure::Tensor, servos: Vec<Servo>) -> Control {
        Control { rate, servos, gain: self.gain, integral_cycles: self.integral_cycles, motion: self.motion, affine: false }
    }
}

/// A servo gain for holding a stress of magnitude `sigma` on discs of stiffness `kn_r` at
/// time step `dt`: g Δt = 0.05 |σ| / (kn·r), i.e. 2.7e-6 strain per cycle at 100% error for
/// the thesis's values. Measured with responsive boundary discs, integral time 1000 cycles
/// and α = 0.03·2/Δt_crit: σn stays within 0.6% of −2.0e6 at every extract of a pure-shear
/// test to εt = 10% at ε̇t Δt = 5e-7 (400 and 1000 discs), without oscillation.
pub fn suggested_gain(sigma: f64, kn_r: f64, dt: f64) -> f64 {
    0.05 * sigma.abs() / kn_r / dt
}

fn stage(name: &str, control: Control, until: Vec<EndCondition>, l: &Loading) -> Stage {
    Stage {
        name: name.into(),
        control,
        until,
        max_cycles: l.max_cycles,
        extract_every: l.extract_every,
        relax: l.relax,
        mu: None,
        damping: l.damping,
        dynamic: l.dynamic,
    }
}

/// Load path 1: σ11 = σ22 = `sigma_n` held by the servo (mode 4) while ε̇12 = ε̇21 =
/// `rate`/2 is applied (so εt grows at `rate`), until the total εt reaches `to_eps_t`.
/// Holding both normal stresses keeps σn at its target and θσ at π/4.
pub fn pure_shear(sigma_n: f64, rate: f64, to_eps_t: f64, l: &Loading) -> Stage {
    let servos = vec![Servo::hold(Component::S11, sigma_n), Servo::hold(Component::S22, sigma_n)];
    let control = l.control([[0.0, 0.5 * rate], [0.5 * rate, 0.0]], servos);
    stage("pure shear", control, vec![EndCondition::DeviatoricStrain(to_eps_t)], l)
}

/// Load path 4: pure shear at constant mean stress — only σn is servo-controlled (mode 3 +
/// prescribed ε̇12 = ε̇21 = `rate`/2), so an initially anisotropic sample's principal stress
/// direction is free to rotate toward π/4 as the shear develops.
pub fn pure_shear_mean(sigma_n: f64, rate: f64, to_eps_t: f64, l: &Loading) -> Stage {
    let control = l.control([[0.0, 0.5 * rate], [0.5 * rate, 0.0]], vec![Servo::hold(Component::Mean, sigma_n)]);
    stage("pure shear (mean stress)", control, vec![EndCondition::DeviatoricStrain(to_eps_t)], l)
}

/// Load paths 2 and 3: σ11 held at `sigma_11`, ε̇22 = `rate22` prescribed (negative:
/// biaxial compression, path 2; positive: biaxial extension, path 3), until the total εt
/// reaches `to_eps_t`.
pub fn biaxial(sigma_11: f64, rate22: f64, to_eps_t: f64, l: &Loading) -> Stage {
    let control = l.control([[0.0, 0.0], [0.0, rate22]], vec![Servo::hold(Component::S11, sigma_11)]);
    let name = if rate22 < 0.0 { "biaxial compression" } else { "biaxial extension" };
    stage(name, control, vec![EndCondition::DeviatoricStrain(to_eps_t)], l)
}

/// Servo every component to σ11 = `s11`, σ22 = `s22`, σ12 = 0 (ramped over `ramp` cycles
/// from the current stress) until the stresses are within `tol` and the out-of-balance ratio
/// below `unbalanced`. With s11 = s22 = σn this is the unload of an unload/reload cycle.
pub fn servo_to(s11: f64, s22: f64, ramp: u64, tol: f64, unbalanced: f64, l: &Loading) -> Stage {
    let servos = vec![
        Servo::ramp(Component::S11, s11, ramp),
        Servo::ramp(Component::S22, s22, ramp),
        Servo::ramp(Component::S12, 0.0, ramp),
    ];
    let control = l.control([[0.0; 2]; 2], servos);
    stage("servo to stress", control, vec![EndCondition::Equilibrium { tol, unbalanced }], l)
}

/// The stage list of load path `path` (1–4) from a prepared sample at `sigma_n`, shearing
/// at deviatoric strain rate `rate` to `to_eps_t`.
pub fn load_path(path: u8, sigma_n: f64, rate: f64, to_eps_t: f64, l: &Loading) -> Result<Vec<Stage>, DemError> {
    Ok(vec![match path {
        1 => pure_shear(sigma_n, rate, to_eps_t, l),
        4 => pure_shear_mean(sigma_n, rate, to_eps_t, l),
        2 => biaxial(sigma_n, -rate, to_eps_t, l),
        3 => biaxial(sigma_n, rate, to_eps_t, l),
        _ => return Err(DemError::InvalidSetting(format!("load path must be 1–4, got {path}"))),
    }])
}

/// Load path `path` with an unload/reload cycle: load to `unload_at` εt, servo back to the
/// hydrostatic state σ = σn·I (ramped over `ramp` cycles), then load again to `to_eps_t`.
pub fn unload_reload(
    path: u8,
    sigma_n: f64,
    rate: f64,
    unload_at: f64,
    to_eps_t: f64,
    ramp: u64,
    l: &Loading,
) -> Result<Vec<Stage>, DemError> {
    if unload_at.is_nan() || unload_at >= to_eps_t {
        return Err(DemError::InvalidSetting(format!(
            "unload strain {unload_at} must be below the final strain {to_eps_t}"
        )));
    }
    let mut v = load_path(path, sigma_n, rate, unload_at, l)?;
    let mut unload = servo_to(sigma_n, sigma_n, ramp, 0.01, 1.0, l);
    unload.name = "unload".into();
    // Under the servo the out-of-balance ratio stays well above 1%: end on the stress alone.
    unload.until = vec![EndCondition::StressReached { tol: 0.01 }];
    v.push(unload);
    let mut reload = load_path(path, sigma_n, rate, to_eps_t, l)?;
    reload[0].name = format!("reload {}", reload[0].name);
    v.extend(reload);
    Ok(v)
}
