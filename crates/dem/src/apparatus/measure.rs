//! Measurements of a flexible-boundary sample (docs/method.md §4).
//!
//! Conventions: stresses and strains are tension positive (a compressive confining stress is
//! negative, compaction gives negative volumetric strain). Forces are per unit thickness,
//! V is an area. A contact is *loaded* when its normal force is compressive (Fn > 0); only
//! loaded contacts count for coordination, contact density, contact length and the contact
//! vectors handed to fabric analysis. Every loaded contact gives two contact vectors (θ and θ+π).
//!
//! These functions read the world's contacts, whose pair constants are derived data: a world
//! just deserialised must be `prepare()`d first ([`crate::apparatus::test::TestRun`] does this).
//!
//! Index order: the applied strain rate of (4.20) is v_i = ε̇_ij x_j, while the strain of (4.17)
//! integrates Δu_j e_i over the boundary, i.e. ε_ij = ∂u_j/∂x_i. The two agree on the symmetric
//! part; for the rotation εw = ε21 − ε12 of (4.18) a counter-clockwise rigid rotation by ω gives
//! εw = −2ω.

#![allow(clippy::needless_range_loop)]

use serde::{Deserialize, Serialize};

use crate::apparatus::boundary::{Boundary, centres};
use crate::engine::world::World;

/// 2×2 tensor, row-major: `t[i][j]`.
pub type Tensor = [[f64; 2]; 2];

/// A sub-assembly circle (centre, radius) inside the sample.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Circle {
    pub centre: [f64; 2],
    pub radius: f64,
}

/// One contact vector, as `disco-fabric` takes it: unit normal from the disc's centre toward
/// the contact, Fn (compression positive), the shear force on that disc along t = (−ny, nx),
/// and the contact vector's length (the disc's radius).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ContactVec {
    pub nx: f64,
    pub ny: f64,
    pub fn_: f64,
    pub ft: f64,
    pub l: f64,
    /// The disc this vector belongs to and the other disc of the contact.
    pub disc: usize,
    pub other: usize,
}

/// Stress invariants (3.40–3.42): σn = (σ11+σ22)/2, σt = √(((σ11−σ22)/2)² + σ12²) with the
/// symmetric part's σ12 = (σ12+σ21)/2, and the major principal direction θσ in [0, π) from
/// cos 2θσ = (σ11−σ22)/(2σt), sin 2θσ = σ12/σt. (Tension positive: the major principal stress
/// σn + σt is the least compressive; for a compressed sample under pure shear with ε̇12 > 0 the
/// *most compressive* direction is at 3π/4 and θσ = π/4.)
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct StressInvariants {
    pub sigma_n: f64,
    pub sigma_t: f64,
    pub theta_sigma: f64,
}

pub fn stress_invariants(s: &Tensor) -> StressInvariants {
    let s12 = 0.5 * (s[0][1] + s[1][0]);
    let h = 0.5 * (s[0][0] - s[1][1]);
    let sigma_t = h.hypot(s12);
    let mut theta = 0.5 * s12.atan2(h);
    if theta < 0.0 {
        theta += std::f64::consts::PI;
    }
    StressInvariants { sigma_n: 0.5 * (s[0][0] + s[1][1]), sigma_t, theta_sigma: theta }
}

/// Strain invariants (4.18): εn = ε11+ε22 (volumetric), εt = √((ε11−ε22)² + (ε12+ε21)²)
/// (deviatoric), εw = ε21 − ε12 (rotation).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct StrainInvariants {
    pub eps_n: f64,
    pub eps_t: f64,
    pub eps_w: f64,
}

pub fn strain_invariants(e: &Tensor) -> StrainInvariants {
    StrainInvariants {
        eps_n: e[0][0] + e[1][1],
        eps_t: (e[0][0] - e[1][1]).hypot(e[0][1] + e[1][0]),
        eps_w: e[1][0] - e[0][1],
    }
}

/// Average stress (4.16): σ_ij = (1/V_in) Σ f_i l_j, over the contacts of every non-boundary
/// disc k, with f the force on k and l = r_k n from k's centre to the contact. Contacts between
/// two boundary discs are left out, and a boundary disc's side of its contacts is not counted.
/// V_in is the area those discs fill, the hull polygon inset by one boundary-disc radius
/// ([`Boundary::inner_area`], which says why); with it (4.16) agrees with the boundary-force
/// stress (2.5) to 0.9–1.7% in static equilibrium at 400–4000 discs, where dividing by the
/// hull area V was 8.1% (400) to 2.1% (4000) low (`examples/boundary_layer.rs`).
pub fn contact_stress(w: &World, b: &Boundary) -> Tensor {
    let mut s = [[0.0; 2]; 2];
    let kin = &w.discs.kin;
    // A contact without force adds nothing (+0.0 stays +0.0): skip its geometry.
    for c in w.loaded_contacts() {
        let (bi, bj) = (b.is_boundary[c.i], b.is_boundary[c.j]);
        if bi && bj {
            continue;
        }
        // Force on i is f; i's vector is r_i n. Force on j is −f, j's vector −r_j n: the
        // product is again f ⊗ (r_j n).
        let mut arm = 0.0;
        if !bi {
            arm += kin[c.i].r;
        }
        if !bj {
            arm += kin[c.j].r;
        }
        let f = c.force_on_i();
        for (p, row) in s.iter_mut().enumerate() {
            for (q, x) in row.iter_mut().enumerate() {
                *x += f[p] * arm * c.n[q];
            }
        }
    }
    let v = b.inner_area(w);
    s.map(|row| row.map(|x| x / v))
}

/// Stress from the forces the apparatus applies to the boundary discs (2.5):
/// σ_ij = (1/V) Σ_b F_i^b (x_j^b − x_c,j), where F^b = −(resultant contact force on b) is the
/// force that holds boundary disc b in its prescribed motion (exact in equilibrium; the centre
/// x_c does not matter when the boundary forces balance).
pub fn boundary_force_stress(w: &World, b: &Boundary) -> Tensor {
    let mut s = [[0.0; 2]; 2];
    for &k in &b.vertices {
        let f = w.discs.force[k];
        let x = [w.discs.kin[k].x - b.centroid[0], w.discs.kin[k].y - b.centroid[1]];
        for p in 0..2 {
            for q in 0..2 {
                s[p][q] -= f[p] * x[q];
            }
        }
    }
    s.map(|row| row.map(|x| x / b.area))
}

/// The complete contact sum (1/V) Σ_contacts f ⊗ (x_j − x_i) over every contact, boundary
/// discs' sides and boundary–boundary contacts included (f the force on i). In static
/// equilibrium this equals the boundary-force stress (2.5) exactly; its difference from
/// (4.16) is the boundary discs' own share, a boundary-layer term of relative size
/// ~ (boundary discs × a disc's area)/V ∝ 1/√N.
pub fn full_contact_stress(w: &World, b: &Boundary) -> Tensor {
    let mut s = [[0.0; 2]; 2];
    for c in w.contacts() {
        let f = c.force_on_i();
        for (p, row) in s.iter_mut().enumerate() {
            for (q, x) in row.iter_mut().enumerate() {
                *x += f[p] * c.dist * c.n[q];
            }
        }
    }
    s.map(|row| row.map(|x| x / b.area))
}

/// Average strain (4.17), accumulated increment by increment from boundary displacements:
/// for each increment, ε_ij += (1/V) Σ_sides ½(Δx_j^β + Δx_j^(β+1)) e_i^β S^β over a polygon
/// frozen for the increment, so a change of boundary discs starts a new increment and never
/// makes the strain jump.
///
/// Which polygon: the boundary discs at the increment's start *and* those that became boundary
/// discs during it, in counter-clockwise order about the start polygon's centroid. Counting
/// only the discs that were boundary discs at the start (the plain reading of (4.17), and this
/// gauge before 2026-12-15) is biased: the hull's vertices are the discs that fluctuated
/// furthest out, so a vertex that dips inward is counted while the interior disc that rises to
/// take its place is not, and the strain drifts compressive by the boundary's fluctuation at
/// every change of the vertex set. Measured on 1000 discs sheared to εt = 30% (hull refreshed
/// every 10 cycles): εn − ln(V/V0) = −0.01 at the thesis's rate, −0.04 to −0.08 at a quarter of
/// it, −0.12 to −0.21 at an eighth, and in biaxial compression at a quarter −0.15 and −0.21,
/// so a slow test reached its "εt = 30%" having been strained far less. Counting the arrivals
/// from where they were makes the drift of dips and rises cancel; increments with an unchanged
/// vertex set are computed exactly as before.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct StrainGauge {
    /// Accumulated strain ε_ij = ∂u_j/∂x_i.
    pub eps: Tensor,
    /// The increment's boundary discs at its start, counter-clockwise.
    vertices: Vec<usize>,
    /// Every disc's centre at the increment's start (a disc that joins the boundary during the
    /// increment is counted from here).
    start: Vec<[f64; 2]>,
}

impl StrainGauge {
    /// Start measuring from the current boundary (strain zero).
    pub fn new(w: &World, b: &Boundary) -> Self {
        Self::at(centres(w), &b.vertices)
    }

    /// Start measuring from centres `pts` whose convex hull is `vertices` (counter-clockwise).
    pub fn at(pts: Vec<[f64; 2]>, vertices: &[usize]) -> Self {
        let mut g = StrainGauge::default();
        g.begin(pts, vertices);
        g
    }

    fn begin(&mut self, pts: Vec<[f64; 2]>, vertices: &[usize]) {
        self.vertices.clear();
        self.vertices.extend_from_slice(vertices);
        self.start = pts;
    }

    /// Close the current increment at the current centres `pts` (every disc's, in disc order)
    /// and start the next one from them and their convex hull `vertices` (counter-clockwise).
    pub fn accumulate_at(&mut self, pts: Vec<[f64; 2]>, vertices: &[usize]) {
        if self.vertices.len() >= 3 && self.start.len() == pts.len() {
            let curve = if vertices == self.vertices.as_slice() { self.vertices.clone() } else { self.curve_with(vertices) };
            let p: Vec<[f64; 2]> = curve.iter().map(|&k| self.start[k]).collect();
            let (v, _) = crate::apparatus::boundary::polygon_area_centroid(&p);
            if v > 0.0 {
                let n = curve.len();
                let du: Vec<[f64; 2]> = curve.iter().zip(&p).map(|(&k, s)| [pts[k][0] - s[0], pts[k][1] - s[1]]).collect();
                let mut inc = [[0.0; 2]; 2];
                for s in 0..n {
                    let t = (s + 1) % n;
                    let (dx, dy) = (p[t][0] - p[s][0], p[t][1] - p[s][1]);
                    // e S = (dy, −dx) for a counter-clockwise polygon.
                    let es = [dy, -dx];
                    for i in 0..2 {
                        for j in 0..2 {
                            inc[i][j] += 0.5 * (du[s][j] + du[t][j]) * es[i];
                        }
                    }
                }
                for i in 0..2 {
                    for j in 0..2 {
                        self.eps[i][j] += inc[i][j] / v;
                    }
                }
            }
        }
        self.begin(pts, vertices);
    }

    /// The increment's polygon when the boundary changed: the start's vertices and the
    /// arrivals `now` brings, ordered by angle about the start polygon's centroid. The start
    /// hull contains every start centre, so the arrivals lie inside or on it and the polygon
    /// is star-shaped about that centroid: simple, counter-clockwise.
    fn curve_with(&self, now: &[usize]) -> Vec<usize> {
        let p: Vec<[f64; 2]> = self.vertices.iter().map(|&k| self.start[k]).collect();
        let (_, c) = crate::apparatus::boundary::polygon_area_centroid(&p);
        let mut was = self.vertices.clone();
        was.sort_unstable();
        let mut curve = self.vertices.clone();
        curve.extend(now.iter().copied().filter(|k| was.binary_search(k).is_err()));
        // Each angle once (an atan2 per comparison was 2.5% of a Table 5.1 job); the order
        // is total (ties by index), so the result does not depend on how it is sorted.
        let mut keyed: Vec<(f64, usize)> = curve.iter().map(|&k| ((self.start[k][1] - c[1]).atan2(self.start[k][0] - c[0]), k)).collect();
        keyed.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        keyed.into_iter().map(|(_, k)| k).collect()
    }
}

/// Counts and densities of an assembly or sub-assembly.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Packing {
    /// Discs N whose contact vectors are counted (the non-boundary discs of a sample).
    pub discs: usize,
    /// Loaded physical contacts counted (at least one side counted).
    pub contacts: usize,
    /// Of `discs`, those that carry at least one loaded contact (DISC's N).
    #[serde(default)]
    pub discs_loaded: usize,
    /// Coordination number γ = M_V / N by DISC's count: N the counted discs that carry load
    /// (discs without a loaded contact — rattlers — left out, as DISC's NPDISC does).
    pub gamma: f64,
    /// γ over every counted disc, loaded or not (M_V / `discs`).
    #[serde(default)]
    pub gamma_all: f64,
    /// Contact density m_v = M_V / V_in.
    pub m_v: f64,
    /// Void ratio e = (V − solid area) / solid area.
    pub void_ratio: f64,
    /// Mean contact-vector length l̄0.
    pub l0: f64,
    /// Area V: the boundary polygon's (of a sub-assembly: π rc²).
    pub volume: f64,
    /// Area V_in the contact vectors and (4.16) are averaged over: the polygon inset by the
    /// boundary layer ([`Boundary::inner_area`]); of a sub-assembly, π rc² again.
    pub volume_in: f64,
}

impl Packing {
    /// m_v predicted from γ, l̄0 and e by (5.1): γ / (π l̄0² (1 + e)), with γ over every counted
    /// disc (`gamma_all`: (5.1) counts discs per area, loaded or not).
    pub fn m_v_from_5_1(&self) -> f64 {
        self.gamma_all / (std::f64::consts::PI * self.l0 * self.l0 * (1.0 + self.void_ratio))
    }
}

fn packing_of(vectors: &[ContactVec], discs: usize, solid: f64, volume: f64, volume_in: f64) -> Packing {
    let mv = vectors.len();
    let l0 = if mv > 0 { vectors.iter().map(|c| c.l).sum::<f64>() / mv as f64 } else { 0.0 };
    // A contact has one vector per counted side; count each contact once.
    let mut pairs: Vec<(usize, usize)> = vectors.iter().map(|c| (c.disc.min(c.other), c.disc.max(c.other))).collect();
    pairs.sort_unstable();
    pairs.dedup();
    // Every vector belongs to a counted disc: the distinct ones are the loaded discs.
    let mut owners: Vec<usize> = vectors.iter().map(|c| c.disc).collect();
    owners.sort_unstable();
    owners.dedup();
    let loaded = owners.len();
    Packing {
        discs,
        contacts: pairs.len(),
        discs_loaded: loaded,
        gamma: if loaded > 0 { mv as f64 / loaded as f64 } else { 0.0 },
        gamma_all: if discs > 0 { mv as f64 / discs as f64 } else { 0.0 },
        m_v: mv as f64 / volume_in,
        void_ratio: (volume - solid) / solid,
        l0,
        volume,
        volume_in,
    }
}

/// The contact vectors the sample counts, the same ones (4.16) sums: every loaded contact's
/// side that belongs to a non-boundary disc (2 vectors for a contact between two such discs,
/// 1 for a contact with a boundary disc, none between two boundary discs). So the fabric and
/// force tensors and m_v = M_V / V_in describe exactly the contacts whose stress is measured,
/// and the identity σ = m_v ⟨f ⊗ l⟩ behind (3.43) holds without a book-keeping gap.
pub fn contact_vectors(w: &World, b: &Boundary) -> Vec<ContactVec> {
    collect_vectors(w, |_, _| true, |k| !b.is_boundary[k])
}

/// Contact vectors of a sub-assembly: loaded contacts with at least one disc centre inside the
/// circle, each disc's side counted when that disc is inside.
pub fn contact_vectors_in(w: &World, c: &Circle) -> Vec<ContactVec> {
    let inside = inside_fn(w, c);
    collect_vectors(w, |i, j| inside(i) || inside(j), &inside)
}

fn inside_fn<'a>(w: &'a World, c: &'a Circle) -> impl Fn(usize) -> bool + 'a {
    move |k| {
        let d = &w.discs.kin[k];
        (d.x - c.centre[0]).hypot(d.y - c.centre[1]) <= c.radius
    }
}

fn collect_vectors(
    w: &World,
    pair_ok: impl Fn(usize, usize) -> bool,
    side_ok: impl Fn(usize) -> bool,
) -> Vec<ContactVec> {
    let kin = &w.discs.kin;
    let mut out = Vec::new();
    for c in w.contacts() {
        if c.force.fn_ <= 0.0 || !pair_ok(c.i, c.j) {
            continue;
        }
        // Disc i: n, t = (−ny, nx), shear on i = ft along t. Disc j: −n, t_j = −t, the shear on
        // j is −ft t = ft t_j: the same ft.
        if side_ok(c.i) {
            out.push(ContactVec { nx: c.n[0], ny: c.n[1], fn_: c.force.fn_, ft: c.force.ft, l: kin[c.i].r, disc: c.i, other: c.j });
        }
        if side_ok(c.j) {
            out.push(ContactVec { nx: -c.n[0], ny: -c.n[1], fn_: c.force.fn_, ft: c.force.ft, l: kin[c.j].r, disc: c.j, other: c.i });
        }
    }
    out
}

/// Solid area inside the boundary polygon: interior discs whole, each boundary disc by the
/// polygon's interior angle at its centre (its sector inside the polygon).
pub fn solid_inside(w: &World, b: &Boundary) -> f64 {
    let kin = &w.discs.kin;
    let n = b.vertices.len();
    let mut solid: f64 = (0..kin.len())
        .filter(|&k| !b.is_boundary[k])
        .map(|k| std::f64::consts::PI * kin[k].r * kin[k].r)
        .sum();
    for s in 0..n {
        let (p, k, q) = (b.vertices[(s + n - 1) % n], b.vertices[s], b.vertices[(s + 1) % n]);
        let (ax, ay) = (kin[p].x - kin[k].x, kin[p].y - kin[k].y);
        let (bx, by) = (kin[q].x - kin[k].x, kin[q].y - kin[k].y);
        let angle = (ax * by - ay * bx).abs().atan2(ax * bx + ay * by);
        solid += 0.5 * angle * kin[k].r * kin[k].r;
    }
    solid
}

/// Packing statistics of the whole sample: γ = M_V / N over the non-boundary discs and their
/// vectors, m_v over V_in; the void ratio is the polygon's, with the solid area inside it
/// ([`solid_inside`]).
pub fn packing(w: &World, b: &Boundary) -> Packing {
    packing_from(w, b, &contact_vectors(w, b))
}

fn packing_from(w: &World, b: &Boundary, v: &[ContactVec]) -> Packing {
    packing_of(v, w.discs.len() - b.vertices.len(), solid_inside(w, b), b.area, b.inner_area(w))
}

/// Second-order contact-normal anisotropy a = |(2/M_V) Σ e^{2iθ}| (3.17–3.18) with its
/// direction θa in [0, π).
pub fn normal_anisotropy(v: &[ContactVec]) -> (f64, f64) {
    if v.is_empty() {
        return (0.0, 0.0);
    }
    let (mut c, mut s) = (0.0, 0.0);
    for x in v {
        // cos 2θ = nx² − ny², sin 2θ = 2 nx ny.
        c += x.nx * x.nx - x.ny * x.ny;
        s += 2.0 * x.nx * x.ny;
    }
    let m = v.len() as f64;
    let (c, s) = (2.0 * c / m, 2.0 * s / m);
    let mut th = 0.5 * s.atan2(c);
    if th < 0.0 {
        th += std::f64::consts::PI;
    }
    (c.hypot(s), th)
}

/// Statistics of one sub-assembly circle.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct SubMeasurement {
    pub circle: Circle,
    /// σ_ij = (1/(π rc²)) Σ f_i l_j over the contacts of discs inside (4.16).
    pub stress: Tensor,
    pub invariants: StressInvariants,
    pub packing: Packing,
    /// Second-order contact anisotropy a and θa.
    pub a: f64,
    pub theta_a: f64,
}

/// The statistics of a sub-assembly circle: discs whose centres lie inside, V = π rc².
pub fn sub_assembly(w: &World, c: &Circle) -> SubMeasurement {
    let inside = inside_fn(w, c);
    let volume = std::f64::consts::PI * c.radius * c.radius;
    let mut s = [[0.0; 2]; 2];
    let kin = &w.discs.kin;
    for ct in w.contacts() {
        let mut arm = 0.0;
        if inside(ct.i) {
            arm += kin[ct.i].r;
        }
        if inside(ct.j) {
            arm += kin[ct.j].r;
        }
        if arm == 0.0 {
            continue;
        }
        let f = ct.force_on_i();
        for p in 0..2 {
            for q in 0..2 {
                s[p][q] += f[p] * arm * ct.n[q] / volume;
            }
        }
    }
    let (mut n, mut solid) = (0usize, 0.0);
    for k in 0..kin.len() {
        if inside(k) {
            n += 1;
            solid += std::f64::consts::PI * kin[k].r * kin[k].r;
        }
    }
    let v = contact_vectors_in(w, c);
    let (a, theta_a) = normal_anisotropy(&v);
    SubMeasurement {
        circle: *c,
        stress: s,
        invariants: stress_invariants(&s),
        packing: packing_of(&v, n, solid, volume, volume),
        a,
        theta_a,
    }
}

/// Quasi-static indicators (docs/method.md §4): the largest out-of-balance force on a free disc over
/// the largest contact force, and the largest disc speed; and, as PFC reports it, the mean
/// out-of-balance force over the mean contact force.
///
/// The largest is a statistic of the worst disc, and while shearing that disc is nearly always
/// on the rim: measured on a 1000-disc pure-shear test (εt 0–3%), the worst four discs sat at
/// ρ/R = 0.96–1.0 inside pockets of the hull, with 2–3 loaded contacts and no boundary disc
/// holding them, at 0.13–0.37 of the largest contact force, while the mean ratio was 0.03
/// (0.05–0.07 over `campaigns/pure-shear.toml`, whose largest ratio runs 0.08–0.88).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Balance {
    pub max_unbalanced: f64,
    pub max_contact_force: f64,
    /// max_unbalanced / max_contact_force.
    pub ratio: f64,
    /// Mean out-of-balance force of the free discs over the mean normal force of the loaded
    /// contacts.
    #[serde(default)]
    pub mean_ratio: f64,
    pub max_speed: f64,
    /// ratio < 1% (DISC's criterion).
    pub quasi_static: bool,
}

/// Out-of-balance of the interior (non-boundary) discs: boundary discs carry the apparatus
/// force, so their resultant is not an imbalance.
pub fn balance(w: &World, b: &Boundary) -> Balance {
    let (mut fu, mut fu_sum, mut free) = (0.0f64, 0.0, 0usize);
    let mut vmax = 0.0f64;
    for (k, f) in w.discs.force.iter().enumerate() {
        let d = &w.discs.kin[k];
        vmax = vmax.max(d.vx.hypot(d.vy));
        if !b.is_boundary[k] {
            let u = f[0].hypot(f[1]);
            fu = fu.max(u);
            fu_sum += u;
            free += 1;
        }
    }
    let fc = w.pair_forces().iter().map(|o| o.fn_.hypot(o.ft)).fold(0.0, f64::max);
    let (fn_sum, loaded) = w.pair_forces().iter().filter(|o| o.fn_ > 0.0).fold((0.0, 0usize), |(s, n), o| (s + o.fn_, n + 1));
    let ratio = if fc > 0.0 { fu / fc } else { f64::INFINITY };
    let mean_ratio = if fn_sum > 0.0 && free > 0 { (fu_sum / free as f64) / (fn_sum / loaded as f64) } else { f64::INFINITY };
    Balance { max_unbalanced: fu, max_contact_force: fc, ratio, mean_ratio, max_speed: vmax, quasi_static: ratio < 0.01 }
}

/// How far from quasi-static a sheared sample is, beyond the out-of-balance ratios of
/// [`Balance`] (see [`indicators`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Indicators {
    /// Inertial number I = ε̇t d̄ √(ρ/|σn|): ε̇t the deviatoric rate (4.18) of the applied
    /// strain rate, d̄ the mean diameter and ρ the density of the non-boundary discs. Dense
    /// flows are quasi-static for I ≲ 1e-3 (GDR MiDi 2004; da Cruz et al. 2005).
    pub inertial_number: f64,
    /// Global damping's body-force stress σ^d = (1/V_in) Σ F^d ⊗ (x − x_c) over the
    /// non-boundary discs, F^d their damping forces ([`crate::world::World::damping_force`]).
    pub damping_stress: Tensor,
    /// The largest principal magnitude of σ^d over |σn|: the share of the confining stress
    /// that global damping, not contacts, carries.
    pub damping_stress_ratio: f64,
    /// Kinetic energy (translation and rotation, every disc) over the elastic energy of the
    /// contact springs, Σ ½ kn δ² + ½ Fs²/ks.
    pub kinetic_elastic: f64,
}

/// Quasi-static indicators of the sample under the applied strain rate `rate` (v_i = ε̇_ij x_j)
/// and mean stress `sigma_n` (tension positive).
pub fn indicators(w: &World, b: &Boundary, rate: &Tensor, sigma_n: f64) -> Indicators {
    let kin = &w.discs.kin;
    let c = b.centroid;
    let (mut sd, mut mass, mut area, mut diam, mut n) = ([[0.0; 2]; 2], 0.0, 0.0, 0.0, 0usize);
    for k in (0..kin.len()).filter(|&k| !b.is_boundary[k]) {
        let t = &w.types[w.discs.ty[k] as usize];
        let f = w.damping_force(k);
        let x = [kin[k].x - c[0], kin[k].y - c[1]];
        for p in 0..2 {
            for q in 0..2 {
                sd[p][q] += f[p] * x[q];
            }
        }
        mass += t.mass();
        area += std::f64::consts::PI * t.radius * t.radius;
        diam += 2.0 * t.radius;
        n += 1;
    }
    let v_in = b.inner_area(w);
    let sd = sd.map(|r| r.map(|x| x / v_in));
    let inv = stress_invariants(&sd);
    let largest = (inv.sigma_n.abs() + inv.sigma_t).max(0.0);
    let eps_t = strain_invariants(rate).eps_t;
    let (rho, dbar) = if n > 0 { (mass / area, diam / n as f64) } else { (0.0, 0.0) };
    let s = sigma_n.abs();
    let elastic = w.elastic_energy();
    Indicators {
        inertial_number: if s > 0.0 { eps_t * dbar * (rho / s).sqrt() } else { f64::INFINITY },
        damping_stress: sd,
        damping_stress_ratio: if s > 0.0 { largest / s } else { f64::INFINITY },
        kinetic_elastic: if elastic > 0.0 { w.discs.kinetic_energy(&w.types) / elastic } else { f64::INFINITY },
    }
}

/// Everything recorded at one data extract.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Measurement {
    pub cycle: u64,
    /// Index of the stage running when the extract was taken.
    pub stage: usize,
    /// Accumulated strain (4.17) and its invariants (4.18).
    pub strain: Tensor,
    pub strain_inv: StrainInvariants,
    /// Contact stress (4.16) and its invariants (3.40–3.42).
    pub stress: Tensor,
    pub stress_inv: StressInvariants,
    /// Boundary-force stress (2.5).
    pub boundary_stress: Tensor,
    pub packing: Packing,
    /// Second-order contact anisotropy a = |(2/M_V) Σ e^{2iθ}| and θa (quick check; the full
    /// analysis is `disco-fabric`'s).
    pub a: f64,
    pub theta_a: f64,
    pub boundary_discs: usize,
    pub balance: Balance,
    /// Inertial number, damping stress and energy ratio (set by [`crate::test::TestRun`],
    /// which knows the applied rate).
    #[serde(default)]
    pub indicators: Indicators,
    /// The strain rate applied in the last control update (v_i = ε̇_ij x_j), 1/time.
    pub applied_rate: Tensor,
    pub sub: Vec<SubMeasurement>,
}

/// Measure the sample now (the boundary must be current).
pub fn measure(w: &World, b: &Boundary, gauge: &StrainGauge, subs: &[Circle]) -> Measurement {
    let stress = contact_stress(w, b);
    let v = contact_vectors(w, b);
    let (a, theta_a) = normal_anisotropy(&v);
    Measurement {
        cycle: w.cycle,
        stage: 0,
        strain: gauge.eps,
        strain_inv: strain_invariants(&gauge.eps),
        stress,
        stress_inv: stress_invariants(&stress),
        boundary_stress: boundary_force_stress(w, b),
        packing: packing_from(w, b, &v),
        a,
        theta_a,
        boundary_discs: b.vertices.len(),
        balance: balance(w, b),
        indicators: Indicators::default(),
        applied_rate: [[0.0; 2]; 2],
        sub: subs.iter().map(|c| sub_assembly(w, c)).collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn disc_s_coordination_leaves_out_discs_without_a_loaded_contact() {
        // Counted discs 0, 1, 2, 3; one contact 0–1 (two vectors) and one 1–2 with 2's side
        // only counted... so discs 0, 1, 2 carry load and disc 3 is a rattler.
        let v = |disc, other| ContactVec { nx: 1.0, ny: 0.0, fn_: 1.0, ft: 0.0, l: 1.0, disc, other };
        let vectors = [v(0, 1), v(1, 0), v(1, 2), v(2, 1)];
        let p = packing_of(&vectors, 4, 1.0, 2.0, 2.0);
        assert_eq!((p.discs, p.discs_loaded, p.contacts), (4, 3, 2));
        assert!((p.gamma - 4.0 / 3.0).abs() < 1e-15 && (p.gamma_all - 1.0).abs() < 1e-15);
        let none = packing_of(&[], 4, 1.0, 2.0, 2.0);
        assert_eq!((none.gamma, none.gamma_all), (0.0, 0.0));
    }

    /// Centres X (uniform in a unit disc) moved to F(t)·X + σ·η, the jitter η fresh at every
    /// increment: a boundary that fluctuates without drifting, as a sheared sample's does.
    /// `plain` also returns the strain of the plain reading of (4.17) (only the discs that were
    /// boundary discs at an increment's start), which the gauge replaced.
    fn jittered_gauge(l: [[f64; 2]; 2], sigma: f64, increments: usize) -> (Tensor, Tensor, f64) {
        let mut seed = 0x9e37_79b9_7f4a_7c15u64;
        let mut unit = move || {
            seed = seed.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut z = seed;
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        let mut x0 = Vec::new();
        while x0.len() < 400 {
            let p = [unit(), unit()];
            if p[0].hypot(p[1]) < 1.0 {
                x0.push(p);
            }
        }
        let mut at = |t: f64| -> Vec<[f64; 2]> {
            x0.iter()
                .map(|x| {
                    let f = |i: usize| x[i] + t * (l[i][0] * x[0] + l[i][1] * x[1]);
                    [f(0) + sigma * unit(), f(1) + sigma * unit()]
                })
                .collect()
        };
        use crate::apparatus::boundary::{convex_hull, polygon_area_centroid};
        let area = |pts: &[[f64; 2]], h: &[usize]| polygon_area_centroid(&h.iter().map(|&k| pts[k]).collect::<Vec<_>>()).0;
        let pts = at(0.0);
        let hull = convex_hull(&pts);
        let a0 = area(&pts, &hull);
        let mut gauge = StrainGauge::at(pts.clone(), &hull);
        let mut plain = StrainGauge::at(pts.clone(), &hull);
        let mut last = (pts, hull);
        for k in 1..=increments {
            let pts = at(k as f64 / increments as f64);
            let hull = convex_hull(&pts);
            gauge.accumulate_at(pts.clone(), &hull);
            // The plain reading: close the increment on the start's own vertex set.
            plain.accumulate_at(pts.clone(), &last.1.clone());
            plain.begin(pts.clone(), &hull);
            last = (pts, hull);
        }
        let ln_v = (area(&last.0, &last.1) / a0).ln();
        (gauge.eps, plain.eps, ln_v)
    }

    #[test]
    fn a_fluctuating_boundary_does_not_make_the_strain_drift() {
        // No deformation at all, 4000 hull changes: the plain reading of (4.17) drifts
        // compressive (each vertex that dips in is counted, the disc that rises to replace it
        // is not); the gauge stays at the noise of one increment.
        let (eps, plain, ln_v) = jittered_gauge([[0.0; 2]; 2], 2e-3, 4000);
        let (en, en_plain) = (eps[0][0] + eps[1][1], plain[0][0] + plain[1][1]);
        eprintln!("still: gauge εn {en:.2e}, plain {en_plain:.2e}, ln(V/V0) {ln_v:.2e}");
        assert!(en_plain < -0.05, "the jitter makes the plain reading drift: {en_plain}");
        assert!((en - ln_v).abs() < 0.005, "gauge εn {en} against ln(V/V0) {ln_v}");
        let (et, et_plain) = (strain_invariants(&eps).eps_t, strain_invariants(&plain).eps_t);
        assert!(et < 0.005, "no deviatoric strain either: {et} (plain {et_plain})");
    }

    #[test]
    fn under_a_fluctuating_boundary_the_gauge_measures_the_imposed_strain() {
        // Compression along x2, extension along x1 and shear, 10% in all, reached in 4000
        // jittered increments: (4.17) gives ε_ij = L_ji.
        let l = [[0.04, 0.03], [0.03, -0.06]];
        let (eps, plain, ln_v) = jittered_gauge(l, 2e-3, 4000);
        let want = [[l[0][0], l[1][0]], [l[0][1], l[1][1]]];
        let err = |e: &Tensor| (0..4).map(|n| (e[n / 2][n % 2] - want[n / 2][n % 2]).powi(2)).sum::<f64>().sqrt();
        eprintln!("sheared: gauge {eps:?} (error {:.2e}), plain {plain:?} (error {:.2e}), ln(V/V0) {ln_v:.3e}", err(&eps), err(&plain));
        assert!(err(&eps) < 0.006, "gauge {eps:?} against {want:?}");
        assert!(err(&plain) > 0.03, "the plain reading is off: {plain:?}");
    }

    #[test]
    fn invariants_of_pure_shear() {
        // σ = σn I + τ (e1⊗e2 + e2⊗e1): principal directions at π/4 (major, τ > 0).
        let s = [[-2.0, 0.5], [0.5, -2.0]];
        let i = stress_invariants(&s);
        assert!((i.sigma_n + 2.0).abs() < 1e-15 && (i.sigma_t - 0.5).abs() < 1e-15);
        assert!((i.theta_sigma - std::f64::consts::FRAC_PI_4).abs() < 1e-15);
        let e = strain_invariants(&[[0.01, 0.02], [0.02, -0.01]]);
        assert!((e.eps_t - (0.02f64.hypot(0.04))).abs() < 1e-15 && e.eps_n.abs() < 1e-15);
    }
}
