//! Contact vectors from CSV: header required, columns `nx,ny,fn,ft,l` in any order, optional
//! `nz` (sphere data) and `disc`, `other` (particle ids); other columns are ignored, so files
//! from other DEM codes with extra fields can be read as they are. Fields are trimmed.
//!
//! Rejected, with the 1-based line number (header = line 1): a missing or duplicated column, a
//! row with a different number of fields from the header, a non-numeric or non-finite value, a
//! zero-length normal, a normal whose length differs from 1 by more than [`UNIT_TOLERANCE`], a
//! contact length `l` ≤ 0, and a non-integer id.
//!
//! Normals within the tolerance are rescaled to unit length. The tolerance 1e-4 admits normals
//! printed with 5 or more significant digits (0.70711, 0.70711 has length 1 + 4e-6) yet
//! catches what is almost always a mistake: a branch vector instead of a unit normal, or
//! swapped columns.

use crate::contact::ContactVector;
use crate::error::CsvError;
use std::fmt::Write as _;
use std::io::Read;

/// Largest allowed |‖n‖ − 1| of a normal read from CSV.
pub const UNIT_TOLERANCE: f64 = 1e-4;

const REQUIRED: [&str; 5] = ["nx", "ny", "fn", "ft", "l"];
const OPTIONAL: [&str; 3] = ["nz", "disc", "other"];

/// Reads contact vectors from CSV text (see the module docs for the format and the checks).
pub fn read_contacts<R: Read>(reader: R) -> Result<Vec<ContactVector>, CsvError> {
    let mut rdr = ::csv::ReaderBuilder::new()
        .has_headers(true)
        .flexible(true)
        .trim(::csv::Trim::All)
        .from_reader(reader);
    let headers = rdr.headers().map_err(|e| malformed(&e, 1))?.clone();
    if headers.iter().all(str::is_empty) {
        return Err(CsvError::Empty);
    }
    let header_line = headers.position().map_or(1, |p| p.line());
    let find = |name: &'static str| -> Result<Option<usize>, CsvError> {
        let mut hits = headers
            .iter()
            .enumerate()
            .filter(|(_, h)| *h == name)
            .map(|(i, _)| i);
        let first = hits.next();
        if hits.next().is_some() {
            return Err(CsvError::DuplicateColumn {
                line: header_line,
                column: name.to_string(),
            });
        }
        Ok(first)
    };
    let mut req = [0usize; 5];
    for (slot, name) in req.iter_mut().zip(REQUIRED) {
        *slot = find(name)?.ok_or(CsvError::MissingColumn {
            line: header_line,
            column: name,
        })?;
    }
    let opt: Vec<Option<usize>> = OPTIONAL.iter().map(|n| find(n)).collect::<Result<_, _>>()?;
    let (nz_col, disc_col, other_col) = (opt[0], opt[1], opt[2]);

    let mut out = Vec::new();
    for rec in rdr.records() {
        let rec = rec.map_err(|e| malformed(&e, 0))?;
        let line = rec.position().map_or(0, |p| p.line());
        if rec.len() != headers.len() {
            return Err(CsvError::FieldCount {
                line,
                expected: headers.len(),
                found: rec.len(),
            });
        }
        let num = |col: usize, column: &'static str| -> Result<f64, CsvError> {
            let value = &rec[col];
            let x: f64 = value.parse().map_err(|_| CsvError::NotNumeric {
                line,
                column,
                value: value.to_string(),
            })?;
            if x.is_finite() {
                Ok(x)
            } else {
                Err(CsvError::NotFinite {
                    line,
                    column,
                    value: value.to_string(),
                })
            }
        };
        let id = |col: Option<usize>, column: &'static str| -> Result<Option<u64>, CsvError> {
            col.map(|c| {
                rec[c].parse::<u64>().map_err(|_| CsvError::BadId {
                    line,
                    column,
                    value: rec[c].to_string(),
                })
            })
            .transpose()
        };
        let (nx, ny, f_n, f_t, l) = (
            num(req[0], "nx")?,
            num(req[1], "ny")?,
            num(req[2], "fn")?,
            num(req[3], "ft")?,
            num(req[4], "l")?,
        );
        let nz = nz_col.map(|c| num(c, "nz")).transpose()?;
        let length = (nx * nx + ny * ny + nz.unwrap_or(0.0).powi(2)).sqrt();
        if length < 1e-12 {
            return Err(CsvError::ZeroNormal { line });
        }
        if (length - 1.0).abs() > UNIT_TOLERANCE {
            return Err(CsvError::NotUnitNormal {
                line,
                length,
                tolerance: UNIT_TOLERANCE,
            });
        }
        if l <= 0.0 {
            return Err(CsvError::BadLength { line, value: l });
        }
        out.push(ContactVector {
            nx: nx / length,
            ny: ny / length,
            nz: nz.map(|z| z / length),
            f_n,
            f_t,
            l,
            disc: id(disc_col, "disc")?,
            other: id(other_col, "other")?,
        });
    }
    Ok(out)
}

fn malformed(e: &::csv::Error, fallback: u64) -> CsvError {
    let line = e.position().map_or(fallback, |p| p.line());
    CsvError::Malformed {
        line,
        message: e.to_string(),
    }
}

/// The contact vectors as CSV text in the format [`read_contacts`] reads, columns
/// `nx,ny[,nz],fn,ft,l[,disc,other]` (nz and ids only if every vector has them), values in
/// Rust's shortest round-trip form so reading back gives the same numbers.
pub fn write_contacts(contacts: &[ContactVector]) -> String {
    let with_nz = !contacts.is_empty() && contacts.iter().all(|c| c.nz.is_some());
    let with_ids = !contacts.is_empty()
        && contacts
            .iter()
            .all(|c| c.disc.is_some() && c.other.is_some());
    let mut s = String::from(if with_nz {
        "nx,ny,nz,fn,ft,l"
    } else {
        "nx,ny,fn,ft,l"
    });
    s.push_str(if with_ids { ",disc,other\n" } else { "\n" });
    for c in contacts {
        // Writing to a String cannot fail.
        let _ = write!(s, "{},{}", c.nx, c.ny);
        if let (true, Some(z)) = (with_nz, c.nz) {
            let _ = write!(s, ",{z}");
        }
        let _ = write!(s, ",{},{},{}", c.f_n, c.f_t, c.l);
        if let (true, Some(d), Some(o)) = (with_ids, c.disc, c.other) {
            let _ = write!(s, ",{d},{o}");
        }
        s.push('\n');
    }
    s
}
