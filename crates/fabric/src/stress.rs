//! Average stress from contact vectors (4.16, from 2.17) and from histograms alone (5.4).

use crate::contact::ContactVector;
use crate::histogram::Histogram;
use crate::tensor::{Tensor2, ZERO2, add, outer, scale};

/// σ_ij = (1/V) Σ f_i l_j over the contact vectors (4.16), tension positive, with
/// f = −f_n n + f_t t the force on the particle and l = l n its branch vector.
/// Not symmetrised: the antisymmetric part measures the out-of-balance moments.
pub fn contact_stress(contacts: &[ContactVector], volume: f64) -> Tensor2 {
    let sum = contacts
        .iter()
        .fold(ZERO2, |acc, c| add(&acc, &outer(c.force(), c.branch())));
    scale(&sum, 1.0 / volume)
}

/// Stress from the histogram alone (5.4):
/// σ_ij = (1/V) Σ_g (−f̄n n_i + f̄t t_i) l̄ n_j M_g, n and t at each bin's centre.
/// (The thesis writes +f̄n with its compressive-negative f̄n; f̄n here is positive in
/// compression, hence the minus.) Equals [`contact_stress`] to rounding when every contact of a
/// bin lies at the bin's centre direction and carries the bin's mean forces (its length may
/// vary, because Σ l = M_g l̄).
pub fn histogram_stress(hist: &Histogram, volume: f64) -> Tensor2 {
    let mut s = ZERO2;
    for bin in &hist.bins {
        let (Some(fnm), Some(ftm), Some(l)) = (bin.f_n, bin.f_t, bin.l) else {
            continue;
        };
        let (sn, cs) = bin.theta.sin_cos();
        let f = [-fnm * cs - ftm * sn, -fnm * sn + ftm * cs];
        s = add(&s, &scale(&outer(f, [cs, sn]), l * bin.count as f64));
    }
    scale(&s, 1.0 / volume)
}
