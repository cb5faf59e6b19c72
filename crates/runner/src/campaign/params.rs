//! Job parameters: one flat namespace ([`PARAMS`]) for the defaults tables, the `[[matrix]]`
//! lists and the `[[job]]` rows, each value checked for its kind and range where it is
//! written; and the values a campaign leaves unset ([`defaults`]).

use std::collections::BTreeMap;

use toml::{Spanned, Value};

use super::error::{CampaignError, Ctx, Span};
use crate::spec::{ExtractSpec, Fidelity, RadiusClass, Snapshots};

/// The values of the job parameters a campaign does not set (the thesis's).
pub(super) mod defaults {
    /// Confining stress σn, tension positive.
    pub const SIGMA_N: f64 = -2.0e6;
    /// σ22/σ11 of the prepared sample (isotropic).
    pub const K0: f64 = 1.0;
    /// kn·r.
    pub const KN_R: f64 = 3.75e10;
    pub const KS_OVER_KN: f64 = 1.0;
    pub const COHESION: f64 = 0.0;
    /// Orientation bins of the contact histograms.
    pub const BINS: u32 = 36;
    pub const SEED: u64 = 1;
    pub const CYCLES_SCALE: f64 = 1.0;
    pub const RELAX: bool = false;
    pub const STOP_IF_DYNAMIC: bool = true;
}

/// `[extract]` with nothing set.
pub(super) fn default_extract() -> ExtractSpec {
    ExtractSpec { every: None, relax: defaults::RELAX, bins: defaults::BINS, snapshots: Snapshots::None }
}

/// Value type of a job parameter; drives validation and conversion.
#[derive(Clone, Copy, PartialEq)]
pub(super) enum Kind {
    /// Any string (numbers are accepted and turned into their text, e.g. `test = 1003`).
    Text,
    Bool,
    /// Integer ≥ 0 (or > 0 with `positive`).
    Int { positive: bool },
    /// Number with a range rule.
    Num(Rule),
    Fidelity,
    /// `"none"`, `"stage_end"`, `"all"`, an integer k > 0 or a list of strains εt ≥ 0.
    Snapshots,
    /// One of these words.
    Choice(&'static [&'static str]),
}

#[derive(Clone, Copy, PartialEq)]
pub(super) enum Rule {
    Positive,
    NonNegative,
    Negative,
}

/// The job parameter namespace: name, kind. Matrix and `[[job]]` keys must be one of these.
pub(super) const PARAMS: &[(&str, Kind)] = &[
    ("test", Kind::Text),
    ("remarks", Kind::Text),
    ("load_path", Kind::Text),
    ("seed", Kind::Int { positive: false }),
    ("fidelity", Kind::Fidelity),
    ("sample", Kind::Text),
    ("discs", Kind::Int { positive: true }),
    ("sigma_n", Kind::Num(Rule::Negative)),
    ("k0", Kind::Num(Rule::Positive)),
    ("sample_seed", Kind::Int { positive: false }),
    ("mu", Kind::Num(Rule::NonNegative)),
    ("kn_r", Kind::Num(Rule::Positive)),
    ("ks_over_kn", Kind::Num(Rule::NonNegative)),
    ("density", Kind::Num(Rule::Positive)),
    ("cohesion", Kind::Num(Rule::NonNegative)),
    ("beta", Kind::Num(Rule::NonNegative)),
    ("extract_every", Kind::Int { positive: true }),
    ("relax", Kind::Bool),
    ("bins", Kind::Int { positive: true }),
    ("snapshots", Kind::Snapshots),
    ("cycles_scale", Kind::Num(Rule::Positive)),
    ("sample_policy", Kind::Choice(&["per-mu", "shared"])),
    ("prep_mu", Kind::Num(Rule::NonNegative)),
    ("damping", Kind::Choice(&["absolute", "mean-strain", "local"])),
    ("alpha", Kind::Num(Rule::NonNegative)),
    ("dt_fraction", Kind::Num(Rule::Positive)),
    ("rate_factor", Kind::Num(Rule::Positive)),
    ("servo_gain", Kind::Num(Rule::Positive)),
    ("track_cycles", Kind::Int { positive: false }),
    ("steady_min_eps_t", Kind::Num(Rule::NonNegative)),
    ("steady_min_span", Kind::Num(Rule::Positive)),
    ("steady_min_extracts", Kind::Int { positive: true }),
    ("steady_tol_ratio", Kind::Num(Rule::Positive)),
    ("steady_tol_gamma", Kind::Num(Rule::Positive)),
    ("steady_tol_e", Kind::Num(Rule::Positive)),
    ("steady_tol_a", Kind::Num(Rule::Positive)),
    ("steady_batches", Kind::Int { positive: true }),
];

/// Keys of the defaults tables and the parameter each sets.
pub(super) const SAMPLE_KEYS: &[(&str, &str)] = &[
    ("distribution", "sample"),
    ("discs", "discs"),
    ("sigma_n", "sigma_n"),
    ("k0", "k0"),
    ("seed", "sample_seed"),
    ("policy", "sample_policy"),
    ("prep_mu", "prep_mu"),
];
pub(super) const MATERIAL_KEYS: &[(&str, &str)] = &[
    ("mu", "mu"),
    ("kn_r", "kn_r"),
    ("ks_over_kn", "ks_over_kn"),
    ("density", "density"),
    ("cohesion", "cohesion"),
    ("beta", "beta"),
];
pub(super) const EXTRACT_KEYS: &[(&str, &str)] =
    &[("every", "extract_every"), ("relax", "relax"), ("bins", "bins"), ("snapshots", "snapshots")];
/// `[numerics]`: overrides of the fidelity preset's knobs ([`crate::numerics`]).
pub(super) const NUMERICS_KEYS: &[(&str, &str)] = &[
    ("damping", "damping"),
    ("alpha", "alpha"),
    ("dt_fraction", "dt_fraction"),
    ("rate_factor", "rate_factor"),
    ("servo_gain", "servo_gain"),
    ("track_cycles", "track_cycles"),
];
/// `[steady]`: the steady-state rule's settings ([`crate::summary::SteadyRule`]).
pub(super) const STEADY_KEYS: &[(&str, &str)] = &[
    ("min_eps_t", "steady_min_eps_t"),
    ("min_span", "steady_min_span"),
    ("min_extracts", "steady_min_extracts"),
    ("tol_ratio", "steady_tol_ratio"),
    ("tol_gamma", "steady_tol_gamma"),
    ("tol_e", "steady_tol_e"),
    ("tol_a", "steady_tol_a"),
    ("batches", "steady_batches"),
];

/// Upper bounds of sizes a file can ask for, checked where they are written (before anything
/// is allocated), with the reason.
const MAXIMA: &[(&str, f64, &str)] = &[
    (
        "bins",
        3600.0,
        "every extract stores one histogram row per bin (3600 is 0.1° wide; the thesis used 36)",
    ),
    (
        "cycles_scale",
        1000.0,
        "it multiplies every cycle count of the job (√(kn·r/3.75e10) is the usual choice: 3.16 for 3.75e11)",
    ),
];

pub(super) fn kind_of(name: &str) -> Option<Kind> {
    PARAMS.iter().find(|(n, _)| *n == name).map(|(_, k)| *k)
}

pub(super) fn param_names() -> String {
    PARAMS.iter().map(|(n, _)| *n).collect::<Vec<_>>().join(", ")
}

/// The error for a key that is not a job parameter.
pub(super) fn unknown_param(name: &str) -> String {
    format!("unknown job parameter `{name}` (expected one of {})", param_names())
}

/// Parameter values with the span that set them.
pub(super) type Params = BTreeMap<String, (Value, Span)>;

/// Check a parameter value's type and range; returns the normalised value (text params from
/// numbers become strings, integer-valued floats stay floats).
pub(super) fn check_param(name: &str, v: &Value) -> Result<Value, String> {
    let Some(kind) = kind_of(name) else {
        return Err(unknown_param(name));
    };
    match kind {
        Kind::Text => match v {
            Value::String(_) => Ok(v.clone()),
            Value::Integer(i) => Ok(Value::String(i.to_string())),
            _ => Err(format!("`{name}` must be a string, found {}", v.type_str())),
        },
        Kind::Bool => match v {
            Value::Boolean(_) => Ok(v.clone()),
            _ => Err(format!("`{name}` must be true or false, found {}", v.type_str())),
        },
        Kind::Int { positive } => match v {
            Value::Integer(i) if *i > 0 || (!positive && *i == 0) => Ok(v.clone()),
            Value::Integer(i) => Err(format!(
                "`{name}` must be {}, found {i}",
                if positive { "> 0" } else { "≥ 0" }
            )),
            _ => Err(format!("`{name}` must be an integer, found {}", v.type_str())),
        },
        Kind::Num(rule) => {
            let x = match v {
                Value::Integer(i) => *i as f64,
                Value::Float(f) => *f,
                _ => return Err(format!("`{name}` must be a number, found {}", v.type_str())),
            };
            if !x.is_finite() {
                return Err(format!("`{name}` must be a finite number, found {x}"));
            }
            let ok = match rule {
                Rule::Positive => x > 0.0,
                Rule::NonNegative => x >= 0.0,
                Rule::Negative => x < 0.0,
            };
            if ok {
                Ok(Value::Float(x))
            } else {
                let what = match rule {
                    Rule::Positive => "> 0",
                    Rule::NonNegative => "≥ 0",
                    Rule::Negative => "< 0 (compression, tension-positive convention)",
                };
                Err(format!("`{name}` must be {what}, found {x}"))
            }
        }
        Kind::Choice(words) => match v {
            Value::String(s) if words.contains(&s.as_str()) => Ok(v.clone()),
            _ => Err(format!(
                "`{name}` must be one of {}",
                words.iter().map(|w| format!("\"{w}\"")).collect::<Vec<_>>().join(", ")
            )),
        },
        Kind::Fidelity => match v {
            Value::String(s) if Fidelity::parse(s).is_some() => Ok(v.clone()),
            _ => Err(format!("`{name}` must be one of \"draft\", \"standard\", \"reference\"")),
        },
        Kind::Snapshots => snapshots_of(v).map(|_| v.clone()).map_err(|m| format!("`{name}` {m}")),
    }
}

/// The snapshot schedule a `snapshots` value names.
pub(super) fn snapshots_of(v: &Value) -> Result<Snapshots, String> {
    const FORMS: &str =
        "must be \"none\", \"stage_end\", \"all\", an integer k > 0 (every k-th extract) or a list of strains εt ≥ 0";
    match v {
        Value::String(s) if s == "none" => Ok(Snapshots::None),
        Value::String(s) if s == "stage_end" => Ok(Snapshots::StageEnd),
        Value::String(s) if s == "all" => Ok(Snapshots::Every(1)),
        Value::Integer(k) if *k > 0 => Ok(Snapshots::Every(*k as u64)),
        Value::Array(a) if !a.is_empty() => {
            let mut eps = Vec::new();
            for x in a {
                let e = match x {
                    Value::Float(f) => *f,
                    Value::Integer(i) => *i as f64,
                    _ => return Err(format!("{FORMS}; found a list holding {}", x.type_str())),
                };
                if !(e.is_finite() && e >= 0.0) {
                    return Err(format!("{FORMS}; found {e} in the list"));
                }
                eps.push(e);
            }
            eps.sort_by(f64::total_cmp);
            eps.dedup();
            Ok(Snapshots::EpsT(eps))
        }
        Value::String(s) => Err(format!("{FORMS}; found \"{s}\"")),
        other => Err(format!("{FORMS}; found {}", other.type_str())),
    }
}

/// [`check_param`], then the parameter's upper bound ([`MAXIMA`]).
fn check_bounded(name: &str, v: &Value) -> Result<Value, String> {
    let nv = check_param(name, v)?;
    let x = match &nv {
        Value::Integer(i) => *i as f64,
        Value::Float(f) => *f,
        _ => return Ok(nv),
    };
    if name == "discs" && x > disco_dem::engine::stability::MAX_DISCS as f64 {
        // The sample's own range owns the reason (memory and time of that many discs).
        return disco_dem::engine::stability::disc_count(x as usize).map(|()| nv).map_err(|e| format!("`discs`: {}", e.reason));
    }
    match MAXIMA.iter().find(|(n, _, _)| *n == name) {
        Some((_, max, why)) if x > *max => Err(format!("`{name}` must be ≤ {max}, found {x}: {why}")),
        _ => Ok(nv),
    }
}

pub(super) fn put(ctx: &Ctx, p: &mut Params, name: &str, v: &Spanned<Value>) -> Result<(), CampaignError> {
    let span = v.span();
    let nv = check_bounded(name, v.get_ref()).map_err(|m| ctx.err(Some(span.clone()), m))?;
    p.insert(name.to_string(), (nv, span));
    Ok(())
}

pub(super) fn defaults_table(
    ctx: &Ctx,
    p: &mut Params,
    table: &str,
    keys: &[(&str, &str)],
    t: &BTreeMap<String, Spanned<Value>>,
    skip: &[&str],
) -> Result<(), CampaignError> {
    for (k, v) in t {
        if skip.contains(&k.as_str()) {
            continue;
        }
        let Some((_, param)) = keys.iter().find(|(key, _)| key == k) else {
            let allowed: Vec<&str> =
                keys.iter().map(|(k, _)| *k).chain(skip.iter().copied()).collect();
            return Err(ctx.err(
                Some(v.span()),
                format!("unknown key `{k}` in [{table}] (expected one of {})", allowed.join(", ")),
            ));
        };
        put(ctx, p, param, v)?;
    }
    Ok(())
}

pub(super) fn parse_radii(ctx: &Ctx, v: &Spanned<Value>) -> Result<Vec<RadiusClass>, CampaignError> {
    let e = |m: String| ctx.err(Some(v.span()), m);
    let Value::Array(a) = v.get_ref() else {
        return Err(e("`radii` must be a list of { r = .., n = .. } tables".into()));
    };
    let mut out = Vec::new();
    for (i, item) in a.iter().enumerate() {
        let t = item.as_table().ok_or_else(|| e(format!("radii[{i}] must be {{ r = .., n = .. }}")))?;
        for k in t.keys() {
            if k != "r" && k != "n" {
                return Err(e(format!("radii[{i}]: unknown key `{k}` (expected r, n)")));
            }
        }
        let r = match t.get("r") {
            Some(Value::Float(f)) => *f,
            Some(Value::Integer(i)) => *i as f64,
            _ => return Err(e(format!("radii[{i}]: `r` (a number) is required"))),
        };
        if !(r > 0.0 && r.is_finite()) {
            return Err(e(format!("radii[{i}]: radius must be a finite number > 0, found {r}")));
        }
        let n = match t.get("n") {
            Some(Value::Integer(n)) if *n > 0 && *n <= u32::MAX as i64 => *n as u32,
            _ => return Err(e(format!("radii[{i}]: `n` (an integer > 0) is required"))),
        };
        out.push(RadiusClass { r, n });
    }
    if out.is_empty() {
        return Err(e("`radii` must not be empty".into()));
    }
    let total: u64 = out.iter().map(|c| u64::from(c.n)).sum();
    if total > disco_dem::engine::stability::MAX_DISCS as u64 {
        return Err(e(format!(
            "`radii` add up to {total} discs: {}",
            disco_dem::engine::stability::disc_count(total as usize).err().map(|e| e.reason).unwrap_or_default()
        )));
    }
    Ok(out)
}
