//! The crate's single error type.

use thiserror::Error;

/// Everything that can go wrong in `cairn-voxel`.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum VoxelError {
    /// The voxel size τ (metres) is not a finite, strictly positive number.
    #[error("voxel size must be finite and > 0 (metres), got {voxel_size}")]
    InvalidVoxelSize {
        /// The rejected voxel size, metres.
        voxel_size: f64,
    },
    /// A grid origin coordinate (metres) is not finite.
    #[error("grid origin must be finite, got ({x}, {y}, {z})")]
    NonFiniteOrigin {
        /// x of the rejected origin, metres.
        x: f64,
        /// y of the rejected origin, metres.
        y: f64,
        /// z of the rejected origin, metres.
        z: f64,
    },
    /// A grid dimension is zero.
    #[error("grid dimensions must all be > 0, got {dims:?}")]
    EmptyDims {
        /// The rejected dimensions, voxels per axis.
        dims: [usize; 3],
    },
    /// The grid would hold more than [`crate::MAX_VOXELS`] voxels.
    #[error("grid {dims:?} has more than the limit of {limit} voxels")]
    TooLarge {
        /// The requested dimensions, voxels per axis.
        dims: [usize; 3],
        /// The limit, voxels ([`crate::MAX_VOXELS`]).
        limit: usize,
    },
    /// A mesh vertex has a non-finite coordinate (after posing).
    #[error("mesh vertex {index} is not finite")]
    NonFiniteVertex {
        /// Index of the vertex in the vertex slice.
        index: usize,
    },
    /// A triangle refers to a vertex that does not exist.
    #[error(
        "triangle {triangle} refers to vertex {vertex}, but the mesh has {n_vertices} vertices"
    )]
    VertexIndexOutOfRange {
        /// Index of the triangle in the triangle slice.
        triangle: usize,
        /// The offending vertex index.
        vertex: u32,
        /// Number of vertices in the mesh.
        n_vertices: usize,
    },
    /// The mesh has no vertices or no triangles.
    #[error("mesh has no vertices or no triangles")]
    EmptyMesh,
    /// No voxel centre of the kernel's grid lies inside the posed mesh (the stone is thinner than
    /// a voxel, or the mesh is not closed).
    #[error(
        "no voxel centre lies inside the mesh at voxel size {voxel_size} m (kernel dims {dims:?})"
    )]
    EmptyKernel {
        /// Voxel size, metres.
        voxel_size: f64,
        /// Dimensions of the kernel's bounding grid, voxels per axis.
        dims: [usize; 3],
    },
}
