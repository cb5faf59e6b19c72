//! Benchmark samples: a dense thesis-like periodic patch (log-normal sizes, μ = 0.5, σn =
//! −2.0e6, coordination about 4), tiled when large so preparation stays in seconds.

use crate::engine::health::DemError;
use crate::prep::packing::{PackingSpec, dense_periodic, tile};
use crate::prep::sizes;
use crate::engine::world::World;

/// Patch size and tiling for about `n` discs: the smallest k with k² | n and n/k² ≤ 1000, so
/// n = 1e3, 1e4, 1e5 are met exactly (1000, 4×2500→16×625, 100×1000).
pub fn tiling(n: usize) -> (usize, usize) {
    let n = n.max(2);
    for k in 1..=((n as f64).sqrt() as usize) {
        if n.is_multiple_of(k * k) && n / (k * k) <= 1000 {
            return (n / (k * k), k);
        }
    }
    let k = ((n as f64 / 1000.0).sqrt().ceil() as usize).max(1);
    (n.div_ceil(k * k), k)
}

/// A dense periodic sample of about `n` discs (exactly `n` when [`tiling`] finds a square
/// divisor), deterministic for a seed.
pub fn dense_sample(n: usize, seed: u64) -> Result<World, DemError> {
    let (patch, k) = tiling(n);
    let thesis = sizes::named("thesis-1000").expect("shipped distribution parses");
    let mut spec = PackingSpec::thesis(0.5, seed);
    spec.sizes = sizes::scaled(&thesis, patch);
    let w = dense_periodic(&spec)?;
    Ok(if k > 1 { tile(&w, k, k) } else { w })
}

#[cfg(test)]
mod tests {
    #[test]
    fn tiling_meets_round_sizes_exactly() {
        assert_eq!(super::tiling(1000), (1000, 1));
        assert_eq!(super::tiling(10_000), (625, 4));
        assert_eq!(super::tiling(100_000), (1000, 10));
        let (p, k) = super::tiling(99_991);
        assert!(p * k * k >= 99_991 && p <= 1000);
    }
}
