//! Stages that several jobs run alike, run once.
//!
//! Two jobs whose tests begin with the same stages, on the same sample with the same
//! settings, compute the same states and results bit for bit up to the end of those stages
//! (the engine is deterministic). Table 5.1 has three: 1011 repeats 1003, and 1017's first
//! stage is 1003's whole test. The campaign marks such jobs ([`JobSpec::shared_stages`]: k
//! stages); the first of them to get there runs the k stages, records what it sends through
//! its sink meanwhile ([`State::sent`]), and stores the record with its state at their end
//! under [`store_key`], in the prepared-sample store. The others send the record
//! through their own sinks (as the jobs they are) and go on from the state with their own
//! stages ([`disco_dem::apparatus::test::TestRun::continue_with`]). So a job's rows are the same whether it ran its
//! shared stages or took them, and it takes them only whole: a job interrupted within them
//! resumes its own run (its checkpoint holds the record), and the store's lock and the claim
//! order keep a second worker from running them too (`queue::claim`, `scheduler::sink`).

use serde::{Deserialize, Serialize};

use super::{State, fatal, next_stage, run_stages};
use crate::executor::{JobError, JobSink, Phase};
use crate::results::{Extract, Histogram, StageEvent};
use crate::snapshot::Snapshot;
use crate::spec::{JobSpec, SAMPLE_FORMAT};

/// Where the first `k` stages of `job` are stored (`samples.key`): its prefix key with the
/// formats of a prepared sample and of a checkpoint, whose state the stored stages hold.
pub(super) fn store_key(job: &JobSpec, k: usize) -> String {
    format!("stages-{}-v{SAMPLE_FORMAT}.{}", job.prefix_key(k), crate::checkpoint::VERSION)
}

/// One thing a job sent through its sink.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(super) enum Sent {
    Extract(Box<Extract>, Vec<Histogram>),
    /// A snapshot as the database stores it ([`Snapshot::encode`]).
    Snapshot { cycle: u64, stage: u32, data: Vec<u8> },
    Stage(StageEvent),
}

impl Sent {
    pub(super) fn send(self, sink: &mut dyn JobSink) -> Result<(), JobError> {
        match self {
            Sent::Extract(e, h) => sink.extract(*e, h),
            Sent::Snapshot { cycle, stage, data } => {
                sink.snapshot(Snapshot::decode(&data, cycle, stage).map_err(fatal)?);
            }
            Sent::Stage(ev) => sink.stage(ev),
        }
        Ok(())
    }
}

/// The stored shared stages: the state at their end and what was sent on the way.
#[derive(Deserialize)]
struct Stored {
    state: State,
    sent: Vec<Sent>,
}

/// [`Stored`] by reference, for writing.
#[derive(Serialize)]
struct StoredRef<'a> {
    state: &'a State,
    sent: &'a [Sent],
}

/// Before the job's loop: run its first `k` stages, shared with other jobs, and store them, or
/// take them from the store; then send the start of stage k, if the job has one. Returns the
/// cycles taken (0 when the job ran them). A job resumed past them, or within them without
/// their record, runs on as it is.
pub(super) fn run_or_take(
    job: &JobSpec,
    st: &mut State,
    sink: &mut dyn JobSink,
    bins: usize,
    k: usize,
    t0: std::time::Instant,
) -> Result<u64, JobError> {
    let before = st.run.stage < k && st.run.finished().is_none();
    let fresh = st.run.cycle() == st.load_start;
    if !before || !(fresh || st.sent.is_some()) {
        return Ok(0);
    }
    let c0 = st.run.cycle();
    let key = store_key(job, k);
    // What `disco status` shows while another worker of the process runs them and this one waits.
    sink.phase(Phase::Loading, &format!("1–{k}/{} shared with other jobs", st.run.stages.len()));
    let made = std::cell::Cell::new(false);
    let bytes = sink.sample(&key, &mut |sink| run_and_record(job, st, sink, bins, k, t0, &made))?;
    let mut taken = 0;
    if !made.get() {
        match postcard::from_bytes::<Stored>(&bytes) {
            Ok(stored) => {
                take(job, st, sink, k, stored)?;
                taken = st.run.cycle() - c0;
            }
            Err(e) => {
                sink.remake_sample(&key, &e.to_string(), &mut |sink| run_and_record(job, st, sink, bins, k, t0, &made))?;
            }
        }
    }
    if k < st.run.stages.len() && st.run.finished().is_none() {
        let next = next_stage(st, k);
        sink.stage(next);
    }
    Ok(taken)
}

/// Run the first `k` stages, recording what is sent, and return their stored form.
fn run_and_record(
    job: &JobSpec,
    st: &mut State,
    sink: &mut dyn JobSink,
    bins: usize,
    k: usize,
    t0: std::time::Instant,
    made: &std::cell::Cell<bool>,
) -> Result<Vec<u8>, JobError> {
    made.set(true);
    st.sent.get_or_insert_with(Vec::new);
    run_stages(job, st, sink, bins, Some(k), t0)?;
    let sent = st.sent.take().unwrap_or_default();
    tracing::info!(stages = k, sent = sent.len(), cycle = st.run.cycle(), "shared stages run: stored for the jobs that share them");
    postcard::to_stdvec(&StoredRef { state: st, sent: &sent }).map_err(fatal)
}

/// Send what another job sent in the shared stages, and go on from its state.
fn take(job: &JobSpec, st: &mut State, sink: &mut dyn JobSink, k: usize, stored: Stored) -> Result<(), JobError> {
    let Stored { state, sent } = stored;
    if state.load_start != st.load_start {
        return Err(fatal(format!(
            "the stored shared stages `{}` start at cycle {}, the job's sample at {}",
            store_key(job, k),
            state.load_start,
            st.load_start
        )));
    }
    sink.phase(Phase::Loading, &format!("1–{k}/{} taken from a job that ran them", st.run.stages.len()));
    let n = sent.len();
    for item in sent {
        item.send(sink)?;
    }
    let own = std::mem::take(&mut st.run.stages);
    *st = state;
    st.run.continue_with(own).map_err(fatal)?;
    st.cycles_total = super::expected_end(job, st.load_start).max(st.run.cycle());
    tracing::info!(stages = k, sent = n, cycle = st.run.cycle(), "shared stages taken from the store");
    Ok(())
}
