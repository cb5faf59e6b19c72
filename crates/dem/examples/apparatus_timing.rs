//! Times sample preparation and a pure-shear test (load path 1) on the apparatus.
//! `cargo run --release -p disco-dem --example apparatus_timing -- [discs] [eps_t] [mu] [seed] [sizes]`
//! (defaults: 1000 discs of `thesis-1000`, εt = 10%, μ = 0.5, seed 1; `sizes` is a shipped
//! distribution name, scaled to `discs`).
use std::time::Instant;

use disco_dem::apparatus::control::BoundaryMotion;
use disco_dem::apparatus::servo::suggested_gain;
use disco_dem::apparatus::test::{Event, TestRun};
use disco_dem::prep::sample::{SampleSpec, prepare};
use disco_dem::prep::sizes;

#[path = "../tests/common/load_paths.rs"]
mod load_paths;
use load_paths::{Loading, pure_shear};

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let arg = |k: usize, d: &str| a.get(k).cloned().unwrap_or_else(|| d.to_string());
    let n: usize = arg(1, "1000").parse().expect("discs");
    let eps_t: f64 = arg(2, "0.1").parse().expect("eps_t");
    let mu: f64 = arg(3, "0.5").parse().expect("mu");
    let seed: u64 = arg(4, "1").parse().expect("seed");
    let sizes = sizes::scaled(&sizes::named(&arg(5, "thesis-1000")).expect("shipped distribution"), n);
    let t = Instant::now();
    // DISCO_KNR: kn·r of the discs (default the thesis's 3.75e10).
    let env = |k: &str| std::env::var(k).ok().map(|v| v.parse::<f64>().expect(k));
    let kn_r = env("DISCO_KNR").unwrap_or(3.75e10);
    let mut spec = SampleSpec::thesis(sizes, mu, seed);
    spec.kn_r = kn_r;
    let s = prepare(&spec).expect("preparation");
    let r = &s.report;
    println!(
        "prepared {n} discs in {:.2}s: e0 {:.4} γ0 {:.3} a {:.4} σn {:.4e} ratio {:.1e} stage cycles {:?} {:?}",
        t.elapsed().as_secs_f64(),
        r.e0,
        r.gamma0,
        r.final_state.a,
        r.final_state.stress_inv.sigma_n,
        r.final_state.balance.ratio,
        r.stage_cycles,
        r.stage_ends
    );
    let dt = s.world.params().dt;
    let l = Loading {
        gain: suggested_gain(-2.0e6, kn_r, dt),
        integral_cycles: 1000, track_cycles: 0,
        // DISCO_PRESCRIBED=1: boundary velocities imposed outright instead of DISC's response.
        motion: if std::env::var_os("DISCO_PRESCRIBED").is_some() { BoundaryMotion::Prescribed } else { BoundaryMotion::Responsive },
        extract_every: 10_000,
        max_cycles: 2_000_000,
        // DISCO_RELAX=1: relax (frozen boundary, 10× damping, to a 5% out-of-balance ratio or
        // 2000 cycles) before every extract, as DISC could.
        relax: std::env::var_os("DISCO_RELAX").map(|_| disco_dem::apparatus::stage::Relax::default()),
        dynamic: None,
        // DISCO_DAMPING: global damping α as a fraction of 2/Δt_crit (default 0.03, the
        // executor's).
        damping: Some(disco_dem::engine::damping::Damping::absolute(env("DISCO_DAMPING").unwrap_or(0.03))),
    };
    // DISCO_RATE: ε̇t per cycle (default 5e-7, the thesis's; stiff discs need 5e-7/√10 for the
    // same rate per unit time).
    let rate = env("DISCO_RATE").unwrap_or(5e-7) / dt;
    let mut run = TestRun::new(s.world, s.apparatus, vec![pure_shear(-2.0e6, rate, eps_t, &l)], vec![]).expect("test");
    let t = Instant::now();
    let c0 = run.world.cycle();
    let mut worst: f64 = 0.0;
    run.run_to_end(|e| {
        if let Event::Extract(m) = e {
            worst = worst.max((m.stress_inv.sigma_n + 2.0e6).abs() / 2.0e6);
            println!(
                "  cycle {} εt {:.4} εn {:.5} σn {:.4e} sinφ {:.3} θσ {:.3} γ {:.3} e {:.4} a {:.3} ratio {:.2e} quasi-static {}",
                m.cycle,
                m.strain_inv.eps_t,
                m.strain_inv.eps_n,
                m.stress_inv.sigma_n,
                m.stress_inv.sigma_t / m.stress_inv.sigma_n.abs(),
                m.stress_inv.theta_sigma,
                m.packing.gamma,
                m.packing.void_ratio,
                m.a,
                m.balance.ratio,
                m.balance.quasi_static
            );
        }
    })
    .expect("pure shear");
    let cycles = run.world.cycle() - c0;
    let wall = t.elapsed().as_secs_f64();
    println!(
        "pure shear to εt {eps_t}: {cycles} cycles in {wall:.2}s ({:.3e} disc-cycles/s), worst σn error {:.3}%",
        (cycles as f64) * n as f64 / wall,
        100.0 * worst
    );
}
