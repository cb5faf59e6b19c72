//! The thesis's flexible-boundary apparatus on top of the engine: the boundary discs and the
//! polygon through them, the stress servo, the boundary control that applies a strain rate,
//! the measurements of a sample, and a numerical test as stages run by a resumable state
//! machine. Below it: [`crate::engine`] only.

pub mod boundary;
pub mod control;
pub mod measure;
pub mod servo;
pub mod stage;
pub mod test;
