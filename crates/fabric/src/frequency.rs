//! Frequency distributions of contact-force magnitudes (thesis: 40 intervals).

use crate::contact::ContactVector;
use serde::{Deserialize, Serialize};

/// The thesis's number of force-frequency intervals.
pub const FORCE_BINS: usize = 40;

/// Which force a distribution is of.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ForceQuantity {
    /// |f_n|.
    Normal,
    /// |f| = √(f_n² + f_t²).
    Magnitude,
}

/// Counts of contact vectors in equal intervals of force over `[0, max]` (the last interval
/// includes `max`). `mean` is given so the distribution can be read in units of the mean force,
/// as the thesis plots it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ForceFrequency {
    pub quantity: ForceQuantity,
    /// Largest value, the upper edge of the last interval.
    pub max: f64,
    /// Mean value.
    pub mean: f64,
    /// Interval width max/bins.
    pub width: f64,
    /// Number of contact vectors per interval.
    pub counts: Vec<usize>,
}

/// Frequency distribution of `quantity` over `bins` intervals. With all values 0 (or no
/// contacts) every vector falls in the first interval and the width is 0.
pub fn force_frequency(
    contacts: &[ContactVector],
    bins: usize,
    quantity: ForceQuantity,
) -> ForceFrequency {
    let value = |c: &ContactVector| match quantity {
        ForceQuantity::Normal => c.f_n.abs(),
        ForceQuantity::Magnitude => c.f_n.hypot(c.f_t),
    };
    let bins = bins.max(1);
    let max = contacts.iter().map(value).fold(0.0, f64::max);
    let mean = contacts.iter().map(value).sum::<f64>() / contacts.len().max(1) as f64;
    let width = max / bins as f64;
    let mut counts = vec![0usize; bins];
    for c in contacts {
        let g = if width > 0.0 {
            ((value(c) / width) as usize).min(bins - 1)
        } else {
            0
        };
        counts[g] += 1;
    }
    ForceFrequency {
        quantity,
        max,
        mean,
        width,
        counts,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_sum_and_max_goes_to_last_bin() {
        let cs: Vec<_> = (0..=40)
            .map(|k| ContactVector::new(1.0, 0.0, k as f64, 0.0, 1.0))
            .collect();
        let f = force_frequency(&cs, 40, ForceQuantity::Normal);
        assert_eq!(f.counts.iter().sum::<usize>(), 41);
        assert_eq!(f.counts[39], 2); // 39 and the maximum 40
        assert_eq!(f.counts[0], 1);
        assert_eq!(f.mean, 20.0);
        let g = force_frequency(
            &[ContactVector::new(1.0, 0.0, 3.0, 4.0, 1.0)],
            40,
            ForceQuantity::Magnitude,
        );
        assert_eq!(g.max, 5.0);
    }
}
