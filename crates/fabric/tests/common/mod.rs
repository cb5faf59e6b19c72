//! Synthetic contact sets drawn from known distributions, shared by the integration tests.
//! The forms are written out here independently of the crate's `Coefficients`, so a wrong form
//! in the crate cannot make data and analysis agree.
#![allow(dead_code)]

pub mod example_set;

use disco_fabric::ContactVector;
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;
use std::f64::consts::PI;

/// Known E(θ), f̄n(θ), f̄t(θ) and the scatter around them.
#[derive(Debug, Clone, Copy)]
pub struct Design {
    pub a: f64,
    pub theta_a: f64,
    pub b: f64,
    pub theta_b: f64,
    pub a_n: f64,
    pub theta_f: f64,
    pub a_t: f64,
    pub theta_t: f64,
    pub a_w: f64,
    pub f_n0: f64,
    pub l0: f64,
    /// f_n = f̄n (1 + fn_scatter·u), u uniform on [−1, 1].
    pub fn_scatter: f64,
    /// f_t = f̄t + ft_scatter·f_n0·u.
    pub ft_scatter: f64,
    /// l = l0 (1 + l_scatter·u).
    pub l_scatter: f64,
}

impl Design {
    pub fn general() -> Self {
        Design {
            a: 0.35,
            theta_a: 0.6,
            b: 0.12,
            theta_b: 1.1,
            a_n: 0.4,
            theta_f: 0.9,
            a_t: 0.25,
            theta_t: 2.3,
            a_w: 0.05,
            f_n0: 1000.0,
            l0: 1.0,
            fn_scatter: 0.3,
            ft_scatter: 0.2,
            l_scatter: 0.2,
        }
    }

    /// θa = θf = θ, θt = θ + π/2: the coaxial case of this crate's sign convention.
    pub fn coaxial(theta: f64) -> Self {
        Design {
            b: 0.0,
            theta_b: 0.0,
            a_w: 0.0,
            theta_a: theta,
            theta_f: theta,
            theta_t: theta + PI / 2.0,
            a: 0.3,
            a_n: 0.4,
            a_t: 0.2,
            ..Self::general()
        }
    }

    pub fn e(&self, th: f64) -> f64 {
        (1.0 + self.a * (2.0 * (th - self.theta_a)).cos()
            + self.b * (4.0 * (th - self.theta_b)).cos())
            / (2.0 * PI)
    }
    pub fn f_n(&self, th: f64) -> f64 {
        self.f_n0 * (1.0 + self.a_n * (2.0 * (th - self.theta_f)).cos())
    }
    pub fn f_t(&self, th: f64) -> f64 {
        self.f_n0 * (self.a_w - self.a_t * (2.0 * (th - self.theta_t)).sin())
    }

    /// `m` contact vectors (m/2 physical contacts, each as a θ, θ+π pair) drawn by rejection
    /// from E(θ), with forces and lengths scattered around the forms.
    pub fn sample(&self, m: usize, seed: u64) -> Vec<ContactVector> {
        let mut rng = Pcg64::seed_from_u64(seed);
        let e_max = (1.0 + self.a + self.b) / (2.0 * PI);
        let mut out = Vec::with_capacity(m);
        while out.len() < m {
            let th = rng.random_range(0.0..PI);
            if rng.random_range(0.0..e_max) > self.e(th) {
                continue;
            }
            let f_n = self.f_n(th) * (1.0 + self.fn_scatter * rng.random_range(-1.0..1.0));
            let f_t = self.f_t(th) + self.ft_scatter * self.f_n0 * rng.random_range(-1.0..1.0);
            let l = self.l0 * (1.0 + self.l_scatter * rng.random_range(-1.0..1.0));
            out.push(ContactVector::at_angle(th, f_n, f_t, l));
            out.push(ContactVector::at_angle(th + PI, f_n, f_t, l));
        }
        out.truncate(m);
        out
    }

    /// The population (M → ∞) bin means of f_n, f_t over `bins` intervals: the E-weighted
    /// averages ∫ f E dθ / ∫ E dθ over each interval, by a fine midpoint rule. The histogram
    /// method recovers the coefficients of *these*, which differ from the design by the bins'
    /// finite width (≈ 0.5 % for 36 bins).
    pub fn population_bins(&self, bins: usize) -> Vec<(f64, f64, f64)> {
        let w = 2.0 * PI / bins as f64;
        (0..bins)
            .map(|g| {
                let (mut se, mut sn, mut st) = (0.0, 0.0, 0.0);
                let k = 400;
                for q in 0..k {
                    let th = (g as f64 + (q as f64 + 0.5) / k as f64) * w;
                    let e = self.e(th);
                    se += e;
                    sn += e * self.f_n(th);
                    st += e * self.f_t(th);
                }
                ((g as f64 + 0.5) * w, sn / se, st / se)
            })
            .collect()
    }
}

/// Uniform random directions on the unit sphere (z uniform on [−1, 1], azimuth uniform), kept
/// where `accept(n)` holds with probability `density(n)/max`.
pub fn sample_sphere(
    m: usize,
    seed: u64,
    density: impl Fn([f64; 3]) -> f64,
    max: f64,
) -> Vec<ContactVector> {
    let mut rng = Pcg64::seed_from_u64(seed);
    let mut out = Vec::with_capacity(m);
    while out.len() < m {
        let z: f64 = rng.random_range(-1.0..1.0);
        let phi: f64 = rng.random_range(0.0..2.0 * PI);
        let r = (1.0 - z * z).sqrt();
        let n = [r * phi.cos(), r * phi.sin(), z];
        if rng.random_range(0.0..max) > density(n) {
            continue;
        }
        out.push(ContactVector {
            nz: Some(n[2]),
            ..ContactVector::new(n[0], n[1], 1.0, 0.0, 1.0)
        });
    }
    out
}

/// Root mean square.
pub fn rms(xs: &[f64]) -> f64 {
    (xs.iter().map(|x| x * x).sum::<f64>() / xs.len() as f64).sqrt()
}
