//! disco's 2D distinct element engine: discs, Cundall–Strack contacts, central-difference
//! integration with global damping, and (in later modules) the flexible-boundary apparatus and
//! its measurements. Pure computation: no I/O, no async.
//!
//! Units are the thesis's dimensionless values; stresses are tension positive (METHOD.md).
//! Equation numbers (x.y) refer to Bathurst (1985).

pub mod bench;
pub mod apparatus_measure;
pub mod boundary;
pub mod contact;
pub mod control;
pub mod discs;
pub mod domain;
pub mod health;
pub mod material;
pub mod measure;
pub mod neighbor;
pub mod packing;
pub mod sample;
pub mod servo;
pub mod sizes;
pub mod stage;
pub mod test;
pub mod world;

pub use discs::{Discs, Kin, Motion};
pub use domain::Domain;
pub use health::{DemError, HealthLimits};
pub use material::{DiscType, Stiffness};
pub use neighbor::PairForce;
pub use world::{Contact, CycleStats, Parallel, Params, World};
