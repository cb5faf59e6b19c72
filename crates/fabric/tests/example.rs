//! The shipped example `data/fabric-example.csv` is the generator's output, and its analysis
//! gives the numbers documented in crates/fabric/README.md (to the printed 6 decimals).
// The documented numbers are printed values, some of which happen to be near π/6, π/8.
#![allow(clippy::approx_constant)]

mod common;

use disco_fabric::{analyse, read_contacts};

const FILE: &str = include_str!("../../../data/fabric-example.csv");

#[test]
fn committed_file_is_the_generators_output() {
    assert!(
        common::example_set::csv_text() == FILE,
        "data/fabric-example.csv differs from tests/common/example_set.rs; regenerate it"
    );
    assert_eq!(FILE.lines().count(), 1 + 2 * common::example_set::PHYSICAL);
}

#[test]
fn analysis_matches_the_readme() {
    let set = read_contacts(FILE.as_bytes()).unwrap();
    let r = analyse(&set, 36, None).unwrap();
    assert_eq!(r.contacts, 400);
    // The README's table, 6 decimals.
    let documented = [
        ("a", r.coefficients.a, 0.400000),
        ("theta_a", r.coefficients.theta_a, 0.523599),
        ("b", r.coefficients.b, 0.100000),
        ("theta_b", r.coefficients.theta_b, 0.392699),
        ("a_n", r.coefficients.a_n, 0.493984),
        ("theta_f", r.coefficients.theta_f, 0.521815),
        ("a_t", r.coefficients.a_t, 0.200552),
        ("theta_t", r.coefficients.theta_t, 2.096362),
        ("a_w", r.coefficients.a_w, -0.001077),
        ("f_n0", r.coefficients.f_n0, 1000.073121),
        ("l0", r.coefficients.l0, 0.999622),
        ("a_sigma (contacts)", r.contact_a_sigma, 0.506957),
        ("a_sigma_pred (3.46)", r.coefficients.a_sigma(), 0.547266),
        (
            "a_sigma_pred_coaxial (3.47)",
            r.coefficients.a_sigma_coaxial(),
            0.547268,
        ),
    ];
    for (key, got, doc) in documented {
        assert!(
            (got - doc).abs() <= 5e-7,
            "{key}: analysis gives {got}, README says {doc}"
        );
    }
    // The design it was built from (tests/common/example_set.rs), for the reader's confidence:
    // quantile sampling reproduces E exactly, the forces within their scatter.
    assert!((r.coefficients.a_n - 0.5).abs() < 0.01 && (r.coefficients.a_t - 0.2).abs() < 0.01);
}
