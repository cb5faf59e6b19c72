//! The deterministic test executor and campaign shared by the runner's integration tests.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::time::Duration;

use disco_runner::results::StageEvent;
use disco_runner::{Campaign, Executor, Extract, Histogram, JobError, JobSink, JobSpec, JobSummary};
use serde::{Deserialize, Serialize};

/// Evolves a xorshift state one step per cycle; extracts every `extract_every` cycles;
/// checkpoints when asked. μ = 0.99 blows up (fatal), μ = 0.98 fails transiently.
pub struct PrngExec {
    /// Sleep this long every 10 cycles (so tests can interrupt mid-job).
    pub nap: Duration,
}

#[derive(Serialize, Deserialize)]
pub struct St {
    pub cycle: u64,
    pub x: u64,
}

fn xorshift(mut x: u64) -> u64 {
    x ^= x << 13;
    x ^= x >> 7;
    x ^= x << 17;
    x
}

impl Executor for PrngExec {
    fn execute(&self, job: &JobSpec, resume: Option<Vec<u8>>, sink: &mut dyn JobSink) -> Result<JobSummary, JobError> {
        let total = job.stages[0].end.cycles.unwrap_or(100);
        let every = job.stages[0].extract_every.unwrap_or(10);
        if job.material.mu == 0.99 {
            return Err(JobError::Fatal("numerical blow-up: unbalanced force ratio 1e12 at cycle 3".into()));
        }
        if job.material.mu == 0.98 {
            return Err(JobError::Retryable("disk hiccup".into()));
        }
        let mut st = match resume {
            Some(b) => postcard::from_bytes::<St>(&b).map_err(|e| JobError::Fatal(e.to_string()))?,
            None => {
                sink.stage(StageEvent { index: 0, name: job.stages[0].name.clone(), start_cycle: 0, ..Default::default() });
                St { cycle: 0, x: job.seed.wrapping_mul(0x9e3779b97f4a7c15) ^ job.material.mu.to_bits() | 1 }
            }
        };
        let save = |st: &St| postcard::to_allocvec(st).unwrap();
        // The sample this mock "prepares" depends on the sample spec alone (the physics
        // executor's key, `JobSpec::sample_key`, also holds μ).
        let key = disco_runner::identity::hash_hex(&job.sample, 16);
        let _sample = sink.sample(&key, &mut |_| Ok(vec![1, 2, 3]))?;
        while st.cycle < total {
            if sink.should_stop() {
                sink.checkpoint(st.cycle, save(&st))?;
                return Err(JobError::Interrupted);
            }
            st.cycle += 1;
            st.x = xorshift(st.x);
            if st.cycle % every == 0 {
                let u = (st.x >> 11) as f64 / (1u64 << 53) as f64;
                let e = Extract {
                    cycle: st.cycle,
                    stage: 0,
                    eps_t: Some(st.cycle as f64 * 1e-5),
                    sigma_n: Some(-2.0e6 * (1.0 + 1e-3 * u)),
                    sigma_t: Some(u),
                    quasi_static: Some(u < 0.9),
                    ..Default::default()
                };
                let h = (0..4)
                    .map(|b| Histogram { bin: b, theta: b as f64, count: (st.x >> b) & 0xff, fn_mean: Some(u), ..Default::default() })
                    .collect();
                sink.extract(e, h);
            }
            sink.progress(st.cycle, total);
            if sink.wants_checkpoint(st.cycle) {
                sink.checkpoint(st.cycle, save(&st))?;
            }
            if st.cycle % 10 == 0 && !self.nap.is_zero() {
                std::thread::sleep(self.nap);
            }
        }
        sink.stage(StageEvent { index: 0, name: job.stages[0].name.clone(), start_cycle: 0, end_cycle: Some(total), end_reason: Some("cycles".into()) });
        Ok(JobSummary { phi_max_deg: Some(20.0 + job.material.mu * 10.0), phi_inf_deg: Some((st.x % 1000) as f64 / 100.0), ..Default::default() })
    }
}

pub fn campaign_src(mus: &str, cycles: u64) -> String {
    format!(
        r#"
[campaign]
name = "mech"
seed = 3
[sample]
distribution = "thesis-1000"
[extract]
every = 10
[load_paths.p]
stages = [{{ name = "run", end = {{ cycles = {cycles} }} }}]
[[matrix]]
load_path = "p"
mu = {mus}
"#
    )
}

pub fn write_campaign(dir: &Path, mus: &str, cycles: u64) -> (PathBuf, Campaign) {
    let p = dir.join("mech.toml");
    std::fs::write(&p, campaign_src(mus, cycles)).unwrap();
    let c = Campaign::load(&p, None).unwrap();
    (p, c)
}

