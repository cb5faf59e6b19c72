//! Lanes: the numbers the contact kernel computes with, one pair per lane. The kernel
//! (`contact::forces`) is written once over the [`Lanes`] trait; `f64` is one lane
//! (every machine, and the pairs left over at the end of a block), [`F64x4`] four lanes in
//! AVX registers, chosen at run time on x86-64 processors that have AVX.
//!
//! Determinism: every operation here is one IEEE-754 operation per lane with the same
//! rounding (add, sub, mul, div, sqrt, compare; min and max are defined as the selects
//! `a < b ? a : b`, `a > b ? a : b`, NaNs included; no fused multiply–add), so a pair's
//! forces are bit for bit the same in any lane of any width, and a run is the same on a
//! machine with AVX and on one without.

use std::ops::{Add, Div, Mul, Neg, Sub};
use std::sync::atomic::{AtomicU8, Ordering};


/// 0: not decided yet, 1: wide lanes allowed, 2: one lane only.
static WIDE: AtomicU8 = AtomicU8::new(0);

/// Allow (the default) or forbid the wide lanes, for the whole process: forbidding them runs
/// the one-lane kernel everywhere (same results, bit for bit; tests compare the two). The
/// environment variable `DISCO_SIMD=off` does the same from the start (e.g. under valgrind,
/// which does not decode every AVX instruction).
pub fn set_wide_lanes(allowed: bool) {
    WIDE.store(if allowed { 1 } else { 2 }, Ordering::Relaxed);
}

/// Whether the force pass may use wide lanes (then it still checks the processor).
#[inline]
pub(crate) fn wide_allowed() -> bool {
    match WIDE.load(Ordering::Relaxed) {
        1 => true,
        2 => false,
        _ => {
            let allowed = std::env::var("DISCO_SIMD").map_or(true, |v| v != "off");
            set_wide_lanes(allowed);
            allowed
        }
    }
}
use crate::engine::discs::Kin;

/// A group of `N` f64 lanes with lane-wise IEEE arithmetic.
pub(crate) trait Lanes:
    Copy + Add<Output = Self> + Sub<Output = Self> + Mul<Output = Self> + Div<Output = Self> + Neg<Output = Self>
{
    const N: usize;
    /// Lane-wise comparison result.
    type Mask: Copy;
    fn splat(x: f64) -> Self;
    fn sqrt(self) -> Self;
    /// `a > b ? a : b` per lane.
    fn max_select(a: Self, b: Self) -> Self;
    /// `a < b ? a : b` per lane.
    fn min_select(a: Self, b: Self) -> Self;
    fn lt(a: Self, b: Self) -> Self::Mask;
    fn eq(a: Self, b: Self) -> Self::Mask;
    /// `v` where `m` holds, +0.0 elsewhere.
    fn keep(v: Self, m: Self::Mask) -> Self;
    /// Lanes from `N` consecutive values.
    fn load(v: &[f64]) -> Self;
    /// Store the lanes to `N` consecutive values.
    fn store(self, v: &mut [f64]);
    /// The kinematics of discs `idx[..N]` of the array at `kin`, one disc per lane.
    ///
    /// # Safety
    /// Every `kin + idx[l]`, l < N, is a disc of the array that no thread writes meanwhile.
    unsafe fn kin(kin: *const Kin, idx: &[usize]) -> KinLanes<Self>;
    /// Rows `idx[..N]` of a table of four-value rows, transposed: one row per lane, one
    /// column per result.
    ///
    /// # Safety
    /// Every `rows + idx[l]`, l < N, is a row of the table.
    unsafe fn rows4(rows: *const [f64; 4], idx: &[usize]) -> [Self; 4];
    /// The shifts `idx[..N]` of `shifts`, one per lane.
    fn shift(shifts: &[[f64; 2]; 16], idx: &[usize]) -> [Self; 2];
}

/// A disc's kinematics, one disc per lane.
#[derive(Clone, Copy)]
pub(crate) struct KinLanes<V> {
    pub x: V,
    pub y: V,
    pub vx: V,
    pub vy: V,
    pub w: V,
    pub r: V,
}

impl Lanes for f64 {
    const N: usize = 1;
    type Mask = bool;
    #[inline(always)]
    fn splat(x: f64) -> Self {
        x
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    #[inline(always)]
    fn max_select(a: Self, b: Self) -> Self {
        if a > b { a } else { b }
    }
    #[inline(always)]
    fn min_select(a: Self, b: Self) -> Self {
        if a < b { a } else { b }
    }
    #[inline(always)]
    fn lt(a: Self, b: Self) -> bool {
        a < b
    }
    #[inline(always)]
    fn eq(a: Self, b: Self) -> bool {
        a == b
    }
    #[inline(always)]
    fn keep(v: Self, m: bool) -> Self {
        f64::from_bits(v.to_bits() & (m as u64).wrapping_neg())
    }
    #[inline(always)]
    fn load(v: &[f64]) -> Self {
        v[0]
    }
    #[inline(always)]
    fn store(self, v: &mut [f64]) {
        v[0] = self;
    }
    #[inline(always)]
    unsafe fn kin(kin: *const Kin, idx: &[usize]) -> KinLanes<Self> {
        // SAFETY: the caller's contract.
        let k = unsafe { &*kin.add(idx[0]) };
        KinLanes { x: k.x, y: k.y, vx: k.vx, vy: k.vy, w: k.w, r: k.r }
    }
    #[inline(always)]
    unsafe fn rows4(rows: *const [f64; 4], idx: &[usize]) -> [Self; 4] {
        // SAFETY: the caller's contract.
        unsafe { *rows.add(idx[0]) }
    }
    #[inline(always)]
    fn shift(shifts: &[[f64; 2]; 16], idx: &[usize]) -> [Self; 2] {
        shifts[idx[0] & 15]
    }
}

#[cfg(target_arch = "x86_64")]
pub(crate) use avx::F64x4;

#[cfg(target_arch = "x86_64")]
mod avx {
    //! Four lanes in a 256-bit AVX register. Every function here is `inline(always)` and is
    //! only reached from code compiled with AVX enabled (`#[target_feature(enable = "avx")]`,
    //! after `is_x86_feature_detected!("avx")`), where the intrinsics inline into it.
    use std::arch::x86_64::*;
    use std::ops::{Add, Div, Mul, Neg, Sub};

    use super::{KinLanes, Lanes};
    use crate::engine::discs::Kin;

    #[derive(Clone, Copy)]
    pub(crate) struct F64x4(__m256d);

    macro_rules! binop {
        ($tr:ident, $f:ident, $intr:ident) => {
            impl $tr for F64x4 {
                type Output = F64x4;
                #[inline(always)]
                fn $f(self, o: F64x4) -> F64x4 {
                    // SAFETY: reached only where AVX is present (module docs).
                    F64x4(unsafe { $intr(self.0, o.0) })
                }
            }
        };
    }
    binop!(Add, add, _mm256_add_pd);
    binop!(Sub, sub, _mm256_sub_pd);
    binop!(Mul, mul, _mm256_mul_pd);
    binop!(Div, div, _mm256_div_pd);

    impl Neg for F64x4 {
        type Output = F64x4;
        #[inline(always)]
        fn neg(self) -> F64x4 {
            // SAFETY: as above. Negation flips the sign bit, as scalar negation does.
            F64x4(unsafe { _mm256_xor_pd(self.0, _mm256_set1_pd(-0.0)) })
        }
    }

    /// Two 128-bit halves (lo, hi) as one register.
    #[inline(always)]
    unsafe fn join(lo: __m128d, hi: __m128d) -> __m256d {
        unsafe { _mm256_insertf128_pd(_mm256_castpd128_pd256(lo), hi, 1) }
    }

    /// Four (a, b) pairs at p[0..4] as the lanes (a0 a1 a2 a3), (b0 b1 b2 b3).
    #[inline(always)]
    unsafe fn pairs(p: [*const f64; 4]) -> (__m256d, __m256d) {
        unsafe {
            let lo = join(_mm_loadu_pd(p[0]), _mm_loadu_pd(p[2]));
            let hi = join(_mm_loadu_pd(p[1]), _mm_loadu_pd(p[3]));
            (_mm256_unpacklo_pd(lo, hi), _mm256_unpackhi_pd(lo, hi))
        }
    }

    impl Lanes for F64x4 {
        const N: usize = 4;
        type Mask = __m256d;
        #[inline(always)]
        fn splat(x: f64) -> Self {
            F64x4(unsafe { _mm256_set1_pd(x) })
        }
        #[inline(always)]
        fn sqrt(self) -> Self {
            F64x4(unsafe { _mm256_sqrt_pd(self.0) })
        }
        #[inline(always)]
        fn max_select(a: Self, b: Self) -> Self {
            // MAXPD returns its second operand unless the first is greater: a > b ? a : b.
            F64x4(unsafe { _mm256_max_pd(a.0, b.0) })
        }
        #[inline(always)]
        fn min_select(a: Self, b: Self) -> Self {
            // MINPD: a < b ? a : b.
            F64x4(unsafe { _mm256_min_pd(a.0, b.0) })
        }
        #[inline(always)]
        fn lt(a: Self, b: Self) -> __m256d {
            unsafe { _mm256_cmp_pd::<_CMP_LT_OQ>(a.0, b.0) }
        }
        #[inline(always)]
        fn eq(a: Self, b: Self) -> __m256d {
            unsafe { _mm256_cmp_pd::<_CMP_EQ_OQ>(a.0, b.0) }
        }
        #[inline(always)]
        fn keep(v: Self, m: __m256d) -> Self {
            F64x4(unsafe { _mm256_and_pd(v.0, m) })
        }
        #[inline(always)]
        fn load(v: &[f64]) -> Self {
            assert!(v.len() >= 4);
            // SAFETY: four values in bounds (asserted).
            F64x4(unsafe { _mm256_loadu_pd(v.as_ptr()) })
        }
        #[inline(always)]
        fn store(self, v: &mut [f64]) {
            assert!(v.len() >= 4);
            // SAFETY: four values in bounds (asserted).
            unsafe { _mm256_storeu_pd(v.as_mut_ptr(), self.0) }
        }
        #[inline(always)]
        unsafe fn kin(kin: *const Kin, idx: &[usize]) -> KinLanes<Self> {
            // SAFETY: the caller's contract (discs of the array, not written meanwhile);
            // `Kin` is repr(C) [x, y, vx, vy, w, r], so each pointer reads two fields of one
            // disc.
            unsafe {
                let k = [0, 1, 2, 3].map(|l| kin.add(idx[l]) as *const f64);
                let at = |o: usize| k.map(|d| d.add(o));
                let (x, y) = pairs(at(0));
                let (vx, vy) = pairs(at(2));
                let (w, r) = pairs(at(4));
                KinLanes { x: F64x4(x), y: F64x4(y), vx: F64x4(vx), vy: F64x4(vy), w: F64x4(w), r: F64x4(r) }
            }
        }
        #[inline(always)]
        unsafe fn rows4(rows: *const [f64; 4], idx: &[usize]) -> [Self; 4] {
            // SAFETY: the caller's contract (rows of the table); each load reads one row.
            unsafe {
                let row = |k: usize| _mm256_loadu_pd(rows.add(idx[k]) as *const f64);
                let (r0, r1, r2, r3) = (row(0), row(1), row(2), row(3));
                // (a0 a1 c0 c1), (b0 b1 d0 d1) from rows 0, 1; likewise from rows 2, 3.
                let (t0, t1) = (_mm256_unpacklo_pd(r0, r1), _mm256_unpackhi_pd(r0, r1));
                let (t2, t3) = (_mm256_unpacklo_pd(r2, r3), _mm256_unpackhi_pd(r2, r3));
                [
                    F64x4(_mm256_permute2f128_pd::<0x20>(t0, t2)),
                    F64x4(_mm256_permute2f128_pd::<0x20>(t1, t3)),
                    F64x4(_mm256_permute2f128_pd::<0x31>(t0, t2)),
                    F64x4(_mm256_permute2f128_pd::<0x31>(t1, t3)),
                ]
            }
        }
        #[inline(always)]
        fn shift(shifts: &[[f64; 2]; 16], idx: &[usize]) -> [Self; 2] {
            let s = [&shifts[idx[0] & 15], &shifts[idx[1] & 15], &shifts[idx[2] & 15], &shifts[idx[3] & 15]];
            // SAFETY: each pointer reads one [f64; 2] in bounds.
            let (sx, sy) = unsafe { pairs(s.map(|v| v.as_ptr())) };
            [F64x4(sx), F64x4(sy)]
        }
    }
}
