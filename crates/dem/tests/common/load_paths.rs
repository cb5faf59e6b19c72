//! Load paths 1–4 and unload/reload as stage lists, for the tests and examples (production
//! campaigns write their stages in TOML, `campaigns/table-5-1.toml`). Our reading of the
//! thesis's Figure 5.4 (docs/method.md §8):
//! - Path 1, pure shear: servos hold σ11 = σ22 = σn, prescribed ε̇12 = ε̇21 > 0
//!   ([`pure_shear`]). With the (3.42) formula and tension positive, θσ is the direction of
//!   the least compressive principal stress, and ε̇12 > 0 puts it at π/4 (most compressive at
//!   3π/4).
//! - Path 2, biaxial compression: σ11 held, ε̇22 < 0 ([`biaxial`]): the most compressive
//!   direction is x2 (π/2); θσ by (3.42) with tension positive is then 0.
//! - Path 3, biaxial extension: σ11 held, ε̇22 > 0 ([`biaxial`] with a positive rate): the
//!   most compressive direction is x1.
//! - Path 4: pure shear at constant mean stress σn ([`pure_shear_mean`]: servo on σn only)
//!   from a special sample (e.g. a K0 = 1.5 anisotropic one): the principal direction rotates
//!   toward π/4 as the shear develops.
//! - Unload/reload ([`unload_reload`]): shear to εt₁, servo back to σ = σn·I, shear again.
//!
//! Included by `tests/apparatus.rs` and `examples/apparatus_timing.rs` (`#[path]`).
#![allow(dead_code)]

use disco_dem::DemError;
use disco_dem::apparatus::control::{BoundaryMotion, Control};
use disco_dem::apparatus::measure::Tensor;
use disco_dem::apparatus::servo::{Component, Servo};
use disco_dem::apparatus::stage::{EndCondition, OnDynamic, Relax, Stage};

/// Settings shared by the stage helpers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Loading {
    /// Servo gain g (1/time); see `disco_dem::apparatus::servo::suggested_gain`.
    pub gain: f64,
    /// Servo integral time in cycles (see [`Control::integral_cycles`]).
    pub integral_cycles: u64,
    /// Strain tracking time in cycles (see [`Control::track_cycles`]; 0: off).
    pub track_cycles: u64,
    pub motion: BoundaryMotion,
    pub extract_every: u64,
    pub max_cycles: u64,
    pub relax: Option<Relax>,
    /// What the stages do when the test becomes dynamic.
    pub dynamic: Option<OnDynamic>,
    /// Global damping for the stages (None: keep the sample's).
    pub damping: Option<disco_dem::engine::damping::Damping>,
}

impl Loading {
    /// The boundary control of a stage: strain rate `rate` and `servos` with these settings.
    pub fn control(&self, rate: Tensor, servos: Vec<Servo>) -> Control {
        Control { rate, servos, gain: self.gain, integral_cycles: self.integral_cycles, track_cycles: self.track_cycles, motion: self.motion, affine: false }
    }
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
