//! Campaign expansion: the `[[matrix]]` tables into one parameter row per job (a cartesian
//! product of their axes, zip groups varying together), then the `[[job]]` rows.

use std::collections::BTreeSet;

use toml::{Spanned, Value};

use super::error::{CampaignError, Ctx, Span};
use super::params::{Params, kind_of, put, unknown_param};
use super::raw::{RawFile, RawMatrix};

/// Most jobs one `[[matrix]]` (and one campaign) may expand to.
pub(super) const MAX_JOBS: u64 = 100_000;

/// One set of parameter assignments: a value of one axis (one key, or one zip group's keys).
type Assignment = Vec<(String, Spanned<Value>)>;

/// One parameter row per job, with the span of the table that made it (for errors): every
/// matrix, first to last, then every `[[job]]`, in file order.
pub(super) fn job_rows(ctx: &Ctx, raw: &RawFile) -> Result<Vec<(Params, Span)>, CampaignError> {
    let mut rows = Vec::new();
    for m in &raw.matrix {
        for c in expand(ctx, m.get_ref(), m.span())? {
            rows.push((checked(ctx, &c)?, m.span()));
        }
        if rows.len() as u64 > MAX_JOBS {
            return Err(ctx.err(Some(m.span()), format!("the campaign expands to {} jobs or more, more than {MAX_JOBS}", rows.len())));
        }
    }
    for j in &raw.job {
        let c: Assignment = j.get_ref().iter().map(|(k, v)| (k.clone(), v.clone())).collect();
        rows.push((checked(ctx, &c)?, j.span()));
    }
    if rows.len() as u64 > MAX_JOBS {
        return Err(ctx.err(None, format!("the campaign expands to {} jobs, more than {MAX_JOBS}", rows.len())));
    }
    Ok(rows)
}

/// Each parameter checked for its kind and range, at the value that set it.
fn checked(ctx: &Ctx, c: &Assignment) -> Result<Params, CampaignError> {
    let mut p = Params::new();
    for (k, v) in c {
        put(ctx, &mut p, k, v)?;
    }
    Ok(p)
}

/// The jobs of one matrix: its axes (keys in alphabetical order, then zip groups as written)
/// and their cartesian product, first axis outermost.
fn expand(ctx: &Ctx, m: &RawMatrix, span: Span) -> Result<Vec<Assignment>, CampaignError> {
    // Each axis: its list of assignment sets.
    let mut axes: Vec<Vec<Assignment>> = Vec::new();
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
                return Err(ctx.err(Some(v.span()), unknown_param(k)));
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
    // Counted before it is built: a few long lists multiply into more jobs than any
    // machine holds.
    let count = axes.iter().fold(1u64, |n, a| n.saturating_mul(a.len() as u64));
    if count > MAX_JOBS {
        let lens: Vec<String> = axes.iter().map(|a| a.len().to_string()).collect();
        return Err(ctx.err(
            Some(span),
            format!("this matrix expands to {count} jobs ({}), more than {MAX_JOBS}", lens.join(" × ")),
        ));
    }
    // Cartesian product, first axis outermost.
    let mut combos: Vec<Assignment> = vec![vec![]];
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
    Ok(combos)
}

/// Values of one matrix axis (a scalar is a one-element list).
fn axis_values(v: &Spanned<Value>) -> Vec<Spanned<Value>> {
    match v.get_ref() {
        Value::Array(a) => a.iter().map(|x| Spanned::new(v.span(), x.clone())).collect(),
        x => vec![Spanned::new(v.span(), x.clone())],
    }
}
