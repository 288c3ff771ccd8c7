//! Morphological operations.
pub(crate) mod dilate_vertical;
