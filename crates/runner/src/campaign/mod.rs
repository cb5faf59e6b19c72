//! Campaign files: TOML → validated, expanded, fully resolved [`JobSpec`]s.
//!
//! Parsing is two-layered. Stages are typed serde structs with `deny_unknown_fields`, so toml
//! reports unknown keys and wrong types with their spans. Job parameters (the defaults tables
//! `[campaign]`, `[sample]`, `[material]`, `[extract]`, `[numerics]`, `[steady]`, the `[[matrix]]` lists and the `[[job]]`
//! rows) share one flat namespace (`params::PARAMS`) and are kept as `Spanned<toml::Value>` so every
//! semantic error (μ < 0, unknown load path, unequal zip lengths…) points at the value that
//! caused it. Every error renders as `file:line:col: message`. Nothing here touches a database,
//! so an invalid file can never write anything. The syntax is documented in the crate README.
//!
//! Layout: `raw` (the serde layer), `params` (the parameter namespace, its checks and
//! defaults), `matrix` (expansion into one row per job), `stages` (load paths), `sample`
//! (distribution names and radii CSVs), `job` (a row resolved into a [`JobSpec`]), `error`
//! (located errors). What only the executor knows (time steps, the stability ranges of
//! `disco_dem::engine::stability`) is checked by [`Campaign::check_with`], located the same
//! way.

mod error;
mod job;
mod matrix;
mod params;
mod raw;
mod sample;
mod stages;

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

pub use error::CampaignError;
use error::Ctx;
use params::{
    EXTRACT_KEYS, MATERIAL_KEYS, NUMERICS_KEYS, Params, SAMPLE_KEYS, STEADY_KEYS, defaults, defaults_table, parse_radii, put,
};
use raw::RawFile;

use crate::executor::Executor;
use crate::spec::{Fidelity, JobSpec};
use crate::table::Table;

/// Set each job's [`JobSpec::shared_stages`]: the most first stages it has in common with
/// another job of the campaign (equal [`JobSpec::prefix_key`]), kept only where another job
/// shares that many too, because the stages are stored at that one stage end. (Of jobs with
/// stages [a, b], [a, b, c] and [a, d], the first two share two stages and the third runs
/// alone.)
fn share_stages(jobs: &mut [JobSpec]) {
    let keys: Vec<Vec<String>> = jobs.iter().map(|j| (1..=j.stages.len()).map(|k| j.prefix_key(k)).collect()).collect();
    let mut count = std::collections::HashMap::<&str, usize>::new();
    for k in keys.iter().flatten() {
        *count.entry(k.as_str()).or_default() += 1;
    }
    let deepest: Vec<Option<&str>> = keys.iter().map(|ks| ks.iter().rfind(|k| count[k.as_str()] > 1).map(|k| k.as_str())).collect();
    for (k, j) in jobs.iter_mut().enumerate() {
        let Some(key) = deepest[k] else { continue };
        if deepest.iter().enumerate().any(|(o, d)| o != k && *d == Some(key)) {
            j.shared_stages = keys[k].iter().position(|x| x == key).map(|i| i + 1);
        }
    }
}

/// A parsed, expanded campaign.
#[derive(Debug, Clone)]
pub struct Campaign {
    pub name: String,
    pub description: Option<String>,
    /// Path of the campaign file as given.
    pub path: PathBuf,
    /// The file's text, stored with the campaign for provenance.
    pub source: String,
    /// Expanded jobs, in file order (matrices first-to-last, then `[[job]]` rows), duplicates
    /// (same id) removed keeping the first.
    pub jobs: Vec<JobSpec>,
    /// The `[slurm]` table (resources of the tasks, run directory), if any; not part of any
    /// job's identity.
    pub slurm: Option<crate::slurm::config::SlurmTable>,
    /// Where each job's values were written (parallel to `jobs`).
    sites: Vec<job::JobSites>,
}

impl Campaign {
    /// Read, validate and expand a campaign file. `fidelity` overrides every job's fidelity
    /// (and so changes their ids: fidelity changes results).
    pub fn load(path: &Path, fidelity: Option<Fidelity>) -> Result<Campaign, CampaignError> {
        let src =
            std::fs::read_to_string(path).map_err(|e| CampaignError::Io(path.to_path_buf(), e))?;
        Campaign::parse(&src, path, fidelity)
    }

    /// As [`Campaign::load`], from text; `path` names the file in errors and anchors relative
    /// sample paths.
    pub fn parse(src: &str, path: &Path, fidelity: Option<Fidelity>) -> Result<Campaign, CampaignError> {
        let ctx = Ctx { file: path.display().to_string(), src };
        let raw: RawFile = toml::from_str(src).map_err(|e| ctx.err(e.span(), e.message().trim()))?;
        let base_dir = sample::base_dir(path);

        // Defaults.
        let mut base = Params::new();
        let c = &raw.campaign;
        if let Some(v) = &c.seed {
            put(&ctx, &mut base, "seed", v)?;
        }
        if let Some(v) = &c.fidelity {
            put(&ctx, &mut base, "fidelity", v)?;
        }
        defaults_table(&ctx, &mut base, "sample", SAMPLE_KEYS, &raw.sample, &["radii"])?;
        defaults_table(&ctx, &mut base, "material", MATERIAL_KEYS, &raw.material, &[])?;
        defaults_table(&ctx, &mut base, "extract", EXTRACT_KEYS, &raw.extract, &[])?;
        defaults_table(&ctx, &mut base, "numerics", NUMERICS_KEYS, &raw.numerics, &[])?;
        defaults_table(&ctx, &mut base, "steady", STEADY_KEYS, &raw.steady, &[])?;
        let radii = raw.sample.get("radii").map(|v| parse_radii(&ctx, v)).transpose()?;
        if let Some(t) = &raw.slurm {
            crate::slurm::config::validate(t).map_err(|(span, msg)| ctx.err(span, format!("[slurm]: {msg}")))?;
        }

        // Check every load path once, independent of jobs (unknown `use`, missing end…).
        // Stage values are resolved per job (servo targets depend on σn), but a path no job
        // uses is still checked, with the default σn/K0.
        let dflt_extract = params::default_extract();
        for name in raw.load_paths.keys() {
            for s in stages::flatten_stages(&ctx, &raw.load_paths, name, 0)? {
                stages::resolve_stage(&ctx, s, &dflt_extract, defaults::SIGMA_N, defaults::K0)?;
            }
        }

        // Expand: one Params override list per job, with the span of the row for errors.
        let rows = matrix::job_rows(&ctx, &raw)?;

        let mut jobs = Vec::new();
        let mut sites = Vec::new();
        let mut ids = BTreeSet::new();
        let mut files = sample::FileCache::new();
        for (over, span) in rows {
            let (spec, site) =
                job::build_job(&ctx, &raw, &base, &over, span, radii.as_ref(), &base_dir, &mut files, fidelity)?;
            if ids.insert(spec.id.clone()) {
                jobs.push(spec);
                sites.push(site);
            }
        }
        share_stages(&mut jobs);
        Ok(Campaign {
            name: raw.campaign.name.into_inner(),
            description: raw.campaign.description,
            path: path.to_path_buf(),
            source: src.to_string(),
            jobs,
            slurm: raw.slurm,
            sites,
        })
    }

    /// Every job checked by `executor` ([`Executor::check`]: what only running code knows,
    /// such as the stability ranges at the job's time step), its refusal located at the value
    /// that caused it: the stage key or the parameter (in the job's row or a defaults table),
    /// else the job's row. `disco check`, `run` and `submit` call it after [`Campaign::load`].
    pub fn check_with(&self, executor: &dyn Executor) -> Result<(), CampaignError> {
        let ctx = Ctx { file: self.path.display().to_string(), src: &self.source };
        for (job, site) in self.jobs.iter().zip(&self.sites) {
            let Err(e) = executor.check(job) else { continue };
            let param = |name: &str| site.params.get(name).cloned();
            let span = match (e.stage, e.setting) {
                (Some(k), Some(key)) => site.stages.get(k).and_then(|s| s.keys.get(key).cloned().or(Some(s.whole.clone()))),
                (Some(k), None) => site.stages.get(k).map(|s| s.whole.clone()),
                (None, Some(key)) => param(key).or_else(|| if key == "radii" { param("sample") } else { None }),
                (None, None) => None,
            };
            let at_row = span.is_none();
            let span = span.unwrap_or_else(|| site.row.clone());
            let what = e.setting.map(|k| format!("`{k}`: ")).unwrap_or_default();
            let stage = e.stage.and_then(|k| job.stages.get(k)).map(|s| format!(", stage `{}`", s.name)).unwrap_or_default();
            let test = job.test.as_ref().map(|t| format!(" (test {t})")).unwrap_or_default();
            let whose = if at_row { String::new() } else { format!(" [job {}{test}{stage}, row at line {}]", job.id, ctx.line(site.row.start)) };
            return Err(ctx.err(Some(span), format!("{what}{}{whose}", e.reason)));
        }
        Ok(())
    }

    /// Jobs that repeat an earlier job of the campaign: (earlier, later) indices into `jobs`
    /// of jobs that differ only in their labels ([`JobSpec::run_key`]), so the later one will
    /// give the earlier one's results bit for bit. Table 5.1's 1003 and 1011 are such a pair
    /// when they share a sample seed.
    pub fn repeats(&self) -> Vec<(usize, usize)> {
        let mut first = std::collections::HashMap::new();
        let mut out = Vec::new();
        for (k, j) in self.jobs.iter().enumerate() {
            let a = *first.entry(j.run_key()).or_insert(k);
            if a != k {
                out.push((a, k));
            }
        }
        out
    }

    /// One line per [`Campaign::repeats`] pair, then one per group of jobs that share their
    /// first stages ([`JobSpec::shared_stages`]) without repeating each other, for the
    /// commands to print.
    pub fn repeat_notes(&self) -> Vec<String> {
        let name = |j: &JobSpec| match &j.test {
            Some(t) => format!("test {t} (job {})", j.id),
            None => format!("job {}", j.id),
        };
        let repeats = self.repeats();
        let mut notes: Vec<String> = repeats
            .iter()
            .map(|&(a, b)| {
                format!(
                    "{} has the sample and settings of {}: it repeats its results bit for bit (the engine is deterministic), \
                     so it is run once and the results are copied; give it its own `sample_seed` for another realization",
                    name(&self.jobs[b]),
                    name(&self.jobs[a])
                )
            })
            .collect();
        let mut groups: Vec<(String, Vec<usize>)> = Vec::new();
        for (k, j) in self.jobs.iter().enumerate() {
            let Some(n) = j.shared_stages else { continue };
            if repeats.iter().any(|&(_, b)| b == k) {
                continue;
            }
            let key = j.prefix_key(n);
            match groups.iter_mut().find(|g| g.0 == key) {
                Some(g) => g.1.push(k),
                None => groups.push((key, vec![k])),
            }
        }
        for (_, members) in groups.into_iter().filter(|(_, m)| m.len() > 1) {
            let n = self.jobs[members[0]].shared_stages.unwrap_or(0);
            let stages: Vec<String> = self.jobs[members[0]].stages[..n].iter().map(|s| format!("`{}`", s.name)).collect();
            let who: Vec<String> = members.iter().map(|&k| name(&self.jobs[k])).collect();
            notes.push(format!(
                "{} begin with the same {} ({}) on the same sample with the same settings: {} run once and the results copied",
                who.join(", "),
                if n == 1 { "stage" } else { "stages" },
                stages.join(", "),
                if n == 1 { "it is" } else { "they are" },
            ));
        }
        notes
    }

    /// `disco check` rows: `job`, `test`, `load_path`, `mu`, `kn_r`, then every other
    /// parameter that any job of the campaign sets, alphabetically.
    pub fn check_table(&self) -> Table {
        let fixed = ["job", "test", "load_path", "mu", "kn_r"];
        let mut extra = BTreeSet::new();
        for j in &self.jobs {
            for k in j.params.keys() {
                if !fixed.contains(&k.as_str()) && k != "remarks" {
                    extra.insert(k.clone());
                }
            }
        }
        let mut cols: Vec<String> = fixed.iter().map(|s| s.to_string()).collect();
        cols.extend(extra.iter().cloned());
        let rows = self
            .jobs
            .iter()
            .map(|j| {
                let mut r = vec![
                    j.id.clone().into(),
                    j.test.clone().map(Into::into).unwrap_or(serde_json::Value::Null),
                    j.load_path.clone().into(),
                    j.material.mu.into(),
                    j.material.kn_r.into(),
                ];
                for k in &extra {
                    r.push(j.params.get(k).cloned().unwrap_or(serde_json::Value::Null));
                }
                r
            })
            .collect();
        Table { columns: cols, rows }
    }
}
