//! What every figure shares: the palette, axis ranges and tick labels, legend placement, and
//! the axes-with-legend layout.

use std::ops::Range;

use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use serde_json::Value;

use crate::Result;
use crate::canvas::FONT;

/// Okabe–Ito colours (distinguishable with colour-blindness), yellow left out (white paper).
const OKABE_ITO: [RGBColor; 7] = [
    RGBColor(0, 114, 178),
    RGBColor(213, 94, 0),
    RGBColor(0, 158, 115),
    RGBColor(204, 121, 167),
    RGBColor(230, 159, 0),
    RGBColor(86, 180, 233),
    RGBColor(0, 0, 0),
];
/// Seven more (after Paul Tol's "muted" scheme, a dark teal, a brown and a grey), each at least
/// 60 RGB units from every other colour of the fourteen.
const MORE: [RGBColor; 7] = [
    RGBColor(51, 34, 136),
    RGBColor(136, 34, 85),
    RGBColor(153, 153, 51),
    RGBColor(0, 80, 120),
    RGBColor(17, 119, 51),
    RGBColor(140, 80, 20),
    RGBColor(119, 119, 119),
];

/// `n` distinct colours: Okabe–Ito up to 7, then Tol's muted ones up to 14, then evenly
/// spaced hues in two lightnesses (never a repeat, however many series).
pub fn palette(n: usize) -> Vec<RGBColor> {
    if n <= 14 {
        return OKABE_ITO.iter().chain(MORE.iter()).take(n).copied().collect();
    }
    (0..n)
        .map(|k| {
            let h = k as f64 / n as f64;
            let l = if k % 2 == 0 { 0.38 } else { 0.55 };
            let (r, g, b) = hsl(h, 0.75, l);
            RGBColor(r, g, b)
        })
        .collect()
}

fn hsl(h: f64, s: f64, l: f64) -> (u8, u8, u8) {
    let c = (1.0 - (2.0 * l - 1.0).abs()) * s;
    let hp = h * 6.0;
    let x = c * (1.0 - (hp % 2.0 - 1.0).abs());
    let (r, g, b) = match hp as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = l - c / 2.0;
    let u = |v: f64| ((v + m) * 255.0).round().clamp(0.0, 255.0) as u8;
    (u(r), u(g), u(b))
}

/// A finite number from a cell (booleans as 0/1); anything else is a missing value.
pub fn number(v: &Value) -> Option<f64> {
    match v {
        Value::Number(n) => n.as_f64().filter(|x| x.is_finite()),
        Value::Bool(b) => Some(if *b { 1.0 } else { 0.0 }),
        _ => None,
    }
}

/// Axis range over `values`, padded by 5% (from 0 if `from_zero` and all values are ≥ 0).
pub fn range(values: impl Iterator<Item = f64>, from_zero: bool) -> Range<f64> {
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
pub fn tick(v: &f64) -> String {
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

/// A number for a legend or a table: 3 significant digits, exponent form when large/small.
pub fn short(v: f64) -> String {
    let a = v.abs();
    if a != 0.0 && !(1e-3..1e5).contains(&a) {
        format!("{v:.2e}")
    } else if a >= 100.0 {
        format!("{v:.0}")
    } else if a >= 10.0 {
        format!("{v:.1}")
    } else if a >= 1.0 {
        format!("{v:.2}")
    } else {
        format!("{v:.3}")
    }
}

/// Legend places in the order they are tried.
pub const LEGEND_ORDER: [SeriesLabelPosition; 9] = [
    SeriesLabelPosition::LowerRight,
    SeriesLabelPosition::UpperRight,
    SeriesLabelPosition::UpperLeft,
    SeriesLabelPosition::LowerLeft,
    SeriesLabelPosition::MiddleRight,
    SeriesLabelPosition::MiddleLeft,
    SeriesLabelPosition::UpperMiddle,
    SeriesLabelPosition::LowerMiddle,
    SeriesLabelPosition::MiddleMiddle,
];

/// The place (of `order`, earlier first on ties) where the legend covers the least data.
/// `lines` are the drawn polylines (a lone point is a line of one), sampled along each
/// segment; the legend's size is estimated from its labels (13 px text, 30 px icon, margins)
/// in a plotting area of `area` pixels.
pub fn legend_corner(
    lines: &[&[(f64, f64)]],
    labels: &[String],
    xr: &Range<f64>,
    yr: &Range<f64>,
    area: (f64, f64),
    order: &[SeriesLabelPosition],
) -> SeriesLabelPosition {
    let (area_w, area_h) = area;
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
    order.iter().min_by_key(|c| covered(c)).cloned().unwrap_or(SeriesLabelPosition::UpperLeft)
}

pub type Chart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// Font of `size` px at scale `k`.
pub fn font(size: f64, k: f64) -> (&'static str, f64) {
    (FONT, size * k)
}

/// Pixels at scale `k`, at least 1.
pub fn px(v: f64, k: f64) -> u32 {
    (v * k).round().max(1.0) as u32
}

/// A captioned chart over `xr` × `yr` with its axes and their descriptions drawn;
/// `y_area` is the width left for the y tick labels.
#[allow(clippy::too_many_arguments)]
pub fn axes<'a, DB: DrawingBackend>(
    root: &'a DrawingArea<DB, Shift>,
    caption: &str,
    xr: Range<f64>,
    yr: Range<f64>,
    y_area: u32,
    x_desc: &str,
    y_desc: &str,
    k: f64,
) -> Result<Chart<'a, DB>>
where
    DB::ErrorType: 'static,
{
    let mut b = ChartBuilder::on(root);
    if !caption.is_empty() {
        b.caption(caption, font(if caption.chars().count() > 60 { 16.0 } else { 20.0 }, k));
    }
    let mut chart = b
        .margin(px(16.0, k))
        .x_label_area_size(px(50.0, k))
        .y_label_area_size(px(f64::from(y_area), k))
        .build_cartesian_2d(xr, yr)?;
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc(y_desc)
        .x_label_formatter(&tick)
        .y_label_formatter(&tick)
        .label_style(font(13.0, k))
        .axis_desc_style(font(15.0, k))
        .light_line_style(WHITE.mix(0.0))
        .bold_line_style(BLACK.mix(0.08))
        .draw()?;
    Ok(chart)
}

/// A path as runs that plotters' bitmap backend draws faithfully: points on the same pixel
/// as the one before are dropped (a wide zero-length segment is drawn off the canvas), and
/// the path is cut where it turns back by more than 100° (the miter of such a join is drawn
/// as a spike out of the plot). Each run starts where the previous one ended.
pub fn drawable_runs<'a, DB: DrawingBackend + 'a>(chart: &Chart<'a, DB>, pts: &[(f64, f64)]) -> Vec<Vec<(f64, f64)>> {
    let mut kept: Vec<((f64, f64), (i32, i32))> = Vec::with_capacity(pts.len());
    for p in pts {
        let b = chart.backend_coord(p);
        if kept.last().is_none_or(|l| l.1 != b) {
            kept.push((*p, b));
        }
    }
    let mut runs: Vec<Vec<(f64, f64)>> = Vec::new();
    let mut run: Vec<(f64, f64)> = Vec::new();
    for (k, &(p, b)) in kept.iter().enumerate() {
        run.push(p);
        if k >= 1 && k + 1 < kept.len() {
            let (a, c) = (kept[k - 1].1, kept[k + 1].1);
            let (u, v) = ((b.0 - a.0, b.1 - a.1), (c.0 - b.0, c.1 - b.1));
            let dot = f64::from(u.0) * f64::from(v.0) + f64::from(u.1) * f64::from(v.1);
            let norm = f64::from(u.0).hypot(f64::from(u.1)) * f64::from(v.0).hypot(f64::from(v.1));
            if dot < norm * (100f64.to_radians().cos()) {
                runs.push(std::mem::replace(&mut run, vec![p]));
            }
        }
    }
    if run.len() > 1 {
        runs.push(run);
    }
    runs
}

/// The legend box, at `corner`.
pub fn legend<'a, DB: DrawingBackend + 'a>(chart: &mut Chart<'a, DB>, corner: SeriesLabelPosition, k: f64) -> Result<()>
where
    DB::ErrorType: 'static,
{
    chart
        .configure_series_labels()
        .position(corner)
        .legend_area_size(px(30.0, k))
        .margin(px(10.0, k))
        .label_font(font(13.0, k))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.4))
        .draw()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_and_ticks() {
        let near = |r: Range<f64>, a: f64, b: f64| (r.start - a).abs() < 1e-12 && (r.end - b).abs() < 1e-12;
        assert!(near(range([1.0, 3.0].into_iter(), true), 0.0, 3.15));
        assert!(near(range([1.0, 3.0].into_iter(), false), 0.9, 3.1));
        assert!(near(range([2.0].into_iter(), false), 1.8, 2.2));
        assert!(near(range(std::iter::empty(), false), 0.0, 1.0));
        assert_eq!(tick(&0.30000000000000004), "0.3");
        assert_eq!(tick(&25.0), "25");
        assert_eq!(tick(&-2.0e6), "-2e6");
        assert_eq!(tick(&1.5e-4), "1.5e-4");
        assert_eq!(tick(&0.0), "0");
        assert_eq!(short(0.2134), "0.213");
        assert_eq!(short(26.71), "26.7");
        assert_eq!(short(-2.0e6), "-2.00e6");
    }

    /// Colour distance in RGB (enough to tell "the same colour" from "another").
    fn dist(a: RGBColor, b: RGBColor) -> f64 {
        let d = |x: u8, y: u8| f64::from(x) - f64::from(y);
        (d(a.0, b.0).powi(2) + d(a.1, b.1).powi(2) + d(a.2, b.2).powi(2)).sqrt()
    }

    #[test]
    fn no_palette_repeats_a_colour() {
        for n in [1, 7, 8, 14, 15, 16, 40] {
            let p = palette(n);
            assert_eq!(p.len(), n);
            let min = (0..n).flat_map(|i| (i + 1..n).map(move |j| (i, j))).map(|(i, j)| dist(p[i], p[j])).fold(f64::MAX, f64::min);
            // 14 hand-picked colours stay far apart; generated hues at least clearly apart.
            let want = if n <= 14 { 60.0 } else if n <= 16 { 30.0 } else { 10.0 };
            assert!(min > want, "{n} colours: closest pair {min:.0} apart");
        }
        assert_eq!(&palette(7)[..], &OKABE_ITO[..], "up to 7 series keep the Okabe–Ito colours");
    }
}
