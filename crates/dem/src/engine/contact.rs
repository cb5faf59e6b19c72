//! The contact law, whole: its per-pair constants and the mixing rules that make them from
//! the two discs' types (`PairConst::mix`), its scene-wide constants (`LawParams`), the
//! kernel (`pair_force`, one for every scene) and what it returns ([`PairForce`]). The law
//! is Cundall and Strack's linear spring–slider with optional viscous dashpots, (4.4)–(4.7).
//! A different law is a file with the same four items; the neighbour list and the world call
//! only these.
//!
//! For discs A = i and B = j: unit normal n from A to B, tangent t = (−n_y, n_x), overlap
//! δ = r_A + r_B − |x_B − x_A|. Fn is positive in compression; Fs is the shear force on A along
//! +t (B gets the opposite), so a B that slides along +t relative to A drags A along +t. Both
//! discs then receive the moment r·Fs (4.6).
//!
//! Features a scene does not use (contact damping, friction) are compiled out through const
//! generics, so such a scene pays nothing for them in the hot loop.

use serde::{Deserialize, Serialize};

use crate::engine::discs::Kin;
use crate::engine::material::DiscType;

/// Per-pair constants derived from the two discs' types by the mixing rules of
/// [`PairConst::mix`], computed when the pair list is rebuilt, not per cycle.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct PairConst {
    pub i: u32,
    pub j: u32,
    pub kn: f64,
    pub ks: f64,
    pub mu: f64,
    pub coh: f64,
    /// Periodic image shift added to x_j − x_i.
    pub sx: f64,
    pub sy: f64,
}

/// What the last force pass computed for a pair (zero when the discs do not touch).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct PairForce {
    /// Normal force, positive in compression (includes the normal dashpot).
    pub fn_: f64,
    /// Shear force on disc i along +t, t = (−n_y, n_x) (includes the shear dashpot).
    pub ft: f64,
    /// Resultant contact force on disc i (disc j gets the opposite).
    pub fx: f64,
    pub fy: f64,
}

impl PairConst {
    /// The mixing rules: normal and shear springs in series ([`series`]), the smaller
    /// friction coefficient and the smaller cohesion of the two types. `shift` is the
    /// periodic image shift added to x_j − x_i (zero in an open scene).
    pub(crate) fn mix(i: u32, j: u32, a: &DiscType, b: &DiscType, shift: [f64; 2]) -> PairConst {
        PairConst {
            i,
            j,
            kn: series(a.kn(), b.kn()),
            ks: series(a.ks(), b.ks()),
            mu: a.mu.min(b.mu),
            coh: a.cohesion.min(b.cohesion),
            sx: shift[0],
            sy: shift[1],
        }
    }

    /// The pair can carry shear (μ > 0 or cohesion > 0), so the kernel's friction branch is
    /// needed.
    pub(crate) fn carries_shear(&self) -> bool {
        self.mu > 0.0 || self.coh > 0.0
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

/// Forces of one pair. Updates the shear spring `fs` in place and returns what the pair applies.
///
/// DAMP: β > 0. FRIC: some pair may carry shear (μ > 0 or cohesion > 0).
#[inline(always)]
pub(crate) fn pair_force<const DAMP: bool, const FRIC: bool>(
    c: &PairConst,
    a: &Kin,
    b: &Kin,
    fs: &mut f64,
    law: LawParams,
) -> PairForce {
    let dx = b.x - a.x + c.sx;
    let dy = b.y - a.y + c.sy;
    let d2 = dx * dx + dy * dy;
    let rs = a.r + b.r;
    if d2 >= rs * rs {
        // Not touching (or lost): the shear spring is reset.
        *fs = 0.0;
        return PairForce::default();
    }
    let d = d2.sqrt();
    let inv = 1.0 / d;
    let (nx, ny) = (dx * inv, dy * inv);
    let delta = rs - d;
    let fn_el = c.kn * delta;
    let (dvx, dvy) = (b.vx - a.vx, b.vy - a.vy);
    let mut fnorm = fn_el;
    if DAMP {
        // Normal velocity vn = (vB − vA)·n (4.5); approach (vn < 0) adds compression.
        let vn = dvx * nx + dvy * ny;
        fnorm -= law.beta * c.kn * vn;
        // No tension: a dashpot may not pull the discs together.
        fnorm = fnorm.max(0.0);
    }
    let mut ft = 0.0;
    if FRIC {
        // Shear velocity vs = (vB − vA)·t − (ωA rA + ωB rB) (4.5); increment (4.4).
        let vs = -dvx * ny + dvy * nx - (a.w * a.r + b.w * b.r);
        let mut spring = *fs + c.ks * vs * law.dt;
        let limit = c.mu * fn_el + c.coh;
        if spring.abs() > limit {
            // Coulomb slip: the spring sits at the limit, keeping its sign; dashpot off.
            spring = limit.copysign(spring);
            ft = spring;
        } else {
            ft = spring;
            if DAMP {
                ft += law.beta * c.ks * vs;
            }
        }
        *fs = spring;
    }
    // Force on A: −Fn n + Fs t.
    PairForce { fn_: fnorm, ft, fx: -fnorm * nx - ft * ny, fy: -fnorm * ny + ft * nx }
}

/// Run the kernel over `range` of pairs, handing each result to `sink(pair, i, j, force)`.
#[inline(always)]
pub(crate) fn force_range<const DAMP: bool, const FRIC: bool>(
    consts: &[PairConst],
    fs: &mut [f64],
    out: &mut [PairForce],
    kin: &[Kin],
    law: LawParams,
    mut sink: impl FnMut(usize, usize, usize, &PairForce),
) {
    for (p, ((c, s), o)) in consts.iter().zip(fs.iter_mut()).zip(out.iter_mut()).enumerate() {
        let (i, j) = (c.i as usize, c.j as usize);
        let f = pair_force::<DAMP, FRIC>(c, &kin[i], &kin[j], s, law);
        *o = f;
        sink(p, i, j, &f);
    }
}
