//! Size distributions shipped as data (`data/sizes/*.csv`: `radius,count`, `#` comments).
//! They are compiled in, so the engine stays free of I/O.

use thiserror::Error;

#[derive(Debug, Error, PartialEq)]
pub enum SizesError {
    #[error("unknown size distribution '{0}' (known: {known})", known = KNOWN.join(", "))]
    Unknown(String),
    #[error("line {line}: {msg}")]
    Bad { line: usize, msg: String },
}

const THESIS_1000: &str = include_str!("../../../../data/sizes/thesis-1000.csv");
const GAP_GRADED_500: &str = include_str!("../../../../data/sizes/gap-graded-500.csv");
const KNOWN: [&str; 2] = ["thesis-1000", "gap-graded-500"];

/// (radius, count) rows of a shipped distribution, by name.
pub fn named(name: &str) -> Result<Vec<(f64, usize)>, SizesError> {
    match name {
        "thesis-1000" => parse(THESIS_1000),
        "gap-graded-500" => parse(GAP_GRADED_500),
        _ => Err(SizesError::Unknown(name.to_string())),
    }
}

/// Parse `radius,count` text (header line `radius,count`, `#` comments).
pub fn parse(text: &str) -> Result<Vec<(f64, usize)>, SizesError> {
    let mut rows = Vec::new();
    let mut header = false;
    for (ln, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        if !header {
            if line.replace(' ', "") != "radius,count" {
                return Err(SizesError::Bad { line: ln + 1, msg: "expected header 'radius,count'".into() });
            }
            header = true;
            continue;
        }
        let bad = |msg: String| SizesError::Bad { line: ln + 1, msg };
        let mut it = line.split(',').map(str::trim);
        let (r, c) = match (it.next(), it.next(), it.next()) {
            (Some(r), Some(c), None) => (r, c),
            _ => return Err(bad("expected two columns: radius,count".into())),
        };
        let r: f64 = r.parse().map_err(|_| bad(format!("radius '{r}' is not a number")))?;
        let c: usize = c.parse().map_err(|_| bad(format!("count '{c}' is not a whole number")))?;
        if !(r > 0.0 && r.is_finite()) {
            return Err(bad(format!("radius must be a finite number > 0, got {r}")));
        }
        if c > 0 {
            rows.push((r, c));
        }
    }
    if rows.is_empty() {
        return Err(SizesError::Bad { line: 0, msg: "no discs in the distribution".into() });
    }
    Ok(rows)
}

/// Scale counts to `total` discs (largest-remainder rounding), keeping the radii.
pub fn scaled(rows: &[(f64, usize)], total: usize) -> Vec<(f64, usize)> {
    let have: usize = rows.iter().map(|r| r.1).sum();
    let raw: Vec<f64> = rows.iter().map(|r| r.1 as f64 * total as f64 / have as f64).collect();
    let mut out: Vec<(f64, usize)> = rows.iter().zip(&raw).map(|(r, x)| (r.0, x.floor() as usize)).collect();
    let mut order: Vec<usize> = (0..rows.len()).collect();
    order.sort_by(|&a, &b| (raw[b] - raw[b].floor()).total_cmp(&(raw[a] - raw[a].floor())).then(a.cmp(&b)));
    let missing = total - out.iter().map(|r| r.1).sum::<usize>();
    for &k in order.iter().take(missing) {
        out[k].1 += 1;
    }
    out.retain(|r| r.1 > 0);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_distributions_have_their_documented_totals() {
        let t = named("thesis-1000").unwrap();
        assert_eq!(t.len(), 20);
        assert_eq!(t.iter().map(|r| r.1).sum::<usize>(), 1000);
        let g = named("gap-graded-500").unwrap();
        assert_eq!(g.iter().map(|r| r.1).sum::<usize>(), 500);
        assert!(g.iter().all(|r| r.0 <= 0.6 || r.0 >= 1.2), "gap-graded has a gap");
    }

    #[test]
    fn bad_rows_name_their_line() {
        let e = parse("radius,count\n1.0,3\n-1,2\n").unwrap_err();
        assert_eq!(e, SizesError::Bad { line: 3, msg: "radius must be a finite number > 0, got -1".into() });
        assert!(matches!(named("nope"), Err(SizesError::Unknown(_))));
    }

    #[test]
    fn scaling_keeps_the_total() {
        let t = named("thesis-1000").unwrap();
        assert_eq!(scaled(&t, 137).iter().map(|r| r.1).sum::<usize>(), 137);
    }
}
