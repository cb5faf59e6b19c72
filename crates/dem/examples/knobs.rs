//! Research probe (issue 9): shear a prepared sample with chosen numerical knobs and print the
//! history with quasi-static indicators, one CSV line per extract.
//!
//! `cargo run --release -p disco-dem --example knobs -- n=1000 mu=0.5 seed=1 knr=3.75e10
//!  alpha=0.03 frac=0.2 rate=5e-7 gain=1 beta=0 to=0.3 path=1 every=2000 cache=DIR`
//!
//! `rate` is ε̇12 (path 1) or |ε̇22| (path 2) per cycle at Δt = 0.2 Δt_crit of the soft
//! material (as campaign files give it); the physical rate is that over the soft step, the
//! same for every stiffness. `alpha` is the global damping as a fraction of 2/Δt_crit of the
//! material used. Samples are cached in `cache` (postcard).
use std::collections::HashMap;
use std::time::Instant;

use disco_dem::apparatus::control::{BoundaryMotion, Control};
use disco_dem::apparatus::servo::{Component, Servo, suggested_gain};
use disco_dem::apparatus::stage::{EndCondition, Stage};
use disco_dem::apparatus::test::{Event, TestRun};
use disco_dem::engine::damping::{Damping, DampingForm};
use disco_dem::prep::sample::{self, Sample, SampleSpec};
use disco_dem::prep::sizes;
use disco_dem::*;

fn main() {
    let kv: HashMap<String, String> = std::env::args()
        .skip(1)
        .filter_map(|a| a.split_once('=').map(|(k, v)| (k.to_string(), v.to_string())))
        .collect();
    let f = |k: &str, d: f64| kv.get(k).map_or(d, |s| s.parse().unwrap());
    let n = f("n", 1000.0) as usize;
    let mu = f("mu", 0.5);
    let seed = f("seed", 1.0) as u64;
    let knr = f("knr", 3.75e10);
    let alpha = f("alpha", 0.03);
    let frac = f("frac", 0.2);
    let rate = f("rate", 5e-7);
    let gain_f = f("gain", 1.0);
    let beta_f = f("beta", 0.0);
    let to = f("to", 0.3);
    let path = f("path", 1.0) as u8;
    let every = f("every", 2000.0);
    let cache = kv.get("cache").cloned().unwrap_or_else(|| "/work/scratch9/samples".into());
    std::fs::create_dir_all(&cache).unwrap();
    let sizes = sizes::scaled(&sizes::named("thesis-1000").unwrap(), n);
    let mut spec = SampleSpec::thesis(sizes, mu, seed);
    spec.kn_r = knr;
    let file = format!("{cache}/n{n}-mu{mu}-s{seed}-k{knr:e}-v3.bin");
    let t = Instant::now();
    let s: Sample = match std::fs::read(&file) {
        Ok(b) => postcard::from_bytes(&b).unwrap(),
        Err(_) => {
            let s = sample::prepare(&spec).unwrap();
            std::fs::write(&file, postcard::to_stdvec(&s).unwrap()).unwrap();
            eprintln!("prepared {file} in {:.1}s e0 {:.4} γ0 {:.3}", t.elapsed().as_secs_f64(), s.report.e0, s.report.gamma0);
            s
        }
    };
    let Sample { mut world, apparatus, .. } = s;
    // Soft-material standard step: campaign rates are per cycle of it.
    let soft = {
        let t = disco_dem::engine::material::size_family(&spec.sizes, 1.0, 3.75e10, 1.0, mu);
        let w = World::new(t, Domain::Open).unwrap();
        0.2 * w.critical_time_step().0
    };
    world.set_time_step_fraction(frac).unwrap();
    let (crit, _) = world.critical_time_step();
    world.set_contact_damping(beta_f * crit); // β as a fraction of Δt_crit
    let dt = world.params().dt;
    let per_time = rate / soft;
    let sn = -2.0e6;
    let gain = gain_f * suggested_gain(sn, knr, dt);
    let (r, servos) = match path {
        1 => ([[0.0, per_time], [per_time, 0.0]], vec![Servo::hold(Component::S11, sn), Servo::hold(Component::S22, sn)]),
        _ => ([[0.0, 0.0], [0.0, -per_time]], vec![Servo::hold(Component::S11, sn)]),
    };
    let eps_rate = if path == 1 { 2.0 * per_time } else { per_time };
    let cyc = |c: f64| (c * soft / dt).round() as u64;
    let stage = Stage {
        name: "shear".into(),
        control: Control { rate: r, servos, gain, integral_cycles: cyc(1000.0), track_cycles: 0, motion: BoundaryMotion::Responsive, affine: false },
        until: vec![EndCondition::DeviatoricStrain(to)],
        max_cycles: u64::MAX / 2,
        extract_every: cyc(every),
        relax: None,
        mu: None,
        damping: Some(Damping { form: DampingForm::parse(kv.get("form").map_or("absolute", |s| s.as_str())).unwrap(), coefficient: alpha }),
        dynamic: None,
    };
    let mut run = TestRun::new(world, apparatus, vec![stage], vec![]).unwrap();
    println!(
        "# n={n} mu={mu} seed={seed} knr={knr:e} alpha={alpha} form={} frac={frac} rate={rate:e} gain={gain_f} beta={beta_f} path={path} dt={dt:.3e} eps_rate/time={eps_rate:.3e}",
        kv.get("form").map_or("absolute", |s| s.as_str())
    );
    println!("eps_t,phi,phi_b,gamma_all,gamma,e,a,ratio,mean_ratio,damp_frac,ke_el,sn_err,cycle,wall,inertial");
    let t = Instant::now();
    loop {
        let ev = match run.advance(u64::MAX) {
            Ok(e) => e,
            Err(e) => {
                println!("# error at cycle {}: {e}", run.cycle());
                break;
            }
        };
        match ev {
            Event::Extract(_) => {
                let m = run.measure_now();
                let q = m.indicators;
                let sb = m.boundary_stress;
                let ab = m.packing.volume / m.packing.volume_in; // (2.5) is over V; put it over V_in
                let sbn = 0.5 * (sb[0][0] + sb[1][1]) * ab;
                let sbt = (0.5 * (sb[0][0] - sb[1][1])).hypot(0.5 * (sb[0][1] + sb[1][0])) * ab;
                let phi = (m.stress_inv.sigma_t / m.stress_inv.sigma_n.abs()).asin().to_degrees();
                let phib = (sbt / sbn.abs()).min(1.0).asin().to_degrees();
                println!(
                    "{:.4},{:.3},{:.3},{:.4},{:.4},{:.4},{:.4},{:.3},{:.4},{:.4},{:.3e},{:.4},{},{:.1},{:.3e}",
                    m.strain_inv.eps_t,
                    phi,
                    phib,
                    m.packing.gamma_all,
                    m.packing.gamma,
                    m.packing.void_ratio,
                    m.a,
                    m.balance.ratio,
                    m.balance.mean_ratio,
                    q.damping_stress_ratio,
                    q.kinetic_elastic,
                    m.stress_inv.sigma_n / sn - 1.0,
                    m.cycle,
                    t.elapsed().as_secs_f64(),
                    q.inertial_number,
                );
            }
            Event::Finished(_) => break,
            _ => {}
        }
    }
}
