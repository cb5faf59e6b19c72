//! What is known of a job's work before it runs, stored with the job when it is inserted
//! (migration 0008) for the claim order (`queue::claim`): an estimated cost, and the keys of
//! the prepared samples it needs.
//!
//! The cost orders claims (longest expected job first, so a campaign does not end with one
//! long job on one worker while the others idle), and its cycles are the total a running
//! job's progress counts towards (`disco status`): it is an estimate of the loading's
//! disc-cycles from the stages as written, scaled the way the executor scales cycle counts
//! (`execute.rs`): × (0.2 / dt_fraction) × cycles_scale / rate_factor. Preparation is left
//! out: it is shared by the jobs of a sample, and paid by whichever runs first.

use crate::spec::JobSpec;

/// Cycles assumed for a stage whose end is not a strain or a cycle count (a servo target,
/// a steady state).
const UNKNOWN_STAGE_CYCLES: f64 = 20_000.0;
/// Discs assumed when the size distribution does not resolve.
const DEFAULT_DISCS: usize = 1000;

/// A job's claim-order facts.
#[derive(Debug, Clone, PartialEq)]
pub struct JobPlan {
    /// Estimated disc-cycles of the loading (relative: only compared with other jobs').
    pub cost: f64,
    /// Prepared-sample keys the job takes, in the order it takes them.
    pub sample_keys: Vec<String>,
}

impl JobPlan {
    pub fn of(job: &JobSpec) -> JobPlan {
        JobPlan { cost: cost(job), sample_keys: crate::execute::sample_keys(job) }
    }

    /// `sample_keys` as stored (`jobs.sample_keys`, a JSON array).
    pub fn keys_json(&self) -> String {
        serde_json::Value::from(self.sample_keys.clone()).to_string()
    }
}

/// Estimated disc-cycles of `job`'s loading ([`loading_cycles`] × its discs).
fn cost(job: &JobSpec) -> f64 {
    let discs = crate::execute::disc_count(job).unwrap_or(DEFAULT_DISCS);
    loading_cycles(job) * discs as f64
}

/// Estimated cycles of `job`'s loading, as the executor will run them: per stage, the cycles
/// to its strain at the written rate (εt counted from the start of the loading, as the end
/// condition is), or its cycle count, capped by its `max_cycles`. Also the total that
/// progress reports (`disco status`) count towards.
pub fn loading_cycles(job: &JobSpec) -> f64 {
    let num = &job.numerics;
    let scale = crate::numerics::FRAC_RATES / num.dt_fraction.max(f64::MIN_POSITIVE) * job.cycles_scale
        / num.rate_factor.max(f64::MIN_POSITIVE);
    let mut eps_t = 0.0f64;
    let mut cycles = 0.0f64;
    for st in &job.stages {
        let r = st.strain_rate;
        // A normal direction left to a servo while the other is strained strains about as
        // much the other way (a dense assembly deforms near-isochorically): Table 5.1's
        // biaxial tests reach εt in half the cycles of its pure-shear ones (300 120 against
        // 601 250 at `standard`).
        let (s11, s22) = st.servo.map_or((false, false), |s| (s.s11.is_some(), s.s22.is_some()));
        let (mut e11, mut e22) = (r.e11, r.e22);
        if s11 && !s22 && e11 == 0.0 {
            e11 = -e22;
        } else if s22 && !s11 && e22 == 0.0 {
            e22 = -e11;
        }
        // Deviatoric strain per cycle (4.18).
        let per_cycle = ((e11 - e22).powi(2) + (2.0 * r.e12).powi(2)).sqrt();
        let e = &st.end;
        let by_strain = (per_cycle > 0.0)
            .then(|| {
                let to_total = e.eps_t.map(|x| (x - eps_t).max(0.0) / per_cycle);
                let by_stage = e.d_eps_t.map(|x| x / per_cycle);
                to_total.into_iter().chain(by_stage).reduce(f64::min)
            })
            .flatten();
        let conditional = e.steady_state || e.servo_reached;
        let n = by_strain
            .into_iter()
            .chain(e.cycles.map(|n| n as f64))
            .reduce(f64::min)
            // Only a cycle cap: the stage runs to it.
            .or(e.max_cycles.filter(|_| !conditional).map(|n| n as f64))
            .unwrap_or(UNKNOWN_STAGE_CYCLES);
        let n = e.max_cycles.map_or(n, |m| n.min(m as f64));
        eps_t += n * per_cycle;
        cycles += n;
    }
    cycles * scale
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table_5_1() -> Vec<JobSpec> {
        let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/table-5-1.toml");
        crate::Campaign::load(&p, None).unwrap().jobs
    }

    /// The estimate follows the cycles Table 5.1's jobs ran at `standard` (601 250 for pure
    /// shear to εt = 15%, 300 120 for biaxial compression; stiff discs × cycles_scale) and
    /// their disc counts.
    #[test]
    fn the_cost_follows_the_cycles_the_jobs_run() {
        let jobs = table_5_1();
        let cost = |t: &str| JobPlan::of(jobs.iter().find(|j| j.test.as_deref() == Some(t)).unwrap()).cost;
        let near = |a: f64, b: f64| (a / b - 1.0).abs() < 0.01;
        assert!(near(cost("1003"), 601_250.0 * 1000.0), "{}", cost("1003"));
        assert!(near(cost("1005"), 300_120.0 * 1000.0), "{}", cost("1005"));
        assert!(near(cost("1025"), 6.32 * cost("1005")));
        assert!(near(cost("1022"), 3.16 * cost("1015")));
        assert!(near(cost("501"), cost("1003") / 2.0));
        // εt ends count from the start of the loading: extend to 5%, unload, extend to 15%.
        assert!(near(cost("1018"), cost("1005") + 80_000.0 * 1000.0), "{}", cost("1018"));
    }
}
