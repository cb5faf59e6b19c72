//! The space discs live in: open (the thesis's flexible-boundary samples) or a periodic cell
//! (used to make dense packings and for benchmarks; pays nothing when not used).

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Domain {
    /// Unbounded plane.
    Open,
    /// Rectangular periodic cell [0, lx) × [0, ly).
    Periodic { lx: f64, ly: f64 },
}

impl Domain {
    pub fn is_periodic(&self) -> bool {
        matches!(self, Domain::Periodic { .. })
    }

    /// Area of the cell (periodic only).
    pub fn area(&self) -> Option<f64> {
        match *self {
            Domain::Periodic { lx, ly } => Some(lx * ly),
            Domain::Open => None,
        }
    }
}
