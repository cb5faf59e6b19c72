//! Contact counts near given principal directions (thesis: within ±5° of the principal stress
//! directions).

use crate::contact::ContactVector;
use crate::tensor::angle_distance;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// The thesis's half-width, 5°.
pub const FIVE_DEGREES: f64 = 5.0 * PI / 180.0;

/// Number of contact vectors whose normal lies within ±`half_width` of `theta` (either sense,
/// θ or θ+π) and of the perpendicular direction θ + π/2.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DirectionCounts {
    pub theta: f64,
    pub half_width: f64,
    /// Within ±half_width of θ or θ+π.
    pub along: usize,
    /// Within ±half_width of θ+π/2 or θ+3π/2.
    pub across: usize,
}

/// Counts of contact vectors near `theta` and near the perpendicular direction. Pass θσ (3.42)
/// to get the counts along the least and most compressive principal stress directions.
pub fn direction_counts(
    contacts: &[ContactVector],
    theta: f64,
    half_width: f64,
) -> DirectionCounts {
    let near = |dir: f64| {
        contacts
            .iter()
            .filter(|c| angle_distance(c.theta(), dir, PI) <= half_width)
            .count()
    };
    DirectionCounts {
        theta,
        half_width,
        along: near(theta),
        across: near(theta + PI / 2.0),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_both_senses() {
        let deg = PI / 180.0;
        let cs: Vec<_> = [1.0, 184.0, 176.0, 7.0, 92.0, 266.0, 45.0]
            .iter()
            .map(|d| ContactVector::at_angle(d * deg, 1.0, 0.0, 1.0))
            .collect();
        let c = direction_counts(&cs, 0.0, FIVE_DEGREES);
        assert_eq!((c.along, c.across), (3, 2));
    }
}
