//! Make the thesis-like dense periodic packing and report how long it took.
fn main() {
    let t = std::time::Instant::now();
    let w = disco_dem::prep::packing::dense_periodic(&disco_dem::prep::packing::PackingSpec::thesis(0.5, 1)).unwrap();
    let s = disco_dem::prep::packing::cell_stress(&w);
    let contacts = w.contacts().filter(|c| c.force.fn_ > 0.0).count();
    let (fu, fc) = w.unbalanced();
    println!(
        "cycles {} wall {:.2}s sigma {:?} contacts/disc {:.3} unbalanced {:.2e} rebuilds {}",
        w.cycle(),
        t.elapsed().as_secs_f64(),
        s,
        contacts as f64 / w.discs().len() as f64,
        fu / fc,
        w.stats().rebuilds
    );
}
