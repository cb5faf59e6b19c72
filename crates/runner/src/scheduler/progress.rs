//! Progress bars on stderr: one for the campaign (jobs finished), one per running job
//! (cycles, rate, ETA). Absent when progress is off (stderr not a terminal).

use indicatif::{MultiProgress, ProgressBar, ProgressStyle};

/// The campaign bar and the place per-job bars are added to.
pub(super) struct Bars {
    multi: MultiProgress,
    overall: ProgressBar,
}

impl Bars {
    /// A campaign bar of `total` jobs, `done` of them finished already.
    pub(super) fn new(total: u64, done: u64) -> Bars {
        let multi = MultiProgress::new();
        let overall = multi.add(ProgressBar::new(total));
        overall.set_style(
            ProgressStyle::with_template("{prefix:>10} [{bar:30}] {pos}/{len} jobs  {elapsed_precise} eta {eta}")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        overall.set_prefix("campaign");
        overall.set_position(done);
        Bars { multi, overall }
    }

    /// A bar for one running job.
    pub(super) fn job(&self, prefix: String, message: String) -> ProgressBar {
        let pb = self.multi.add(ProgressBar::new(1));
        pb.set_style(
            ProgressStyle::with_template("{prefix:>10} [{bar:30}] {pos}/{len} cycles {per_sec} eta {eta} {msg}")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        pb.set_prefix(prefix);
        pb.set_message(message);
        pb
    }

    /// One more job reached a final state.
    pub(super) fn job_finished(&self) {
        self.overall.inc(1);
    }

    pub(super) fn finish(&self) {
        self.overall.finish();
    }
}
