//! Fabric and contact-force anisotropy of 2D disc (and 3D sphere) assemblies, after chapter 3 of
//! R.J. Bathurst's 1985 thesis: pure functions over a list of contact vectors, independent of any
//! DEM engine. Equation numbers (x.y) are the thesis's.
//!
//! # Sign conventions (binding: INTERFACE.md, "Conventions for contact data")
//!
//! * One [`ContactVector`] per particle per contact: a physical contact gives two, at θ and
//!   θ + π ([`ContactVector::pair`], [`from_pairs`]). This crate takes the vectors as given.
//! * n = (nx, ny) is the unit normal from the particle's centre toward the contact;
//!   t = (−ny, nx) (n turned a quarter turn anticlockwise).
//! * `f_n` (CSV `fn`) is the normal force, **positive in compression**; `f_t` (CSV `ft`) the
//!   shear force **on this particle**, positive along +t; `l` the contact vector's length.
//! * The force on the particle is f = −f_n n + f_t t, its branch vector l n, and the average
//!   stress σ_ij = (1/V) Σ f_i l_j (4.16) is **tension positive**, so compression is negative.
//! * Angles are radians; a, b, a_n, a_t ≥ 0 with θa, θf, θt ∈ [0, π) and θb ∈ [0, π/2).
//! * E(θ) = (1/2π)(1 + a cos 2(θ−θa) + b cos 4(θ−θb)), f̄n(θ) = f_n0 (1 + a_n cos 2(θ−θf)),
//!   f̄t(θ) = f_n0 (a_w − a_t sin 2(θ−θt)).
//! * Consequence for the shear term (see [`predict`](mod@predict)): frictional forces that resist
//!   the deformation give θt = θa + π/2 (mod π) in this convention, and it is then that
//!   a_σ = ½(a + a_n + a_t) (3.47). Example: a sample compressed along x has contacts and normal
//!   forces concentrated along x (θa = θf = 0); a neighbour at 45° is pushed toward +t relative
//!   to the particle, so f̄t ∝ +sin 2θ, which is −a_t sin 2(θ − π/2): θt = π/2.
//!
//! # Worked example: one physical contact
//!
//! Disc A at (0, 0) and disc B at (2, 0), both of radius 1, pressed together with a normal force
//! 10 and a shear force on A of 2 along t_A = (0, 1). The normal from A is n = (1, 0), so A's
//! vector is (nx, ny, fn, ft, l) = (1, 0, 10, 2, 1) and B's is (−1, 0, 10, 2, 1): **the same
//! fn and ft**, because n_B = −n and t_B = −t while the force on B is minus the force on A.
//! The force on A is (−10, 2) (pushed away from B, dragged along +y), on B (10, −2).
//! In an area V = 4, σ = (1/4)[f_A ⊗ (1,0) + f_B ⊗ (−1,0)] = [[−5, 0], [1, 0]]: σ11 = −5 is
//! compressive, and the lone shear force leaves the antisymmetric part σ21 − σ12 = 1 that an
//! unbalanced moment gives.
//!
//! ```
//! use disco_fabric::{ContactVector, contact_stress};
//! let pair = ContactVector::pair_from_discs([0.0, 0.0], 1.0, [2.0, 0.0], 1.0, 10.0, 2.0).unwrap();
//! assert_eq!(pair[0], ContactVector::new(1.0, 0.0, 10.0, 2.0, 1.0));
//! assert_eq!(pair[1], ContactVector::new(-1.0, -0.0, 10.0, 2.0, 1.0));
//! assert_eq!(pair[0].force(), [-10.0, 2.0]);
//! assert_eq!(contact_stress(&pair, 4.0), [[-5.0, 0.0], [1.0, 0.0]]);
//! ```
//!
//! # Entry points
//!
//! [`analyse`] does everything for a 2D set; [`Analysis::compare`] gives percent errors against
//! a measured stress; [`fabric_3d`] and [`axisymmetric`] cover sphere data; [`read_contacts`]
//! parses the CSV format of `disco fabric`.

// Tensor code indexes i, j as the equations do; iterator chains would hide the formulas.
#![allow(clippy::needless_range_loop)]

pub mod analysis;
pub mod contact;
pub mod counts;
pub mod csv;
pub mod error;
pub mod fabric;
pub mod fabric3d;
pub mod forces;
pub mod fourier;
pub mod frequency;
pub mod friction;
pub mod histogram;
pub mod predict;
pub mod stress;
pub mod tensor;

pub use analysis::{Analysis, MAX_HARMONIC, analyse};
pub use contact::{ContactVector, PhysicalContact, from_pairs};
pub use counts::{DirectionCounts, FIVE_DEGREES, direction_counts};
pub use csv::{UNIT_TOLERANCE, read_contacts, write_contacts};
pub use error::{CsvError, FabricError};
pub use fabric::{Fabric2, fabric_tensor};
pub use fabric3d::{Axisymmetric, Fabric3, Invariants3, Tensor3, axisymmetric, fabric_3d};
pub use forces::{ForceCoefficients, ForceTensors, force_coefficients, force_tensors};
pub use fourier::{Harmonic, NormalCoefficients, harmonic, harmonics, normal_coefficients};
pub use frequency::{FORCE_BINS, ForceFrequency, ForceQuantity, force_frequency};
pub use friction::{FrictionBin, mobilised_friction};
pub use histogram::{Bin, DEFAULT_BINS, Histogram, bin_index, histogram};
pub use predict::{Coefficients, Prediction, StressComparison, compare, percent_error, predict};
pub use stress::{contact_stress, histogram_stress};
pub use tensor::{StressInvariants, Tensor2, angle_distance, wrap};
