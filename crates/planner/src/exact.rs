//! Exact geometry on the real meshes: how deep one stone reaches into another, into the ground or
//! out of the stacking region (docs/method.md, "Exact blueprints").
//!
//! The voxel search is exact for voxels only: a voxel belongs to a stone when its centre is inside
//! the mesh, so a surface can reach up to about a voxel past the free space. Everything here works
//! on the triangle meshes themselves.
//!
//! # Depth
//! The depth of solid A in solid B is `max { d(p, ∂B) : p ∈ ∂A, p inside B }`: how far the
//! surface of A reaches below the surface of B (0 when they do not interpenetrate). The
//! interpenetration of two stones is the larger of the depths of A in B and B in A; two unit cubes
//! pushed 3 mm into each other face to face have 3 mm. The breach of a region is the same with
//! the region's outside as B.
//!
//! Both are maxima of a 1-Lipschitz function (a signed distance) over a triangle surface. They are
//! found by branch and bound: a triangle piece whose centre has signed distance `s` and whose
//! points lie within `r` of that centre cannot exceed `s + r`, so it is dropped when that bound
//! does not beat the best value found by more than the resolution, and split in four otherwise.
//! The reported depth is attained by a real surface point (it is never an overestimate), and the
//! true maximum exceeds it by at most the resolution.
//!
//! Signed distances to a mesh come from parry's point projection on a triangle mesh with
//! pseudo-normals (`f32`, about 10⁻⁷ m at the scale of a structure), which also decides inside
//! and outside.

mod check;
mod obstacles;
mod region;

use nalgebra::{Isometry3, Point3, Vector3};
use parry3d::math::Vector as PVector;
use parry3d::query::PointQueryWithLocation;
use parry3d::shape::{TriMesh as ParryMesh, TriMeshFlags};

use crate::mesh::{Aabb, ClosedMesh};

pub use check::{
    CheckReport, DROP_LIMIT, PRESS_STEP, StoneCheck, check_placements, check_solids, support_drops,
};
pub use obstacles::{CLEAR_DEPTH, Obstacles, Violations};
pub use region::{Region, RegionShape};

/// Default resolution of the depth searches, metres: the true depth exceeds the reported one by at
/// most this.
pub const DEPTH_RESOLUTION: f64 = 5e-5;

/// A closed mesh prepared for exact queries in its own frame.
#[derive(Clone)]
pub struct Solid {
    mesh: ParryMesh,
    vertices: Vec<Point3<f64>>,
    triangles: Vec<[u32; 3]>,
    /// The three triangles across each triangle's edges (a closed mesh has exactly two
    /// triangles on every edge).
    adjacent: Vec<[u32; 3]>,
    aabb: Aabb,
}

impl std::fmt::Debug for Solid {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Solid")
            .field("vertices", &self.vertices.len())
            .field("triangles", &self.triangles.len())
            .field("aabb", &self.aabb)
            .finish()
    }
}

/// The deepest point found by a depth search.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Penetration {
    /// The depth, metres (0 when nothing penetrates).
    pub depth: f64,
    /// The translation of the first solid (world frame) that takes the deepest point out: its
    /// length is `depth`. Zero when nothing penetrates.
    pub push: Vector3<f64>,
}

impl Penetration {
    /// Nothing penetrates.
    pub const NONE: Penetration = Penetration { depth: 0.0, push: Vector3::new(0.0, 0.0, 0.0) };

    fn deeper(self, other: Penetration) -> Penetration {
        if other.depth > self.depth { other } else { self }
    }
}

impl Solid {
    /// Prepares `mesh` (closed and wound counter-clockwise seen from outside, as every
    /// [`ClosedMesh`] is).
    pub fn new(mesh: &ClosedMesh) -> Solid {
        let vertices: Vec<PVector> = mesh.vertices().iter().map(to_parry).collect();
        let triangles = mesh.triangles().to_vec();
        // A closed mesh has at least one face, so the builder cannot fail; pseudo-normals make
        // the inside test of the point projection reliable.
        let parry = ParryMesh::with_flags(vertices, triangles.clone(), TriMeshFlags::ORIENTED)
            .unwrap_or_else(|_| unreachable!("a closed mesh has faces"));
        let adjacent = adjacency(&triangles);
        Solid {
            mesh: parry,
            vertices: mesh.vertices().to_vec(),
            triangles,
            adjacent,
            aabb: mesh.aabb(),
        }
    }

    /// Whether the triangle (own frame) comes near the surface: some surface triangle's box meets
    /// its box. A triangle that does not cannot cross the surface.
    fn near_surface(&self, tri: &[Point3<f64>; 3]) -> bool {
        let Some(bounds) = Aabb::of_points(tri) else { return true };
        self.any_triangle_meeting(&bounds, |_| true)
    }

    /// Whether `f` holds for one of the surface triangles (by index) whose boxes meet `bounds`
    /// (own frame), from parry's BVH, visited until it does; a hair of slack covers the `f32`
    /// rounding of the BVH's boxes.
    fn any_triangle_meeting(&self, bounds: &Aabb, mut f: impl FnMut(usize) -> bool) -> bool {
        let wide = bounds.loosened(1e-6);
        let query = parry3d::bounding_volume::Aabb::new(to_parry(&wide.min), to_parry(&wide.max));
        self.mesh.bvh().intersect_aabb(&query).any(|leaf| f(leaf as usize))
    }

    /// The bounding box of the mesh in its own frame.
    pub fn aabb(&self) -> &Aabb {
        &self.aabb
    }

    /// The world bounding box at `pose` (of the posed vertices).
    pub fn world_aabb(&self, pose: &Isometry3<f64>) -> Aabb {
        Aabb::of_points(self.vertices.iter().map(|v| pose * v))
            .unwrap_or(Aabb { min: Point3::origin(), max: Point3::origin() })
    }

    /// The mesh's vertices in its own frame.
    pub fn vertices(&self) -> &[Point3<f64>] {
        &self.vertices
    }

    /// The mesh's triangles (indices into [`Solid::vertices`]), counter-clockwise seen from
    /// outside.
    pub fn triangles(&self) -> &[[u32; 3]] {
        &self.triangles
    }

    /// [`Solid::signed_depth`] with the outward unit normal of the triangle the nearest point lies
    /// on (own frame).
    pub fn signed_depth_and_normal(&self, p: &Point3<f64>) -> (f64, Point3<f64>, Vector3<f64>) {
        self.signed_depth_and_normal_within(p, f64::INFINITY)
    }

    /// [`Solid::signed_depth_and_normal`], told that the surface comes within `near` of `p`
    /// (`f64::INFINITY`: unknown): the same answer, from a search that skips what lies farther.
    pub(crate) fn signed_depth_and_normal_within(
        &self,
        p: &Point3<f64>,
        near: f64,
    ) -> (f64, Point3<f64>, Vector3<f64>) {
        let (depth, nearest, triangle) = self.signed_depth_within(p, near);
        let [a, b, c] = self.triangles[triangle].map(|i| self.vertices[i as usize]);
        let normal = (b - a).cross(&(c - a));
        let normal = normal.try_normalize(0.0).unwrap_or_else(Vector3::z);
        (depth, nearest, normal)
    }

    /// Signed distance from `p` (own frame) to the surface, positive inside, with the nearest
    /// surface point.
    pub fn signed_depth(&self, p: &Point3<f64>) -> (f64, Point3<f64>) {
        let (depth, nearest, _) = self.signed_depth_with_triangle(p);
        (depth, nearest)
    }

    /// [`Solid::signed_depth`] with the index of the triangle the nearest point lies on.
    fn signed_depth_with_triangle(&self, p: &Point3<f64>) -> (f64, Point3<f64>, usize) {
        self.signed_depth_within(p, f64::INFINITY)
    }

    /// [`Solid::signed_depth_with_triangle`], told that the surface comes within `near` of `p`
    /// (`f64::INFINITY`: unknown): the search skips what lies farther and finds the same nearest
    /// point; if it finds none there (`near` was no bound, or lost to `f32` rounding), it searches
    /// everything.
    fn signed_depth_within(&self, p: &Point3<f64>, near: f64) -> (f64, Point3<f64>, usize) {
        let query = to_parry(p);
        // Parry works in `f32`: a hair of slack, so that rounding does not lose the nearest.
        let found = near.is_finite().then(|| {
            let within = (near * (1.0 + 1e-5) + 1e-6) as f32;
            self.mesh.project_local_point_and_get_location_with_max_dist(query, false, within)
        });
        let (proj, (triangle, _)) = found
            .flatten()
            .unwrap_or_else(|| self.mesh.project_local_point_and_get_location(query, false));
        let nearest =
            Point3::new(f64::from(proj.point.x), f64::from(proj.point.y), f64::from(proj.point.z));
        let d = (nearest - p).norm();
        (if proj.is_inside { d } else { -d }, nearest, triangle as usize)
    }

    /// Distance from `p` (own frame) to triangle `index`, in `f64`.
    fn distance_to_triangle(&self, index: usize, p: &Point3<f64>) -> f64 {
        let [a, b, c] = self.triangles[index].map(|i| self.vertices[i as usize]);
        (closest_on_triangle(p, &a, &b, &c) - p).norm()
    }

    /// Whether the triangle (own frame) crosses or touches the surface, or may: `false` only when
    /// every surface triangle lies more than [`SEPARATION`] from it along one of the
    /// separating-axis test's axes (so it is certainly apart from the whole surface).
    ///
    /// The surface triangles whose boxes meet the triangle's ([`Solid::any_triangle_meeting`]) are
    /// the candidates; each is tested in `f64`.
    fn crosses(&self, tri: &[Point3<f64>; 3]) -> bool {
        let Some(bounds) = Aabb::of_points(tri) else { return true };
        self.any_triangle_meeting(&bounds, |leaf| {
            let Some(ids) = self.triangles.get(leaf) else { return true };
            let other = ids.map(|i| self.vertices[i as usize]);
            !triangles_apart(tri, &other, SEPARATION)
        })
    }

    /// Whether the point (own frame) is inside the solid.
    pub fn contains(&self, p: &Point3<f64>) -> bool {
        self.signed_depth(p).0 > 0.0
    }
}

/// Interpenetration of solid `a` at `pose_a` and `b` at `pose_b` (the larger of the two depths),
/// with the translation of `a` that takes the deepest point out.
pub fn penetration(
    a: &Solid,
    pose_a: &Isometry3<f64>,
    b: &Solid,
    pose_b: &Isometry3<f64>,
    resolution: f64,
) -> Penetration {
    penetration_beyond(a, pose_a, b, pose_b, resolution, 0.0)
}

/// [`penetration`] for a caller that only needs depths beyond `floor`: the search stops refining
/// where it cannot find more than `floor` (plus the resolution), so a depth at or below `floor`
/// may be reported lower than it is, and one beyond it is as exact as [`penetration`]'s.
pub fn penetration_beyond(
    a: &Solid,
    pose_a: &Isometry3<f64>,
    b: &Solid,
    pose_b: &Isometry3<f64>,
    resolution: f64,
    floor: f64,
) -> Penetration {
    let a_in_b = depth_beyond(a, pose_a, b, pose_b, resolution, floor, f64::INFINITY);
    let b_in_a = depth_beyond(b, pose_b, a, pose_a, resolution, floor, f64::INFINITY);
    // B's surface point inside A leaves A when A moves by the opposite of B's push.
    let b_in_a = Penetration { push: -b_in_a.push, ..b_in_a };
    a_in_b.deeper(b_in_a)
}

/// The depth of `a`'s surface in `b` (see the module docs), with the push that takes `a`'s deepest
/// point to `b`'s surface.
pub fn depth_in(
    a: &Solid,
    pose_a: &Isometry3<f64>,
    b: &Solid,
    pose_b: &Isometry3<f64>,
    resolution: f64,
) -> Penetration {
    depth_beyond(a, pose_a, b, pose_b, resolution, 0.0, f64::INFINITY)
}

/// Whether [`penetration_beyond`] with floor `limit` would report a depth beyond `limit`: the same
/// searches, each ended as soon as it finds a point deeper than `limit` (and the second skipped
/// when the first does), so the answer is the full searches' and costs less when it is yes.
pub fn penetrates_beyond(
    a: &Solid,
    pose_a: &Isometry3<f64>,
    b: &Solid,
    pose_b: &Isometry3<f64>,
    resolution: f64,
    limit: f64,
) -> bool {
    depth_beyond(a, pose_a, b, pose_b, resolution, limit, limit).depth > limit
        || depth_beyond(b, pose_b, a, pose_a, resolution, limit, limit).depth > limit
}

/// [`depth_in`] refined only beyond `floor` (see [`penetration_beyond`]); the search ends as soon as
/// it finds a depth beyond `stop` (see [`maximise_on_triangle`]).
fn depth_beyond(
    a: &Solid,
    pose_a: &Isometry3<f64>,
    b: &Solid,
    pose_b: &Isometry3<f64>,
    resolution: f64,
    floor: f64,
    stop: f64,
) -> Penetration {
    let a_to_b = pose_b.inverse() * pose_a;
    let bounds = b.aabb;
    let field = MeshField { solid: b, outside: false };
    let tris: Vec<[Point3<f64>; 3]> =
        a.triangles.iter().map(|t| t.map(|i| a_to_b * a.vertices[i as usize])).collect();
    // Which triangles can hold a point inside B: those that come near B's surface, and those of
    // the stretches of A's surface between them that lie inside B. A stretch that meets no near
    // triangle cannot cross B's surface, so it is wholly inside or wholly outside: one point of it
    // decides (and one outside B's box decides at once).
    #[derive(Clone, Copy, PartialEq)]
    enum Side {
        Unknown,
        Near,
        Outside,
        Inside,
    }
    let in_box = |t: &[Point3<f64>; 3]| Aabb::of_points(t).is_some_and(|tb| tb.intersects(&bounds));
    let mut side: Vec<Side> = tris
        .iter()
        .map(|t| {
            if !in_box(t) {
                Side::Outside
            } else if b.near_surface(t) {
                Side::Near
            } else {
                Side::Unknown
            }
        })
        .collect();
    let mut stack = Vec::new();
    for start in 0..tris.len() {
        if side[start] != Side::Unknown {
            continue;
        }
        // The stretch of non-near triangles around `start`; it is outside if it reaches one known
        // to be outside, else its first triangle's centre decides.
        let mut stretch = vec![start];
        let mut outside = false;
        side[start] = Side::Inside;
        stack.push(start);
        while let Some(t) = stack.pop() {
            for &n in &a.adjacent[t] {
                let n = n as usize;
                match side[n] {
                    Side::Unknown => {
                        side[n] = Side::Inside;
                        stretch.push(n);
                        stack.push(n);
                    }
                    Side::Outside => outside = true,
                    Side::Near | Side::Inside => {}
                }
            }
        }
        if !outside {
            let [p, q, r] = tris[start];
            let centre = Point3::from((p.coords + q.coords + r.coords) / 3.0);
            outside = !b.contains(&centre);
        }
        if outside {
            for t in stretch {
                side[t] = Side::Outside;
            }
        }
    }
    let mut best = Best::default();
    let mut corners = CornerCache::new(a);
    for ((tri, side), ids) in tris.iter().zip(&side).zip(&a.triangles) {
        if matches!(side, Side::Near | Side::Inside) {
            let mut known = corners.get(*ids);
            maximise_on_triangle(*tri, &field, resolution, floor, stop, &mut best, &mut known);
            corners.put(*ids, known);
            if best.value > stop {
                break;
            }
        }
    }
    match best.at {
        Some((p, q)) if best.value > 0.0 => {
            Penetration { depth: best.value, push: pose_b * (q - p) }
        }
        _ => Penetration::NONE,
    }
}

/// Whether two solids intersect at all (surfaces crossing or one inside the other), or may: two
/// solids whose surfaces come within [`SEPARATION`] of each other count as intersecting.
///
/// The surfaces meet when a triangle of `a` inside `b`'s box crosses `b`'s surface (the
/// separating-axis test of their triangles, in `f64`); parry's own test of two meshes (GJK on
/// pairs of triangles) calls many pairs millimetres apart intersecting, which cost a depth search
/// each.
pub fn intersects(a: &Solid, pose_a: &Isometry3<f64>, b: &Solid, pose_b: &Isometry3<f64>) -> bool {
    let (a_to_b, moved) = in_frame_of(a, pose_a, pose_b);
    meets(a, &a_to_b, &moved, b)
}

/// The transform from `a`'s frame at `pose_a` to the frame at `pose_b`, and `a`'s vertices moved
/// there (once, for every test of `a` against the solid at `pose_b`).
fn in_frame_of(
    a: &Solid,
    pose_a: &Isometry3<f64>,
    pose_b: &Isometry3<f64>,
) -> (Isometry3<f64>, Vec<Point3<f64>>) {
    let a_to_b = pose_b.inverse() * pose_a;
    let moved = a.vertices.iter().map(|v| a_to_b * v).collect();
    (a_to_b, moved)
}

/// [`intersects`] in `b`'s frame, with `a`'s vertices already moved there by `a_to_b`.
fn meets(a: &Solid, a_to_b: &Isometry3<f64>, moved: &[Point3<f64>], b: &Solid) -> bool {
    let bounds = b.aabb.loosened(1e-6);
    let Some(own) = Aabb::of_points(moved) else { return false };
    if !own.intersects(&bounds) {
        return false;
    }
    let crossing = a.triangles.iter().any(|t| {
        let tri = t.map(|i| moved[i as usize]);
        let (lo, hi) = (tri[0].inf(&tri[1]).inf(&tri[2]), tri[0].sup(&tri[1]).sup(&tri[2]));
        Aabb { min: lo, max: hi }.intersects(&bounds) && b.crosses(&tri)
    });
    // With no surfaces crossing, one solid is inside the other only if its box is inside the
    // other's (a corner outside the other's box is outside the other).
    let within = |inner: &Aabb, outer: &Aabb| outer.loosened(1e-6).contains(inner);
    crossing
        || (within(&own, &b.aabb) && moved.first().is_some_and(|v| b.contains(v)))
        || (within(&b.aabb, &own)
            && b.vertices.first().is_some_and(|v| a.contains(&(a_to_b.inverse() * v))))
}

/// The gap between two solids, metres, if it is at most `limit`: 0 when they touch or
/// interpenetrate (or their surfaces come within [`SEPARATION`]), else the distance between their
/// surfaces, in `f64`; `None` when the solids lie farther apart than `limit`.
///
/// Every pair of triangles whose boxes come within `limit` (then within the least distance found
/// so far) is measured: the distance of two triangles that do not cross is the least of their
/// corners' distances to the other triangle and their edges' distances to each other. (parry's
/// distance of two meshes, by GJK on pairs of triangles, gave 0 for stones 2.8 mm apart.)
pub fn gap_within(
    a: &Solid,
    pose_a: &Isometry3<f64>,
    b: &Solid,
    pose_b: &Isometry3<f64>,
    limit: f64,
) -> Option<f64> {
    let (a_to_b, moved) = in_frame_of(a, pose_a, pose_b);
    let own = Aabb::of_points(&moved)?;
    if !own.intersects(&b.aabb.loosened(limit.max(0.0))) {
        return None;
    }
    if meets(a, &a_to_b, &moved, b) {
        return Some(0.0);
    }
    least_over_triangle_pairs(
        a,
        &moved,
        b,
        limit,
        |bounds, reach| bounds.loosened(reach),
        |tri, other| Some(triangle_distance(tri, other)),
    )
}

/// How far solid `a` at `pose_a` can move straight down (world −z) before it touches `b` at
/// `pose_b`, metres, if at most `limit`: `Some(0.0)` when they already touch or intersect
/// ([`intersects`]), `None` when `a` can drop farther than `limit` without meeting `b`.
///
/// Exact in `f64` for polyhedra in translation: two triangles moving along a line first meet
/// where a corner of one reaches the other or an edge of one reaches an edge of the other, so the
/// drop is the least of those distances over the triangle pairs whose boxes, `a`'s swept down by
/// the drop found so far, meet.
pub fn drop_within(
    a: &Solid,
    pose_a: &Isometry3<f64>,
    b: &Solid,
    pose_b: &Isometry3<f64>,
    limit: f64,
) -> Option<f64> {
    let (a_to_b, moved) = in_frame_of(a, pose_a, pose_b);
    // World down, in b's frame.
    let down = pose_b.inverse_transform_vector(&-Vector3::z());
    let limit = limit.max(0.0);
    let swept = |bounds: &Aabb, reach: f64| {
        let end = Aabb { min: bounds.min + down * reach, max: bounds.max + down * reach };
        Aabb { min: bounds.min.inf(&end.min), max: bounds.max.sup(&end.max) }
    };
    let own = Aabb::of_points(&moved)?;
    if !swept(&own, limit).intersects(&b.aabb.loosened(1e-6)) {
        return None;
    }
    if meets(a, &a_to_b, &moved, b) {
        return Some(0.0);
    }
    least_over_triangle_pairs(a, &moved, b, limit, swept, |tri, other| {
        triangle_drop(tri, other, &down)
    })
}

/// The least value of `measure` over the pairs of a triangle of `a` (its vertices `moved` into
/// `b`'s frame) and one of `b`, if it is at most `limit`. `grow(box, reach)` is where a triangle
/// inside `box` can meet another with a value of at most `reach`: only the triangles of `b` whose
/// boxes meet it, for the least value found so far, are measured (`measure` gives `None` for a
/// pair with no value).
fn least_over_triangle_pairs(
    a: &Solid,
    moved: &[Point3<f64>],
    b: &Solid,
    limit: f64,
    grow: impl Fn(&Aabb, f64) -> Aabb,
    mut measure: impl FnMut(&[Point3<f64>; 3], &[Point3<f64>; 3]) -> Option<f64>,
) -> Option<f64> {
    let mut best = f64::INFINITY;
    for t in &a.triangles {
        let tri = t.map(|i| moved[i as usize]);
        let Some(bounds) = Aabb::of_points(tri) else { continue };
        let region = grow(&bounds, best.min(limit));
        if !region.intersects(&b.aabb.loosened(1e-6)) {
            continue;
        }
        b.any_triangle_meeting(&region, |leaf| {
            let other = b.triangles[leaf].map(|i| b.vertices[i as usize]);
            if let Some(value) = measure(&tri, &other) {
                best = best.min(value);
            }
            false
        });
    }
    (best <= limit).then_some(best)
}

/// [`gap_within`] for a solid and an axis-aligned box (a solid box, world frame).
pub fn gap_to_box_within(a: &Solid, pose: &Isometry3<f64>, aabb: &Aabb, limit: f64) -> Option<f64> {
    let cuboid = crate::mesh::TriMesh::cuboid(aabb.min, aabb.max);
    let solid = Solid::new(&ClosedMesh::new(cuboid).ok()?);
    gap_within(a, pose, &solid, &Isometry3::identity(), limit)
}

/// How far solid `a` at `pose` reaches below the plane `z = plane_z` (0 when it does not): exact,
/// a linear function over a polyhedron is lowest at a vertex.
pub fn below_plane(a: &Solid, pose: &Isometry3<f64>, plane_z: f64) -> Penetration {
    let lowest = a.vertices.iter().map(|v| pose * v).min_by(|p, q| p.z.total_cmp(&q.z));
    match lowest {
        Some(p) if p.z < plane_z => {
            Penetration { depth: plane_z - p.z, push: Vector3::new(0.0, 0.0, plane_z - p.z) }
        }
        _ => Penetration::NONE,
    }
}

/// How far solid `a` at `pose` reaches out of `region` (0 when it stays inside), with the push
/// back in along the region's inward normal at the deepest point.
pub fn breach(a: &Solid, pose: &Isometry3<f64>, region: &Region, resolution: f64) -> Penetration {
    breach_until(a, pose, region, resolution, f64::INFINITY)
}

/// Whether [`breach`] would report a depth beyond `limit`: the same search, ended as soon as it
/// finds a point further out than `limit`, so the answer is the full search's.
pub fn breaches_beyond(
    a: &Solid,
    pose: &Isometry3<f64>,
    region: &Region,
    resolution: f64,
    limit: f64,
) -> bool {
    breach_until(a, pose, region, resolution, limit).depth > limit
}

/// [`breach`], ended as soon as the depth found exceeds `stop`.
fn breach_until(
    a: &Solid,
    pose: &Isometry3<f64>,
    region: &Region,
    resolution: f64,
    stop: f64,
) -> Penetration {
    let mut best = Best::default();
    match region.shape() {
        RegionShape::Mesh(solid) => {
            let field = MeshField { solid, outside: true };
            let mut corners = CornerCache::new(a);
            for t in &a.triangles {
                let tri = t.map(|i| pose * a.vertices[i as usize]);
                let mut known = corners.get(*t);
                maximise_on_triangle(tri, &field, resolution, 0.0, stop, &mut best, &mut known);
                corners.put(*t, known);
                if best.value > stop {
                    break;
                }
            }
        }
        RegionShape::Shape(shape) if region.is_convex() => {
            // Outside a convex region the signed distance is convex: its maximum over the stone
            // is at a vertex.
            for v in &a.vertices {
                let p = pose * v;
                let value = shape.signed_distance(&p);
                if value > best.value {
                    best = Best { value, at: Some((p, p)) };
                }
            }
        }
        RegionShape::Shape(shape) => {
            let field = ShapeField { shape: shape.as_ref() };
            // A plain Lipschitz bound is slow on flat plateaus, so the resolution is at least
            // 0.1 mm here.
            for t in &a.triangles {
                let tri = t.map(|i| pose * a.vertices[i as usize]);
                let mut corners = [None; 3];
                maximise_on_triangle(
                    tri,
                    &field,
                    resolution.max(1e-4),
                    0.0,
                    stop,
                    &mut best,
                    &mut corners,
                );
                if best.value > stop {
                    break;
                }
            }
        }
    }
    match best.at {
        Some((p, _)) if best.value > 0.0 => {
            let normal = region.outward_normal(&p);
            Penetration { depth: best.value, push: -normal * best.value }
        }
        _ => Penetration::NONE,
    }
}

/// The best value found by a search, at a point with its witness (the nearest surface point).
#[derive(Clone, Copy, Debug, Default)]
struct Best {
    value: f64,
    at: Option<(Point3<f64>, Point3<f64>)>,
}

/// A 1-Lipschitz function to maximise over triangles, with an upper bound per triangle piece.
trait Field {
    /// The value at `p`, its witness point and a hint for [`Field::bound`]; `near` bounds the
    /// distance from `p` to the nearest witness (`f64::INFINITY`: unknown), which a field may use
    /// to search less, never to answer differently.
    fn value(&self, p: &Point3<f64>, near: f64) -> (f64, Point3<f64>, usize);
    /// An upper bound of the function over the triangle `tri`, given its value and hint at its
    /// centre.
    fn bound(&self, tri: &[Point3<f64>; 3], centre_value: f64, hint: usize) -> f64;
}

/// The depth below a mesh's surface (inside it), or with `outside` the distance out of it.
struct MeshField<'a> {
    solid: &'a Solid,
    outside: bool,
}

impl Field for MeshField<'_> {
    fn value(&self, p: &Point3<f64>, near: f64) -> (f64, Point3<f64>, usize) {
        let (depth, nearest, triangle) = self.solid.signed_depth_within(p, near);
        (if self.outside { -depth } else { depth }, nearest, triangle)
    }

    /// A piece that crosses no triangle of the surface lies on one side of it: on the side that
    /// does not count (the centre's value at most 0) it is bounded by 0. Otherwise: the distance
    /// to the surface is the minimum over its triangles of the (convex) distance to each, so over
    /// a piece it is at most the largest corner distance to any one triangle, the one nearest the
    /// centre.
    fn bound(&self, tri: &[Point3<f64>; 3], centre_value: f64, hint: usize) -> f64 {
        if centre_value <= 0.0 && !self.solid.crosses(tri) {
            return 0.0;
        }
        tri.iter().map(|p| self.solid.distance_to_triangle(hint, p)).fold(0.0, f64::max)
    }
}

/// A region's signed distance (positive outside).
struct ShapeField<'a> {
    shape: &'a (dyn cairn_voxel::Shape + Send + Sync),
}

impl Field for ShapeField<'_> {
    fn value(&self, p: &Point3<f64>, _near: f64) -> (f64, Point3<f64>, usize) {
        (self.shape.signed_distance(p), *p, 0)
    }

    fn bound(&self, _tri: &[Point3<f64>; 3], _centre_value: f64, _hint: usize) -> f64 {
        f64::INFINITY
    }
}

/// Branch and bound for the maximum of a 1-Lipschitz `field` over a triangle, raising `best` when
/// a point beats it. A piece is dropped when its bound (the centre's value plus the piece's
/// radius, or the field's own bound) cannot beat `best` (or 0) by more than `resolution`.
///
/// The search returns as soon as `best` exceeds `stop` (`f64::INFINITY`: never): up to then it is
/// the full search, so a caller that only asks whether the maximum exceeds `stop` gets the full
/// search's answer.
///
/// Corner values are computed once per point: the pieces of a split share their corners (the
/// parent's and the edge midpoints), and each is evaluated when the first piece that needs it is
/// split, exactly when the search without sharing would first evaluate it, so `best` sees the
/// same values in the same order.
///
/// `corners` holds the triangle's own corner values, when known (from a triangle sharing them),
/// and gets those this search computed.
fn maximise_on_triangle(
    tri: [Point3<f64>; 3],
    field: &dyn Field,
    resolution: f64,
    floor: f64,
    stop: f64,
    best: &mut Best,
    corners: &mut [Option<(f64, Point3<f64>)>; 3],
) {
    // Corner values by slot (value and witness), filled when first needed; the triangle's own
    // corners are slots 0, 1 and 2 (given back in `corners`, except after an early return).
    let mut slots: Vec<Option<(f64, Point3<f64>)>> = corners.to_vec();
    // Each piece with its parent's centre and the distance from there to the parent's witness:
    // the piece's centre is no farther from its own than that plus the step (1-Lipschitz).
    let mut stack = vec![(tri, [0usize, 1, 2], None)];
    while let Some(([a, b, c], ids, parent)) = stack.pop() {
        let centre = Point3::from((a.coords + b.coords + c.coords) / 3.0);
        let radius = [a, b, c].iter().map(|v| (v - centre).norm()).fold(0.0, f64::max);
        let near = parent.map_or(f64::INFINITY, |(from, reach): (Point3<f64>, f64)| {
            reach + (centre - from).norm()
        });
        let (value, witness, hint) = field.value(&centre, near);
        if value > best.value {
            *best = Best { value, at: Some((centre, witness)) };
            if best.value > stop {
                return;
            }
        }
        let limit = best.value.max(floor).max(0.0) + resolution;
        if value + radius <= limit || field.bound(&[a, b, c], value, hint) <= limit {
            continue;
        }
        // Corners too: the centres alone approach a sharp vertex only slowly.
        let reach = (witness - centre).norm();
        for (corner, id) in [a, b, c].into_iter().zip(ids) {
            let (value, witness) = *slots[id].get_or_insert_with(|| {
                let (value, witness, _) = field.value(&corner, reach + radius);
                (value, witness)
            });
            if value > best.value {
                *best = Best { value, at: Some((corner, witness)) };
                if best.value > stop {
                    return;
                }
            }
        }
        let (ab, bc, ca) = (
            Point3::from((a.coords + b.coords) / 2.0),
            Point3::from((b.coords + c.coords) / 2.0),
            Point3::from((c.coords + a.coords) / 2.0),
        );
        let [ia, ib, ic] = ids;
        let (iab, ibc, ica) = (slots.len(), slots.len() + 1, slots.len() + 2);
        slots.extend([None; 3]);
        let parent = Some((centre, reach));
        stack.extend([
            ([a, ab, ca], [ia, iab, ica], parent),
            ([ab, b, bc], [iab, ib, ibc], parent),
            ([ca, bc, c], [ica, ibc, ic], parent),
            ([ab, bc, ca], [iab, ibc, ica], parent),
        ]);
    }
    corners.copy_from_slice(&slots[..3]);
}

/// The corner values of one solid's triangles in one search over its surface, by vertex: a vertex
/// is a corner of several triangles, and its value is computed for the first one that needs it.
/// A later triangle's search would compute the same value and find it no better than `best`
/// (which only grows), so sharing it changes nothing but the time.
struct CornerCache {
    values: Vec<Option<(f64, Point3<f64>)>>,
}

impl CornerCache {
    fn new(solid: &Solid) -> CornerCache {
        CornerCache { values: vec![None; solid.vertices.len()] }
    }

    /// The known corner values of the triangle of vertices `ids`, for [`maximise_on_triangle`].
    fn get(&self, ids: [u32; 3]) -> [Option<(f64, Point3<f64>)>; 3] {
        ids.map(|i| self.values[i as usize])
    }

    /// Keeps the corner values [`maximise_on_triangle`] gave back for the triangle `ids`.
    fn put(&mut self, ids: [u32; 3], corners: [Option<(f64, Point3<f64>)>; 3]) {
        for (i, value) in ids.into_iter().zip(corners) {
            self.values[i as usize] = value;
        }
    }
}

/// A point in parry's `f32` vector type.
fn to_parry(p: &Point3<f64>) -> PVector {
    PVector::new(p.x as f32, p.y as f32, p.z as f32)
}

/// For each triangle, the triangles across its three edges.
fn adjacency(triangles: &[[u32; 3]]) -> Vec<[u32; 3]> {
    let mut by_edge: std::collections::HashMap<(u32, u32), u32> =
        std::collections::HashMap::with_capacity(triangles.len() * 3);
    for (idx, t) in triangles.iter().enumerate() {
        for e in 0..3 {
            by_edge.insert((t[e], t[(e + 1) % 3]), idx as u32);
        }
    }
    triangles
        .iter()
        .enumerate()
        .map(|(idx, t)| {
            // The neighbour runs the shared edge the other way; a mesh that is not closed (never
            // a `Solid`'s) would point at itself.
            std::array::from_fn(|e| {
                by_edge.get(&(t[(e + 1) % 3], t[e])).copied().unwrap_or(idx as u32)
            })
        })
        .collect()
}

/// The point of triangle `abc` nearest to `p` (Ericson, Real-Time Collision Detection, 5.1.5).
fn closest_on_triangle(
    p: &Point3<f64>,
    a: &Point3<f64>,
    b: &Point3<f64>,
    c: &Point3<f64>,
) -> Point3<f64> {
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(&ap), ac.dot(&ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return *a;
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(&bp), ac.dot(&bp));
    if d3 >= 0.0 && d4 <= d3 {
        return *b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return a + ab * (d1 / (d1 - d3));
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(&cp), ac.dot(&cp));
    if d6 >= 0.0 && d5 <= d6 {
        return *c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return a + ac * (d2 / (d2 - d6));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
    }
    let denom = 1.0 / (va + vb + vc);
    a + ab * (vb * denom) + ac * (vc * denom)
}

/// How far apart two triangles must be along a separating axis to count as apart in the tests
/// of whether surfaces cross or stones intersect ([`intersects`]), metres: far above the `f64`
/// rounding of the projections at the scale of a stone.
pub const SEPARATION: f64 = 1e-9;

/// Whether triangles `p` and `q` lie more than `margin` apart along one of the axes of the
/// separating-axis test for two triangles: their normals and the cross products of their edges.
/// An axis too short to be a direction is skipped, so the test errs only towards "not apart":
/// `true` means the triangles are certainly more than `margin` apart, `false` that they may touch
/// (two triangles that touch or cross have no separating axis at all).
fn triangles_apart(p: &[Point3<f64>; 3], q: &[Point3<f64>; 3], margin: f64) -> bool {
    let ep = [p[1] - p[0], p[2] - p[1], p[0] - p[2]];
    let eq = [q[1] - q[0], q[2] - q[1], q[0] - q[2]];
    let scale = ep.iter().chain(&eq).map(|e| e.norm_squared()).fold(0.0, f64::max);
    let gap = |axis: Vector3<f64>| {
        let len2 = axis.norm_squared();
        // An axis of (near-)parallel edges, or of a degenerate triangle, is no direction.
        if len2 <= 1e-24 * scale * scale {
            return false;
        }
        let span = |t: &[Point3<f64>; 3]| {
            let d = t.map(|v| axis.dot(&v.coords));
            (d[0].min(d[1]).min(d[2]), d[0].max(d[1]).max(d[2]))
        };
        let ((p0, p1), (q0, q1)) = (span(p), span(q));
        let apart = (q0 - p1).max(p0 - q1);
        apart > 0.0 && apart * apart > margin * margin * len2
    };
    gap(eq[0].cross(&eq[1]))
        || gap(ep[0].cross(&ep[1]))
        || ep.iter().any(|a| eq.iter().any(|b| gap(a.cross(b))))
}

/// The distance between two triangles that do not cross, in `f64`: the least distance of a corner
/// of one to the other, or of an edge of one to an edge of the other.
fn triangle_distance(p: &[Point3<f64>; 3], q: &[Point3<f64>; 3]) -> f64 {
    let mut best = f64::INFINITY;
    for v in p {
        best = best.min((closest_on_triangle(v, &q[0], &q[1], &q[2]) - v).norm());
    }
    for v in q {
        best = best.min((closest_on_triangle(v, &p[0], &p[1], &p[2]) - v).norm());
    }
    for i in 0..3 {
        for j in 0..3 {
            best = best.min(segment_distance(&p[i], &p[(i + 1) % 3], &q[j], &q[(j + 1) % 3]));
        }
    }
    best
}

/// How far triangle `p` moves along `dir` (a unit vector) before it first touches triangle `q`,
/// if it ever does: the least such distance of a corner of `p` onto `q`, a corner of `q` onto `p`
/// (backwards), and an edge of `p` onto an edge of `q`. Parallel cases are skipped, as their
/// contacts are also the corner ones.
fn triangle_drop(p: &[Point3<f64>; 3], q: &[Point3<f64>; 3], dir: &Vector3<f64>) -> Option<f64> {
    let mut best: Option<f64> = None;
    let mut keep = |d: f64| {
        if d >= 0.0 && best.is_none_or(|b| d < b) {
            best = Some(d);
        }
    };
    for v in p {
        if let Some(d) = ray_hits_triangle(v, dir, q) {
            keep(d);
        }
    }
    let back = -dir;
    for v in q {
        if let Some(d) = ray_hits_triangle(v, &back, p) {
            keep(d);
        }
    }
    let scale = p.iter().chain(q).map(|v| v.coords.norm_squared()).fold(1e-12, f64::max).sqrt();
    for i in 0..3 {
        let (p0, e1) = (p[i], p[(i + 1) % 3] - p[i]);
        for j in 0..3 {
            let (q0, e2) = (q[j], q[(j + 1) % 3] - q[j]);
            // p0 + s e1 + t dir = q0 + u e2, i.e. [e1, −e2, dir] (s, u, t) = q0 − p0 (Cramer).
            let n = (-e2).cross(dir);
            let det = e1.dot(&n);
            if det.abs() <= 1e-15 * e1.norm() * e2.norm().max(1e-300) || !det.is_finite() {
                continue;
            }
            let r = q0 - p0;
            let s = r.dot(&n) / det;
            let u = e1.dot(&r.cross(dir)) / det;
            let t = e1.dot(&(-e2).cross(&r)) / det;
            if (0.0..=1.0).contains(&s) && (0.0..=1.0).contains(&u) && t.is_finite() {
                // Rounding: a contact a hair behind the start is the start.
                keep(if t < 0.0 && t > -1e-12 * scale { 0.0 } else { t });
            }
        }
    }
    best
}

/// Where the ray `origin + t dir`, `t ≥ 0`, meets triangle `tri` (its boundary included): the
/// least such `t` (Möller and Trumbore); `None` when it misses or runs parallel to the plane.
fn ray_hits_triangle(
    origin: &Point3<f64>,
    dir: &Vector3<f64>,
    tri: &[Point3<f64>; 3],
) -> Option<f64> {
    let (e1, e2) = (tri[1] - tri[0], tri[2] - tri[0]);
    let h = dir.cross(&e2);
    let det = e1.dot(&h);
    if det.abs() <= 1e-15 * e1.norm() * e2.norm() || !det.is_finite() {
        return None;
    }
    let s = origin - tri[0];
    let beta = s.dot(&h) / det;
    if !(0.0..=1.0).contains(&beta) {
        return None;
    }
    let q = s.cross(&e1);
    let gamma = dir.dot(&q) / det;
    if gamma < 0.0 || beta + gamma > 1.0 {
        return None;
    }
    let t = e2.dot(&q) / det;
    (t >= 0.0).then_some(t)
}

/// The distance between segments `p1 q1` and `p2 q2` (Ericson, Real-Time Collision Detection,
/// 5.1.9).
fn segment_distance(p1: &Point3<f64>, q1: &Point3<f64>, p2: &Point3<f64>, q2: &Point3<f64>) -> f64 {
    let (d1, d2, r) = (q1 - p1, q2 - p2, p1 - p2);
    let (a, e, f) = (d1.norm_squared(), d2.norm_squared(), d2.dot(&r));
    let tiny = 1e-30;
    let (s, t) = if a <= tiny && e <= tiny {
        (0.0, 0.0)
    } else if a <= tiny {
        (0.0, (f / e).clamp(0.0, 1.0))
    } else {
        let c = d1.dot(&r);
        if e <= tiny {
            ((-c / a).clamp(0.0, 1.0), 0.0)
        } else {
            let b = d1.dot(&d2);
            let denom = a * e - b * b;
            let s = if denom > 0.0 { ((b * f - c * e) / denom).clamp(0.0, 1.0) } else { 0.0 };
            let t = (b * s + f) / e;
            if t < 0.0 {
                ((-c / a).clamp(0.0, 1.0), 0.0)
            } else if t > 1.0 {
                (((b - c) / a).clamp(0.0, 1.0), 1.0)
            } else {
                (s, t)
            }
        }
    };
    ((p1 + d1 * s) - (p2 + d2 * t)).norm()
}

#[cfg(test)]
mod tests;
