//! Numerical health: the run stops with an error that names the cycle, the disc or contact and
//! the likely cause, instead of writing NaN or nonsense into results.

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Limits checked while cycling.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct HealthLimits {
    /// Overlaps are scanned every this many cycles (velocities are checked every cycle).
    pub check_every: u64,
    /// Largest allowed overlap δ as a fraction of the smaller radius of the pair.
    pub max_overlap: f64,
    /// Largest allowed displacement in one cycle, as a fraction of the disc's radius.
    pub max_step_move: f64,
}

impl Default for HealthLimits {
    fn default() -> Self {
        // 10% overlap is ~1000× the overlap of the thesis's stiffness at σn = −2e6; a disc
        // crossing 20% of its radius in one step is never quasi-static.
        HealthLimits { check_every: 16, max_overlap: 0.1, max_step_move: 0.2 }
    }
}

#[derive(Debug, Clone, Error, PartialEq)]
pub enum DemError {
    #[error(
        "time step {dt:.4e} is {ratio:.2}× the stability limit 2√(m/k) = {crit:.4e} (4.15) of disc type {ty}; use a time-step fraction below 1 (0.1–0.3 is usual)"
    )]
    TimeStepAboveStability { dt: f64, crit: f64, ratio: f64, ty: usize },
    #[error("invalid disc type {ty}: {reason}")]
    InvalidType { ty: usize, reason: String },
    #[error("invalid setting: {0}")]
    InvalidSetting(String),
    #[error(
        "cycle {cycle}: disc {disc} has a non-finite {what}; the integration diverged (time step too large for the stiffness, or a stiffness jump)"
    )]
    NonFinite { cycle: u64, disc: usize, what: &'static str },
    #[error(
        "cycle {cycle}: disc {disc} moved {moved:.3} of its radius in one cycle (speed {speed:.3e}); the run went dynamic: time step too large for the stiffness, or loading too fast"
    )]
    Runaway { cycle: u64, disc: usize, speed: f64, moved: f64 },
    #[error(
        "cycle {cycle}: contact {i}–{j} overlaps by {ratio:.3} of the smaller radius (limit {limit}); stiffness too low for the stress, loading too fast, or time step too large"
    )]
    Overlap { cycle: u64, i: usize, j: usize, ratio: f64, limit: f64 },
}
