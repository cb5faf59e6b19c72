//! Per-job results from a job's extracts: the peak friction angle φ_max and the steady state.
//!
//! Macroscopic friction angle (5.5): sin φ = |σt/σn|.
//!
//! **Steady-state rule.** Over the extracts of the job's last stage, in order of deviatoric
//! strain εt, the steady state is the longest trailing window — from some extract to the last
//! one — that spans at least [`MIN_SPAN`] of εt and in which the least-squares trend of each
//! of the stress ratio |σt/σn|, γ, e, a and a_n, multiplied by the window's εt span, stays
//! under its tolerance ([`TOL_RATIO`], [`TOL_GAMMA`], [`TOL_E`], [`TOL_A`], [`TOL_A`]). These are "stopped changing under
//! continued shear" (docs/method.md §6) made measurable: the drift the trend predicts across the whole
//! window is small against the scatter seen in 1000-disc tests. The ∞ values (φ_∞, γ_∞, e_∞,
//! a_∞, a_n,∞, a_t,∞) are the window's means; the window's εt and cycle bounds are stored with
//! them. No qualifying window: the ∞ values are null (the test did not reach steady state).

use crate::results::{Extract, JobSummary};

/// Smallest εt span of a steady window.
pub const MIN_SPAN: f64 = 0.02;
/// Largest trend-predicted change across the window of the stress ratio |σt/σn|.
pub const TOL_RATIO: f64 = 0.02;
/// … of the coordination number.
pub const TOL_GAMMA: f64 = 0.05;
/// … of the void ratio.
pub const TOL_E: f64 = 0.005;
/// … of the anisotropy coefficients a and a_n.
pub const TOL_A: f64 = 0.02;

/// Friction angle in degrees from σt, σn (5.5); None when σn is not compressive.
pub fn phi_deg(sigma_t: f64, sigma_n: f64) -> Option<f64> {
    (sigma_n < 0.0 && sigma_t.is_finite()).then(|| (sigma_t.abs() / sigma_n.abs()).min(1.0).asin().to_degrees())
}

/// Least-squares slope of y against x.
fn slope(x: &[f64], y: &[f64]) -> f64 {
    let n = x.len() as f64;
    let (mx, my) = (x.iter().sum::<f64>() / n, y.iter().sum::<f64>() / n);
    let sxy: f64 = x.iter().zip(y).map(|(a, b)| (a - mx) * (b - my)).sum();
    let sxx: f64 = x.iter().map(|a| (a - mx) * (a - mx)).sum();
    if sxx > 0.0 { sxy / sxx } else { 0.0 }
}

fn mean(v: impl Iterator<Item = f64>) -> Option<f64> {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    (n > 0).then(|| s / n as f64)
}

/// φ_max and the steady state of a job from its extracts (in cycle order).
pub fn summarise(extracts: &[Extract]) -> JobSummary {
    let mut out = JobSummary {
        phi_max_deg: extracts
            .iter()
            .filter_map(|e| phi_deg(e.sigma_t?, e.sigma_n?))
            .fold(None, |m: Option<f64>, p| Some(m.map_or(p, |m| m.max(p)))),
        ..Default::default()
    };
    let Some(last_stage) = extracts.iter().map(|e| e.stage).max() else { return out };
    // Usable rows of the last stage: everything the rule looks at must be present.
    let rows: Vec<&Extract> = extracts
        .iter()
        .filter(|e| e.stage == last_stage)
        .filter(|e| {
            e.eps_t.is_some()
                && e.gamma.is_some()
                && e.void_ratio.is_some()
                && e.a.is_some()
                && e.a_n.is_some()
                && e.sigma_t.is_some()
                && e.sigma_n.is_some_and(|s| s < 0.0)
        })
        .collect();
    let n = rows.len();
    if n < 3 {
        return out;
    }
    let x: Vec<f64> = rows.iter().map(|e| e.eps_t.unwrap_or_default()).collect();
    let get = |f: fn(&Extract) -> Option<f64>| -> Vec<f64> { rows.iter().map(|e| f(e).unwrap_or_default()).collect() };
    let (g, v, a, an) = (get(|e| e.gamma), get(|e| e.void_ratio), get(|e| e.a), get(|e| e.a_n));
    let ratio = get(|e| Some((e.sigma_t? / e.sigma_n?).abs()));
    let x_end = x[n - 1];
    let steady = |s: usize| -> bool {
        let span = x_end - x[s];
        n - s >= 3
            && span >= MIN_SPAN
            && [(&ratio, TOL_RATIO), (&g, TOL_GAMMA), (&v, TOL_E), (&a, TOL_A), (&an, TOL_A)]
                .iter()
                .all(|(y, tol)| (slope(&x[s..], &y[s..]) * span).abs() < *tol)
    };
    // Longest trailing window: the earliest start that qualifies.
    let Some(s) = (0..n).find(|&s| steady(s)) else { return out };
    let w = &rows[s..];
    out.phi_inf_deg = mean(w.iter().filter_map(|e| phi_deg(e.sigma_t?, e.sigma_n?)));
    out.gamma_inf = mean(w.iter().filter_map(|e| e.gamma));
    out.e_inf = mean(w.iter().filter_map(|e| e.void_ratio));
    out.a_inf = mean(w.iter().filter_map(|e| e.a));
    out.a_n_inf = mean(w.iter().filter_map(|e| e.a_n));
    out.a_t_inf = mean(w.iter().filter_map(|e| e.a_t));
    out.eps_t_from = Some(x[s]);
    out.eps_t_to = Some(x_end);
    out.cycle_from = Some(w[0].cycle);
    out.cycle_to = Some(w[w.len() - 1].cycle);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A synthetic shear test: stress ratio rising to a peak of sin φ = 0.5 at εt = 0.03, then
    /// falling to a plateau of 0.4 beyond εt = 0.08, with fabric settling the same way.
    fn history() -> Vec<Extract> {
        (0..=75)
            .map(|k| {
                let eps = k as f64 * 0.002;
                let plateau = ((eps - 0.03) / 0.05).clamp(0.0, 1.0);
                let ratio = if eps < 0.03 { 0.5 * eps / 0.03 } else { 0.5 - 0.1 * plateau };
                let settle = (1.0 - (-(eps / 0.02)).exp()).min(1.0);
                Extract {
                    cycle: 1000 * k,
                    stage: 1,
                    eps_t: Some(eps),
                    sigma_n: Some(-2.0e6),
                    sigma_t: Some(ratio * 2.0e6),
                    gamma: Some(4.0 - 0.6 * settle),
                    void_ratio: Some(0.20 + 0.03 * settle),
                    a: Some(0.25 * settle),
                    a_n: Some(0.4 * settle),
                    a_t: Some(0.1),
                    ..Default::default()
                }
            })
            .collect()
    }

    #[test]
    fn peak_and_plateau_are_found() {
        let s = summarise(&history());
        assert!((s.phi_max_deg.unwrap() - 30.0).abs() < 1e-9);
        let inf = s.phi_inf_deg.expect("steady state reached");
        assert!((inf - 0.4f64.asin().to_degrees()).abs() < 0.3, "φ∞ {inf}");
        let from = s.eps_t_from.unwrap();
        assert!((0.06..=0.12).contains(&from), "steady from εt = {from} (plateau starts at 0.08)");
        assert_eq!(s.eps_t_to, Some(0.15));
        assert!((s.gamma_inf.unwrap() - 3.4).abs() < 0.01);
        assert_eq!(s.cycle_to, Some(75_000));
    }

    #[test]
    fn a_test_still_dilating_has_no_steady_state() {
        let mut h = history();
        for (k, e) in h.iter_mut().enumerate() {
            e.void_ratio = Some(0.2 + 0.001 * k as f64);
        }
        let s = summarise(&h);
        assert!(s.phi_max_deg.is_some());
        assert_eq!(s.phi_inf_deg, None);
        assert_eq!(s.eps_t_from, None);
    }

    #[test]
    fn tensile_mean_stress_gives_no_angle() {
        assert_eq!(phi_deg(1.0, 2.0), None);
        assert!((phi_deg(1.0, -2.0).unwrap() - 30.0).abs() < 1e-12);
    }
}
