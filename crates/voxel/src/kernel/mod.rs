//! The stone kernel S and its half masks.
pub(crate) mod half_mask;
pub(crate) mod posed;
