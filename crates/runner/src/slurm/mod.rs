//! The Slurm backend: a campaign's jobs as `sbatch --array` tasks running `disco worker`.
//!
//! - [`config`]: the `[slurm]` table and flags → [`config::SlurmSettings`];
//! - [`script`]: the sbatch script (`--dry-run` prints it);
//! - [`cli`]: sbatch/squeue/sacct/scancel/scontrol and their output;
//! - [`backend`]: submit (reserve → run directory → sbatch → record), follow (ingest result
//!   segments, merge Slurm's view, release ended tasks), cancel.
//!
//! One writer still: workers never open the database. They write result segments into the
//! run directory (`crate::segment`, `crate::worker`); the process holding the database
//! (`disco run --backend slurm` while it waits, `disco status`, `disco daemon`) ingests them
//! exactly once (`crate::ingest`).

pub mod backend;
pub mod cli;
pub mod config;
pub mod script;
