//! Measurements over contacts. Stresses are tension positive: σ_ij = (1/V) Σ f_i l_j (4.16).

use crate::world::World;

/// Average stress of a periodic cell from its contacts, σ_ij = (1/V) Σ_c f_i d_j with f the
/// force on disc i and d the branch vector from i to j (the periodic form of (2.17): the two
/// contact vectors f⊗(r_i n) and (−f)⊗(−r_j n) of a pair sum to f⊗((r_i + r_j) n) ≈ f⊗d).
pub fn cell_stress(w: &World) -> [[f64; 2]; 2] {
    let v = w.domain.area().unwrap_or(f64::NAN);
    let mut s = [[0.0; 2]; 2];
    for c in w.contacts() {
        let f = [c.force.fx, c.force.fy];
        let l = [c.dist * c.n[0], c.dist * c.n[1]];
        for a in 0..2 {
            for b in 0..2 {
                s[a][b] += f[a] * l[b];
            }
        }
    }
    s.map(|row| row.map(|x| x / v))
}
