//! Whole-assembly properties: determinism across thread counts and through serialisation,
//! and relaxation of a dense polydisperse packing to static equilibrium.

use disco_dem::prep::packing::{PackingSpec, dense_periodic};
use disco_dem::*;
use disco_dem::engine::material;
use disco_dem::prep::packing;
use std::sync::OnceLock;

/// One dense 1000-disc μ = 0.5 packing per test binary.
fn packing() -> &'static World {
    static W: OnceLock<World> = OnceLock::new();
    W.get_or_init(|| dense_periodic(&PackingSpec::thesis(0.5, 7)).expect("packing"))
}

/// Every bit of the dynamic state.
fn bits(w: &World) -> Vec<u64> {
    let mut v = Vec::new();
    for k in &w.discs().kin {
        v.extend([k.x, k.y, k.vx, k.vy, k.w].map(f64::to_bits));
    }
    v.extend(w.discs().rot.iter().map(|x| x.to_bits()));
    v.extend(w.pairs().fs.iter().map(|x| x.to_bits()));
    v
}

/// Shake the packing: a shear-like velocity field, so contacts slide and rebuild.
fn shaken() -> World {
    let mut w = packing().clone();
    for k in 0..w.discs().len() {
        let d = w.discs().kin[k];
        w.set_velocity(k, [d.vx + 10.0 * (d.y * 0.1).sin(), d.vy + 10.0 * (d.x * 0.1).cos()]);
    }
    w.set_contact_damping(1e-7);
    w.set_global_damping(0.0);
    w
}

fn run_on(threads: usize, parallel: Parallel, cycles: u64) -> World {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
    pool.install(|| {
        let mut w = shaken();
        w.set_parallel(parallel);
        w.run(cycles).expect("stable run");
        w
    })
}

#[test]
fn a_1000_disc_run_is_bit_identical_on_one_and_two_threads() {
    let one = run_on(1, Parallel::Never, 3000);
    let two = run_on(2, Parallel::Always, 3000);
    let three = run_on(3, Parallel::Always, 3000);
    assert!(one.stats().rebuilds > packing().stats().rebuilds, "the run rebuilt its neighbour list");
    assert!(one.pairs().fs.iter().any(|&f| f != 0.0), "shear springs are loaded");
    assert_eq!(bits(&one), bits(&two));
    assert_eq!(bits(&one), bits(&three));
}

/// The kernel's wide lanes (AVX, when the processor has it) and its one-lane form give the
/// same bits: a pair's result does not depend on its lane (see `lanes.rs`), so a run is the
/// same on machines with and without AVX.
#[test]
fn wide_lanes_and_one_lane_give_the_same_bits() {
    // The periodic packing, and the same discs in an open plane (the apparatus's domain).
    let open = || {
        let mut w = shaken();
        w.set_domain(Domain::Open);
        w.run(1000).expect("stable run");
        w
    };
    let (wide, wide_open) = (run_on(1, Parallel::Never, 1500), open());
    disco_dem::lanes::set_wide_lanes(false);
    let (narrow, narrow_open) = (run_on(1, Parallel::Never, 1500), open());
    disco_dem::lanes::set_wide_lanes(true);
    assert!(narrow.pairs().fs.iter().any(|&f| f != 0.0), "shear springs are loaded");
    assert_eq!(bits(&wide), bits(&narrow));
    assert_eq!(bits(&wide_open), bits(&narrow_open));
}

#[test]
fn a_run_restored_from_its_serialised_state_continues_bit_identically() {
    let mut a = shaken();
    a.run(1000).unwrap();
    let bytes = postcard::to_stdvec(&a).unwrap();
    let mut b: World = postcard::from_bytes(&bytes).unwrap();
    a.run(1500).unwrap();
    b.run(1500).unwrap();
    assert_eq!(bits(&a), bits(&b));
}

#[test]
fn a_dense_polydisperse_packing_relaxes_to_static_equilibrium() {
    let mut w = packing().clone();
    assert_eq!(w.discs().len(), 1000);
    let radii: Vec<f64> = w.types().iter().map(|t| t.radius).collect();
    assert!(radii.iter().cloned().fold(0.0, f64::max) / radii.iter().cloned().fold(9.0, f64::min) >= 3.0);
    w.run(2000).unwrap();
    let (fu, fc) = w.unbalanced();
    assert!(fu < 1e-3 * fc, "out-of-balance ratio {}", fu / fc);
    let s = packing::cell_stress(&w);
    let p = -(s[0][0] + s[1][1]) / 2.0;
    assert!((p - 2.0e6).abs() < 0.02 * 2.0e6, "mean stress {p}");
    let loaded = w.contacts().filter(|c| c.force.fn_ > 0.0).count();
    let gamma = 2.0 * loaded as f64 / w.discs().len() as f64;
    assert!(gamma > 3.0 && gamma < 4.5, "coordination {gamma}");
}

#[test]
fn a_10000_disc_run_over_several_blocks_is_bit_identical_on_one_two_and_three_threads() {
    let base = disco_dem::prep::bench::dense_sample(10_000, 3).expect("sample");
    let run = |threads: usize, parallel: Parallel| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| {
            let mut w = base.clone();
            for k in 0..w.discs().len() {
                let d = w.discs().kin[k];
                w.set_velocity(k, [d.vx + 5.0 * (d.y * 0.05).sin(), d.vy]);
            }
            w.set_global_damping(0.0);
            w.set_parallel(parallel);
            w.run(400).expect("stable run");
            w
        })
    };
    let (one, two, three) = (run(1, Parallel::Never), run(2, Parallel::Always), run(3, Parallel::Always));
    assert!(one.pairs().fs.iter().any(|&f| f != 0.0));
    assert_eq!(bits(&one), bits(&two));
    assert_eq!(bits(&one), bits(&three));
}

/// Homothetic compaction (`World::deform_affine`) of an open lattice: the free discs scale
/// exactly about the centre, and the neighbour list keeps up — after the lattice has closed
/// by 15% every overlapping pair is a contact the world knows.
#[test]
fn affine_compaction_moves_free_discs_exactly_and_the_contacts_stay_complete() {
    let mut w = World::new(vec![material::DiscType::thesis(1.0, 0.0)], Domain::Open).unwrap();
    for i in 0..30 {
        for j in 0..30 {
            w.add_disc(2.3 * i as f64, 2.3 * j as f64, 0);
        }
    }
    w.set_time_step_fraction(0.2).unwrap();
    let c = [2.3 * 14.5, 2.3 * 14.5];
    let before: Vec<[f64; 2]> = w.discs().kin.iter().map(|k| [k.x, k.y]).collect();
    w.deform_affine([[-0.01, 0.002], [0.0, -0.01]], c);
    for (k, p) in w.discs().kin.iter().zip(&before) {
        let (dx, dy) = (p[0] - c[0], p[1] - c[1]);
        assert_eq!((k.x, k.y), (p[0] + (-0.01 * dx + 0.002 * dy), p[1] + (-0.01 * dy)));
    }
    for _ in 0..150 {
        w.deform_affine([[-1e-3, 0.0], [0.0, -1e-3]], c);
        w.step().unwrap();
    }
    let kin = &w.discs().kin;
    let mut brute = Vec::new();
    for i in 0..kin.len() {
        for j in i + 1..kin.len() {
            if (kin[i].x - kin[j].x).hypot(kin[i].y - kin[j].y) < kin[i].r + kin[j].r {
                brute.push((i, j));
            }
        }
    }
    let mut known: Vec<(usize, usize)> = w.contacts().map(|c| (c.i.min(c.j), c.i.max(c.j))).collect();
    known.sort_unstable();
    assert!(brute.len() > 1000, "the lattice closed: {} overlaps", brute.len());
    assert_eq!(known, brute);
}

/// The overlap scan reports the first pair in pair order whose overlap ratio exceeds the
/// limit — exactly at the limit is not beyond it — on one thread and on several, with the
/// limit set to one pair's own ratio (the scan's cheap pre-test must not drop the pairs just
/// above it).
#[test]
fn the_overlap_scan_reports_the_first_pair_beyond_the_limit_on_any_thread_count() {
    let mut w = disco_dem::prep::bench::dense_sample(20_000, 4).expect("sample");
    w.prepare();
    let kin = &w.discs().kin;
    let ratio = |c: &Contact| (kin[c.i].r + kin[c.j].r - c.dist) / kin[c.i].r.min(kin[c.j].r);
    let contacts: Vec<Contact> = w.contacts().collect();
    let mut ratios: Vec<f64> = contacts.iter().map(ratio).collect();
    ratios.sort_by(f64::total_cmp);
    for limit in [ratios[ratios.len() - 1], ratios[ratios.len() - 2], ratios[ratios.len() * 99 / 100], ratios[ratios.len() / 2]] {
        let first = contacts.iter().find(|c| ratio(c) > limit).map(|c| (c.i, c.j));
        for (threads, parallel) in [(1, Parallel::Never), (2, Parallel::Always), (3, Parallel::Always)] {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            let mut v = w.clone();
            v.set_parallel(parallel);
            v.set_health(HealthLimits { max_overlap: limit, ..HealthLimits::default() });
            let got = pool.install(|| v.check_overlaps());
            match (got, first) {
                (Ok(()), None) => {}
                (Err(DemError::Overlap { i, j, ratio: r, .. }), Some(f)) => {
                    assert_eq!((i, j), f, "limit {limit}, {threads} threads");
                    assert!(r > limit);
                }
                (got, first) => panic!("limit {limit}, {threads} threads: {got:?}, expected the pair {first:?}"),
            }
        }
    }
}
