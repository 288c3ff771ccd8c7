//! The stone kernel S and its half masks.
pub(crate) mod half_mask;
#[allow(clippy::module_inception)]
pub(crate) mod kernel;
