//! Histograms of contact vectors over orientation, 0..2π (docs/method.md §5; thesis: 36 intervals).

use crate::contact::ContactVector;
use crate::error::FabricError;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// The thesis's number of orientation intervals.
pub const DEFAULT_BINS: usize = 36;

/// One orientation interval `[theta − width/2, theta + width/2)`.
///
/// An **empty bin** (count 0) has no mean force or length: the means are `None` (JSON `null`),
/// and the bin is left out of the orientation averages F_N, F_T (3.30, 3.35) rather than counted
/// as a zero force, which would bias f_n0 low. It still counts (with M_g = 0) in the stress
/// from histograms (5.4), where it contributes nothing either way.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Bin {
    /// Centre direction of the interval (radians); the direction used for n, t of this bin.
    pub theta: f64,
    /// Number of contact vectors M_g in the interval.
    pub count: usize,
    /// Mean normal force f̄n (positive in compression).
    pub f_n: Option<f64>,
    /// Mean shear force f̄t (along +t).
    pub f_t: Option<f64>,
    /// Mean contact-vector length l̄.
    pub l: Option<f64>,
}

/// A histogram of contact vectors over 0..2π in equal intervals.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Histogram {
    /// Interval width 2π/N (radians).
    pub width: f64,
    /// Total number of contact vectors M_V.
    pub total: usize,
    pub bins: Vec<Bin>,
}

/// Most orientation intervals of a histogram: 2^20 intervals are 1.2 arc-seconds wide,
/// finer than any sample resolves, and with the analysis's per-interval tables take about
/// [`BYTES_PER_BIN`] × 2^20 ≈ 200 MB; more is refused before anything is allocated.
pub const MAX_BINS: usize = 1 << 20;
/// Bytes the analysis holds per interval (sums, the histogram's bin, the friction and
/// force tables), for the refusal's estimate.
pub const BYTES_PER_BIN: usize = 200;

/// Index of the interval holding direction `theta` ∈ [0, 2π) among `bins` equal intervals.
/// Interval g is [g·2π/N, (g+1)·2π/N); a θ that rounds up to N lands in the last one.
pub fn bin_index(theta: f64, bins: usize) -> usize {
    let g = (theta / (2.0 * PI / bins as f64)) as usize;
    g.min(bins - 1)
}

/// Histogram of `contacts` over `bins` equal intervals of 0..2π with per-interval count and mean
/// f_n, f_t, l.
pub fn histogram(contacts: &[ContactVector], bins: usize) -> Result<Histogram, FabricError> {
    if bins == 0 {
        return Err(FabricError::ZeroBins);
    }
    if bins > MAX_BINS {
        return Err(FabricError::TooManyBins { bins, max: MAX_BINS, bytes: bins.saturating_mul(BYTES_PER_BIN) });
    }
    let width = 2.0 * PI / bins as f64;
    let mut sums = vec![(0usize, 0.0, 0.0, 0.0); bins];
    for c in contacts {
        let s = &mut sums[bin_index(c.theta(), bins)];
        s.0 += 1;
        s.1 += c.f_n;
        s.2 += c.f_t;
        s.3 += c.l;
    }
    let bins = sums
        .into_iter()
        .enumerate()
        .map(|(g, (count, f_n, f_t, l))| {
            let mean = |sum: f64| (count > 0).then(|| sum / count as f64);
            Bin {
                theta: (g as f64 + 0.5) * width,
                count,
                f_n: mean(f_n),
                f_t: mean(f_t),
                l: mean(l),
            }
        })
        .collect();
    Ok(Histogram {
        width,
        total: contacts.len(),
        bins,
    })
}

impl Histogram {
    /// Estimate of the normal density E(θ) in bin g: M_g / (M_V · width), so that
    /// Σ E width = 1 as for the continuous E of (3.17).
    pub fn density(&self, g: usize) -> f64 {
        self.bins[g].count as f64 / (self.total as f64 * self.width)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bins_collect_means_and_leave_empty_bins_none() {
        let cs = [
            ContactVector::at_angle(0.05, 2.0, 1.0, 1.0),
            ContactVector::at_angle(0.10, 4.0, -1.0, 3.0),
            ContactVector::at_angle(PI + 0.05, 6.0, 0.0, 1.0),
        ];
        let h = histogram(&cs, 4).unwrap();
        assert_eq!(h.bins[0].count, 2);
        assert_eq!(h.bins[0].f_n, Some(3.0));
        assert_eq!(h.bins[0].f_t, Some(0.0));
        assert_eq!(h.bins[0].l, Some(2.0));
        assert_eq!(h.bins[1].count, 0);
        assert_eq!(h.bins[1].f_n, None);
        assert_eq!(h.bins[2].count, 1);
        assert!((h.bins[2].theta - 1.25 * PI).abs() < 1e-15);
        assert!((h.density(0) - 2.0 / (3.0 * PI / 2.0)).abs() < 1e-15);
        assert_eq!(histogram(&cs, 0), Err(FabricError::ZeroBins));
        assert!(matches!(histogram(&cs, 100_000_000_000), Err(FabricError::TooManyBins { .. })));
    }

    #[test]
    fn angle_just_below_two_pi_goes_to_last_bin() {
        assert_eq!(bin_index(2.0 * PI - 1e-16, 36), 35);
        assert_eq!(bin_index(0.0, 36), 0);
    }
}
