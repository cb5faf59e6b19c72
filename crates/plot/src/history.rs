//! One job's extracts as figures: any columns against another ([`extracts`]), and the
//! thesis's history figures — stress ratio and volumetric strain over εt, the anisotropy
//! coefficients beside the measured a_σ and ½(a + a_n + a_t) (3.47), the principal directions
//! θσ, θa, θf, and the packing: γ against e, m_v against γ/(1+e) (5.1).
//!
//! Columns are read by name from the extracts table; a figure shows the columns it knows
//! that are present (so the columns of a newer database appear, an older one still draws).

use disco_runner::table::Table;

use crate::chart::{Grid, Level, Line, Panel};
use crate::style::{number, palette};
use crate::{Result, data_err};

/// Columns computed here from stored ones (names usable with `--x`/`--y`).
pub const DERIVED: &[(&str, &str)] = &[
    ("sin_phi", "sin φ = |σt/σn| (5.5)"),
    ("phi_deg", "φ = asin |σt/σn|, degrees"),
    ("half_sum_a", "½(a + a_n + a_t) (3.47)"),
    ("gamma_per_1pe", "γ/(1+e)"),
];

fn column(t: &Table, name: &str) -> Option<usize> {
    t.columns.iter().position(|c| c == name)
}

/// Values of a stored column, by row (`None` for a missing value or column).
fn stored(t: &Table, name: &str) -> Option<Vec<Option<f64>>> {
    let i = column(t, name)?;
    Some(t.rows.iter().map(|r| r.get(i).and_then(number)).collect())
}

fn zip2(a: Vec<Option<f64>>, b: Vec<Option<f64>>, f: impl Fn(f64, f64) -> Option<f64>) -> Vec<Option<f64>> {
    a.into_iter().zip(b).map(|(a, b)| a.zip(b).and_then(|(a, b)| f(a, b))).collect()
}

/// The values of a stored or derived column, by row; `None` if the table cannot give it.
pub fn values(t: &Table, name: &str) -> Option<Vec<Option<f64>>> {
    if let Some(v) = stored(t, name) {
        return Some(v);
    }
    let ratio = || zip2(stored(t, "sigma_t")?, stored(t, "sigma_n")?, |st, sn| (sn != 0.0).then(|| (st / sn).abs())).into();
    match name {
        "sin_phi" => ratio(),
        "phi_deg" => Some(ratio()?.into_iter().map(|s| s.filter(|s| *s <= 1.0).map(|s| s.asin().to_degrees())).collect()),
        "half_sum_a" => {
            let (a, an, at) = (stored(t, "a")?, stored(t, "a_n")?, stored(t, "a_t")?);
            Some(a.into_iter().zip(an).zip(at).map(|((a, n), t)| Some(0.5 * (a? + n? + t?))).collect())
        }
        "gamma_per_1pe" => Some(zip2(stored(t, "gamma")?, stored(t, "void_ratio")?, |g, e| Some(g / (1.0 + e)))),
        _ => None,
    }
}

/// An axis label for a column: the quantity's name and symbol for the common ones.
pub fn describe(name: &str) -> String {
    match name {
        "eps_t" => "deviatoric strain εt".into(),
        "eps_n" => "volumetric strain εn (dilation > 0)".into(),
        "sin_phi" => "sin φ = |σt/σn|".into(),
        "phi_deg" => "φ (degrees)".into(),
        "void_ratio" => "void ratio e".into(),
        "gamma" => "coordination number γ".into(),
        "cycle" => "cycle".into(),
        other => other.to_string(),
    }
}

/// Every name [`values`] accepts for this table.
pub fn column_names(t: &Table) -> Vec<String> {
    let mut c = t.columns.clone();
    for (d, _) in DERIVED {
        if !c.iter().any(|x| x == d) && values(t, d).is_some() {
            c.push(d.to_string());
        }
    }
    c
}

fn pairs(x: &[Option<f64>], y: &[Option<f64>]) -> Vec<(Option<f64>, Option<f64>)> {
    x.iter().copied().zip(y.iter().copied()).collect()
}

fn label_of(name: &str) -> String {
    match name {
        "sin_phi" => "sin_phi = |σt/σn|".into(),
        _ => name.to_string(),
    }
}

/// Each `ys` column against `x`, one line with a marker per extract (extracts missing either
/// value break the line). Every name is checked before drawing.
pub fn extracts(t: &Table, x: &str, ys: &[String], caption: &str) -> Result<Grid> {
    if ys.is_empty() {
        return data_err("give at least one column to plot (--y)");
    }
    let get = |name: &str| {
        values(t, name).ok_or_else(|| {
            crate::PlotError::Data(format!(
                "unknown extract column `{name}`; valid columns: {}",
                column_names(t).join(", ")
            ))
        })
    };
    let xs = get(x)?;
    let series: Vec<(&String, Vec<Option<f64>>)> = ys.iter().map(|y| Ok((y, get(y)?))).collect::<Result<_>>()?;
    if t.rows.is_empty() {
        return data_err("the job has no extracts yet");
    }
    if xs.iter().all(Option::is_none) {
        return data_err(format!("column `{x}` has no values in this job's extracts"));
    }
    let colors = palette(series.len());
    let mut panel = Panel::new(caption, x, ys.join(", "));
    for ((name, v), c) in series.iter().zip(colors) {
        let line = Line::new(label_of(name), c, &pairs(&xs, v)).markers(2);
        if line.is_empty() {
            return data_err(format!("column `{name}` has no values in this job's extracts (where `{x}` has one)"));
        }
        panel.lines.push(line);
    }
    Ok(Grid::single(panel, (800, 560)))
}

/// What the history figures know about the job beyond its extracts.
#[derive(Debug, Clone, Default)]
pub struct JobFacts {
    /// Steady state: φ_∞ (degrees), its standard error where stored, and the εt window.
    pub phi_inf_deg: Option<f64>,
    pub phi_inf_se_deg: Option<f64>,
    pub eps_t_window: Option<(f64, f64)>,
}

fn line(t: &Table, x: &[Option<f64>], name: &str, label: &str, color: plotters::style::RGBColor) -> Option<Line> {
    let y = values(t, name)?;
    let l = Line::new(label, color, &pairs(x, &y));
    (!l.is_empty()).then_some(l)
}

fn degrees(v: Option<Vec<Option<f64>>>) -> Option<Vec<Option<f64>>> {
    Some(v?.into_iter().map(|x| x.map(f64::to_degrees)).collect())
}

/// sin φ against εt, with φ_∞ (and its error band where known) over the steady window.
pub fn stress_ratio(t: &Table, facts: &JobFacts) -> Panel {
    let c = palette(2);
    let x = values(t, "eps_t").unwrap_or_default();
    let mut p = Panel::new("Stress ratio", "deviatoric strain εt", "sin φ = |σt/σn|");
    p.lines.extend(line(t, &x, "sin_phi", "sin φ", c[0]));
    if let Some(phi) = facts.phi_inf_deg {
        let s = phi.to_radians().sin();
        let se = facts.phi_inf_se_deg.map(|d| (phi + d).to_radians().sin() - s).unwrap_or(0.0);
        let label = match facts.phi_inf_se_deg {
            Some(d) => format!("sin φ_∞ (φ_∞ = {phi:.1} ± {d:.1}°)"),
            None => format!("sin φ_∞ (φ_∞ = {phi:.1}°)"),
        };
        p.levels.push(Level { label, color: c[1], y: s, half_width: se, x: facts.eps_t_window });
    }
    p
}

/// Volumetric strain εn = ε11 + ε22 (4.18; tension positive, so dilation is up) over εt.
pub fn volumetric(t: &Table) -> Panel {
    let x = values(t, "eps_t").unwrap_or_default();
    let mut p = Panel::new("Volumetric strain", "deviatoric strain εt", "εn = ε11 + ε22 (dilation > 0)");
    p.lines.extend(line(t, &x, "eps_n", "εn", palette(1)[0]));
    p
}

/// a, a_n, a_t, the measured a_σ = σt/σn and ½(a + a_n + a_t) (3.47) over εt.
pub fn anisotropy(t: &Table) -> Panel {
    let c = palette(7);
    let x = values(t, "eps_t").unwrap_or_default();
    let mut p = Panel::new("Anisotropy (3.47)", "deviatoric strain εt", "coefficient");
    p.lines.extend(line(t, &x, "a", "a (contact normals)", c[0]));
    p.lines.extend(line(t, &x, "a_n", "a_n (normal forces)", c[1]));
    p.lines.extend(line(t, &x, "a_t", "a_t (shear forces)", c[2]));
    p.lines.extend(line(t, &x, "sin_phi", "a_σ = |σt/σn| measured", c[6]).map(|l| l.markers(2)));
    p.lines.extend(line(t, &x, "half_sum_a", "½(a + a_n + a_t)", c[3]).map(Line::dashed));
    if let Some(l) = line(t, &x, "a_sigma_pred", "a_σ predicted (3.46)", c[4]) {
        p.lines.push(l.dashed());
    }
    p.y_from_zero = true;
    p
}

/// Principal directions θσ, θa, θf (and θt) in degrees over εt.
pub fn directions(t: &Table) -> Panel {
    let c = palette(4);
    let x = values(t, "eps_t").unwrap_or_default();
    let mut p = Panel::new("Principal directions", "deviatoric strain εt", "angle (degrees; most compressive = θσ + 90°)");
    for (k, (name, label)) in
        [("theta_sigma", "θσ (major principal stress, tension +)"), ("theta_a", "θa (contact normals)"), ("theta_f", "θf (normal forces)"), ("theta_t", "θt (shear forces)")]
            .into_iter()
            .enumerate()
    {
        if let Some(y) = degrees(stored(t, name)) {
            let l = Line::new(label, c[k], &pairs(&x, &y));
            if !l.is_empty() {
                p.lines.push(if k == 3 { l.dashed() } else { l });
            }
        }
    }
    p.y_range = Some(0.0..180.0);
    p
}

/// γ against e, in extract order.
pub fn coordination(t: &Table) -> Panel {
    let mut p = Panel::new("Coordination and void ratio", "void ratio e", "coordination number γ");
    if let (Some(e), Some(g)) = (values(t, "void_ratio"), values(t, "gamma")) {
        let l = Line::new("γ", palette(1)[0], &pairs(&e, &g)).markers(2);
        if !l.is_empty() {
            p.lines.push(l);
        }
    }
    if let (Some(e), Some(g)) = (values(t, "void_ratio"), values(t, "gamma_all")) {
        let l = Line::new("γ, every interior disc", palette(2)[1], &pairs(&e, &g)).markers(2).dashed();
        if !l.is_empty() {
            p.lines.push(l);
        }
    }
    p
}

/// m_v against γ/(1+e), with (5.1)'s line m_v = γ/(π l̄0² (1+e)) for the mean l̄0.
pub fn density(t: &Table) -> Panel {
    let c = palette(2);
    let mut p = Panel::new("Contact density (5.1)", "γ/(1+e)", "contact density m_v");
    let (Some(x), Some(m)) = (values(t, "gamma_per_1pe"), values(t, "m_v")) else { return p };
    let l = Line::new("m_v measured", c[0], &pairs(&x, &m)).markers(2);
    if l.is_empty() {
        return p;
    }
    let l0: Vec<f64> = values(t, "l0").unwrap_or_default().into_iter().flatten().collect();
    let xs: Vec<f64> = l.points().map(|p| p.0).collect();
    p.lines.push(l);
    if !l0.is_empty() {
        let l0 = l0.iter().sum::<f64>() / l0.len() as f64;
        let (lo, hi) = xs.iter().fold((f64::MAX, f64::MIN), |(a, b), &v| (a.min(v), b.max(v)));
        let f = |x: f64| x / (std::f64::consts::PI * l0 * l0);
        let label = format!("(5.1) with mean l̄0 = {}", crate::style::short(l0));
        p.lines.push(Line::new(label, c[1], &[(Some(lo), Some(f(lo))), (Some(hi), Some(f(hi)))]).dashed());
    }
    p
}

/// The job's history figures that have data, two per row.
pub fn sheet(t: &Table, facts: &JobFacts, caption: &str) -> Result<Grid> {
    if t.rows.is_empty() {
        return data_err("the job has no extracts yet");
    }
    let panels: Vec<Panel> = [stress_ratio(t, facts), volumetric(t), anisotropy(t), directions(t), coordination(t), density(t)]
        .into_iter()
        .filter(Panel::has_data)
        .collect();
    if panels.is_empty() {
        return data_err("none of the history figures has data in this job's extracts");
    }
    Ok(Grid { caption: caption.to_string(), panels, cols: 2, panel: (560, 380) })
}

/// One of the history figures by name, alone.
pub fn named(t: &Table, which: &str, facts: &JobFacts, caption: &str) -> Result<Grid> {
    let mut p = match which {
        "stress-ratio" => stress_ratio(t, facts),
        "volumetric" => volumetric(t),
        "anisotropy" => anisotropy(t),
        "directions" => directions(t),
        "coordination" => coordination(t),
        "density" => density(t),
        _ => return data_err(format!("no history figure `{which}`")),
    };
    if !p.has_data() {
        return data_err(format!("the job's extracts have no data for the {which} figure"));
    }
    p.title = format!("{} — {caption}", p.title);
    Ok(Grid::single(p, (800, 560)))
}
