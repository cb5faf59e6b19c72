//! Per-job results from a job's extracts: the peak friction angle φ_max and the steady state.
//! This module is the only owner of the steady-state rule; the executor's `steady_state` stop
//! calls [`summarise`] on the extracts so far.
//!
//! Macroscopic friction angle (5.5): sin φ = |σt/σn|.
//!
//! **Steady-state rule** ([`SteadyRule`]), over the extracts of the job's last stage in order
//! of deviatoric strain εt (4.18):
//!
//! 1. The window may start only past the stage's peak of sin φ and past `min_eps_t`, and it
//!    runs to the last extract; it must span at least `min_span` of εt and hold at least
//!    `min_extracts` extracts.
//! 2. In it, and in its leading part of one `min_span` (so a long window cannot absorb the tail
//!    of the softening at its start), each of sin φ, γ (DISC's count), e, a and a_n must be
//!    steady, three ways:
//!    the least-squares trend times the span (the drift the trend predicts across the window),
//!    the difference of the means of the window's second and first halves (a curve the trend
//!    misses), and the standard deviation (scatter too large to see a drift that size) are each
//!    within the quantity's tolerance.
//! 3. Of the windows that qualify, the longest (earliest start) is taken: the ∞ values (φ_∞,
//!    γ_∞, e_∞, a_∞, a_n,∞, a_t,∞) are its means, and φ_∞ comes with a standard error by batch
//!    means (the window cut into `batches` equal runs of extracts; successive extracts are
//!    correlated, so the plain σ/√n would be too small).
//!
//! When no window qualifies the ∞ values are null and [`JobSummary::steady_note`] says why (too
//! short past the peak, or which quantity drifts by how much in the longest window). So a stage
//! that ends on `steady_state` has sheared through a whole window past its peak.

use crate::results::{Extract, JobSummary};

/// The steady-state rule's settings (a campaign can set them per job: `[steady]`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SteadyRule {
    /// Smallest εt at which the window may start (the peak is excluded in any case).
    pub min_eps_t: f64,
    /// Smallest εt span of the window.
    pub min_span: f64,
    /// Fewest extracts in the window.
    pub min_extracts: usize,
    /// Largest allowed drift / half-difference / scatter of the stress ratio sin φ = |σt/σn|.
    pub tol_ratio: f64,
    /// … of the coordination number γ.
    pub tol_gamma: f64,
    /// … of the void ratio e.
    pub tol_e: f64,
    /// … of the anisotropy coefficients a and a_n.
    pub tol_a: f64,
    /// Batches for the standard error of φ_∞.
    pub batches: usize,
}

impl Default for SteadyRule {
    fn default() -> Self {
        SteadyRule {
            min_eps_t: 0.10,
            min_span: 0.10,
            min_extracts: 10,
            tol_ratio: 0.03,
            tol_gamma: 0.06,
            tol_e: 0.008,
            tol_a: 0.04,
            batches: 5,
        }
    }
}

impl SteadyRule {
    /// Check the settings; the error says which and why.
    pub fn validate(&self) -> Result<(), String> {
        let pos = |v: f64, what: &str| {
            if v > 0.0 && v.is_finite() { Ok(()) } else { Err(format!("steady-state {what} must be > 0, got {v}")) }
        };
        if !(self.min_eps_t >= 0.0 && self.min_eps_t.is_finite()) {
            return Err(format!("steady-state min_eps_t must be ≥ 0, got {}", self.min_eps_t));
        }
        pos(self.min_span, "min_span")?;
        pos(self.tol_ratio, "tol_ratio")?;
        pos(self.tol_gamma, "tol_gamma")?;
        pos(self.tol_e, "tol_e")?;
        pos(self.tol_a, "tol_a")?;
        if self.batches < 2 {
            return Err(format!("steady-state batches must be ≥ 2 (a standard error needs two), got {}", self.batches));
        }
        if self.min_extracts < self.batches.max(3) {
            return Err(format!(
                "steady-state min_extracts ({}) must be at least batches ({}) and 3",
                self.min_extracts, self.batches
            ));
        }
        Ok(())
    }
}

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

fn mean_of(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

fn sd_of(v: &[f64]) -> f64 {
    let m = mean_of(v);
    (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (v.len() as f64 - 1.0).max(1.0)).sqrt()
}

fn mean(v: impl Iterator<Item = f64>) -> Option<f64> {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    (n > 0).then(|| s / n as f64)
}

/// Standard error of the mean of `v` by `b` batch means (None for fewer values than batches).
pub fn batch_se(v: &[f64], b: usize) -> Option<f64> {
    let per = v.len() / b.max(1);
    if b < 2 || per == 0 {
        return None;
    }
    // The batches cover the last b·per values (any remainder at the window's start is left out).
    let skip = v.len() - b * per;
    let means: Vec<f64> = (0..b).map(|k| mean_of(&v[skip + k * per..skip + (k + 1) * per])).collect();
    Some(sd_of(&means) / (b as f64).sqrt())
}

/// How one quantity behaves over a window.
struct Check {
    name: &'static str,
    /// "" for the whole window, else which part of it.
    part: &'static str,
    drift: f64,
    halves: f64,
    scatter: f64,
    tol: f64,
}

impl Check {
    fn of(name: &'static str, x: &[f64], y: &[f64], tol: f64) -> Check {
        let span = x[x.len() - 1] - x[0];
        let h = y.len() / 2;
        Check {
            name,
            part: "",
            drift: slope(x, y) * span,
            halves: mean_of(&y[h..]) - mean_of(&y[..h]),
            scatter: sd_of(y),
            tol,
        }
    }

    /// How far past its tolerance the worst of the three measures is (≤ 1: steady).
    fn excess(&self) -> f64 {
        self.drift.abs().max(self.halves.abs()).max(self.scatter) / self.tol
    }

    fn describe(&self) -> String {
        format!(
            "{}{} drifts {:+.4} (trend) / {:+.4} (halves), scatter {:.4}, tolerance {}",
            self.name, self.part, self.drift, self.halves, self.scatter, self.tol
        )
    }
}

/// φ_max and the steady state of a job from its extracts (in cycle order).
pub fn summarise(extracts: &[Extract], rule: &SteadyRule) -> JobSummary {
    let phis = extracts.iter().filter_map(|e| Some((e.eps_t, phi_deg(e.sigma_t?, e.sigma_n?)?)));
    let peak = phis.fold(None, |m: Option<(Option<f64>, f64)>, (x, p)| match m {
        Some((_, q)) if q >= p => m,
        _ => Some((x, p)),
    });
    let mut out = JobSummary { phi_max_deg: peak.map(|p| p.1), ..Default::default() };
    let Some(last_stage) = extracts.iter().map(|e| e.stage).max() else {
        out.steady_note = Some("no extracts".into());
        return out;
    };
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
    if rows.len() < 3 {
        out.steady_note = Some(format!("only {} usable extracts in the last stage", rows.len()));
        return out;
    }
    let x: Vec<f64> = rows.iter().map(|e| e.eps_t.unwrap_or_default()).collect();
    let get = |f: fn(&Extract) -> Option<f64>| -> Vec<f64> { rows.iter().map(|e| f(e).unwrap_or_default()).collect() };
    let ratio = get(|e| Some((e.sigma_t? / e.sigma_n?).abs()));
    let (g, v, a, an) = (get(|e| e.gamma), get(|e| e.void_ratio), get(|e| e.a), get(|e| e.a_n));
    // The stage's own peak (its largest stress ratio); the window starts after it.
    let k_peak = (0..rows.len()).fold(0, |b, k| if ratio[k] > ratio[b] { k } else { b });
    out.eps_t_peak = Some(x[k_peak]);
    let first = (k_peak + 1..rows.len()).find(|&k| x[k] >= rule.min_eps_t);
    let n = rows.len();
    let x_end = x[n - 1];
    let Some(first) = first.filter(|&s| x_end - x[s] >= rule.min_span && n - s >= rule.min_extracts) else {
        let from = x[k_peak].max(rule.min_eps_t);
        out.steady_note = Some(format!(
            "too short: the stage ends at εt = {x_end:.4}, {:.4} past the peak (εt {:.4}) and min_eps_t {}; \
             the window needs εt span {} and {} extracts",
            (x_end - from).max(0.0),
            x[k_peak],
            rule.min_eps_t,
            rule.min_span,
            rule.min_extracts
        ));
        return out;
    };
    // The window from s, and its leading part of one min_span: a long window could otherwise
    // absorb the tail of the softening at its start (small in the trend, biasing the mean).
    let checks = |s: usize| -> Vec<Check> {
        let lead = (s..n).find(|&k| x[k] - x[s] >= rule.min_span).map_or(n, |k| k + 1);
        let mut c = Vec::new();
        for (e, part) in [(n, ""), (lead, " (leading part)")] {
            if part.is_empty() || e < n {
                let xs = &x[s..e];
                let named = |q: &'static str, y: &[f64], tol| Check { part, ..Check::of(q, xs, &y[s..e], tol) };
                c.push(named("sin φ", &ratio, rule.tol_ratio));
                c.push(named("γ", &g, rule.tol_gamma));
                c.push(named("e", &v, rule.tol_e));
                c.push(named("a", &a, rule.tol_a));
                c.push(named("a_n", &an, rule.tol_a));
            }
        }
        c
    };
    let candidates = (first..n).take_while(|&s| x_end - x[s] >= rule.min_span && n - s >= rule.min_extracts);
    let mut best_fail: Option<(f64, usize)> = None;
    let mut found = None;
    for s in candidates {
        let c = checks(s);
        let worst = c.iter().map(Check::excess).fold(0.0, f64::max);
        if worst <= 1.0 {
            found = Some(s);
            break;
        }
        if best_fail.is_none_or(|(w, _)| worst < w) {
            best_fail = Some((worst, s));
        }
    }
    let Some(s) = found else {
        // Report the candidate closest to steady.
        let s = best_fail.map_or(first, |b| b.1);
        let bad: Vec<String> = checks(s).iter().filter(|c| c.excess() > 1.0).map(Check::describe).collect();
        out.steady_note = Some(format!("not steady over εt {:.4}–{x_end:.4}: {}", x[s], bad.join("; ")));
        return out;
    };
    let w = &rows[s..];
    let phi: Vec<f64> = w.iter().filter_map(|e| phi_deg(e.sigma_t?, e.sigma_n?)).collect();
    out.phi_inf_deg = Some(mean_of(&phi));
    out.phi_inf_se_deg = batch_se(&phi, rule.batches);
    out.gamma_inf = mean(w.iter().filter_map(|e| e.gamma));
    out.gamma_inf_all = mean(w.iter().filter_map(|e| e.gamma_all));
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

    /// Deterministic noise in [−1, 1] (a fixed LCG, so tests are reproducible).
    fn noise(k: usize, salt: u64) -> f64 {
        let mut z = (k as u64).wrapping_mul(6364136223846793005).wrapping_add(salt.wrapping_mul(1442695040888963407));
        z ^= z >> 33;
        z = z.wrapping_mul(0xff51afd7ed558ccd);
        z ^= z >> 33;
        (z as f64 / u64::MAX as f64) * 2.0 - 1.0
    }

    /// A synthetic shear history every 0.002 of εt to `to`: sin φ from `ratio(εt)`, fabric and
    /// packing settling exponentially (scale 0.02), each with noise of amplitude `amp`
    /// (relative to the quantity's tolerance).
    fn history(to: f64, ratio: impl Fn(f64) -> f64, amp: f64) -> Vec<Extract> {
        let r = SteadyRule::default();
        let n = (to / 0.002).round() as usize;
        (0..=n)
            .map(|k| {
                let eps = k as f64 * 0.002;
                let settle = 1.0 - (-(eps / 0.02)).exp();
                let z = |salt, tol: f64| amp * tol * noise(k, salt);
                let gamma = 3.4 - 0.3 * settle + z(2, r.tol_gamma);
                Extract {
                    cycle: 1000 * k as u64,
                    stage: 1,
                    eps_t: Some(eps),
                    sigma_n: Some(-2.0e6),
                    sigma_t: Some((ratio(eps) + z(1, r.tol_ratio)) * 2.0e6),
                    gamma: Some(gamma),
                    gamma_all: Some(gamma - 0.2),
                    void_ratio: Some(0.20 + 0.03 * settle + z(3, r.tol_e)),
                    a: Some(0.25 * settle + z(4, r.tol_a)),
                    a_n: Some(0.4 * settle + z(5, r.tol_a)),
                    a_t: Some(0.1),
                    ..Default::default()
                }
            })
            .collect()
    }

    /// Peak sin φ = 0.5 at εt = 0.03, softening linearly to 0.4 at `soft_to`, then flat.
    fn peak_then_soften(soft_to: f64) -> impl Fn(f64) -> f64 {
        move |eps: f64| {
            if eps < 0.03 { 0.5 * eps / 0.03 } else { 0.5 - 0.1 * ((eps - 0.03) / (soft_to - 0.03)).min(1.0) }
        }
    }

    #[test]
    fn peak_then_soften_is_steady_only_after_the_softening_with_its_standard_error() {
        let rule = SteadyRule::default();
        let s = summarise(&history(0.40, peak_then_soften(0.16), 0.3), &rule);
        assert!((s.phi_max_deg.unwrap() - 30.0).abs() < 1.0, "φ_max {:?}", s.phi_max_deg);
        let inf = s.phi_inf_deg.expect("steady state reached");
        let from = s.eps_t_from.unwrap();
        // Softening (0.77 of sin φ per unit εt) ends at 0.16: the window may reach back into
        // it only as far as the drift tolerance allows, so φ∞ is biased by at most a fraction
        // of tol_ratio (0.03 ≈ 1.7°).
        assert!(from >= 0.12 && from > s.eps_t_peak.unwrap(), "window from {from}");
        assert!((inf - 0.4f64.asin().to_degrees()).abs() < 0.5, "φ∞ {inf} from {from}");
        assert_eq!(s.eps_t_to, Some(0.40));
        let se = s.phi_inf_se_deg.expect("standard error");
        assert!(se > 0.0 && se < 0.2, "se {se}");
        assert!((s.gamma_inf.unwrap() - 3.1).abs() < 0.01);
        assert!((s.gamma_inf_all.unwrap() - 2.9).abs() < 0.01);
        assert!(s.steady_note.is_none());
    }

    #[test]
    fn a_stop_right_after_the_peak_is_too_short_not_steady() {
        // The old rule accepted the first flat 2% after the peak; a stage ending at εt = 0.08
        // has not sheared through a 0.10 window past min_eps_t = 0.10.
        let s = summarise(&history(0.08, peak_then_soften(0.05), 0.1), &SteadyRule::default());
        assert_eq!(s.phi_inf_deg, None);
        let note = s.steady_note.unwrap();
        assert!(note.starts_with("too short"), "{note}");
    }

    #[test]
    fn a_slow_drift_under_the_noise_of_a_short_window_is_caught_over_a_long_one() {
        // sin φ falls 0.04 per 0.1 of εt for ever (the sweep's μ = 0.5 job, sheared on, fell
        // 0.045 from εt 10–20% to 20–30%): every window of the minimum span 0.10 drifts more
        // than the tolerance 0.03. (A drift below tol_ratio per min_span is, by design, below
        // the rule's resolution.)
        let drifting = |eps: f64| 0.45 - 0.4 * eps;
        let s = summarise(&history(0.40, drifting, 0.2), &SteadyRule::default());
        assert_eq!(s.phi_inf_deg, None, "window {:?}–{:?}", s.eps_t_from, s.eps_t_to);
        // … and the void ratio still dilating is named.
        let mut h = history(0.40, peak_then_soften(0.12), 0.2);
        for (k, e) in h.iter_mut().enumerate() {
            e.void_ratio = Some(0.2 + 0.0002 * k as f64);
        }
        let s = summarise(&h, &SteadyRule::default());
        let note = s.steady_note.unwrap();
        assert!(note.contains("not steady") && note.contains("e drifts"), "{note}");
    }

    #[test]
    fn scatter_larger_than_the_tolerance_is_not_called_steady() {
        // Flat on average, but sin φ jumps by ±2 tolerances: no drift of that size could be seen.
        let s = summarise(&history(0.40, |_| 0.4, 2.0), &SteadyRule::default());
        assert_eq!(s.phi_inf_deg, None);
        assert!(s.steady_note.unwrap().contains("scatter"));
    }

    #[test]
    fn a_late_peak_moves_the_window_past_it() {
        // μ = 0's peak at εt = 0.12: the window starts after it, not at min_eps_t = 0.10.
        let late = |eps: f64| if eps < 0.12 { 0.2 * eps / 0.12 } else { 0.18 };
        let s = summarise(&history(0.40, late, 0.2), &SteadyRule::default());
        assert!(s.eps_t_peak.unwrap() >= 0.11, "peak at {:?}", s.eps_t_peak);
        assert!(s.eps_t_from.unwrap() > s.eps_t_peak.unwrap());
    }

    #[test]
    fn the_rule_s_settings_are_checked() {
        assert!(SteadyRule::default().validate().is_ok());
        let e = SteadyRule { batches: 1, ..Default::default() }.validate().unwrap_err();
        assert!(e.contains("batches"), "{e}");
        let e = SteadyRule { min_span: 0.0, ..Default::default() }.validate().unwrap_err();
        assert!(e.contains("min_span"), "{e}");
        let e = SteadyRule { min_extracts: 3, ..Default::default() }.validate().unwrap_err();
        assert!(e.contains("min_extracts"), "{e}");
    }

    #[test]
    fn batch_means_standard_error_of_a_known_sequence() {
        // Batches of 2: means 1.5, 3.5, 5.5 → sd 2, se 2/√3.
        let se = batch_se(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0], 3).unwrap();
        assert!((se - 2.0 / 3f64.sqrt()).abs() < 1e-12);
        assert_eq!(batch_se(&[1.0], 3), None);
    }

    #[test]
    fn tensile_mean_stress_gives_no_angle() {
        assert_eq!(phi_deg(1.0, 2.0), None);
        assert!((phi_deg(1.0, -2.0).unwrap() - 30.0).abs() < 1e-12);
    }
}
