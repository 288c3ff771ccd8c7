//! Distance fields.
pub(crate) mod distance_field;
