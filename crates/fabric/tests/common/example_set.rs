//! The shipped example `data/fabric-example.csv`: 200 physical contacts (400 contact vectors)
//! built deterministically, without a random number generator, so anyone can regenerate it
//! (`cargo run -p disco-fabric --example fabric_example > data/fabric-example.csv`).
//!
//! Design: E(θ) with a = 0.4, θa = π/6, b = 0.1, θb = π/8; f̄n with f_n0 = 1000, a_n = 0.5,
//! θf = π/6; f̄t with a_t = 0.2, θt = π/6 + π/2 (coaxial in this crate's convention), a_w = 0;
//! l0 = 1. Orientations are the quantiles (k + ½)/200 of E on [0, π) (inverse sampling on a
//! regular grid), each with its partner at θ + π; forces and lengths get a deterministic
//! Weyl-sequence scatter (±25 % on f_n, ±0.1 f_n0 on f_t, ±20 % on l).

use std::f64::consts::PI;
use std::fmt::Write as _;

pub const PHYSICAL: usize = 200;
const A: f64 = 0.4;
const THETA_A: f64 = PI / 6.0;
const B: f64 = 0.1;
const THETA_B: f64 = PI / 8.0;
const F_N0: f64 = 1000.0;
const A_N: f64 = 0.5;
const A_T: f64 = 0.2;
const THETA_T: f64 = PI / 6.0 + PI / 2.0;

/// ∫_0^θ E dθ' · 2 (the CDF of E on [0, π), which holds half the probability).
fn cdf(th: f64) -> f64 {
    (th + 0.5 * A * ((2.0 * (th - THETA_A)).sin() + (2.0 * THETA_A).sin())
        + 0.25 * B * ((4.0 * (th - THETA_B)).sin() + (4.0 * THETA_B).sin()))
        / PI
}

/// Inverse of [`cdf`] by bisection (the CDF is increasing because E > 0).
fn quantile(p: f64) -> f64 {
    let (mut lo, mut hi) = (0.0, PI);
    for _ in 0..100 {
        let mid = 0.5 * (lo + hi);
        if cdf(mid) < p { lo = mid } else { hi = mid }
    }
    0.5 * (lo + hi)
}

/// Fractional part of k·α mapped to [−1, 1): an equidistributed, deterministic scatter.
fn weyl(k: usize, alpha: f64) -> f64 {
    2.0 * (k as f64 * alpha).fract() - 1.0
}

/// The CSV text of the example, values rounded for readability (normals to 6 decimals,
/// forces to 3, lengths to 4): the file is the data, and its analysis is pinned to these
/// rounded numbers.
pub fn csv_text() -> String {
    let mut s = String::from("nx,ny,fn,ft,l\n");
    for k in 0..PHYSICAL {
        let th = quantile((k as f64 + 0.5) / PHYSICAL as f64);
        let f_n = F_N0
            * (1.0 + A_N * (2.0 * (th - THETA_A)).cos())
            * (1.0 + 0.25 * weyl(k, 0.618_033_988_749_894_9));
        let f_t = F_N0 * (-A_T * (2.0 * (th - THETA_T)).sin())
            + 0.1 * F_N0 * weyl(k, std::f64::consts::SQRT_2);
        let l = 1.0 + 0.2 * weyl(k, 0.732_050_807_568_877_3);
        for dir in [th, th + PI] {
            let _ = writeln!(
                s,
                "{:.6},{:.6},{:.3},{:.3},{:.4}",
                dir.cos(),
                dir.sin(),
                f_n,
                f_t,
                l
            );
        }
    }
    s
}
