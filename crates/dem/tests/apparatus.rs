//! The flexible-boundary apparatus on a real prepared sample: boundary = convex hull, strain
//! from boundary displacements (mode 1), static equilibrium (4.16) vs (2.5), the servo under
//! pure shear, the dense isotropic sample, and bit-identical resume.
//!
//! One 400-disc sample is prepared once per test binary and shared (≈3 s in release); it
//! is also cached in CARGO_TARGET_TMPDIR under a hash of the engine's sources, so test
//! runners that start one process per test (nextest) prepare it once per code change.

use std::f64::consts::FRAC_PI_4;
use std::sync::OnceLock;
use std::time::Instant;

use disco_dem::apparatus::measure::*;
use disco_dem::apparatus::boundary::convex_hull;
use disco_dem::apparatus::control::{BoundaryMotion, Control};
use disco_dem::prep::sample::{Sample, SampleSpec, prepare};
use disco_dem::apparatus::stage::*;
use disco_dem::apparatus::test::{Event, TestRun};
use disco_dem::*;
use disco_dem::{apparatus::*, prep::*};

#[path = "common/load_paths.rs"]
mod load_paths;
use load_paths::*;

use disco_dem::apparatus::servo::suggested_gain;

const SIGMA_N: f64 = -2.0e6;

fn spec(n: usize, mu: f64, seed: u64) -> SampleSpec {
    let sizes = sizes::scaled(&sizes::named("thesis-1000").unwrap(), n);
    SampleSpec::thesis(sizes, mu, seed)
}

/// `prepare(spec)`, cached on disk under a hash of the spec and of every engine source.
fn cached_prepare(spec: &SampleSpec) -> Sample {
    use std::hash::{DefaultHasher, Hash, Hasher};
    const SOURCES: &[&str] = &[
        include_str!("../src/apparatus/measure.rs"),
        include_str!("../src/apparatus/boundary.rs"),
        include_str!("../src/engine/contact.rs"),
        include_str!("../src/engine/cycle.rs"),
        include_str!("../src/apparatus/control.rs"),
        include_str!("../src/engine/discs.rs"),
        include_str!("../src/engine/domain.rs"),
        include_str!("../src/engine/health.rs"),
        include_str!("../src/engine/lanes.rs"),
        include_str!("../src/engine/material.rs"),
        include_str!("../src/engine/neighbor.rs"),
        include_str!("../src/prep/sample.rs"),
        include_str!("../src/apparatus/servo.rs"),
        include_str!("../src/prep/sizes.rs"),
        include_str!("../src/apparatus/stage.rs"),
        include_str!("../src/apparatus/test.rs"),
        include_str!("../src/engine/world.rs"),
    ];
    let mut h = DefaultHasher::new();
    SOURCES.hash(&mut h);
    format!("{spec:?}").hash(&mut h);
    let n: usize = spec.sizes.iter().map(|s| s.1).sum();
    let path = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("apparatus-sample-{n}-{:016x}.postcard", h.finish()));
    if let Ok(bytes) = std::fs::read(&path)
        && let Ok(mut s) = postcard::from_bytes::<Sample>(&bytes)
    {
        // Pair constants are derived data, rebuilt before measuring (as a cycle would).
        s.world.prepare();
        return s;
    }
    let s = prepare(spec).expect("sample preparation");
    // Write then rename: concurrent test processes race harmlessly (same bytes).
    let tmp = path.with_extension(format!("tmp{}", std::process::id()));
    if std::fs::write(&tmp, postcard::to_allocvec(&s).unwrap()).is_ok() {
        let _ = std::fs::rename(&tmp, &path);
    }
    s
}

fn shared() -> &'static Sample {
    static S: OnceLock<Sample> = OnceLock::new();
    S.get_or_init(|| {
        let t = Instant::now();
        let s = cached_prepare(&spec(400, 0.5, 1));
        eprintln!(
            "prepared (or loaded) 400 discs in {:.2}s: e0 {:.4} γ0 {:.3} stages {:?}",
            t.elapsed().as_secs_f64(),
            s.report.e0,
            s.report.gamma0,
            s.report.stage_cycles
        );
        s
    })
}

fn loading(w: &World, extract_every: u64) -> Loading {
    Loading {
        gain: suggested_gain(SIGMA_N, 3.75e10, w.params().dt),
        integral_cycles: 1000,
        track_cycles: 0,
        motion: BoundaryMotion::Responsive,
        extract_every,
        max_cycles: 200_000,
        relax: None,
        dynamic: None,
        // Measured on this sample: α = 0.01·2/Δt_crit (the compaction's) lets σn stray 1.06%
        // at extracts, 0.03 holds it within 0.5%, 0.1 gives 0.9% again.
        damping: Some(disco_dem::engine::damping::Damping::absolute(0.03)),
    }
}

fn run_all(run: &mut TestRun) -> Vec<Measurement> {
    let mut out = Vec::new();
    run.run_to_end(|e| {
        if let Event::Extract(m) = e {
            out.push((**m).clone());
        }
    })
    .expect("test runs");
    out
}

/// A thesis-size 1000-disc sample (also times the preparation).
fn big() -> &'static Sample {
    static S: OnceLock<Sample> = OnceLock::new();
    S.get_or_init(|| {
        let t = Instant::now();
        let s = cached_prepare(&spec(1000, 0.5, 3));
        eprintln!(
            "prepared (or loaded) 1000 discs in {:.2}s: e0 {:.4} γ0 {:.3} a {:.4} stages {:?}",
            t.elapsed().as_secs_f64(),
            s.report.e0,
            s.report.gamma0,
            s.report.final_state.a,
            s.report.stage_cycles
        );
        s
    })
}

/// Pure shear (load path 1) of the shared sample to εt = 3% at the thesis's rate
/// ε̇t Δt = 5e-7 (10% in 200,000 cycles).
fn sheared() -> &'static (Vec<Measurement>, TestRun) {
    static S: OnceLock<(Vec<Measurement>, TestRun)> = OnceLock::new();
    S.get_or_init(|| shear_to_3_percent(shared()))
}

/// The same for the thesis-size sample.
fn sheared_big() -> &'static (Vec<Measurement>, TestRun) {
    static S: OnceLock<(Vec<Measurement>, TestRun)> = OnceLock::new();
    S.get_or_init(|| shear_to_3_percent(big()))
}

fn shear_to_3_percent(s: &Sample) -> (Vec<Measurement>, TestRun) {
    {
        let s = s.clone();
        let l = loading(&s.world, 4000);
        let rate = 5e-7 / s.world.params().dt;
        let stages = vec![pure_shear(SIGMA_N, rate, 0.03, &l)];
        let mut run = TestRun::new(s.world, s.apparatus, stages, vec![]).unwrap();
        let t = Instant::now();
        let m = run_all(&mut run);
        eprintln!("pure shear to 3%: {} cycles in {:.2}s", run.world.cycle(), t.elapsed().as_secs_f64());
        for x in &m {
            eprintln!(
                "  εt {:.4} σn {:.5e} σt {:.4e} θσ {:.4} ratio {:.2e}",
                x.strain_inv.eps_t, x.stress_inv.sigma_n, x.stress_inv.sigma_t, x.stress_inv.theta_sigma, x.balance.ratio
            );
        }
        (m, run)
    }
}

fn centres(w: &World) -> Vec<[f64; 2]> {
    w.discs().kin.iter().map(|k| [k.x, k.y]).collect()
}

fn sorted(mut v: Vec<usize>) -> Vec<usize> {
    v.sort_unstable();
    v
}

#[test]
fn boundary_discs_are_the_convex_hull_of_the_centres_before_and_after_deformation() {
    let s = shared();
    let b = &s.apparatus.boundary;
    assert_eq!(sorted(b.vertices.clone()), sorted(convex_hull(&centres(&s.world))));
    assert!(b.vertices.len() > 20, "a 400-disc sample has a rim of boundary discs: {}", b.vertices.len());
    for (k, &isb) in b.is_boundary.iter().enumerate() {
        assert_eq!(isb, b.vertices.contains(&k));
    }
    let (_, run) = sheared();
    let mut run = run.clone();
    let before = run.apparatus.boundary.vertices.clone();
    run.measure_now();
    let b = &run.apparatus.boundary;
    assert_eq!(sorted(b.vertices.clone()), sorted(convex_hull(&centres(&run.world))));
    assert_ne!(sorted(before), sorted(s.apparatus.boundary.vertices.clone()), "shear changed the boundary set");
    // Every disc is inside or on the polygon, and V is the shoelace area of the hull.
    for k in 0..run.world.discs().len() {
        let d = &run.world.discs().kin[k];
        assert!(!b.outside(&run.world, [d.x, d.y]), "disc {k} outside the boundary polygon");
    }
    assert!(b.changes > 0);
}

#[test]
fn hull_update_is_cheap_next_to_a_cycle() {
    let mut s = shared().clone();
    let n = 2000;
    let t = Instant::now();
    s.world.run(n).unwrap();
    let cycle = t.elapsed().as_secs_f64() / n as f64;
    let t = Instant::now();
    for _ in 0..n {
        s.apparatus.boundary.update(&s.world);
    }
    let hull = t.elapsed().as_secs_f64() / n as f64;
    eprintln!("400 discs: cycle {:.2} µs, hull update {:.2} µs ({:.1}% of a cycle)", cycle * 1e6, hull * 1e6, 100.0 * hull / cycle);
    // The apparatus updates the hull every 10 cycles: its share must stay small.
    assert!(hull / 10.0 < 0.5 * cycle, "hull update {hull:.3e}s vs cycle {cycle:.3e}s");
}

/// Pure shear of the shared sample for the cycles that the prescribed rate needs for
/// εt = 1.5%, at a quarter of the thesis's rate; the measured εt at the end and the largest
/// ratio of the applied to the prescribed shear rate.
fn shear_for_1_5_percent_of_prescribed_strain(track_cycles: u64) -> (f64, f64) {
    let s = shared().clone();
    let mut l = loading(&s.world, 0);
    l.track_cycles = track_cycles;
    let rate = 0.25 * 5e-7 / s.world.params().dt;
    let n = (0.015 / (rate * s.world.params().dt)).round() as u64;
    let mut st = pure_shear(SIGMA_N, rate, 1.0, &l);
    st.until = vec![EndCondition::Cycles(n)];
    st.max_cycles = n;
    let mut run = TestRun::new(s.world, s.apparatus, vec![st], vec![]).unwrap();
    let mut most: f64 = 0.0;
    while !matches!(run.advance(1000).unwrap(), Event::Finished(_)) {
        most = most.max(run.apparatus.rate[0][1] / (0.5 * rate));
    }
    run.measure_now();
    let e = run.apparatus.gauge.eps;
    (strain_invariants(&e).eps_t, most)
}

#[test]
fn strain_tracking_strains_the_sample_at_the_prescribed_rate() {
    // DISC's open loop: the responsive boundary discs yield to their contact forces every
    // cycle, and the sample falls behind the prescribed strain. Tracking drives the boundary
    // until the measured strain follows it.
    let (open, open_most) = shear_for_1_5_percent_of_prescribed_strain(0);
    let (tracked, most) = shear_for_1_5_percent_of_prescribed_strain(2000);
    eprintln!("prescribed εt 0.015: open loop {open:.5} (rate ×{open_most:.2}), tracked {tracked:.5} (applied rate up to ×{most:.2})");
    assert!(open < 0.9 * 0.015, "the open loop lags: {open}");
    assert!((open_most - 1.0).abs() < 1e-12, "the open loop applies the prescribed rate");
    assert!((tracked - 0.015).abs() < 0.03 * 0.015, "tracked εt {tracked} against 0.015");
    assert!(most > 1.05 && most <= 1.0 + disco_dem::apparatus::control::MAX_TRACKING + 1e-9, "{most}");
}

#[test]
fn mode_1_strain_from_boundary_displacements_equals_the_imposed_homogeneous_strain() {
    let s = shared().clone();
    let dt = s.world.params().dt;
    let cycles = 5000u64;
    // v_i = L_ij x_j: compression along x1, extension along x2, shear and a rigid rotation.
    let l = [[-2.0e-6 / dt, 0.3e-6 / dt], [0.7e-6 / dt, 1.0e-6 / dt]];
    let control = Control { rate: l, servos: vec![], gain: 0.0, integral_cycles: 0, track_cycles: 0, motion: BoundaryMotion::Prescribed, affine: false };
    let stage = Stage {
        name: "mode 1".into(),
        control,
        until: vec![EndCondition::Cycles(cycles)],
        max_cycles: cycles,
        extract_every: 0,
        relax: None,
        mu: None,
        damping: None,
        dynamic: None,
    };
    let mut run = TestRun::new(s.world, s.apparatus, vec![stage], vec![]).unwrap();
    let m = run_all(&mut run);
    let e = m.last().unwrap().strain;
    let t = cycles as f64 * dt;
    // (4.17) gives ε_ij = ∂u_j/∂x_i = L_ji t.
    let want = [[l[0][0] * t, l[1][0] * t], [l[0][1] * t, l[1][1] * t]];
    let norm = want.iter().flatten().map(|x| x * x).sum::<f64>().sqrt();
    let err = (0..2).flat_map(|i| (0..2).map(move |j| (i, j))).map(|(i, j)| (e[i][j] - want[i][j]).powi(2)).sum::<f64>().sqrt();
    eprintln!("mode 1: measured {e:?} imposed {want:?} relative error {:.2e}", err / norm);
    assert!(err / norm < 0.01, "strain error {:.3e} of {norm:.3e}", err);
    let inv = strain_invariants(&e);
    assert!((inv.eps_n - (l[0][0] + l[1][1]) * t).abs() < 0.01 * norm);
    // Rotation: a counter-clockwise spin ω = (L21 − L12)/2 gives εw = −2ω t.
    assert!((inv.eps_w + (l[1][0] - l[0][1]) * t).abs() < 0.01 * norm, "εw {}", inv.eps_w);
}

#[test]
fn the_servo_holds_sigma_n_within_one_percent_through_pure_shear_at_theta_pi_over_4() {
    let (m, _) = sheared();
    assert!(m.len() >= 10, "{} extracts", m.len());
    let mut worst = 0.0f64;
    let mut worst_theta = 0.0f64;
    for x in m {
        let err = (x.stress_inv.sigma_n - SIGMA_N).abs() / SIGMA_N.abs();
        worst = worst.max(err);
        if x.strain_inv.eps_t >= 0.005 {
            worst_theta = worst_theta.max((x.stress_inv.theta_sigma - FRAC_PI_4).abs());
        }
    }
    let last = m.last().unwrap();
    eprintln!(
        "pure shear: worst σn error {:.3}%, worst |θσ − π/4| {:.4}, final εt {:.4} sinφ {:.3} εn {:.4}",
        100.0 * worst,
        worst_theta,
        last.strain_inv.eps_t,
        last.stress_inv.sigma_t / last.stress_inv.sigma_n.abs(),
        last.strain_inv.eps_n
    );
    assert!(worst < 0.01, "σn strayed {:.3}% from the target", 100.0 * worst);
    assert!(worst_theta < 0.05, "θσ strayed {worst_theta:.4} rad from π/4");
    assert!(last.strain_inv.eps_t >= 0.03);
    assert!(last.stress_inv.sigma_t / last.stress_inv.sigma_n.abs() > 0.2, "the sample carries shear");
}

/// Freeze the boundary and relax (10× damping) until the out-of-balance ratio is below 2e-3
/// (or 100 000 cycles).
fn relaxed(world: World, apparatus: control::Apparatus) -> (Measurement, TestRun) {
    let stage = Stage {
        name: "relax".into(),
        control: Control { rate: [[0.0; 2]; 2], servos: vec![], gain: 0.0, integral_cycles: 0, track_cycles: 0, motion: BoundaryMotion::Responsive, affine: false },
        until: vec![EndCondition::Cycles(1)],
        max_cycles: 1,
        extract_every: 0,
        relax: Some(Relax { damping_factor: 10.0, tol: 2e-3, max_cycles: 100_000 }),
        mu: None,
        damping: None,
        dynamic: None,
    };
    let mut run = TestRun::new(world, apparatus, vec![stage], vec![]).unwrap();
    let m = run_all(&mut run).pop().unwrap();
    (m, run)
}

fn rel(a: &Tensor, b: &Tensor, scale: f64) -> f64 {
    (0..2).flat_map(|i| (0..2).map(move |j| (i, j))).map(|(i, j)| (a[i][j] - b[i][j]).abs()).fold(0.0, f64::max) / scale
}

/// After pure shear to εt = 3% and a relaxation, at the thesis's 1000 discs. (The 400-disc
/// sample gives 3.1% over V_in and 6.2% over V: the boundary layer's share is known only to
/// about its own fluctuation, which shrinks with N like the layer.)
#[test]
fn static_equilibrium_contact_stress_matches_boundary_force_stress() {
    let (_, run) = sheared_big();
    let (m, run) = relaxed(run.world.clone(), run.apparatus.clone());
    let b = &run.apparatus.boundary;
    let full = full_contact_stress(&run.world, b);
    let sn = m.stress_inv.sigma_n.abs();
    // Static: 5× under DISC's quasi-static criterion (the relaxation aims at 2e-3).
    assert!(m.balance.quasi_static && m.balance.ratio < 5e-3, "relaxed: ratio {}", m.balance.ratio);
    // The complete contact sum equals (2.5) in static equilibrium.
    let d_full = rel(&full, &m.boundary_stress, sn);
    // (4.16), averaged over the region inside the boundary layer, agrees with it.
    let d_416 = rel(&m.stress, &m.boundary_stress, sn);
    // Over the whole polygon it would be low by the layer's share.
    let raw = m.stress.map(|r| r.map(|x| x * m.packing.volume_in / m.packing.volume));
    let d_raw = rel(&raw, &m.boundary_stress, sn);
    let asym = (m.stress[0][1] - m.stress[1][0]).abs() / m.stress_inv.sigma_t;
    eprintln!(
        "relaxed sheared sample: (4.16) {:?}\n  (2.5) {:?}\n  full {:?}\n  |full − (2.5)| {:.3}% |(4.16) − (2.5)| {:.2}% (over V: {:.2}%) of σn; |σ12 − σ21| {:.3}% of σt",
        m.stress, m.boundary_stress, full, 100.0 * d_full, 100.0 * d_416, 100.0 * d_raw, 100.0 * asym
    );
    assert!(d_full < 0.01, "complete contact sum vs (2.5): {:.3}%", 100.0 * d_full);
    assert!(asym < 0.01, "σ12 vs σ21: {:.3}% of σt", 100.0 * asym);
    assert!(d_416 < 0.03, "(4.16) vs (2.5): {:.2}% of σn", 100.0 * d_416);
    assert!(d_raw > d_416, "the boundary layer is real: over V {:.2}%, over V_in {:.2}%", 100.0 * d_raw, 100.0 * d_416);
}

/// Of a prepared (relaxed) sample: |(4.16) − (2.5)| / |σn| with (4.16) over V_in, and the same
/// with (4.16) over the whole polygon V (the boundary-layer term left in).
fn boundary_layer(s: &Sample) -> (f64, f64) {
    let m = &s.report.final_state;
    let sn = m.stress_inv.sigma_n.abs();
    let d = rel(&m.stress, &m.boundary_stress, sn);
    let raw = m.stress.map(|r| r.map(|x| x * m.packing.volume_in / m.packing.volume));
    let d_raw = rel(&raw, &m.boundary_stress, sn);
    eprintln!(
        "{} discs ({} on the boundary): |(4.16) − (2.5)| = {:.2}% of σn over V_in = {:.4} V, {:.2}% over V (ratio {:.1e})",
        s.world.discs().len(),
        m.boundary_discs,
        100.0 * d,
        m.packing.volume_in / m.packing.volume,
        100.0 * d_raw,
        m.balance.ratio
    );
    (d, d_raw)
}

/// The boundary-layer term (the difference with (4.16) taken over the whole polygon) shrinks
/// with the sample: 14.6% at 200 discs, 5.1% at 1000 (∝ 1/√N predicts a factor √5 ≈ 2.2). With
/// the layer's area taken out, (4.16) and (2.5) agree within 3% at the thesis's size.
#[test]
fn the_boundary_layer_difference_shrinks_with_sample_size() {
    let (_, raw200) = boundary_layer(&cached_prepare(&spec(200, 0.5, 3)));
    let (d1000, raw1000) = boundary_layer(big());
    assert!(raw1000 < 0.6 * raw200, "200 discs {raw200:.4}, 1000 discs {raw1000:.4}");
    assert!(d1000 < 0.03, "(4.16) over V_in vs (2.5) at 1000 discs: {:.2}%", 100.0 * d1000);
}

/// A larger sample: the agreement holds at 4000 discs too (measured 0.86%; prepared in about
/// 50–60 s).
#[test]
#[ignore = "slow (about 60 s): cargo test --release -p disco-dem --test apparatus -- --ignored"]
fn boundary_layer_is_under_three_percent_for_a_large_sample() {
    let s = prepare(&spec(4000, 0.5, 3)).unwrap();
    eprintln!("4000 discs: stages {:?} {:?}", s.report.stage_cycles, s.report.stage_ends);
    assert!(boundary_layer(&s).0 < 0.03);
}

/// The contact-normal anisotropy of an isotropic sample is a noise of order √(8/M_V) for
/// independent normals (0.05 at M_V ≈ 3000), less for a dense packing; so the a < 0.05
/// check is made on the 1000-disc sample, the size the thesis used.
#[test]
fn the_dense_isotropic_sample_is_isotropic_and_quasi_static() {
    let s = big();
    let m = &s.report.final_state;
    let p = &m.packing;
    eprintln!(
        "dense sample: e0 {:.4} γ0 {:.3} m_v {:.4} (5.1: {:.4}) l0 {:.4} a {:.4} σ {:?} ratio {:.2e} vmax {:.2e}",
        p.void_ratio, p.gamma, p.m_v, p.m_v_from_5_1(), p.l0, m.a, m.stress, m.balance.ratio, m.balance.max_speed
    );
    assert!(m.a < 0.05, "second-order contact anisotropy a = {}", m.a);
    // Uniform: no loose core (boundary-only compaction left 0.38 at 4000 discs). The ratio
    // scatters with the realization: 35 preparations of 1000 discs (10 seeds, by builds that
    // round differently) gave 0.93–1.12, mean 1.04, sd 0.05; this seed gives 1.10.
    let core = s.report.core_stress_ratio;
    assert!((core - 1.0).abs() < 0.15, "σn within half the radius / σn of the sample: {core:.3}");
    assert!(m.balance.quasi_static && m.balance.ratio < 0.01);
    eprintln!("mean out-of-balance ratio {:.2e}", m.balance.mean_ratio);
    assert!(m.balance.mean_ratio > 0.0 && m.balance.mean_ratio < 0.01, "mean ratio {:.2e}", m.balance.mean_ratio);
    // Speeds: under 1e-5 of the smallest radius per cycle.
    assert!(m.balance.max_speed * s.world.params().dt < 1e-5 * 0.5, "vmax {}", m.balance.max_speed);
    assert!(shared().report.final_state.balance.quasi_static, "the 400-disc sample too");
    assert!((m.stress_inv.sigma_n - SIGMA_N).abs() < 0.03 * SIGMA_N.abs(), "σn {}", m.stress_inv.sigma_n);
    assert!(m.stress_inv.sigma_t < 0.03 * SIGMA_N.abs(), "isotropic: σt {}", m.stress_inv.sigma_t);
    assert!(p.gamma > 2.5 && p.gamma < 4.5, "γ0 {}", p.gamma);
    assert!(p.void_ratio > 0.1 && p.void_ratio < 0.35, "e0 {}", p.void_ratio);
    assert_eq!(s.report.e0, p.void_ratio);
    // (5.1), with the interior discs' γ and m_v over V_in against the polygon's e.
    assert!((p.m_v - p.m_v_from_5_1()).abs() < 0.05 * p.m_v, "m_v {} (5.1) {}", p.m_v, p.m_v_from_5_1());
    // Every contact vector is a unit normal with a loaded contact, and belongs to a
    // non-boundary disc: one per such side of every loaded contact, as (4.16) sums them.
    let b = &s.apparatus.boundary;
    let v = contact_vectors(&s.world, b);
    let loaded: Vec<_> = s.world.contacts().filter(|c| c.force.fn_ > 0.0).collect();
    let sides: usize = loaded.iter().map(|c| usize::from(!b.is_boundary[c.i]) + usize::from(!b.is_boundary[c.j])).sum();
    assert_eq!(v.len(), sides);
    assert_eq!(p.contacts, loaded.iter().filter(|c| !(b.is_boundary[c.i] && b.is_boundary[c.j])).count());
    assert!(v.iter().all(|c| !b.is_boundary[c.disc]));
    assert!(v.iter().all(|c| c.fn_ > 0.0 && (c.nx.hypot(c.ny) - 1.0).abs() < 1e-12 && c.l > 0.0));
}

/// The contact vectors handed to the fabric analysis are exactly those (4.16) sums: rebuilt
/// from them, σ_ij = m_v ⟨f_i l_j⟩ = (1/V_in) Σ (−f_n n_i + f_t t_i) l n_j equals the
/// measured stress to rounding, so a percent error of (3.43)–(3.47) is the theory's, never
/// a book-keeping gap between the two sets.
#[test]
fn the_contact_vectors_carry_exactly_the_measured_stress() {
    let s = big();
    let m = &s.report.final_state;
    let v = contact_vectors(&s.world, &s.apparatus.boundary);
    let mut sum = [[0.0; 2]; 2];
    for c in &v {
        let f = [-c.fn_ * c.nx - c.ft * c.ny, -c.fn_ * c.ny + c.ft * c.nx];
        let n = [c.nx, c.ny];
        for i in 0..2 {
            for j in 0..2 {
                sum[i][j] += f[i] * c.l * n[j] / m.packing.volume_in;
            }
        }
    }
    assert!(rel(&sum, &m.stress, m.stress_inv.sigma_n.abs()) < 1e-9, "{sum:?} vs {:?}", m.stress);
    assert!((m.packing.m_v - v.len() as f64 / m.packing.volume_in).abs() < 1e-12);
}

#[test]
fn sub_assembly_of_the_centre_sees_the_sample_stress() {
    let s = shared();
    let c = s.apparatus.boundary.centroid;
    let rc = 0.6 * (s.apparatus.boundary.area / std::f64::consts::PI).sqrt();
    let sub = sub_assembly(&s.world, &Circle { centre: c, radius: rc });
    let m = &s.report.final_state;
    eprintln!("sub-assembly r = {rc:.2}: σ {:?} γ {:.3} e {:.4}", sub.stress, sub.packing.gamma, sub.packing.void_ratio);
    assert!(sub.packing.discs > 50);
    assert!(sub.a < 0.2);
    assert!((sub.invariants.sigma_n - m.stress_inv.sigma_n).abs() < 0.15 * m.stress_inv.sigma_n.abs());
}

#[test]
fn a_checkpointed_and_resumed_test_is_bit_identical() {
    let s = shared().clone();
    let mut l = loading(&s.world, 1000);
    l.relax = Some(Relax { damping_factor: 10.0, tol: 0.05, max_cycles: 300 });
    let rate = 1e-6 / s.world.params().dt;
    let stages = vec![pure_shear(SIGMA_N, rate, 0.004, &l), servo_to(SIGMA_N, SIGMA_N, 500, 0.01, 0.5, &l)];
    let mut a = TestRun::new(s.world.clone(), s.apparatus.clone(), stages.clone(), vec![]).unwrap();
    let ma = run_all(&mut a);
    let mut b = TestRun::new(s.world, s.apparatus, stages, vec![]).unwrap();
    let mut mb = Vec::new();
    let mut calls = 0;
    loop {
        let e = b.advance(777).unwrap();
        calls += 1;
        if calls % 5 == 0 {
            let bytes = postcard::to_allocvec(&b).unwrap();
            b = postcard::from_bytes(&bytes).unwrap();
        }
        match e {
            Event::Extract(m) => mb.push(*m),
            Event::Finished(_) => break,
            _ => {}
        }
    }
    assert!(ma.len() >= 4);
    assert_eq!(ma, mb, "extracts differ");
    assert_eq!(a.world.cycle(), b.world.cycle());
    for (x, y) in a.world.discs().kin.iter().zip(&b.world.discs().kin) {
        assert_eq!(x, y);
    }
}

/// A test of stage A, continued with stages [A, B] after its end (through a serialised copy,
/// as the runner stores it), is the test of [A, B] bit for bit; other stages are refused.
#[test]
fn a_test_continued_with_more_stages_is_the_test_made_with_them() {
    let s = shared().clone();
    let l = loading(&s.world, 1000);
    let rate = 1e-6 / s.world.params().dt;
    let stages = vec![pure_shear(SIGMA_N, rate, 0.004, &l), servo_to(SIGMA_N, SIGMA_N, 500, 0.01, 0.5, &l)];
    let mut whole = TestRun::new(s.world.clone(), s.apparatus.clone(), stages.clone(), vec![]).unwrap();
    let all = run_all(&mut whole);
    let mut first = TestRun::new(s.world, s.apparatus, stages[..1].to_vec(), vec![]).unwrap();
    let mut m = run_all(&mut first);
    assert!(m.len() >= 3 && all.len() > m.len(), "{} and {} extracts", m.len(), all.len());
    let mut wrong = first.clone();
    let e = wrong.continue_with(vec![stages[1].clone()]).unwrap_err();
    assert!(e.to_string().contains("first 1 are the ones it ran"), "{e}");
    let mut next: TestRun = postcard::from_bytes(&postcard::to_allocvec(&first).unwrap()).unwrap();
    next.continue_with(stages.clone()).unwrap();
    assert_eq!(next.finished(), None);
    m.extend(run_all(&mut next));
    assert_eq!(m, all, "extracts differ");
    assert_eq!(next.world.discs().kin, whole.world.discs().kin);
    // Given only the stages it ran, a finished test stays finished.
    let mut again = first.clone();
    again.continue_with(stages[..1].to_vec()).unwrap();
    assert_eq!(again.advance(10).unwrap(), Event::Finished(test::FinishReason::Completed));
    // In the middle of a stage it cannot go on with others.
    let mut mid = TestRun::new(whole.world.clone(), whole.apparatus.clone(), stages[..1].to_vec(), vec![]).unwrap();
    mid.advance(10).unwrap();
    assert!(mid.continue_with(stages.clone()).is_err());
}

/// A test keeps the pair forces only in the passes whose forces it reads (refreshes,
/// extracts, relaxation, stage ends by a cycle count): its extracts and state are bit for bit
/// those of a test whose every pass keeps them. Extracts every 735 cycles (not a refresh's
/// multiple), relaxation before them, and a stage that ends on 1234 cycles.
#[test]
fn a_test_keeps_the_pair_forces_exactly_where_it_reads_them() {
    for relax in [None, Some(Relax { damping_factor: 10.0, tol: 0.05, max_cycles: 300 })] {
        let s = shared().clone();
        let mut l = loading(&s.world, 735);
        l.relax = relax;
        let rate = 1e-6 / s.world.params().dt;
        let mut by_count = servo_to(SIGMA_N, SIGMA_N, 500, 0.01, 0.5, &l);
        by_count.until = vec![EndCondition::Cycles(1234)];
        let stages = vec![pure_shear(SIGMA_N, rate, 0.003, &l), by_count];
        let mut kept = TestRun::new(s.world.clone(), s.apparatus.clone(), stages.clone(), vec![]).unwrap();
        kept.world.keep_pair_forces(true);
        let mut skipped = TestRun::new(s.world, s.apparatus, stages, vec![]).unwrap();
        let (a, b) = (run_all(&mut kept), run_all(&mut skipped));
        assert!(a.len() >= 4, "{} extracts", a.len());
        assert_eq!(a, b, "extracts differ (relaxation {relax:?})");
        assert_eq!(kept.world.discs().kin, skipped.world.discs().kin);
        assert_eq!(kept.world.cycle(), skipped.world.cycle());
    }
}

/// Reading the pair forces after a pass that did not keep them is a bug, caught in debug builds.
#[test]
#[cfg(debug_assertions)]
#[should_panic(expected = "did not keep them")]
fn reading_pair_forces_a_pass_did_not_keep_panics_in_a_debug_build() {
    let mut w = shared().world.clone();
    w.skip_pair_forces_once();
    w.step().unwrap();
    let _ = w.contacts().count();
}

#[test]
fn bad_stage_settings_are_refused() {
    let s = shared();
    let l = loading(&s.world, 0);
    let mut st = pure_shear(SIGMA_N, 1.0, 0.01, &l);
    st.until.clear();
    let e = TestRun::new(s.world.clone(), s.apparatus.clone(), vec![st], vec![]).unwrap_err();
    assert!(e.to_string().contains("no end condition"), "{e}");
    let mut st = pure_shear(SIGMA_N, 1.0, 0.01, &l);
    st.mu = Some(-0.1);
    let e = TestRun::new(s.world.clone(), s.apparatus.clone(), vec![st], vec![]).unwrap_err();
    assert!(e.to_string().contains("≥ 0"), "{e}");
    assert!(load_path(5, SIGMA_N, 1.0, 0.1, &l).is_err());
    let mut bad = spec(50, 0.5, 1);
    bad.sizes[0].0 = -1.0;
    assert!(prepare(&bad).is_err());
}

/// Run `stages` on a copy of the shared sample; extracts with the stage index they ended.
fn run_stages(stages: Vec<Stage>) -> (Vec<Measurement>, Vec<(usize, test::EndReason)>) {
    let s = shared().clone();
    let mut run = TestRun::new(s.world, s.apparatus, stages, vec![]).unwrap();
    let (mut m, mut ends) = (Vec::new(), Vec::new());
    run.run_to_end(|e| match e {
        Event::Extract(x) => m.push((**x).clone()),
        Event::StageDone { stage, reason } => ends.push((*stage, *reason)),
        _ => {}
    })
    .unwrap();
    (m, ends)
}

#[test]
fn unload_reload_returns_to_the_hydrostatic_state_and_shears_again() {
    let w = &shared().world;
    let l = loading(w, 2000);
    let rate = 1e-6 / w.params().dt;
    let stages = unload_reload(1, SIGMA_N, rate, 0.01, 0.015, 2000, &l).unwrap();
    assert_eq!(stages.len(), 3);
    let (m, ends) = run_stages(stages);
    assert!(ends.iter().all(|e| matches!(e.1, test::EndReason::Condition(_))), "{ends:?}");
    let at_end = |stage: usize| m.iter().rfind(|x| x.stage == stage).unwrap();
    let (loaded, unloaded, reloaded) = (at_end(0), at_end(1), at_end(2));
    let ratio = |x: &Measurement| x.stress_inv.sigma_t / x.stress_inv.sigma_n.abs();
    eprintln!(
        "unload/reload: sinφ {:.3} → {:.4} → {:.3}; εt {:.4} → {:.4} → {:.4}",
        ratio(loaded), ratio(unloaded), ratio(reloaded),
        loaded.strain_inv.eps_t, unloaded.strain_inv.eps_t, reloaded.strain_inv.eps_t
    );
    assert!(ratio(loaded) > 0.2);
    assert!(ratio(unloaded) < 0.02, "back to σ = σn·I");
    assert!((unloaded.stress_inv.sigma_n - SIGMA_N).abs() < 0.01 * SIGMA_N.abs());
    assert!(unloaded.strain_inv.eps_t < loaded.strain_inv.eps_t, "unloading recovers some strain");
    assert!(reloaded.strain_inv.eps_t >= 0.015 && ratio(reloaded) > 0.2);
}

#[test]
fn biaxial_compression_holds_sigma_11_and_k0_servo_reaches_the_stress_ratio() {
    let w = &shared().world;
    let l = loading(w, 2000);
    let rate = 5e-7 / w.params().dt;
    let (m, _) = run_stages(load_path(2, SIGMA_N, rate, 0.01, &l).unwrap());
    for x in m.iter().filter(|x| x.strain_inv.eps_t > 0.003) {
        assert!((x.stress[0][0] - SIGMA_N).abs() < 0.01 * SIGMA_N.abs(), "σ11 {}", x.stress[0][0]);
        assert!(x.stress[1][1] < x.stress[0][0], "x2 is the most compressive direction");
        // (3.42), tension positive: the least compressive direction, x1. σ12 is not
        // controlled in mode 2, so the fabric of a 400-disc sample tilts it a little.
        let t = x.stress_inv.theta_sigma;
        assert!(t.min(std::f64::consts::PI - t) < 0.15, "θσ {t}");
    }
    let k0 = 1.5;
    let s11 = 2.0 * SIGMA_N / (1.0 + k0);
    let (m, ends) = run_stages(vec![servo_to(s11, k0 * s11, 2000, 0.005, 0.5, &l)]);
    let x = m.last().unwrap();
    eprintln!("K0 servo: σ22/σ11 = {:.4} after {ends:?}", x.stress[1][1] / x.stress[0][0]);
    assert!(matches!(ends[0].1, test::EndReason::Condition(0)));
    assert!((x.stress[1][1] / x.stress[0][0] - k0).abs() < 0.015);
}

#[test]
fn a_test_that_becomes_dynamic_stops_or_fails_as_asked() {
    let w = &shared().world;
    let mut l = loading(w, 100);
    // Shearing keeps the out-of-balance ratio far above 1e-3, so this rule trips at the third
    // extract.
    let rule = DynamicRule { ratio: 1e-3, extracts: 3 };
    l.dynamic = Some(OnDynamic::Stop);
    let rate = 1e-6 / w.params().dt;
    let s = shared().clone();
    let mut run =
        TestRun::new(s.world, s.apparatus, vec![pure_shear(SIGMA_N, rate, 0.05, &l)], vec![]).unwrap().with_dynamic_rule(rule).unwrap();
    let r = run.run_to_end(|_| {}).unwrap();
    assert_eq!(r, test::FinishReason::Dynamic { stage: 0 });
    assert!(run.stage_cycles < 1000, "stopped early: {}", run.stage_cycles);
    assert_eq!(run.advance(10).unwrap(), Event::Finished(r), "finished stays finished");
    l.dynamic = Some(OnDynamic::Fail);
    let s = shared().clone();
    let mut run =
        TestRun::new(s.world, s.apparatus, vec![pure_shear(SIGMA_N, rate, 0.05, &l)], vec![]).unwrap().with_dynamic_rule(rule).unwrap();
    let e = run.run_to_end(|_| {}).unwrap_err();
    assert!(matches!(e, test::TestError::Dynamic { .. }) && e.to_string().contains("became dynamic"), "{e}");
}

/// The count of dynamic extracts is the sample's: a stage that does not act on it still
/// counts, and the next stage stops as soon as the run reaches the rule's length.
#[test]
fn the_became_dynamic_count_runs_across_stages() {
    let w = &shared().world;
    let mut l = loading(w, 100);
    let rate = 1e-6 / w.params().dt;
    let mut first = pure_shear(SIGMA_N, rate, 0.05, &l);
    first.until = vec![EndCondition::Cycles(200)];
    l.dynamic = Some(OnDynamic::Stop);
    let second = pure_shear(SIGMA_N, rate, 0.05, &l);
    let s = shared().clone();
    let rule = DynamicRule { ratio: 1e-3, extracts: 3 };
    let mut run = TestRun::new(s.world, s.apparatus, vec![first, second], vec![]).unwrap().with_dynamic_rule(rule).unwrap();
    let mut ends = Vec::new();
    let r = run
        .run_to_end(|e| {
            if let Event::StageDone { stage, reason } = e {
                ends.push((*stage, *reason));
            }
        })
        .unwrap();
    // Extracts at 100 and 200 cycles of stage 0 (which carries on), then the first of stage 1.
    assert_eq!(r, test::FinishReason::Dynamic { stage: 1 });
    assert_eq!(ends[0], (0, test::EndReason::Condition(0)));
    assert!(matches!(ends[1], (1, test::EndReason::Dynamic { ratio }) if ratio > 1e-3), "{ends:?}");
    assert_eq!(run.stage_cycles, 100);
    assert!(DynamicRule::default().ratio == 1.0 && DynamicRule::default().extracts == 3);
    assert!(TestRun::new(shared().world.clone(), shared().apparatus.clone(), vec![pure_shear(SIGMA_N, rate, 0.05, &l)], vec![])
        .unwrap()
        .with_dynamic_rule(DynamicRule { ratio: 1.0, extracts: 0 })
        .is_err());
}

#[test]
fn an_external_end_condition_ends_the_stage_only_when_the_caller_says_so() {
    let s = shared();
    let l = loading(&s.world, 200);
    let mut st = pure_shear(SIGMA_N, 5e-7 / s.world.params().dt, 0.5, &l);
    st.until = vec![EndCondition::External];
    let mut run = TestRun::new(s.world.clone(), s.apparatus.clone(), vec![st], vec![]).unwrap();
    // Without the caller's word, the stage goes on through extracts.
    let mut extracts = 0;
    while extracts < 3 {
        match run.advance(10_000).unwrap() {
            Event::Extract(_) => extracts += 1,
            Event::StageDone { .. } | Event::Finished(_) => panic!("the stage ended by itself"),
            Event::Progress => {}
        }
    }
    assert!(run.end_stage_external(1).is_err(), "no such condition");
    run.end_stage_external(0).unwrap();
    assert_eq!(
        run.advance(10_000).unwrap(),
        Event::StageDone { stage: 0, reason: disco_dem::apparatus::test::EndReason::Condition(0) }
    );
    assert!(matches!(run.advance(10_000).unwrap(), Event::Finished(_)));
    assert!(run.end_stage_external(0).is_err(), "finished tests have no stage to end");
}

/// Ten times stiffer discs need √10 more cycles for the same compaction: the preparation
/// scales its budgets, so the sample still reaches its stress (before the scaling a 1000-disc
/// sample stopped at σn = −5.5e5 of −2.0e6 and e0 = 0.26).
#[test]
fn a_stiff_sample_is_compacted_to_its_stress() {
    let mut sp = spec(200, 0.5, 3);
    sp.kn_r = 3.75e11;
    assert!((sample::stiffness_scale(&sp) - 10f64.sqrt()).abs() < 1e-12);
    let s = cached_prepare(&sp);
    let m = &s.report.final_state;
    eprintln!("stiff 200 discs: e0 {:.4} γ0 {:.3} σn {:.4e} stages {:?}", s.report.e0, s.report.gamma0, m.stress_inv.sigma_n, s.report.stage_cycles);
    assert!((m.stress_inv.sigma_n - SIGMA_N).abs() < 0.05 * SIGMA_N.abs(), "σn {:.4e}", m.stress_inv.sigma_n);
    assert!(m.balance.quasi_static);
}

/// A preparation cut short (a 3000-cycle budget) does not hand back an under-stressed sample.
#[test]
fn a_sample_that_does_not_reach_its_stress_is_an_error() {
    let mut sp = spec(200, 0.5, 3);
    sp.max_cycles = 3000;
    match prepare(&sp) {
        Err(e @ sample::SampleError::NotConverged { .. }) => {
            let msg = e.to_string();
            eprintln!("{msg}");
            assert!(msg.contains("did not converge"), "{msg}");
        }
        Err(e) => panic!("another error: {e}"),
        Ok(s) => panic!("accepted a sample at σn {:.4e}", s.report.final_state.stress_inv.sigma_n),
    }
}
