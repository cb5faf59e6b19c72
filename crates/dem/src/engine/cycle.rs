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
//! - T threads, in one parallel region: blocks are worked in contiguous *runs*, each by one
//!   thread in order (forces(b) then finish(b)). The first thread to start takes all blocks;
//!   each thread that joins takes the later half, by estimated cost, of the costliest run
//!   left (so a thread whose core was busy and starts late still gets half of what is left),
//!   and so does a thread that has ended its run (so a core that runs slower gets less).
//!   A thread defers finish(b) when a source of b lies before its run (another thread may
//!   still be computing it, or reading b's discs); a deferred block is finished by whichever
//!   thread, after its runs, finds every block from b's earliest source to b with its forces,
//!   and claims it. The thread that sets the last force flag sees every flag, so every
//!   block is finished before the threads are joined. The sums are the same as with one
//!   thread, bit for bit, whatever the cuts and whoever finishes.
//!
//! Scenes larger than the caches (≥ [`PREFETCH_MIN_PAIRS`]) prefetch their pair streams
//! ahead of the kernel: at 1e6 discs a cycle streams about 300 bytes per disc from memory
//! (`docs/performance.md`), and without prefetching the memory time adds to the compute.

use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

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
    keep_out: bool,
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
        prefetch: pairs.slots.len() >= PREFETCH_MIN_PAIRS,
        keep_out,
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
    let src = &pairs.block_src;
    let cost = block_costs(&pairs.start, n, blocks);
    let sched = Schedule::new(blocks);
    let keep = |b: usize, (ps, pm): (f64, f64)| {
        sched.part[b][0].store(ps.to_bits(), Ordering::Relaxed);
        sched.part[b][1].store(pm.to_bits(), Ordering::Relaxed);
    };
    // Deferred blocks, finished by whoever finds them ready after its own run (module docs).
    let finish_ready = || {
        for (b, &src) in src.iter().enumerate() {
            if sched.deferred[b].load(Ordering::SeqCst) && sched.ready(b, src as usize) && !sched.claimed[b].swap(true, Ordering::SeqCst) {
                // SAFETY: every block from b's earliest source to b has its forces (`ready`):
                // b's cross-block terms are done and no force pass that reads b's discs is
                // left. The claim makes this thread b's only finisher.
                keep(b, unsafe { s.finish::<GRAV>(b) });
            }
        }
    };
    (0..tasks).into_par_iter().for_each(|_| {
        // A thread that starts takes the costlier half of what is left of the largest run;
        // the first takes all. A late thread (its core was busy) thus still takes half the
        // work left; a thread that ends its run takes half of what another has left, so a
        // core that runs slower (a busy neighbour on the host) gets less. Any cut gives the
        // same sums.
        while let Some(run) = sched.take(&cost) {
            while let Some((b, first)) = sched.next(run) {
                // SAFETY: block b belongs to this run alone. Its pairs read discs of blocks ≥ b:
                // those of this run are not finished yet (a run goes in order), and those of
                // later runs have b as a source, so they are deferred until b has its forces.
                unsafe { s.forces::<DAMP, FRIC, PERIODIC>(b) };
                if src[b] as usize >= first {
                    // SAFETY: every source of b lies in this run, at or before b: done.
                    keep(b, unsafe { s.finish::<GRAV>(b) });
                    sched.forced[b].store(true, Ordering::SeqCst);
                } else {
                    sched.deferred[b].store(true, Ordering::SeqCst);
                    sched.forced[b].store(true, Ordering::SeqCst);
                }
            }
        }
        // The thread that sets the last force flag sees every flag set here (SeqCst), so
        // every deferred block is claimed before the threads are joined.
        finish_ready();
    });
    clock.lap(|t| &mut t.forces_s);
    debug_assert!((0..blocks).all(|b| sched.forced[b].load(Ordering::Relaxed)));
    debug_assert!((0..blocks).all(|b| !sched.deferred[b].load(Ordering::Relaxed) || sched.claimed[b].load(Ordering::Relaxed)));
    clock.lap(|t| &mut t.integrate_s);
    sched.part.iter().fold((0.0, 0.0), |(s, m), p| {
        let (ps, pm) = (f64::from_bits(p[0].load(Ordering::Relaxed)), f64::from_bits(p[1].load(Ordering::Relaxed)));
        (s + ps, f64::max(m, pm))
    })
}

/// Who does which block in one parallel cycle. Runs are contiguous ranges of blocks, each
/// worked by one thread in order; a thread that joins splits the largest run (under a lock,
/// taken once per block: a few dozen times per cycle).
struct Schedule {
    /// (first, next, end) of each run.
    runs: Mutex<Vec<(usize, usize, usize)>>,
    /// Block b has its forces; b was deferred (a source before its run); b has a finisher.
    forced: Vec<AtomicBool>,
    deferred: Vec<AtomicBool>,
    claimed: Vec<AtomicBool>,
    /// Block b's (Σ|v|² + (ωr)², max |v|²), as bits.
    part: Vec<[AtomicU64; 2]>,
}

impl Schedule {
    fn new(blocks: usize) -> Self {
        let flags = || (0..blocks).map(|_| AtomicBool::new(false)).collect();
        Schedule {
            runs: Mutex::new(Vec::new()),
            forced: flags(),
            deferred: flags(),
            claimed: flags(),
            part: (0..blocks).map(|_| [AtomicU64::new(0), AtomicU64::new(0)]).collect(),
        }
    }

    fn runs(&self) -> std::sync::MutexGuard<'_, Vec<(usize, usize, usize)>> {
        // A poisoned lock means a thread panicked mid-cycle; the panic propagates at the join.
        self.runs.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// A new run: all blocks for the first thread, then the later half (by `cost`) of the
    /// costliest run left of those with two blocks or more to go.
    fn take(&self, cost: &[u64]) -> Option<usize> {
        let mut runs = self.runs();
        if runs.is_empty() {
            runs.push((0, 0, cost.len()));
            return Some(0);
        }
        let left = |&(_, next, end): &(usize, usize, usize)| cost[next..end].iter().sum::<u64>();
        let (r, &(first, next, end)) = runs.iter().enumerate().filter(|(_, run)| run.2 - run.1 >= 2).max_by_key(|(_, run)| left(run))?;
        // The first block s > next from which the rest costs at most half.
        let half = left(&(first, next, end)) / 2;
        let mut s = end;
        let mut tail = 0;
        while s > next + 1 && tail + cost[s - 1] <= half {
            s -= 1;
            tail += cost[s];
        }
        if s == end {
            s = end - 1;
        }
        runs[r].2 = s;
        runs.push((s, s, end));
        Some(runs.len() - 1)
    }

    /// The next block of run `r` and the run's first block, or None when it is done.
    fn next(&self, r: usize) -> Option<(usize, usize)> {
        let mut runs = self.runs();
        let (first, next, end) = runs[r];
        (next < end).then(|| {
            runs[r].1 = next + 1;
            (next, first)
        })
    }

    /// Every block from `src` (b's earliest source) to b has its forces.
    fn ready(&self, b: usize, src: usize) -> bool {
        self.forced[src..=b].iter().all(|f| f.load(Ordering::SeqCst))
    }
}

/// Estimated work of each block (about 0.5 ns units on this machine's 1e5-disc benchmark):
/// its force pass per pair and per disc, and its finish per disc. Only the cut between runs
/// depends on it, never a result.
fn block_costs(start: &[u32], n: usize, blocks: usize) -> Vec<u64> {
    (0..blocks)
        .map(|b| {
            let (lo, hi) = (b * BLOCK, ((b + 1) * BLOCK).min(n));
            11 * (start[hi] - start[lo]) as u64 + 9 * (hi - lo) as u64
        })
        .collect()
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
    /// Prefetch the pair streams ([`PF`]): the scene is larger than the caches.
    prefetch: bool,
    /// Write each pair's force to `out` (for measurement; `World::skip_pair_forces_once`).
    keep_out: bool,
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
        // Two copies of the loop, with and without prefetching, so that a small scene does
        // not test the flag per group.
        // SAFETY: the caller's contract.
        unsafe {
            if self.prefetch {
                self.sweep::<V, DAMP, FRIC, PERIODIC, true>(lo, hi, slots, force, fs, out, cross)
            } else {
                self.sweep::<V, DAMP, FRIC, PERIODIC, false>(lo, hi, slots, force, fs, out, cross)
            }
        }
    }

    /// The groups of a block's pairs, in order (see [`Self::forces`]).
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    unsafe fn sweep<V: Lanes, const DAMP: bool, const FRIC: bool, const PERIODIC: bool, const PREFETCH: bool>(
        &self,
        lo: usize,
        hi: usize,
        slots: &[Slot],
        force: &mut [[f64; 3]],
        fs: &mut [f64],
        out: &mut [PairForce],
        cross: &mut [[f64; 3]],
    ) {
        let mut c = 0;
        let full = slots.len() / V::N * V::N;
        let mut q = 0;
        while q < slots.len() {
            // SAFETY: the caller's contract; q + N ≤ slots.len().
            if q < full {
                unsafe { self.group::<V, DAMP, FRIC, PERIODIC, PREFETCH>(lo, hi, q, slots, force, fs, out, cross, &mut c) };
                q += V::N;
            } else {
                unsafe { self.group::<f64, DAMP, FRIC, PERIODIC, false>(lo, hi, q, slots, force, fs, out, cross, &mut c) };
                q += 1;
            }
        }
    }

    /// Pairs q..q + W::N of the block: the kernel, then the forces added in pair order.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    unsafe fn group<W: Lanes, const DAMP: bool, const FRIC: bool, const PERIODIC: bool, const PREFETCH: bool>(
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
        // Ahead of the hardware's stream prefetchers (a dozen streams, restarted at every
        // page): this block's pair streams PF pairs on, and the discs of the pair PF/2 on.
        // Only for scenes beyond the caches: a small one pays the instructions for nothing.
        if PREFETCH {
            let (pq, pk) = (q + PF, q + PF / 2);
            prefetch(slots.as_ptr().wrapping_add(pq));
            prefetch(fs.as_ptr().wrapping_add(pq));
            prefetch(out.as_ptr().wrapping_add(pq));
            if pk < slots.len() {
                // SAFETY: slot pk is in bounds (checked) and its i a disc of the scene.
                let s = unsafe { slots.get_unchecked(pk) };
                prefetch(self.kin.wrapping_add(s.i as usize));
                prefetch(self.kin.wrapping_add(s.j as usize));
            }
        }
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
            if self.keep_out {
                out[q + l] = PairForce { fn_: fnorm[l], ft: ft[l] };
            }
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

/// From this many pairs on (about 30 000 discs, 6 MB of state: beyond a core's 2 MB L2),
/// the force pass prefetches.
const PREFETCH_MIN_PAIRS: usize = 1 << 16;

/// How many pairs ahead the force pass prefetches.
const PF: usize = 32;

/// Ask for the cache line holding `p` (a hint: any address is allowed, nothing is read).
#[inline(always)]
fn prefetch<T>(p: *const T) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: a prefetch never faults and reads nothing the program sees (SSE, baseline x86-64).
    unsafe {
        std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T0 }>(p as *const i8)
    };
    #[cfg(not(target_arch = "x86_64"))]
    let _ = p;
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

#[cfg(test)]
mod tests {
    use super::*;

    /// `tasks` joiners in a pool of `threads`: with fewer threads than tasks some join late or
    /// after the others are done (the pool runs them in turn), so runs are cut at varying
    /// blocks and deferred blocks are finished by varying threads.
    fn cycles(base: &crate::World, threads: usize, tasks: usize, n: usize) -> u64 {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        let mut w = base.clone();
        let (law, dt) = (LawParams { dt: w.params.dt, beta: 0.0 }, w.params.dt);
        let terms = DampTerms { alpha: 0.0, field: ReferenceField::default(), local: 0.0 };
        pool.install(|| {
            for _ in 0..n {
                let mut none = None;
                let mut clock = Clock::new(&mut none);
                run::<false, true, true, false>(&mut w.discs, &mut w.pairs, law, dt, [0.0; 2], tasks, &terms, true, &mut clock);
            }
        });
        w.state_digest()
    }

    #[test]
    fn every_schedule_of_runs_gives_the_bits_of_one_thread() {
        let mut base = crate::prep::bench::dense_sample(30_000, 5).expect("sample");
        for k in 0..base.discs().len() {
            let d = base.discs().kin[k];
            base.set_velocity(k, [d.vx + 5.0 * (d.y * 0.05).sin(), d.vy]);
        }
        base.prepare();
        let blocks = base.discs().len().div_ceil(BLOCK);
        assert!(blocks >= 8, "{blocks} blocks");
        // The periodic cell wraps: the last blocks have block 0 as a source.
        assert!(base.pairs.block_src[blocks - 1] == 0);
        let one = cycles(&base, 1, 1, 30);
        assert_ne!(one, base.state_digest());
        for (threads, tasks) in [(1, 3), (2, 2), (2, 7), (3, 3), (3, 16)] {
            assert_eq!(cycles(&base, threads, tasks, 30), one, "{threads} threads, {tasks} tasks");
        }
    }

    #[test]
    fn a_joining_thread_takes_the_later_half_of_the_largest_run() {
        let s = Schedule::new(8);
        let cost = [1, 1, 1, 1, 1, 1, 1, 9];
        assert_eq!(s.take(&cost), Some(0));
        assert_eq!(s.next(0), Some((0, 0)));
        // Left: blocks 1..8 costing 15; the later half by cost is block 7 alone.
        assert_eq!(s.take(&cost), Some(1));
        assert_eq!(*s.runs(), vec![(0, 1, 7), (7, 7, 8)]);
        // Then run 0 (blocks 1..7), the costliest that has two blocks to go: split at 4.
        assert_eq!(s.take(&cost), Some(2));
        assert_eq!(*s.runs(), vec![(0, 1, 4), (7, 7, 8), (4, 4, 7)]);
        let order: Vec<_> = std::iter::from_fn(|| s.next(0)).collect();
        assert_eq!(order, vec![(1, 0), (2, 0), (3, 0)]);
        assert_eq!(s.next(1), Some((7, 7)));
        assert_eq!(s.next(1), None);
        // Nothing with two blocks to go is left to split.
        s.next(2);
        s.next(2);
        assert_eq!(s.take(&cost), None);
    }
}
