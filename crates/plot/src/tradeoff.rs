//! The convergence study's cost-against-error figure, from the `disco tradeoff` table: for one
//! case, each variant at x = log10 of its disc-cycles and, per quantity, y = its paired
//! difference from the reference in units of the reference's seed scatter, |Δ| / sd_ref, with
//! ± se/sd_ref bars. Below the line at 1 a variant is within the scatter between samples.
//! Variants are named beside their first quantity's marker.

use std::collections::{BTreeMap, BTreeSet};

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use serde_json::Value;

use disco_runner::table::Table;

use crate::canvas::Figure;
use crate::style::{self, font, number, palette, px};
use crate::{PlotError, Result, data_err};

const MARKER: f64 = 4.0;
const LEGEND_MARKER: f64 = 3.0;
const SIZE: (u32, u32) = (900, 600);

/// One quantity's points: (log10 cost, |Δ|/sd, se/sd, variant).
#[derive(Debug, Clone)]
struct Series {
    name: String,
    points: Vec<(f64, f64, f64, String)>,
}

/// The figure, ready to draw.
#[derive(Debug, Clone)]
pub struct CostError {
    caption: String,
    series: Vec<Series>,
}

impl CostError {
    /// The case drawn.
    pub fn caption(&self) -> &str {
        &self.caption
    }
}

fn column(t: &Table, name: &str) -> Result<usize> {
    t.columns
        .iter()
        .position(|c| c == name)
        .ok_or_else(|| PlotError::Data(format!("the tradeoff table has no `{name}` column")))
}

fn cell(r: &[Value], i: usize) -> Option<f64> {
    r.get(i).and_then(number)
}

/// The figure for `case` (default: the case with the most variants) and `quantities` (names of
/// the table's results, e.g. `phi_late`).
pub fn cost_error(t: &Table, case: Option<&str>, quantities: &[&str]) -> Result<CostError> {
    let (icase, ivar, icost, iref) = (column(t, "case")?, column(t, "variant")?, column(t, "disc_cycles")?, column(t, "reference")?);
    let cases: Vec<&str> = t.rows.iter().filter_map(|r| r[icase].as_str()).collect();
    let chosen = match case {
        Some(c) if cases.contains(&c) => c.to_string(),
        Some(c) => {
            let all: BTreeSet<&str> = cases.iter().copied().collect();
            return data_err(format!("no case `{c}` (cases: {})", all.into_iter().collect::<Vec<_>>().join("; ")));
        }
        None => {
            let mut count = BTreeMap::new();
            for c in &cases {
                *count.entry(*c).or_insert(0) += 1;
            }
            match count.into_iter().max_by_key(|(_, n)| *n) {
                Some((c, _)) => c.to_string(),
                None => return data_err("the tradeoff table is empty"),
            }
        }
    };
    let rows: Vec<&Vec<Value>> = t.rows.iter().filter(|r| r[icase].as_str() == Some(chosen.as_str())).collect();
    let Some(reference) = rows.iter().find(|r| r[iref].as_bool() == Some(true)).copied() else {
        return data_err(format!("case `{chosen}` has no reference variant to compare with"));
    };
    let mut series = Vec::new();
    for q in quantities {
        let (isd, id, ise) = (column(t, &format!("{q}_sd"))?, column(t, &format!("{q}_delta"))?, column(t, &format!("{q}_delta_se"))?);
        let Some(scatter) = cell(reference, isd).filter(|s| *s > 0.0) else { continue };
        let points: Vec<_> = rows
            .iter()
            .filter(|r| r[iref].as_bool() != Some(true))
            .filter_map(|r| {
                let (c, d) = (cell(r, icost)?, cell(r, id)?);
                let se = cell(r, ise).unwrap_or(0.0);
                Some((c.log10(), d.abs() / scatter, se / scatter, r[ivar].as_str().unwrap_or("").to_string()))
            })
            .collect();
        if !points.is_empty() {
            series.push(Series { name: q.to_string(), points });
        }
    }
    if series.is_empty() {
        return data_err(format!("case `{chosen}`: no variant has a difference from the reference with a seed scatter to scale it by"));
    }
    Ok(CostError { caption: format!("Cost against error, {chosen}"), series })
}

impl Figure for CostError {
    fn size(&self) -> (u32, u32) {
        SIZE
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>, k: f64) -> Result<()>
    where
        DB::ErrorType: 'static,
    {
        let all = || self.series.iter().flat_map(|s| s.points.iter());
        let xr = style::range(all().map(|p| p.0), false);
        let yr = style::range(all().map(|p| p.1 + p.2).chain([1.2]), true);
        let mut chart = style::axes(
            root,
            &self.caption,
            xr.clone(),
            yr,
            60,
            "log10 disc-cycles of the loading",
            "|Δ| from reference / seed scatter of reference",
            k,
        )?;
        chart.draw_series(std::iter::once(PathElement::new(vec![(xr.start, 1.0), (xr.end, 1.0)], BLACK.mix(0.5).stroke_width(px(1.0, k)))))?;
        let (m, lm) = (px(MARKER, k), px(LEGEND_MARKER, k));
        for (i, (s, c)) in self.series.iter().zip(palette(self.series.len())).enumerate() {
            chart.draw_series(
                s.points
                    .iter()
                    .filter(|p| p.2 > 0.0)
                    .map(|p| ErrorBar::new_vertical(p.0, (p.1 - p.2).max(0.0), p.1, p.1 + p.2, c.stroke_width(px(1.0, k)), px(6.0, k))),
            )?;
            chart
                .draw_series(s.points.iter().map(|p| Circle::new((p.0, p.1), m, c.filled())))?
                .label(s.name.clone())
                .legend(move |(x, y)| Circle::new((x + 10, y), lm, c.filled()));
            if i == 0 {
                let style = font(11.0, k).into_font().color(&BLACK.mix(0.8)).pos(Pos::new(HPos::Left, VPos::Bottom));
                chart.draw_series(s.points.iter().map(|p| Text::new(format!(" {}", p.3), (p.0, p.1), style.clone())))?;
            }
        }
        style::legend(&mut chart, SeriesLabelPosition::UpperRight, k)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn table() -> Table {
        let columns = ["case", "variant", "reference", "disc_cycles", "phi_late_sd", "phi_late_delta", "phi_late_delta_se"];
        let row = |v: &str, r: bool, c: f64, sd: f64, d: Value, se: Value| vec![json!("c"), json!(v), json!(r), json!(c), json!(sd), d, se];
        Table {
            columns: columns.iter().map(|s| s.to_string()).collect(),
            rows: vec![
                row("reference", true, 1e9, 0.5, Value::Null, Value::Null),
                row("standard", false, 1e8, 0.6, json!(0.25), json!(0.1)),
                row("draft", false, 4e7, 0.6, json!(-1.0), json!(0.2)),
            ],
        }
    }

    #[test]
    fn each_variant_sits_at_its_cost_and_its_difference_in_units_of_the_scatter() {
        let f = cost_error(&table(), None, &["phi_late"]).unwrap();
        let p = &f.series[0].points;
        assert_eq!(p.len(), 2, "the reference is not drawn against itself");
        assert!((p[0].0 - 8.0).abs() < 1e-12 && (p[0].1 - 0.5).abs() < 1e-12 && (p[0].2 - 0.2).abs() < 1e-12);
        assert!((p[1].1 - 2.0).abs() < 1e-12, "|Δ| = 1 over sd_ref = 0.5");
        let svg = crate::canvas::svg(&f).unwrap();
        assert!(svg.contains("Cost against error, c") && svg.contains("standard") && svg.contains("draft"));
    }

    #[test]
    fn a_case_without_reference_or_an_unknown_case_says_so() {
        let mut t = table();
        let e = cost_error(&t, Some("d"), &["phi_late"]).unwrap_err().to_string();
        assert!(e.contains("no case `d`") && e.contains("cases: c"), "{e}");
        t.rows.remove(0);
        let e = cost_error(&t, None, &["phi_late"]).unwrap_err().to_string();
        assert!(e.contains("no reference variant"), "{e}");
        let e = cost_error(&table(), None, &["gamma_late"]).unwrap_err().to_string();
        assert!(e.contains("no `gamma_late_sd` column"), "{e}");
    }
}
