//! `disco fabric --contacts FILE.csv [--bins N] --format json|table`: the anisotropy analysis
//! (issue 4, `disco-fabric`) of a CSV of contact vectors, columns `nx,ny,fn,ft,l` (optional
//! `nz`, `disc`, `other`). Sign conventions: crates/fabric/README.md.
//!
//! 2D data print the [`disco_fabric::Analysis`]: the INTERFACE keys `contacts`, `a`, `theta_a`,
//! `b`, `theta_b`, `a_n`, `theta_f`, `a_t`, `theta_t`, `a_w`, `f_n0`, `l0` first, then the
//! histogram, tensors and distributions. Sphere data (any nz ≠ 0) print the same keys with the
//! 2D coefficients `null` (they do not apply) and the 3D fabric under `fabric_3d`.

use anyhow::{Context, Result, anyhow};
use disco_fabric::{Analysis, ContactVector, Fabric3, analyse, fabric_3d, read_contacts};
use serde::Serialize;
use std::io::Write;
use std::path::Path;

/// Output format of `disco fabric`.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// One JSON object on stdout, nothing else.
    Json,
    /// An aligned table for people.
    Table,
}

/// Reads `contacts`, analyses it with `bins` orientation intervals and prints the result.
/// Errors (unreadable file, malformed CSV with its line, empty set, zero bins) name the file.
pub fn run(contacts: &Path, bins: usize, format: Format) -> Result<()> {
    let file = std::fs::File::open(contacts)
        .with_context(|| format!("cannot open {}", contacts.display()))?;
    let set = read_contacts(std::io::BufReader::new(file))
        .map_err(|e| anyhow!("{}: {e}", contacts.display()))?;
    let name = contacts.display();
    let mut out = std::io::stdout().lock();
    let printed = if set.iter().any(|c| c.nz.is_some_and(|z| z.abs() > 1e-9)) {
        let f = fabric_3d(&set, None).map_err(|e| anyhow!("{name}: {e}"))?;
        let l0 = mean_length(&set);
        match format {
            Format::Json => write_json(&mut out, &Output3d::new(&f, l0)),
            Format::Table => table_3d(&mut out, &f, l0),
        }
    } else {
        let a = analyse(&set, bins, None).map_err(|e| anyhow!("{name}: {e}"))?;
        match format {
            Format::Json => write_json(&mut out, &a),
            Format::Table => table_2d(&mut out, &a),
        }
    };
    match printed.and_then(|()| out.flush()) {
        // A closed pipe (`disco fabric ... | head`) is the reader's choice, not a failure.
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        r => r.context("writing to stdout"),
    }
}

fn write_json(out: &mut impl Write, value: &impl Serialize) -> std::io::Result<()> {
    serde_json::to_writer_pretty(&mut *out, value)?;
    writeln!(out)
}

fn mean_length(set: &[ContactVector]) -> f64 {
    set.iter().map(|c| c.l).sum::<f64>() / set.len() as f64
}

/// The INTERFACE keys for sphere data: the 2D coefficients do not apply (null).
#[derive(Serialize)]
struct Output3d<'a> {
    contacts: usize,
    a: Option<f64>,
    theta_a: Option<f64>,
    b: Option<f64>,
    theta_b: Option<f64>,
    a_n: Option<f64>,
    theta_f: Option<f64>,
    a_t: Option<f64>,
    theta_t: Option<f64>,
    a_w: Option<f64>,
    f_n0: Option<f64>,
    l0: f64,
    fabric_3d: &'a Fabric3,
}

impl<'a> Output3d<'a> {
    fn new(f: &'a Fabric3, l0: f64) -> Self {
        Output3d {
            contacts: f.contacts,
            a: None,
            theta_a: None,
            b: None,
            theta_b: None,
            a_n: None,
            theta_f: None,
            a_t: None,
            theta_t: None,
            a_w: None,
            f_n0: None,
            l0,
            fabric_3d: f,
        }
    }
}

fn deg(x: f64) -> String {
    format!("{:.6} rad ({:.2}°)", x, x.to_degrees())
}

fn opt(x: Option<f64>, width: usize, prec: usize) -> String {
    match x {
        Some(v) => format!("{v:>width$.prec$}"),
        None => format!("{:>width$}", "-"),
    }
}

fn table_2d(out: &mut impl Write, a: &Analysis) -> std::io::Result<()> {
    let c = a.coefficients;
    let rows: [(&str, String, &str); 14] = [
        ("contacts", a.contacts.to_string(), "contact vectors M_V"),
        (
            "a",
            format!("{:.6}", c.a),
            "E(θ) = (1/2π)(1 + a cos 2(θ−θa) + b cos 4(θ−θb))  (3.17–3.18)",
        ),
        ("theta_a", deg(c.theta_a), ""),
        ("b", format!("{:.6}", c.b), ""),
        ("theta_b", deg(c.theta_b), ""),
        (
            "a_n",
            format!("{:.6}", c.a_n),
            "f̄n(θ) = f_n0 (1 + a_n cos 2(θ−θf))  (3.31–3.32)",
        ),
        ("theta_f", deg(c.theta_f), ""),
        (
            "a_t",
            format!("{:.6}", c.a_t),
            "f̄t(θ) = f_n0 (a_w − a_t sin 2(θ−θt))  (3.37–3.38)",
        ),
        ("theta_t", deg(c.theta_t), ""),
        ("a_w", format!("{:.6}", c.a_w), "(3.36)"),
        (
            "f_n0",
            format!("{:.6}", c.f_n0),
            "F_N,kk (3.33), positive in compression",
        ),
        ("l0", format!("{:.6}", c.l0), "mean contact-vector length"),
        (
            "a_sigma",
            format!("{:.6}", a.contact_a_sigma),
            "σt/|σn| of Σ f⊗l",
        ),
        (
            "a_sigma_pred",
            format!("{:.6}", c.a_sigma()),
            "(3.46); coaxial ½(a + a_n + a_t) (3.47) below",
        ),
    ];
    writeln!(out, "{:<14} {:<28} note", "key", "value")?;
    for (k, v, note) in rows {
        writeln!(out, "{}", format!("{k:<14} {v:<28} {note}").trim_end())?;
    }
    writeln!(
        out,
        "{:<14} {:<28} (3.47)",
        "a_sigma_coax",
        format!("{:.6}", c.a_sigma_coaxial())
    )?;
    writeln!(
        out,
        "{:<14} {:<28} least compressive direction of Σ f⊗l (3.42)",
        "theta_sigma",
        deg(a.contact_theta_sigma)
    )?;
    writeln!(
        out,
        "{:<14} {:<28} contact vectors within ±5° of θσ / of θσ + π/2",
        "near_sigma",
        format!(
            "{} / {}",
            a.principal_counts.along, a.principal_counts.across
        )
    )?;
    writeln!(out)?;
    writeln!(
        out,
        "{:>4} {:>9} {:>6} {:>12} {:>12} {:>9} {:>8} {:>8}",
        "bin", "theta_deg", "count", "f_n", "f_t", "l", "mu", "mu_pred"
    )?;
    for (g, (bin, fr)) in a.histogram.bins.iter().zip(&a.friction).enumerate() {
        writeln!(
            out,
            "{:>4} {:>9.2} {:>6} {} {} {} {} {:>8.4}",
            g,
            bin.theta.to_degrees(),
            bin.count,
            opt(bin.f_n, 12, 3),
            opt(bin.f_t, 12, 3),
            opt(bin.l, 9, 4),
            opt(fr.measured, 8, 4),
            fr.predicted
        )?;
    }
    Ok(())
}

fn table_3d(out: &mut impl Write, f: &Fabric3, l0: f64) -> std::io::Result<()> {
    writeln!(out, "{:<14} {}", "contacts", f.contacts)?;
    writeln!(out, "{:<14} {:.6}", "l0", l0)?;
    writeln!(
        out,
        "{:<14} {:.6} ≥ {:.6} ≥ {:.6}   E(Ω) = (1/4π)(1 + a_ij n_i n_j)  (2.42–2.44)",
        "a1..a3", f.principal[0], f.principal[1], f.principal[2]
    )?;
    for (k, d) in f.principal_directions.iter().enumerate() {
        writeln!(
            out,
            "{:<14} ({:>9.6}, {:>9.6}, {:>9.6})",
            format!("direction a{}", k + 1),
            d[0],
            d[1],
            d[2]
        )?;
    }
    writeln!(
        out,
        "{:<14} {:.6e}   {:.6e}   (deviator of R/R_kk)",
        "J2, J3", f.invariants.j2, f.invariants.j3
    )?;
    writeln!(out, "R/R_kk (2.34):")?;
    for row in &f.normalised {
        writeln!(out, "  {:>10.6} {:>10.6} {:>10.6}", row[0], row[1], row[2])?;
    }
    Ok(())
}
