//! Line charts: one or several panels of lines (with markers, dashes, error bands) on shared
//! conventions. History, overlay and extract figures are all built from these.

use std::ops::Range;

use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::canvas::Figure;
use crate::style::{self, Chart, LEGEND_ORDER, font, px};
use crate::{Result, data_err};

/// How a line is drawn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Stroke {
    Solid,
    Dashed,
}

/// One series: runs of connected points (a missing value breaks the line).
#[derive(Debug, Clone)]
pub struct Line {
    pub label: String,
    pub color: RGBColor,
    pub runs: Vec<Vec<(f64, f64)>>,
    pub stroke: Stroke,
    /// Marker radius at each point (0: none).
    pub marker: u32,
    /// A shaded band (x, low, high) drawn under the line, e.g. ± one standard error.
    pub band: Vec<(f64, f64, f64)>,
}

impl Line {
    pub fn new(label: impl Into<String>, color: RGBColor, points: &[(Option<f64>, Option<f64>)]) -> Line {
        let (mut runs, mut run) = (Vec::new(), Vec::new());
        for p in points {
            match p {
                (Some(x), Some(y)) => run.push((*x, *y)),
                _ if !run.is_empty() => runs.push(std::mem::take(&mut run)),
                _ => {}
            }
        }
        if !run.is_empty() {
            runs.push(run);
        }
        Line { label: label.into(), color, runs, stroke: Stroke::Solid, marker: 0, band: Vec::new() }
    }

    pub fn dashed(mut self) -> Line {
        self.stroke = Stroke::Dashed;
        self
    }

    pub fn markers(mut self, r: u32) -> Line {
        self.marker = r;
        self
    }

    pub fn points(&self) -> impl Iterator<Item = &(f64, f64)> {
        self.runs.iter().flatten()
    }

    pub fn is_empty(&self) -> bool {
        self.runs.is_empty()
    }
}

/// A horizontal reference line across a panel (e.g. a steady-state value), with its band.
#[derive(Debug, Clone)]
pub struct Level {
    pub label: String,
    pub color: RGBColor,
    pub y: f64,
    /// Half-width of a shaded band around `y` (0: none).
    pub half_width: f64,
    /// Only over this x interval (None: the whole panel).
    pub x: Option<(f64, f64)>,
}

/// One set of axes.
#[derive(Debug, Clone, Default)]
pub struct Panel {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub lines: Vec<Line>,
    pub levels: Vec<Level>,
    /// Fixed y range (None: fitted to the data).
    pub y_range: Option<Range<f64>>,
    pub y_from_zero: bool,
}

impl Panel {
    pub fn new(title: impl Into<String>, x_label: impl Into<String>, y_label: impl Into<String>) -> Panel {
        Panel { title: title.into(), x_label: x_label.into(), y_label: y_label.into(), ..Default::default() }
    }

    /// Lines that have at least one point.
    pub fn drawn(&self) -> impl Iterator<Item = &Line> {
        self.lines.iter().filter(|l| !l.is_empty())
    }

    pub fn has_data(&self) -> bool {
        self.drawn().next().is_some()
    }

    /// Draw the panel on `area` at scale `k`.
    pub fn draw_on<DB: DrawingBackend>(&self, area: &DrawingArea<DB, Shift>, k: f64) -> Result<()>
    where
        DB::ErrorType: 'static,
    {
        if !self.has_data() {
            return data_err(format!("`{}` has no data to draw", self.title));
        }
        let xs = self.drawn().flat_map(|l| l.points().map(|p| p.0));
        let xr = style::range(xs, false);
        let ys = self
            .drawn()
            .flat_map(|l| l.points().map(|p| p.1).chain(l.band.iter().flat_map(|b| [b.1, b.2])))
            .chain(self.levels.iter().flat_map(|l| [l.y - l.half_width, l.y + l.half_width]));
        let yr = self.y_range.clone().unwrap_or_else(|| style::range(ys, self.y_from_zero));
        let y_area = if yr.start.abs().max(yr.end.abs()) >= 1e5 || yr.end - yr.start < 0.05 { 78 } else { 62 };
        let mut chart = style::axes(area, &self.title, xr.clone(), yr.clone(), y_area, &self.x_label, &self.y_label, k)?;
        self.draw_levels(&mut chart, &xr, k)?;
        let mut labels = Vec::new();
        for l in self.drawn() {
            self.draw_line(&mut chart, l, k)?;
            labels.push(l.label.clone());
        }
        let lines: Vec<&[(f64, f64)]> = self.drawn().flat_map(|l| l.runs.iter().map(Vec::as_slice)).collect();
        let (w, h) = area.dim_in_pixel();
        let plot_area = ((f64::from(w) / k - 110.0).max(50.0), (f64::from(h) / k - 130.0).max(50.0));
        let corner = style::legend_corner(&lines, &labels, &xr, &yr, plot_area, &LEGEND_ORDER);
        if self.drawn().any(|l| !l.label.is_empty()) || self.levels.iter().any(|l| !l.label.is_empty()) {
            style::legend(&mut chart, corner, k)?;
        }
        Ok(())
    }

    fn draw_levels<'a, DB: DrawingBackend + 'a>(&self, chart: &mut Chart<'a, DB>, xr: &Range<f64>, k: f64) -> Result<()>
    where
        DB::ErrorType: 'static,
    {
        for l in &self.levels {
            let (x0, x1) = l.x.unwrap_or((xr.start, xr.end));
            let c = l.color;
            if l.half_width > 0.0 {
                chart.draw_series(std::iter::once(Rectangle::new(
                    [(x0, l.y - l.half_width), (x1, l.y + l.half_width)],
                    c.mix(0.15).filled(),
                )))?;
            }
            let s = chart.draw_series(std::iter::once(DashedPathElement::new(
                vec![(x0, l.y), (x1, l.y)],
                px(6.0, k),
                px(4.0, k),
                c.stroke_width(px(1.5, k)),
            )))?;
            if !l.label.is_empty() {
                s.label(l.label.clone()).legend(move |(x, y)| {
                    EmptyElement::at((x, y))
                        + Rectangle::new([(0, -(px(4.0, k) as i32)), (px(20.0, k) as i32, px(4.0, k) as i32)], c.mix(0.15).filled())
                        + PathElement::new(vec![(0, 0), (px(20.0, k) as i32, 0)], c.stroke_width(px(1.5, k)))
                });
            }
        }
        Ok(())
    }

    fn draw_line<'a, DB: DrawingBackend + 'a>(&self, chart: &mut Chart<'a, DB>, l: &Line, k: f64) -> Result<()>
    where
        DB::ErrorType: 'static,
    {
        let c = l.color;
        if l.band.len() > 1 {
            let mut poly: Vec<(f64, f64)> = l.band.iter().map(|b| (b.0, b.2)).collect();
            poly.extend(l.band.iter().rev().map(|b| (b.0, b.1)));
            chart.draw_series(std::iter::once(Polygon::new(poly, c.mix(0.18).filled())))?;
        }
        let w = px(2.0, k);
        let runs: Vec<Vec<(f64, f64)>> = l.runs.iter().filter(|r| r.len() > 1).flat_map(|r| style::drawable_runs(chart, r)).collect();
        for run in runs {
            match l.stroke {
                Stroke::Solid => {
                    chart.draw_series(std::iter::once(PathElement::new(run, c.stroke_width(w))))?;
                }
                Stroke::Dashed => {
                    chart.draw_series(std::iter::once(DashedPathElement::new(
                        run,
                        px(7.0, k),
                        px(4.0, k),
                        c.stroke_width(w),
                    )))?;
                }
            }
        }
        let m = if l.marker > 0 { px(f64::from(l.marker), k) } else { 0 };
        let pts: Vec<(f64, f64)> = if m > 0 { l.points().copied().collect() } else { Vec::new() };
        let anno = chart.draw_series(pts.into_iter().map(|p| Circle::new(p, m, c.filled())))?;
        if !l.label.is_empty() {
            let len = px(20.0, k) as i32;
            let anno = anno.label(l.label.clone());
            match l.stroke {
                Stroke::Solid => {
                    anno.legend(move |(x, y)| PathElement::new(vec![(x, y), (x + len, y)], c.stroke_width(w)));
                }
                // A dashed line's icon has a gap in the middle.
                Stroke::Dashed => {
                    anno.legend(move |(x, y)| {
                        EmptyElement::at((x, y))
                            + PathElement::new(vec![(0, 0), (len * 2 / 5, 0)], c.stroke_width(w))
                            + PathElement::new(vec![(len * 3 / 5, 0), (len, 0)], c.stroke_width(w))
                    });
                }
            }
        }
        Ok(())
    }
}

/// Panels in a grid under one caption.
#[derive(Debug, Clone)]
pub struct Grid {
    pub caption: String,
    pub panels: Vec<Panel>,
    pub cols: usize,
    /// Size of one panel.
    pub panel: (u32, u32),
}

impl Grid {
    pub fn single(panel: Panel, size: (u32, u32)) -> Grid {
        Grid { caption: String::new(), panels: vec![panel], cols: 1, panel: size }
    }

    fn rows(&self) -> usize {
        self.panels.len().div_ceil(self.cols.max(1))
    }

    fn caption_h(&self) -> u32 {
        if self.caption.is_empty() { 0 } else { 36 }
    }
}

impl Figure for Grid {
    fn size(&self) -> (u32, u32) {
        let cols = self.cols.max(1).min(self.panels.len().max(1)) as u32;
        (self.panel.0 * cols, self.panel.1 * self.rows() as u32 + self.caption_h())
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>, k: f64) -> Result<()>
    where
        DB::ErrorType: 'static,
    {
        let body = if self.caption.is_empty() {
            root.clone()
        } else {
            let (top, body) = root.split_vertically(px(f64::from(self.caption_h()), k));
            let (w, _) = top.dim_in_pixel();
            let style = TextStyle::from(font(19.0, k).into_font()).pos(Pos::new(HPos::Center, VPos::Top));
            top.draw(&Text::new(self.caption.clone(), (w as i32 / 2, px(8.0, k) as i32), style))?;
            body
        };
        let cols = self.cols.max(1).min(self.panels.len().max(1));
        let cells = body.split_evenly((self.rows(), cols));
        for (p, cell) in self.panels.iter().zip(&cells) {
            p.draw_on(cell, k)?;
        }
        Ok(())
    }
}
