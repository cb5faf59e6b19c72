//! SVG plots of result tables (the [`Table`]s of `disco_runner::query`): the friction-angle
//! figure (φ_max and φ_∞ against φμ = atan μ) and extract histories (any columns against any
//! other). Tables in, SVG text out; `cmd_plot.rs` reads the database and writes the file.
//!
//! Text needs no font: plotters is built without `ttf`/`ab_glyph`, so it estimates label sizes
//! itself and the SVG names the `sans-serif` family for the viewer to render.

use anyhow::{Context, Result, bail};
use disco_runner::table::Table;
use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use serde_json::Value;

const SIZE: (u32, u32) = (800, 560);
const FONT: &str = "sans-serif";
/// Data markers; legend markers are drawn smaller ([`LEGEND_MARKER`]).
const MARKER: u32 = 4;
const LEGEND_MARKER: u32 = 3;
/// Okabe–Ito colours (distinguishable with colour-blindness), yellow left out (white paper).
const COLORS: [RGBColor; 7] = [
    RGBColor(0, 114, 178),
    RGBColor(213, 94, 0),
    RGBColor(0, 158, 115),
    RGBColor(204, 121, 167),
    RGBColor(230, 159, 0),
    RGBColor(86, 180, 233),
    RGBColor(0, 0, 0),
];

const PHI_MU_LABEL: &str = "interparticle friction angle φμ = atan μ (degrees)";
const PHI_LABEL: &str = "macroscopic friction angle φ (degrees)";

/// Extract column computed here, not stored: the stress ratio sin φ = |σt/σn| (5.5, as in
/// the runner's `summary.rs`).
const SIN_PHI: &str = "sin_phi";

fn column(t: &Table, name: &str) -> Option<usize> {
    t.columns.iter().position(|c| c == name)
}

/// A finite number from a cell (booleans as 0/1); anything else is a missing value.
fn number(v: &Value) -> Option<f64> {
    match v {
        Value::Number(n) => n.as_f64().filter(|x| x.is_finite()),
        Value::Bool(b) => Some(if *b { 1.0 } else { 0.0 }),
        _ => None,
    }
}

fn cell(row: &[Value], i: usize) -> Option<f64> {
    row.get(i).and_then(number)
}

/// Axis range over `values`, padded by 5% (from 0 if `from_zero` and all values are ≥ 0).
fn range(values: impl Iterator<Item = f64>, from_zero: bool) -> std::ops::Range<f64> {
    let (mut lo, mut hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| (l.min(v), h.max(v)));
    if !lo.is_finite() || !hi.is_finite() {
        return 0.0..1.0;
    }
    if from_zero && lo >= 0.0 {
        lo = 0.0;
    }
    let span = hi - lo;
    let pad = if span > 0.0 {
        0.05 * span
    } else if hi != 0.0 {
        0.1 * hi.abs()
    } else {
        1.0
    };
    if !(from_zero && lo == 0.0) {
        lo -= pad;
    }
    hi += pad;
    lo..hi
}

/// Tick labels without float noise: 4 decimals at most, exponent form for large/small values.
fn tick(v: &f64) -> String {
    let trim = |s: String| {
        if s.contains('.') { s.trim_end_matches('0').trim_end_matches('.').to_string() } else { s }
    };
    let a = v.abs();
    if a < 1e-12 {
        "0".into()
    } else if !(1e-3..1e5).contains(&a) {
        let s = format!("{v:.3e}");
        match s.split_once('e') {
            Some((m, e)) => format!("{}e{e}", trim(m.to_string())),
            None => s,
        }
    } else {
        trim(format!("{v:.4}"))
    }
}

/// The place (of `order`, earlier first on ties) where the legend covers the least data.
/// `lines` are the drawn polylines (a lone point is a line of one), sampled along each
/// segment; the legend's size is estimated from its labels as plotters lays it out (13 px
/// text, 30 px icon, margins) in a plotting area of about the canvas less its label areas.
fn legend_corner(
    lines: &[&[(f64, f64)]],
    labels: &[String],
    xr: &std::ops::Range<f64>,
    yr: &std::ops::Range<f64>,
    order: &[SeriesLabelPosition],
) -> SeriesLabelPosition {
    let (area_w, area_h) = (f64::from(SIZE.0) - 110.0, f64::from(SIZE.1) - 130.0);
    let chars = labels.iter().map(|l| l.chars().count()).max().unwrap_or(0) as f64;
    let fx = ((chars * 7.0 + 60.0) / area_w).min(0.9);
    let fy = ((labels.len() as f64 * 18.0 + 20.0) / area_h).min(0.9);
    let norm = |p: (f64, f64)| ((p.0 - xr.start) / (xr.end - xr.start), (p.1 - yr.start) / (yr.end - yr.start));
    let mut samples = Vec::new();
    for l in lines {
        samples.extend(l.first().map(|&p| norm(p)));
        for s in l.windows(2) {
            let (a, b) = (norm(s[0]), norm(s[1]));
            samples.extend((1..=8).map(|k| {
                let t = f64::from(k) / 8.0;
                (a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1))
            }));
        }
    }
    // The legend's box in unit coordinates of the plotting area, for each position.
    let span = |at: u8, f: f64| match at {
        0 => (0.0, f),
        1 => (0.5 - f / 2.0, 0.5 + f / 2.0),
        _ => (1.0 - f, 1.0),
    };
    let covered = |c: &SeriesLabelPosition| {
        use SeriesLabelPosition as P;
        let (h, v) = match c {
            P::UpperLeft => (0, 2),
            P::UpperMiddle => (1, 2),
            P::UpperRight => (2, 2),
            P::MiddleLeft => (0, 1),
            P::MiddleRight => (2, 1),
            P::LowerLeft => (0, 0),
            P::LowerMiddle => (1, 0),
            P::LowerRight => (2, 0),
            _ => (1, 1),
        };
        let ((x0, x1), (y0, y1)) = (span(h, fx), span(v, fy));
        samples.iter().filter(|(u, v)| (x0..=x1).contains(u) && (y0..=y1).contains(v)).count()
    };
    // Fewest covered samples; ties go to the earlier place in `order`.
    order.iter().min_by_key(|c| covered(c)).cloned().unwrap_or(SeriesLabelPosition::UpperLeft)
}

fn canvas(svg: &mut String) -> Result<DrawingArea<SVGBackend<'_>, Shift>> {
    let root = SVGBackend::with_string(svg, SIZE).into_drawing_area();
    root.fill(&WHITE)?;
    Ok(root)
}

type Chart<'a, 'b> = ChartContext<'a, SVGBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// A captioned chart over `xr` × `yr` with its axes and their descriptions drawn (the layout
/// both plots share; `y_area` is the width left for the y tick labels).
fn axes<'a, 'b>(
    root: &'a DrawingArea<SVGBackend<'b>, Shift>,
    caption: &str,
    xr: std::ops::Range<f64>,
    yr: std::ops::Range<f64>,
    y_area: u32,
    x_desc: &str,
    y_desc: &str,
) -> Result<Chart<'a, 'b>> {
    let mut chart = ChartBuilder::on(root)
        .caption(caption, (FONT, 20))
        .margin(16)
        .x_label_area_size(50)
        .y_label_area_size(y_area)
        .build_cartesian_2d(xr, yr)?;
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc(y_desc)
        .x_label_formatter(&tick)
        .y_label_formatter(&tick)
        .label_style((FONT, 13))
        .axis_desc_style((FONT, 15))
        .light_line_style(WHITE.mix(0.0))
        .draw()?;
    Ok(chart)
}

/// The legend box, at `corner`.
fn legend<'a, 'b: 'a>(chart: &mut Chart<'a, 'b>, corner: SeriesLabelPosition) -> Result<()> {
    chart
        .configure_series_labels()
        .position(corner)
        .label_font((FONT, 13))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.4))
        .draw()?;
    Ok(())
}

/// One load path (and stiffness, when the table has several) of the friction-angle figure.
struct Group {
    label: String,
    max: Vec<(f64, f64)>,
    inf: Vec<(f64, f64)>,
}

/// The friction-angle figure from the `friction-angles` table: φ_max (filled circles) and φ_∞
/// (triangles; rows without φ_∞ are left out) against φμ in degrees, one colour per load path,
/// and per stiffness kn·r too when the table has more than one.
pub fn friction_angles_svg(t: &Table, caption: &str) -> Result<String> {
    let need = |c: &str| column(t, c).with_context(|| format!("the friction-angles table has no `{c}` column"));
    let (ix, imax, iinf) = (need("phi_mu_deg")?, need("phi_max_deg")?, need("phi_inf_deg")?);
    let (ipath, ikn) = (column(t, "load_path"), column(t, "kn_r"));
    if t.rows.is_empty() {
        bail!("there are no jobs in the database");
    }
    let mut stiffnesses: Vec<f64> = Vec::new();
    for r in &t.rows {
        if let Some(k) = ikn.and_then(|i| cell(r, i))
            && !stiffnesses.contains(&k)
        {
            stiffnesses.push(k);
        }
    }
    let mut groups: Vec<Group> = Vec::new();
    for r in &t.rows {
        let Some(x) = cell(r, ix) else { continue };
        let mut label = match ipath.and_then(|i| r.get(i)) {
            Some(Value::String(s)) => s.clone(),
            _ => "(no load path)".to_string(),
        };
        if stiffnesses.len() > 1 {
            match ikn.and_then(|i| cell(r, i)) {
                Some(k) => label.push_str(&format!(", kn·r = {k:e}")),
                None => label.push_str(", kn·r unknown"),
            }
        }
        let g = match groups.iter().position(|g| g.label == label) {
            Some(i) => &mut groups[i],
            None => {
                groups.push(Group { label, max: Vec::new(), inf: Vec::new() });
                groups.last_mut().context("group just added")?
            }
        };
        if let Some(y) = cell(r, imax) {
            g.max.push((x, y));
        }
        if let Some(y) = cell(r, iinf) {
            g.inf.push((x, y));
        }
    }
    groups.retain(|g| !g.max.is_empty() || !g.inf.is_empty());
    if groups.is_empty() {
        bail!("none of the {} jobs has friction angles yet (they come with `done`: see `disco status`)", t.rows.len());
    }
    for g in &mut groups {
        g.max.sort_by(|a, b| a.0.total_cmp(&b.0));
        g.inf.sort_by(|a, b| a.0.total_cmp(&b.0));
    }
    let points = || groups.iter().flat_map(|g| g.max.iter().chain(&g.inf));
    let (xr, yr) = (range(points().map(|p| p.0), true), range(points().map(|p| p.1), true));
    let one = groups.len() == 1;
    let name = |q: &str, g: &Group| if one { q.to_string() } else { format!("{q}, {}", g.label) };
    let mut labels = Vec::new();
    for g in &groups {
        if !g.max.is_empty() {
            labels.push(name("φ_max", g));
        }
        if !g.inf.is_empty() {
            labels.push(name("φ_∞", g));
        }
    }
    let lines: Vec<&[(f64, f64)]> = groups.iter().flat_map(|g| [g.max.as_slice(), g.inf.as_slice()]).collect();
    use SeriesLabelPosition as P;
    let corner = legend_corner(
        &lines,
        &labels,
        &xr,
        &yr,
        &[
            P::UpperLeft,
            P::LowerRight,
            P::UpperRight,
            P::LowerLeft,
            P::MiddleLeft,
            P::UpperMiddle,
            P::LowerMiddle,
            P::MiddleRight,
            P::MiddleMiddle,
        ],
    );

    let mut svg = String::new();
    {
        let root = canvas(&mut svg)?;
        let mut chart = axes(&root, caption, xr, yr, 60, PHI_MU_LABEL, PHI_LABEL)?;
        for (g, &color) in groups.iter().zip(COLORS.iter().cycle()) {
            if !g.max.is_empty() {
                if g.max.len() > 1 {
                    chart.draw_series(std::iter::once(PathElement::new(g.max.clone(), color.stroke_width(2))))?;
                }
                chart
                    .draw_series(g.max.iter().map(|&p| Circle::new(p, MARKER, color.filled())))?
                    .label(name("φ_max", g))
                    .legend(move |(x, y)| {
                        EmptyElement::at((x, y))
                            + PathElement::new(vec![(0, 0), (20, 0)], color.stroke_width(2))
                            + Circle::new((10, 0), LEGEND_MARKER, color.filled())
                    });
            }
            if !g.inf.is_empty() {
                let faint = color.mix(0.6);
                if g.inf.len() > 1 {
                    chart.draw_series(std::iter::once(PathElement::new(g.inf.clone(), faint.stroke_width(1))))?;
                }
                chart
                    .draw_series(g.inf.iter().map(|&p| TriangleMarker::new(p, MARKER + 1, color.filled())))?
                    .label(name("φ_∞", g))
                    .legend(move |(x, y)| {
                        EmptyElement::at((x, y))
                            + PathElement::new(vec![(0, 0), (20, 0)], faint.stroke_width(1))
                            + TriangleMarker::new((10, 0), LEGEND_MARKER + 1, color.filled())
                    });
            }
        }
        legend(&mut chart, corner)?;
        root.present()?;
    }
    Ok(svg)
}

/// The columns `extracts_svg` accepts: the table's, then [`SIN_PHI`] (derived).
fn extract_columns(t: &Table) -> Vec<String> {
    let mut c = t.columns.clone();
    if !c.iter().any(|c| c == SIN_PHI) {
        c.push(SIN_PHI.to_string());
    }
    c
}

/// The values of extract column `name`, one per row (`None` where missing).
fn extract_values(t: &Table, name: &str) -> Result<Vec<Option<f64>>> {
    if let Some(i) = column(t, name) {
        return Ok(t.rows.iter().map(|r| cell(r, i)).collect());
    }
    if name == SIN_PHI
        && let (Some(i_t), Some(i_n)) = (column(t, "sigma_t"), column(t, "sigma_n"))
    {
        return Ok(t
            .rows
            .iter()
            .map(|r| match (cell(r, i_t), cell(r, i_n)) {
                (Some(st), Some(sn)) if sn != 0.0 => Some((st / sn).abs()),
                _ => None,
            })
            .collect());
    }
    bail!("unknown extract column `{name}`; valid columns: {}", extract_columns(t).join(", "))
}

/// One `--y` column of an extract plot: its points, and the runs of consecutive extracts
/// that have both values (the lines drawn).
struct Series<'a> {
    name: &'a str,
    points: Vec<(f64, f64)>,
    runs: Vec<Vec<(f64, f64)>>,
}

/// Extract history: each `ys` column against `x`, one line with a marker per extract
/// (extracts missing either value break the line). Every name is checked before drawing.
pub fn extracts_svg(t: &Table, x: &str, ys: &[String], caption: &str) -> Result<String> {
    if ys.is_empty() {
        bail!("give at least one column to plot (--y)");
    }
    let xs = extract_values(t, x)?;
    let series: Vec<(&str, Vec<Option<f64>>)> =
        ys.iter().map(|y| Ok((y.as_str(), extract_values(t, y)?))).collect::<Result<_>>()?;
    if t.rows.is_empty() {
        bail!("the job has no extracts yet");
    }
    if xs.iter().all(Option::is_none) {
        bail!("column `{x}` has no values in this job's extracts");
    }
    // Per series: its points and the runs of consecutive extracts that have both values.
    let mut drawn: Vec<Series> = Vec::new();
    for (name, vals) in &series {
        let (mut pts, mut runs, mut run) = (Vec::new(), Vec::new(), Vec::new());
        for (xv, yv) in xs.iter().zip(vals) {
            match (xv, yv) {
                (Some(a), Some(b)) => {
                    pts.push((*a, *b));
                    run.push((*a, *b));
                }
                _ if !run.is_empty() => runs.push(std::mem::take(&mut run)),
                _ => {}
            }
        }
        if !run.is_empty() {
            runs.push(run);
        }
        if pts.is_empty() {
            bail!("column `{name}` has no values in this job's extracts (where `{x}` has one)");
        }
        drawn.push(Series { name, points: pts, runs });
    }
    let all = || drawn.iter().flat_map(|d| d.points.iter());
    let (xr, yr) = (range(all().map(|p| p.0), false), range(all().map(|p| p.1), false));
    let y_desc = ys.join(", ");
    let label = |name: &str| if name == SIN_PHI { "sin_phi = |σt/σn|".to_string() } else { name.to_string() };
    let labels: Vec<String> = drawn.iter().map(|d| label(d.name)).collect();
    let lines: Vec<&[(f64, f64)]> = drawn.iter().flat_map(|d| d.runs.iter().map(Vec::as_slice)).collect();
    use SeriesLabelPosition as P;
    let corner = legend_corner(
        &lines,
        &labels,
        &xr,
        &yr,
        &[
            P::LowerRight,
            P::UpperRight,
            P::UpperLeft,
            P::LowerLeft,
            P::MiddleRight,
            P::MiddleLeft,
            P::UpperMiddle,
            P::LowerMiddle,
            P::MiddleMiddle,
        ],
    );

    let mut svg = String::new();
    {
        let root = canvas(&mut svg)?;
        let mut chart = axes(&root, caption, xr, yr, 70, x, &y_desc)?;
        for (d, &color) in drawn.iter().zip(COLORS.iter().cycle()) {
            for run in d.runs.iter().filter(|r| r.len() > 1) {
                chart.draw_series(std::iter::once(PathElement::new(run.clone(), color.stroke_width(2))))?;
            }
            chart
                .draw_series(d.points.iter().map(|&p| Circle::new(p, 2, color.filled())))?
                .label(label(d.name))
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
        }
        legend(&mut chart, corner)?;
        root.present()?;
    }
    Ok(svg)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn extracts_table() -> Table {
        Table {
            columns: ["cycle", "eps_t", "sigma_n", "sigma_t", "void_ratio"].iter().map(|s| s.to_string()).collect(),
            rows: vec![
                vec![json!(0), json!(0.0), json!(-2.0e6), json!(0.0), json!(0.20)],
                vec![json!(1000), json!(0.01), json!(-2.0e6), json!(6.0e5), json!(0.21)],
                vec![json!(2000), Value::Null, json!(-2.0e6), json!(8.0e5), json!(0.22)],
                vec![json!(3000), json!(0.03), json!(-2.0e6), json!(8.4e5), json!(0.23)],
            ],
        }
    }

    #[test]
    fn sin_phi_is_the_absolute_stress_ratio() {
        let v = extract_values(&extracts_table(), SIN_PHI).unwrap();
        assert_eq!(v, vec![Some(0.0), Some(0.3), Some(0.4), Some(0.42)]);
    }

    #[test]
    fn an_unknown_column_lists_the_valid_ones() {
        let err = extracts_svg(&extracts_table(), "eps_t", &["sin_phi".into(), "nope".into()], "t").unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("`nope`"), "{msg}");
        assert!(msg.contains("cycle, eps_t, sigma_n, sigma_t, void_ratio, sin_phi"), "{msg}");
    }

    #[test]
    fn a_missing_value_breaks_the_line_and_drops_the_point() {
        let svg = extracts_svg(&extracts_table(), "eps_t", &["void_ratio".into()], "t").unwrap();
        // Rows 0–1 form a line, row 3 stands alone (row 2 has no eps_t): one series line
        // (2 points) plus the legend's, three markers.
        assert_eq!(svg.matches("<circle").count(), 3);
        let series: Vec<&str> = svg.split("<polyline").filter(|t| t.contains("stroke-width=\"2\"")).collect();
        assert_eq!(series.len(), 2);
        assert!(series.iter().all(|t| t.split("/>").next().unwrap_or("").matches(',').count() == 2));
    }

    fn friction_table(rows: &[(&str, f64, Option<f64>, Option<f64>)]) -> Table {
        let columns = ["job", "load_path", "mu", "phi_mu_deg", "kn_r", "phi_max_deg", "phi_inf_deg"];
        Table {
            columns: columns.iter().map(|s| s.to_string()).collect(),
            rows: rows
                .iter()
                .enumerate()
                .map(|(i, &(path, kn_r, max, inf))| {
                    let mu = 0.1 * (i + 1) as f64;
                    vec![
                        json!(format!("j{i}")),
                        json!(path),
                        json!(mu),
                        json!(mu.atan().to_degrees()),
                        json!(kn_r),
                        json!(max),
                        json!(inf),
                    ]
                })
                .collect(),
        }
    }

    #[test]
    fn several_stiffnesses_are_told_apart_in_the_legend() {
        let t = friction_table(&[
            ("p", 3.75e10, Some(20.0), Some(18.0)),
            ("p", 3.75e10, Some(24.0), None),
            ("p", 3.75e11, Some(22.0), Some(19.0)),
        ]);
        let svg = friction_angles_svg(&t, "t").unwrap();
        for label in
            ["φ_max, p, kn·r = 3.75e10", "φ_∞, p, kn·r = 3.75e10", "φ_max, p, kn·r = 3.75e11", "φ_∞, p, kn·r = 3.75e11"]
        {
            assert!(svg.contains(label), "{label}");
        }
        assert_eq!(svg.matches(&format!("r=\"{MARKER}\"")).count(), 3);
        // One stiffness: the path alone names the series.
        let svg =
            friction_angles_svg(&friction_table(&[("p", 1.0, Some(20.0), None), ("q", 1.0, Some(21.0), None)]), "t")
                .unwrap();
        assert!(svg.contains("φ_max, q") && !svg.contains("kn·r") && !svg.contains("φ_∞"));
    }

    #[test]
    fn friction_angles_need_a_finished_job() {
        let err = friction_angles_svg(&friction_table(&[("p", 1.0, None, None)]), "t").unwrap_err();
        assert!(err.to_string().contains("none of the 1 jobs"), "{err}");
        assert!(friction_angles_svg(&friction_table(&[]), "t").is_err());
    }

    #[test]
    fn ranges_and_ticks() {
        let near = |r: std::ops::Range<f64>, a: f64, b: f64| (r.start - a).abs() < 1e-12 && (r.end - b).abs() < 1e-12;
        assert!(near(range([1.0, 3.0].into_iter(), true), 0.0, 3.15));
        assert!(near(range([1.0, 3.0].into_iter(), false), 0.9, 3.1));
        assert!(near(range([2.0].into_iter(), false), 1.8, 2.2));
        assert!(near(range(std::iter::empty(), false), 0.0, 1.0));
        assert_eq!(tick(&0.30000000000000004), "0.3");
        assert_eq!(tick(&25.0), "25");
        assert_eq!(tick(&-2.0e6), "-2e6");
        assert_eq!(tick(&1.5e-4), "1.5e-4");
        assert_eq!(tick(&0.0), "0");
    }
}
