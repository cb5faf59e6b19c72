//! One drawing, two backends: a figure implements [`Figure`] once, generic over plotters'
//! backend, and [`render`] runs it on the SVG backend (text) or the bitmap backend (PNG bytes).
//! The shipped font is registered here, once, before anything is drawn.

use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::{PlotError, Result};

/// The family every figure names: the shipped DejaVu Sans for layout (and PNG glyphs), then
/// the viewer's `sans-serif` for an SVG on a machine without it.
pub const FONT: &str = "DejaVu Sans, sans-serif";

static FONT_BYTES: &[u8] = include_bytes!("../fonts/DejaVuSans.ttf");
static REGISTER: Once = Once::new();

fn register_font() {
    REGISTER.call_once(|| {
        // The bytes are a valid font (tested); a failure would show as "font unavailable".
        let _ = plotters::style::register_font(FONT, FontStyle::Normal, FONT_BYTES);
    });
}

/// Output format of a figure.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    Svg,
    Png,
}

impl Format {
    /// From a file name's extension (`.svg`, `.png`, any case).
    pub fn of_path(p: &std::path::Path) -> Option<Format> {
        match p.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).as_deref() {
            Some("svg") => Some(Format::Svg),
            Some("png") => Some(Format::Png),
            _ => None,
        }
    }
}

/// A rendered figure.
#[derive(Debug, Clone)]
pub enum Rendered {
    Svg(String),
    Png(Vec<u8>),
}

impl Rendered {
    pub fn bytes(&self) -> &[u8] {
        match self {
            Rendered::Svg(s) => s.as_bytes(),
            Rendered::Png(b) => b,
        }
    }
}

/// Something that can draw itself on a drawing area of any backend.
pub trait Figure {
    /// Canvas size in pixels (SVG user units).
    fn size(&self) -> (u32, u32);
    /// Draw on `root`, whose pixels are `k` times [`Figure::size`]: every length the figure
    /// chooses (font sizes, line widths, margins, marker sizes) is multiplied by `k` (plotters
    /// has no transform).
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>, k: f64) -> Result<()>
    where
        DB::ErrorType: 'static;
}

/// Draw `fig` as SVG text.
pub fn svg(fig: &impl Figure) -> Result<String> {
    register_font();
    let mut out = String::new();
    {
        let root = SVGBackend::with_string(&mut out, fig.size()).into_drawing_area();
        root.fill(&WHITE)?;
        fig.draw(&root, 1.0)?;
        root.present()?;
    }
    Ok(short_numbers(&out))
}

/// Attribute numbers cut to 3 decimals (plotters prints opacities and font sizes with 16
/// digits; a force-chain picture has thousands of them).
fn short_numbers(svg: &str) -> String {
    let mut out = String::with_capacity(svg.len());
    let mut rest = svg;
    while let Some(i) = rest.find("=\"") {
        let (head, tail) = rest.split_at(i + 2);
        out.push_str(head);
        let end = tail.find('"').unwrap_or(tail.len());
        let value = &tail[..end];
        match value.split_once('.') {
            Some((int, frac)) if frac.len() > 3 && value.bytes().all(|b| b.is_ascii_digit() || b == b'.' || b == b'-') => {
                out.push_str(int);
                out.push('.');
                out.push_str(&frac[..3]);
            }
            _ => out.push_str(value),
        }
        rest = &tail[end..];
    }
    out.push_str(rest);
    out
}

/// Draw `fig` as a PNG (8-bit RGB; `scale` 2 doubles the pixels for sharp text).
pub fn png(fig: &impl Figure, scale: u32) -> Result<Vec<u8>> {
    register_font();
    let (w, h) = fig.size();
    let scale = scale.max(1);
    let (pw, ph) = (w * scale, h * scale);
    let mut buf = vec![0u8; (pw * ph * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (pw, ph)).into_drawing_area();
        root.fill(&WHITE)?;
        fig.draw(&root, f64::from(scale))?;
        root.present()?;
    }
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, pw, ph);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        enc.set_compression(png::Compression::High);
        let mut w = enc.write_header().map_err(|e| PlotError::Draw(format!("PNG: {e}")))?;
        w.write_image_data(&buf).map_err(|e| PlotError::Draw(format!("PNG: {e}")))?;
    }
    Ok(out)
}

/// Render in the given format (PNG at twice the pixels).
pub fn render(fig: &impl Figure, format: Format) -> Result<Rendered> {
    Ok(match format {
        Format::Svg => Rendered::Svg(svg(fig)?),
        Format::Png => Rendered::Png(png(fig, 2)?),
    })
}

#[cfg(test)]
mod tests {
    #[test]
    fn long_attribute_numbers_are_cut_and_nothing_else_changes() {
        let s = r#"<a opacity="0.3500305264295564" x="12" y="-1.25" t="v1.23456">0.123456</a>"#;
        assert_eq!(super::short_numbers(s), r#"<a opacity="0.350" x="12" y="-1.25" t="v1.23456">0.123456</a>"#);
    }
}
