//! A stone's convex hull as rapier collides it, with support points found by hill climbing.
//!
//! parry's `ConvexPolyhedron` finds its support point in a direction (the vertex farthest along
//! it) by scanning every vertex. A scanned stone's hull has 106–207 vertices, and the narrow
//! phase asks for support points many times per contact pair and step: that scan was about a
//! quarter of a standing wall's planning time (GJK and the contact manifolds).
//!
//! [`ClimbingHull`] is the same polyhedron with the same answers, found faster: on a convex
//! hull, a vertex none of whose neighbours (along the hull triangulation's edges) lies farther
//! along a direction is the farthest of all, so a climb from a good starting vertex reaches it
//! in a few steps. The start is looked up in a cube map of the directions, each cell holding the
//! support vertex of its centre. Among vertices equally far (a face or edge square to the
//! direction) the climb returns the lowest index, as parry's scan does, so the two agree vertex
//! for vertex wherever `f32` rounding leaves the hull convex (checked on every shipped stone in
//! the tests). Every other query (the support polygons of the contact manifolds, mass
//! properties, ray casts, point projections) is the polyhedron's own, and so is the kind it
//! reports ([`Shape::as_typed_shape`]): rapier's sweeps of fast stones take a polyhedron's
//! vertices, and another kind would sweep them differently. Stones move bit for bit as before
//! (a test), a quarter of the time per support point, about 10 % off the local and global
//! checks of a limestone wall (benches/RESULTS.md). A polyhedron whose triangulation leaves a
//! point out stays parry's own.

use parry3d::bounding_volume::{Aabb, BoundingSphere};
use parry3d::mass_properties::MassProperties;
use parry3d::math::{Pose, Real, Vector};
use parry3d::query::{PointProjection, PointQuery, Ray, RayCast, RayIntersection};
use parry3d::shape::{
    ConvexPolyhedron, FeatureId, PolygonalFeature, PolygonalFeatureMap, Shape, ShapeType,
    SubShapeId, SupportMap, TypedShape,
};
use parry3d::utils::point_cloud_support_point_id;

/// Cells along each edge of a face of the cube map of starting vertices.
const CELLS: usize = 8;

/// A convex polyhedron whose support points are found by hill climbing (see the module).
#[derive(Clone, Debug)]
pub(crate) struct ClimbingHull {
    poly: ConvexPolyhedron,
    /// The neighbours of vertex `v` are `neighbours[first[v]..first[v + 1]]`.
    first: Vec<u32>,
    neighbours: Vec<u32>,
    /// The starting vertex of each cell of the cube map: face (axis × 2 + negative side), then
    /// row and column.
    starts: Vec<u32>,
    /// The polyhedron's mass properties at density 1, computed once: rapier's sweep of a fast
    /// stone asks for them (for the centroid) at every step it is fast, and the polyhedron
    /// integrates its whole triangulation for each answer.
    unit_mass: MassProperties,
}

impl ClimbingHull {
    /// The polyhedron `poly` with the hull triangulation it was made from (`triangles`, indices
    /// into its points); the polyhedron back when the triangulation does not join every point of
    /// it (a climb could never reach a point on no triangle).
    pub(crate) fn new(
        poly: ConvexPolyhedron,
        triangles: &[[u32; 3]],
    ) -> Result<ClimbingHull, Box<ConvexPolyhedron>> {
        let n = poly.points().len();
        if n == 0 || triangles.iter().flatten().any(|&v| v as usize >= n) {
            return Err(Box::new(poly));
        }
        let mut adjacent: Vec<Vec<u32>> = vec![Vec::new(); n];
        for t in triangles {
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                adjacent[a as usize].push(b);
                adjacent[b as usize].push(a);
            }
        }
        if adjacent.iter().any(Vec::is_empty) {
            return Err(Box::new(poly));
        }
        let mut first = Vec::with_capacity(n + 1);
        let mut neighbours = Vec::new();
        for list in &mut adjacent {
            list.sort_unstable();
            list.dedup();
            first.push(neighbours.len() as u32);
            neighbours.extend_from_slice(list);
        }
        first.push(neighbours.len() as u32);
        let points = poly.points();
        let starts = (0..6 * CELLS * CELLS)
            .map(|cell| point_cloud_support_point_id(cell_centre(cell), points) as u32)
            .collect();
        let unit_mass = poly.mass_properties(1.0);
        Ok(ClimbingHull { poly, first, neighbours, starts, unit_mass })
    }

    /// The polyhedron.
    #[cfg(test)]
    pub(crate) fn polyhedron(&self) -> &ConvexPolyhedron {
        &self.poly
    }

    /// The index of the support point towards `dir`: the lowest-index vertex farthest along it.
    pub(crate) fn support_id(&self, dir: Vector) -> usize {
        let points = self.poly.points();
        let mut at = self.starts[cell_of(dir)] as usize;
        let mut best = points[at].dot(dir);
        let tied = loop {
            let mut next = at;
            let mut next_best = best;
            let mut tied = false;
            for &v in self.around(at) {
                let dot = points[v as usize].dot(dir);
                if dot > next_best {
                    next_best = dot;
                    next = v as usize;
                } else if dot == best {
                    tied = true;
                }
            }
            if next == at {
                break tied;
            }
            at = next;
            best = next_best;
        };
        if tied { self.lowest_tied(at, best, dir) } else { at }
    }

    /// The lowest index among the vertices joined to `at` through vertices exactly as far along
    /// `dir` as it (`best`): the farthest face or edge, where parry's scan takes the first.
    fn lowest_tied(&self, at: usize, best: Real, dir: Vector) -> usize {
        let points = self.poly.points();
        let mut seen = vec![at as u32];
        let mut queue = vec![at as u32];
        while let Some(v) = queue.pop() {
            for &w in self.around(v as usize) {
                if points[w as usize].dot(dir) == best && !seen.contains(&w) {
                    seen.push(w);
                    queue.push(w);
                }
            }
        }
        seen.into_iter().min().map_or(at, |v| v as usize)
    }

    fn around(&self, v: usize) -> &[u32] {
        &self.neighbours[self.first[v] as usize..self.first[v + 1] as usize]
    }
}

/// The cube-map cell of direction `dir`: the face its largest component points through, then
/// where it crosses that face. A zero direction falls in some cell, and every vertex ties (the
/// climb then takes the lowest, as the scan does); a non-finite one too, and the climb stays at
/// that cell's start where the scan takes vertex 0 (neither answer means anything).
fn cell_of(dir: Vector) -> usize {
    let a = dir.abs();
    let (axis, major, u, v) = if a.x >= a.y && a.x >= a.z {
        (0, dir.x, dir.y, dir.z)
    } else if a.y >= a.z {
        (1, dir.y, dir.z, dir.x)
    } else {
        (2, dir.z, dir.x, dir.y)
    };
    let face = axis * 2 + usize::from(major < 0.0);
    let scale = 1.0 / major.abs();
    let index = |c: Real| {
        let t = (c * scale + 1.0) * 0.5 * CELLS as Real;
        if t.is_finite() { (t as usize).min(CELLS - 1) } else { 0 }
    };
    (face * CELLS + index(u)) * CELLS + index(v)
}

/// The direction through the centre of cube-map cell `cell` (the inverse of [`cell_of`]).
fn cell_centre(cell: usize) -> Vector {
    let (face, rest) = (cell / (CELLS * CELLS), cell % (CELLS * CELLS));
    let coord = |i: usize| (i as Real + 0.5) / CELLS as Real * 2.0 - 1.0;
    let (u, v) = (coord(rest / CELLS), coord(rest % CELLS));
    let major = if face % 2 == 0 { 1.0 } else { -1.0 };
    match face / 2 {
        0 => Vector::new(major, u, v),
        1 => Vector::new(v, major, u),
        _ => Vector::new(u, v, major),
    }
}

impl SupportMap for ClimbingHull {
    fn local_support_point(&self, dir: Vector) -> Vector {
        self.poly.points()[self.support_id(dir)]
    }
}

impl PolygonalFeatureMap for ClimbingHull {
    fn local_support_feature(&self, dir: Vector, out_feature: &mut PolygonalFeature) {
        self.poly.local_support_feature(dir, out_feature);
    }
}

impl RayCast for ClimbingHull {
    fn cast_local_ray_and_get_normal(
        &self,
        ray: &Ray,
        max_time_of_impact: Real,
        solid: bool,
    ) -> Option<RayIntersection> {
        self.poly.cast_local_ray_and_get_normal(ray, max_time_of_impact, solid)
    }
}

impl PointQuery for ClimbingHull {
    fn project_local_point(&self, point: Vector, solid: bool) -> PointProjection {
        self.poly.project_local_point(point, solid)
    }

    fn project_local_point_and_get_feature(&self, point: Vector) -> (PointProjection, FeatureId) {
        self.poly.project_local_point_and_get_feature(point)
    }
}

impl Shape for ClimbingHull {
    fn compute_local_aabb(&self) -> Aabb {
        self.poly.local_aabb()
    }

    fn compute_local_bounding_sphere(&self) -> BoundingSphere {
        self.poly.local_bounding_sphere()
    }

    /// From every vertex, as the polyhedron's: six climbs cost more than one pass over them.
    fn compute_aabb(&self, position: &Pose) -> Aabb {
        self.poly.aabb(position)
    }

    fn clone_dyn(&self) -> Box<dyn Shape> {
        Box::new(self.clone())
    }

    fn scale_dyn(&self, scale: Vector, num_subdivisions: u32) -> Option<Box<dyn Shape>> {
        self.poly.scale_dyn(scale, num_subdivisions)
    }

    /// The polyhedron's, kept for density 1 (the same value computed once).
    fn mass_properties(&self, density: Real) -> MassProperties {
        if density == 1.0 { self.unit_mass } else { self.poly.mass_properties(density) }
    }

    fn is_convex(&self) -> bool {
        true
    }

    fn shape_type(&self) -> ShapeType {
        ShapeType::Custom
    }

    /// The polyhedron itself: what matches on the shape's kind rather than asking for its
    /// support points (rapier's continuous collision sweeps of fast stones take its vertices)
    /// sees the very polyhedron parry would have.
    fn as_typed_shape(&self) -> TypedShape<'_> {
        TypedShape::ConvexPolyhedron(&self.poly)
    }

    fn ccd_thickness(&self) -> Real {
        self.poly.ccd_thickness()
    }

    fn ccd_angular_thickness(&self) -> Real {
        self.poly.ccd_angular_thickness()
    }

    fn as_support_map(&self) -> Option<&dyn SupportMap> {
        Some(self as &dyn SupportMap)
    }

    fn as_polygonal_feature_map(&self) -> Option<(&dyn PolygonalFeatureMap, Real)> {
        Some((self as &dyn PolygonalFeatureMap, 0.0))
    }

    fn feature_normal_at_point(
        &self,
        subshape: SubShapeId,
        feature: FeatureId,
        point: Vector,
    ) -> Option<Vector> {
        self.poly.feature_normal_at_point(subshape, feature, point)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Directions spread over the sphere (a golden-angle spiral) and the six axes, each also
    /// scaled, as the narrow phase passes them unnormalised.
    fn directions(n: usize) -> Vec<Vector> {
        let golden = std::f32::consts::PI * (3.0 - 5.0f32.sqrt());
        let mut dirs: Vec<Vector> = (0..n)
            .map(|i| {
                let z = 1.0 - 2.0 * (i as f32 + 0.5) / n as f32;
                let r = (1.0 - z * z).sqrt();
                let a = golden * i as f32;
                Vector::new(r * a.cos(), r * a.sin(), z) * (0.5 + (i % 7) as f32)
            })
            .collect();
        for axis in [Vector::X, Vector::Y, Vector::Z] {
            dirs.extend([axis, -axis]);
        }
        dirs
    }

    fn climbing(points: &[Vector]) -> ClimbingHull {
        let (poly, triangles, _) = crate::hull::triangulated_hull(points).expect("a hull");
        ClimbingHull::new(poly, &triangles).expect("a triangulation of its points")
    }

    #[test]
    fn every_cube_map_cell_is_where_its_centre_falls() {
        for cell in 0..6 * CELLS * CELLS {
            assert_eq!(cell_of(cell_centre(cell)), cell);
            assert_eq!(cell_of(cell_centre(cell) * 3.5), cell);
        }
        // Degenerate directions fall in some cell instead of panicking.
        for dir in [Vector::ZERO, Vector::splat(f32::NAN), Vector::new(f32::INFINITY, 0.0, 0.0)] {
            assert!(cell_of(dir) < 6 * CELLS * CELLS);
        }
    }

    /// The mass properties are the polyhedron's at every density, and a box's by hand: a
    /// 1 × 2 × 3 box at (1, 1, 1) has volume 6 and its centroid at (1.5, 2, 2.5).
    #[test]
    fn mass_properties_are_the_polyhedrons() {
        let corners: Vec<Vector> = (0..8)
            .map(|i| {
                Vector::new(
                    1.0 + (i & 1) as f32,
                    1.0 + 2.0 * ((i >> 1) & 1) as f32,
                    1.0 + 3.0 * (i >> 2) as f32,
                )
            })
            .collect();
        let hull = climbing(&corners);
        for density in [1.0, 2700.0, 0.25] {
            let (mine, poly) =
                (hull.mass_properties(density), hull.polyhedron().mass_properties(density));
            assert_eq!(format!("{mine:?}"), format!("{poly:?}"), "density {density}");
            assert!((mine.mass() - 6.0 * density).abs() < 1e-4 * density, "{}", mine.mass());
            assert!(
                (mine.local_com - Vector::new(1.5, 2.0, 2.5)).length() < 1e-5,
                "{}",
                mine.local_com
            );
        }
    }

    /// A triangulation that leaves a point out gives the polyhedron back: no climb reaches it.
    #[test]
    fn a_point_on_no_triangle_keeps_parrys_polyhedron() {
        let corners: Vec<Vector> = (0..8)
            .map(|i| Vector::new((i & 1) as f32, ((i >> 1) & 1) as f32, (i >> 2) as f32))
            .collect();
        let (poly, triangles, _) = crate::hull::triangulated_hull(&corners).expect("a hull");
        let without_corner_7: Vec<[u32; 3]> =
            triangles.iter().copied().filter(|t| !t.contains(&7)).collect();
        assert!(ClimbingHull::new(poly.clone(), &without_corner_7).is_err());
        assert!(ClimbingHull::new(poly, &triangles).is_ok());
    }

    /// A cube's faces, edges and corners face the axes: the scan takes the first of the tied
    /// vertices, and so must the climb, from any start.
    #[test]
    fn on_a_cube_the_climb_breaks_ties_as_the_scan_does() {
        let corners: Vec<Vector> = (0..8)
            .map(|i| Vector::new((i & 1) as f32, ((i >> 1) & 1) as f32, (i >> 2) as f32))
            .collect();
        let hull = climbing(&corners);
        let points = hull.polyhedron().points();
        for x in -1..=1 {
            for y in -1..=1 {
                for z in -1..=1 {
                    let dir = Vector::new(x as f32, y as f32, z as f32);
                    assert_eq!(
                        hull.support_id(dir),
                        point_cloud_support_point_id(dir, points),
                        "{dir}"
                    );
                }
            }
        }
    }

    /// On every shipped stone the climb finds parry's support vertex, the same index, in
    /// thousands of directions.
    #[test]
    fn on_every_shipped_stone_the_climb_finds_the_scans_vertex() {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/stones");
        let dirs = directions(2000);
        for (folder, scale) in [("limestone-132", 0.01), ("generated", 1.0)] {
            let source = cairn_planner::StockSource {
                pattern: root.join(folder).to_string_lossy().into_owned(),
                scale,
            };
            let stones = cairn_planner::load_stock(&source).expect("the stock").stones;
            for stone in &stones {
                let vertices: Vec<Vector> =
                    stone.mesh.vertices().iter().map(crate::convert::point_to_rapier).collect();
                let hull = climbing(&vertices);
                let points = hull.polyhedron().points();
                for &dir in &dirs {
                    assert_eq!(
                        hull.support_id(dir),
                        point_cloud_support_point_id(dir, points),
                        "{}: {dir}",
                        stone.name
                    );
                }
            }
        }
    }

    /// In rapier, stones with climbing hulls move exactly as with parry's polyhedra, bit for
    /// bit: stacked, tipping, and dropped fast enough for rapier's continuous collision sweeps
    /// (which take the polyhedron's vertices through its kind, not its support points).
    #[test]
    fn in_rapier_climbing_hulls_move_exactly_as_parrys_polyhedra() {
        use crate::scene::Scene;
        use cairn_planner::{Ground, PlacedStone};
        use nalgebra::{Isometry3, Translation3, UnitQuaternion};
        use parry3d::shape::SharedShape;

        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/stones");
        let source = cairn_planner::StockSource {
            pattern: root.join("limestone-132").to_string_lossy().into_owned(),
            scale: 0.01,
        };
        let stones = cairn_planner::load_stock(&source).expect("the stock").stones;
        // Earth's gravity and drops of up to 3.5 m: the last stones fall several centimetres a
        // step, past their own thickness, which is when rapier sweeps them.
        let config = crate::PhysicsConfig { gravity: 9.81, ..crate::PhysicsConfig::default() };
        let trajectories = |climb: bool| {
            let shape = |stone: &cairn_planner::Stone| {
                let vertices: Vec<Vector> =
                    stone.mesh.vertices().iter().map(crate::convert::point_to_rapier).collect();
                let (poly, triangles, _) =
                    crate::hull::triangulated_hull(&vertices).expect("a hull");
                if climb {
                    SharedShape::new(ClimbingHull::new(poly, &triangles).expect("a hull"))
                } else {
                    SharedShape::new(poly)
                }
            };
            let mut scene = Scene::new(&config);
            scene.add_ground(&Ground::plane(0.0), &config).expect("a ground");
            let base =
                PlacedStone { stone: &stones[0], pose: Isometry3::translation(0.0, 0.0, 0.03) };
            scene.add_fixed_stone(&base, shape(&stones[0]), &config);
            let mut bodies = Vec::new();
            for (k, stone) in stones[1..7].iter().enumerate() {
                let tilt = UnitQuaternion::from_euler_angles(0.3 * k as f64, 0.7, 0.2 * k as f64);
                let at = Translation3::new(
                    0.03 * k as f64 - 0.08,
                    0.02 * (k % 3) as f64,
                    0.12 + 0.7 * k as f64,
                );
                let placed = PlacedStone { stone, pose: Isometry3::from_parts(at, tilt) };
                bodies
                    .push(scene.add_dynamic_stone(&placed, shape(stone), &config).expect("a body"));
            }
            let mut out = Vec::new();
            for _ in 0..300 {
                scene.step().expect("a step");
                for &body in &bodies {
                    let rb = &scene.world.bodies[body];
                    out.push((rb.translation(), *rb.rotation()));
                }
            }
            let fell = bodies.iter().any(|&b| scene.world.bodies[b].translation().z < 0.05);
            (out, fell)
        };
        let (parry, fell) = trajectories(false);
        assert!(fell, "the drop should reach the ground, past the fixed stone");
        let (climbing, _) = trajectories(true);
        assert!(parry == climbing, "the trajectories differ");
    }
}
