//! Rasterization of meshes and simple solids.
pub(crate) mod rasterize_shape;
pub(crate) mod rasterize_trimesh;
