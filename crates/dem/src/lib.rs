//! disco's 2D distinct element engine: discs, Cundall–Strack contacts, central-difference
//! integration with global damping; the flexible-boundary apparatus and its measurements;
//! sample preparation. Pure computation: no I/O, no async.
//!
//! Three layers, each importing only from those below it:
//! - [`engine`] — material, discs, domain, the contact law, the neighbour list, the world
//!   and its cycle, health checks;
//! - [`apparatus`] — boundary, servo, boundary control, stages, the test run, measurements;
//! - [`prep`] — size distributions, samples, periodic packings, benchmark samples.
//!
//! Units are the thesis's dimensionless values; stresses are tension positive. Equation
//! numbers (x.y) refer to Bathurst (1985); `docs/method.md` states the method as disco
//! implements it.

pub mod apparatus;
pub mod engine;
pub mod prep;

pub use engine::discs::{Discs, Kin, Motion};
pub use engine::domain::Domain;
pub use engine::health::{DemError, HealthLimits};
pub use engine::material::{DiscType, Stiffness};
pub use engine::contact::PairForce;
pub use engine::lanes;
pub use engine::world::{Contact, CycleStats, Parallel, Params, PhaseTimes, World};
