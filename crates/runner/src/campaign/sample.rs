//! A job's sample source: a shipped distribution by name, inline `radii`, or a radii CSV.
//!
//! A CSV path is resolved against the campaign file's folder (made absolute), read and parsed
//! when the campaign is loaded, and its contents stored in the job's spec as inline radii: so
//! the job id hashes what the file says, not its name or where `disco` was started, a daemon
//! never needs the file, and an edited file makes new jobs. A file that is missing, not
//! UTF-8, or has a bad row is an error at the campaign value that names it, with the CSV's
//! own `file:line`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use disco_dem::prep::sizes;

use super::error::{CampaignError, Ctx, Span};
use crate::spec::RadiusClass;

/// Does this `sample` value name a file (rather than a shipped distribution)?
pub(super) fn is_file(source: &str) -> bool {
    source.ends_with(".csv") || source.contains('/')
}

/// Radii CSVs already read, by the path they resolved to.
pub(super) type FileCache = BTreeMap<PathBuf, Vec<RadiusClass>>;

/// The campaign file's folder, absolute.
pub(super) fn base_dir(campaign: &Path) -> PathBuf {
    let dir = campaign.parent().map(Path::to_path_buf).unwrap_or_default();
    let abs = if dir.is_absolute() { dir } else { std::env::current_dir().unwrap_or_default().join(dir) };
    abs.canonicalize().unwrap_or(abs)
}

/// The radii of a CSV named `source` (resolved against `base_dir`), and its absolute path.
pub(super) fn read_file(
    ctx: &Ctx,
    span: Option<Span>,
    source: &str,
    base_dir: &Path,
    cache: &mut FileCache,
) -> Result<(PathBuf, Vec<RadiusClass>), CampaignError> {
    let joined = base_dir.join(source);
    let path = joined.canonicalize().map_err(|e| {
        ctx.err(span.clone(), format!("sample file `{}` ({}): {e}", source, joined.display()))
    })?;
    if let Some(r) = cache.get(&path) {
        return Ok((path, r.clone()));
    }
    let err = |m: String| ctx.err(span.clone(), m);
    let bytes = std::fs::read(&path).map_err(|e| err(format!("sample file {}: {e}", path.display())))?;
    let text = std::str::from_utf8(&bytes).map_err(|e| {
        let line = bytes[..e.valid_up_to()].iter().filter(|&&b| b == b'\n').count() + 1;
        err(format!("{}:{line}: not UTF-8 text (byte {})", path.display(), e.valid_up_to()))
    })?;
    let rows = sizes::parse(text).map_err(|e| match e {
        sizes::SizesError::Bad { line: 0, msg } => err(format!("{}: {msg}", path.display())),
        sizes::SizesError::Bad { line, msg } => err(format!("{}:{line}: {msg}", path.display())),
        e => err(format!("{}: {e}", path.display())),
    })?;
    let mut radii = Vec::with_capacity(rows.len());
    for (r, n) in rows {
        let n = u32::try_from(n).map_err(|_| err(format!("{}: {n} discs of radius {r} is more than any sample can hold", path.display())))?;
        radii.push(RadiusClass { r, n });
    }
    cache.insert(path.clone(), radii.clone());
    Ok((path, radii))
}

/// A shipped distribution must exist (its radii are compiled in, so they are not copied).
pub(super) fn check_named(ctx: &Ctx, span: Option<Span>, name: &str) -> Result<(), CampaignError> {
    sizes::named(name).map(|_| ()).map_err(|e| ctx.err(span, e.to_string()))
}
