//! Load paths: `use` splices expanded, and each stage resolved for a job (servo targets from
//! the job's σn and K0, values checked where they are written).

// `!(x > 0.0)` is deliberate throughout: it also rejects NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord, clippy::collapsible_if)]

use std::collections::BTreeMap;

use toml::Spanned;

use super::error::{CampaignError, Ctx, Span};
use super::params::defaults;
use super::raw::{RawLoadPath, RawStage, Target};
use crate::spec::{EndSpec, ExtractSpec, ServoSpec, StageSpec, StrainRate};

/// Most stages one job may have once `use`/`times` splices are expanded: each is a few
/// hundred bytes in the job's spec and in the executor, and checked before anything is
/// allocated (`times = 1000000000` once asked for 24 GB).
pub(super) const MAX_STAGES: u64 = 10_000;

/// Where the values of one resolved stage were written (for errors found later, by the
/// executor's check): the stage's table, and its keys.
#[derive(Debug, Clone, Default)]
pub(super) struct StageSites {
    pub whole: Span,
    pub keys: BTreeMap<&'static str, Span>,
}

/// The stages a load path expands to, counted without expanding them (saturating).
fn count_stages(paths: &BTreeMap<String, RawLoadPath>, name: &str, depth: usize) -> u64 {
    let Some(lp) = paths.get(name) else { return 0 };
    if depth > 8 {
        return 0; // a cycle: reported by flatten_stages
    }
    lp.stages.iter().fold(0u64, |n, s| {
        let st = s.get_ref();
        let k = match &st.use_path {
            Some(u) => {
                let times = st.times.as_ref().map_or(1, |t| u64::from(*t.get_ref()));
                times.saturating_mul(count_stages(paths, u.get_ref(), depth + 1))
            }
            None => 1,
        };
        n.saturating_add(k)
    })
}

/// The stages of a load path with `use` splices expanded (depth-limited against cycles, and
/// counted before they are expanded: at most [`MAX_STAGES`]).
pub(super) fn flatten_stages<'a>(
    ctx: &Ctx,
    paths: &'a BTreeMap<String, RawLoadPath>,
    name: &str,
    depth: usize,
) -> Result<Vec<&'a Spanned<RawStage>>, CampaignError> {
    let Some(lp) = paths.get(name) else {
        return Err(ctx.err(None, format!("unknown load path `{name}`")));
    };
    if depth == 0 {
        let n = count_stages(paths, name, 0);
        if n > MAX_STAGES {
            let at = lp.stages.iter().find(|s| s.get_ref().times.is_some()).and_then(|s| s.get_ref().times.as_ref()).map(|t| t.span());
            return Err(ctx.err(
                at.or(lp.stages.first().map(|s| s.span())),
                format!("load path `{name}` expands to {n} stages, more than {MAX_STAGES}: lower `times`"),
            ));
        }
    }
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
            // Stage settings on a splice would be silently dropped: say where they belong.
            let ignored = [
                ("mu", st.mu.as_ref().map(|v| v.span())),
                ("relax", st.relax.as_ref().map(|v| v.span())),
                ("extract_every", st.extract_every.as_ref().map(|v| v.span())),
                ("stop_if_dynamic", st.stop_if_dynamic.as_ref().map(|v| v.span())),
            ];
            if let Some((key, Some(span))) = ignored.into_iter().find(|(_, sp)| sp.is_some()) {
                return Err(ctx.err(
                    Some(span),
                    format!(
                        "`{key}` on a stage with `use` would apply to none of the spliced stages: set it on the stages of \
                         load path `{}` (a `use` stage takes only `times`)",
                        u.get_ref()
                    ),
                ));
            }
            if !paths.contains_key(u.get_ref()) {
                return Err(ctx.err(Some(u.span()), format!("unknown load path `{}` in `use`", u.get_ref())));
            }
            if depth > 8 {
                return Err(ctx.err(Some(u.span()), "load paths `use` each other in a cycle"));
            }
            let times = st.times.as_ref().map(|t| *t.get_ref()).unwrap_or(1);
            if times == 0 {
                let span = st.times.as_ref().map(|t| t.span());
                return Err(ctx.err(span, "`times` must be ≥ 1 (0 would splice nothing)"));
            }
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

/// A number written in a stage, checked finite where it is written (NaN and ±inf would be
/// stored as JSON null).
fn finite(ctx: &Ctx, v: &Spanned<f64>, what: &str) -> Result<f64, CampaignError> {
    let x = *v.get_ref();
    if x.is_finite() { Ok(x) } else { Err(ctx.err(Some(v.span()), format!("`{what}` must be a finite number, found {x}"))) }
}

pub(super) fn resolve_stage(
    ctx: &Ctx,
    s: &Spanned<RawStage>,
    extract: &ExtractSpec,
    sigma_n: f64,
    k0: f64,
) -> Result<(StageSpec, StageSites), CampaignError> {
    let st = s.get_ref();
    let mut sites = StageSites { whole: s.span(), ..Default::default() };
    let rate = st.strain_rate.as_ref();
    if let Some(r) = rate {
        sites.keys.insert("strain_rate", r.span());
    }
    let component = |key: &'static str, v: Option<&Spanned<f64>>, sites: &mut StageSites| -> Result<f64, CampaignError> {
        match v {
            None => Ok(0.0),
            Some(v) => {
                sites.keys.insert(key, v.span());
                finite(ctx, v, key)
            }
        }
    };
    let strain_rate = StrainRate {
        e11: component("e11", rate.and_then(|r| r.get_ref().e11.as_ref()), &mut sites)?,
        e22: component("e22", rate.and_then(|r| r.get_ref().e22.as_ref()), &mut sites)?,
        e12: component("e12", rate.and_then(|r| r.get_ref().e12.as_ref()), &mut sites)?,
    };
    let servo = match &st.servo {
        None => None,
        Some(sv) => {
            if let Some(g) = &sv.gain {
                sites.keys.insert("gain", g.span());
                if !(finite(ctx, g, "gain")? > 0.0) {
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
    if let Some(e) = &st.end {
        sites.keys.insert("end", e.span());
    }
    let chk_pos = |v: &Option<Spanned<f64>>, what: &str| -> Result<Option<f64>, CampaignError> {
        match v {
            Some(x) if !(finite(ctx, x, what)? > 0.0) => {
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
        sites.keys.insert("mu", m.span());
        if !(finite(ctx, m, "mu")? >= 0.0) {
            return Err(ctx.err(Some(m.span()), format!("`mu` must be ≥ 0, found {}", m.get_ref())));
        }
    }
    if let Some(x) = &st.extract_every {
        sites.keys.insert("extract_every", x.span());
    }
    let spec = StageSpec {
        name: st.name.clone().unwrap_or_default(),
        strain_rate,
        servo,
        end,
        extract_every: chk_cyc(&st.extract_every, "extract_every")?.or(extract.every),
        relax: st.relax.as_ref().map(|r| *r.get_ref()).unwrap_or(extract.relax),
        mu: st.mu.as_ref().map(|m| *m.get_ref()),
        stop_if_dynamic: st.stop_if_dynamic.as_ref().map(|v| *v.get_ref()).unwrap_or(defaults::STOP_IF_DYNAMIC),
    };
    Ok((spec, sites))
}
