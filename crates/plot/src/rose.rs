//! Rose diagrams: polar histograms of the contact normals E(θ), the mean normal and shear
//! forces f̄n(θ), f̄t(θ) and the mobilised friction μ̄(θ) = |f̄t/f̄n| (5.2), each with its
//! Fourier fit drawn over it — E(θ) = (1/2π)(1 + a cos 2(θ−θa) + b cos 4(θ−θb)) (3.17–3.18),
//! f̄n(θ) = f_n0 (1 + a_n cos 2(θ−θf)), f̄t(θ) = f_n0 (a_w − a_t sin 2(θ−θt)) (3.22–3.23) —
//! and the coefficients under it; one column per chosen extract (the thesis's Figures 5.14,
//! 5.21–5.23), one shared radial scale per row so that the columns compare.
//!
//! Measured values per bin (width Δθ, counts M_g of M_V): E = M_g/(M_V Δθ), so ∫E dθ = 1;
//! f̄n, f̄t the bins' mean forces (positive f̄t: along +t = (−sin θ, cos θ), counter-clockwise);
//! a polar plot shows |f̄t|, bins and fit darker where f̄t > 0 and lighter where f̄t < 0. The
//! labels drop the overbars (the shipped font's combining macron is not placed by plotters).

use std::f64::consts::{PI, TAU};

use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use disco_runner::results::Histogram;

use crate::canvas::Figure;
use crate::style::{font, palette, px, short};
use crate::{Result, data_err};

/// The fit coefficients of one extract (INTERFACE.md names; angles in radians).
#[derive(Debug, Clone, Copy, Default)]
pub struct Coefficients {
    pub a: Option<f64>,
    pub theta_a: Option<f64>,
    pub b: Option<f64>,
    pub theta_b: Option<f64>,
    pub f_n0: Option<f64>,
    pub a_n: Option<f64>,
    pub theta_f: Option<f64>,
    pub a_t: Option<f64>,
    pub theta_t: Option<f64>,
    pub a_w: Option<f64>,
}

/// One column: an extract's histogram and coefficients.
#[derive(Debug, Clone)]
pub struct Column {
    /// Heading, e.g. `εt = 2.0% (cycle 40 000)`.
    pub title: String,
    pub bins: Vec<Histogram>,
    pub c: Coefficients,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Quantity {
    E,
    Fn,
    Ft,
    Mu,
}

const ROWS: [Quantity; 4] = [Quantity::E, Quantity::Fn, Quantity::Ft, Quantity::Mu];
const CELL: (u32, u32) = (300, 350);
const HEADER: u32 = 70;

/// The rose figure of several extracts of one job.
#[derive(Debug, Clone)]
pub struct Roses {
    pub caption: String,
    pub columns: Vec<Column>,
    /// The interparticle friction μ, drawn as a circle on the μ̄ row (μ̄ ≤ μ at every contact).
    pub mu: Option<f64>,
}

impl Roses {
    pub fn new(caption: impl Into<String>, columns: Vec<Column>, mu: Option<f64>) -> Result<Roses> {
        if columns.is_empty() {
            return data_err("no extracts chosen for the rose diagrams");
        }
        if let Some(c) = columns.iter().find(|c| c.bins.is_empty()) {
            return data_err(format!("no orientation histogram is stored for {}", c.title));
        }
        Ok(Roses { caption: caption.into(), columns, mu })
    }
}

/// Bin width: bins cover [0, 2π) when any centre is past π, else [0, π) (mirrored).
fn width(bins: &[Histogram]) -> (f64, bool) {
    let full = bins.iter().any(|b| b.theta > PI);
    let span = if full { TAU } else { PI };
    (span / bins.len().max(1) as f64, full)
}

/// Measured value of `q` per bin: (θ, value) with value signed for f̄t; bins without
/// contacts have none.
fn measured(q: Quantity, bins: &[Histogram]) -> Vec<(f64, f64)> {
    let (d, full) = width(bins);
    let total: u64 = bins.iter().map(|b| b.count).sum();
    let mut out = Vec::new();
    for b in bins {
        let v = match q {
            Quantity::E if total > 0 => Some(b.count as f64 / (total as f64 * d) / if full { 1.0 } else { 2.0 }),
            Quantity::E => None,
            Quantity::Fn => b.fn_mean,
            Quantity::Ft => b.ft_mean,
            Quantity::Mu => b.fn_mean.zip(b.ft_mean).and_then(|(n, t)| (n > 0.0).then(|| (t / n).abs())),
        };
        if let Some(v) = v.filter(|v| v.is_finite()) {
            out.push((b.theta, v));
            if !full {
                out.push((b.theta + PI, v));
            }
        }
    }
    out
}

/// The Fourier fit of `q` at θ (signed for f̄t), if its coefficients are stored.
fn fit(q: Quantity, c: &Coefficients, th: f64) -> Option<f64> {
    let fnf = |c: &Coefficients| Some(c.f_n0? * (1.0 + c.a_n? * (2.0 * (th - c.theta_f?)).cos()));
    let ftf = |c: &Coefficients| Some(c.f_n0? * (c.a_w.unwrap_or(0.0) - c.a_t? * (2.0 * (th - c.theta_t?)).sin()));
    match q {
        Quantity::E => Some(
            (1.0 + c.a? * (2.0 * (th - c.theta_a?)).cos() + c.b.unwrap_or(0.0) * (4.0 * (th - c.theta_b.unwrap_or(0.0))).cos())
                / TAU,
        ),
        Quantity::Fn => fnf(c),
        Quantity::Ft => ftf(c),
        Quantity::Mu => {
            let (n, t) = (fnf(c)?, ftf(c)?);
            (n > 0.0).then(|| (t / n).abs())
        }
    }
}

fn deg(r: Option<f64>) -> String {
    r.map(|r| format!("{:.1}°", r.to_degrees())).unwrap_or_else(|| "–".into())
}

fn val(v: Option<f64>) -> String {
    v.map(short).unwrap_or_else(|| "–".into())
}

/// Name and coefficient lines of a cell.
fn legend_lines(q: Quantity, c: &Coefficients, mu: Option<f64>, meas: &[(f64, f64)]) -> (String, [String; 2]) {
    match q {
        Quantity::E => (
            "E(θ) contact normals".into(),
            [format!("a = {}, θa = {}", val(c.a), deg(c.theta_a)), format!("b = {}, θb = {}", val(c.b), deg(c.theta_b))],
        ),
        Quantity::Fn => (
            "fn(θ) mean normal force".into(),
            [format!("a_n = {}, θf = {}", val(c.a_n), deg(c.theta_f)), format!("f_n0 = {}", val(c.f_n0))],
        ),
        Quantity::Ft => (
            "|ft(θ)| mean shear force".into(),
            [format!("a_t = {}, θt = {}", val(c.a_t), deg(c.theta_t)), format!("a_w = {}", val(c.a_w))],
        ),
        Quantity::Mu => {
            let top = meas.iter().copied().fold(None, |m: Option<(f64, f64)>, p| if m.is_none_or(|m| p.1 > m.1) { Some(p) } else { m });
            (
                "μ(θ) = |ft/fn| mobilised (5.2)".into(),
                [
                    top.map(|(t, v)| format!("largest μ(θ) = {} at {:.0}°", short(v), t.to_degrees())).unwrap_or_default(),
                    mu.map(|m| format!("dashed circle: μ = {}", short(m))).unwrap_or_default(),
                ],
            )
        }
    }
}

/// Rounded ring radii (about three) up to `r`.
fn rings(r: f64) -> Vec<f64> {
    if !(r > 0.0 && r.is_finite()) {
        return vec![];
    }
    let raw = r / 3.0;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 2.5, 5.0, 10.0].iter().map(|m| m * mag).find(|s| *s >= raw).unwrap_or(raw);
    (1..).map(|k| k as f64 * step).take_while(|v| *v <= r * 1.0001).collect()
}

impl Figure for Roses {
    fn size(&self) -> (u32, u32) {
        (CELL.0 * self.columns.len() as u32, CELL.1 * ROWS.len() as u32 + HEADER)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>, k: f64) -> Result<()>
    where
        DB::ErrorType: 'static,
    {
        let (head, body) = root.split_vertically(px(f64::from(HEADER), k));
        head.draw(&Text::new(self.caption.clone(), (px(12.0, k) as i32, px(8.0, k) as i32), font(18.0, k)))?;
        head.draw(&Text::new(
            "bars: bin means of the orientation histogram; lines: Fourier fits (3.17–3.23); shear: dark where ft > 0, light where ft < 0",
            (px(12.0, k) as i32, px(32.0, k) as i32),
            font(12.5, k).into_font().color(&BLACK.mix(0.75)),
        ))?;
        let cols = head.split_evenly((1, self.columns.len()));
        for (c, cell) in self.columns.iter().zip(&cols) {
            let w = cell.dim_in_pixel().0 as i32;
            let style = TextStyle::from(font(14.0, k).into_font()).pos(Pos::new(HPos::Center, VPos::Bottom));
            cell.draw(&Text::new(c.title.clone(), (w / 2, px(f64::from(HEADER) - 6.0, k) as i32), style))?;
        }
        let cells = body.split_evenly((ROWS.len(), self.columns.len()));
        let colors = palette(4);
        for (ri, q) in ROWS.iter().enumerate() {
            // One radial scale per row.
            let meas: Vec<Vec<(f64, f64)>> = self.columns.iter().map(|c| measured(*q, &c.bins)).collect();
            let fits: Vec<Vec<(f64, f64)>> = self
                .columns
                .iter()
                .map(|c| (0..=360).filter_map(|d| fit(*q, &c.c, f64::from(d).to_radians()).map(|v| (f64::from(d).to_radians(), v))).collect())
                .collect();
            let mut rmax = meas.iter().chain(&fits).flatten().map(|p| p.1.abs()).fold(0.0, f64::max);
            if *q == Quantity::Mu {
                rmax = rmax.max(self.mu.unwrap_or(0.0));
            }
            if rmax <= 0.0 {
                rmax = 1.0;
            }
            for (ci, c) in self.columns.iter().enumerate() {
                let cell = &cells[ri * self.columns.len() + ci];
                self.draw_cell(cell, *q, c, &meas[ci], &fits[ci], rmax * 1.05, colors[ri], k)?;
            }
        }
        Ok(())
    }
}

impl Roses {
    #[allow(clippy::too_many_arguments)]
    fn draw_cell<DB: DrawingBackend>(
        &self,
        cell: &DrawingArea<DB, Shift>,
        q: Quantity,
        col: &Column,
        meas: &[(f64, f64)],
        fit_pts: &[(f64, f64)],
        r: f64,
        color: RGBColor,
        k: f64,
    ) -> Result<()>
    where
        DB::ErrorType: 'static,
    {
        let (polar, text) = cell.split_vertically(px(f64::from(CELL.0), k));
        let (name, lines) = legend_lines(q, &col.c, self.mu, meas);
        polar.draw(&Text::new(name, (px(8.0, k) as i32, px(4.0, k) as i32), font(13.0, k)))?;
        for (i, l) in lines.iter().enumerate() {
            text.draw(&Text::new(l.clone(), (px(14.0, k) as i32, px(2.0 + 18.0 * i as f64, k) as i32), font(13.0, k)))?;
        }
        let mut chart = ChartBuilder::on(&polar).margin_top(px(24.0, k)).margin(px(14.0, k)).build_cartesian_2d(-r..r, -r..r)?;
        let grey = BLACK.mix(0.18);
        let xy = |t: f64, v: f64| (v * t.cos(), v * t.sin());
        // Rings with their values, spokes every 45°.
        for ring in rings(r / 1.05) {
            let pts: Vec<(f64, f64)> = (0..=72).map(|i| xy(f64::from(i) * TAU / 72.0, ring)).collect();
            chart.draw_series(std::iter::once(PathElement::new(pts, grey.stroke_width(1))))?;
            chart.draw_series(std::iter::once(Text::new(short(ring), xy(80f64.to_radians(), ring), font(10.5, k).into_font().color(&BLACK.mix(0.6)))))?;
        }
        for s in 0..4 {
            let t = f64::from(s) * PI / 4.0;
            chart.draw_series(std::iter::once(PathElement::new(vec![xy(t, -r / 1.05), xy(t, r / 1.05)], grey.stroke_width(1))))?;
        }
        for (t, label) in [(0.0, "0°"), (90.0f64, "90°")] {
            let (x, y) = xy(t.to_radians(), r * 0.98);
            chart.draw_series(std::iter::once(Text::new(label.to_string(), (x - r * 0.1, y), font(10.5, k).into_font().color(&BLACK.mix(0.6)))))?;
        }
        // Bars.
        let (d, _) = width(&col.bins);
        for &(t, v) in meas {
            let fill = if q == Quantity::Ft && v < 0.0 { color.mix(0.18) } else { color.mix(0.45) };
            let mut poly = vec![(0.0, 0.0)];
            poly.extend((0..=4).map(|i| xy(t - d / 2.0 + d * f64::from(i) / 4.0, v.abs())));
            chart.draw_series(std::iter::once(Polygon::new(poly.clone(), fill.filled())))?;
            poly.push((0.0, 0.0));
            chart.draw_series(std::iter::once(PathElement::new(poly, color.mix(0.7).stroke_width(1))))?;
        }
        // Fit (for f̄t: the lighter where negative).
        let w = px(2.0, k);
        let dark = RGBColor(color.0 / 2, color.1 / 2, color.2 / 2);
        // Runs of one sign, each drawn as one path.
        let mut runs: Vec<(Vec<(f64, f64)>, bool)> = Vec::new();
        for &(t, v) in fit_pts {
            let (p, n) = (xy(t, v.abs()), v < 0.0);
            match runs.last_mut() {
                Some((run, neg)) if *neg == n => run.push(p),
                Some((run, _)) => {
                    let last = *run.last().unwrap_or(&p);
                    runs.push((vec![last, p], n));
                }
                None => runs.push((vec![p], n)),
            }
        }
        for (run, neg) in runs {
            let c = if neg { color.mix(0.9) } else { dark.mix(1.0) };
            for pts in crate::style::drawable_runs(&chart, &run) {
                chart.draw_series(std::iter::once(PathElement::new(pts, c.stroke_width(w))))?;
            }
        }
        if q == Quantity::Mu
            && let Some(m) = self.mu
        {
            let pts: Vec<(f64, f64)> = (0..=120).map(|i| xy(f64::from(i) * TAU / 120.0, m)).collect();
            chart.draw_series(std::iter::once(DashedPathElement::new(pts, px(5.0, k), px(4.0, k), BLACK.mix(0.7).stroke_width(px(1.0, k)))))?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bins(n: usize, f: impl Fn(f64) -> (u64, f64, f64)) -> Vec<Histogram> {
        (0..n)
            .map(|k| {
                let th = (k as f64 + 0.5) * TAU / n as f64;
                let (c, fnm, ftm) = f(th);
                Histogram { bin: k as u32, theta: th, count: c, fn_mean: Some(fnm), ft_mean: Some(ftm), l_mean: Some(1.0) }
            })
            .collect()
    }

    #[test]
    fn measured_density_integrates_to_one_and_fits_follow_the_thesis_forms() {
        let b = bins(36, |t| ((100.0 * (1.0 + 0.3 * (2.0 * (t - 0.7)).cos())) as u64, 2.0 + (2.0 * t).cos(), -0.5));
        let e = measured(Quantity::E, &b);
        let d = TAU / 36.0;
        assert!((e.iter().map(|p| p.1 * d).sum::<f64>() - 1.0).abs() < 1e-12);
        let c = Coefficients {
            a: Some(0.3),
            theta_a: Some(0.7),
            b: Some(0.0),
            theta_b: Some(0.0),
            f_n0: Some(2.0),
            a_n: Some(0.5),
            theta_f: Some(0.0),
            a_t: Some(0.25),
            theta_t: Some(0.0),
            a_w: Some(0.0),
        };
        assert!((fit(Quantity::E, &c, 0.7).unwrap() - 1.3 / TAU).abs() < 1e-12);
        assert!((fit(Quantity::Fn, &c, 0.0).unwrap() - 3.0).abs() < 1e-12);
        // f̄t = f_n0(a_w − a_t sin 2θ): −0.5 at 45°, so μ̄ = 0.5/f̄n(45°) = 0.5/2.
        assert!((fit(Quantity::Ft, &c, PI / 4.0).unwrap() + 0.5).abs() < 1e-12);
        assert!((fit(Quantity::Mu, &c, PI / 4.0).unwrap() - 0.25).abs() < 1e-12);
        let mu = measured(Quantity::Mu, &b);
        assert!(mu.iter().all(|p| p.1 > 0.0));
        // Half-circle histograms are mirrored, with the density halved.
        let half: Vec<Histogram> = bins(36, |_| (10, 1.0, 0.0)).into_iter().take(18).map(|mut h| { h.theta -= 0.0; h }).collect();
        let e = measured(Quantity::E, &half);
        assert_eq!(e.len(), 36);
        assert!((e.iter().map(|p| p.1 * TAU / 36.0).sum::<f64>() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn rings_are_round_numbers() {
        assert_eq!(rings(0.3), vec![0.1, 0.2, 0.30000000000000004]);
        assert_eq!(rings(7.0).len(), 2);
    }
}
