//! The contact law, whole: its per-pair-type constants and the mixing rules that make them
//! from the two discs' types (`PairLaw::mix`), its scene-wide constants (`LawParams`), the
//! kernel (`forces`, one for every scene, computing a group of pairs in lanes) and what a
//! pair's last force pass left ([`PairForce`]). The law is Cundall and Strack's linear
//! spring–slider with optional viscous dashpots, (4.4)–(4.7). A different law is a file with
//! the same items; the neighbour list and the cycle call only these.
//!
//! For discs A = i and B = j: unit normal n from A to B, tangent t = (−n_y, n_x), overlap
//! δ = r_A + r_B − |x_B − x_A|. Fn is positive in compression; Fs is the shear force on A along
//! +t (B gets the opposite), so a B that slides along +t relative to A drags A along +t. Both
//! discs then receive the moment r·Fs (4.6).
//!
//! Features a scene does not use (contact damping, friction) are compiled out through const
//! generics, so such a scene pays nothing for them in the hot loop.

use serde::{Deserialize, Serialize};

use crate::engine::lanes::{KinLanes, Lanes};
use crate::engine::material::DiscType;

/// The constants of one pair of disc types, made by the mixing rules of [`PairLaw::mix`].
/// Pairs index a small table of these (one entry per pair of types present) instead of
/// carrying them, so a pair costs 12 bytes in the kernel's stream.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
#[repr(C)]
pub(crate) struct PairLaw {
    pub kn: f64,
    pub ks: f64,
    pub mu: f64,
    pub coh: f64,
}

/// What the last force pass computed for a pair (zero when the discs do not touch). The
/// resultant on disc i along the current normal is [`crate::Contact::force_on_i`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct PairForce {
    /// Normal force, positive in compression (includes the normal dashpot).
    pub fn_: f64,
    /// Shear force on disc i along +t, t = (−n_y, n_x) (includes the shear dashpot).
    pub ft: f64,
}

impl PairLaw {
    /// The mixing rules: normal and shear springs in series ([`series`]), the smaller
    /// friction coefficient and the smaller cohesion of the two types (symmetric in a and b,
    /// bit for bit).
    pub(crate) fn mix(a: &DiscType, b: &DiscType) -> PairLaw {
        PairLaw {
            kn: series(a.kn(), b.kn()),
            ks: series(a.ks(), b.ks()),
            mu: a.mu.min(b.mu),
            coh: a.cohesion.min(b.cohesion),
        }
    }

    /// The pair can carry shear (μ > 0 or cohesion > 0), so the kernel's friction branch is
    /// needed.
    pub(crate) fn carries_shear(&self) -> bool {
        self.mu > 0.0 || self.coh > 0.0
    }

    /// The laws `idx[..V::N]` of the table at `laws`, one per lane.
    ///
    /// # Safety
    /// Every `laws + idx[l]` is an entry of the table.
    #[inline(always)]
    pub(crate) unsafe fn lanes<V: Lanes>(laws: *const PairLaw, idx: &[usize]) -> LawLanes<V> {
        // SAFETY: the caller's contract; `PairLaw` is repr(C) [kn, ks, mu, coh].
        let [kn, ks, mu, coh] = unsafe { V::rows4(laws as *const [f64; 4], idx) };
        LawLanes { kn, ks, mu, coh }
    }
}

/// Springs in series, k = kA kB / (kA + kB): the contact stiffness of two discs' own
/// stiffnesses (docs/method.md §1).
#[inline]
pub fn series(ka: f64, kb: f64) -> f64 {
    if ka + kb > 0.0 { ka * kb / (ka + kb) } else { 0.0 }
}

/// Scene-wide contact constants.
#[derive(Debug, Clone, Copy)]
pub(crate) struct LawParams {
    pub dt: f64,
    /// Viscous contact damping: cn = β kn, cs = β ks (4.7).
    pub beta: f64,
}

/// A pair law, one pair per lane.
#[derive(Clone, Copy)]
pub(crate) struct LawLanes<V> {
    pub kn: V,
    pub ks: V,
    pub mu: V,
    pub coh: V,
}

/// What the kernel gives for a group of pairs, one per lane: normal and shear force, their
/// resultant on A (B gets the opposite), and the new shear spring. All +0.0 for a pair not
/// in contact (its shear spring is reset).
#[derive(Clone, Copy)]
pub(crate) struct Forces<V> {
    pub fn_: V,
    pub ft: V,
    pub fx: V,
    pub fy: V,
    pub fs: V,
}

/// The contact law for a group of pairs, one pair per lane (see [`crate::engine::lanes`] for why a
/// pair's result does not depend on its lane or the group's width): discs `a` and `b`, the
/// shift `s` added to x_B − x_A, the pair's law `c` and shear spring `fs`.
///
/// DAMP: β > 0. FRIC: some pair may carry shear (μ > 0 or cohesion > 0).
#[inline(always)]
pub(crate) fn forces<V: Lanes, const DAMP: bool, const FRIC: bool>(
    a: &KinLanes<V>,
    b: &KinLanes<V>,
    s: [V; 2],
    c: &LawLanes<V>,
    fs: V,
    law: LawParams,
) -> Forces<V> {
    let zero = V::splat(0.0);
    let dx = b.x - a.x + s[0];
    let dy = b.y - a.y + s[1];
    let d2 = dx * dx + dy * dy;
    let rs = a.r + b.r;
    // Not touching (or lost): no force, and the shear spring is reset (`keep` below).
    let touching = V::lt(d2, rs * rs);
    let d = d2.sqrt();
    let inv = V::splat(1.0) / d;
    let (nx, ny) = (dx * inv, dy * inv);
    let delta = rs - d;
    let fn_el = c.kn * delta;
    let (dvx, dvy) = (b.vx - a.vx, b.vy - a.vy);
    let mut fnorm = fn_el;
    if DAMP {
        // Normal velocity vn = (vB − vA)·n (4.5); approach (vn < 0) adds compression.
        let vn = dvx * nx + dvy * ny;
        fnorm = fnorm - V::splat(law.beta) * c.kn * vn;
        // No tension: a dashpot may not pull the discs together.
        fnorm = V::max_select(fnorm, zero);
    }
    let (mut ft, mut spring) = (zero, zero);
    if FRIC {
        // Shear velocity vs = (vB − vA)·t − (ωA rA + ωB rB) (4.5); increment (4.4).
        let vs = -dvx * ny + dvy * nx - (a.w * a.r + b.w * b.r);
        let trial = fs + c.ks * vs * V::splat(law.dt);
        let limit = c.mu * fn_el + c.coh;
        // Coulomb slip: the spring sits at the limit, keeping its sign (limit ≥ 0 while
        // touching).
        spring = V::min_select(limit, V::max_select(-limit, trial));
        ft = spring;
        if DAMP {
            // The shear dashpot acts only while the contact sticks.
            ft = ft + V::keep(V::splat(law.beta) * c.ks * vs, V::eq(spring, trial));
        }
    }
    // Force on A: −Fn n + Fs t.
    let (fx, fy) = (-fnorm * nx - ft * ny, -fnorm * ny + ft * nx);
    Forces {
        fn_: V::keep(fnorm, touching),
        ft: V::keep(ft, touching),
        fx: V::keep(fx, touching),
        fy: V::keep(fy, touching),
        fs: V::keep(spring, touching),
    }
}
