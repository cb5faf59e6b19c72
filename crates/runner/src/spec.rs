//! The fully resolved description of one job.
//!
//! A [`JobSpec`] is what a campaign file expands to and what the database stores (as JSON in
//! `jobs.spec`), so a daemon can run a job long after the campaign file has changed or gone.
//! Every default has been applied except those the executor owns (fields left `Option`).

use std::collections::BTreeMap;
use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::numerics::Numerics;
use crate::summary::SteadyRule;

/// How much effort a job spends; the executor maps this to sample size / cycle budgets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Fidelity {
    Draft,
    #[default]
    Standard,
    Reference,
}

impl Fidelity {
    pub fn as_str(self) -> &'static str {
        match self {
            Fidelity::Draft => "draft",
            Fidelity::Standard => "standard",
            Fidelity::Reference => "reference",
        }
    }

    pub fn parse(s: &str) -> Option<Fidelity> {
        match s {
            "draft" => Some(Fidelity::Draft),
            "standard" => Some(Fidelity::Standard),
            "reference" => Some(Fidelity::Reference),
            _ => None,
        }
    }
}

/// One radius class of an inline size distribution.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RadiusClass {
    /// Disc radius (> 0).
    pub r: f64,
    /// Number of discs of this radius (> 0).
    pub n: u32,
}

/// Which sample a job starts from. Jobs whose `SampleSpec` (and material, see
/// [`JobSpec::sample_key`]) agree share one prepared sample in the `samples` table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SampleSpec {
    /// A distribution name (`thesis-1000`, `gap-graded-500`, …), a radii CSV path as written in
    /// the campaign, or `inline` when `radii` is given.
    pub source: String,
    /// `source` resolved against the campaign file's folder, absolute, when it names a file
    /// (provenance: the file's contents are in `radii`).
    pub path: Option<PathBuf>,
    /// The size distribution, inline (`[sample] radii = [{ r = .., n = .. }, ..]`) or as read
    /// from the file `source` when the campaign was loaded.
    pub radii: Option<Vec<RadiusClass>>,
    /// Number of discs, when overriding the distribution's own count.
    pub discs: Option<u32>,
    /// Confining stress of the prepared sample, Pa, tension-positive (so negative).
    pub sigma_n: f64,
    /// Anisotropy of the prepared sample, σ22/σ11 (1 = isotropic).
    pub k0: f64,
    /// Seed of sample generation.
    pub seed: u64,
    /// Friction the sample is compacted with (its last compaction stage). `None`: the job's μ,
    /// one sample per μ. Set: one dense sample, prepared once, sheared under each job's μ —
    /// the thesis's way (`[sample] policy = "shared"`).
    pub prep_mu: Option<f64>,
}

impl SampleSpec {
    /// The sample as job ids and sample keys hash it: as stored, except that a sample read
    /// from a file (`path` set, its radii inline) leaves out the file's name and path, so the
    /// same radii in two files, or one file reached by two paths, are one sample, and an
    /// edited file is another. Samples of a shipped distribution or inline radii hash as they
    /// always did.
    pub fn identity_value(&self) -> serde_json::Value {
        let mut v = serde_json::to_value(self).unwrap_or(serde_json::Value::Null);
        if self.path.is_some()
            && let serde_json::Value::Object(m) = &mut v
        {
            m.remove("path");
            m.insert("source".into(), "file".into());
        }
        v
    }
}

/// Disc and contact properties.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MaterialSpec {
    /// Interparticle friction coefficient μ (≥ 0).
    pub mu: f64,
    /// Normal contact stiffness times radius, kn·r (> 0).
    pub kn_r: f64,
    /// ks/kn.
    pub ks_over_kn: f64,
    /// Disc density; `None` = executor default.
    pub density: Option<f64>,
    /// Contact cohesion (tensile strength), 0 = cohesionless.
    pub cohesion: f64,
    /// Contact damping coefficient; `None` = executor default.
    pub beta: Option<f64>,
}

/// Measurement schedule defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExtractSpec {
    /// Cycles between extracts; `None` = executor default.
    pub every: Option<u64>,
    /// Relax (let the assembly settle) before each extract.
    pub relax: bool,
    /// Orientation bins of the contact histograms.
    pub bins: u32,
    /// Which extracts also store the configuration (discs and contact forces). Left out of the
    /// stored JSON when `none`, so jobs without snapshots keep the ids they always had.
    #[serde(default, skip_serializing_if = "Snapshots::is_none")]
    pub snapshots: Snapshots,
}

/// Configuration snapshots (`[extract] snapshots`): every form but `none` includes the
/// extract at the end of each stage. Stored in the `snapshots` table (`snapshot.rs`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Snapshots {
    /// No snapshots (`"none"`, the default).
    #[default]
    None,
    /// At each stage's last extract (`"stage_end"`).
    StageEnd,
    /// Every k-th extract of the job, counting from its first (`"all"` is 1, or an integer k).
    Every(u64),
    /// The first extract at or past each deviatoric strain εt (a list of numbers), and stage ends.
    EpsT(Vec<f64>),
}

impl Snapshots {
    pub fn is_none(&self) -> bool {
        *self == Snapshots::None
    }
}

/// Prescribed strain rate per cycle; `e12` means ε̇12 = ε̇21.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct StrainRate {
    pub e11: f64,
    pub e22: f64,
    pub e12: f64,
}

/// Servo stress targets (Pa, tension-positive), already resolved from `"sigma_n"` forms.
/// `mean` is σn = (σ11 + σ22)/2. Components not given are not servo-controlled.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct ServoSpec {
    pub s11: Option<f64>,
    pub s22: Option<f64>,
    pub s12: Option<f64>,
    pub mean: Option<f64>,
    /// Servo gain; `None` = executor default.
    pub gain: Option<f64>,
    /// Cycles over which targets are ramped from the current stress; `None` = executor default.
    pub ramp_cycles: Option<u64>,
}

/// When a stage ends: the first condition met ends it. At least one is always present.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct EndSpec {
    /// Total (job) deviatoric strain εt reached, in absolute value.
    pub eps_t: Option<f64>,
    /// Deviatoric strain increment within this stage reached, in absolute value.
    pub d_eps_t: Option<f64>,
    /// Number of cycles of this stage.
    pub cycles: Option<u64>,
    /// Steady state (constant stress ratio and volume) detected.
    pub steady_state: bool,
    /// The servo targets reached (e.g. an unload stage back to hydrostatic).
    pub servo_reached: bool,
    /// Hard cap on the stage's cycles (also an end condition on its own).
    pub max_cycles: Option<u64>,
}

/// One stage of a load path: a boundary-control setting plus an end condition.
///
/// Cycle counts (`end.cycles`, `end.max_cycles`, `servo.ramp_cycles`, `extract_every`) and
/// strain rates are stored as written: the executor applies [`JobSpec::cycles_scale`]
/// (stiff discs need √10 times more cycles for the same strain).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StageSpec {
    pub name: String,
    pub strain_rate: StrainRate,
    pub servo: Option<ServoSpec>,
    pub end: EndSpec,
    /// Cycles between extracts in this stage (stage value, else `[extract] every`).
    pub extract_every: Option<u64>,
    /// Relax before extracts (stage value, else `[extract] relax`).
    pub relax: bool,
    /// Friction override for this stage (e.g. μ = 0 for compaction).
    pub mu: Option<f64>,
    /// End the job (failed) if the assembly becomes dynamic in this stage.
    pub stop_if_dynamic: bool,
}

/// One job, fully resolved.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JobSpec {
    /// Stable identity: see [`JobSpec::identity`].
    pub id: String,
    /// Test label (Table 5.1's test number), part of identity.
    pub test: Option<String>,
    /// Free text, not part of identity.
    pub remarks: Option<String>,
    /// Seed of the job's own random streams.
    pub seed: u64,
    pub fidelity: Fidelity,
    pub sample: SampleSpec,
    pub material: MaterialSpec,
    /// Name of the load path the stages came from.
    pub load_path: String,
    pub stages: Vec<StageSpec>,
    pub extract: ExtractSpec,
    /// Multiplier on cycle counts (and divisor of strain rates), see [`StageSpec`].
    pub cycles_scale: f64,
    /// The numerical settings the job runs with: `fidelity`'s preset with any knob the
    /// campaign overrides ([`crate::numerics`]).
    pub numerics: Numerics,
    /// The steady-state rule the job's φ_∞ is judged by ([`crate::summary`]).
    pub steady: SteadyRule,
    /// The parameters the campaign set for this job (matrix and job rows), as given; for
    /// `check`/`export`. Not part of identity (their effect is in the fields above).
    pub params: BTreeMap<String, serde_json::Value>,
    /// How many of the job's first stages another job of its campaign runs too, with the same
    /// sample and settings ([`JobSpec::prefix_key`] equal): those stages are run once, by
    /// whichever job gets there first, and the other takes their results and state
    /// (`execute/shared.rs`). Set by the campaign, which knows all its jobs; not part of any
    /// identity, and left out of the stored JSON when `None`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shared_stages: Option<usize>,
}

/// Version of the prepared sample the executor stores: part of the sample key, so a database
/// made by an older build never hands a sample of another layout (or prepared under other
/// measures) to this one. 2: the servo measures (4.16) over V_in; frictionless compaction is
/// homothetic; one sample serves every fidelity; `Packing` gained `volume_in`, the report
/// `core_stress_ratio`. 3: the engine's stored pair forces are (Fn, Fs); the frictionless
/// stages are stored on their own (`frictionless-<hash>-v3`) and shared by samples that
/// differ only in μ or K0. 4: `World` records its damping form and reference field.
pub const SAMPLE_FORMAT: u32 = 4;

/// Length of a job id: hex digits of [`JobSpec::identity`].
pub const JOB_ID_LEN: usize = 12;

/// A job id is exactly [`JOB_ID_LEN`] lower-case hex digits. Ids read back from a database
/// become file names (checkpoint folders, logs) only after this check, so a crafted or
/// damaged database can never make the runner touch a path outside its side folder.
pub fn check_job_id(id: &str) -> Result<(), String> {
    if id.len() == JOB_ID_LEN && id.bytes().all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b)) {
        Ok(())
    } else {
        Err(format!("`{}` is not a job id ({JOB_ID_LEN} hex digits)", id.escape_debug()))
    }
}

impl JobSpec {
    /// Job id: 12 hex digits over the spec without `id`, `remarks` and `params` (documentation
    /// and provenance, not physics). `test` is included: Table 5.1 has tests (1003, 1011) with
    /// the same parameters that are distinct runs. The campaign name is not included: the same
    /// job in two campaigns is one job, run once.
    ///
    /// A sample read from a radii CSV counts by its contents (the radii, stored inline), not
    /// by the file's name or path ([`SampleSpec::identity_value`]).
    pub fn identity(&self) -> String {
        crate::identity::hash_hex(&self.identity_json(&[]), JOB_ID_LEN)
    }

    /// What decides the job's results: its identity without its labels (the test and the
    /// load path's name; the stages are in the spec). Two jobs with equal run keys give the
    /// same results bit for bit (the engine is deterministic), so a campaign that has them
    /// runs the same test twice ([`crate::Campaign::repeats`]).
    pub fn run_key(&self) -> String {
        crate::identity::hash_hex(&self.identity_json(&["test", "load_path"]), 16)
    }

    /// What decides the job's state and results at the end of its first `k` stages: its run
    /// key with only those stages, so two jobs whose tests begin with the same stages, on the
    /// same sample with the same settings, have the same prefix key up to there (the
    /// executor stores them under it: `execute/shared.rs`).
    pub fn prefix_key(&self, k: usize) -> String {
        let mut v = self.identity_json(&["test", "load_path"]);
        if let serde_json::Value::Object(m) = &mut v {
            m.insert("stages".into(), serde_json::to_value(&self.stages[..k.min(self.stages.len())]).unwrap_or_default());
        }
        format!("{}-{k}", crate::identity::hash_hex(&v, 16))
    }

    /// The spec as hashed: without `id`, `remarks`, `params`, `shared_stages` and the fields
    /// `also` names, the sample by its contents.
    fn identity_json(&self, also: &[&str]) -> serde_json::Value {
        let mut v = serde_json::to_value(self).unwrap_or(serde_json::Value::Null);
        if let serde_json::Value::Object(m) = &mut v {
            for k in ["id", "remarks", "params", "shared_stages"].iter().chain(also) {
                m.remove(*k);
            }
            m.insert("sample".into(), self.sample.identity_value());
        }
        v
    }

    /// The friction the job's sample is compacted with: the shared sample's, else the job's.
    pub fn prep_mu(&self) -> f64 {
        self.sample.prep_mu.unwrap_or(self.material.mu)
    }

    /// Key of the prepared sample this job starts from (`samples.key`): a hash of the sample
    /// spec and of the contact stiffness and density it is compacted with, then the friction
    /// it is compacted with ([`JobSpec::prep_mu`]) and [`SAMPLE_FORMAT`]:
    /// `<hash>-mu<μ>-v<format>`. That μ is part of the key because the last compaction stage
    /// (equilibrium with friction) runs at it, so samples for different μ differ. The
    /// numerical settings are not: every fidelity starts from the same sample (prepared at the
    /// standard step), so comparing fidelities measures the loading, not sample-to-sample
    /// scatter.
    pub fn sample_key(&self) -> String {
        let v = serde_json::json!({
            "sample": self.sample.identity_value(),
            "kn_r": self.material.kn_r,
            "ks_over_kn": self.material.ks_over_kn,
            "density": self.material.density,
        });
        format!("{}-mu{}-v{SAMPLE_FORMAT}", crate::identity::hash_hex(&v, 16), self.prep_mu())
    }
}
