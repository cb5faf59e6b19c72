//! One job: the campaign's defaults, overridden by its row, resolved into a [`JobSpec`].

use std::collections::BTreeMap;
use std::path::Path;

use toml::Value;

use super::error::{CampaignError, Ctx, Span};
use super::params::{Params, defaults, snapshots_of};
use super::raw::RawFile;
use super::sample::{FileCache, check_named, is_file, read_file};
use super::stages::{StageSites, flatten_stages, resolve_stage};
use crate::numerics::{DampingForm, Numerics};
use crate::spec::{ExtractSpec, Fidelity, JobSpec, MaterialSpec, RadiusClass, SampleSpec};
use crate::summary::SteadyRule;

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
    // Sample policy: one sample per μ (its last compaction stage at the job's friction), or
    // one shared dense sample compacted at `prep_mu` and sheared under each job's μ.
    let span_of = |k: &str| p.get(k).map(|(_, s)| s.clone()).unwrap_or_else(|| row_span.clone());
    let prep_mu = match (text("sample_policy").as_deref(), num("prep_mu")) {
        (Some("shared"), Some(m)) => Some(m),
        (Some("shared"), None) => {
            return Err(ctx.err(
                Some(span_of("sample_policy")),
                "policy = \"shared\" needs `prep_mu`, the friction the one sample is compacted with",
            ));
        }
        (_, Some(_)) => {
            return Err(ctx.err(
                Some(span_of("prep_mu")),
                "`prep_mu` is the shared sample's friction: set `policy = \"shared\"` too (the default, \"per-mu\", \
                 compacts each job's sample at its own μ)",
            ));
        }
        _ => None,
    };
    let sample = SampleSpec {
        radii,
        source,
        path,
        discs: int("discs").map(|d| d as u32),
        sigma_n,
        k0,
        seed: int("sample_seed").unwrap_or(seed),
        prep_mu,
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
    // Numerical knobs: the fidelity's preset, any of them overridden.
    let preset = Numerics::preset(fidelity);
    let numerics = Numerics {
        damping: text("damping").and_then(|d| DampingForm::parse(&d)).unwrap_or(preset.damping),
        alpha: num("alpha").unwrap_or(preset.alpha),
        dt_fraction: num("dt_fraction").unwrap_or(preset.dt_fraction),
        rate_factor: num("rate_factor").unwrap_or(preset.rate_factor),
        servo_gain: num("servo_gain").unwrap_or(preset.servo_gain),
        track_cycles: int("track_cycles").unwrap_or(preset.track_cycles),
    };
    numerics.validate().map_err(|m| {
        let key = ["alpha", "dt_fraction", "servo_gain", "rate_factor", "track_cycles"].into_iter().find(|k| m.starts_with(k));
        ctx.err(Some(key.map_or_else(|| row_span.clone(), span_of)), m)
    })?;
    let d = SteadyRule::default();
    let steady = SteadyRule {
        min_eps_t: num("steady_min_eps_t").unwrap_or(d.min_eps_t),
        min_span: num("steady_min_span").unwrap_or(d.min_span),
        min_extracts: int("steady_min_extracts").map_or(d.min_extracts, |n| n as usize),
        tol_ratio: num("steady_tol_ratio").unwrap_or(d.tol_ratio),
        tol_gamma: num("steady_tol_gamma").unwrap_or(d.tol_gamma),
        tol_e: num("steady_tol_e").unwrap_or(d.tol_e),
        tol_a: num("steady_tol_a").unwrap_or(d.tol_a),
        batches: int("steady_batches").map_or(d.batches, |n| n as usize),
    };
    steady.validate().map_err(|m| ctx.err(Some(row_span.clone()), m))?;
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
        numerics,
        steady,
        params,
        shared_stages: None,
    };
    spec.id = spec.identity();
    let sites = JobSites {
        row: row_span,
        params: p.iter().map(|(k, (_, span))| (k.clone(), span.clone())).collect(),
        stages: stage_sites,
    };
    Ok((spec, sites))
}
