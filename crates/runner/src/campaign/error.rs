//! Campaign errors, located as `file:line:col`.

use std::ops::Range;
use std::path::PathBuf;

/// A campaign file error, already located.
#[derive(Debug, thiserror::Error)]
pub enum CampaignError {
    #[error("{}: {}", .0.display(), .1)]
    Io(PathBuf, std::io::Error),
    #[error("{file}:{line}:{col}: {msg}")]
    At { file: String, line: usize, col: usize, msg: String },
}

/// A byte range of the campaign file.
pub(super) type Span = Range<usize>;

/// The file being read, for locating errors.
pub(super) struct Ctx<'a> {
    pub file: String,
    pub src: &'a str,
}

impl Ctx<'_> {
    /// The 1-based line of byte `offset`.
    pub(super) fn line(&self, offset: usize) -> usize {
        line_col(self.src, offset).0
    }

    pub(super) fn err(&self, span: Option<Span>, msg: impl Into<String>) -> CampaignError {
        let (line, col) = line_col(self.src, span.map(|s| s.start).unwrap_or(0));
        CampaignError::At { file: self.file.clone(), line, col, msg: msg.into() }
    }
}

fn line_col(src: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(src.len());
    let before = &src[..offset];
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map(|l| l.chars().count()).unwrap_or(0) + 1;
    (line, col)
}
