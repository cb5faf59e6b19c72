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
    /// Integration factors [c1, Δt/(m(1+αΔt/2)), Δt/(I(1+αΔt/2)), Δt/(1+αΔt/2)] of (4.14)
    /// (the last multiplies gravity), one row per (type, motion): row 2·type for a free
    /// disc, 2·type + 1 (all zero but c1 = 1) for a prescribed one; derived from types, Δt
    /// and α by `World::refresh`.
    #[serde(skip)]
    pub(crate) integ: Vec<[f64; 4]>,
    /// Each disc's row of `integ` (a table, so that a cycle streams 4 bytes per disc, not 32).
    #[serde(skip)]
    pub(crate) integ_row: Vec<u32>,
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

    /// Bytes held by the per-disc arrays.
    pub fn memory_bytes(&self) -> usize {
        use std::mem::size_of_val;
        size_of_val(&self.kin[..])
            + size_of_val(&self.rot[..])
            + size_of_val(&self.ty[..])
            + size_of_val(&self.motion[..])
            + size_of_val(&self.force[..])
            + size_of_val(&self.integ[..])
            + size_of_val(&self.integ_row[..])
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
