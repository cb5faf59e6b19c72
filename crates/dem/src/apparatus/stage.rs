//! Stages of a numerical test: a boundary-control setting, when to stop, and when to extract
//! data (docs/method.md §3, §8). A test is a list of stages run by
//! [`crate::apparatus::test::TestRun`].
//!
//! Stresses are tension positive (σn = −2.0e6 is the thesis's confining stress); strain rates
//! are per unit time (see [`crate::apparatus::control`]). The thesis's load paths as stage
//! lists are the runner's campaign files (`campaigns/table-5-1.toml`).

use serde::{Deserialize, Serialize};

use crate::apparatus::control::Control;
use crate::engine::damping::Damping;
use crate::engine::health::DemError;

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
    /// Compaction done (checked at extracts): every servo within `tol` of its final target
    /// and the void ratio's range over the last `window` extracts below `void_tol`.
    Compacted { tol: f64, window: usize, void_tol: f64 },
    /// Never met by the test itself: the caller ends the stage with
    /// [`crate::apparatus::test::TestRun::end_stage_external`]. The steady-state rule is such a
    /// condition: it needs a_n from the full force-anisotropy analysis, so it belongs to the
    /// runner (docs/method.md §6).
    External,
}

/// What a stage does when the test's [`DynamicRule`] is met.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum OnDynamic {
    /// Finish the test (its data so far stand).
    Stop,
    /// Fail the test with an error.
    Fail,
}

/// "Became dynamic" (docs/method.md §4): at `extracts` extracts in a row, the largest
/// out-of-balance force of a non-boundary disc exceeds `ratio` times the largest contact
/// force. Judged at extracts (after any relaxation), not at every control update, so a
/// stage's starting transient does not count. The count is the sample's, not a stage's: it
/// runs on across stages, whether or not the running stage acts on it ([`Stage::dynamic`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DynamicRule {
    pub ratio: f64,
    pub extracts: u32,
}

impl Default for DynamicRule {
    /// DISC stopped a test whose sample became dynamic; disco's reading: ratio above 1 at 3
    /// extracts in a row. Measured on `campaigns/pure-shear.toml`, the ratio runs 0.08–0.88
    /// while shearing quasi-statically with responsive boundary discs (0.03–0.05 after
    /// relaxation), so a quasi-static test never trips it.
    fn default() -> Self {
        DynamicRule { ratio: 1.0, extracts: 3 }
    }
}

/// Relaxation before an extract (docs/method.md §3): freeze the boundary, multiply the global damping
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
    /// Global damping from this stage on ([`crate::engine::damping`]; None: unchanged).
    #[serde(default)]
    pub damping: Option<Damping>,
    /// What this stage does when the test's [`DynamicRule`] is met (None: it carries on).
    pub dynamic: Option<OnDynamic>,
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
        if let Some(d) = self.damping {
            d.validate().map_err(|e| DemError::InvalidSetting(format!("stage '{}': {e}", self.name)))?;
        }
        for u in &self.until {
            let ok = match *u {
                EndCondition::Cycles(n) => n > 0,
                EndCondition::DeviatoricStrain(e) | EndCondition::StageDeviatoricStrain(e) => e > 0.0 && e.is_finite(),
                EndCondition::MeanStressMagnitude(s) => s.is_finite() && s != 0.0,
                EndCondition::StressReached { tol } => tol > 0.0,
                EndCondition::Equilibrium { tol, unbalanced } => tol > 0.0 && unbalanced > 0.0,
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
