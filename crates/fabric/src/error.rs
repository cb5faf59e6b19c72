//! Errors of the analysis (programmatic input) and of CSV parsing (user input).

use thiserror::Error;

/// Why an analysis could not be made from the contact vectors given.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum FabricError {
    /// Every statistic is a mean over contact vectors, so an empty set has none.
    #[error("no contact vectors to analyse")]
    NoContacts,
    /// A histogram needs at least one interval.
    #[error("the number of histogram bins must be at least 1")]
    ZeroBins,
    /// A histogram is allocated per interval: a count beyond any use would exhaust memory.
    #[error("{bins} histogram bins is more than {max} (it would need about {bytes} bytes)")]
    TooManyBins { bins: usize, max: usize, bytes: usize },
    /// The sample area V divides every density; it must be a positive finite number.
    #[error("volume (sample area) must be positive and finite, got {0}")]
    BadVolume(f64),
    /// A contact vector with a NaN or infinite component would poison every sum.
    #[error("contact vector {index} has a non-finite component")]
    NonFinite { index: usize },
    /// The 2D analysis was given a sphere contact (nz ≠ 0); use `fabric_3d` instead.
    #[error("contact vector {index} is not in the plane (nz = {nz}); use the 3D analysis")]
    NotPlanar { index: usize, nz: f64 },
    /// The normal of a physical contact could not be formed (coincident centres or zero vector).
    #[error("cannot form a unit normal from a zero-length vector")]
    ZeroNormal,
}

/// A malformed contact CSV. Every variant carries the 1-based line number of the file
/// (the header is line 1), so a user can find the bad row.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum CsvError {
    #[error("line 1: empty file, expected a header line with nx,ny,fn,ft,l")]
    Empty,
    #[error(
        "line {line}: missing column `{column}` (the header must name nx,ny,fn,ft,l; nz, disc, other are optional)"
    )]
    MissingColumn { line: u64, column: &'static str },
    #[error("line {line}: column `{column}` appears twice in the header")]
    DuplicateColumn { line: u64, column: String },
    #[error("line {line}: expected {expected} fields as in the header, found {found}")]
    FieldCount {
        line: u64,
        expected: usize,
        found: usize,
    },
    #[error("line {line}: column `{column}`: `{value}` is not a number")]
    NotNumeric {
        line: u64,
        column: &'static str,
        value: String,
    },
    #[error("line {line}: column `{column}`: `{value}` is not a finite number")]
    NotFinite {
        line: u64,
        column: &'static str,
        value: String,
    },
    #[error("line {line}: column `{column}`: `{value}` is not a non-negative integer id")]
    BadId {
        line: u64,
        column: &'static str,
        value: String,
    },
    #[error("line {line}: zero-length normal")]
    ZeroNormal { line: u64 },
    #[error("line {line}: normal has length {length}, not 1 (allowed deviation {tolerance})")]
    NotUnitNormal {
        line: u64,
        length: f64,
        tolerance: f64,
    },
    #[error("line {line}: contact length l = {value} must be positive")]
    BadLength { line: u64, value: f64 },
    #[error("line {line}: {message}")]
    Malformed { line: u64, message: String },
}

impl CsvError {
    /// The 1-based line number the error refers to.
    pub fn line(&self) -> u64 {
        match self {
            CsvError::Empty => 1,
            CsvError::MissingColumn { line, .. }
            | CsvError::DuplicateColumn { line, .. }
            | CsvError::FieldCount { line, .. }
            | CsvError::NotNumeric { line, .. }
            | CsvError::NotFinite { line, .. }
            | CsvError::BadId { line, .. }
            | CsvError::ZeroNormal { line }
            | CsvError::NotUnitNormal { line, .. }
            | CsvError::BadLength { line, .. }
            | CsvError::Malformed { line, .. } => *line,
        }
    }
}
