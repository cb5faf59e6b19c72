//! Probe: prepare a sample with the apparatus, printing the compaction's progress.
//! `cargo run --release -p disco-dem --example apparatus_probe -- N [mu] [seed]`
use disco_dem::*;
use disco_dem::{apparatus::*, prep::*};
use disco_dem::prep::sample::*;
use disco_dem::apparatus::test::*;
use std::time::Instant;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let n: usize = args.get(1).map_or(400, |s| s.parse().unwrap());
    let mu: f64 = args.get(2).map_or(0.5, |s| s.parse().unwrap());
    let seed: u64 = args.get(3).map_or(1, |s| s.parse().unwrap());
    let sizes = sizes::scaled(&sizes::named("thesis-1000").unwrap(), n);
    let spec = SampleSpec::thesis(sizes, mu, seed);
    let t = Instant::now();
    let (pos, ty) = place(&spec).unwrap();
    println!("placed {} in {:.3}s", pos.len(), t.elapsed().as_secs_f64());
    {
        let rmax_c = pos.iter().map(|p| p[0].hypot(p[1])).fold(0.0, f64::max);
        for frac in [0.25, 0.5, 0.75, 0.9] {
            let rc = frac * rmax_c;
            let a: f64 = pos.iter().zip(&ty).filter(|(p, _)| p[0].hypot(p[1]) < rc).map(|(_, t)| std::f64::consts::PI * spec.sizes[*t as usize].0.powi(2)).sum();
            println!("  solid fraction within {frac} R ({rc:.1}): {:.3}", a / (std::f64::consts::PI * rc * rc));
        }
    }
    let mut w = World::new(spec.types(0.0), Domain::Open).unwrap();
    for (p, t) in pos.iter().zip(&ty) { w.add_disc(p[0], p[1], *t); }
    w.set_time_step_fraction(spec.time_step_fraction).unwrap();
    w.set_global_damping(w.damping_of_fraction(spec.damping));
    let mut app = control::Apparatus::new(&mut w);
    println!("geometric solid fraction {:.4} boundary {}", w.discs().solid_area() / app.boundary.area, app.boundary.vertices.len());
    app.refresh(&mut w);
    let stages = compaction_stages(&spec, w.params().dt);
    let mut stages = stages; for s in &mut stages { s.max_cycles = 150000; }
    let mut run = TestRun::new(w, app, stages, vec![]).unwrap();
    let t = Instant::now();
    loop {
        match run.advance(20000) {
            Ok(Event::Progress) | Ok(Event::Extract(_)) => {
                let m = run.measure_now();
                if run.stage >= 1 { diagnose(&run); }
                println!("cycle {} stage {} σ [{:.4e} {:.4e} {:.4e}] ratio {:.2e} vmax {:.2e} γ {:.3} e {:.4} nb {}",
                    m.cycle, run.stage, m.stress[0][0], m.stress[1][1], m.stress[0][1], m.balance.ratio, m.balance.max_speed, m.packing.gamma, m.packing.void_ratio, m.boundary_discs);
            }
            Ok(Event::StageDone { stage, reason }) => println!("stage {stage} done {reason:?} after {} cycles, t {:.2}s", run.stage_cycles, t.elapsed().as_secs_f64()),
            Ok(Event::Finished(r)) => { println!("finished {r:?}"); break; }
            Err(e) => { println!("error {e}"); break; }
        }
    }
    let m = run.measure_now();
    println!("wall {:.2}s cycles {} e {:.4} γ {:.3} a {:.4} σ {:?} σb {:?} ratio {:.2e}", t.elapsed().as_secs_f64(), m.cycle, m.packing.void_ratio, m.packing.gamma, m.a, m.stress, m.boundary_stress, m.balance.ratio);
}

#[allow(dead_code)]
pub fn diagnose(run: &TestRun) {
    let w = &run.world;
    let b = &run.apparatus.boundary;
    let c = b.centroid;
    let rh = (b.area / std::f64::consts::PI).sqrt();
    let mut v: Vec<(f64, usize)> = (0..w.discs().len()).filter(|&k| !b.is_boundary[k]).map(|k| (w.discs().force[k][0].hypot(w.discs().force[k][1]), k)).collect();
    v.sort_by(|a, b| b.0.total_cmp(&a.0));
    let fc = w.pairs().out.iter().map(|o| o.fn_.hypot(o.ft)).fold(0.0, f64::max);
    for &(f, k) in v.iter().take(5) {
        let d = &w.discs().kin[k];
        let nc = w.contacts().filter(|ct| (ct.i == k || ct.j == k) && ct.force.fn_ > 0.0).count();
        let nb = w.contacts().filter(|ct| (ct.i == k && b.is_boundary[ct.j]) || (ct.j == k && b.is_boundary[ct.i])).count();
        println!("  disc {k}: unbal {:.3} of max, ρ/R {:.3}, contacts {nc} (with boundary {nb}), speed {:.2e}", f / fc, (d.x - c[0]).hypot(d.y - c[1]) / rh, d.vx.hypot(d.vy));
    }
    let mut s: Vec<(f64, usize)> = (0..w.discs().len()).map(|k| (w.discs().kin[k].vx.hypot(w.discs().kin[k].vy), k)).collect();
    s.sort_by(|a, b| b.0.total_cmp(&a.0));
    for &(sp, k) in s.iter().take(3) {
        println!("  fast disc {k}: speed {sp:.2e} boundary {}", b.is_boundary[k]);
    }
}
