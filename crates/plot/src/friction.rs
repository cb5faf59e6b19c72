//! The friction-angle figure: φ_max (filled circles) and φ_∞ (triangles, with ± one standard
//! error where the table has `phi_inf_se_deg`) against φμ = atan μ in degrees, one colour per
//! group of comparable jobs: the load path, and the sample and the stiffness kn·r when the
//! table holds more than one (the gap-graded test 501 is not test 1003's sample).

use plotters::coord::Shift;
use plotters::prelude::*;
use serde_json::Value;

use disco_runner::table::Table;

use crate::canvas::Figure;
use crate::style::{self, LEGEND_ORDER, number, palette, px};
use crate::{Result, data_err};

const PHI_MU_LABEL: &str = "interparticle friction angle φμ = atan μ (degrees)";
const PHI_LABEL: &str = "macroscopic friction angle φ (degrees)";
/// Data markers; legend markers are drawn smaller.
const MARKER: f64 = 4.0;
const LEGEND_MARKER: f64 = 3.0;
const SIZE: (u32, u32) = (800, 560);

/// One group of the figure.
#[derive(Debug, Clone)]
struct Group {
    label: String,
    max: Vec<(f64, f64)>,
    /// (φμ, φ_∞, standard error or 0).
    inf: Vec<(f64, f64, f64)>,
}

/// The figure, ready to draw.
#[derive(Debug, Clone)]
pub struct FrictionAngles {
    caption: String,
    groups: Vec<Group>,
}

fn column(t: &Table, name: &str) -> Option<usize> {
    t.columns.iter().position(|c| c == name)
}

fn text(r: &[Value], i: Option<usize>) -> Option<String> {
    match i.and_then(|i| r.get(i)) {
        Some(Value::String(s)) => Some(s.clone()),
        Some(Value::Null) | None => None,
        Some(v) => Some(v.to_string()),
    }
}

/// From the `friction-angles` table (and its optional `sample` column, which names each
/// job's sample; see `data.rs`).
pub fn friction_angles(t: &Table, caption: &str) -> Result<FrictionAngles> {
    let need = |c: &str| {
        column(t, c).ok_or_else(|| crate::PlotError::Data(format!("the friction-angles table has no `{c}` column")))
    };
    let (ix, imax, iinf) = (need("phi_mu_deg")?, need("phi_max_deg")?, need("phi_inf_deg")?);
    let (ipath, ikn, isample, ise) = (column(t, "load_path"), column(t, "kn_r"), column(t, "sample"), column(t, "phi_inf_se_deg"));
    if t.rows.is_empty() {
        return data_err("there are no jobs in the database");
    }
    let distinct = |i: Option<usize>| {
        let mut v: Vec<String> = t.rows.iter().filter_map(|r| text(r, i)).collect();
        v.sort();
        v.dedup();
        v.len()
    };
    let (several_kn, several_samples) = (distinct(ikn) > 1, distinct(isample) > 1);
    let mut groups: Vec<Group> = Vec::new();
    for r in &t.rows {
        let Some(x) = r.get(ix).and_then(number) else { continue };
        let mut label = text(r, ipath).unwrap_or_else(|| "(no load path)".into());
        if several_samples && let Some(s) = text(r, isample) {
            label.push_str(&format!(", {s}"));
        }
        if several_kn {
            match ikn.and_then(|i| r.get(i)).and_then(number) {
                Some(k) => label.push_str(&format!(", kn·r = {k:e}")),
                None => label.push_str(", kn·r unknown"),
            }
        }
        let g = match groups.iter().position(|g| g.label == label) {
            Some(i) => &mut groups[i],
            None => {
                groups.push(Group { label, max: Vec::new(), inf: Vec::new() });
                let n = groups.len() - 1;
                &mut groups[n]
            }
        };
        if let Some(y) = r.get(imax).and_then(number) {
            g.max.push((x, y));
        }
        if let Some(y) = r.get(iinf).and_then(number) {
            let se = ise.and_then(|i| r.get(i)).and_then(number).unwrap_or(0.0);
            g.inf.push((x, y, se));
        }
    }
    groups.retain(|g| !g.max.is_empty() || !g.inf.is_empty());
    if groups.is_empty() {
        return data_err(format!(
            "none of the {} jobs has friction angles yet (they come with `done`: see `disco status`)",
            t.rows.len()
        ));
    }
    for g in &mut groups {
        g.max.sort_by(|a, b| a.0.total_cmp(&b.0));
        g.inf.sort_by(|a, b| a.0.total_cmp(&b.0));
    }
    Ok(FrictionAngles { caption: caption.to_string(), groups })
}

impl FrictionAngles {
    fn name(&self, q: &str, g: &Group) -> String {
        if self.groups.len() == 1 { q.to_string() } else { format!("{q}, {}", g.label) }
    }
}

impl Figure for FrictionAngles {
    fn size(&self) -> (u32, u32) {
        SIZE
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>, k: f64) -> Result<()>
    where
        DB::ErrorType: 'static,
    {
        let groups = &self.groups;
        let xs = groups.iter().flat_map(|g| g.max.iter().map(|p| p.0).chain(g.inf.iter().map(|p| p.0)));
        let ys = groups.iter().flat_map(|g| g.max.iter().map(|p| p.1).chain(g.inf.iter().flat_map(|p| [p.1 - p.2, p.1 + p.2])));
        let (xr, yr) = (style::range(xs, true), style::range(ys, true));
        let mut labels = Vec::new();
        let mut lines: Vec<Vec<(f64, f64)>> = Vec::new();
        for g in groups {
            if !g.max.is_empty() {
                labels.push(self.name("φ_max", g));
            }
            if !g.inf.is_empty() {
                labels.push(self.name("φ_∞", g));
            }
            lines.push(g.max.clone());
            lines.push(g.inf.iter().map(|p| (p.0, p.1)).collect());
        }
        let line_refs: Vec<&[(f64, f64)]> = lines.iter().map(Vec::as_slice).collect();
        use SeriesLabelPosition as P;
        let order = [P::UpperLeft, P::LowerRight, P::UpperRight, P::LowerLeft, P::MiddleLeft, P::UpperMiddle, P::LowerMiddle, P::MiddleRight, P::MiddleMiddle];
        let _ = LEGEND_ORDER;
        let area = (f64::from(SIZE.0) - 110.0, f64::from(SIZE.1) - 130.0);
        let corner = style::legend_corner(&line_refs, &labels, &xr, &yr, area, &order);
        let mut chart = style::axes(root, &self.caption, xr, yr, 60, PHI_MU_LABEL, PHI_LABEL, k)?;
        let (m, lm) = (px(MARKER, k), px(LEGEND_MARKER, k));
        let icon = px(20.0, k) as i32;
        for (g, color) in groups.iter().zip(palette(groups.len())) {
            if !g.max.is_empty() {
                if g.max.len() > 1 {
                    for pts in style::drawable_runs(&chart, &g.max) {
                        chart.draw_series(std::iter::once(PathElement::new(pts, color.stroke_width(px(2.0, k)))))?;
                    }
                }
                let w = px(2.0, k);
                chart.draw_series(g.max.iter().map(|&p| Circle::new(p, m, color.filled())))?.label(self.name("φ_max", g)).legend(
                    move |(x, y)| {
                        EmptyElement::at((x, y))
                            + PathElement::new(vec![(0, 0), (icon, 0)], color.stroke_width(w))
                            + Circle::new((icon / 2, 0), lm, color.filled())
                    },
                );
            }
            if !g.inf.is_empty() {
                let faint = color.mix(0.6);
                let pts: Vec<(f64, f64)> = g.inf.iter().map(|p| (p.0, p.1)).collect();
                if pts.len() > 1 {
                    chart.draw_series(std::iter::once(PathElement::new(pts.clone(), faint.stroke_width(px(1.0, k)))))?;
                }
                // ± one standard error of φ_∞ where known.
                chart.draw_series(g.inf.iter().filter(|p| p.2 > 0.0).map(|p| {
                    ErrorBar::new_vertical(p.0, p.1 - p.2, p.1, p.1 + p.2, color.stroke_width(px(1.0, k)), px(6.0, k))
                }))?;
                let w = px(1.0, k);
                chart.draw_series(pts.iter().map(|&p| TriangleMarker::new(p, m + px(1.0, k), color.filled())))?.label(self.name("φ_∞", g)).legend(
                    move |(x, y)| {
                        EmptyElement::at((x, y))
                            + PathElement::new(vec![(0, 0), (icon, 0)], faint.stroke_width(w))
                            + TriangleMarker::new((icon / 2, 0), lm + 1, color.filled())
                    },
                );
            }
        }
        style::legend(&mut chart, corner, k)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn table(rows: &[(&str, &str, f64, f64)]) -> Table {
        let columns = ["job", "load_path", "phi_mu_deg", "kn_r", "phi_max_deg", "phi_inf_deg", "sample"];
        Table {
            columns: columns.iter().map(|s| s.to_string()).collect(),
            rows: rows
                .iter()
                .enumerate()
                .map(|(i, &(path, sample, mu_deg, phi))| {
                    vec![json!(format!("j{i}")), json!(path), json!(mu_deg), json!(3.75e10), json!(phi), Value::Null, json!(sample)]
                })
                .collect(),
        }
    }

    #[test]
    fn a_job_on_another_sample_is_its_own_series() {
        // Table 5.1's path-1 tests and the gap-graded 501 (same path, μ and kn·r).
        let t = table(&[
            ("path-1", "thesis-1000", 26.57, 26.7),
            ("path-1", "thesis-1000", 14.04, 21.0),
            ("path-1", "gap-graded-500", 26.57, 24.8),
            ("path-2", "thesis-1000", 26.57, 28.4),
        ]);
        let f = friction_angles(&t, "t").unwrap();
        let labels: Vec<&str> = f.groups.iter().map(|g| g.label.as_str()).collect();
        assert_eq!(labels, ["path-1, thesis-1000", "path-1, gap-graded-500", "path-2, thesis-1000"]);
        assert_eq!(f.groups[0].max.len(), 2);
        // One sample only: the label is the load path alone.
        let one = table(&[("path-1", "thesis-1000", 26.57, 26.7), ("path-2", "thesis-1000", 26.57, 28.4)]);
        let f = friction_angles(&one, "t").unwrap();
        assert_eq!(f.groups.iter().map(|g| g.label.as_str()).collect::<Vec<_>>(), ["path-1", "path-2"]);
    }

    #[test]
    fn more_than_seven_series_get_distinct_colours_and_error_bars_come_with_the_column() {
        let rows: Vec<(String, f64)> = (0..9).map(|k| (format!("path-{k}"), 20.0 + k as f64)).collect();
        let mut t = table(&rows.iter().map(|(p, v)| (p.as_str(), "s", 26.57, *v)).collect::<Vec<_>>());
        t.columns.push("phi_inf_se_deg".into());
        let iinf = t.columns.iter().position(|c| c == "phi_inf_deg").unwrap();
        for r in &mut t.rows {
            r[iinf] = json!(19.0);
            r.push(json!(0.8));
        }
        let svg = crate::canvas::svg(&friction_angles(&t, "t").unwrap()).unwrap();
        let mut plain = t.clone();
        for r in &mut plain.rows {
            r.pop();
        }
        plain.columns.pop();
        let without = crate::canvas::svg(&friction_angles(&plain, "t").unwrap()).unwrap();
        let fills: std::collections::BTreeSet<&str> =
            svg.split("<circle").skip(1).filter_map(|c| c.split("fill=\"").nth(1)?.split('"').next()).filter(|f| *f != "none").collect();
        assert_eq!(fills.len(), 9, "nine series, nine colours: {fills:?}");
        // One error bar (a whisker and two caps) per φ_∞ point, only with the column.
        let lines = |s: &str| s.matches("<line").count() + s.matches("<polyline").count();
        assert_eq!(lines(&svg) - lines(&without), 9 * 3);
    }
}
