//! Campaign runner for disco (issues 3 and 5): campaign files → jobs, a durable SQLite job
//! queue with leases, a worker pool with checkpoint/restart, and result queries.
//!
//! Layout, one idea per module:
//! - [`campaign`]: TOML campaign files, validation with `file:line:col`, expansion into jobs;
//! - [`spec`]: the fully resolved [`spec::JobSpec`] stored with each job; [`numerics`]: its
//!   numerical knobs, their presets (the fidelities) and stable ranges;
//! - [`summary`]: φ_max and the steady-state rule (its only owner);
//! - [`identity`]: stable job ids (canonical JSON + FNV-1a);
//! - [`results`]: rows the executor produces ([`results::Extract`], histograms, summary);
//! - [`executor`]: the [`executor::Executor`] / [`executor::JobSink`] contract;
//! - [`store`]: the database (one writer task with a typed method per request, read-only
//!   pool; writes fenced by lease); [`queue`]: job states ([`queue::JobStatus`]), leases and
//!   every SQL statement on `jobs`; [`dbfile`]: what `--db` may be, schema versions,
//!   read-only opening, one-file finish and backups;
//! - [`plan`]: what is known of a job's work before it runs (the claim order's cost and
//!   sample keys);
//! - [`checkpoint`]: atomic checksummed checkpoint files; [`fsguard`]: no network filesystems;
//! - [`owner`]: a process working on a database — its lock file (liveness) and health record;
//! - [`scheduler`]: worker pool, leases, signals, progress bars, job logs, the sink (one file
//!   each); [`query`]: status/results/export;
//! - [`snapshot`]: configuration snapshots (discs and contact forces) at chosen extracts;
//! - [`table`]: json/csv/aligned output; [`tradeoff`]: the speed/accuracy study's analysis;
//! - cluster runs (issue 11): [`rundir`] (the shared run directory), [`segment`] (result
//!   files a worker writes instead of the database), [`worker`] (`disco worker`), [`ingest`]
//!   (segments → database, exactly once), [`slurm`] (sbatch scripts, Slurm's CLI, submit and
//!   follow); [`atomic_file`]: whole-file atomic writes and checksummed framing.

pub mod atomic_file;
pub mod campaign;
pub mod checkpoint;
pub mod dbfile;
pub mod execute;
pub mod executor;
pub mod fsguard;
pub mod identity;
pub mod ingest;
pub mod numerics;
pub mod owner;
pub mod plan;
pub mod query;
pub mod queue;
pub mod results;
pub mod rundir;
pub mod scheduler;
pub mod segment;
pub mod slurm;
pub mod snapshot;
pub mod spec;
pub mod store;
pub mod summary;
pub mod table;
pub mod tradeoff;
pub mod worker;

pub use campaign::{Campaign, CampaignError};
pub use execute::PhysicsExecutor;
pub use executor::{CheckError, Executor, JobError, JobSink, Phase};
pub use results::{Extract, Histogram, JobSummary, StageEvent};
pub use queue::JobStatus;
pub use snapshot::Snapshot;
pub use spec::{EndSpec, ExtractSpec, Fidelity, JobSpec, MaterialSpec, SampleSpec, ServoSpec, Snapshots, StageSpec, StrainRate};
pub use store::Store;
