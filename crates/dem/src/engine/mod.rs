//! The engine: discs, their contact law and the calculation cycle. Knows nothing of samples,
//! boundaries or tests. Lower files do not import higher ones: material, discs and domain
//! are plain data; contact (the law, its mixing rules) reads them; neighbor (the pair list)
//! reads contact; world (a scene and its cycle) and health (its checks) sit on top. stability
//! (the ranges of every setting, used by all layers above) imports nothing.

pub mod contact;
pub mod discs;
pub mod domain;
pub mod health;
pub mod material;
pub mod neighbor;
pub mod stability;
pub mod world;
