//! Known-answer tests of cairn-physics: each one can fail, and the stable and unstable variants
//! of a layout differ by one parameter.

/// Box, hexahedron and pose helpers shared by every module.
mod util;

/// Local check: boxes on the ground, on a support box and on slopes.
mod local_check;

/// Global check: corbels and a semicircular arch.
mod global_check;

/// Bit-identical results for repeated runs and for 1- and 2-thread rayon pools.
mod determinism;

/// Formwork: a box leaning on a formwork wall, a stone on a formwork solid, and striking.
mod formwork;

/// The assembly test (rigid-block equilibrium) against the global check, case by case.
mod assembly;

/// Far from the origin: a stone 1000 km up falls freely, a far structure settles as at home.
mod far;

/// Densely meshed smooth stones: their hulls, and the check that never panics.
mod dense_stones;
