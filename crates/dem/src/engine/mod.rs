//! The engine: discs, their contact law and the calculation cycle. Knows nothing of samples,
//! boundaries or tests. Lower files do not import higher ones: material, discs and domain
//! are plain data; lanes (the numbers the kernel computes with) reads them; contact (the law,
//! its mixing rules, the kernel) reads lanes; neighbor (the pair list) reads contact; damping
//! (the global damping forms) is plain maths; cycle (the numeric core of a cycle over blocks)
//! reads neighbor, discs and damping; world (a scene, its cycle's policy, rebuilds) and health
//! (its checks) sit on top. stability (the ranges of every setting, used by all layers above)
//! imports nothing.

pub mod contact;
pub(crate) mod cycle;
pub mod damping;
pub mod discs;
pub mod domain;
pub mod health;
pub mod lanes;
pub mod material;
pub mod neighbor;
pub mod stability;
pub mod world;
