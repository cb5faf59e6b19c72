//! Disc state. Kinematics are packed per disc (`Kin`, one cache line) because the contact
//! kernel reads both discs of a pair at random; the integrator streams them in order.
//!
//! Sign conventions: angles and angular velocities are counter-clockwise positive; forces and
//! moments are those acting on the disc.

use serde::{Deserialize, Serialize};

use crate::engine::material::DiscType;

/// How the integrator treats a disc.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Motion {
    /// Obeys (4.14) and (4.3).
    Free,
    /// Velocity and spin are prescribed outright; forces do not move it.
    Prescribed,
}

/// Kinematic state of one disc: centre, half-step velocities v(N−½), ω(N−½), and its radius.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[repr(C)]
pub struct Kin {
    pub x: f64,
    pub y: f64,
    pub vx: f64,
    pub vy: f64,
    pub w: f64,
    pub r: f64,
}

/// All discs of a scene. Index `k` is the disc's identity for the whole run.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Discs {
    pub kin: Vec<Kin>,
    /// Accumulated rotation θ (4.3).
    pub rot: Vec<f64>,
    /// Index into the scene's type table.
    pub ty: Vec<u32>,
    pub motion: Vec<Motion>,
    /// Last cycle's resultant force and moment on each disc (4.6): [Fx, Fy, M].
    pub force: Vec<[f64; 3]>,
    /// Per-disc integration factors [c1, Δt/(m(1+αΔt/2)), Δt/(I(1+αΔt/2)), Δt/(1+αΔt/2)]
    /// of (4.14) (the last multiplies gravity);
    /// derived from type, motion, Δt and α by `World::refresh`.
    #[serde(skip)]
    pub(crate) integ: Vec<[f64; 4]>,
}

impl Discs {
    pub fn len(&self) -> usize {
        self.kin.len()
    }

    pub fn is_empty(&self) -> bool {
        self.kin.is_empty()
    }

    /// Add a disc at rest with the radius of its type.
    pub fn push(&mut self, x: f64, y: f64, ty: u32, types: &[DiscType]) -> usize {
        let r = types[ty as usize].radius;
        self.kin.push(Kin { x, y, vx: 0.0, vy: 0.0, w: 0.0, r });
        self.rot.push(0.0);
        self.ty.push(ty);
        self.motion.push(Motion::Free);
        self.force.push([0.0; 3]);
        self.len() - 1
    }

    /// Total solid area Σ πr².
    pub fn solid_area(&self) -> f64 {
        self.kin.iter().map(|k| std::f64::consts::PI * k.r * k.r).sum()
    }

    /// Kinetic energy (translation + rotation) per unit thickness.
    pub fn kinetic_energy(&self, types: &[DiscType]) -> f64 {
        self.kin
            .iter()
            .zip(&self.ty)
            .map(|(k, &t)| {
                let t = &types[t as usize];
                0.5 * t.mass() * (k.vx * k.vx + k.vy * k.vy) + 0.5 * t.inertia() * k.w * k.w
            })
            .sum()
    }

    /// Total linear momentum Σ m v.
    pub fn momentum(&self, types: &[DiscType]) -> [f64; 2] {
        let mut p = [0.0; 2];
        for (k, &t) in self.kin.iter().zip(&self.ty) {
            let m = types[t as usize].mass();
            p[0] += m * k.vx;
            p[1] += m * k.vy;
        }
        p
    }

    /// Total angular momentum about the origin, Σ (m x × v + I ω).
    pub fn angular_momentum(&self, types: &[DiscType]) -> f64 {
        self.kin
            .iter()
            .zip(&self.ty)
            .map(|(k, &t)| {
                let t = &types[t as usize];
                t.mass() * (k.x * k.vy - k.y * k.vx) + t.inertia() * k.w
            })
            .sum()
    }
}
