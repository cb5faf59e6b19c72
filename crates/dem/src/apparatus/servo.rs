//! The stress servo of the boundary control (docs/method.md §3, cf. (4.21)).
//!
//! For each controlled stress component the servo asks for the strain rate
//!
//! ```text
//! ε̇_servo = g (σ^b − σ) / |σ^b|, clipped to ±g,
//! ```
//!
//! with σ the measured contact stress (4.16), σ^b the (possibly ramped) target and g the gain,
//! a strain rate (1/time). Stresses are tension positive, so a sample more compressed than its
//! target (σ < σ^b < 0) gets a positive (expanding) rate. Shear targets of 0 are normalised by
//! the mean of the normal targets of the same control instead (or, if it has none, by the
//! measured |σn|).

use serde::{Deserialize, Serialize};

use crate::apparatus::measure::Tensor;

/// A stress component the servo can drive, and the strain-rate entries it acts through.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Component {
    /// σ11, through ε̇11.
    S11,
    /// σ22, through ε̇22.
    S22,
    /// σ12 (symmetric part), through ε̇12 = ε̇21.
    S12,
    /// Mean stress σn = (σ11+σ22)/2, through ε̇11 = ε̇22 (hydrostatic servo).
    Mean,
}

impl Component {
    /// The measured value of this component.
    pub fn of(self, s: &Tensor) -> f64 {
        match self {
            Component::S11 => s[0][0],
            Component::S22 => s[1][1],
            Component::S12 => 0.5 * (s[0][1] + s[1][0]),
            Component::Mean => 0.5 * (s[0][0] + s[1][1]),
        }
    }

    /// Is this a normal-stress component (used to normalise shear targets of 0)?
    pub fn is_normal(self) -> bool {
        !matches!(self, Component::S12)
    }

    /// Add rate `e` to the strain-rate entries this component acts through.
    pub fn add_rate(self, l: &mut Tensor, e: f64) {
        match self {
            Component::S11 => l[0][0] += e,
            Component::S22 => l[1][1] += e,
            Component::S12 => {
                l[0][1] += e;
                l[1][0] += e;
            }
            Component::Mean => {
                l[0][0] += e;
                l[1][1] += e;
            }
        }
    }
}

/// One servo-controlled component: its target, ramped linearly from `start` (None: the value
/// measured when the stage begins) over `ramp_cycles` cycles.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Servo {
    pub component: Component,
    /// Final target σ^b (tension positive).
    pub target: f64,
    pub start: Option<f64>,
    pub ramp_cycles: u64,
}

impl Servo {
    /// Hold `component` at `target` from the start (no ramp).
    pub fn hold(component: Component, target: f64) -> Self {
        Servo { component, target, start: Some(target), ramp_cycles: 0 }
    }

    /// Ramp `component` from its measured value to `target` over `cycles` cycles.
    pub fn ramp(component: Component, target: f64, cycles: u64) -> Self {
        Servo { component, target, start: None, ramp_cycles: cycles }
    }

    /// The target `elapsed` cycles into the stage, starting from `start`.
    pub fn target_at(&self, start: f64, elapsed: u64) -> f64 {
        if self.ramp_cycles == 0 || elapsed >= self.ramp_cycles {
            self.target
        } else {
            start + (self.target - start) * (elapsed as f64 / self.ramp_cycles as f64)
        }
    }
}

/// The servo law: g (σ^b − σ)/norm, clipped to ±g.
pub fn servo_rate(gain: f64, target: f64, measured: f64, norm: f64) -> f64 {
    if norm.is_nan() || norm <= 0.0 {
        return 0.0;
    }
    (gain * (target - measured) / norm).clamp(-gain, gain)
}

/// A servo gain for holding a stress of magnitude `sigma` on discs of stiffness `kn_r` at
/// time step `dt`: g Δt = 0.05 |σ| / (kn·r), i.e. 2.7e-6 strain per cycle at 100% error for
/// the thesis's values. Measured with responsive boundary discs, integral time 1000 cycles
/// and α = 0.03·2/Δt_crit: σn stays within 0.6% of −2.0e6 at every extract of a pure-shear
/// test to εt = 10% at ε̇t Δt = 5e-7 (400 and 1000 discs), without oscillation.
pub fn suggested_gain(sigma: f64, kn_r: f64, dt: f64) -> f64 {
    0.05 * sigma.abs() / kn_r / dt
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn more_compressed_than_target_expands_and_the_rate_is_clipped() {
        assert!(servo_rate(1.0, -2.0e6, -2.2e6, 2.0e6) > 0.0);
        assert!((servo_rate(1.0, -2.0e6, -2.2e6, 2.0e6) - 0.1).abs() < 1e-12);
        assert_eq!(servo_rate(1.0, -2.0e6, 0.0, 2.0e6), -1.0);
        assert_eq!(servo_rate(1.0, -2.0e6, -9.0e6, 2.0e6), 1.0);
        let s = Servo::ramp(Component::S11, -3.0, 10);
        assert_eq!(s.target_at(-1.0, 5), -2.0);
        assert_eq!(s.target_at(-1.0, 50), -3.0);
    }
}
