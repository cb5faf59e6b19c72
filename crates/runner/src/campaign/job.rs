//! One job: the campaign's defaults, overridden by its row, resolved into a [`JobSpec`].

use std::collections::BTreeMap;
use std::path::Path;

use toml::Value;

use super::error::{CampaignError, Ctx, Span};
use super::params::{Params, defaults, snapshots_of};
use super::raw::RawFile;
use super::sample::{FileCache, check_named, is_file, read_file};
use super::stages::{StageSites, flatten_stages, resolve_stage};
use crate::spec::{ExtractSpec, Fidelity, JobSpec, MaterialSpec, RadiusClass, SampleSpec};

fn toml_to_json(v: &Value) -> serde_json::Value {
    serde_json::to_value(v).unwrap_or(serde_json::Value::Null)
}

/// Where the values of one job were written: its row, every parameter (from the row or the
/// defaults tables), and each of its stages.
#[derive(Debug, Clone)]
pub(super) struct JobSites {
    pub row: Span,
    pub params: BTreeMap<String, Span>,
    pub stages: Vec<StageSites>,
}

#[allow(clippy::too_many_arguments)]
pub(super) fn build_job(
    ctx: &Ctx,
    raw: &RawFile,
    base: &Params,
    over: &Params,
    row_span: Span,
    radii: Option<&Vec<RadiusClass>>,
    base_dir: &Path,
    files: &mut FileCache,
    fidelity_override: Option<Fidelity>,
) -> Result<(JobSpec, JobSites), CampaignError> {
    let mut p = base.clone();
    for (k, v) in over {
        p.insert(k.clone(), v.clone());
    }
    let num = |k: &str| -> Option<f64> { p.get(k).and_then(|(v, _)| v.as_float()) };
    let int = |k: &str| -> Option<u64> { p.get(k).and_then(|(v, _)| v.as_integer()).map(|i| i as u64) };
    let text = |k: &str| -> Option<String> { p.get(k).and_then(|(v, _)| v.as_str().map(str::to_string)) };
    let boolean = |k: &str| -> Option<bool> { p.get(k).and_then(|(v, _)| v.as_bool()) };

    let Some((lp_val, lp_span)) = p.get("load_path") else {
        return Err(ctx.err(Some(row_span), "job has no `load_path`"));
    };
    let lp = lp_val.as_str().unwrap_or_default().to_string();
    if !raw.load_paths.contains_key(&lp) {
        let known: Vec<&str> = raw.load_paths.keys().map(String::as_str).collect();
        return Err(ctx.err(
            Some(lp_span.clone()),
            format!("unknown load path `{lp}` (defined: {})", known.join(", ")),
        ));
    }
    let Some(mu) = num("mu") else {
        return Err(ctx.err(Some(row_span), "no friction `mu` for this job (set it in [material] or the job)"));
    };
    let seed = int("seed").unwrap_or(defaults::SEED);
    let sigma_n = num("sigma_n").unwrap_or(defaults::SIGMA_N);
    let k0 = num("k0").unwrap_or(defaults::K0);
    let source = match (text("sample"), radii) {
        (Some(s), _) => s,
        (None, Some(_)) => "inline".to_string(),
        (None, None) => {
            return Err(ctx.err(
                Some(row_span),
                "no sample: set [sample] distribution (e.g. \"thesis-1000\"), radii, or the job's `sample`",
            ));
        }
    };
    let sample_span = p.get("sample").map(|(_, s)| s.clone());
    let (path, radii) = if source == "inline" {
        (None, radii.cloned())
    } else if is_file(&source) {
        let (path, r) = read_file(ctx, sample_span, &source, base_dir, files)?;
        (Some(path), Some(r))
    } else {
        check_named(ctx, sample_span, &source)?;
        (None, None)
    };
    let sample = SampleSpec {
        radii,
        source,
        path,
        discs: int("discs").map(|d| d as u32),
        sigma_n,
        k0,
        seed: int("sample_seed").unwrap_or(seed),
    };
    let material = MaterialSpec {
        mu,
        kn_r: num("kn_r").unwrap_or(defaults::KN_R),
        ks_over_kn: num("ks_over_kn").unwrap_or(defaults::KS_OVER_KN),
        density: num("density"),
        cohesion: num("cohesion").unwrap_or(defaults::COHESION),
        beta: num("beta"),
    };
    let extract = ExtractSpec {
        every: int("extract_every"),
        relax: boolean("relax").unwrap_or(defaults::RELAX),
        bins: int("bins").map(|b| b as u32).unwrap_or(defaults::BINS),
        // Checked by `check_param` when it was set.
        snapshots: p.get("snapshots").and_then(|(v, _)| snapshots_of(v).ok()).unwrap_or_default(),
    };
    let fidelity = fidelity_override
        .or_else(|| text("fidelity").and_then(|f| Fidelity::parse(&f)))
        .unwrap_or_default();
    let raw_stages = flatten_stages(ctx, &raw.load_paths, &lp, 0)?;
    let mut stages = Vec::new();
    let mut stage_sites = Vec::new();
    for s in raw_stages {
        let (st, sites) = resolve_stage(ctx, s, &extract, sigma_n, k0)?;
        stages.push(st);
        stage_sites.push(sites);
    }
    let params: BTreeMap<String, serde_json::Value> = over
        .iter()
        .filter(|(k, _)| k.as_str() != "remarks" && k.as_str() != "test")
        .map(|(k, (v, _))| (k.clone(), toml_to_json(v)))
        .collect();
    let mut spec = JobSpec {
        id: String::new(),
        test: text("test"),
        remarks: text("remarks"),
        seed,
        fidelity,
        sample,
        material,
        load_path: lp,
        stages,
        extract,
        cycles_scale: num("cycles_scale").unwrap_or(defaults::CYCLES_SCALE),
        params,
    };
    spec.id = spec.identity();
    let sites = JobSites {
        row: row_span,
        params: p.iter().map(|(k, (_, span))| (k.clone(), span.clone())).collect(),
        stages: stage_sites,
    };
    Ok((spec, sites))
}
