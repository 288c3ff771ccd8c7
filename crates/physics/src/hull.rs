//! Convex hulls that parry can collide: built from a stone's vertices, checked, and built again
//! from fewer, spaced-out vertices when the first one is unsound.
//!
//! parry's `ConvexPolyhedron::from_convex_mesh` merges neighbouring hull triangles whose normals
//! are within about 1.5° (`1 − n₁·n₂ ≤ √ε` in `f32`) into one polygonal face. On a smooth, densely
//! meshed stone (a sphere subdivided into 20 000 triangles: neighbouring facets 1.2° apart) every
//! edge qualifies, the merged "faces" run round the stone and are dropped as degenerate, and the
//! polyhedron is left with no face at all: rapier's first contact with it indexes `faces[0]` and
//! panics (`convex_polyhedron.rs:947: index out of bounds`). A milder case keeps a few faces that
//! bend far out of their plane, which gives wrong contact normals without a panic.
//!
//! [`triangulated_hull`] therefore checks the polyhedron ([`check`]: faces, planarity, convexity, the
//! faces covering the hull's whole surface) and, when it is unsound, builds it again from a
//! subset of the hull's vertices at least `spacing` apart, for growing spacings: farther-apart
//! vertices make facets meet at larger angles, which parry keeps apart. Every dropped vertex lies
//! within `spacing` of a kept one, so the simplified hull lies within `spacing` of the full one
//! (on a curved surface of radius r much closer: about spacing²/8r, 0.05 mm for a 0.1 m ball at
//! the 6 mm that fixes it). A hull that is sound at once is the one parry builds from all the
//! vertices, unchanged.

use std::collections::HashMap;

use parry3d::math::Vector;
use parry3d::shape::ConvexPolyhedron;

/// How far a face's vertices may lie from its plane, as a fraction of the face's size: 0.15, a
/// bend of about 8.5°. parry's merging of near-coplanar triangles bends the faces of real stones
/// too (up to 0.081 in the shipped stocks), a chain of merges that runs round a curved stone far
/// more.
const PLANARITY: f32 = 0.15;
/// How far a hull vertex may lie above a face's plane, as a fraction of the hull's largest extent
/// (`f32` rounding; every true hull vertex is below every hull triangle's plane).
const CONVEXITY: f32 = 1e-4;
/// How far the faces' summed area may be from the hull's surface area (relative): the bent
/// faces of the shipped stones give 0.986 to 1.10, faces lost in the merging much less.
const AREA_TOLERANCE: f32 = 0.2;
/// The vertex spacings tried after the full hull, as fractions of its largest extent, finest
/// first.
const SPACINGS: [f32; 6] =
    [1.0 / 256.0, 1.0 / 128.0, 1.0 / 64.0, 1.0 / 32.0, 1.0 / 16.0, 1.0 / 8.0];

/// A sound convex hull of `points` and the vertex spacing it was built at (`None`: from every
/// point, as parry builds it), or `None` when no spacing gives one (degenerate points).
#[cfg(test)]
pub(crate) fn convex_hull(points: &[Vector]) -> Option<(ConvexPolyhedron, Option<f32>)> {
    triangulated_hull(points).map(|(poly, _, spacing)| (poly, spacing))
}

/// A sound convex hull of `points`, with the hull triangulation the polyhedron was made from
/// (indices into its points: every edge of the hull, where parry's polygonal faces have merged
/// some away) and the vertex spacing it was built at (`None`: from every point, as parry builds
/// it); `None` when no spacing gives one (degenerate points).
pub(crate) fn triangulated_hull(
    points: &[Vector],
) -> Option<(ConvexPolyhedron, Vec<[u32; 3]>, Option<f32>)> {
    let (hull_points, _) = match build(points) {
        Some(Built { poly, hull_points, hull_triangles }) => {
            if check(&poly, &hull_points, &hull_triangles).is_ok() {
                return Some((poly, hull_triangles, None));
            }
            (hull_points, hull_triangles)
        }
        None => (points.to_vec(), Vec::new()),
    };
    let extent = largest_extent(&hull_points);
    if !(extent.is_finite() && extent > 0.0) {
        return None;
    }
    SPACINGS.iter().find_map(|&fraction| {
        let spacing = fraction * extent;
        let subset = spaced(&hull_points, spacing);
        let built = build(&subset)?;
        check(&built.poly, &built.hull_points, &built.hull_triangles).is_ok().then_some((
            built.poly,
            built.hull_triangles,
            Some(spacing),
        ))
    })
}

/// A polyhedron with the hull triangulation it was made from.
struct Built {
    poly: ConvexPolyhedron,
    hull_points: Vec<Vector>,
    hull_triangles: Vec<[u32; 3]>,
}

/// parry's hull of `points` (the same steps as `ConvexPolyhedron::from_convex_hull`), keeping
/// the triangulation for [`check`]; `None` when parry refuses the points or panics on them.
fn build(points: &[Vector]) -> Option<Built> {
    if points.iter().any(|p| !p.is_finite()) {
        return None;
    }
    // `from_convex_mesh` asserts on some inconsistent inputs: that is an unsound hull, not a
    // reason to end the run.
    std::panic::catch_unwind(|| {
        let (hull_points, hull_triangles) =
            parry3d::transformation::try_convex_hull(points).ok()?;
        let poly = ConvexPolyhedron::from_convex_mesh(hull_points.clone(), &hull_triangles)?;
        Some(Built { poly, hull_points, hull_triangles })
    })
    .ok()
    .flatten()
}

/// What is wrong with a polyhedron.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum HullDefect {
    /// Fewer than four faces (none at all is what panics in rapier).
    TooFewFaces(usize),
    /// A face with fewer than three vertices or a non-unit normal.
    BadFace(usize),
    /// A face's vertices lie this far from its plane, relative to the face's size.
    NotPlanar(f32),
    /// A hull vertex lies this far (metres) above a face's plane.
    NotConvex(f32),
    /// The faces' area is this fraction of the hull's surface area.
    MissingArea(f32),
}

/// Checks the polyhedron parry built from the hull triangulation `(points, triangles)`: at least
/// four faces, each with three or more vertices and a unit normal, each planar to [`PLANARITY`]
/// of its size and with every point below it to [`CONVEXITY`] of the largest extent, and
/// together as large as the hull's surface to [`AREA_TOLERANCE`].
pub(crate) fn check(
    poly: &ConvexPolyhedron,
    points: &[Vector],
    triangles: &[[u32; 3]],
) -> Result<(), HullDefect> {
    let faces = poly.faces();
    if faces.len() < 4 {
        return Err(HullDefect::TooFewFaces(faces.len()));
    }
    let tolerance = CONVEXITY * largest_extent(points);
    let all = poly.points();
    let loops = poly.vertices_adj_to_face();
    let mut face_area = 0.0f64;
    for (index, face) in faces.iter().enumerate() {
        let first = face.first_vertex_or_edge as usize;
        let count = face.num_vertices_or_edges as usize;
        let normal = face.normal;
        if count < 3 || !normal.is_finite() || (normal.length() - 1.0).abs() >= 1e-3 {
            return Err(HullDefect::BadFace(index));
        }
        let corner: Vec<Vector> =
            loops[first..first + count].iter().map(|&v| all[v as usize]).collect();
        let origin = corner[0];
        let off_plane = corner.iter().map(|v| (*v - origin).dot(normal).abs()).fold(0.0, f32::max);
        let size = corner.iter().map(|v| v.distance(origin)).fold(0.0, f32::max);
        if off_plane > PLANARITY * size {
            return Err(HullDefect::NotPlanar(off_plane / size));
        }
        let above = all.iter().map(|v| (*v - origin).dot(normal)).fold(0.0, f32::max);
        if above > tolerance {
            return Err(HullDefect::NotConvex(above));
        }
        // Newell's area of the face's loop.
        let mut twice = Vector::ZERO;
        for k in 0..count {
            twice += (corner[k] - origin).cross(corner[(k + 1) % count] - origin);
        }
        face_area += f64::from(0.5 * twice.length());
    }
    let hull_area: f64 = triangles
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| points[i as usize]);
            f64::from(0.5 * (b - a).cross(c - a).length())
        })
        .sum();
    let ratio = (face_area / hull_area) as f32;
    if !(ratio.is_finite() && (ratio - 1.0).abs() <= AREA_TOLERANCE) {
        return Err(HullDefect::MissingArea(ratio));
    }
    Ok(())
}

/// The largest edge of the points' bounding box (0 for none).
fn largest_extent(points: &[Vector]) -> f32 {
    let Some(first) = points.first() else { return 0.0 };
    let (lo, hi) = points.iter().fold((*first, *first), |(lo, hi), p| (lo.min(*p), hi.max(*p)));
    (hi - lo).max_element()
}

/// A subset of `points` no two closer than `spacing`, every other point within `spacing` of one
/// of them: the points farthest from their mean are taken first (ties by index), so the subset
/// keeps the hull's extreme vertices.
pub(crate) fn spaced(points: &[Vector], spacing: f32) -> Vec<Vector> {
    let mean = points.iter().fold(Vector::ZERO, |s, p| s + *p) / points.len().max(1) as f32;
    let mut order: Vec<usize> = (0..points.len()).collect();
    order.sort_by(|&a, &b| {
        let (da, db) = (points[a].distance_squared(mean), points[b].distance_squared(mean));
        db.total_cmp(&da).then(a.cmp(&b))
    });
    let cell = |p: Vector| -> [i64; 3] {
        let c = (p - mean) / spacing;
        [c.x.floor() as i64, c.y.floor() as i64, c.z.floor() as i64]
    };
    let mut grid: HashMap<[i64; 3], Vec<Vector>> = HashMap::new();
    let mut kept = Vec::new();
    let spacing_sq = spacing * spacing;
    for index in order {
        let p = points[index];
        let [x, y, z] = cell(p);
        let near = (-1..=1).any(|dx| {
            (-1..=1).any(|dy| {
                (-1..=1).any(|dz| {
                    grid.get(&[x + dx, y + dy, z + dz])
                        .is_some_and(|q| q.iter().any(|q| q.distance_squared(p) < spacing_sq))
                })
            })
        });
        if !near {
            grid.entry([x, y, z]).or_default().push(p);
            kept.push(p);
        }
    }
    kept
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Points on a sphere: a Fibonacci lattice of `n` points, radius `r`.
    fn sphere_points(n: usize, r: f32) -> Vec<Vector> {
        let golden = std::f32::consts::PI * (3.0 - 5f32.sqrt());
        (0..n)
            .map(|k| {
                let z = 1.0 - 2.0 * (k as f32 + 0.5) / n as f32;
                let rho = (1.0 - z * z).sqrt();
                let phi = golden * k as f32;
                Vector::new(rho * phi.cos(), rho * phi.sin(), z) * r
            })
            .collect()
    }

    /// The largest distance of a point above the polyhedron's face planes (how far outside).
    fn outside(poly: &ConvexPolyhedron, p: Vector) -> f32 {
        let loops = poly.vertices_adj_to_face();
        poly.faces()
            .iter()
            .map(|f| {
                let origin = poly.points()[loops[f.first_vertex_or_edge as usize] as usize];
                (p - origin).dot(f.normal)
            })
            .fold(f32::NEG_INFINITY, f32::max)
    }

    #[test]
    fn a_dense_sphere_gets_a_sound_hull_close_to_every_point() {
        let points = sphere_points(20_000, 0.1);
        // parry's own polyhedron of these points has no face (this is what panicked in rapier).
        let direct = build(&points).expect("parry builds something");
        assert_eq!(direct.poly.faces().len(), 0);
        assert_eq!(
            check(&direct.poly, &direct.hull_points, &direct.hull_triangles),
            Err(HullDefect::TooFewFaces(0))
        );
        let (poly, spacing) = convex_hull(&points).expect("a sound hull");
        let spacing = spacing.expect("built from spaced-out vertices");
        assert!(spacing <= 0.2 / 16.0, "spacing {spacing}");
        // Every input point is within the spacing of the simplified hull, and on a sphere much
        // closer: a hull triangle of kept points has a circumradius of at most the spacing (the
        // covering radius), so its plane is within spacing²/(2r) of the sphere; doubled for the
        // bend of parry's merged faces.
        let sagitta = 2.0 * spacing * spacing / (2.0 * 0.1);
        let worst = points.iter().map(|p| outside(&poly, *p)).fold(0.0, f32::max);
        assert!(worst <= sagitta.min(spacing), "{worst} m outside (spacing {spacing})");
    }

    #[test]
    fn a_sound_hull_is_parrys_own() {
        // A box with a bumped top: few, well separated faces.
        let mut points: Vec<Vector> = (0..8)
            .map(|i| {
                Vector::new(
                    (i & 1) as f32 * 0.3,
                    ((i >> 1) & 1) as f32 * 0.2,
                    (i >> 2) as f32 * 0.1,
                )
            })
            .collect();
        points.push(Vector::new(0.15, 0.1, 0.13));
        let (poly, spacing) = convex_hull(&points).expect("a hull");
        assert_eq!(spacing, None);
        let parry = ConvexPolyhedron::from_convex_hull(&points).expect("parry's hull");
        assert_eq!(poly.points(), parry.points());
        assert_eq!(poly.faces().len(), parry.faces().len());
    }

    #[test]
    fn spaced_points_cover_and_are_apart() {
        let points = sphere_points(2_000, 1.0);
        let spacing = 0.1;
        let kept = spaced(&points, spacing);
        assert!(kept.len() < points.len() && kept.len() > 100, "{}", kept.len());
        // By brute force: kept points pairwise at least `spacing` apart, every point within it.
        for (a, p) in kept.iter().enumerate() {
            for q in &kept[a + 1..] {
                assert!(p.distance(*q) >= spacing, "{p} {q}");
            }
        }
        for p in &points {
            assert!(kept.iter().any(|q| q.distance(*p) < spacing), "{p} uncovered");
        }
    }

    #[test]
    fn degenerate_points_have_no_hull() {
        let flat: Vec<Vector> =
            (0..20).map(|i| Vector::new(i as f32, (i * i % 7) as f32, 0.0)).collect();
        assert!(convex_hull(&flat).is_none());
    }

    /// The shipped stocks' stones (scanned limestone, generated stones) have sound hulls as parry
    /// builds them: their colliders, and so every planned layout, are what they were before the
    /// check.
    #[test]
    fn shipped_stones_keep_parrys_own_hull() {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/stones");
        for (folder, scale) in [("limestone-132", 0.01), ("generated", 1.0)] {
            let source = cairn_planner::StockSource {
                pattern: root.join(folder).to_string_lossy().into_owned(),
                scale,
            };
            let stones = cairn_planner::load_stock(&source).expect("the stock").stones;
            assert!(stones.len() > 100, "{folder}");
            for stone in &stones {
                let points: Vec<Vector> =
                    stone.mesh.vertices().iter().map(crate::convert::point_to_rapier).collect();
                let built = build(&points).expect("parry's hull");
                let verdict = check(&built.poly, &built.hull_points, &built.hull_triangles);
                assert_eq!(verdict, Ok(()), "{folder}/{}", stone.name);
            }
        }
    }
}
