//! Neighbour pairs: a cell grid finds every pair whose gap is below a skin distance; the list
//! is reused across cycles and rebuilt only when some disc may have moved half the skin, so a
//! cycle costs O(N). Pairs are kept sorted by (i, j) with i < j: that order is the fixed
//! summation order of contact forces, and it lets a rebuild carry each shear spring over to the
//! new list by a merge.
//!
//! The grid's cell is the largest diameter plus the skin, so polydisperse samples (radius ratio
//! 10 or more) are handled exactly; small discs then share cells, which only costs at rebuilds.

use serde::{Deserialize, Serialize};

use crate::engine::contact::{PairForce, PairLaw};
use crate::engine::discs::Kin;
use crate::engine::domain::Domain;
use crate::engine::material::DiscType;

/// Discs per block: the unit of work of a cycle and of its reductions (see
/// [`crate::engine::cycle`]). The pair list is cut at block boundaries ([`Pairs::refresh`]).
pub(crate) const BLOCK: usize = 4096;

/// A pair as the force pass reads it: its discs i < j and a code naming its [`PairLaw`]
/// (`code >> 4`) and its periodic image (`code & 15`, an index into [`Pairs::shifts`]).
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Slot {
    pub i: u32,
    pub j: u32,
    pub code: u32,
}

impl Slot {
    #[inline(always)]
    pub fn law(self) -> usize {
        (self.code >> 4) as usize
    }
    #[inline(always)]
    pub fn image(self) -> usize {
        (self.code & 15) as usize
    }
}

/// Index of the periodic image (ix, iy) ∈ {−1, 0, 1}² in [`Pairs::shifts`].
fn image_code(img: [i8; 2]) -> u32 {
    debug_assert!(img.iter().all(|c| (-1..=1).contains(c)), "image {img:?} beyond the next cell");
    ((img[0] + 1) as u32) + 3 * ((img[1] + 1) as u32)
}

/// The neighbour list with the persistent contact state.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Pairs {
    /// (i, j), i < j, sorted.
    pub keys: Vec<(u32, u32)>,
    /// Periodic image of j relative to i, in cell lengths.
    pub img: Vec<[i8; 2]>,
    /// Shear spring force Fs (4.4), kept across cycles and rebuilds.
    pub fs: Vec<f64>,
    /// Last force pass, for measurement.
    pub out: Vec<PairForce>,
    /// For each disc i, its pairs (i, j > i) are `start[i]..start[i + 1]` (pairs are sorted).
    #[serde(skip)]
    pub(crate) start: Vec<u32>,
    /// The force pass's view of each pair.
    #[serde(skip)]
    pub(crate) slots: Vec<Slot>,
    /// The mixing rules' result for each pair of disc types present.
    #[serde(skip)]
    pub(crate) laws: Vec<PairLaw>,
    /// Periodic shift added to x_j − x_i for each image code (all zero in an open domain; 16
    /// entries so that any 4-bit code indexes it without a bounds check).
    #[serde(skip)]
    pub(crate) shifts: [[f64; 2]; 16],
    /// Some entry of `shifts` is not zero (a periodic cell): else [`Pairs::shift`] skips the
    /// lookup, whose image decoding was 1% of an open-plane test's instructions.
    #[serde(skip)]
    any_shift: bool,
    /// For each block, the earliest block holding the i of a pair whose j is in it (the block
    /// itself if none): the blocks its cycle must wait for (see [`crate::engine::cycle`]).
    #[serde(skip)]
    pub(crate) block_src: Vec<u32>,
    /// Cross-block pairs (i and j in different blocks of [`BLOCK`] discs), in
    /// pair order: the force pass leaves their force on j here, and block b's are
    /// `cross_base[b]..cross_base[b + 1]`.
    #[serde(skip)]
    pub(crate) cross_base: Vec<u32>,
    /// For each disc k, `cross[cross_start[k]..cross_start[k+1]]` lists, in increasing order,
    /// the cross-block pairs whose j is k, as indices into the cross-pair order.
    #[serde(skip)]
    pub(crate) cross_start: Vec<u32>,
    #[serde(skip)]
    pub(crate) cross: Vec<u32>,
    /// Force of each cross-block pair on its disc i, [Fx, Fy, Fs] (j gets −Fx, −Fy and r_j Fs).
    #[serde(skip)]
    pub(crate) cross_force: Vec<[f64; 3]>,
    /// Some pair can carry shear (μ > 0 or cohesion > 0): decided at refresh, not per cycle.
    #[serde(skip)]
    pub(crate) any_friction: bool,
    /// The number of discs the derived data was built for.
    #[serde(skip)]
    pub(crate) refreshed_for: usize,
}

impl Pairs {
    pub fn len(&self) -> usize {
        self.keys.len()
    }

    pub fn is_empty(&self) -> bool {
        self.keys.is_empty()
    }

    /// Bytes held by the pair list and its derived data.
    pub fn memory_bytes(&self) -> usize {
        use std::mem::size_of_val;
        size_of_val(&self.keys[..])
            + size_of_val(&self.img[..])
            + size_of_val(&self.fs[..])
            + size_of_val(&self.out[..])
            + size_of_val(&self.start[..])
            + size_of_val(&self.slots[..])
            + size_of_val(&self.laws[..])
            + size_of_val(&self.block_src[..])
            + size_of_val(&self.cross_base[..])
            + size_of_val(&self.cross_start[..])
            + size_of_val(&self.cross[..])
            + size_of_val(&self.cross_force[..])
    }

    /// The periodic shift of each image code for a cell lx × ly (zero for an open domain).
    pub(crate) fn set_cell(&mut self, domain: &Domain) {
        let (lx, ly) = match *domain {
            Domain::Periodic { lx, ly } => (lx, ly),
            Domain::Open => (0.0, 0.0),
        };
        for iy in -1i8..=1 {
            for ix in -1i8..=1 {
                self.shifts[image_code([ix, iy]) as usize] = [ix as f64 * lx, iy as f64 * ly];
            }
        }
        self.any_shift = self.shifts.iter().flatten().any(|&x| x != 0.0);
    }

    /// The periodic shift of pair p.
    #[inline]
    pub(crate) fn shift(&self, p: usize) -> [f64; 2] {
        if !self.any_shift {
            // What the table holds then: an open domain's pairs all have image (0, 0).
            return [0.0; 2];
        }
        self.shifts[image_code(self.img[p]) as usize]
    }

    /// Rebuild the derived per-pair data and the adjacency (after a rebuild, a change of
    /// types, or loading a checkpoint).
    pub(crate) fn refresh(&mut self, kin: &[Kin], ty: &[u32], types: &[DiscType], domain: &Domain) {
        let n = kin.len();
        self.set_cell(domain);
        // One law per pair of types present, numbered in order of first appearance.
        let nt = types.len();
        let dense = nt <= 512;
        let mut index_dense = if dense { vec![u32::MAX; nt * nt] } else { Vec::new() };
        let mut index_map = std::collections::HashMap::new();
        self.laws.clear();
        self.slots.clear();
        self.slots.reserve(self.keys.len());
        self.start.clear();
        self.start.resize(n + 1, 0);
        let mut prev = None;
        for (p, &(i, j)) in self.keys.iter().enumerate() {
            // The force pass relies on this (it reads discs unchecked): i < j < N, sorted.
            assert!(i < j && (j as usize) < n && prev < Some((i, j)), "neighbour pair {p} ({i}, {j}) is out of order or range");
            prev = Some((i, j));
            let (ta, tb) = (ty[i as usize], ty[j as usize]);
            let (lo, hi) = (ta.min(tb), ta.max(tb));
            let slot = if dense { &mut index_dense[lo as usize * nt + hi as usize] } else { index_map.entry((lo, hi)).or_insert(u32::MAX) };
            if *slot == u32::MAX {
                *slot = self.laws.len() as u32;
                self.laws.push(PairLaw::mix(&types[lo as usize], &types[hi as usize]));
            }
            assert!(*slot < (1 << 28), "more than 2^28 distinct pairs of disc types");
            self.slots.push(Slot { i, j, code: (*slot << 4) | image_code(self.img[p]) });
            self.start[i as usize + 1] += 1;
        }
        for k in 0..n {
            self.start[k + 1] += self.start[k];
        }
        self.any_friction = self.laws.iter().any(PairLaw::carries_shear);
        let block = BLOCK;
        let blocks = n.div_ceil(block).max(1);
        let is_cross = |&(i, j): &(u32, u32)| i as usize / block != j as usize / block;
        self.cross_base = vec![0; blocks + 1];
        let mut deg = vec![0u32; n + 1];
        self.block_src = (0..blocks as u32).collect();
        for key in self.keys.iter().filter(|k| is_cross(k)) {
            let (bi, bj) = (key.0 as usize / block, key.1 as usize / block);
            self.cross_base[bi + 1] += 1;
            deg[key.1 as usize + 1] += 1;
            self.block_src[bj] = self.block_src[bj].min(bi as u32);
        }
        for b in 0..blocks {
            self.cross_base[b + 1] += self.cross_base[b];
        }
        for k in 0..n {
            deg[k + 1] += deg[k];
        }
        let mut fill = deg.clone();
        self.cross = vec![0; deg[n] as usize];
        for (c, key) in self.keys.iter().filter(|k| is_cross(k)).enumerate() {
            let j = key.1 as usize;
            self.cross[fill[j] as usize] = c as u32;
            fill[j] += 1;
        }
        self.cross_start = deg;
        self.cross_force = vec![[0.0; 3]; self.cross.len()];
        self.refreshed_for = n;
    }

    /// Find all pairs closer than `skin` (gap), keeping shear springs of surviving pairs.
    pub(crate) fn rebuild(&mut self, kin: &[Kin], domain: &Domain, skin: f64) {
        let new = find_pairs(kin, domain, skin);
        let mut fs = Vec::with_capacity(new.len());
        let mut out = Vec::with_capacity(new.len());
        let mut old = 0usize;
        for &(key, _) in &new {
            while old < self.keys.len() && self.keys[old] < key {
                old += 1;
            }
            if old < self.keys.len() && self.keys[old] == key {
                fs.push(self.fs[old]);
                out.push(self.out[old]);
            } else {
                fs.push(0.0);
                out.push(PairForce::default());
            }
        }
        self.keys = new.iter().map(|&(k, _)| k).collect();
        self.img = new.iter().map(|&(_, im)| im).collect();
        self.fs = fs;
        self.out = out;
    }
}

/// All pairs (i < j) with centre distance below r_i + r_j + skin, sorted, with their images.
fn find_pairs(kin: &[Kin], domain: &Domain, skin: f64) -> Vec<((u32, u32), [i8; 2])> {
    let n = kin.len();
    if n < 2 {
        return Vec::new();
    }
    let rmax = kin.iter().map(|k| k.r).fold(0.0, f64::max);
    let mut cell = 2.0 * rmax + skin;
    let (x0, y0, w, h, periodic) = match *domain {
        Domain::Periodic { lx, ly } => (0.0, 0.0, lx, ly, Some((lx, ly))),
        Domain::Open => {
            let (mut xa, mut xb, mut ya, mut yb) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
            for k in kin {
                xa = xa.min(k.x);
                xb = xb.max(k.x);
                ya = ya.min(k.y);
                yb = yb.max(k.y);
            }
            (xa, ya, (xb - xa).max(cell), (yb - ya).max(cell), None)
        }
    };
    // Keep the grid O(N) even if a stray disc spans a huge box.
    while (w / cell) * (h / cell) > 4.0 * n as f64 + 16.0 {
        cell *= 1.5;
    }
    let mut ncx = ((w / cell).floor() as usize).max(1);
    let mut ncy = ((h / cell).floor() as usize).max(1);
    if periodic.is_some() && (ncx < 3 || ncy < 3) {
        // Too small a cell for a 3×3 stencil to see each image once: one cell, all pairs.
        ncx = 1;
        ncy = 1;
    }
    let (cw, ch) = (w / ncx as f64, h / ncy as f64);
    let cell_of = |k: &Kin| -> usize {
        let mut cx = ((k.x - x0) / cw).floor() as isize;
        let mut cy = ((k.y - y0) / ch).floor() as isize;
        if periodic.is_some() {
            cx = cx.rem_euclid(ncx as isize);
            cy = cy.rem_euclid(ncy as isize);
        } else {
            cx = cx.clamp(0, ncx as isize - 1);
            cy = cy.clamp(0, ncy as isize - 1);
        }
        cy as usize * ncx + cx as usize
    };
    // Counting sort of discs into cells, stable in disc index.
    let cells: Vec<usize> = kin.iter().map(cell_of).collect();
    let mut start = vec![0usize; ncx * ncy + 1];
    for &c in &cells {
        start[c + 1] += 1;
    }
    for c in 0..ncx * ncy {
        start[c + 1] += start[c];
    }
    let mut fill = start.clone();
    let mut items = vec![0u32; n];
    for (k, &c) in cells.iter().enumerate() {
        items[fill[c]] = k as u32;
        fill[c] += 1;
    }
    let mut pairs = Vec::with_capacity(3 * n);
    let mut cand: Vec<(u32, [i8; 2])> = Vec::new();
    let single = ncx == 1 && ncy == 1;
    for i in 0..n {
        cand.clear();
        let a = &kin[i];
        let c = cells[i];
        let (cx, cy) = ((c % ncx) as isize, (c / ncx) as isize);
        let visit = |cell: usize, cand: &mut Vec<(u32, [i8; 2])>| {
            for &j in &items[start[cell]..start[cell + 1]] {
                if j as usize <= i {
                    continue;
                }
                let b = &kin[j as usize];
                let (mut dx, mut dy) = (b.x - a.x, b.y - a.y);
                let mut img = [0i8; 2];
                if let Some((lx, ly)) = periodic {
                    let ix = -(dx / lx).round();
                    let iy = -(dy / ly).round();
                    dx += ix * lx;
                    dy += iy * ly;
                    img = [ix as i8, iy as i8];
                }
                let cut = a.r + b.r + skin;
                if dx * dx + dy * dy < cut * cut {
                    cand.push((j, img));
                }
            }
        };
        if single {
            visit(0, &mut cand);
        } else {
            for oy in -1..=1isize {
                for ox in -1..=1isize {
                    let (mut nx, mut ny) = (cx + ox, cy + oy);
                    if periodic.is_some() {
                        nx = nx.rem_euclid(ncx as isize);
                        ny = ny.rem_euclid(ncy as isize);
                    } else if nx < 0 || ny < 0 || nx >= ncx as isize || ny >= ncy as isize {
                        continue;
                    }
                    visit(ny as usize * ncx + nx as usize, &mut cand);
                }
            }
        }
        cand.sort_unstable_by_key(|&(j, _)| j);
        pairs.extend(cand.iter().map(|&(j, img)| ((i as u32, j), img)));
    }
    pairs
}

#[cfg(test)]
mod tests {
    use super::*;

    fn brute(kin: &[Kin], skin: f64) -> Vec<(u32, u32)> {
        let mut v = Vec::new();
        for i in 0..kin.len() {
            for j in i + 1..kin.len() {
                let (a, b) = (&kin[i], &kin[j]);
                let d = ((b.x - a.x).powi(2) + (b.y - a.y).powi(2)).sqrt();
                if d < a.r + b.r + skin {
                    v.push((i as u32, j as u32));
                }
            }
        }
        v
    }

    #[test]
    fn grid_finds_exactly_the_brute_force_pairs_with_radius_ratio_ten() {
        // Deterministic scatter of large and small discs.
        let mut kin = Vec::new();
        let mut s: u64 = 12345;
        let mut rnd = || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        for k in 0..600 {
            let r = if k % 10 == 0 { 1.0 } else { 0.1 };
            kin.push(Kin { x: rnd() * 30.0, y: rnd() * 20.0, r, ..Default::default() });
        }
        let got: Vec<_> = find_pairs(&kin, &Domain::Open, 0.05).into_iter().map(|p| p.0).collect();
        assert_eq!(got, brute(&kin, 0.05));
        assert!(!got.is_empty());
    }

    #[test]
    fn periodic_pairs_cross_the_cell_edge_with_the_right_image() {
        let kin = vec![
            Kin { x: 0.5, y: 5.0, r: 1.0, ..Default::default() },
            Kin { x: 9.6, y: 5.0, r: 1.0, ..Default::default() },
            Kin { x: 5.0, y: 5.0, r: 1.0, ..Default::default() },
        ];
        let p = find_pairs(&kin, &Domain::Periodic { lx: 10.0, ly: 10.0 }, 0.1);
        assert_eq!(p, vec![((0, 1), [-1, 0])]);
    }
}
