//! Stones of the stock: a closed mesh in its canonical frame plus where it came from.

use std::path::PathBuf;

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

use crate::mass::MassProperties;
use crate::mesh::{Aabb, ClosedMesh, MeshError, TriMesh};

/// Identifier of a stone in its stock: its index in load order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct StoneId(pub u32);

/// One stone, ready to be planned with.
///
/// The mesh is stored in the stone's *canonical frame*: metres, centre of mass at the origin,
/// shortest principal dimension along z and the other two principal axes along x and y.
#[derive(Clone, Debug)]
pub struct Stone {
    /// The stone's identifier in its stock.
    pub id: StoneId,
    /// A short human-readable name (the file stem).
    pub name: String,
    /// The file the mesh was read from, as given to the loader.
    pub source: PathBuf,
    /// The unit scale applied to the file's coordinates to get metres.
    pub scale: f64,
    /// The closed mesh in the canonical frame, in metres.
    pub mesh: ClosedMesh,
    /// Mass properties of `mesh` at unit density, in the canonical frame.
    pub mass: MassProperties,
    /// Maps a scaled file point `scale·p` to the canonical frame.
    pub canonical_from_file: Isometry3<f64>,
}

/// Why a mesh could not be made into a [`Stone`].
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum StoneError {
    /// The unit scale is not a positive finite number.
    #[error("invalid scale {scale} (must be a positive finite number)")]
    InvalidScale {
        /// The scale given.
        scale: f64,
    },
    /// The scaled mesh is not a valid closed mesh.
    #[error(transparent)]
    Mesh(#[from] MeshError),
    /// The eigen-decomposition of the inertia tensor did not converge.
    #[error("principal axes: the eigen-decomposition of the inertia tensor did not converge")]
    PrincipalAxes,
}

impl Stone {
    /// Builds a stone from a mesh in file units.
    ///
    /// 1. Multiplies every vertex by `scale` (file units → metres) and validates the result with
    ///    [`ClosedMesh::new`] (inside-out meshes are flipped, unused vertices dropped).
    /// 2. Computes the exact [`MassProperties`].
    /// 3. Finds the principal axes: the eigenvectors of the inertia tensor (faer's self-adjoint
    ///    eigen-decomposition). The mesh's extent along each axis is the spread of the vertices'
    ///    projections on it. Where principal moments coincide (relative gap ≤ 1e-7: a cube, a
    ///    square cross-section) the axes are not unique; the basis of the shared eigenspace
    ///    closest to the file axes is used, so symmetric solids keep their file orientation.
    /// 4. Turns the stone into its **canonical frame**: centre of mass at the origin, the axis of
    ///    longest extent along x, the middle along y and the shortest along z (equal extents keep
    ///    the eigenvalue order).
    ///
    /// **Sign convention** (so the frame is deterministic): the x and y axes point to the side on
    /// which the stone reaches farther from its centre of mass (`max projection ≥ −min
    /// projection`); when both sides are equal to within 1e-9 of the extent, the axis points so
    /// that its largest-magnitude component (the first such, in file coordinates) is positive.
    /// z = x × y, so the rotation is proper (det +1).
    ///
    /// `canonical_from_file` maps `scale·p` (p a file point) to the canonical frame.
    ///
    /// # Errors
    /// [`StoneError::InvalidScale`] for a non-positive or non-finite scale,
    /// [`StoneError::Mesh`] when the scaled mesh is not a valid closed mesh.
    pub fn from_mesh(
        id: StoneId,
        name: String,
        source: PathBuf,
        scale: f64,
        mesh_in_file_units: TriMesh,
    ) -> Result<Stone, StoneError> {
        if !(scale.is_finite() && scale > 0.0) {
            return Err(StoneError::InvalidScale { scale });
        }
        let closed = ClosedMesh::new(mesh_in_file_units.scaled(scale))?;
        let mass = MassProperties::of(&closed);
        let rotation = principal_rotation(&closed, &mass)?;
        let canonical_from_file = Isometry3::from_parts(
            Translation3::from(-(rotation * mass.center_of_mass.coords)),
            rotation,
        );
        let mesh = closed.transformed(&canonical_from_file);
        let mass = MassProperties::of(&mesh);
        Ok(Stone { id, name, source, scale, mesh, mass, canonical_from_file })
    }

    /// The pose of the mesh *file* for a pose of the stone: `world_from_canonical` maps canonical
    /// points to the world, the result maps scaled file points `scale·p` to the same world points
    /// (`world_from_canonical · canonical_from_file`). layout.json stores these poses.
    #[must_use]
    pub fn file_pose(&self, world_from_canonical: &Isometry3<f64>) -> Isometry3<f64> {
        world_from_canonical * self.canonical_from_file
    }

    /// The inverse of [`Stone::file_pose`]: the stone's pose (world from canonical) for a pose of
    /// its mesh file (world from scaled file points).
    #[must_use]
    pub fn canonical_pose(&self, world_from_file: &Isometry3<f64>) -> Isometry3<f64> {
        world_from_file * self.canonical_from_file.inverse()
    }

    /// Edge lengths of the axis-aligned bounding box in the canonical frame, metres:
    /// `x ≥ y ≥ z` (longest, middle and shortest dimension).
    #[must_use]
    pub fn dimensions(&self) -> Vector3<f64> {
        self.mesh.aabb().extents()
    }

    /// The world bounding box of the stone's mesh at `pose` (world from its canonical frame),
    /// metres.
    pub fn world_aabb(&self, pose: &Isometry3<f64>) -> Aabb {
        // A closed mesh has at least four vertices, so the box always exists.
        Aabb::of_points(self.mesh.vertices().iter().map(|v| pose * v))
            .expect("a closed mesh has vertices")
    }

    /// A box that holds [`Stone::world_aabb`] at `pose`: the box of the eight corners of the
    /// mesh's own box ([`ClosedMesh::aabb`], kept) moved by the pose, eight points instead of
    /// every vertex, for telling the stones far from a region apart before their boxes are
    /// computed. Grown by a relative 10⁻⁹ of the box's size (and 1 pm) over the `f64` rounding
    /// of the moved points.
    #[must_use]
    pub fn world_bound(&self, pose: &Isometry3<f64>) -> Aabb {
        let own = self.mesh.aabb();
        let corners = (0..8).map(|c: u8| {
            let pick = |bit: u8, lo: f64, hi: f64| if c & bit == 0 { lo } else { hi };
            pose * Point3::new(
                pick(1, own.min.x, own.max.x),
                pick(2, own.min.y, own.max.y),
                pick(4, own.min.z, own.max.z),
            )
        });
        let moved = Aabb::of_points(corners).expect("eight corners");
        let reach = own.min.coords.abs().sup(&own.max.coords.abs()).norm();
        moved.loosened(reach * 1e-9 + 1e-12)
    }

    /// The stone's volume, cubic metres.
    #[must_use]
    pub fn volume(&self) -> f64 {
        self.mass.volume
    }

    /// The stone's largest dimension (the canonical x extent), metres.
    #[must_use]
    pub fn largest_dimension(&self) -> f64 {
        self.dimensions().x
    }
}

/// The rotation taking (point − centre of mass) to the canonical frame.
fn principal_rotation(
    mesh: &ClosedMesh,
    mass: &MassProperties,
) -> Result<UnitQuaternion<f64>, StoneError> {
    let inertia = mass.inertia;
    let a = faer::Mat::<f64>::from_fn(3, 3, |i, j| inertia[(i, j)]);
    let eig = a.self_adjoint_eigen(faer::Side::Lower).map_err(|_| StoneError::PrincipalAxes)?;
    let u = eig.U();
    let lambda = eig.S().column_vector();
    let eigenvectors: [Vector3<f64>; 3] =
        std::array::from_fn(|k| Vector3::new(u[(0, k)], u[(1, k)], u[(2, k)]).normalize());
    let basis = snap_degenerate(eigenvectors, [lambda[0], lambda[1], lambda[2]]);
    let mut axes: Vec<(Vector3<f64>, f64, f64, f64)> = basis
        .into_iter()
        .map(|axis| {
            let (lo, hi) = projection_range(mesh.vertices(), &mass.center_of_mass, &axis);
            (axis, hi - lo, lo, hi)
        })
        .collect();
    if axes.iter().any(|(axis, ..)| !axis.iter().all(|c| c.is_finite())) {
        return Err(StoneError::PrincipalAxes);
    }
    // Longest extent first; a stable sort keeps the eigenvalue order for equal extents.
    axes.sort_by(|a, b| b.1.total_cmp(&a.1));
    let oriented = |(axis, extent, lo, hi): (Vector3<f64>, f64, f64, f64)| {
        let balance = hi + lo; // hi - (-lo)
        let flip = if balance.abs() > 1e-9 * extent {
            balance < 0.0
        } else {
            let k = axis.iamax();
            axis[k] < 0.0
        };
        if flip { -axis } else { axis }
    };
    let x = oriented(axes[0]);
    let y = oriented(axes[1]);
    // Re-orthogonalise against round-off, then close the right-handed frame.
    let y = (y - x * x.dot(&y)).normalize();
    let z = x.cross(&y);
    let m = Matrix3::from_rows(&[x.transpose(), y.transpose(), z.transpose()]);
    Ok(UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m)))
}

/// Relative gap below which two principal moments count as equal.
const DEGENERATE_EPS: f64 = 1e-7;

/// Principal axes with (near-)equal moments are not unique: any orthonormal basis of their
/// eigenspace is principal. Pick the one closest to the file axes, so that symmetric solids (a
/// cube, a box with a square cross-section) keep their file orientation rather than an arbitrary
/// one. `lambda` is sorted non-decreasing, `v` are the matching unit eigenvectors.
fn snap_degenerate(v: [Vector3<f64>; 3], lambda: [f64; 3]) -> [Vector3<f64>; 3] {
    let tol = DEGENERATE_EPS * lambda[2].abs();
    if lambda[2] - lambda[0] <= tol {
        return [Vector3::x(), Vector3::y(), Vector3::z()];
    }
    let unique = if lambda[1] - lambda[0] <= tol {
        v[2]
    } else if lambda[2] - lambda[1] <= tol {
        v[0]
    } else {
        return v;
    };
    // The file axis most nearly in the degenerate plane, projected into it.
    let file_axes = [Vector3::x(), Vector3::y(), Vector3::z()];
    let mut best = file_axes[0];
    for e in &file_axes[1..] {
        if e.dot(&unique).abs() < best.dot(&unique).abs() {
            best = *e;
        }
    }
    let a = (best - unique * best.dot(&unique)).normalize();
    let b = unique.cross(&a);
    [a, b, unique]
}

/// Minimum and maximum of `(p − origin)·axis` over `points`.
fn projection_range(
    points: &[Point3<f64>],
    origin: &Point3<f64>,
    axis: &Vector3<f64>,
) -> (f64, f64) {
    points.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
        let s = (p - origin).dot(axis);
        (lo.min(s), hi.max(s))
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::fixtures::box_mesh;

    fn rotated_box() -> (TriMesh, Isometry3<f64>) {
        let iso = Isometry3::from_parts(
            Translation3::new(30.0, -12.0, 7.0),
            UnitQuaternion::from_euler_angles(0.7, -0.4, 2.1),
        );
        // A box in centimetres: 4 × 20 × 9 (z, x, y after canonicalisation: 20, 9, 4).
        let mut mesh = box_mesh([0.0; 3], [4.0, 20.0, 9.0]);
        for p in &mut mesh.vertices {
            *p = iso * *p;
        }
        (mesh, iso)
    }

    #[test]
    fn canonical_frame_of_a_box() {
        let (mesh, _) = rotated_box();
        let stone =
            Stone::from_mesh(StoneId(3), "b".into(), "b.obj".into(), 0.01, mesh.clone()).unwrap();
        let d = stone.dimensions();
        assert!((d - Vector3::new(0.20, 0.09, 0.04)).norm() < 1e-9, "{d}");
        assert!((stone.volume() - 0.2 * 0.09 * 0.04).abs() < 1e-12);
        assert!(stone.mass.center_of_mass.coords.norm() < 1e-12);
        // Principal axes are the canonical axes: the inertia is diagonal.
        let i = stone.mass.inertia;
        assert!(i[(0, 1)].abs() + i[(0, 2)].abs() + i[(1, 2)].abs() < 1e-12 * i.norm());
        // canonical_from_file maps the scaled file vertices onto the canonical mesh.
        for (p, q) in mesh.vertices.iter().zip(stone.mesh.vertices()) {
            assert!((stone.canonical_from_file * (p * 0.01) - q).norm() < 1e-12);
        }
        let r = stone.canonical_from_file.rotation.to_rotation_matrix();
        assert!((r.matrix().determinant() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn canonical_frame_is_deterministic_under_rigid_motion() {
        // An asymmetric solid (a box with a corner cut off would need more code): a tetrahedron
        // stretched along three axes has distinct extents and a definite sign for each axis.
        let mut mesh = crate::mesh::fixtures::tetrahedron(1.0);
        for p in &mut mesh.vertices {
            p.x *= 5.0;
            p.y *= 3.0;
        }
        let a = Stone::from_mesh(StoneId(0), "t".into(), "t".into(), 1.0, mesh.clone()).unwrap();
        let iso = Isometry3::from_parts(
            Translation3::new(1.0, 2.0, 3.0),
            UnitQuaternion::from_euler_angles(-1.0, 0.5, 0.25),
        );
        let mut moved = mesh;
        for p in &mut moved.vertices {
            *p = iso * *p;
        }
        let b = Stone::from_mesh(StoneId(0), "t".into(), "t".into(), 1.0, moved).unwrap();
        for (p, q) in a.mesh.vertices().iter().zip(b.mesh.vertices()) {
            assert!((p - q).norm() < 1e-9, "{p} vs {q}");
        }
        let d = a.dimensions();
        assert!(d.x >= d.y && d.y >= d.z);
    }

    #[test]
    fn the_cheap_bound_holds_the_posed_box() {
        let (mesh, _) = rotated_box();
        let stone = Stone::from_mesh(StoneId(3), "b".into(), "b.obj".into(), 0.01, mesh).unwrap();
        for n in 0..200 {
            let t = f64::from(n);
            let pose = Isometry3::from_parts(
                Translation3::new(1e3 * (t * 0.37).sin(), -40.0 + t * 0.3, 1e-3 * t),
                UnitQuaternion::from_euler_angles(t * 0.71, -t * 0.29, t * 1.13),
            );
            let (bound, aabb) = (stone.world_bound(&pose), stone.world_aabb(&pose));
            assert!(bound.contains(&aabb), "pose {n}: {bound:?} does not hold {aabb:?}");
            // The stone is its box, whose corners are vertices: the bound is its box.
            assert!((bound.min - aabb.min).norm() + (bound.max - aabb.max).norm() < 1e-9);
        }
        // A tetrahedron fills an eighth of its box: turned, its bound is looser than its box,
        // and still holds it.
        let tet = Stone::from_mesh(
            StoneId(0),
            "t".into(),
            "t".into(),
            1.0,
            crate::mesh::fixtures::tetrahedron(0.1),
        )
        .unwrap();
        let pose = Isometry3::from_parts(
            Translation3::new(0.3, -0.2, 0.1),
            UnitQuaternion::from_euler_angles(0.4, 0.9, -0.3),
        );
        let (bound, aabb) = (tet.world_bound(&pose), tet.world_aabb(&pose));
        assert!(bound.contains(&aabb));
        assert!(bound.extents().x > aabb.extents().x + 1e-3, "{bound:?} vs {aabb:?}");
    }

    #[test]
    fn symmetric_boxes_keep_their_file_axes() {
        for size in [[0.1, 0.1, 0.1], [0.1, 0.1, 0.05], [0.2, 0.1, 0.1], [0.04, 0.1, 0.1]] {
            let stone = Stone::from_mesh(
                StoneId(0),
                "b".into(),
                "b".into(),
                1.0,
                box_mesh([1.0, 2.0, 3.0], [1.0 + size[0], 2.0 + size[1], 3.0 + size[2]]),
            )
            .unwrap();
            let mut sorted = size;
            sorted.sort_by(|a, b| b.total_cmp(a));
            let d = stone.dimensions();
            assert!((d - Vector3::from(sorted)).norm() < 1e-12, "{size:?}: canonical extents {d}");
        }
    }

    #[test]
    fn rejects_bad_scale_and_mesh() {
        let (mesh, _) = rotated_box();
        for scale in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            let err = Stone::from_mesh(StoneId(0), "b".into(), "b".into(), scale, mesh.clone())
                .unwrap_err();
            assert!(matches!(err, StoneError::InvalidScale { .. }));
        }
        let mut open = mesh;
        open.triangles.truncate(10);
        let err = Stone::from_mesh(StoneId(0), "b".into(), "b".into(), 1.0, open).unwrap_err();
        assert!(matches!(err, StoneError::Mesh(MeshError::NotClosed { .. })));
        assert!(err.to_string().starts_with("not closed"));
    }
}
