//! Stability ranges: which values of each setting run, and why the others are refused.
//!
//! This module is the one owner of those ranges. Each function takes a setting (with what it
//! depends on) and returns `Err(Refusal)` with the reason when the value is outside its range;
//! campaign validation (`disco-runner`) calls them and turns a refusal into a `file:line:col`
//! error, and the engine calls the same functions where it accepts a value. The runtime rule
//! for a servo that cannot hold its target ([`ServoWatch`]) is here too.
//!
//! The limits come from the extremes matrix (`crates/runner/tests/support/extremes.rs`; the
//! table: `scripts/extremes.sh`), which runs every setting past its edge on prepared samples
//! of 50 discs sheared at constant σn (load path 1) and records where the results leave their
//! physical bounds; each reason quotes what was measured there.
//!
//! Conventions: a *rate* or a servo *gain* is strain per cycle (the campaign's unit; the
//! executor turns it into strain per unit time). Stresses are tension positive, so a
//! confining stress is negative. The thesis's material (kn·r = 3.75e10, ρ = 1, σn = −2.0e6)
//! has |σn|/kn·r = 5.3e-5.

use std::fmt;

/// A value outside its stability range, and why.
#[derive(Debug, Clone, PartialEq)]
pub struct Refusal {
    /// The setting, as campaigns name it.
    pub setting: &'static str,
    pub reason: String,
}

impl fmt::Display for Refusal {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.reason)
    }
}

impl std::error::Error for Refusal {}

type Checked = Result<(), Refusal>;

fn refuse(setting: &'static str, reason: String) -> Checked {
    Err(Refusal { setting, reason })
}

fn finite(setting: &'static str, x: f64) -> Checked {
    if x.is_finite() { Ok(()) } else { refuse(setting, format!("must be a finite number, found {x}")) }
}

/// Largest time-step fraction of the critical step (4.15) at which the apparatus holds its
/// stresses. Measured (50 discs, pure shear to εt = 1%): σn within 2–4% for 0.05–0.3, but
/// 37%, 70% and 83% off its target at 0.5, 0.7 and 0.9 — the responsive boundary discs
/// respond to last cycle's forces (see `control.rs`) and that lag grows with Δt; at 1 and
/// above a single contact diverges.
pub const MAX_TIME_STEP_FRACTION: f64 = 0.3;

/// Δt as a fraction of the critical step 2√(m/k) (4.15).
pub fn time_step_fraction(f: f64) -> Checked {
    finite("time_step_fraction", f)?;
    if f <= 0.0 {
        return refuse("time_step_fraction", format!("must be > 0, found {f}"));
    }
    if f >= 1.0 {
        return refuse(
            "time_step_fraction",
            format!("{f} is at or above the critical step 2√(m/k) (4.15), where the integration diverges; use 0.1–0.25"),
        );
    }
    if f > MAX_TIME_STEP_FRACTION {
        return refuse(
            "time_step_fraction",
            format!(
                "{f} is above {MAX_TIME_STEP_FRACTION}: the servo no longer holds its stress with responsive boundary discs \
                 (measured σn 37% off its target at 0.5, 83% at 0.9; within 4% up to 0.3); use 0.1–0.25"
            ),
        );
    }
    Ok(())
}

/// Global damping α (4.10) as a fraction `d` of 2/Δt_crit, at time-step fraction `f`, times
/// `boost` (the relaxation's multiplier; 1 outside relaxation). The update (4.14) multiplies
/// the velocity by (1 − αΔt/2)/(1 + αΔt/2) each cycle, and αΔt/2 = d·f·boost: at 1 or more
/// that factor is ≤ 0, so every velocity stops or reverses in one step — not damping but
/// noise. Measured (50 discs, pure shear to εt = 3%, f = 0.2): d from 0 to 4.9 held σn within
/// 2–10%, but φ_max rose from 10° (d = 0.03, the loading's) through 23° (1) to 27° (3–4.9),
/// and past the limit to 27.5° (6) and 38° (20): heavy damping, not friction, then sets the
/// strength.
pub fn global_damping(d: f64, f: f64, boost: f64) -> Checked {
    finite("damping", d)?;
    if d < 0.0 {
        return refuse("damping", format!("must be ≥ 0, found {d}"));
    }
    let a = d * f * boost;
    if a >= 1.0 {
        let what = if boost > 1.0 { format!(" (×{boost} while relaxing)") } else { String::new() };
        return refuse(
            "damping",
            format!(
                "{d}{what} at time-step fraction {f} gives αΔt/2 = {a:.3} ≥ 1: the update (4.14) would stop or reverse every \
                 velocity each cycle; use d < {:.3} (the loading uses 0.03)",
                1.0 / (f * boost)
            ),
        );
    }
    Ok(())
}

/// Largest viscous global damping (as a fraction of 2/Δt_crit) at which a test still measures
/// the discs rather than the damping. Measured (issue 9, 1000 discs, pure shear at μ = 0.5,
/// `crates/dem/examples/knobs.rs`, docs/numerics.md): α = 0.1 already puts 0.46 (absolute) or
/// 0.42 (relative to the mean strain field) of |σn| into the damping body force, and
/// relative damping at 0.3 raises φ_max to 36° (19° undamped); the study's α = 0.03 raised φ
/// over εt = 20–30% by 3.9 ± 0.6° against no damping.
pub const MAX_VISCOUS_DAMPING: f64 = 0.3;

/// Viscous global damping `d` (fraction of 2/Δt_crit, either viscous form) as a loading
/// setting: [`global_damping`] (the update's stability) and at most [`MAX_VISCOUS_DAMPING`].
pub fn loading_damping(d: f64, f: f64) -> Checked {
    global_damping(d, f, 1.0)?;
    if d > MAX_VISCOUS_DAMPING {
        return refuse(
            "alpha",
            format!(
                "{d} is above {MAX_VISCOUS_DAMPING}: the damping body force, not the contacts, then carries the stress \
                 (measured: α = 0.1 carries 0.46 of |σn|, 0.3 raises φ_max from 19° to 36°); use ≤ 0.003 to measure the \
                 discs (docs/numerics.md)"
            ),
        );
    }
    Ok(())
}

/// Largest local (PFC) damping coefficient α_l. Measured (issue 9, 1000 discs): α_l = 0.9
/// carries 0.57 of |σn| as a body force; at 1 or more the damping force would reverse the
/// out-of-balance force instead of reducing it.
pub const MAX_LOCAL_DAMPING: f64 = 0.9;

/// Local damping α_l (dimensionless, PFC's).
pub fn local_damping(a: f64) -> Checked {
    finite("alpha", a)?;
    if !(0.0..=MAX_LOCAL_DAMPING).contains(&a) {
        return refuse(
            "alpha",
            format!(
                "local damping {a} is outside [0, {MAX_LOCAL_DAMPING}]: at 0.9 it carries 0.57 of |σn| as a body force \
                 (measured), and at 1 or more it would reverse the out-of-balance force"
            ),
        );
    }
    Ok(())
}

/// Largest inertial number I = ε̇t d̄ √(ρ/|σn|) of a stage's prescribed rate. Measured
/// (issue 9, 1000 discs, pure shear): at I = 1.8e-2 the servo no longer holds σn (31% off), at
/// 8.8e-3 within 4.4%. Quasi-static shear needs I ≲ 1e-3 (GDR MiDi 2004); the thesis's rate
/// gives 1.1e-3, and φ and γ still change with the rate below it (docs/numerics.md).
pub const MAX_INERTIAL_NUMBER: f64 = 1.0e-2;

/// The inertial number `i` of a stage's loading rate.
pub fn inertial_number(i: f64) -> Checked {
    if i > MAX_INERTIAL_NUMBER {
        return refuse(
            "strain_rate",
            format!(
                "the loading rate gives inertial number I = {i:.2e}, above {MAX_INERTIAL_NUMBER:.0e}: the servo no longer \
                 holds σn (measured 31% off at I = 1.8e-2, within 4.4% at 8.8e-3); quasi-static shear needs I ≲ 1e-3 — \
                 lower the strain rate or rate_factor"
            ),
        );
    }
    Ok(())
}

/// The largest contact damping ratio ζ = β/Δt_crit at time-step fraction `f`: half the
/// stability limit of one sticking contact. ζ is the dashpot cn = β kn (4.7) of a contact of
/// two critical discs over its critical damping (ω = 2/Δt_crit). The dashpot is explicit (it
/// uses v(N−½)), and a central-difference oscillator with an explicit dashpot is stable while
/// (ωΔt)² + 4ζ(ωΔt) < 4. For the normal spring ωΔt = 2f, a limit of (1 − f²)/(2f) (2.4 at
/// f = 0.2); but a sticking contact's shear spring also turns both discs (I = m r²/2), which
/// makes its frequency and its damping ratio √3 times the normal one's (ks = kn): stable while
/// ζ < (1 − 3f²)/(6f), 0.73 at f = 0.2, 0.54 at 0.25, 1.6 at 0.1. Discs with several contacts
/// reach higher frequencies, hence the half. Found by the energy proptest
/// (`tests/invariants.rs`: six overlapping discs, μ = 0.93, ζ = 0.98, energy up 56% in 7
/// cycles); in the extremes matrix (μ = 0.5, sliding contacts have no shear dashpot) ζ = 1.19
/// still ran, 2.4 lost σn, 3.6 stopped dynamic, 12 diverged.
pub fn max_contact_damping_ratio(f: f64) -> f64 {
    0.5 * (1.0 - 3.0 * f * f) / (6.0 * f)
}

/// Contact damping β (time units, cn = β kn (4.7)) on discs whose critical step is `dt_crit`,
/// at time-step fraction `f`.
pub fn contact_damping(beta: f64, dt_crit: f64, f: f64) -> Checked {
    finite("beta", beta)?;
    if beta < 0.0 {
        return refuse("beta", format!("must be ≥ 0, found {beta}"));
    }
    let zeta = beta / dt_crit;
    let max = max_contact_damping_ratio(f);
    if zeta > max {
        return refuse(
            "beta",
            format!(
                "β = {beta:e} is {zeta:.3e} × critical contact damping (ζ = β/Δt_crit, Δt_crit = {dt_crit:.3e}): above \
                 ζ = {max:.3} at the time-step fraction {f} the explicit dashpot of a sticking contact feeds energy into \
                 the packing instead of removing it (half the single contact's limit (1 − 3f²)/(6f); measured: energy up \
                 56% at ζ = 0.98, the servo lost σn at 2.4, divergence at 12); use β ≤ {:.3e} (ζ = 0.1 is β = {:.3e})",
                max * dt_crit,
                0.1 * dt_crit
            ),
        );
    }
    Ok(())
}

/// The range of the servo gain, as g·kn·r/|σ| (g in strain per cycle): the suggested gain
/// (`apparatus::stage::suggested_gain`) is 0.05. Measured (50 discs, pure shear at 5e-7 per cycle):
/// 0.0019 left σn 87% off its target and 0.019 14% off; 0.056–0.19 held it within 5%; 0.56
/// and 1.9 overshot until the sample went dynamic; 19 broke the contact network (γ = 0.35);
/// 0.5 per cycle (9400) overlapped discs by 12% at once.
pub const SERVO_GAIN_RANGE: (f64, f64) = (0.025, 0.25);

/// A servo gain `g` (strain per cycle at 100% stress error) holding stresses of magnitude
/// `sigma` on discs of stiffness `kn_r`.
pub fn servo_gain(g: f64, sigma: f64, kn_r: f64) -> Checked {
    finite("gain", g)?;
    if g <= 0.0 {
        return refuse("gain", format!("must be > 0, found {g}"));
    }
    let s = g * kn_r / sigma.abs();
    let (lo, hi) = SERVO_GAIN_RANGE;
    let unit = sigma.abs() / kn_r;
    if s < lo || s > hi {
        let why = if s < lo {
            "too weak to hold the stress (measured: 0.019 left σn 14% off its target)"
        } else {
            "it overshoots until the sample goes dynamic (measured at 0.56; 0.5 per cycle overlaps discs at once)"
        };
        return refuse(
            "gain",
            format!(
                "gain {g:e} per cycle is {s:.3} × |σn|/kn·r = {unit:.3e}: {why}; use {:.2e}–{:.2e} per cycle \
                 (the default, 0.05 × |σn|/kn·r, is {:.2e})",
                lo * unit,
                hi * unit,
                0.05 * unit
            ),
        );
    }
    Ok(())
}

/// Largest prescribed strain rate relative to the servo's gain (both per cycle) in a stage
/// that holds stresses: the servo's largest correction per cycle is its gain, so it cannot
/// hold σ against a shear that dilates the sample faster, and after a slip event it
/// recovers the lost stress more slowly the closer the rate is to its gain. Measured (50
/// discs, μ = 0.5, pure shear to εt = 3%, campaign seeds 1–5, 2026-12-15, engine of issue 12;
/// `scripts/extremes.sh --only TEXT --seed S`): at σn = −2e6 (default gain 2.67e-6),
/// rate/gain 0.375 and 0.75 held σn within 2.2–5.2% every seed, 1.125 within 1.5–6.3%, 1.5
/// 8.0–17.5% (2 of 5 beyond 10%), 1.875 10.9–25% (all 5); at σn = −2e5 (the slip events of a
/// sample this soft are larger) rate/gain 0.5 held 2.5–5.5%, 0.75 4.1–7.8%, 0.94–1.0
/// 4.8–10.1%, 1.875 8.8–18.7%; 7.5 left it 93% off, 37 960% off.
pub const MAX_RATE_OVER_GAIN: f64 = 0.75;

/// Largest prescribed strain rate per cycle in any stage: at 1e-2 the boundary of a 50-disc
/// sample moves about a twentieth of a radius per cycle and discs overlap beyond the limit
/// within a few cycles (measured); the thesis sheared at 5e-7.
pub const MAX_RATE: f64 = 1e-3;

/// A stage's largest prescribed strain-rate component `rate` (per cycle), and the gain of its
/// servo (per cycle) if it holds stresses.
pub fn loading_rate(rate: f64, servo_gain: Option<f64>) -> Checked {
    finite("strain_rate", rate)?;
    let r = rate.abs();
    if r > MAX_RATE {
        return refuse(
            "strain_rate",
            format!("{rate:e} per cycle is above {MAX_RATE:e}: the boundary moves so far each cycle that discs overlap at once (measured at 1e-2); the thesis sheared at 5e-7"),
        );
    }
    if let Some(g) = servo_gain
        && r > MAX_RATE_OVER_GAIN * g
    {
        return refuse(
            "strain_rate",
            format!(
                "{rate:e} per cycle is {:.1} × the servo's gain {g:.3e} per cycle: the servo corrects at most its gain per cycle, \
                 so it cannot hold the stress against this rate (at most {MAX_RATE_OVER_GAIN} ×; measured: 1.5 × and 1.9 × \
                 left σn up to 17% and 25% off its target); use a rate ≤ {:.2e}, a larger `gain`, or a `cycles_scale` at least {:.2} × the present one (it divides every \
                 rate; the default gain falls as |σn|/kn·r, so stiffer discs need more than √(kn·r/3.75e10))",
                r / g,
                MAX_RATE_OVER_GAIN * g,
                r / (MAX_RATE_OVER_GAIN * g)
            ),
        );
    }
    Ok(())
}

/// Largest |σn|/kn·r: the contacts overlap by about 4|σn|/kn·r of a radius. Measured (50
/// discs): at 5.3e-3 (2% overlaps) the constant-rate compaction never reached its stress;
/// 1.6e-3 compacted. (How far the responsive boundary then shears the sample is
/// [`boundary_response`]'s rule.)
pub const MAX_STRESS_OVER_STIFFNESS: f64 = 2.0e-3;

/// Smallest |σn|/kn·r × √(kn·r/ρ / 3.75e10) (the second factor at least 1) at which a sample
/// compacts: the compaction's servo closes the gaps between discs at a strain per cycle ∝
/// |σn|/kn·r, over cycle budgets that grow as √(kn·r/ρ) (`prep::sample::stiffness_scale`).
/// Measured (50 discs): 5.3e-6 compacted both as σn = −2e5 on the thesis's discs and as
/// σn = −2e6 on kn·r = 3.75e12 — but not for every sample: at σn = −2e5, campaign seed 2 of
/// 1–5 (and kn·r = 3.75e12, seed 2) stopped in preparation, 6% (16%) off after four
/// re-compactions, with an error that says so; 1.7e-6 (kn·r = 3.75e13) ended 15% off its stress, 1.6e-6
/// (σn = −6e4) 98% off, 5.3e-7 (σn = −2e4) carried no stress at all (gas-like).
pub const MIN_COMPACTION_STRESS: f64 = 3.0e-6;

/// Confining stress `sigma_n` (tension positive, so < 0) on discs of stiffness `kn_r` and
/// density `density`.
pub fn confining_stress(sigma_n: f64, kn_r: f64, density: f64) -> Checked {
    finite("sigma_n", sigma_n)?;
    if sigma_n >= 0.0 {
        return refuse("sigma_n", format!("must be < 0 (compression, tension-positive convention), found {sigma_n}"));
    }
    let r = sigma_n.abs() / kn_r;
    let hi = MAX_STRESS_OVER_STIFFNESS;
    if r > hi {
        return refuse(
            "sigma_n",
            format!(
                "|σn|/kn·r = {r:.2e} is above {hi:e}: contacts would overlap by about {:.1}% of a radius and the compaction \
                 does not reach its stress (measured at 5.3e-3); use |σn| ≤ {:.2e} for kn·r = {kn_r:e}, or stiffer discs",
                400.0 * r,
                hi * kn_r
            ),
        );
    }
    let scale = ((kn_r / density) / 3.75e10).sqrt().max(1.0);
    let q = r * scale;
    if q < MIN_COMPACTION_STRESS {
        return refuse(
            "sigma_n",
            format!(
                "|σn|/kn·r × √(kn·r/ρ / 3.75e10) = {q:.2e} is below {MIN_COMPACTION_STRESS:e}: the sample would not compact \
                 (its servo closes the gaps at a strain per cycle ∝ |σn|/kn·r; measured: 1.7e-6 ended 15% off its stress, \
                 5.3e-7 carried no stress at all); use |σn| ≥ {:.2e} for kn·r = {kn_r:e}",
                MIN_COMPACTION_STRESS / scale * kn_r
            ),
        );
    }
    Ok(())
}

/// Largest boundary response q = (|σn|/kn·r) · 4f² / |ε̇| / √N of a stage that prescribes the
/// strain rate ε̇ (per cycle, at time-step fraction f) on N discs while it holds σn. DISC's
/// responsive boundary discs respond to their own contact forces each cycle, yielding by
/// about F Δt²/m ≈ 4f² δ (δ ≈ 4|σn|/kn·r of a radius, the overlap) while the rate moves them
/// by ε̇ R (R ∝ √N radii): when the yield outruns the imposed motion, the boundary absorbs
/// the shear instead of passing it to the sample. Measured (pure shear, μ = 0.5; the thesis's
/// settings give q = 2.4 at 50 discs, 0.85 at 400): q = 4.2 (50 discs) left σn 12% off,
/// 4.8 gave φ_max = 10° against 17°, 7.2 gave 3.2°, 7.6 reached εt = 0.7% in 20 million
/// cycles; at 400 discs q = 2.6–3.4 sheared normally (φ_max 21–25°).
///
/// The same mechanism makes φ_max depend on the rate below this limit — at 400 discs,
/// ε̇12 = 2e-6, 5e-7, 2.5e-7, 1.25e-7 per cycle gave φ_max(εt ≤ 3%) = 31.4°, 27.9°, 24.8°,
/// 21.4° (q = 0.2–3.4): there is no quasi-static plateau in that range. Not a refusal: a
/// result to report with its rate. (Those runs were open loop and read with the strain gauge
/// that drifted compressive; with strain tracking, `Control::track_cycles`, the sample is
/// strained at the prescribed rate whatever the boundary absorbs, up to 5 × the rate, and this
/// limit is conservative. docs/numerics.md has the measurements.)
pub const MAX_BOUNDARY_RESPONSE: f64 = 4.0;

/// The boundary response of a loading stage (see [`MAX_BOUNDARY_RESPONSE`]): σn on discs of
/// stiffness `kn_r`, time-step fraction `f`, largest prescribed rate `rate` per cycle, `n`
/// discs.
pub fn boundary_response(sigma_n: f64, kn_r: f64, f: f64, rate: f64, n: usize) -> Checked {
    if rate == 0.0 || n == 0 {
        return Ok(());
    }
    let q = (sigma_n.abs() / kn_r) * 4.0 * f * f / rate.abs() / (n as f64).sqrt();
    if q > MAX_BOUNDARY_RESPONSE {
        let fastest = (sigma_n.abs() / kn_r) * 4.0 * f * f / MAX_BOUNDARY_RESPONSE / (n as f64).sqrt();
        return refuse(
            "strain_rate",
            format!(
                "the responsive boundary would absorb this shear: its discs yield by about {q:.1} × what the rate {rate:e} per \
                 cycle moves them (q = (|σn|/kn·r)·4f²/ε̇/√N, at most {MAX_BOUNDARY_RESPONSE}; measured with 50 discs: q = 4.8 \
                 gave φ_max = 10° against 17°, 7.6 barely strained the sample); use a rate ≥ {fastest:.2e} per cycle at this \
                 step, more discs, or a smaller |σn|/kn·r"
            ),
        );
    }
    Ok(())
}

/// K0 = σ22/σ11 of a prepared sample the compaction reaches. Measured (50 discs): 0.5 and
/// 1.5 prepared; 0.2, 2 and 5 did not hold their stress when the boundary was frozen
/// (111%, 9% and 131% off after four re-compactions); 400 discs prepared at 2.
pub const K0_RANGE: (f64, f64) = (0.5, 2.0);

/// K0 of the prepared sample.
pub fn k0(k0: f64) -> Checked {
    finite("k0", k0)?;
    let (lo, hi) = K0_RANGE;
    if !(lo..=hi).contains(&k0) {
        return refuse(
            "k0",
            format!(
                "{k0} is outside {lo}–{hi}: the compaction cannot hold a sample that far from isotropic once the boundary \
                 is frozen (measured at 50 discs: K0 = 0.2 and 5 ended 111% and 131% off)"
            ),
        );
    }
    Ok(())
}

/// Interparticle friction μ (no upper limit: μ = 10 ran within bounds).
pub fn friction(mu: f64) -> Checked {
    finite("mu", mu)?;
    if mu < 0.0 {
        return refuse("mu", format!("must be ≥ 0, found {mu}"));
    }
    Ok(())
}

/// Fewest discs of a sample: with fewer, nearly every disc is a boundary disc and the
/// compaction does not settle (measured: 10 discs ended 36% off their stress; 20 and 50 ran).
pub const MIN_DISCS: usize = 20;
/// Most discs of a sample: memory (see [`memory_estimate`]) and time — 1e5 discs cycle at
/// 6.6 ms per cycle on one core, and a preparation runs hundreds of thousands of cycles.
pub const MAX_DISCS: usize = 1_000_000;

/// Bytes a sample of `n` discs needs while it is prepared and run: per disc 128 bytes of
/// state (kinematics, rotation, type, motion, force, integration factors), per neighbour
/// pair (about 3 per disc) 100 bytes (key, image, spring, force, constants), the placement
/// grid and the convex hull's order; times 2 for the copy a checkpoint serialises.
pub fn memory_estimate(n: usize) -> u64 {
    let per_disc = 128 + 3 * 100 + 64;
    2 * (n as u64) * per_disc
}

/// Number of discs of a sample.
pub fn disc_count(n: usize) -> Checked {
    if n < MIN_DISCS {
        return refuse(
            "discs",
            format!("a sample needs at least {MIN_DISCS} discs, found {n}: with fewer nearly every disc is on the boundary and the compaction does not settle (measured: 10 discs ended 36% off their stress)"),
        );
    }
    if n > MAX_DISCS {
        return refuse(
            "discs",
            format!(
                "{n} discs is above {MAX_DISCS}: it needs about {:.1} GB and, at the measured 1.5e7 disc-cycles per second, \
                 {:.0} hours per million cycles",
                memory_estimate(n) as f64 / 1e9,
                n as f64 * 1e6 / 1.5e7 / 3600.0
            ),
        );
    }
    Ok(())
}

/// Largest kn·r/ρ relative to the thesis's material: every stage of a stiffer material
/// needs √(ratio) times more cycles (the critical step (4.15) shrinks as 1/√k); at 1e4 that
/// is 100 times the thesis's (measured: 1000 × took 38 million cycles to prepare 50 discs).
pub const MAX_STIFFNESS_RATIO: f64 = 1e4;

/// Contact stiffness kn·r and density ρ.
pub fn stiffness(kn_r: f64, density: f64) -> Checked {
    finite("kn_r", kn_r)?;
    finite("density", density)?;
    if kn_r <= 0.0 {
        return refuse("kn_r", format!("must be > 0, found {kn_r}"));
    }
    if density <= 0.0 {
        return refuse("density", format!("must be > 0, found {density}"));
    }
    let ratio = (kn_r / density) / 3.75e10;
    if ratio > MAX_STIFFNESS_RATIO {
        return refuse(
            "kn_r",
            format!(
                "kn·r/ρ = {:.3e} is {ratio:.2e} × the thesis's 3.75e10: every stage would need {:.2e} × the cycles (the \
                 critical step (4.15) shrinks as 1/√k); the limit is {MAX_STIFFNESS_RATIO:e} × the thesis's, which needs 100 × its cycles",
                kn_r / density,
                ratio.sqrt()
            ),
        );
    }
    Ok(())
}

/// Largest ratio of the largest to the smallest radius: the neighbour grid's cells are sized
/// for the largest disc, so each holds about ratio² small ones, and the smallest sets Δt
/// (∝ r^1.5): at 20, 400 small discs share a cell.
pub const MAX_RADIUS_RATIO: f64 = 20.0;

/// The radii of a size distribution.
pub fn radius_ratio(r_min: f64, r_max: f64) -> Checked {
    let ratio = r_max / r_min;
    if ratio.is_nan() || ratio > MAX_RADIUS_RATIO {
        return refuse(
            "radii",
            format!(
                "the largest radius is {ratio:.1} × the smallest, above {MAX_RADIUS_RATIO}: each neighbour cell (sized for the \
                 largest disc) would hold about {:.0} small discs and the smallest sets the time step",
                ratio * ratio
            ),
        );
    }
    Ok(())
}

/// Fewest loaded contacts per (non-boundary) disc, γ, at an extract of a loading stage: below
/// it most discs carry no load and the sample is no longer a packing (a rigid frictional disc
/// packing has γ ≥ 3; the prepared samples have 2.5–4 by DISC's count, and sheared ones kept
/// 2.0–3.6 in the extremes matrix; an overshooting servo left 0.35).
pub const MIN_COORDINATION: f64 = 1.0;

/// "Servo unable to hold its target", judged at the apparatus's control updates of a stage
/// that holds stresses while it prescribes a strain rate (shear at constant σn, biaxial
/// compression at constant σ11): the largest relative error of its servo components (against
/// their final targets, ramps done) above [`ServoWatch::LOST`] for `span` cycles in a row, or
/// still above it when the stage ends, means the servo has lost the stress — the stage's rate
/// outruns it, it oscillates, or the contact network is gone — and the test stops with an
/// error instead of recording stresses that are not the ones asked for.
///
/// A stage driven by its servo alone (a compaction, an unload) approaches its target from
/// afar, which is not a failure; it ends by its own condition or cycle limit ([`ServoWatch`]
/// then starts as *not captured* and judges only after the error first falls within
/// [`ServoWatch::CAPTURE`] — the sample preparation's stages are not watched at all: they
/// have their own convergence checks and re-compactions).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ServoWatch {
    watched: bool,
    captured: bool,
    /// First cycle of the current run of updates above [`ServoWatch::LOST`].
    off_since: Option<u64>,
}

impl ServoWatch {
    /// Within 5% of the target: captured.
    pub const CAPTURE: f64 = 0.05;
    /// Beyond 25% of the target (measured while shearing 20–50 discs within bounds: the
    /// error stays under 11% once captured).
    pub const LOST: f64 = 0.25;

    /// A watch for a servo that first approaches its target.
    pub fn new() -> Self {
        ServoWatch { watched: true, captured: false, off_since: None }
    }

    /// A watch for a servo that holds its target from the start.
    pub fn holding() -> Self {
        ServoWatch { watched: true, captured: true, off_since: None }
    }

    /// Whether this stage is watched (it loads while it holds stresses).
    pub fn watched(&self) -> bool {
        self.watched
    }

    /// The first cycle of the current excursion beyond [`ServoWatch::LOST`], if the servo is
    /// off its target now.
    pub fn off_since(&self) -> Option<u64> {
        self.off_since
    }

    /// The servo's largest relative error `error` at `cycle`; `Some(first cycle)` of the run
    /// above [`ServoWatch::LOST`] once it has lasted `span` cycles.
    pub fn observe(&mut self, error: f64, cycle: u64, span: u64) -> Option<u64> {
        if !self.watched {
            return None;
        }
        if !self.captured {
            self.captured = error <= Self::CAPTURE;
            return None;
        }
        if error.is_nan() || error > Self::LOST {
            let since = *self.off_since.get_or_insert(cycle);
            return (cycle - since >= span).then_some(since);
        }
        self.off_since = None;
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_thesis_settings_are_inside_every_range() {
        assert!(time_step_fraction(0.2).is_ok() && time_step_fraction(0.25).is_ok() && time_step_fraction(0.1).is_ok());
        // ζ = 0.1 is accepted at every fidelity's step.
        assert!([0.1, 0.2, 0.25].iter().all(|&f| contact_damping(0.1 * 6.5e-6, 6.5e-6, f).is_ok()));
        assert!((max_contact_damping_ratio(0.2) - 0.3667).abs() < 1e-4);
        assert!(global_damping(0.03, 0.25, 10.0).is_ok());
        assert!(servo_gain(0.05 * 2e6 / 3.75e10, -2e6, 3.75e10).is_ok());
        assert!(loading_rate(5e-7, Some(0.05 * 2e6 / 3.75e10)).is_ok());
        assert!(confining_stress(-2e6, 3.75e10, 1.0).is_ok() && confining_stress(-2e6, 3.75e12, 1.0).is_ok());
        assert!(k0(1.0).is_ok() && k0(1.5).is_ok());
        assert!(disc_count(1000).is_ok() && stiffness(3.75e10, 1.0).is_ok() && stiffness(3.75e11, 1.0).is_ok());
    }

    #[test]
    fn refusals_say_why() {
        // The runner README once suggested these: both unstable at the standard step.
        let e = contact_damping(0.05, 2.05e-5, 0.2).unwrap_err();
        assert!(e.reason.contains("critical contact damping"), "{e}");
        let e = servo_gain(0.5, -2e6, 3.75e10).unwrap_err();
        assert!(e.reason.contains("overshoots"), "{e}");
        assert!(time_step_fraction(1.0).unwrap_err().reason.contains("critical step"));
        assert!(global_damping(6.0, 0.2, 1.0).unwrap_err().reason.contains("reverse"));
        assert!(loading_rate(1e-5, Some(2.7e-6)).unwrap_err().reason.contains("cannot hold"));
        assert!(confining_stress(-2e8, 3.75e10, 1.0).unwrap_err().reason.contains("overlap"));
        assert!(boundary_response(-2e6, 3.75e10, 0.2, 5e-7, 50).is_ok() && boundary_response(-2e6, 3.75e10, 0.2, 5e-7, 400).is_ok());
        assert!(boundary_response(-6e6, 3.75e10, 0.2, 5e-7, 50).unwrap_err().reason.contains("absorb"));
        assert!(confining_stress(-2e4, 3.75e10, 1.0).unwrap_err().reason.contains("compact"));
        assert!(confining_stress(-2e6, 3.75e13, 1.0).is_err());
        assert!(disc_count(3).is_err() && disc_count(10_000_000).unwrap_err().reason.contains("GB"));
        assert!(stiffness(1e300, 1.0).is_err() && stiffness(f64::INFINITY, 1.0).is_err());
        assert!(friction(f64::NAN).is_err() && k0(f64::INFINITY).is_err());
    }

    #[test]
    fn a_servo_is_lost_only_after_capture_and_a_sustained_excursion() {
        let mut w = ServoWatch::new();
        // Approaching from afar: not judged.
        assert_eq!(w.observe(0.7, 10, 100), None);
        assert_eq!(w.observe(0.04, 20, 100), None);
        // A short excursion is forgiven.
        assert_eq!(w.observe(0.5, 30, 100), None);
        assert_eq!(w.observe(0.1, 40, 100), None);
        // A sustained one is not.
        assert_eq!(w.observe(0.5, 50, 100), None);
        assert_eq!(w.observe(0.6, 149, 100), None);
        assert_eq!(w.observe(f64::NAN, 150, 100), Some(50));
        // Holding from the start: judged at once.
        let mut h = ServoWatch::holding();
        assert_eq!(h.observe(0.4, 0, 10), None);
        assert_eq!(h.observe(0.4, 10, 10), Some(0));
    }
}
