//! Force chains: the discs of a snapshot as circles (boundary discs shaded), each loaded
//! contact as a line between the two centres with its width proportional to the normal
//! force, so the load-bearing chains stand out (the thesis's force pictures).

use plotters::coord::Shift;
use plotters::prelude::*;

use disco_runner::Snapshot;

use crate::canvas::Figure;
use crate::style::{font, px, short};
use crate::{Result, data_err};

/// Widest line, px at scale 1 (the contact with the largest normal force).
const MAX_WIDTH: f64 = 7.0;
const WIDTH: u32 = 860;
const HEADER: u32 = 64;

/// A force-chain picture of one snapshot.
#[derive(Debug, Clone)]
pub struct ForceChains {
    pub caption: String,
    pub snapshot: Snapshot,
    /// Frame in model units: x range, y range (equal scales).
    frame: ((f64, f64), (f64, f64)),
    fmax: f64,
}

impl ForceChains {
    pub fn new(caption: impl Into<String>, snapshot: Snapshot) -> Result<ForceChains> {
        if snapshot.discs() == 0 {
            return data_err("the snapshot holds no discs");
        }
        let s = &snapshot;
        let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for k in 0..s.discs() {
            x0 = x0.min(s.x[k] - s.r[k]);
            x1 = x1.max(s.x[k] + s.r[k]);
            y0 = y0.min(s.y[k] - s.r[k]);
            y1 = y1.max(s.y[k] + s.r[k]);
        }
        let pad = 0.02 * (x1 - x0).max(y1 - y0);
        let fmax = s.f_n.iter().copied().filter(|f| f.is_finite()).fold(0.0, f64::max);
        Ok(ForceChains { caption: caption.into(), frame: ((x0 - pad, x1 + pad), (y0 - pad, y1 + pad)), fmax, snapshot })
    }

    /// Plot height for the frame's aspect at [`WIDTH`].
    fn plot_h(&self) -> u32 {
        let ((x0, x1), (y0, y1)) = self.frame;
        ((f64::from(WIDTH) * (y1 - y0) / (x1 - x0)).round() as u32).clamp(200, 2000)
    }

    /// Line width in px (at scale `k`) of a contact carrying `f`.
    fn width(&self, f: f64, k: f64) -> u32 {
        if self.fmax <= 0.0 { 1 } else { (MAX_WIDTH * k * f / self.fmax).round().max(1.0) as u32 }
    }
}

impl Figure for ForceChains {
    fn size(&self) -> (u32, u32) {
        (WIDTH, self.plot_h() + HEADER)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>, k: f64) -> Result<()>
    where
        DB::ErrorType: 'static,
    {
        let s = &self.snapshot;
        let (head, body) = root.split_vertically(px(f64::from(HEADER), k));
        head.draw(&Text::new(self.caption.clone(), (px(12.0, k) as i32, px(8.0, k) as i32), font(18.0, k)))?;
        let loaded = s.f_n.iter().filter(|f| **f > 0.0).count();
        let note = format!(
            "{} discs ({} on the boundary, shaded), {loaded} loaded contacts; line width ∝ normal force, widest = {}",
            s.discs(),
            s.boundary.len(),
            short(self.fmax)
        );
        head.draw(&Text::new(note, (px(12.0, k) as i32, px(34.0, k) as i32), font(13.0, k).into_font().color(&BLACK.mix(0.75))))?;
        let ((x0, x1), (y0, y1)) = self.frame;
        let mut chart = ChartBuilder::on(&body).build_cartesian_2d(x0..x1, y0..y1)?;
        let (pw, _) = body.dim_in_pixel();
        let scale = f64::from(pw) / (x1 - x0);
        let flags = s.boundary_flags();
        let disc_line = BLACK.mix(0.35);
        let boundary_fill = RGBColor(230, 159, 0).mix(0.45);
        chart.draw_series((0..s.discs()).map(|d| {
            let r = (s.r[d] * scale).round().max(1.0) as u32;
            let style = if flags[d] { boundary_fill.filled() } else { WHITE.mix(0.0).filled() };
            Circle::new((s.x[d], s.y[d]), r, style)
        }))?;
        chart.draw_series((0..s.discs()).map(|d| {
            let r = (s.r[d] * scale).round().max(1.0) as u32;
            Circle::new((s.x[d], s.y[d]), r, disc_line.stroke_width(1))
        }))?;
        // Weak contacts first, so the strong chains are drawn over them.
        let mut order: Vec<usize> = (0..s.contacts()).filter(|&c| s.f_n[c] > 0.0).collect();
        order.sort_by(|&a, &b| s.f_n[a].total_cmp(&s.f_n[b]));
        let chain = RGBColor(150, 20, 20);
        chart.draw_series(order.into_iter().map(|c| {
            let (i, j) = (s.i[c] as usize, s.j[c] as usize);
            let f = s.f_n[c] / self.fmax.max(f64::MIN_POSITIVE);
            let color = chain.mix(0.35 + 0.65 * f);
            PathElement::new(vec![(s.x[i], s.y[i]), (s.x[j], s.y[j])], color.stroke_width(self.width(s.f_n[c], k)))
        }))?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn widths_follow_the_normal_force() {
        let s = Snapshot {
            x: vec![0.0, 2.0, 4.0],
            y: vec![0.0, 0.0, 0.0],
            r: vec![1.0; 3],
            boundary: vec![0, 2],
            i: vec![0, 1],
            j: vec![1, 2],
            f_n: vec![1.0, 0.5],
            f_t: vec![0.0, 0.0],
            ..Default::default()
        };
        let f = ForceChains::new("t", s).unwrap();
        assert_eq!(f.width(1.0, 1.0), 7);
        assert_eq!(f.width(0.5, 1.0), 4);
        assert_eq!(f.width(0.5, 2.0), 7);
        assert_eq!(f.width(1e-9, 1.0), 1, "every loaded contact stays visible");
    }
}
