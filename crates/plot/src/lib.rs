//! Figures and the campaign report of disco results.
//!
//! Tables in (the runner's [`disco_runner::table::Table`]s, read by column name, so columns
//! added later are shown where a figure knows them and ignored otherwise), SVG or PNG out.
//! Layers, top to bottom: [`report`] (one HTML page per campaign) and the figures — [`friction`]
//! (φ against φμ), [`history`] (one job's extract columns and the thesis's history figures),
//! [`overlay`] (several jobs on one set of axes), [`rose`] (polar histograms with their Fourier
//! fits), [`forces`] (force chains from a snapshot), [`tradeoff`] (the convergence study's cost
//! against error) — over [`canvas`] (one drawing, either
//! backend) and [`style`] (palette, ticks, legend placement); [`data`] reads what they need from
//! the database.
//!
//! Text: every figure is laid out with the metrics of the font shipped in `fonts/` (DejaVu
//! Sans, registered by [`canvas`]), so a PNG renders the same on a bare machine; an SVG names
//! that family first and `sans-serif` after it for the viewer.

pub mod canvas;
pub mod data;
pub mod forces;
pub mod friction;
pub mod history;
pub mod overlay;

pub mod rose;
pub mod style;
pub mod tradeoff;

pub use canvas::{Format, Rendered};

/// Why a figure could not be drawn.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// The data do not allow the figure (missing column, no rows, unknown name …).
    #[error("{0}")]
    Data(String),
    /// The drawing backend failed.
    #[error("drawing failed: {0}")]
    Draw(String),
    #[error(transparent)]
    Store(#[from] disco_runner::store::StoreError),
}

impl<E: std::error::Error + Send + Sync> From<plotters::drawing::DrawingAreaErrorKind<E>> for PlotError {
    fn from(e: plotters::drawing::DrawingAreaErrorKind<E>) -> Self {
        PlotError::Draw(e.to_string())
    }
}

pub type Result<T> = std::result::Result<T, PlotError>;

/// A [`PlotError::Data`] with a message.
pub(crate) fn data_err<T>(msg: impl Into<String>) -> Result<T> {
    Err(PlotError::Data(msg.into()))
}
pub mod chart;
pub mod report;
