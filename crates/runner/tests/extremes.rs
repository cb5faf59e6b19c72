//! The extremes matrix, quick cases (issue 10): every setting at and past its edges, each
//! case done within its stated bounds, refused with the reason, or stopped by an error that
//! names the cause and the cycle — never a panic, a hang or NaN. The long version, with the
//! table: `scripts/extremes.sh`. Cases and bounds: `support/extremes.rs`.

#[path = "support/extremes.rs"]
mod extremes;

use std::time::Duration;

/// Runs the quick cases of `groups`; on failure prints the table of all of them.
fn quick(groups: &[&str]) {
    let ctx = extremes::Ctx::new(Duration::from_secs(120));
    let cases: Vec<_> = extremes::cases().into_iter().filter(|c| groups.contains(&c.group)).collect();
    let rows = extremes::run_matrix(&cases, false, &ctx);
    assert!(rows.len() >= 10, "{groups:?}: only {} quick cases", rows.len());
    let bad: Vec<_> = rows.iter().filter(|r| !r.ok).map(|r| format!("{} / {}", r.group, r.name)).collect();
    assert!(bad.is_empty(), "not as expected: {bad:?}\n{}", extremes::table(&rows));
}

#[test]
fn friction_sample_size_and_material() {
    quick(&["μ", "N", "material"]);
}

#[test]
fn stiffness_confining_stress_k0_and_radius_ratio() {
    quick(&["kn·r", "σn", "K0", "radius ratio"]);
}

#[test]
fn time_step_and_global_damping() {
    quick(&["Δt", "α"]);
}

#[test]
fn contact_damping_loading_rate_and_servo_gain() {
    quick(&["β", "rate", "gain"]);
}
