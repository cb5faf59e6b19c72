//! Making what a test starts from: size distributions, open flexible-boundary samples
//! (placement, geometric pre-compaction, DEM compaction with the apparatus), dense periodic
//! packings and benchmark samples. Uses [`crate::engine`] and [`crate::apparatus`].

pub mod bench;
pub mod packing;
pub mod sample;
pub mod sizes;
