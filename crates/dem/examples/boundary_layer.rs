//! How well does the contact stress (4.16) agree with the boundary-force stress (2.5) in a
//! prepared sample, and how uniform is the sample's stress? For each sample size given,
//! prepares the thesis sample (μ = 0.5, seed 3) and prints:
//! - the boundary discs, V_in / V, σn by (4.16) over V_in and over V, σn by (2.5), and their
//!   differences;
//! - the share of (2.5) carried by the boundary discs' own contacts (their halves of the
//!   contacts with interior discs, and the boundary–boundary contacts);
//! - σn of central sub-assembly circles of radius 0.3, 0.5, 0.7 and 0.85 R (R = √(V/π)), which
//!   shows whether the preparation left a radial stress gradient.
//!
//! `cargo run --release -p disco-dem --example boundary_layer -- 200 400 1000 2000 4000`

use disco_dem::apparatus::measure::{Circle, Tensor, sub_assembly};
use disco_dem::prep::sample::{SampleSpec, prepare};
use disco_dem::prep::sizes;

fn mean_normal(t: &Tensor) -> f64 {
    0.5 * (t[0][0] + t[1][1])
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    for arg in std::env::args().skip(1) {
        let n: usize = arg.parse().map_err(|e| format!("sample size `{arg}`: {e}"))?;
        let sizes = sizes::scaled(&sizes::named("thesis-1000")?, n);
        let t = std::time::Instant::now();
        let s = prepare(&SampleSpec::thesis(sizes, 0.5, 3))?;
        let prep = t.elapsed().as_secs_f64();
        let (w, b, m) = (&s.world, &s.apparatus.boundary, &s.report.final_state);
        let (v, v_in) = (m.packing.volume, m.packing.volume_in);
        let (s416, s25) = (m.stress_inv.sigma_n, mean_normal(&m.boundary_stress));
        // The boundary discs' own share: their sides of boundary–interior contacts, and
        // boundary–boundary contacts whole (mean normal part, over V).
        let (mut own_ib, mut own_bb) = (0.0, 0.0);
        for c in w.contacts() {
            let (bi, bj) = (b.is_boundary[c.i], b.is_boundary[c.j]);
            let fl = -c.force.fn_; // f·n of the force on i
            match (bi, bj) {
                (true, true) => own_bb += 0.5 * fl * c.dist / v,
                (true, false) => own_ib += 0.5 * fl * w.discs().kin[c.i].r / v,
                (false, true) => own_ib += 0.5 * fl * w.discs().kin[c.j].r / v,
                _ => {}
            }
        }
        let pct = |a: f64, b: f64| 100.0 * (a - b) / b;
        println!(
            "{n} discs (prepared in {prep:.1} s, ratio {:.1e}): {} boundary discs, V_in = {:.4} V",
            m.balance.ratio,
            b.vertices.len(),
            v_in / v
        );
        println!(
            "  σn (2.5) {s25:.4e}; (4.16) over V_in {s416:.4e} ({:+.2}%), over V {:.4e} ({:+.2}%)",
            pct(s416, s25),
            s416 * v_in / v,
            pct(s416 * v_in / v, s25)
        );
        println!(
            "  boundary discs' own share of (2.5): {:.2}% (their sides of contacts with interior discs) + {:.2}% (boundary–boundary)",
            100.0 * own_ib / s25,
            100.0 * own_bb / s25
        );
        let r = (v / std::f64::consts::PI).sqrt();
        let profile: Vec<String> = [0.3, 0.5, 0.7, 0.85]
            .iter()
            .map(|f| {
                let sub = sub_assembly(w, &Circle { centre: b.centroid, radius: f * r });
                format!("{f} R: {:.3}", sub.invariants.sigma_n / s416)
            })
            .collect();
        println!("  σn of central circles / σn (4.16): {}", profile.join(", "));
    }
    Ok(())
}
