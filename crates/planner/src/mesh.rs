//! Triangle meshes of stones and their validation.
//!
//! [`TriMesh`] is a plain indexed triangle mesh as read from a file. [`ClosedMesh::new`] validates
//! one into a [`ClosedMesh`]: a closed, consistently oriented, edge-manifold surface with finite
//! coordinates that bounds a positive volume. Validation never fails silently: every problem is a
//! [`MeshError`] variant carrying the offending values.

use std::borrow::Borrow;
use std::collections::HashMap;

use nalgebra::{Isometry3, Point3, Vector3};

/// An indexed triangle mesh in metres, triangles wound counter-clockwise seen from outside.
#[derive(Clone, Debug, PartialEq)]
pub struct TriMesh {
    /// Vertex positions in metres.
    pub vertices: Vec<Point3<f64>>,
    /// Triangles as indices into `vertices`, counter-clockwise seen from outside.
    pub triangles: Vec<[u32; 3]>,
}

impl TriMesh {
    /// The axis-aligned box from `min` to `max`, metres (see [`TriMesh::hexahedron`] for the
    /// vertex order).
    pub fn cuboid(min: Point3<f64>, max: Point3<f64>) -> TriMesh {
        TriMesh::hexahedron(std::array::from_fn(|n| {
            Point3::new(
                if n & 1 == 0 { min.x } else { max.x },
                if n & 2 == 0 { min.y } else { max.y },
                if n & 4 == 0 { min.z } else { max.z },
            )
        }))
    }

    /// The mesh with every vertex multiplied by `factor` (about the origin), e.g. file units to
    /// metres. The triangles are unchanged, so a negative factor turns the mesh inside out.
    #[must_use]
    pub fn scaled(mut self, factor: f64) -> TriMesh {
        for p in &mut self.vertices {
            *p *= factor;
        }
        self
    }

    /// The mesh with coincident vertices merged: every vertex within `tolerance` (metres, or
    /// file units) of an earlier kept vertex is replaced by it, in vertex order, and triangles
    /// that lose a corner to the merge (two corners welded together) are dropped. Returns the
    /// mesh and how many vertices were merged away (0: the mesh is returned unchanged).
    ///
    /// Scans exported with split seams repeat each seam vertex once per side; welding makes the
    /// two sides share their edges again, so a mesh that is closed but for its seams becomes
    /// closed. `tolerance = 0` merges identical positions only.
    #[must_use]
    pub fn welded(&self, tolerance: f64) -> (TriMesh, usize) {
        let cell_size = if tolerance > 0.0 { tolerance } else { 1.0 };
        let cell = |p: &Point3<f64>| -> [i64; 3] {
            [p.x, p.y, p.z].map(|c| (c / cell_size).floor() as i64)
        };
        let mut cells: HashMap<[i64; 3], Vec<u32>> = HashMap::new();
        let mut kept: Vec<Point3<f64>> = Vec::with_capacity(self.vertices.len());
        let mut index = Vec::with_capacity(self.vertices.len());
        for p in &self.vertices {
            let [x, y, z] = cell(p);
            let mut found = None;
            'search: for dx in -1..=1 {
                for dy in -1..=1 {
                    for dz in -1..=1 {
                        if let Some(list) = cells.get(&[x + dx, y + dy, z + dz])
                            && let Some(&k) = list
                                .iter()
                                .filter(|&&k| (kept[k as usize] - p).norm() <= tolerance)
                                .min()
                        {
                            found = Some(k);
                            break 'search;
                        }
                    }
                }
            }
            let k = found.unwrap_or_else(|| {
                let k = kept.len() as u32;
                kept.push(*p);
                cells.entry([x, y, z]).or_default().push(k);
                k
            });
            index.push(k);
        }
        let merged = self.vertices.len() - kept.len();
        if merged == 0 {
            return (self.clone(), 0);
        }
        let triangles = self
            .triangles
            .iter()
            .filter_map(|t| {
                let t = t.map(|i| index.get(i as usize).copied().unwrap_or(u32::MAX));
                (t[0] != t[1] && t[1] != t[2] && t[0] != t[2] && !t.contains(&u32::MAX))
                    .then_some(t)
            })
            .collect();
        (TriMesh { vertices: kept, triangles }, merged)
    }

    /// A hexahedron (a box, a wedge, a voussoir) from its eight corners, corner `n` standing for
    /// parameters (n & 1, (n >> 1) & 1, n >> 2) of a right-handed parametrisation; 12 triangles,
    /// counter-clockwise seen from outside when the corners are not inverted.
    pub fn hexahedron(corners: [Point3<f64>; 8]) -> TriMesh {
        let triangles = vec![
            [0, 2, 1],
            [1, 2, 3],
            [4, 5, 6],
            [5, 7, 6],
            [0, 1, 4],
            [1, 5, 4],
            [2, 6, 3],
            [3, 6, 7],
            [0, 4, 2],
            [2, 4, 6],
            [1, 3, 5],
            [3, 7, 5],
        ];
        TriMesh { vertices: corners.to_vec(), triangles }
    }

    /// Signed volume enclosed by the triangles (positive when they are wound counter-clockwise
    /// seen from outside). Meaningful only for closed meshes; indices must be in range.
    ///
    /// Computed as a sum of signed tetrahedra against the mean vertex, which keeps the result
    /// accurate for meshes far from the origin.
    ///
    /// # Panics
    /// If a triangle index is out of range (validated meshes never are).
    #[must_use]
    pub fn signed_volume(&self) -> f64 {
        let reference = mean_point(&self.vertices);
        let six_v: f64 = self
            .triangles
            .iter()
            .map(|t| {
                let a = self.vertices[t[0] as usize] - reference;
                let b = self.vertices[t[1] as usize] - reference;
                let c = self.vertices[t[2] as usize] - reference;
                a.dot(&b.cross(&c))
            })
            .sum();
        six_v / 6.0
    }
}

/// The mean of a set of points (the origin for an empty set).
pub(crate) fn mean_point(points: &[Point3<f64>]) -> Point3<f64> {
    if points.is_empty() {
        return Point3::origin();
    }
    let sum: Vector3<f64> = points.iter().map(|p| p.coords).sum();
    Point3::from(sum / points.len() as f64)
}

/// An axis-aligned bounding box, metres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aabb {
    /// The minimum corner.
    pub min: Point3<f64>,
    /// The maximum corner.
    pub max: Point3<f64>,
}

impl Aabb {
    /// The smallest box containing all `points` (a slice, a `Vec`'s references or an iterator of
    /// points); `None` for no points.
    #[must_use]
    pub fn of_points<P: Borrow<Point3<f64>>>(points: impl IntoIterator<Item = P>) -> Option<Aabb> {
        let mut points = points.into_iter();
        let first = *points.next()?.borrow();
        let mut b = Aabb { min: first, max: first };
        for p in points {
            b.min = b.min.inf(p.borrow());
            b.max = b.max.sup(p.borrow());
        }
        Some(b)
    }

    /// This box grown by `margin` (metres) on every side.
    #[must_use]
    pub fn loosened(&self, margin: f64) -> Aabb {
        let m = Vector3::repeat(margin);
        Aabb { min: self.min - m, max: self.max + m }
    }

    /// True iff the two closed boxes share a point.
    #[must_use]
    pub fn intersects(&self, other: &Aabb) -> bool {
        (0..3).all(|i| self.min[i] <= other.max[i] && other.min[i] <= self.max[i])
    }

    /// True iff `other` lies inside this closed box.
    #[must_use]
    pub fn contains(&self, other: &Aabb) -> bool {
        (0..3).all(|i| self.min[i] <= other.min[i] && other.max[i] <= self.max[i])
    }

    /// Edge lengths along x, y and z.
    #[must_use]
    pub fn extents(&self) -> Vector3<f64> {
        self.max - self.min
    }

    /// The centre of the box.
    #[must_use]
    pub fn center(&self) -> Point3<f64> {
        nalgebra::center(&self.min, &self.max)
    }
}

/// Why a [`TriMesh`] is not a valid [`ClosedMesh`].
///
/// Checks run in the order of the variants below, so the first problem found is reported.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum MeshError {
    /// The mesh has no triangles.
    #[error("mesh has no faces")]
    NoFaces,
    /// A vertex has a NaN or infinite coordinate.
    #[error("vertex {index} has a non-finite coordinate ({x}, {y}, {z})")]
    NonFiniteVertex {
        /// Index of the vertex.
        index: usize,
        /// Its x coordinate.
        x: f64,
        /// Its y coordinate.
        y: f64,
        /// Its z coordinate.
        z: f64,
    },
    /// A triangle refers to a vertex that does not exist.
    #[error(
        "triangle {triangle} refers to vertex {index}, but there are only {vertex_count} vertices"
    )]
    IndexOutOfRange {
        /// Index of the triangle.
        triangle: usize,
        /// The offending vertex index.
        index: u32,
        /// Number of vertices in the mesh.
        vertex_count: usize,
    },
    /// A triangle uses the same vertex twice.
    #[error("triangle {triangle} is degenerate (vertices {indices:?})")]
    DegenerateTriangle {
        /// Index of the triangle.
        triangle: usize,
        /// Its vertex indices.
        indices: [u32; 3],
    },
    /// Some edges belong to only one triangle: the surface has holes.
    #[error("not closed ({open_edges} open edges)")]
    NotClosed {
        /// Number of edges used by exactly one triangle.
        open_edges: usize,
    },
    /// Some edges are shared by more than two triangles.
    #[error("not manifold ({edges} edges shared by more than two triangles)")]
    NonManifold {
        /// Number of such edges.
        edges: usize,
    },
    /// Some edges are traversed in the same direction by both of their triangles: neighbouring
    /// triangles disagree about which side is outside.
    #[error("inconsistent orientation ({edges} edges traversed twice in the same direction)")]
    InconsistentOrientation {
        /// Number of such edges.
        edges: usize,
    },
    /// The enclosed volume is zero, negligible or not finite (a flat or collapsed mesh).
    #[error("non-positive volume ({volume:e} cubic units)")]
    NonPositiveVolume {
        /// The signed volume found (after orienting the mesh outward where possible).
        volume: f64,
    },
}

/// A triangle mesh known to be closed (every edge shared by exactly two triangles with opposite
/// orientation), with finite coordinates and positive volume.
///
/// The only way to make one is [`ClosedMesh::new`], so code that takes a `ClosedMesh` never has to
/// check these properties again.
#[derive(Clone, Debug, PartialEq)]
pub struct ClosedMesh {
    mesh: TriMesh,
    /// [`ClosedMesh::aabb`], kept.
    bounds: Aabb,
}

/// Relative threshold below which a volume counts as zero: `|V| ≤ VOLUME_EPS · d³` with `d` the
/// bounding box diagonal.
const VOLUME_EPS: f64 = 1e-9;

impl ClosedMesh {
    /// Validates `mesh` (see [`MeshError`] for the checks, in order).
    ///
    /// Two normalisations are applied instead of failing:
    /// * an **inside-out** mesh (closed and consistently oriented, but wound clockwise seen from
    ///   outside, so its signed volume is negative) is flipped: every triangle's winding is
    ///   reversed, which makes the volume positive;
    /// * vertices that no triangle uses are dropped (and indices renumbered, keeping the order of
    ///   the remaining vertices), so that bounding boxes and extents only see the surface.
    ///
    /// # Errors
    /// The first [`MeshError`] found.
    pub fn new(mut mesh: TriMesh) -> Result<ClosedMesh, MeshError> {
        if mesh.triangles.is_empty() {
            return Err(MeshError::NoFaces);
        }
        for (index, p) in mesh.vertices.iter().enumerate() {
            if !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite()) {
                return Err(MeshError::NonFiniteVertex { index, x: p.x, y: p.y, z: p.z });
            }
        }
        let vertex_count = mesh.vertices.len();
        for (triangle, t) in mesh.triangles.iter().enumerate() {
            if let Some(&index) = t.iter().find(|&&i| i as usize >= vertex_count) {
                return Err(MeshError::IndexOutOfRange { triangle, index, vertex_count });
            }
            if t[0] == t[1] || t[1] == t[2] || t[0] == t[2] {
                return Err(MeshError::DegenerateTriangle { triangle, indices: *t });
            }
        }
        check_edges(&mesh.triangles)?;
        drop_unused_vertices(&mut mesh);

        let mut volume = mesh.signed_volume();
        let diagonal = Aabb::of_points(&mesh.vertices).map_or(0.0, |b| b.extents().norm());
        let threshold = VOLUME_EPS * diagonal.powi(3);
        if volume.is_finite() && volume < -threshold {
            for t in &mut mesh.triangles {
                t.swap(1, 2);
            }
            volume = -volume;
        }
        if !(volume.is_finite() && volume > threshold) {
            return Err(MeshError::NonPositiveVolume { volume });
        }
        Ok(ClosedMesh::with_bounds(mesh))
    }

    fn with_bounds(mesh: TriMesh) -> ClosedMesh {
        // A closed mesh has at least one triangle, hence at least three used vertices.
        let bounds = Aabb::of_points(&mesh.vertices)
            .unwrap_or(Aabb { min: Point3::origin(), max: Point3::origin() });
        ClosedMesh { mesh, bounds }
    }

    /// The underlying triangle mesh.
    #[must_use]
    pub fn mesh(&self) -> &TriMesh {
        &self.mesh
    }

    /// Gives back the underlying triangle mesh.
    #[must_use]
    pub fn into_mesh(self) -> TriMesh {
        self.mesh
    }

    /// Vertex positions.
    #[must_use]
    pub fn vertices(&self) -> &[Point3<f64>] {
        &self.mesh.vertices
    }

    /// Triangles, counter-clockwise seen from outside.
    #[must_use]
    pub fn triangles(&self) -> &[[u32; 3]] {
        &self.mesh.triangles
    }

    /// The mesh moved by a rigid motion (still closed, same volume).
    #[must_use]
    pub fn transformed(&self, iso: &Isometry3<f64>) -> ClosedMesh {
        ClosedMesh::with_bounds(TriMesh {
            vertices: self.mesh.vertices.iter().map(|p| iso * p).collect(),
            triangles: self.mesh.triangles.clone(),
        })
    }

    /// The mesh scaled uniformly about the origin by `factor`.
    ///
    /// # Errors
    /// [`MeshError::NonPositiveVolume`] or [`MeshError::NonFiniteVertex`] when `factor` is not a
    /// positive finite number (or scaling overflows).
    pub fn scaled(&self, factor: f64) -> Result<ClosedMesh, MeshError> {
        ClosedMesh::new(self.mesh.clone().scaled(factor))
    }

    /// The axis-aligned bounding box of the vertices.
    #[must_use]
    pub fn aabb(&self) -> Aabb {
        self.bounds
    }

    /// The enclosed volume (positive).
    #[must_use]
    pub fn volume(&self) -> f64 {
        self.mesh.signed_volume()
    }
}

/// Checks that every undirected edge is used exactly twice, once in each direction.
fn check_edges(triangles: &[[u32; 3]]) -> Result<(), MeshError> {
    // Undirected edge (lo, hi) -> (uses lo->hi, uses hi->lo).
    let mut edges: HashMap<(u32, u32), (u32, u32)> = HashMap::with_capacity(triangles.len() * 2);
    for t in triangles {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            if a < b {
                edges.entry((a, b)).or_default().0 += 1;
            } else {
                edges.entry((b, a)).or_default().1 += 1;
            }
        }
    }
    let (mut open, mut non_manifold, mut inconsistent) = (0, 0, 0);
    for &(forward, backward) in edges.values() {
        match (forward, backward) {
            (1, 1) => {}
            _ if forward + backward == 1 => open += 1,
            _ if forward + backward > 2 => non_manifold += 1,
            _ => inconsistent += 1,
        }
    }
    if open > 0 {
        return Err(MeshError::NotClosed { open_edges: open });
    }
    if non_manifold > 0 {
        return Err(MeshError::NonManifold { edges: non_manifold });
    }
    if inconsistent > 0 {
        return Err(MeshError::InconsistentOrientation { edges: inconsistent });
    }
    Ok(())
}

/// Removes vertices no triangle refers to, renumbering the triangles (indices must be in range).
fn drop_unused_vertices(mesh: &mut TriMesh) {
    let mut used = vec![false; mesh.vertices.len()];
    for t in &mesh.triangles {
        for &i in t {
            used[i as usize] = true;
        }
    }
    if used.iter().all(|&u| u) {
        return;
    }
    let mut new_index = vec![u32::MAX; mesh.vertices.len()];
    let mut vertices = Vec::with_capacity(mesh.vertices.len());
    for (i, p) in mesh.vertices.iter().enumerate() {
        if used[i] {
            new_index[i] = vertices.len() as u32;
            vertices.push(*p);
        }
    }
    for t in &mut mesh.triangles {
        for i in t.iter_mut() {
            *i = new_index[*i as usize];
        }
    }
    mesh.vertices = vertices;
}

/// Test meshes shared by the unit tests of this crate.
#[cfg(test)]
pub(crate) mod fixtures {
    use super::TriMesh;
    use nalgebra::Point3;

    /// [`TriMesh::cuboid`] from `min` to `max` given as arrays.
    pub(crate) fn box_mesh(min: [f64; 3], max: [f64; 3]) -> TriMesh {
        TriMesh::cuboid(min.into(), max.into())
    }

    /// The tetrahedron (0,0,0), (1,0,0), (0,1,0), (0,0,1) scaled by `s`, outward oriented.
    pub(crate) fn tetrahedron(s: f64) -> TriMesh {
        TriMesh {
            vertices: vec![
                Point3::new(0.0, 0.0, 0.0),
                Point3::new(s, 0.0, 0.0),
                Point3::new(0.0, s, 0.0),
                Point3::new(0.0, 0.0, s),
            ],
            triangles: vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
        }
    }

    /// A UV sphere of radius `r` with `n_lat` latitude bands and `n_lon` longitude segments.
    pub(crate) fn uv_sphere(r: f64, n_lat: u32, n_lon: u32) -> TriMesh {
        let mut vertices = vec![Point3::new(0.0, 0.0, r)];
        for i in 1..n_lat {
            let theta = std::f64::consts::PI * f64::from(i) / f64::from(n_lat);
            for j in 0..n_lon {
                let phi = 2.0 * std::f64::consts::PI * f64::from(j) / f64::from(n_lon);
                vertices.push(Point3::new(
                    r * theta.sin() * phi.cos(),
                    r * theta.sin() * phi.sin(),
                    r * theta.cos(),
                ));
            }
        }
        vertices.push(Point3::new(0.0, 0.0, -r));
        let south = vertices.len() as u32 - 1;
        let ring = |i: u32, j: u32| 1 + (i - 1) * n_lon + (j % n_lon);
        let mut triangles = Vec::new();
        for j in 0..n_lon {
            triangles.push([0, ring(1, j), ring(1, j + 1)]);
            triangles.push([south, ring(n_lat - 1, j + 1), ring(n_lat - 1, j)]);
        }
        for i in 1..n_lat - 1 {
            for j in 0..n_lon {
                let (a, b) = (ring(i, j), ring(i, j + 1));
                let (c, d) = (ring(i + 1, j), ring(i + 1, j + 1));
                triangles.push([a, c, d]);
                triangles.push([a, d, b]);
            }
        }
        TriMesh { vertices, triangles }
    }
}

#[cfg(test)]
mod tests {
    use super::fixtures::*;
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    #[test]
    fn fixtures_are_valid_and_outward() {
        for mesh in [box_mesh([0.0; 3], [1.0, 2.0, 3.0]), tetrahedron(1.0), uv_sphere(1.0, 8, 12)] {
            assert!(mesh.signed_volume() > 0.0);
            let closed = ClosedMesh::new(mesh.clone()).unwrap();
            assert_eq!(closed.mesh(), &mesh);
        }
        assert!((box_mesh([0.0; 3], [1.0, 2.0, 3.0]).signed_volume() - 6.0).abs() < 1e-12);
    }

    #[test]
    fn rejects_empty() {
        let mesh = TriMesh { vertices: vec![Point3::origin()], triangles: vec![] };
        assert_eq!(ClosedMesh::new(mesh), Err(MeshError::NoFaces));
    }

    #[test]
    fn rejects_bad_indices_and_coordinates() {
        let mut m = tetrahedron(1.0);
        m.triangles[2][1] = 7;
        assert_eq!(
            ClosedMesh::new(m),
            Err(MeshError::IndexOutOfRange { triangle: 2, index: 7, vertex_count: 4 })
        );
        let mut m = tetrahedron(1.0);
        m.triangles[1] = [1, 1, 3];
        assert!(matches!(
            ClosedMesh::new(m),
            Err(MeshError::DegenerateTriangle { triangle: 1, .. })
        ));
        let mut m = tetrahedron(1.0);
        m.vertices[3].y = f64::NAN;
        assert!(matches!(ClosedMesh::new(m), Err(MeshError::NonFiniteVertex { index: 3, .. })));
    }

    #[test]
    fn rejects_open_mesh() {
        let mut m = box_mesh([0.0; 3], [1.0; 3]);
        m.triangles.pop();
        let err = ClosedMesh::new(m).unwrap_err();
        assert_eq!(err, MeshError::NotClosed { open_edges: 3 });
        assert_eq!(err.to_string(), "not closed (3 open edges)");
    }

    #[test]
    fn rejects_inconsistent_orientation() {
        let mut m = box_mesh([0.0; 3], [1.0; 3]);
        m.triangles[0].swap(1, 2);
        assert_eq!(ClosedMesh::new(m), Err(MeshError::InconsistentOrientation { edges: 3 }));
    }

    #[test]
    fn rejects_non_manifold() {
        // Two tetrahedra glued along a shared triangle that is kept twice: the shared edges are
        // used by four triangles.
        let mut m = tetrahedron(1.0);
        m.vertices.push(Point3::new(1.0, 1.0, 1.0));
        // Second tetrahedron on the face [1,2,3]: faces [1,3,2] (inner) + three outer ones.
        m.triangles.extend_from_slice(&[[1, 3, 2], [1, 2, 4], [2, 3, 4], [3, 1, 4]]);
        assert!(matches!(ClosedMesh::new(m), Err(MeshError::NonManifold { edges: 3 })));
    }

    #[test]
    fn flips_inside_out_mesh() {
        let mut m = box_mesh([0.0; 3], [1.0, 2.0, 3.0]);
        for t in &mut m.triangles {
            t.swap(0, 1);
        }
        assert!(m.signed_volume() < 0.0);
        let closed = ClosedMesh::new(m).unwrap();
        assert!((closed.volume() - 6.0).abs() < 1e-12);
    }

    #[test]
    fn rejects_flat_mesh() {
        let m = box_mesh([0.0; 3], [1.0, 1.0, 0.0]);
        assert!(matches!(ClosedMesh::new(m), Err(MeshError::NonPositiveVolume { .. })));
    }

    #[test]
    fn drops_unused_vertices() {
        let mut m = tetrahedron(1.0);
        m.vertices.insert(0, Point3::new(100.0, 100.0, 100.0));
        for t in &mut m.triangles {
            for i in t.iter_mut() {
                *i += 1;
            }
        }
        let closed = ClosedMesh::new(m).unwrap();
        assert_eq!(closed.mesh(), &tetrahedron(1.0));
        assert_eq!(closed.aabb().max, Point3::new(1.0, 1.0, 1.0));
    }

    #[test]
    fn transform_keeps_volume_and_moves_aabb() {
        let closed = ClosedMesh::new(box_mesh([0.0; 3], [1.0, 2.0, 3.0])).unwrap();
        let iso = Isometry3::from_parts(
            Translation3::new(1.0, -2.0, 0.5),
            UnitQuaternion::from_euler_angles(0.3, -0.2, 1.1),
        );
        let moved = closed.transformed(&iso);
        assert!((moved.volume() - 6.0).abs() < 1e-12);
        let shifted = closed.transformed(&Isometry3::translation(1.0, 1.0, 1.0));
        assert_eq!(shifted.aabb().min, Point3::new(1.0, 1.0, 1.0));
        assert_eq!(shifted.aabb().extents(), Vector3::new(1.0, 2.0, 3.0));
        let doubled = closed.scaled(2.0).unwrap();
        assert!((doubled.volume() - 48.0).abs() < 1e-9);
        assert!(closed.scaled(0.0).is_err());
    }
}
