//! Campaign files: TOML → validated, expanded, fully resolved [`JobSpec`]s.
//!
//! Parsing is two-layered. Stages are typed serde structs with `deny_unknown_fields`, so toml
//! reports unknown keys and wrong types with their spans. Job parameters (the defaults tables
//! `[campaign]`, `[sample]`, `[material]`, `[extract]`, the `[[matrix]]` lists and the `[[job]]`
//! rows) share one flat namespace ([`PARAMS`]) and are kept as `Spanned<toml::Value>` so every
//! semantic error (μ < 0, unknown load path, unequal zip lengths…) points at the value that
//! caused it. Every error renders as `file:line:col: message`. Nothing here touches a database,
//! so an invalid file can never write anything. The syntax is documented in the crate README.

// `!(x > 0.0)` is deliberate throughout: it also rejects NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord, clippy::type_complexity, clippy::collapsible_if)]

use std::collections::{BTreeMap, BTreeSet};
use std::ops::Range;
use std::path::{Path, PathBuf};

use serde::de::{self, Deserializer, MapAccess, Visitor};
use serde::Deserialize;
use toml::{Spanned, Value};

use crate::spec::*;
use crate::table::Table;

/// A campaign file error, already located.
#[derive(Debug, thiserror::Error)]
pub enum CampaignError {
    #[error("{}: {}", .0.display(), .1)]
    Io(PathBuf, std::io::Error),
    #[error("{file}:{line}:{col}: {msg}")]
    At { file: String, line: usize, col: usize, msg: String },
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
}

type Span = Range<usize>;

/// Value type of a job parameter; drives validation and conversion.
#[derive(Clone, Copy, PartialEq)]
enum Kind {
    /// Any string (numbers are accepted and turned into their text, e.g. `test = 1003`).
    Text,
    Bool,
    /// Integer ≥ 0 (or > 0 with `positive`).
    Int { positive: bool },
    /// Number with a range rule.
    Num(Rule),
    Fidelity,
}

#[derive(Clone, Copy, PartialEq)]
enum Rule {
    Positive,
    NonNegative,
    Negative,
}

/// The job parameter namespace: name, kind. Matrix and `[[job]]` keys must be one of these.
const PARAMS: &[(&str, Kind)] = &[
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
    ("cycles_scale", Kind::Num(Rule::Positive)),
];

/// Keys of the defaults tables and the parameter each sets.
const CAMPAIGN_KEYS: &[(&str, &str)] = &[("seed", "seed"), ("fidelity", "fidelity")];
const SAMPLE_KEYS: &[(&str, &str)] = &[
    ("distribution", "sample"),
    ("discs", "discs"),
    ("sigma_n", "sigma_n"),
    ("k0", "k0"),
    ("seed", "sample_seed"),
];
const MATERIAL_KEYS: &[(&str, &str)] = &[
    ("mu", "mu"),
    ("kn_r", "kn_r"),
    ("ks_over_kn", "ks_over_kn"),
    ("density", "density"),
    ("cohesion", "cohesion"),
    ("beta", "beta"),
];
const EXTRACT_KEYS: &[(&str, &str)] =
    &[("every", "extract_every"), ("relax", "relax"), ("bins", "bins")];

fn kind_of(name: &str) -> Option<Kind> {
    PARAMS.iter().find(|(n, _)| *n == name).map(|(_, k)| *k)
}

// ---------------------------------------------------------------------------------------------
// Raw (serde) layer
// ---------------------------------------------------------------------------------------------

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFile {
    campaign: RawCampaign,
    #[serde(default)]
    sample: BTreeMap<String, Spanned<Value>>,
    #[serde(default)]
    material: BTreeMap<String, Spanned<Value>>,
    #[serde(default)]
    extract: BTreeMap<String, Spanned<Value>>,
    #[serde(default)]
    load_paths: BTreeMap<String, RawLoadPath>,
    #[serde(default)]
    matrix: Vec<Spanned<RawMatrix>>,
    #[serde(default)]
    job: Vec<Spanned<BTreeMap<String, Spanned<Value>>>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCampaign {
    name: Spanned<String>,
    description: Option<String>,
    seed: Option<Spanned<Value>>,
    fidelity: Option<Spanned<Value>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLoadPath {
    #[allow(dead_code)]
    description: Option<String>,
    stages: Vec<Spanned<RawStage>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawStage {
    name: Option<String>,
    strain_rate: Option<RawRate>,
    servo: Option<RawServo>,
    end: Option<Spanned<RawEnd>>,
    extract_every: Option<Spanned<u64>>,
    relax: Option<bool>,
    mu: Option<Spanned<f64>>,
    stop_if_dynamic: Option<bool>,
    /// Splice the stages of another load path here (`times` times, default 1).
    #[serde(rename = "use")]
    use_path: Option<Spanned<String>>,
    times: Option<Spanned<u32>>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawRate {
    e11: Option<f64>,
    e22: Option<f64>,
    e12: Option<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawServo {
    s11: Option<Spanned<Target>>,
    s22: Option<Spanned<Target>>,
    s12: Option<Spanned<Target>>,
    mean: Option<Spanned<Target>>,
    gain: Option<Spanned<f64>>,
    ramp_cycles: Option<u64>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawEnd {
    eps_t: Option<Spanned<f64>>,
    d_eps_t: Option<Spanned<f64>>,
    cycles: Option<Spanned<u64>>,
    steady_state: Option<bool>,
    servo_reached: Option<bool>,
    max_cycles: Option<Spanned<u64>>,
}

/// A servo target: a stress in Pa, or an expression of the job's σn: `"sigma_n"`,
/// `"k0*sigma_n"` (σn·K0, for anisotropic states) or `"F*sigma_n"` with a number F.
enum Target {
    Num(f64),
    Expr(String),
}

impl<'de> Deserialize<'de> for Target {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl Visitor<'_> for V {
            type Value = Target;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a stress in Pa or \"sigma_n\", \"k0*sigma_n\", \"F*sigma_n\"")
            }
            fn visit_f64<E>(self, v: f64) -> Result<Target, E> {
                Ok(Target::Num(v))
            }
            fn visit_i64<E>(self, v: i64) -> Result<Target, E> {
                Ok(Target::Num(v as f64))
            }
            fn visit_u64<E>(self, v: u64) -> Result<Target, E> {
                Ok(Target::Num(v as f64))
            }
            fn visit_str<E>(self, v: &str) -> Result<Target, E> {
                Ok(Target::Expr(v.to_string()))
            }
        }
        d.deserialize_any(V)
    }
}

/// `[[matrix]]`: every key but `zip` is a list (a scalar counts as a one-element list) and an
/// axis of the cartesian product; each `zip` group is one axis whose lists vary together.
/// Axes nest in alphabetical order of their names (first outermost; toml tables are sorted),
/// zip groups innermost, in the order written; values in the order written.
struct RawMatrix {
    axes: Vec<(String, Spanned<Value>)>,
    zips: Vec<Spanned<BTreeMap<String, Spanned<Value>>>>,
}

impl<'de> Deserialize<'de> for RawMatrix {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = RawMatrix;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a table of parameter lists")
            }
            fn visit_map<A: MapAccess<'de>>(self, mut m: A) -> Result<RawMatrix, A::Error> {
                let mut axes = Vec::new();
                let mut zips = Vec::new();
                while let Some(k) = m.next_key::<String>()? {
                    if k == "zip" {
                        zips = m.next_value()?;
                    } else {
                        if kind_of(&k).is_none() {
                            return Err(de::Error::custom(format!(
                                "unknown job parameter `{k}` (expected one of {})",
                                param_names()
                            )));
                        }
                        axes.push((k, m.next_value()?));
                    }
                }
                Ok(RawMatrix { axes, zips })
            }
        }
        d.deserialize_map(V)
    }
}

fn param_names() -> String {
    PARAMS.iter().map(|(n, _)| *n).collect::<Vec<_>>().join(", ")
}

// ---------------------------------------------------------------------------------------------
// Resolution
// ---------------------------------------------------------------------------------------------

/// Parameter values with the span that set them.
type Params = BTreeMap<String, (Value, Span)>;

struct Ctx<'a> {
    file: String,
    src: &'a str,
}

impl Ctx<'_> {
    fn err(&self, span: Option<Span>, msg: impl Into<String>) -> CampaignError {
        let (line, col) = line_col(self.src, span.map(|s| s.start).unwrap_or(0));
        CampaignError::At { file: self.file.clone(), line, col, msg: msg.into() }
    }
}

fn line_col(src: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(src.len());
    let before = &src[..offset];
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map(|l| l.chars().count()).unwrap_or(0) + 1;
    (line, col)
}

/// Check a parameter value's type and range; returns the normalised value (text params from
/// numbers become strings, integer-valued floats stay floats).
fn check_param(name: &str, v: &Value) -> Result<Value, String> {
    let Some(kind) = kind_of(name) else {
        return Err(format!("unknown job parameter `{name}` (expected one of {})", param_names()));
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
            let ok = x.is_finite()
                && match rule {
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
        Kind::Fidelity => match v {
            Value::String(s) if Fidelity::parse(s).is_some() => Ok(v.clone()),
            _ => Err(format!("`{name}` must be one of \"draft\", \"standard\", \"reference\"")),
        },
    }
}

fn put(ctx: &Ctx, p: &mut Params, name: &str, v: &Spanned<Value>) -> Result<(), CampaignError> {
    let span = v.span();
    let nv = check_param(name, v.get_ref()).map_err(|m| ctx.err(Some(span.clone()), m))?;
    p.insert(name.to_string(), (nv, span));
    Ok(())
}

fn defaults_table(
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

fn parse_radii(ctx: &Ctx, v: &Spanned<Value>) -> Result<Vec<RadiusClass>, CampaignError> {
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
            return Err(e(format!("radii[{i}]: radius must be > 0, found {r}")));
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
    Ok(out)
}

/// Values of one matrix axis (a scalar is a one-element list).
fn axis_values(v: &Spanned<Value>) -> Vec<Spanned<Value>> {
    match v.get_ref() {
        Value::Array(a) => a.iter().map(|x| Spanned::new(v.span(), x.clone())).collect(),
        x => vec![Spanned::new(v.span(), x.clone())],
    }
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
        let base_dir = path.parent().map(Path::to_path_buf).unwrap_or_default();

        // Defaults.
        let mut base = Params::new();
        let c = &raw.campaign;
        if let Some(v) = &c.seed {
            put(&ctx, &mut base, "seed", v)?;
        }
        if let Some(v) = &c.fidelity {
            put(&ctx, &mut base, "fidelity", v)?;
        }
        let _ = CAMPAIGN_KEYS;
        defaults_table(&ctx, &mut base, "sample", SAMPLE_KEYS, &raw.sample, &["radii"])?;
        defaults_table(&ctx, &mut base, "material", MATERIAL_KEYS, &raw.material, &[])?;
        defaults_table(&ctx, &mut base, "extract", EXTRACT_KEYS, &raw.extract, &[])?;
        let radii = raw.sample.get("radii").map(|v| parse_radii(&ctx, v)).transpose()?;

        // Check every load path once, independent of jobs (unknown `use`, missing end…).
        // Stage values are resolved per job (servo targets depend on σn), but a path no job
        // uses is still checked, with the default σn/K0.
        let dflt_extract = ExtractSpec { every: None, relax: false, bins: 36 };
        for name in raw.load_paths.keys() {
            for s in flatten_stages(&ctx, &raw.load_paths, name, 0)? {
                resolve_stage(&ctx, s, &dflt_extract, -2.0e6, 1.0)?;
            }
        }

        // Expand: one Params override list per job, with the span of the row for errors.
        let mut rows: Vec<(Params, Span)> = Vec::new();
        for m in &raw.matrix {
            let mspan = m.span();
            let m = m.get_ref();
            // Each axis: list of assignments sets.
            let mut axes: Vec<Vec<Vec<(String, Spanned<Value>)>>> = Vec::new();
            let mut seen = BTreeSet::new();
            for (k, v) in &m.axes {
                seen.insert(k.clone());
                let vals = axis_values(v);
                if vals.is_empty() {
                    return Err(ctx.err(Some(v.span()), format!("`{k}` has no values")));
                }
                axes.push(vals.into_iter().map(|x| vec![(k.clone(), x)]).collect());
            }
            for z in &m.zips {
                let mut len: Option<(usize, String)> = None;
                let mut cols: Vec<(String, Vec<Spanned<Value>>)> = Vec::new();
                for (k, v) in z.get_ref() {
                    if kind_of(k).is_none() {
                        return Err(ctx.err(
                            Some(v.span()),
                            format!("unknown job parameter `{k}` (expected one of {})", param_names()),
                        ));
                    }
                    if !seen.insert(k.clone()) {
                        return Err(ctx.err(
                            Some(v.span()),
                            format!("`{k}` is set twice in this matrix (axis and zip, or two zips)"),
                        ));
                    }
                    let vals = axis_values(v);
                    match &len {
                        None => len = Some((vals.len(), k.clone())),
                        Some((n, first)) if *n != vals.len() => {
                            return Err(ctx.err(
                                Some(v.span()),
                                format!(
                                    "zip group lists have unequal lengths: `{first}` has {n}, `{k}` has {}",
                                    vals.len()
                                ),
                            ));
                        }
                        _ => {}
                    }
                    cols.push((k.clone(), vals));
                }
                let n = len.map(|(n, _)| n).unwrap_or(0);
                if n == 0 {
                    return Err(ctx.err(Some(z.span()), "empty zip group"));
                }
                axes.push(
                    (0..n)
                        .map(|i| cols.iter().map(|(k, vs)| (k.clone(), vs[i].clone())).collect())
                        .collect(),
                );
            }
            // Cartesian product, first axis outermost.
            let mut combos: Vec<Vec<(String, Spanned<Value>)>> = vec![vec![]];
            for axis in &axes {
                let mut next = Vec::with_capacity(combos.len() * axis.len());
                for c in &combos {
                    for a in axis {
                        let mut c2 = c.clone();
                        c2.extend(a.iter().cloned());
                        next.push(c2);
                    }
                }
                combos = next;
            }
            for c in combos {
                let mut p = Params::new();
                for (k, v) in &c {
                    put(&ctx, &mut p, k, v)?;
                }
                rows.push((p, mspan.clone()));
            }
        }
        for j in &raw.job {
            let mut p = Params::new();
            for (k, v) in j.get_ref() {
                put(&ctx, &mut p, k, v)?;
            }
            rows.push((p, j.span()));
        }

        let mut jobs = Vec::new();
        let mut ids = BTreeSet::new();
        for (over, span) in rows {
            let spec = build_job(&ctx, &raw, &base, &over, span, radii.as_ref(), &base_dir, fidelity)?;
            if ids.insert(spec.id.clone()) {
                jobs.push(spec);
            }
        }
        Ok(Campaign {
            name: raw.campaign.name.into_inner(),
            description: raw.campaign.description,
            path: path.to_path_buf(),
            source: src.to_string(),
            jobs,
        })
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

fn toml_to_json(v: &Value) -> serde_json::Value {
    serde_json::to_value(v).unwrap_or(serde_json::Value::Null)
}

#[allow(clippy::too_many_arguments)]
fn build_job(
    ctx: &Ctx,
    raw: &RawFile,
    base: &Params,
    over: &Params,
    row_span: Span,
    radii: Option<&Vec<RadiusClass>>,
    base_dir: &Path,
    fidelity_override: Option<Fidelity>,
) -> Result<JobSpec, CampaignError> {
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
    let seed = int("seed").unwrap_or(1);
    let sigma_n = num("sigma_n").unwrap_or(-2.0e6);
    let k0 = num("k0").unwrap_or(1.0);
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
    let path = if source.ends_with(".csv") || source.contains('/') {
        let pb = base_dir.join(&source);
        if !pb.is_file() {
            let span = p.get("sample").map(|(_, s)| s.clone());
            return Err(ctx.err(span, format!("sample file `{}` not found", pb.display())));
        }
        Some(pb)
    } else {
        None
    };
    let sample = SampleSpec {
        radii: if source == "inline" { radii.cloned() } else { None },
        source,
        path,
        discs: int("discs").map(|d| d as u32),
        sigma_n,
        k0,
        seed: int("sample_seed").unwrap_or(seed),
    };
    let material = MaterialSpec {
        mu,
        kn_r: num("kn_r").unwrap_or(3.75e10),
        ks_over_kn: num("ks_over_kn").unwrap_or(1.0),
        density: num("density"),
        cohesion: num("cohesion").unwrap_or(0.0),
        beta: num("beta"),
    };
    let extract = ExtractSpec {
        every: int("extract_every"),
        relax: boolean("relax").unwrap_or(false),
        bins: int("bins").map(|b| b as u32).unwrap_or(36),
    };
    let fidelity = fidelity_override
        .or_else(|| text("fidelity").and_then(|f| Fidelity::parse(&f)))
        .unwrap_or_default();
    let raw_stages = flatten_stages(ctx, &raw.load_paths, &lp, 0)?;
    let mut stages = Vec::new();
    for s in raw_stages {
        stages.push(resolve_stage(ctx, s, &extract, sigma_n, k0)?);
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
        cycles_scale: num("cycles_scale").unwrap_or(1.0),
        params,
    };
    spec.id = spec.identity();
    Ok(spec)
}

/// The stages of a load path with `use` splices expanded (depth-limited against cycles).
fn flatten_stages<'a>(
    ctx: &Ctx,
    paths: &'a BTreeMap<String, RawLoadPath>,
    name: &str,
    depth: usize,
) -> Result<Vec<&'a Spanned<RawStage>>, CampaignError> {
    let Some(lp) = paths.get(name) else {
        return Err(ctx.err(None, format!("unknown load path `{name}`")));
    };
    let mut out = Vec::new();
    for s in &lp.stages {
        let st = s.get_ref();
        if let Some(u) = &st.use_path {
            if st.name.is_some() || st.end.is_some() || st.servo.is_some() || st.strain_rate.is_some() {
                return Err(ctx.err(
                    Some(s.span()),
                    "a stage with `use` splices another load path and takes only `times`",
                ));
            }
            if !paths.contains_key(u.get_ref()) {
                return Err(ctx.err(Some(u.span()), format!("unknown load path `{}` in `use`", u.get_ref())));
            }
            if depth > 8 {
                return Err(ctx.err(Some(u.span()), "load paths `use` each other in a cycle"));
            }
            let times = st.times.as_ref().map(|t| *t.get_ref()).unwrap_or(1);
            let inner = flatten_stages(ctx, paths, u.get_ref(), depth + 1)?;
            for _ in 0..times {
                out.extend(inner.iter().copied());
            }
            continue;
        }
        if let Some(t) = &st.times {
            return Err(ctx.err(Some(t.span()), "`times` is only valid with `use`"));
        }
        if st.name.is_none() {
            return Err(ctx.err(Some(s.span()), "stage has no `name`"));
        }
        let end = match &st.end {
            None => None,
            Some(e) => {
                let ev = e.get_ref();
                let any = ev.eps_t.is_some()
                    || ev.d_eps_t.is_some()
                    || ev.cycles.is_some()
                    || ev.steady_state == Some(true)
                    || ev.servo_reached == Some(true)
                    || ev.max_cycles.is_some();
                any.then_some(())
            }
        };
        if end.is_none() {
            let span = st.end.as_ref().map(|e| e.span()).unwrap_or(s.span());
            return Err(ctx.err(
                Some(span),
                format!(
                    "stage `{}` has no end condition: give `end = {{ eps_t | d_eps_t | cycles | steady_state = true | servo_reached = true | max_cycles }}`",
                    st.name.as_deref().unwrap_or("?")
                ),
            ));
        }
        out.push(s);
    }
    Ok(out)
}

fn resolve_target(ctx: &Ctx, t: &Option<Spanned<Target>>, sigma_n: f64, k0: f64) -> Result<Option<f64>, CampaignError> {
    let Some(t) = t else { return Ok(None) };
    match t.get_ref() {
        Target::Num(x) if x.is_finite() => Ok(Some(*x)),
        Target::Num(x) => Err(ctx.err(Some(t.span()), format!("servo target must be finite, found {x}"))),
        Target::Expr(s) => {
            let s2: String = s.chars().filter(|c| !c.is_whitespace()).collect();
            if s2 == "sigma_n" {
                return Ok(Some(sigma_n));
            }
            if let Some(f) = s2.strip_suffix("*sigma_n") {
                if f == "k0" {
                    return Ok(Some(k0 * sigma_n));
                }
                if let Ok(x) = f.parse::<f64>() {
                    if x.is_finite() {
                        return Ok(Some(x * sigma_n));
                    }
                }
            }
            Err(ctx.err(
                Some(t.span()),
                format!("servo target `{s}`: expected a number, \"sigma_n\", \"k0*sigma_n\" or \"F*sigma_n\""),
            ))
        }
    }
}

fn resolve_stage(
    ctx: &Ctx,
    s: &Spanned<RawStage>,
    extract: &ExtractSpec,
    sigma_n: f64,
    k0: f64,
) -> Result<StageSpec, CampaignError> {
    let st = s.get_ref();
    let rate = st.strain_rate.as_ref();
    let strain_rate = StrainRate {
        e11: rate.and_then(|r| r.e11).unwrap_or(0.0),
        e22: rate.and_then(|r| r.e22).unwrap_or(0.0),
        e12: rate.and_then(|r| r.e12).unwrap_or(0.0),
    };
    let servo = match &st.servo {
        None => None,
        Some(sv) => {
            if let Some(g) = &sv.gain {
                if !(*g.get_ref() > 0.0) {
                    return Err(ctx.err(Some(g.span()), format!("servo gain must be > 0, found {}", g.get_ref())));
                }
            }
            let spec = ServoSpec {
                s11: resolve_target(ctx, &sv.s11, sigma_n, k0)?,
                s22: resolve_target(ctx, &sv.s22, sigma_n, k0)?,
                s12: resolve_target(ctx, &sv.s12, sigma_n, k0)?,
                mean: resolve_target(ctx, &sv.mean, sigma_n, k0)?,
                gain: sv.gain.as_ref().map(|g| *g.get_ref()),
                ramp_cycles: sv.ramp_cycles,
            };
            if spec.mean.is_some() && (spec.s11.is_some() || spec.s22.is_some()) {
                return Err(ctx.err(Some(s.span()), "servo: `mean` cannot be combined with `s11`/`s22`"));
            }
            Some(spec)
        }
    };
    let e = st.end.as_ref().map(|e| e.get_ref());
    let chk_pos = |v: &Option<Spanned<f64>>, what: &str| -> Result<Option<f64>, CampaignError> {
        match v {
            Some(x) if !(*x.get_ref() > 0.0) => {
                Err(ctx.err(Some(x.span()), format!("`{what}` must be > 0, found {}", x.get_ref())))
            }
            Some(x) => Ok(Some(*x.get_ref())),
            None => Ok(None),
        }
    };
    let chk_cyc = |v: &Option<Spanned<u64>>, what: &str| -> Result<Option<u64>, CampaignError> {
        match v {
            Some(x) if *x.get_ref() == 0 => Err(ctx.err(Some(x.span()), format!("`{what}` must be > 0"))),
            Some(x) => Ok(Some(*x.get_ref())),
            None => Ok(None),
        }
    };
    let end = match e {
        Some(e) => EndSpec {
            eps_t: chk_pos(&e.eps_t, "eps_t")?,
            d_eps_t: chk_pos(&e.d_eps_t, "d_eps_t")?,
            cycles: chk_cyc(&e.cycles, "cycles")?,
            steady_state: e.steady_state.unwrap_or(false),
            servo_reached: e.servo_reached.unwrap_or(false),
            max_cycles: chk_cyc(&e.max_cycles, "max_cycles")?,
        },
        None => EndSpec::default(),
    };
    if end.servo_reached && servo.is_none() {
        return Err(ctx.err(Some(s.span()), "`servo_reached` end condition on a stage without `servo`"));
    }
    if let Some(m) = &st.mu {
        if !(*m.get_ref() >= 0.0) {
            return Err(ctx.err(Some(m.span()), format!("`mu` must be ≥ 0, found {}", m.get_ref())));
        }
    }
    Ok(StageSpec {
        name: st.name.clone().unwrap_or_default(),
        strain_rate,
        servo,
        end,
        extract_every: chk_cyc(&st.extract_every, "extract_every")?.or(extract.every),
        relax: st.relax.unwrap_or(extract.relax),
        mu: st.mu.as_ref().map(|m| *m.get_ref()),
        stop_if_dynamic: st.stop_if_dynamic.unwrap_or(true),
    })
}
