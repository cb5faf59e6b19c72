//! One boundary-control model (docs/method.md §3) and the apparatus that applies it.
//!
//! Every cycle each boundary disc at x gets the velocity v_i = ε̇_ij (x_j − x_c,j)   (4.20)
//! about the polygon centroid x_c, where the applied strain rate is
//!
//! ```text
//! ε̇ = ε̇^b (prescribed) + Σ servo terms (see [`crate::apparatus::servo`]),
//! ```
//!
//! a servo term being dropped for any entry where it opposes a non-zero prescribed rate and is
//! larger, so a servo never swamps the prescribed strain rate. With
//! [`BoundaryMotion::Responsive`] a boundary disc then responds to its own contact forces for
//! that one step (the same update (4.14) as every disc; DISC's behaviour); with
//! [`BoundaryMotion::Prescribed`] the velocity is imposed outright (pure strain control).
//!
//! Rates are strain per unit time (1/time), so a stiffer material with its smaller Δt (4.15)
//! takes proportionally more cycles for the same strain, as in the thesis. Index order:
//! v_i = ε̇_ij x_j, so ε̇12 = ∂v1/∂x2. Stresses are tension positive.
//!
//! DISC's modes as configurations of [`Control`]:
//! - Mode 1 (constant boundary strain rate): `rate` only, no servos (e.g. ε̇11 = ε̇22 < 0).
//! - Mode 2 (σ11 constant, ε̇22 prescribed): servo S11 held, `rate[1][1]` prescribed.
//! - Mode 3 (hydrostatic servo): servo `Mean` only.
//! - Mode 4 (prescribed rate + servo on the diagonal stresses): servos S11 and S22 (targets
//!   σ22/σ11 = K0 for anisotropic compaction), plus any `rate`; shear at constant normal
//!   stress is servo `Mean` + prescribed ε̇12 = ε̇21.
//! - Modes 6 and 7 (σ22 constant, servo on all components: rotating principal stresses):
//!   servos S22 held, S11 and S12 ramped to their targets.

use serde::{Deserialize, Serialize};

use crate::apparatus::measure::{StrainGauge, Tensor, contact_stress};
use crate::apparatus::boundary::Boundary;
use crate::engine::discs::Motion;
use crate::engine::health::DemError;
use crate::apparatus::servo::{Servo, servo_rate};

use crate::engine::world::World;

/// How boundary discs move under the applied strain rate. No default: production uses
/// `Responsive`; `Prescribed` is for kinematic checks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum BoundaryMotion {
    /// Velocity from (4.20), then respond to own forces for one step (DISC).
    Responsive,
    /// Velocity from (4.20) imposed outright (forces do not move boundary discs): pure strain
    /// control, exact for kinematic checks and quasi-static (out-of-balance ratio ~1e-3 under
    /// shear), but only for small strains. Measured (400 discs, μ = 0.5, pure shear at
    /// ε̇t Δt = 5e-7): neighbouring boundary discs cannot yield to each other, their overlap
    /// grows with the compressive strain and the run stops with an overlap error at
    /// εt ≈ 8.5%; before that the rigidly driven rim raises sin φ to 0.6–0.74, against
    /// 0.35–0.40 with [`BoundaryMotion::Responsive`]. Use Responsive for tests to 10–20%.
    Prescribed,
}

/// A boundary-control setting.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Control {
    /// Prescribed strain rate ε̇^b (1/time), v_i = ε̇_ij x_j.
    pub rate: Tensor,
    /// Servo-controlled components.
    pub servos: Vec<Servo>,
    /// Servo gain g (1/time): the largest servo strain rate, reached at 100% stress error.
    pub gain: f64,
    /// Integral time of the servo in cycles (0: proportional only, the formula of docs/method.md §3, cf. (4.21)).
    /// With responsive boundary discs a proportional servo holds its stress with a steady
    /// error (each boundary disc yields by F Δt²/m per cycle, which the servo must undo), so
    /// the stage helpers add integral action: ε̇ = g (e + (1/T) Σ e Δn), clipped to ±g.
    #[serde(default)]
    pub integral_cycles: u64,
    /// Strain tracking time T in cycles (0: off, DISC's open loop). DISC's responsive boundary
    /// discs yield to their own contact forces by F Δt²/m every cycle, so the sample strains
    /// more slowly than the prescribed rate by an amount that depends on Δt, the rate and the
    /// load path (measured with the corrected strain gauge, 1000 discs to εt = 10% at a quarter
    /// of the thesis's rate, Δt = 0.2: 63% of the prescribed rate in pure shear, 11% in
    /// biaxial compression). With tracking, every prescribed entry of ε̇ gets the correction
    /// (ε̇^b t − ε)/T, where ε is the strain (4.17) measured since the stage began, clipped
    /// to ±[`MAX_TRACKING`] × |ε̇^b|: the sample's measured strain follows the prescribed path
    /// with a lag of about (absorbed rate) × T, and "strain rate" means the rate the sample
    /// is strained at. Servo-controlled entries are not tracked.
    #[serde(default)]
    pub track_cycles: u64,
    pub motion: BoundaryMotion,
    /// Interior discs follow the applied strain rate too (homothetic compaction): each cycle
    /// they move by ε̇(x − x_c)Δt on top of their dynamics. Not DISC's apparatus, where only
    /// the boundary moves; sample preparation uses it in its frictionless stages because
    /// boundary-driven compaction of a few thousand discs leaves a loose core (measured at
    /// 4000 discs: σn within 0.3 R at 19% of the sample's; `examples/boundary_layer.rs`).
    /// Meant for frictionless stages: the shear increments of the contact law (4.5) come from
    /// velocities, so they do not see the affine part of the motion.
    #[serde(default)]
    pub affine: bool,
}

impl Control {
    /// Check the setting for values that make no sense.
    pub fn validate(&self) -> Result<(), DemError> {
        let bad = |m: String| Err(DemError::InvalidSetting(m));
        if self.rate.iter().flatten().any(|x| !x.is_finite()) {
            return bad("strain rate must be finite".into());
        }
        if !self.servos.is_empty() && (self.gain.is_nan() || self.gain <= 0.0 || self.gain.is_infinite()) {
            return bad(format!("servo gain must be > 0, got {}", self.gain));
        }
        for (k, s) in self.servos.iter().enumerate() {
            if !s.target.is_finite() || s.start.is_some_and(|x| !x.is_finite()) {
                return bad(format!("servo {k}: target must be finite"));
            }
            if self.servos[..k].iter().any(|o| o.component == s.component) {
                return bad(format!("servo {k}: component {:?} is controlled twice", s.component));
            }
        }
        Ok(())
    }

    /// The normalisation for a servo target of zero: mean |normal target|.
    fn normal_reference(&self) -> Option<f64> {
        let n: Vec<f64> =
            self.servos.iter().filter(|s| s.component.is_normal()).map(|s| s.target.abs()).collect();
        let m = n.iter().sum::<f64>() / n.len().max(1) as f64;
        (m > 0.0).then_some(m)
    }
}

/// A control in force: the setting plus what was resolved when its stage began.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ActiveControl {
    pub control: Control,
    /// Cycle at which it began.
    pub start_cycle: u64,
    /// Start value of each servo's ramp.
    pub starts: Vec<f64>,
    /// Integral of each servo's relative error over cycles (integral action).
    pub integral: Vec<f64>,
    /// Strain tracking's correction to the prescribed rate (1/time), per entry.
    #[serde(default)]
    pub lag: Tensor,
}

/// Largest strain-tracking correction, as a multiple of the prescribed rate: the boundary is
/// driven at most 1 + 4 = 5 × the prescribed rate (a boundary that absorbs more than 80% of
/// the imposed motion is past the responsive boundary's range, `stability::MAX_BOUNDARY_RESPONSE`).
pub const MAX_TRACKING: f64 = 4.0;

impl ActiveControl {
    /// Begin `control` now, taking unspecified ramp starts from the measured stress.
    pub fn begin(control: Control, cycle: u64, stress: &Tensor) -> Self {
        let starts = control.servos.iter().map(|s| s.start.unwrap_or_else(|| s.component.of(stress))).collect();
        let integral = vec![0.0; control.servos.len()];
        ActiveControl { control, start_cycle: cycle, starts, integral, lag: [[0.0; 2]; 2] }
    }

    /// Current target of servo `k`.
    pub fn target(&self, k: usize, cycle: u64) -> f64 {
        self.control.servos[k].target_at(self.starts[k], cycle.saturating_sub(self.start_cycle))
    }

    /// Relative error of every servo against its *final* target, max over servos (0 if none).
    pub fn final_error(&self, stress: &Tensor) -> f64 {
        self.worst(stress).map_or(0.0, |w| w.3)
    }

    /// The servo component furthest from its final target: (component, target, measured,
    /// relative error), normalised as in [`ActiveControl::final_error`].
    pub fn worst(&self, stress: &Tensor) -> Option<(crate::apparatus::servo::Component, f64, f64, f64)> {
        let sn = 0.5 * (stress[0][0] + stress[1][1]);
        let reference = self.control.normal_reference().unwrap_or(sn.abs());
        self.control
            .servos
            .iter()
            .map(|s| {
                let norm = if s.target.abs() > 0.0 { s.target.abs() } else { reference };
                let m = s.component.of(stress);
                (s.component, s.target, m, (m - s.target).abs() / norm)
            })
            .max_by(|a, b| a.3.total_cmp(&b.3))
    }

    /// True once every ramp has reached its final target.
    pub fn ramps_done(&self, cycle: u64) -> bool {
        let e = cycle.saturating_sub(self.start_cycle);
        self.control.servos.iter().all(|s| e >= s.ramp_cycles)
    }

    /// Relative errors (σ^b − σ)/norm of every servo, clipped to ±1.
    fn errors(&self, stress: &Tensor, cycle: u64) -> Vec<f64> {
        let c = &self.control;
        let sn = 0.5 * (stress[0][0] + stress[1][1]);
        let reference = c.normal_reference().unwrap_or(sn.abs());
        c.servos
            .iter()
            .enumerate()
            .map(|(k, s)| {
                let target = self.target(k, cycle);
                let norm = if target.abs() > 0.0 { target.abs() } else { reference };
                servo_rate(1.0, target, s.component.of(stress), norm)
            })
            .collect()
    }

    /// Add `cycles` cycles of the current errors to the integral (integral action only).
    /// Anti-windup: nothing is integrated while the servo output is saturated (far from the
    /// target), and the integral term alone never exceeds g.
    pub fn integrate(&mut self, stress: &Tensor, cycle: u64, cycles: u64) {
        let ti = self.control.integral_cycles as f64;
        if ti <= 0.0 {
            return;
        }
        let e = self.errors(stress, cycle);
        for (i, e) in self.integral.iter_mut().zip(e) {
            // Clamping anti-windup: integrate only while the output is not saturated.
            if (e + *i / ti).abs() < 1.0 {
                *i = (*i + e * cycles as f64).clamp(-ti, ti);
            }
        }
    }

    /// Strain tracking ([`Control::track_cycles`]): update the correction from `strain`, the
    /// strain ε_ij = ∂u_j/∂x_i measured since the stage began, `cycles` cycles of step `dt`
    /// into it. The target of rate entry L_ij is ε_ji = L_ij t.
    pub fn track(&mut self, strain: &Tensor, cycles: u64, dt: f64) {
        let t = self.control.track_cycles as f64;
        if t <= 0.0 || dt <= 0.0 {
            return;
        }
        for (i, j) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
            let p = self.control.rate[i][j];
            self.lag[i][j] = if p == 0.0 {
                0.0
            } else {
                let behind = p * cycles as f64 - strain[j][i] / dt;
                (behind / t).clamp(-MAX_TRACKING * p.abs(), MAX_TRACKING * p.abs())
            };
        }
    }

    /// The applied strain rate for the measured stress.
    pub fn rate(&self, stress: &Tensor, cycle: u64) -> Tensor {
        let c = &self.control;
        let mut servo = [[0.0; 2]; 2];
        let ti = c.integral_cycles as f64;
        for (k, (s, e)) in c.servos.iter().zip(self.errors(stress, cycle)).enumerate() {
            let i = if ti > 0.0 { self.integral[k] / ti } else { 0.0 };
            let r = (c.gain * (e + i)).clamp(-c.gain, c.gain);
            s.component.add_rate(&mut servo, r);
        }
        let mut l = c.rate;
        for i in 0..2 {
            for j in 0..2 {
                l[i][j] += self.lag[i][j];
                let (p, s) = (l[i][j], servo[i][j]);
                // A servo never swamps an opposing prescribed rate: drop it then.
                if !(p != 0.0 && s * p < 0.0 && s.abs() > p.abs()) {
                    l[i][j] += s;
                }
            }
        }
        l
    }
}

/// The apparatus: the flexible boundary, its strain gauge and the current applied rate.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Apparatus {
    pub boundary: Boundary,
    pub gauge: StrainGauge,
    /// Cycles between control updates: hull refresh, strain increment, stress measurement and
    /// new servo rate.
    pub update_every: u64,
    /// Applied strain rate (1/time) in force.
    pub rate: Tensor,
    /// Contact stress (4.16) at the last update.
    pub stress: Tensor,
    /// How boundary discs currently move.
    pub motion: BoundaryMotion,
    /// When true (relaxation), boundary discs are held still.
    pub frozen: bool,
    /// Interior discs follow the applied rate too ([`Control::affine`]).
    #[serde(default)]
    pub affine: bool,
}

impl Apparatus {
    /// An apparatus on the world's current discs (strain zero, no rate, responsive boundary
    /// discs: a stage sets its own [`Control::motion`] when it begins).
    pub fn new(w: &mut World) -> Self {
        w.prepare();
        let boundary = Boundary::new(w);
        let gauge = StrainGauge::new(w, &boundary);
        let mut a = Apparatus {
            boundary,
            gauge,
            update_every: 10,
            rate: [[0.0; 2]; 2],
            stress: [[0.0; 2]; 2],
            motion: BoundaryMotion::Responsive,
            frozen: false,
            affine: false,
        };
        a.apply_motions(w);
        a.stress = contact_stress(w, &a.boundary);
        a
    }

    /// Switch how boundary discs move (sets their [`Motion`]).
    pub fn set_motion(&mut self, w: &mut World, m: BoundaryMotion) {
        self.motion = m;
        self.apply_motions(w);
    }

    fn apply_motions(&self, w: &mut World) {
        for k in 0..w.discs.len() {
            let want = if self.boundary.is_boundary[k] { Motion::Prescribed } else { Motion::Free };
            if w.discs.motion[k] != want {
                w.set_motion(k, want);
                if want == Motion::Prescribed {
                    w.set_spin(k, 0.0);
                }
            }
        }
    }

    /// Freeze (or release) the boundary: frozen boundary discs are held still.
    pub fn set_frozen(&mut self, w: &mut World, frozen: bool) {
        self.frozen = frozen;
        self.apply_motions(w);
    }

    /// Refresh the hull, close the strain increment, measure the stress. Returns whether the
    /// boundary set changed.
    pub fn refresh(&mut self, w: &mut World) -> bool {
        // One copy of the centres serves the hull and the strain increment.
        let pts = crate::apparatus::boundary::centres(w);
        let changed = self.boundary.update_at(&pts);
        self.gauge.accumulate_at(pts, &self.boundary.vertices);
        if changed {
            self.apply_motions(w);
        }
        self.stress = contact_stress(w, &self.boundary);
        changed
    }

    /// One cycle: boundary velocities from (4.20), then the DEM cycle.
    ///
    /// Boundary discs are [`Motion::Prescribed`] in the world, so the velocity set here
    /// ([`World::drive`]) is the one they move with and the one the contact law sees; a
    /// responsive boundary disc adds its own response to its contact forces by (4.14).
    pub fn cycle(&mut self, w: &mut World) -> Result<(), DemError> {
        let c = self.boundary.centroid;
        let l = if self.frozen { [[0.0; 2]; 2] } else { self.rate };
        let respond = !self.frozen && self.motion == BoundaryMotion::Responsive;
        w.drive(&self.boundary.vertices, l, c, respond);
        if self.affine && !self.frozen {
            let dt = w.params.dt;
            w.deform_affine(l.map(|r| r.map(|x| x * dt)), c);
        }
        w.step()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shear(track_cycles: u64) -> ActiveControl {
        // L12 = 1e-3/time prescribed (v1 = L12 x2), nothing else.
        let control = Control {
            rate: [[0.0, 1e-3], [0.0, 0.0]],
            servos: vec![],
            gain: 1.0,
            integral_cycles: 0,
            track_cycles,
            motion: BoundaryMotion::Responsive,
            affine: false,
        };
        ActiveControl::begin(control, 0, &[[0.0; 2]; 2])
    }

    #[test]
    fn tracking_drives_a_lagging_entry_harder_clips_and_leaves_the_others() {
        let dt = 0.01;
        // 1000 cycles in: the target of L12 is ε21 = ∂u1/∂x2 = 1e-3 · 10 = 1e-2.
        let mut a = shear(2000);
        a.track(&[[0.0, 0.0], [0.006, 0.0]], 1000, dt);
        // Behind by 4e-3 of strain: the correction is 4e-3/(2000 Δt) = 2e-4 per time.
        assert!((a.lag[0][1] - 2e-4).abs() < 1e-15, "{:?}", a.lag);
        // Far behind (strained the wrong way): clipped to MAX_TRACKING × the prescribed rate.
        a.track(&[[0.0, 0.0], [-0.08, 0.0]], 1000, dt);
        assert_eq!(a.lag[0][1], MAX_TRACKING * 1e-3);
        a.track(&[[0.0, 0.0], [0.00999, 0.0]], 1000, dt);
        assert!((a.lag[0][1] - 1e-5 / dt / 2000.0).abs() < 1e-15, "{:?}", a.lag);
        assert_eq!([a.lag[0][0], a.lag[1][0], a.lag[1][1]], [0.0; 3], "entries without a prescribed rate are not tracked");
        let r = a.rate(&[[0.0; 2]; 2], 1000);
        assert!((r[0][1] - (1e-3 + a.lag[0][1])).abs() < 1e-18);
        // Ahead of the target: the boundary slows.
        a.track(&[[0.0, 0.0], [0.011, 0.0]], 1000, dt);
        assert!(a.lag[0][1] < 0.0);
        // Off: no correction whatever the strain.
        let mut off = shear(0);
        off.track(&[[0.0, 0.0], [0.0, 0.0]], 1000, dt);
        assert_eq!(off.lag, [[0.0; 2]; 2]);
        assert_eq!(off.rate(&[[0.0; 2]; 2], 1000), [[0.0, 1e-3], [0.0, 0.0]]);
    }
}
