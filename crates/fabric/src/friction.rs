//! Mobilised friction by orientation: measured |f̄t/f̄n| per bin (5.2) against the prediction of
//! the force forms (3.28).

use crate::histogram::Histogram;
use crate::predict::Coefficients;
use serde::{Deserialize, Serialize};

/// Mobilised friction in one orientation interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FrictionBin {
    /// Bin centre direction.
    pub theta: f64,
    /// μ̄(θ) = |f̄t/f̄n| of the bin (5.2); `None` for an empty bin.
    pub measured: Option<f64>,
    /// μ̄(θ) = |a_w − a_t sin 2(θ−θt)| / |1 + a_n cos 2(θ−θf)| (3.28), the ratio of the forms.
    pub predicted: f64,
}

/// (5.2) and (3.28) for every bin of `hist`.
pub fn mobilised_friction(hist: &Histogram, c: &Coefficients) -> Vec<FrictionBin> {
    hist.bins
        .iter()
        .map(|b| FrictionBin {
            theta: b.theta,
            measured: b.f_n.zip(b.f_t).map(|(n, t)| (t / n).abs()),
            predicted: (c.f_t(b.theta) / c.f_n(b.theta)).abs(),
        })
        .collect()
}
