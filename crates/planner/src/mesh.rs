//! Triangle meshes of stones and their validation.

use nalgebra::Point3;

/// An indexed triangle mesh in metres, triangles wound counter-clockwise seen from outside.
#[derive(Clone, Debug, PartialEq)]
pub struct TriMesh {
    /// Vertex positions in metres.
    pub vertices: Vec<Point3<f64>>,
    /// Triangles as indices into `vertices`, counter-clockwise seen from outside.
    pub triangles: Vec<[u32; 3]>,
}

/// A triangle mesh known to be closed (every edge shared by exactly two triangles with opposite
/// orientation), with finite coordinates and positive volume.
///
/// The only way to make one is [`ClosedMesh::new`], so code that takes a `ClosedMesh` never has to
/// check these properties again.
#[derive(Clone, Debug, PartialEq)]
pub struct ClosedMesh {
    mesh: TriMesh,
}
