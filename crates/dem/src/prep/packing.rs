//! Dense periodic packings: random sequential placement in a loose periodic cell, then
//! frictionless compaction by a servo on the cell's mean stress ([`cell_stress`]), then the
//! requested friction. A prepared patch can be tiled, which is how large benchmark samples
//! start in seconds (a periodic patch tiles without seams). Stresses are tension positive.

use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;

use crate::engine::domain::Domain;
use crate::engine::health::DemError;
use crate::engine::material::DiscType;
use crate::engine::world::World;

/// What packing to make.
#[derive(Debug, Clone, PartialEq)]
pub struct PackingSpec {
    /// (radius, count) rows.
    pub sizes: Vec<(f64, usize)>,
    pub density: f64,
    pub kn_r: f64,
    pub mu: f64,
    /// Target mean stress, tension positive (e.g. −2.0e6).
    pub sigma_n: f64,
    pub seed: u64,
}

impl PackingSpec {
    /// The thesis-like sample: `thesis-1000` sizes, ρ = 1, kn·r = 3.75e10, σn = −2.0e6.
    pub fn thesis(mu: f64, seed: u64) -> Self {
        PackingSpec {
            sizes: crate::prep::sizes::named("thesis-1000").expect("shipped distribution parses"),
            density: 1.0,
            kn_r: 3.75e10,
            mu,
            sigma_n: -2.0e6,
            seed,
        }
    }

    pub fn types(&self, mu: f64) -> Vec<DiscType> {
        crate::engine::material::size_family(&self.sizes, self.density, self.kn_r, 1.0, mu)
    }
}

/// Loose random placement without overlaps in a periodic square at solid fraction `phi`.
fn place_loose(spec: &PackingSpec, phi: f64, rng: &mut Pcg64) -> Result<World, DemError> {
    let types = spec.types(0.0);
    let solid: f64 = spec.sizes.iter().map(|&(r, c)| std::f64::consts::PI * r * r * c as f64).sum();
    let l = (solid / phi).sqrt();
    let mut w = World::new(types, Domain::Periodic { lx: l, ly: l })?;
    // Largest first: small discs fill the gaps that remain.
    let mut order: Vec<u32> = Vec::new();
    let mut by_size: Vec<usize> = (0..spec.sizes.len()).collect();
    by_size.sort_by(|&a, &b| spec.sizes[b].0.total_cmp(&spec.sizes[a].0));
    for t in by_size {
        order.extend(std::iter::repeat_n(t as u32, spec.sizes[t].1));
    }
    let rmax = spec.sizes.iter().map(|s| s.0).fold(0.0, f64::max);
    let nc = ((l / (2.0 * rmax)).floor() as usize).max(1);
    let cs = l / nc as f64;
    let mut grid: Vec<Vec<usize>> = vec![Vec::new(); nc * nc];
    for ty in order {
        let r = spec.sizes[ty as usize].0;
        let mut placed = false;
        for _ in 0..100_000 {
            let (x, y) = (rng.random_range(0.0..l), rng.random_range(0.0..l));
            let (cx, cy) = ((x / cs) as isize, (y / cs) as isize);
            let mut free = true;
            'scan: for oy in -1..=1 {
                for ox in -1..=1 {
                    let c = ((cy + oy).rem_euclid(nc as isize) as usize) * nc
                        + (cx + ox).rem_euclid(nc as isize) as usize;
                    for &k in &grid[c] {
                        let o = &w.discs.kin[k];
                        let mut dx = o.x - x;
                        let mut dy = o.y - y;
                        dx -= l * (dx / l).round();
                        dy -= l * (dy / l).round();
                        if dx * dx + dy * dy < (o.r + r) * (o.r + r) {
                            free = false;
                            break 'scan;
                        }
                    }
                }
            }
            if free {
                let k = w.add_disc(x, y, ty);
                grid[(cy as usize).min(nc - 1) * nc + (cx as usize).min(nc - 1)].push(k);
                placed = true;
                break;
            }
        }
        if !placed {
            return Err(DemError::InvalidSetting(format!(
                "could not place a disc of radius {r} at solid fraction {phi}"
            )));
        }
    }
    Ok(w)
}

/// Renumber discs in row-major order of a coarse grid, so neighbours are near in memory.
fn sort_spatially(w: &mut World) {
    let Domain::Periodic { lx, ly } = w.domain else { return };
    let cell = 4.0 * w.types.iter().map(|t| t.radius).fold(0.0, f64::max);
    let ncx = (lx / cell).ceil().max(1.0) as usize;
    let key = |x: f64, y: f64| {
        let cx = ((x.rem_euclid(lx)) / cell) as usize;
        let cy = ((y.rem_euclid(ly)) / cell) as usize;
        (cy * ncx + cx, (x * 1e6) as i64)
    };
    let mut perm: Vec<usize> = (0..w.discs.len()).collect();
    perm.sort_by_key(|&k| key(w.discs.kin[k].x, w.discs.kin[k].y));
    let d = &w.discs;
    let mut out = crate::engine::discs::Discs::default();
    for &k in &perm {
        let n = out.push(d.kin[k].x, d.kin[k].y, d.ty[k], &w.types);
        out.kin[n] = d.kin[k];
    }
    w.set_discs(out);
}

/// A dense frictionless-compacted periodic packing at σn, then given the spec's friction and
/// brought back to equilibrium. Deterministic for a seed.
pub fn dense_periodic(spec: &PackingSpec) -> Result<World, DemError> {
    let mut rng = Pcg64::seed_from_u64(spec.seed);
    let mut w = place_loose(spec, 0.55, &mut rng)?;
    sort_spatially(&mut w);
    w.set_time_step_fraction(0.2)?;
    // Global damping for compaction, as a fraction of the smallest disc's contact frequency
    // √(k/m) = 2/Δt_crit: light enough that the packing rearranges quickly (a heavily
    // damped frictionless packing creeps and holds pressure only dynamically).
    w.set_global_damping(w.damping_of_fraction(0.01));
    // Frictionless packings this close to jamming (p/kn ~ 1e-4) relax very slowly, so the
    // μ = 0 stage stops at a looser balance; friction then locks the structure quickly.
    let tol = if spec.mu > 0.0 { 2e-2 } else { 1e-3 };
    compact(&mut w, spec.sigma_n, 200_000, tol)?;
    if spec.mu > 0.0 {
        w.set_friction(spec.mu);
        compact(&mut w, spec.sigma_n, 200_000, 1e-3)?;
    }
    Ok(w)
}

/// Servo the periodic cell's mean stress to `sigma_n` until within 0.5% and quasi-static
/// (largest out-of-balance force under `tol` of the largest contact force), or `max_cycles`.
/// Returns the cycles used.
pub fn compact(w: &mut World, sigma_n: f64, max_cycles: u64, tol: f64) -> Result<u64, DemError> {
    let target = sigma_n.abs();
    let mut rate = 0.0;
    for c in 0..max_cycles {
        w.deform_periodic(-rate, -rate);
        w.step()?;
        if c % 10 != 0 {
            continue;
        }
        let s = cell_stress(w);
        let p = -(s[0][0] + s[1][1]) / 2.0;
        let err = (target - p) / target;
        // Far from jamming close fast. Near the target the pressure is stiff (dp/dε ~ kn)
        // and answers only after a wave crosses the cell, so the gain is small.
        rate = if p < 0.05 * target { 1e-4 } else { (2e-6 * err).clamp(-1e-5, 1e-5) };
        if err.abs() < 5e-3 && c > 100 {
            let (fu, fc) = w.unbalanced();
            if fc > 0.0 && fu < tol * fc {
                return Ok(c);
            }
        }
    }
    Ok(max_cycles)
}

/// Average stress of a periodic cell from its contacts, σ_ij = (1/V) Σ_c f_i d_j with f the
/// force on disc i and d the branch vector from i to j (the periodic form of (2.17): the two
/// contact vectors f⊗(r_i n) and (−f)⊗(−r_j n) of a pair sum to f⊗((r_i + r_j) n) ≈ f⊗d).
pub fn cell_stress(w: &World) -> [[f64; 2]; 2] {
    let v = w.domain.area().unwrap_or(f64::NAN);
    let mut s = [[0.0; 2]; 2];
    for c in w.contacts() {
        let f = c.force_on_i();
        let l = [c.dist * c.n[0], c.dist * c.n[1]];
        for a in 0..2 {
            for b in 0..2 {
                s[a][b] += f[a] * l[b];
            }
        }
    }
    s.map(|row| row.map(|x| x / v))
}

/// Tile a periodic packing `nx × ny` times into a larger periodic cell.
pub fn tile(w: &World, nx: usize, ny: usize) -> World {
    let Domain::Periodic { lx, ly } = w.domain else { panic!("tile needs a periodic packing") };
    let mut out = w.clone();
    out.domain = Domain::Periodic { lx: lx * nx as f64, ly: ly * ny as f64 };
    let mut discs = crate::engine::discs::Discs::default();
    for ty in 0..ny {
        for tx in 0..nx {
            for k in 0..w.discs.len() {
                let mut d = w.discs.kin[k];
                d.x = d.x.rem_euclid(lx) + tx as f64 * lx;
                d.y = d.y.rem_euclid(ly) + ty as f64 * ly;
                let n = discs.push(d.x, d.y, w.discs.ty[k], &w.types);
                discs.kin[n] = d;
            }
        }
    }
    out.set_discs(discs);
    out
}
