//! The numeric core of a calculation cycle: contact forces at x(N) from v(N−½), then (4.14)
//! and (4.3) for every disc, over fixed blocks of discs.
//!
//! Discs are cut into blocks of `BLOCK` discs (a constant, not the thread count). For each
//! block b:
//! - **forces**: the block's pairs (those whose i is in it; pairs are sorted by (i, j)) are
//!   computed and added to i, and to j when j is in the block; a cross-block pair's force
//!   is left in `cross_force`, in pair order;
//! - **finish**: each disc adds the cross-block forces of which it is j, in pair order, and
//!   the block is integrated.
//!
//! Every disc's force is therefore a fixed sum — in-block terms in pair order, then
//! cross-block terms in pair order — and every reduction is folded over the blocks in order,
//! whatever runs where. Block b's pairs read the kinematics of discs ≥ b·BLOCK only, and its
//! cross-block terms come from earlier blocks (its *sources*, the earliest of which is
//! `Pairs::block_src[b]`). So a block may be finished as soon as its sources and itself have
//! their forces, and then no later force pass reads what it changes.
//!
//! - One thread: forces(b) then finish(b), block after block, each block finished while its
//!   discs are still in cache.
//! - T threads: the blocks are cut into T contiguous runs; each thread runs forces(b) then
//!   finish(b) along its own run, but defers finish(b) when a source of b lies in an earlier
//!   run (another thread may still be computing it, or reading b's discs). After all threads
//!   are done, the deferred blocks are finished in parallel. The sums are the same as with
//!   one thread, bit for bit.

use rayon::prelude::*;

use crate::engine::contact::{LawParams, PairForce, PairLaw, forces};
use crate::engine::damping::{self, ReferenceField};
use crate::engine::discs::{Discs, Kin};
use crate::engine::lanes::Lanes;
use crate::engine::neighbor::{BLOCK, Pairs, Slot};
use crate::engine::world::{Clock, PhaseTimes};

/// One cycle over `tasks` threads (1: sequential); returns (Σ|v|² + (ωr)², max |v|²).
#[allow(clippy::too_many_arguments)]
pub(crate) fn run<const DAMP: bool, const FRIC: bool, const PERIODIC: bool, const GRAV: bool>(
    d: &mut Discs,
    pairs: &mut Pairs,
    law: LawParams,
    dt: f64,
    g: [f64; 2],
    tasks: usize,
    terms: &DampTerms,
    clock: &mut Clock,
) -> (f64, f64) {
    let n = d.kin.len();
    // What the unchecked reads below rely on: the derived pair data is this scene's.
    assert!(
        pairs.refreshed_for == n
            && pairs.start.len() == n + 1
            && pairs.fs.len() == pairs.slots.len()
            && pairs.out.len() == pairs.slots.len()
            && d.force.len() == n
            && d.rot.len() == n
            && d.integ_row.len() == n
    );
    let blocks = n.div_ceil(BLOCK);
    let s = Shared {
        kin: d.kin.as_mut_ptr(),
        rot: d.rot.as_mut_ptr(),
        force: d.force.as_mut_ptr(),
        fs: pairs.fs.as_mut_ptr(),
        out: pairs.out.as_mut_ptr(),
        cross_force: pairs.cross_force.as_mut_ptr(),
        n,
        start: &pairs.start,
        slots: &pairs.slots,
        laws: &pairs.laws,
        shifts: &pairs.shifts,
        cross: &pairs.cross,
        cross_start: &pairs.cross_start,
        cross_base: &pairs.cross_base,
        integ_row: &d.integ_row,
        integ: &d.integ,
        law,
        dt,
        g,
        terms: *terms,
    };
    let tasks = tasks.clamp(1, blocks.max(1));
    if tasks == 1 {
        let (mut sum, mut max) = (0.0, 0.0);
        for b in 0..blocks {
            // SAFETY: one thread, blocks in order: b's sources are done, nothing else runs.
            unsafe { s.forces::<DAMP, FRIC, PERIODIC>(b) };
            clock.lap(|t: &mut PhaseTimes| &mut t.forces_s);
            let (ps, pm) = unsafe { s.finish::<GRAV>(b) };
            (sum, max) = (sum + ps, f64::max(max, pm));
            clock.lap(|t| &mut t.integrate_s);
        }
        return (sum, max);
    }
    let run_start = |t: usize| t * blocks / tasks;
    let src = &pairs.block_src;
    let parts: Vec<Vec<(usize, (f64, f64))>> = (0..tasks)
        .into_par_iter()
        .map(|t| {
            let (first, end) = (run_start(t), run_start(t + 1));
            let mut done = Vec::with_capacity(end - first);
            for (b, &src) in src.iter().enumerate().take(end).skip(first) {
                // SAFETY: block b belongs to this run alone. Its pairs read discs of blocks
                // ≥ b: those of this run are not finished yet (runs go in order), and those of
                // later runs have b as a source, so their finish is deferred.
                unsafe { s.forces::<DAMP, FRIC, PERIODIC>(b) };
                if src as usize >= first {
                    // SAFETY: every source of b lies in this run, at or before b: done.
                    done.push((b, unsafe { s.finish::<GRAV>(b) }));
                }
            }
            done
        })
        .collect();
    clock.lap(|t| &mut t.forces_s);
    let mut part = vec![(0.0, 0.0); blocks];
    let mut finished = vec![false; blocks];
    for (b, p) in parts.into_iter().flatten() {
        (part[b], finished[b]) = (p, true);
    }
    let deferred: Vec<usize> = (0..blocks).filter(|&b| !finished[b]).collect();
    // SAFETY: every block has its forces now; each deferred block is finished by one task.
    let late: Vec<(usize, (f64, f64))> = deferred.into_par_iter().map(|b| (b, unsafe { s.finish::<GRAV>(b) })).collect();
    for (b, p) in late {
        part[b] = p;
    }
    clock.lap(|t| &mut t.integrate_s);
    part.iter().fold((0.0, 0.0), |(s, m), &(ps, pm)| (s + ps, f64::max(m, pm)))
}

/// The arrays of one cycle, shared by the threads that work on disjoint blocks. Mutable
/// arrays are raw pointers: blocks are handed out so that no element is written by one
/// thread while another reads or writes it (module docs); slices are made per block only.
struct Shared<'a> {
    kin: *mut Kin,
    rot: *mut f64,
    force: *mut [f64; 3],
    fs: *mut f64,
    out: *mut PairForce,
    cross_force: *mut [f64; 3],
    n: usize,
    start: &'a [u32],
    slots: &'a [Slot],
    laws: &'a [PairLaw],
    shifts: &'a [[f64; 2]; 16],
    cross: &'a [u32],
    cross_start: &'a [u32],
    cross_base: &'a [u32],
    integ_row: &'a [u32],
    integ: &'a [[f64; 4]],
    law: LawParams,
    dt: f64,
    g: [f64; 2],
    terms: DampTerms,
}

// SAFETY: the raw pointers are used under the block discipline of the module docs.
unsafe impl Sync for Shared<'_> {}

impl Shared<'_> {
    fn discs_of(&self, b: usize) -> (usize, usize) {
        (b * BLOCK, ((b + 1) * BLOCK).min(self.n))
    }

    /// Forces of block b's pairs (see the module docs). The kernel computes the pairs in
    /// groups of lanes (four with AVX, see [`crate::engine::lanes`]); their forces are then added one
    /// pair after the other, in pair order, so the sums do not depend on the grouping.
    ///
    /// # Safety
    /// No other thread touches block b's forces, pairs or cross-block slots, or writes the
    /// kinematics of discs ≥ b·BLOCK, while this runs.
    unsafe fn forces<const DAMP: bool, const FRIC: bool, const PERIODIC: bool>(&self, b: usize) {
        #[cfg(target_arch = "x86_64")]
        if crate::engine::lanes::wide_allowed() && std::arch::is_x86_feature_detected!("avx") {
            // SAFETY: the processor has AVX (just checked); the rest is the caller's contract.
            return unsafe { self.forces_avx::<DAMP, FRIC, PERIODIC>(b) };
        }
        // SAFETY: the caller's contract.
        unsafe { self.forces_in::<f64, DAMP, FRIC, PERIODIC>(b) }
    }

    /// [`Self::forces`] in four AVX lanes.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx")]
    unsafe fn forces_avx<const DAMP: bool, const FRIC: bool, const PERIODIC: bool>(&self, b: usize) {
        // SAFETY: the caller's contract.
        unsafe { self.forces_in::<crate::engine::lanes::F64x4, DAMP, FRIC, PERIODIC>(b) }
    }

    #[inline(always)]
    unsafe fn forces_in<V: Lanes, const DAMP: bool, const FRIC: bool, const PERIODIC: bool>(&self, b: usize) {
        let (lo, hi) = self.discs_of(b);
        let (p0, p1) = (self.start[lo] as usize, self.start[hi] as usize);
        let (c0, c1) = (self.cross_base[b] as usize, self.cross_base[b + 1] as usize);
        // SAFETY: these ranges are block b's own (the caller's contract), in bounds:
        // `Pairs::refresh` built `start` and `cross_base` for these arrays (lengths asserted
        // in `run`).
        let (force, fs, out, cross) = unsafe {
            (
                std::slice::from_raw_parts_mut(self.force.add(lo), hi - lo),
                std::slice::from_raw_parts_mut(self.fs.add(p0), p1 - p0),
                std::slice::from_raw_parts_mut(self.out.add(p0), p1 - p0),
                std::slice::from_raw_parts_mut(self.cross_force.add(c0), c1 - c0),
            )
        };
        let slots = &self.slots[p0..p1];
        force.iter_mut().for_each(|f| *f = [0.0; 3]);
        let mut c = 0;
        let full = slots.len() / V::N * V::N;
        let mut q = 0;
        while q < slots.len() {
            // SAFETY: the caller's contract; q + N ≤ slots.len().
            if q < full {
                unsafe { self.group::<V, DAMP, FRIC, PERIODIC>(lo, hi, q, slots, force, fs, out, cross, &mut c) };
                q += V::N;
            } else {
                unsafe { self.group::<f64, DAMP, FRIC, PERIODIC>(lo, hi, q, slots, force, fs, out, cross, &mut c) };
                q += 1;
            }
        }
    }

    /// Pairs q..q + W::N of the block: the kernel, then the forces added in pair order.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    unsafe fn group<W: Lanes, const DAMP: bool, const FRIC: bool, const PERIODIC: bool>(
        &self,
        lo: usize,
        hi: usize,
        q: usize,
        slots: &[Slot],
        force: &mut [[f64; 3]],
        fs: &mut [f64],
        out: &mut [PairForce],
        cross: &mut [[f64; 3]],
        c: &mut usize,
    ) {
        let g = &slots[q..q + W::N];
        let (mut ia, mut ib, mut il, mut is) = ([0usize; 4], [0usize; 4], [0usize; 4], [0usize; 4]);
        for (l, slot) in g.iter().enumerate() {
            (ia[l], ib[l], il[l], is[l]) = (slot.i as usize, slot.j as usize, slot.law(), slot.image());
        }
        debug_assert!((0..W::N).all(|l| lo <= ia[l] && ia[l] < hi && ia[l] < ib[l] && ib[l] < self.n && il[l] < self.laws.len()));
        // SAFETY: `Pairs::refresh` built the slots for these kinematics and laws: for the
        // block's pairs lo ≤ i < hi and i < j < N, law indices into `laws`. No thread writes
        // these discs now (the caller's contract).
        let (a, b, pl) = unsafe { (W::kin(self.kin, &ia), W::kin(self.kin, &ib), PairLaw::lanes::<W>(self.laws.as_ptr(), &il)) };
        let sh = if PERIODIC { W::shift(self.shifts, &is) } else { [W::splat(0.0); 2] };
        let f = forces::<W, DAMP, FRIC>(&a, &b, sh, &pl, W::load(&fs[q..]), self.law);
        f.fs.store(&mut fs[q..]);
        let (mut fx, mut fy, mut ft, mut fnorm) = ([0.0; 4], [0.0; 4], [0.0; 4], [0.0; 4]);
        f.fx.store(&mut fx);
        f.fy.store(&mut fy);
        f.ft.store(&mut ft);
        f.fn_.store(&mut fnorm);
        for l in 0..W::N {
            let (i, j) = (ia[l], ib[l]);
            out[q + l] = PairForce { fn_: fnorm[l], ft: ft[l] };
            // SAFETY: lo ≤ i < hi = lo + force.len() (above).
            let fi = unsafe { force.get_unchecked_mut(i - lo) };
            fi[0] += fx[l];
            fi[1] += fy[l];
            fi[2] += ft[l];
            if j < hi {
                // SAFETY: lo ≤ i < j < hi.
                let fj = unsafe { force.get_unchecked_mut(j - lo) };
                fj[0] -= fx[l];
                fj[1] -= fy[l];
                fj[2] += ft[l];
            } else {
                cross[*c] = [fx[l], fy[l], ft[l]];
                *c += 1;
            }
        }
    }

    /// Cross-block terms and integration of block b (see the module docs).
    ///
    /// # Safety
    /// Block b and all its sources have their forces; no other thread touches block b's
    /// discs, or reads their kinematics for a force pass, while this runs.
    unsafe fn finish<const GRAV: bool>(&self, b: usize) -> (f64, f64) {
        let (lo, hi) = self.discs_of(b);
        // SAFETY: block b's own discs (the caller's contract), in bounds (asserted in `run`).
        let (kin, rot, force) = unsafe {
            (
                std::slice::from_raw_parts_mut(self.kin.add(lo), hi - lo),
                std::slice::from_raw_parts_mut(self.rot.add(lo), hi - lo),
                std::slice::from_raw_parts_mut(self.force.add(lo), hi - lo),
            )
        };
        let cs = self.cross_start;
        if cs[lo] != cs[hi] {
            for (o, fk) in force.iter_mut().enumerate() {
                for &p in &self.cross[cs[lo + o] as usize..cs[lo + o + 1] as usize] {
                    // SAFETY: `cross` indexes the cross-block slots (refresh); their blocks are
                    // b's sources, done and no longer written (the caller's contract).
                    let pf = unsafe { *self.cross_force.add(p as usize) };
                    fk[0] -= pf[0];
                    fk[1] -= pf[1];
                    fk[2] += pf[2];
                }
            }
        }
        let (rows, t) = (&self.integ_row[lo..hi], &self.terms);
        // The damping terms the scene uses compiled in (one match per block, so a scene without
        // relative or local damping runs exactly (4.14)).
        match (t.alpha != 0.0, t.local != 0.0) {
            (false, false) => integrate::<GRAV, false, false>(kin, rot, force, rows, self.integ, self.dt, self.g, t),
            (true, false) => integrate::<GRAV, true, false>(kin, rot, force, rows, self.integ, self.dt, self.g, t),
            (false, true) => integrate::<GRAV, false, true>(kin, rot, force, rows, self.integ, self.dt, self.g, t),
            (true, true) => integrate::<GRAV, true, true>(kin, rot, force, rows, self.integ, self.dt, self.g, t),
        }
    }
}

/// The damping terms of the update beyond (4.14)'s c1 ([`crate::engine::damping`]).
#[derive(Debug, Clone, Copy)]
pub(crate) struct DampTerms {
    /// α (1/time), when it damps relative to `field`.
    pub alpha: f64,
    pub field: ReferenceField,
    /// Local damping α_l.
    pub local: f64,
}

/// (4.14) and (4.3) for one block of discs; returns (Σ|v|² + (ωr)², max |v|²). `force`
/// comes in as [ΣFx, ΣFy, ΣFs] and leaves as [Fx, Fy, M] with the moment M = r ΣFs (4.6):
/// every shear force on a disc acts at its own radius. REL adds α Δt v_ref/(1 + αΔt/2)
/// (damping relative to the reference field), LOCAL the local damping force
/// −α_l |F| sgn(v(N−½)) ([`crate::engine::damping`]); prescribed discs have am = ai = ag = 0,
/// so neither touches them.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn integrate<const GRAV: bool, const REL: bool, const LOCAL: bool>(
    kin: &mut [Kin],
    rot: &mut [f64],
    force: &mut [[f64; 3]],
    rows: &[u32],
    integ: &[[f64; 4]],
    dt: f64,
    g: [f64; 2],
    t: &DampTerms,
) -> (f64, f64) {
    let (mut sum, mut max) = (0.0f64, 0.0f64);
    for (((k, th), f), &row) in kin.iter_mut().zip(rot.iter_mut()).zip(force).zip(rows) {
        debug_assert!((row as usize) < integ.len());
        // SAFETY: `World::refresh` builds the rows and the table together, every row in range.
        let [c1, am, ai, ag] = *unsafe { integ.get_unchecked(row as usize) };
        f[2] *= k.r;
        let (mut fx, mut fy, mut fm) = (f[0], f[1], f[2]);
        if LOCAL {
            fx += damping::local(t.local, fx, k.vx);
            fy += damping::local(t.local, fy, k.vy);
            fm += damping::local(t.local, fm, k.w);
        }
        // Work in registers: reading back just-stored fields stalls store forwarding.
        let mut vx = k.vx * c1 + fx * am;
        let mut vy = k.vy * c1 + fy * am;
        if GRAV {
            vx += g[0] * ag;
            vy += g[1] * ag;
        }
        let mut w = k.w * c1 + fm * ai;
        if REL {
            let (rx, ry, rw) = t.field.at(k.x, k.y);
            let s = t.alpha * ag;
            vx += s * rx;
            vy += s * ry;
            w += s * rw;
        }
        k.vx = vx;
        k.vy = vy;
        k.w = w;
        k.x += vx * dt;
        k.y += vy * dt;
        *th += w * dt;
        let v2 = vx * vx + vy * vy;
        sum += v2 + w * w * k.r * k.r;
        // A select, not f64::max: a NaN shows in `sum`.
        max = if v2 > max { v2 } else { max };
    }
    (sum, max)
}
