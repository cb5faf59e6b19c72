//! The speed/accuracy study's analysis (`disco tradeoff`): the finished jobs of a database
//! grouped into *cases* (load path, μ, kn·r, sample size) and, within a case, *variants*
//! (numerical settings, contact damping, relaxation); per variant the mean and the standard
//! deviation over samples (seeds) of every result, its cost, and its difference from the
//! case's reference variant, paired by sample.
//!
//! The reference of a case is the variant whose settings are the `reference` preset
//! ([`Numerics::preset`]) without contact damping or relaxation; the size effect is read off
//! the references of cases that differ only in N. A variant is named by the preset it equals,
//! else by the knobs in which it differs from `standard` (e.g. `alpha=0.03`), so the names
//! follow the presets when they are re-chosen. Results compared: φ_max and the steady-state
//! values of [`crate::summary`] (null for a job whose rule found no steady window), and the
//! same quantities averaged over a fixed late window of εt ([`LATE`] unless given) of the last stage, which
//! every job sheared that far has (`*_late`). Cost: disc-cycles of the loading (deterministic)
//! and its wall time from the job log (`loading finished … wall_s`), machine-dependent.

use std::collections::BTreeMap;
use std::path::Path;

use serde_json::Value;
use sqlx::{Row, SqlitePool};

use crate::numerics::Numerics;
use crate::spec::{Fidelity, JobSpec};
use crate::store::StoreError;
use crate::summary::phi_deg;
use crate::table::{Table, num};

/// The default late window of deviatoric strain the `*_late` values average over: the last
/// third of the study's 30%.
pub const LATE: (f64, f64) = (0.2, 0.3);

/// The results compared, in column order.
pub const QUANTITIES: [&str; 13] = [
    "phi_max", "phi_inf", "gamma_inf", "e_inf", "a_inf", "a_n_inf", "a_t_inf", "phi_late", "gamma_late", "e_late",
    "a_late", "a_n_late", "a_t_late",
];

/// One finished job of the study.
#[derive(Debug, Clone, PartialEq)]
pub struct Run {
    pub job: String,
    pub case: String,
    pub variant: String,
    pub reference: bool,
    pub seed: u64,
    /// In [`QUANTITIES`] order.
    pub values: Vec<Option<f64>>,
    /// Discs × cycles of the loading.
    pub disc_cycles: f64,
    pub wall_s: Option<f64>,
}

/// Case label of a job: load path, μ, stiffness and sample size.
fn case_of(s: &JobSpec) -> String {
    format!("{} mu={} kn_r={:e} N={}", s.load_path, s.material.mu, s.material.kn_r, discs_of(s))
}

/// Variant label and whether it is its case's reference.
pub fn variant_of(s: &JobSpec) -> (String, bool) {
    let n = s.numerics;
    let mut extra = Vec::new();
    if let Some(b) = s.material.beta.filter(|b| *b != 0.0) {
        extra.push(format!("beta={b:e}"));
    }
    if s.extract.relax {
        extra.push("relax".into());
    }
    let preset = [Fidelity::Reference, Fidelity::Standard, Fidelity::Draft].into_iter().find(|f| Numerics::preset(*f) == n);
    let base = match preset {
        Some(f) => f.as_str().to_string(),
        None => {
            let st = Numerics::preset(Fidelity::Standard);
            let mut d = Vec::new();
            if n.damping != st.damping {
                d.push(format!("damping={}", n.damping.as_str()));
            }
            let knobs = [
                ("alpha", n.alpha, st.alpha),
                ("dt_fraction", n.dt_fraction, st.dt_fraction),
                ("rate_factor", n.rate_factor, st.rate_factor),
                ("servo_gain", n.servo_gain, st.servo_gain),
            ];
            for (k, v, s0) in knobs {
                if v != s0 {
                    d.push(format!("{k}={v}"));
                }
            }
            if n.track_cycles != st.track_cycles {
                d.push(format!("track_cycles={}", n.track_cycles));
            }
            d.join(",")
        }
    };
    let reference = preset == Some(Fidelity::Reference) && extra.is_empty();
    let label = if extra.is_empty() { base } else { format!("{base} {}", extra.join(" ")) };
    (label, reference)
}

/// Loading wall time of a job from its log: the last `loading finished` line, scaled to the
/// whole loading when the finishing process resumed the job (its line counts its own cycles).
fn wall_from_log(log: &Path, loading_cycles: f64) -> Option<f64> {
    let text = std::fs::read_to_string(log).ok()?;
    let line = text.lines().rev().find(|l| l.contains("loading finished"))?;
    let field = |k: &str| -> Option<f64> {
        let i = line.find(k)? + k.len();
        line[i..].split_whitespace().next()?.parse().ok()
    };
    let (c, w) = (field("cycles=")?, field("wall_s=")?);
    (c > 0.0).then(|| w * loading_cycles / c)
}

/// Mean of the values of `f` over the last stage's extracts with εt in `window`.
fn late(rows: &[(u32, Vec<Option<f64>>)], window: (f64, f64), f: impl Fn(&[Option<f64>]) -> Option<f64>) -> Option<f64> {
    let last = rows.iter().map(|r| r.0).max()?;
    let v: Vec<f64> = rows
        .iter()
        .filter(|r| r.0 == last && r.1[0].is_some_and(|e| (window.0..=window.1).contains(&e)))
        .filter_map(|r| f(&r.1))
        .collect();
    (v.len() >= 2).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

/// The finished jobs of `campaign` (all when None), with their results and costs; the late
/// values over εt ∈ `window` (default [`LATE`]).
pub async fn runs(pool: &SqlitePool, campaign: Option<&str>, logs: &Path, window: (f64, f64)) -> Result<Vec<Run>, StoreError> {
    let scope = crate::query::scope(campaign);
    let sql = format!(
        "SELECT j.id, j.spec, j.cycle, s.phi_max_deg, s.phi_inf_deg, s.gamma_inf, s.e_inf, s.a_inf, s.a_n_inf,
                s.a_t_inf, (SELECT MIN(start_cycle) FROM stages g WHERE g.job = j.id) AS start,
                (SELECT MAX(end_cycle) FROM stages g WHERE g.job = j.id) AS end
         FROM jobs j JOIN job_summaries s ON s.job = j.id WHERE j.status = 'done'{scope} ORDER BY j.seq"
    );
    let mut q = sqlx::query(sqlx::AssertSqlSafe(sql));
    if let Some(c) = campaign {
        q = q.bind(c);
    }
    let mut out = Vec::new();
    for r in q.fetch_all(pool).await? {
        let id: String = r.try_get("id")?;
        let spec: JobSpec = match serde_json::from_str(&r.try_get::<String, _>("spec")?) {
            Ok(s) => s,
            // A job stored by a build whose spec had no numerical settings: not part of a study.
            Err(_) => continue,
        };
        let get = |c: &str| r.try_get::<Option<f64>, _>(c).ok().flatten();
        let ex = sqlx::query(
            "SELECT stage, eps_t, sigma_t, sigma_n, gamma, void_ratio, a, a_n, a_t FROM extracts WHERE job = ? ORDER BY cycle",
        )
        .bind(&id)
        .fetch_all(pool)
        .await?;
        let rows: Vec<(u32, Vec<Option<f64>>)> = ex
            .iter()
            .map(|e| {
                let v = ["eps_t", "sigma_t", "sigma_n", "gamma", "void_ratio", "a", "a_n", "a_t"]
                    .map(|c| e.try_get::<Option<f64>, _>(c).ok().flatten());
                (e.try_get::<i64, _>("stage").unwrap_or(0) as u32, v.to_vec())
            })
            .collect();
        let phi = |v: &[Option<f64>]| phi_deg(v[1]?, v[2]?);
        let values = vec![
            get("phi_max_deg"),
            get("phi_inf_deg"),
            get("gamma_inf"),
            get("e_inf"),
            get("a_inf"),
            get("a_n_inf"),
            get("a_t_inf"),
            late(&rows, window, phi),
            late(&rows, window, |v| v[3]),
            late(&rows, window, |v| v[4]),
            late(&rows, window, |v| v[5]),
            late(&rows, window, |v| v[6]),
            late(&rows, window, |v| v[7]),
        ];
        // The loading's cycles from its stages (the sample's age in world cycles at both ends);
        // `jobs.cycle` counts the phase's own cycles since issue 10.
        let start = r.try_get::<Option<i64>, _>("start")?.unwrap_or(0) as f64;
        let cycle = r.try_get::<Option<i64>, _>("end")?.map_or_else(|| r.try_get::<i64, _>("cycle").map(|c| c as f64 + start), |e| Ok(e as f64))?;
        let discs = discs_of(&spec) as f64;
        let loading = (cycle - start).max(0.0);
        let (variant, reference) = variant_of(&spec);
        out.push(Run {
            case: case_of(&spec),
            variant,
            reference,
            seed: spec.sample.seed,
            values,
            disc_cycles: discs * loading,
            wall_s: wall_from_log(&logs.join(format!("{id}.log")), loading),
            job: id,
        });
    }
    Ok(out)
}

/// Discs of a job's sample (the distribution's count unless the campaign scales it).
fn discs_of(s: &JobSpec) -> u64 {
    if let Some(d) = s.sample.discs {
        return d.into();
    }
    if let Some(r) = &s.sample.radii {
        return r.iter().map(|c| u64::from(c.n)).sum();
    }
    disco_dem::prep::sizes::named(&s.sample.source).map_or(0, |v| v.iter().map(|(_, n)| *n as u64).sum())
}

fn mean(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

/// Sample standard deviation (None below two values).
fn sd(v: &[f64]) -> Option<f64> {
    let m = mean(v)?;
    (v.len() >= 2).then(|| (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (v.len() - 1) as f64).sqrt())
}

/// Per (case, variant): samples, steady count, cost, and per quantity mean, sd, and the
/// paired difference from the case's reference with its standard error.
pub fn table(runs: &[Run]) -> Table {
    let mut groups: BTreeMap<(String, bool, String), Vec<&Run>> = BTreeMap::new();
    for r in runs {
        // Reference first within a case, then variants by name.
        groups.entry((r.case.clone(), !r.reference, r.variant.clone())).or_default().push(r);
    }
    let mut columns: Vec<String> =
        ["case", "variant", "reference", "n", "steady", "disc_cycles", "wall_s", "cost_ratio"].map(String::from).to_vec();
    for q in QUANTITIES {
        for s in ["", "_sd", "_delta", "_delta_se"] {
            columns.push(format!("{q}{s}"));
        }
    }
    let mut rows = Vec::new();
    for ((case, not_ref, variant), g) in &groups {
        let reference: Option<&Vec<&Run>> =
            groups.iter().find(|((c, nr, _), _)| c == case && !*nr).map(|(_, v)| v);
        let cost = mean(&g.iter().map(|r| r.disc_cycles).collect::<Vec<_>>());
        let walls: Vec<f64> = g.iter().filter_map(|r| r.wall_s).collect();
        let ref_cost = reference.and_then(|rv| mean(&rv.iter().map(|r| r.disc_cycles).collect::<Vec<_>>()));
        let steady = g.iter().filter(|r| r.values[1].is_some()).count();
        let mut row = vec![
            Value::String(case.clone()),
            Value::String(variant.clone()),
            Value::Bool(!not_ref),
            Value::from(g.len()),
            Value::from(steady),
            num(cost),
            num(mean(&walls)),
            num(cost.zip(ref_cost).map(|(c, r)| c / r)),
        ];
        for (k, _) in QUANTITIES.iter().enumerate() {
            let v: Vec<f64> = g.iter().filter_map(|r| r.values[k]).collect();
            let diffs: Vec<f64> = match reference {
                Some(rv) => g
                    .iter()
                    .filter_map(|r| {
                        let other = rv.iter().find(|o| o.seed == r.seed)?;
                        Some(r.values[k]? - other.values[k]?)
                    })
                    .collect(),
                None => Vec::new(),
            };
            row.push(num(mean(&v)));
            row.push(num(sd(&v)));
            row.push(num(mean(&diffs)));
            row.push(num(sd(&diffs).map(|s| s / (diffs.len() as f64).sqrt())));
        }
        rows.push(row);
    }
    Table { columns, rows }
}

/// The study table in Markdown for the docs: per case and variant, the cost and, for the
/// chosen quantities, `mean ± sd` over samples and the paired difference from the reference.
pub fn markdown(t: &Table, quantities: &[&str]) -> String {
    let col = |n: &str| t.columns.iter().position(|c| c == n);
    let f = |row: &[Value], n: &str| col(n).and_then(|i| row[i].as_f64());
    let mut out = String::from("| case | variant | n (steady) | disc-cycles | wall s | cost |");
    for q in quantities {
        out.push_str(&format!(" {q} | Δ{q} |"));
    }
    out.push_str("\n|---|---|---|---|---|---|");
    for _ in quantities {
        out.push_str("---|---|");
    }
    out.push('\n');
    let dec = |q: &str| if q.starts_with("phi") { 2 } else if q.starts_with("e_") { 4 } else { 3 };
    for row in &t.rows {
        let s = |n: &str| col(n).and_then(|i| row[i].as_str()).unwrap_or("").to_string();
        let n = col("n").and_then(|i| row[i].as_u64()).unwrap_or(0);
        let st = col("steady").and_then(|i| row[i].as_u64()).unwrap_or(0);
        out.push_str(&format!(
            "| {} | {} | {n} ({st}) | {} | {} | {} |",
            s("case"),
            s("variant"),
            f(row, "disc_cycles").map_or("".into(), |x| format!("{x:.2e}")),
            f(row, "wall_s").map_or("".into(), |x| format!("{x:.0}")),
            f(row, "cost_ratio").map_or("".into(), |x| format!("{x:.2}")),
        ));
        for q in quantities {
            let p = dec(q);
            let m = f(row, q).map_or("–".into(), |m| match f(row, &format!("{q}_sd")) {
                Some(sd) => format!("{m:.p$} ± {sd:.p$}"),
                None => format!("{m:.p$}"),
            });
            let d = f(row, &format!("{q}_delta")).map_or("".into(), |d| match f(row, &format!("{q}_delta_se")) {
                Some(se) => format!("{d:+.p$} ± {se:.p$}"),
                None => format!("{d:+.p$}"),
            });
            out.push_str(&format!(" {m} | {d} |"));
        }
        out.push('\n');
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(case: &str, variant: &str, reference: bool, seed: u64, phi: f64, cost: f64) -> Run {
        let mut values = vec![None; QUANTITIES.len()];
        values[1] = Some(phi);
        values[7] = Some(phi + 0.5);
        Run { job: format!("{variant}{seed}"), case: case.into(), variant: variant.into(), reference, seed, values, disc_cycles: cost, wall_s: None }
    }

    #[test]
    fn differences_are_paired_by_sample_against_the_case_s_reference() {
        let runs = vec![
            run("c", "reference", true, 1, 20.0, 8.0),
            run("c", "reference", true, 2, 22.0, 8.0),
            run("c", "standard", false, 1, 21.0, 1.0),
            run("c", "standard", false, 2, 23.5, 1.0),
            // A sample the reference lacks is in the mean but not in the paired difference.
            run("c", "standard", false, 3, 40.0, 1.0),
        ];
        let t = table(&runs);
        let col = |n: &str| t.columns.iter().position(|c| c == n).unwrap();
        assert_eq!(t.rows.len(), 2);
        assert_eq!(t.rows[0][col("variant")], "reference");
        let s = &t.rows[1];
        assert_eq!(s[col("n")], 3);
        assert!((s[col("cost_ratio")].as_f64().unwrap() - 0.125).abs() < 1e-12);
        // Paired: (21 − 20, 23.5 − 22) → mean 1.25, sd 0.3536, se 0.25.
        assert!((s[col("phi_inf_delta")].as_f64().unwrap() - 1.25).abs() < 1e-12);
        assert!((s[col("phi_inf_delta_se")].as_f64().unwrap() - 0.25).abs() < 1e-12);
        assert!((s[col("phi_inf")].as_f64().unwrap() - 84.5 / 3.0).abs() < 1e-12);
        let md = markdown(&t, &["phi_inf"]);
        assert!(md.contains("| c | standard | 3 (3) |") && md.contains("+1.25 ± 0.25"), "{md}");
    }
}
