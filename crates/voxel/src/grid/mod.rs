//! Grid geometry and storage.
pub(crate) mod bit_grid;
pub(crate) mod field_grid;
pub(crate) mod grid_spec;
