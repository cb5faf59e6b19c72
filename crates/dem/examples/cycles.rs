//! Times the engine's cycle on a benchmark sample, for profilers: the prepared sample is cached
//! (postcard) so that a run under `valgrind --tool=callgrind` spends its instructions in the
//! cycle, not in the preparation.
//!
//! `cargo run --release -p disco-dem --example cycles -- [discs] [cycles] [threads] [cache-dir] [shake]`
//! (`threads` may be a list, e.g. `1,2`: then each round runs the list's thread counts one
//! after the other on copies of the same state, `DISCO_ROUNDS` rounds (default 9), and the
//! rates and each round's ratio to the first count are printed — pairs a few tenths of a
//! second apart, so a shared machine's swings between runs enter a ratio less)
//! (defaults 1000, 2000, 1, `target/bench-samples`, 0; `shake` > 0 adds a velocity field of that
//! amplitude and contact damping, so that contacts slide and the neighbour list rebuilds). Instruction counts of the timed part:
//! `valgrind --tool=callgrind --toggle-collect='disco_dem::engine::world::World::step' target/release/examples/cycles 1000 2000`
use std::path::PathBuf;
use std::time::Instant;

use disco_dem::World;

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let arg = |k: usize, d: &str| a.get(k).cloned().unwrap_or_else(|| d.to_string());
    let n: usize = arg(1, "1000").parse().expect("discs");
    let cycles: u64 = arg(2, "2000").parse().expect("cycles");
    let list: Vec<usize> = arg(3, "1").split(',').map(|t| t.parse().expect("threads")).collect();
    let threads = list[0];
    let dir = PathBuf::from(arg(4, "target/bench-samples"));
    let shake: f64 = arg(5, "0").parse().expect("shake amplitude");
    let path = dir.join(format!("dense-{n}-seed1.postcard"));
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("thread pool");
    // A cache written by another build's format is remade.
    let cached = std::fs::read(&path).ok().and_then(|b| postcard::from_bytes::<World>(&b).ok());
    let mut w: World = match cached {
        Some(w) => w,
        None => {
            let w = pool.install(|| disco_dem::prep::bench::dense_sample(n, 1)).expect("sample");
            std::fs::create_dir_all(&dir).expect("cache dir");
            std::fs::write(&path, postcard::to_stdvec(&w).expect("serialise")).expect("write cache");
            w
        }
    };
    if shake > 0.0 {
        // A shear-like velocity field with contact damping: contacts slide, the list rebuilds.
        for k in 0..w.discs().len() {
            let d = w.discs().kin[k];
            w.set_velocity(k, [d.vx + shake * (d.y * 0.1).sin(), d.vy + shake * (d.x * 0.1).cos()]);
        }
        w.set_contact_damping(1e-7);
        w.set_global_damping(0.0);
    }
    w.prepare();
    if list.len() > 1 {
        return alternate(&w, cycles, &list);
    }
    if std::env::var_os("DISCO_PHASES").is_some() {
        w.set_phase_timing(true);
    }
    let t = Instant::now();
    pool.install(|| w.run(cycles)).expect("stable run");
    let s = t.elapsed().as_secs_f64();
    // Equal digests, bit-identical runs.
    let h = w.state_digest();
    println!(
        "{} discs, {} pairs, {cycles} cycles, {threads} threads: {s:.3} s, {:.3e} disc-cycles/s, state {h:016x}",
        w.discs().len(),
        w.pairs().len(),
        w.discs().len() as f64 * cycles as f64 / s
    );
    println!("neighbour rebuilds {}", w.stats().rebuilds);
    if let Some(p) = w.phase_times() {
        let per = |x: f64| 1e3 * x / p.cycles as f64;
        println!(
            "ms/cycle: forces {:.4} integrate {:.4} checks {:.4} rebuild {:.4}",
            per(p.forces_s),
            per(p.integrate_s),
            per(p.checks_s),
            per(p.rebuild_s)
        );
    }
}

/// Rounds of `cycles` cycles on each thread count of `list` in turn, from copies of `w`.
fn alternate(w: &World, cycles: u64, list: &[usize]) {
    let rounds: usize = std::env::var("DISCO_ROUNDS").ok().and_then(|r| r.parse().ok()).unwrap_or(9);
    let pools: Vec<_> = list.iter().map(|&t| rayon::ThreadPoolBuilder::new().num_threads(t).build().expect("thread pool")).collect();
    let n = w.discs().len() as f64 * cycles as f64;
    let mut ratios = vec![Vec::new(); list.len()];
    let mut digests = Vec::new();
    for r in 0..rounds {
        let rates: Vec<f64> = pools
            .iter()
            .map(|pool| {
                let mut c = w.clone();
                let t = Instant::now();
                pool.install(|| c.run(cycles)).expect("stable run");
                let s = t.elapsed().as_secs_f64();
                digests.push(c.state_digest());
                n / s
            })
            .collect();
        for (k, x) in rates.iter().enumerate() {
            ratios[k].push(x / rates[0]);
        }
        let row: Vec<String> = rates.iter().zip(list).map(|(x, t)| format!("{t} thr {x:.3e}")).collect();
        println!("round {r}: {}", row.join(", "));
    }
    for (k, t) in list.iter().enumerate().skip(1) {
        let mut v = ratios[k].clone();
        v.sort_by(f64::total_cmp);
        println!("{t} threads / {} thread(s): median {:.3} (min {:.3}, max {:.3}) over {rounds} rounds", list[0], v[v.len() / 2], v[0], v[v.len() - 1]);
    }
    let same = digests.windows(2).all(|p| p[0] == p[1]);
    println!("state digests {}", if same { format!("equal on every run ({:016x})", digests[0]) } else { "DIFFER".into() });
}
