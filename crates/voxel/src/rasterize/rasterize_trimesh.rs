//! Solid rasterization of closed triangle meshes by vertical ray casting.
//!
//! A voxel is set iff its centre is inside the mesh, up to the quantization below. One vertical
//! ray is cast through the centre of every `(i, j)` column; each triangle whose projection onto
//! the x-y plane contains the ray yields one crossing height, and the voxels between the sorted
//! crossings are filled by parity.
//!
//! Robustness: vertex coordinates are snapped to a fixed-point lattice of 2⁻¹⁶ voxel (relative
//! to the grid, with column centres on lattice points), the 2D point-in-triangle test uses exact
//! integer edge functions, and ties (a ray through an edge or a vertex) are broken by symbolic
//! perturbation: the voxel centre is treated as the point `(x + ε², y + ε³, z + ε)` for an
//! infinitesimal ε > 0. Every shared edge is therefore evaluated identically by its two triangles and a ray
//! crosses a closed surface an even number of times, whatever the alignment. A voxel centre on a
//! face of the snapped mesh counts as inside iff the perturbed centre is (a box `[a, b]` whose
//! faces lie on voxel centres keeps the centres in `[a, b)` along each axis). A column with an odd
//! number of crossings (open mesh) ignores its last crossing.
//!
//! **Accuracy.** The set is exact for the *snapped* mesh, not for the given one: snapping moves
//! each vertex by at most half a lattice step per axis, so the snapped surface can lie up to
//! `√3·2⁻¹⁷ ≈ 1.32·10⁻⁵` voxel from the given one. A voxel whose centre lies farther than
//! [`RASTER_TOLERANCE_VOXELS`]` · τ` (2⁻¹⁶ voxel) from the given mesh's surface is classified
//! exactly (set iff its centre is inside); one whose centre lies closer may go either way. The
//! bound covers the snapping and the `f64` rounding of the snap and of the crossing heights; its
//! derivation is at [`RASTER_TOLERANCE_VOXELS`].

use nalgebra::{Isometry3, Point3};

use crate::{BitGrid, VoxelError};

/// Fixed-point scale: lattice points per voxel.
const FIX: f64 = 65536.0;
/// Largest absolute fixed-point coordinate accepted (2²⁸ voxels from the grid origin; the bound
/// [`RASTER_TOLERANCE_VOXELS`] relies on it).
const FIX_LIMIT: f64 = (1u64 << 44) as f64;

/// Distance from the mesh surface, in voxels (multiply by τ for metres), beyond which
/// [`rasterize_trimesh`] classifies a voxel centre exactly: 2⁻¹⁶ voxel, one lattice step.
///
/// Derivation (u = 2⁻⁵³, the `f64` unit roundoff; M ≤ 2²⁸ the largest vertex coordinate in
/// voxels from the grid origin, enforced by the vertex range check):
/// * the snap `((c − c₀)/τ − ½)·2¹⁶`, rounded to an integer, is within `2⁻¹⁷ + 4u(M + 1)` voxel
///   of the exact value per axis, so a snapped vertex, and with it (by linear interpolation)
///   every point of a snapped triangle, lies within `δ = √3·(2⁻¹⁷ + 4u(M + 1)) < 1.76·2⁻¹⁷`
///   voxel of the given one. Moving the vertices continuously from given to snapped never puts
///   a surface point on a centre that lies farther than δ from the given surface, so the winding
///   number, and inside-ness, of that centre is the same for both meshes;
/// * the 2D ray–triangle test is exact (integers); the crossing height `z = a_z + (w_b·Δz_b +
///   w_c·Δz_c)/w` (barycentric weights in [0, 1]) is computed in `f64` with an error below
///   `21u·M < 0.09·2⁻¹⁷` voxel, which cannot flip a centre farther than that from the snapped
///   surface (its vertical distance to any crossing is at least its distance to the surface).
///
/// So a centre farther than `δ + 0.09·2⁻¹⁷ < 2·2⁻¹⁷` voxel from the given surface is set iff it
/// is inside the given mesh. (For a convex mesh the largest signed distance to the face planes
/// never exceeds the distance to the surface in magnitude, so it may stand in for the latter.)
pub const RASTER_TOLERANCE_VOXELS: f64 = 1.0 / FIX;

/// Rasterizes the closed triangle mesh `(vertices, triangles)`, posed by `pose` (vertices in the
/// mesh's own frame, metres), into `grid`: every voxel whose centre lies inside the posed mesh is
/// set (OR: voxels already set stay set), exactly for every centre farther than
/// [`RASTER_TOLERANCE_VOXELS`]` · τ` from the surface (see the module documentation). Parts of
/// the mesh outside the grid are ignored.
///
/// The mesh should be closed (watertight); its orientation does not matter. See the module
/// documentation for the exact rule on centres that lie on the surface.
///
/// # Errors
/// [`VoxelError::VertexIndexOutOfRange`] for a bad triangle,
/// [`VoxelError::NonFiniteVertex`] for a vertex that is not finite (or lies more than 2²⁸
/// voxels from the grid origin along some axis). The grid is unchanged on error.
pub fn rasterize_trimesh(
    grid: &mut BitGrid,
    vertices: &[Point3<f64>],
    triangles: &[[u32; 3]],
    pose: &Isometry3<f64>,
) -> Result<(), VoxelError> {
    let posed: Vec<Point3<f64>> = vertices.iter().map(|v| pose * v).collect();
    rasterize_posed(grid, &posed, triangles)
}

/// A vertex in grid-local fixed point: x, y on the lattice (column centres at multiples of
/// [`FIX`]), z in voxel units with centres at integers.
#[derive(Clone, Copy)]
struct LocalVertex {
    x: i64,
    y: i64,
    z: f64,
}

/// Checks the triangle indices.
pub(crate) fn check_triangles(triangles: &[[u32; 3]], n_vertices: usize) -> Result<(), VoxelError> {
    for (t, tri) in triangles.iter().enumerate() {
        for &v in tri {
            if v as usize >= n_vertices {
                return Err(VoxelError::VertexIndexOutOfRange {
                    triangle: t,
                    vertex: v,
                    n_vertices,
                });
            }
        }
    }
    Ok(())
}

/// Rasterizes an already posed mesh (world coordinates, metres) into `grid`.
pub(crate) fn rasterize_posed(
    grid: &mut BitGrid,
    posed: &[Point3<f64>],
    triangles: &[[u32; 3]],
) -> Result<(), VoxelError> {
    check_triangles(triangles, posed.len())?;
    let spec = *grid.spec();
    let inv = 1.0 / spec.voxel_size;
    let snap = |c: f64, c0: f64| ((c - c0) * inv - 0.5) * FIX;
    let mut local = Vec::with_capacity(posed.len());
    for (index, p) in posed.iter().enumerate() {
        let (x, y, z) = (
            snap(p.x, spec.origin.x).round(),
            snap(p.y, spec.origin.y).round(),
            snap(p.z, spec.origin.z).round(),
        );
        if !(x.abs() <= FIX_LIMIT && y.abs() <= FIX_LIMIT && z.abs() <= FIX_LIMIT) {
            return Err(VoxelError::NonFiniteVertex { index });
        }
        local.push(LocalVertex { x: x as i64, y: y as i64, z: z / FIX });
    }
    let [nx, ny, nz] = spec.dims;
    let fix = FIX as i64;
    // (column, first voxel index at or above the crossing)
    let mut crossings: Vec<(u32, u32)> = Vec::new();
    for tri in triangles {
        let [a, b, c] = tri.map(|v| local[v as usize]);
        let min_x = a.x.min(b.x).min(c.x);
        let max_x = a.x.max(b.x).max(c.x);
        let min_y = a.y.min(b.y).min(c.y);
        let max_y = a.y.max(b.y).max(c.y);
        let i0 = min_x.div_euclid(fix) + i64::from(min_x.rem_euclid(fix) != 0);
        let i1 = max_x.div_euclid(fix);
        let j0 = min_y.div_euclid(fix) + i64::from(min_y.rem_euclid(fix) != 0);
        let j1 = max_y.div_euclid(fix);
        let (i0, i1) = (i0.max(0), i1.min(nx as i64 - 1));
        let (j0, j1) = (j0.max(0), j1.min(ny as i64 - 1));
        if i0 > i1 || j0 > j1 {
            continue;
        }
        for i in i0..=i1 {
            for j in j0..=j1 {
                let s = (i * fix, j * fix);
                // Edge opposite each vertex.
                let (wa, sa) = edge(b, c, s);
                let (wb, sb) = edge(c, a, s);
                let (wc, sc) = edge(a, b, s);
                if sa == 0 || sa != sb || sb != sc {
                    continue;
                }
                let w = (wa + wb + wc) as f64;
                if w == 0.0 {
                    continue;
                }
                let z = a.z + ((wb as f64) * (b.z - a.z) + (wc as f64) * (c.z - a.z)) / w;
                let kc = z.ceil().clamp(0.0, nz as f64) as u32;
                crossings.push(((i as usize * ny + j as usize) as u32, kc));
            }
        }
    }
    crossings.sort_unstable();
    for run in crossings.chunk_by(|p, q| p.0 == q.0) {
        let col = run[0].0 as usize;
        let (i, j) = (col / ny, col % ny);
        let words = grid.column_mut(i, j);
        for pair in run.chunks_exact(2) {
            crate::grid::bit_grid::set_bit_range(words, pair[0].1 as usize, pair[1].1 as usize);
        }
    }
    Ok(())
}

/// Exact edge function of the directed edge `p → q` at the ray point `s` (all fixed point), and
/// the sign (±1, 0 only for a degenerate edge) it has at the symbolically perturbed point
/// `s + (ε, ε²)` (the x-y part of the module's `(ε², ε³)`, rescaled). The value is computed from the lexicographically ordered endpoints, so the two
/// directions of an edge give exactly opposite results.
#[inline]
fn edge(p: LocalVertex, q: LocalVertex, s: (i64, i64)) -> (i128, i32) {
    let flip = (p.x, p.y) > (q.x, q.y);
    let (p, q) = if flip { (q, p) } else { (p, q) };
    let dx = i128::from(q.x - p.x);
    let dy = i128::from(q.y - p.y);
    let f0 = dx * i128::from(s.1 - p.y) - dy * i128::from(s.0 - p.x);
    // f(ε) = f0 − dy·ε + dx·ε²
    let sign = if f0 != 0 {
        f0.signum() as i32
    } else if dy != 0 {
        -(dy.signum() as i32)
    } else {
        dx.signum() as i32
    };
    if flip { (-f0, -sign) } else { (f0, sign) }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::GridSpec;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};

    /// An axis-aligned box mesh with outward triangles.
    pub(crate) fn box_mesh(
        min: Point3<f64>,
        max: Point3<f64>,
    ) -> (Vec<Point3<f64>>, Vec<[u32; 3]>) {
        let v = (0..8)
            .map(|n| {
                Point3::new(
                    if n & 1 == 0 { min.x } else { max.x },
                    if n & 2 == 0 { min.y } else { max.y },
                    if n & 4 == 0 { min.z } else { max.z },
                )
            })
            .collect();
        let t = vec![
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
        (v, t)
    }

    /// Icosphere of radius r (outward), `levels` subdivisions.
    pub(crate) fn icosphere(r: f64, levels: usize) -> (Vec<Point3<f64>>, Vec<[u32; 3]>) {
        let p = (1.0 + 5f64.sqrt()) / 2.0;
        let mut v: Vec<Vector3<f64>> = [
            [-1.0, p, 0.0],
            [1.0, p, 0.0],
            [-1.0, -p, 0.0],
            [1.0, -p, 0.0],
            [0.0, -1.0, p],
            [0.0, 1.0, p],
            [0.0, -1.0, -p],
            [0.0, 1.0, -p],
            [p, 0.0, -1.0],
            [p, 0.0, 1.0],
            [-p, 0.0, -1.0],
            [-p, 0.0, 1.0],
        ]
        .iter()
        .map(|a| Vector3::new(a[0], a[1], a[2]).normalize())
        .collect();
        let mut t: Vec<[u32; 3]> = vec![
            [0, 11, 5],
            [0, 5, 1],
            [0, 1, 7],
            [0, 7, 10],
            [0, 10, 11],
            [1, 5, 9],
            [5, 11, 4],
            [11, 10, 2],
            [10, 7, 6],
            [7, 1, 8],
            [3, 9, 4],
            [3, 4, 2],
            [3, 2, 6],
            [3, 6, 8],
            [3, 8, 9],
            [4, 9, 5],
            [2, 4, 11],
            [6, 2, 10],
            [8, 6, 7],
            [9, 8, 1],
        ];
        for _ in 0..levels {
            let mut cache = std::collections::HashMap::new();
            let mut mid = |a: u32, b: u32, v: &mut Vec<Vector3<f64>>| -> u32 {
                let key = (a.min(b), a.max(b));
                *cache.entry(key).or_insert_with(|| {
                    v.push(((v[a as usize] + v[b as usize]) / 2.0).normalize());
                    (v.len() - 1) as u32
                })
            };
            let mut nt = Vec::new();
            for [a, b, c] in t {
                let ab = mid(a, b, &mut v);
                let bc = mid(b, c, &mut v);
                let ca = mid(c, a, &mut v);
                nt.extend([[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
            }
            t = nt;
        }
        (v.iter().map(|x| Point3::from(x * r)).collect(), t)
    }

    /// Torus with major radius `big`, minor `small`, `n`×`m` quads.
    pub(crate) fn torus(
        big: f64,
        small: f64,
        n: usize,
        m: usize,
    ) -> (Vec<Point3<f64>>, Vec<[u32; 3]>) {
        let mut v = Vec::new();
        for a in 0..n {
            let u = a as f64 / n as f64 * std::f64::consts::TAU;
            for b in 0..m {
                let w = b as f64 / m as f64 * std::f64::consts::TAU;
                let r = big + small * w.cos();
                v.push(Point3::new(r * u.cos(), r * u.sin(), small * w.sin()));
            }
        }
        let id = |a: usize, b: usize| ((a % n) * m + (b % m)) as u32;
        let mut t = Vec::new();
        for a in 0..n {
            for b in 0..m {
                t.push([id(a, b), id(a + 1, b), id(a + 1, b + 1)]);
                t.push([id(a, b), id(a + 1, b + 1), id(a, b + 1)]);
            }
        }
        (v, t)
    }

    /// Volume enclosed by a closed mesh (|signed volume|).
    fn mesh_volume(v: &[Point3<f64>], t: &[[u32; 3]]) -> f64 {
        t.iter()
            .map(|[a, b, c]| {
                let (a, b, c) =
                    (v[*a as usize].coords, v[*b as usize].coords, v[*c as usize].coords);
                a.dot(&b.cross(&c)) / 6.0
            })
            .sum::<f64>()
            .abs()
    }

    fn grid(origin: Point3<f64>, tau: f64, dims: [usize; 3]) -> BitGrid {
        BitGrid::new(GridSpec::new(origin, tau, dims).unwrap())
    }

    fn converges(v: &[Point3<f64>], t: &[[u32; 3]], pose: &Isometry3<f64>, half: f64) {
        let exact = mesh_volume(v, t);
        let mut errs = Vec::new();
        for n in [16usize, 32, 64] {
            let tau = 2.0 * half / n as f64;
            let mut g = grid(Point3::new(-half, -half, -half), tau, [n, n, n]);
            rasterize_trimesh(&mut g, v, t, pose).unwrap();
            let vol = g.count_ones() as f64 * tau.powi(3);
            errs.push((vol - exact).abs() / exact);
        }
        assert!(errs[2] < 0.02, "{errs:?}");
        assert!(errs[2] < errs[0], "{errs:?}");
    }

    #[test]
    fn volume_converges_icosphere() {
        let (v, t) = icosphere(0.9, 3);
        converges(&v, &t, &Isometry3::identity(), 1.0);
    }

    #[test]
    fn volume_converges_rotated_box() {
        let (v, t) = box_mesh(Point3::new(-0.5, -0.3, -0.2), Point3::new(0.4, 0.35, 0.25));
        let pose = Isometry3::from_parts(
            Translation3::new(0.03, -0.02, 0.01),
            UnitQuaternion::from_euler_angles(0.3, -0.7, 1.1),
        );
        converges(&v, &t, &pose, 1.0);
    }

    #[test]
    fn volume_converges_torus() {
        let (v, t) = torus(0.6, 0.25, 64, 32);
        let pose = Isometry3::rotation(Vector3::new(0.4, 0.2, -0.1));
        converges(&v, &t, &pose, 1.0);
    }

    #[test]
    fn box_on_column_centres_is_exact() {
        // τ = 0.25: column centres at 0.125 + 0.25·n. Box faces on centres along every axis.
        let (v, t) = box_mesh(Point3::new(0.125, 0.375, 0.125), Point3::new(0.875, 1.125, 0.625));
        let mut g = grid(Point3::origin(), 0.25, [5, 6, 4]);
        rasterize_trimesh(&mut g, &v, &t, &Isometry3::identity()).unwrap();
        let mut expect = grid(Point3::origin(), 0.25, [5, 6, 4]);
        for i in 0..3 {
            for j in 1..4 {
                for k in 0..2 {
                    expect.set([i, j, k], true);
                }
            }
        }
        assert_eq!(g, expect);
        // Reversed orientation gives the same set.
        let rev: Vec<[u32; 3]> = t.iter().map(|&[a, b, c]| [a, c, b]).collect();
        let mut g2 = grid(Point3::origin(), 0.25, [5, 6, 4]);
        rasterize_trimesh(&mut g2, &v, &rev, &Isometry3::identity()).unwrap();
        assert_eq!(g2, expect);
    }

    #[test]
    fn box_off_centres_is_exact() {
        let (v, t) = box_mesh(Point3::new(0.2, 0.3, 0.1), Point3::new(0.9, 0.8, 0.6));
        let mut g = grid(Point3::origin(), 0.25, [5, 5, 5]);
        rasterize_trimesh(&mut g, &v, &t, &Isometry3::identity()).unwrap();
        // centres 0.125, 0.375, 0.625, 0.875: x in {1,2,3}, y in {1,2}, z in {0,1}
        let ones: Vec<_> = g.iter_ones().collect();
        let mut expect = Vec::new();
        for i in 1..4 {
            for j in 1..3 {
                expect.extend([[i, j, 0], [i, j, 1]]);
            }
        }
        assert_eq!(ones, expect);
    }

    #[test]
    fn octahedron_with_vertices_on_rays() {
        // Octahedron |x|+|y|+|z| <= 1 centred on a column centre, with τ = 0.25 and the grid
        // shifted so that every vertex and many edges lie on column centres.
        let v = vec![
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(-1.0, 0.0, 0.0),
            Point3::new(0.0, 1.0, 0.0),
            Point3::new(0.0, -1.0, 0.0),
            Point3::new(0.0, 0.0, 1.0),
            Point3::new(0.0, 0.0, -1.0),
        ];
        let t = vec![
            [0, 2, 4],
            [2, 1, 4],
            [1, 3, 4],
            [3, 0, 4],
            [2, 0, 5],
            [1, 2, 5],
            [3, 1, 5],
            [0, 3, 5],
        ];
        let tau = 0.25;
        let o = Point3::new(-1.125 - 0.25, -1.125 - 0.25, -1.125 - 0.25);
        let dims = [11, 11, 11];
        let mut g = grid(o, tau, dims);
        rasterize_trimesh(&mut g, &v, &t, &Isometry3::identity()).unwrap();
        // Expected: the perturbed centre (x + ε², y + ε³, z + ε) satisfies |x|+|y|+|z| < 1. On a
        // face the first-order term is +ε·sign(z) (+ε when z = 0): inside iff z < 0.
        let mut expect = grid(o, tau, dims);
        let spec = *g.spec();
        for i in 0..11 {
            for j in 0..11 {
                for k in 0..11 {
                    let c = spec.center([i, j, k]);
                    let s = c.x.abs() + c.y.abs() + c.z.abs();
                    let inside = s < 1.0 - 1e-12 || ((s - 1.0).abs() < 1e-12 && c.z < 0.0);
                    expect.set([i, j, k], inside);
                }
            }
        }
        assert_eq!(g.count_ones(), expect.count_ones());
        assert_eq!(g, expect);
    }

    /// Outward face planes `(unit normal, offset)` of a convex mesh with posed vertices `p`.
    fn face_planes(p: &[Point3<f64>], t: &[[u32; 3]]) -> Vec<(Vector3<f64>, f64)> {
        t.iter()
            .map(|&[a, b, c]| {
                let (a, b, c) = (p[a as usize], p[b as usize], p[c as usize]);
                let n = (b - a).cross(&(c - a)).normalize();
                (n, n.dot(&a.coords))
            })
            .collect()
    }

    /// Largest signed distance of `c` to the planes: < 0 inside the convex mesh, > 0 outside, and
    /// never larger in magnitude than the distance from `c` to the surface.
    fn plane_distance(planes: &[(Vector3<f64>, f64)], c: &Point3<f64>) -> f64 {
        planes.iter().map(|(n, o)| n.dot(&c.coords) - o).fold(f64::NEG_INFINITY, f64::max)
    }

    /// The posed vertices moved to the rasterizer's documented lattice (2⁻¹⁶ voxel, column
    /// centres on lattice points), back in metres.
    fn snapped(posed: &[Point3<f64>], spec: &GridSpec) -> Vec<Point3<f64>> {
        let (tau, inv) = (spec.voxel_size, 1.0 / spec.voxel_size);
        let snap = |c: f64, c0: f64| {
            let q = (((c - c0) * inv - 0.5) * 65536.0).round();
            c0 + (q / 65536.0 + 0.5) * tau
        };
        let o = spec.origin;
        posed.iter().map(|p| Point3::new(snap(p.x, o.x), snap(p.y, o.y), snap(p.z, o.z))).collect()
    }

    /// Winding number of the closed mesh `(p, t)` around `c` (sum of the triangles' signed solid
    /// angles, Van Oosterom–Strackee, over 4π): an integer up to rounding for a point off the
    /// surface, fractional on it. Valid for any closed mesh, convex or not.
    fn winding_number(p: &[Point3<f64>], t: &[[u32; 3]], c: &Point3<f64>) -> f64 {
        let omega: f64 = t
            .iter()
            .map(|&[a, b, d]| {
                let (a, b, d) = (p[a as usize] - c, p[b as usize] - c, p[d as usize] - c);
                let (la, lb, ld) = (a.norm(), b.norm(), d.norm());
                let num = a.dot(&b.cross(&d));
                let den = la * lb * ld + a.dot(&b) * ld + a.dot(&d) * lb + b.dot(&d) * la;
                2.0 * num.atan2(den)
            })
            .sum();
        omega / (4.0 * std::f64::consts::PI)
    }

    /// How many voxels [`convex_matches`] compared against the given mesh and against the
    /// snapped one.
    struct Checked {
        exact: usize,
        near_face: usize,
    }

    /// Exact comparison of a posed convex mesh, rasterized on a 2 m grid centred on the origin,
    /// against the analytic inside test of its face planes. A voxel whose centre is farther than
    /// the documented bound [`RASTER_TOLERANCE_VOXELS`]` · τ` from the surface must be set iff
    /// it is inside; one within the bound must be set iff it is inside the snapped mesh (the
    /// mesh the rasterizer is exact for), by the parity of the snapped mesh's winding number
    /// (the snapped mesh need not be convex: a box face's two triangles fold by up to the
    /// snapping distance), unless the centre lies on the snapped surface.
    fn convex_matches(
        v: &[Point3<f64>],
        t: &[[u32; 3]],
        pose: &Isometry3<f64>,
        tau: f64,
    ) -> Checked {
        let posed: Vec<Point3<f64>> = v.iter().map(|p| pose * p).collect();
        let n = (2.0 / tau) as usize;
        let mut g = grid(Point3::new(-1.0, -1.0, -1.0), tau, [n, n, n]);
        rasterize_trimesh(&mut g, v, t, pose).unwrap();
        let spec = *g.spec();
        let planes = face_planes(&posed, t);
        let snapped = snapped(&posed, &spec);
        let bound = RASTER_TOLERANCE_VOXELS * tau;
        let mut checked = Checked { exact: 0, near_face: 0 };
        for i in 0..n {
            for j in 0..n {
                for k in 0..n {
                    let c = spec.center([i, j, k]);
                    let d = plane_distance(&planes, &c);
                    if d.abs() > bound {
                        assert_eq!(g.get([i, j, k]), d < 0.0, "voxel {:?}, d = {d}", [i, j, k]);
                        checked.exact += 1;
                    } else {
                        // Off the snapped surface the winding number is an integer up to a
                        // rounding of order u·(mesh size / distance), far below 0.25 unless the
                        // centre lies within about 10⁻¹⁵ m of that surface (then it is skipped).
                        let w = winding_number(&snapped, t, &c);
                        if (w - w.round()).abs() < 0.25 {
                            let inside = (w.round() as i64).rem_euclid(2) == 1;
                            assert_eq!(
                                g.get([i, j, k]),
                                inside,
                                "voxel {:?} near a face: d = {d}, snapped winding number {w}",
                                [i, j, k]
                            );
                            checked.near_face += 1;
                        }
                    }
                }
            }
        }
        assert!(checked.exact > n * n * n / 2);
        checked
    }

    /// The pose of [`posed_convex_meshes_are_exact`] for the given angles and shift.
    fn test_pose(angles: (f64, f64, f64), shift: (f64, f64, f64)) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(shift.0, shift.1, shift.2),
            UnitQuaternion::from_euler_angles(angles.0, angles.1, angles.2),
        )
    }

    /// The two convex meshes of [`posed_convex_meshes_are_exact`].
    fn test_mesh(which: usize) -> (Vec<Point3<f64>>, Vec<[u32; 3]>) {
        if which == 0 {
            box_mesh(Point3::new(-0.5, -0.3, -0.2), Point3::new(0.4, 0.35, 0.25))
        } else {
            icosphere(0.7, 1)
        }
    }

    /// Regression (a seed that failed with a fixed 10⁻⁹ m oracle tolerance): the centre of voxel
    /// [8, 26, 28] is 1.005·10⁻⁸ m outside a face of the posed icosphere, but snapping the face's
    /// vertices to the 2⁻¹⁶-voxel lattice moves that face 2.1·10⁻⁷ m outwards there, so the
    /// centre is 2.0·10⁻⁷ m inside the snapped mesh, and set. That is within the documented bound
    /// (6.6·10⁻⁷ m at τ = 0.05), and exact for the snapped mesh.
    #[test]
    fn centre_within_the_snapping_bound_follows_the_snapped_mesh() {
        let pose = test_pose(
            (-0.37623570615926993, 1.1932491060405908, -0.43384309695710865),
            (0.007817594045079595, 0.14961048657779025, 0.1379853053031419),
        );
        let (v, t) = test_mesh(1);
        let tau = 0.05;
        let checked = convex_matches(&v, &t, &pose, tau);
        assert!(checked.near_face >= 1);
        // The voxel itself, by hand.
        let mut g = grid(Point3::new(-1.0, -1.0, -1.0), tau, [40, 40, 40]);
        rasterize_trimesh(&mut g, &v, &t, &pose).unwrap();
        let spec = *g.spec();
        let c = spec.center([8, 26, 28]);
        let posed: Vec<Point3<f64>> = v.iter().map(|p| pose * p).collect();
        let d = plane_distance(&face_planes(&posed, &t), &c);
        let snapped = snapped(&posed, &spec);
        // The snapped icosphere is still convex here, so its planes measure the distance too.
        let ds = plane_distance(&face_planes(&snapped, &t), &c);
        assert!(d > 0.9e-8 && d < 1.1e-8, "d = {d}");
        assert!(ds < -1.5e-7 && ds > -2.5e-7, "snapped d = {ds}");
        assert!(
            d.abs() < RASTER_TOLERANCE_VOXELS * tau && ds.abs() < RASTER_TOLERANCE_VOXELS * tau
        );
        assert!(winding_number(&posed, &t, &c).abs() < 1e-6);
        assert!((winding_number(&snapped, &t, &c) - 1.0).abs() < 1e-6);
        assert!(g.get([8, 26, 28]));
    }

    /// Regression (a seed that failed with a convex plane test on the snapped mesh): snapping
    /// folds the box's faces, whose two triangles are no longer coplanar, so the snapped box is
    /// not convex. The centre of voxel [25, 17, 11] is 3.6·10⁻⁷ m inside the given box and lies
    /// 3.2·10⁻⁸ m outside one snapped triangle's plane, yet inside the snapped (folded) box
    /// (winding number 1): the rasterizer sets it, correctly.
    #[test]
    fn snapped_box_faces_fold_and_the_rasterizer_follows_the_fold() {
        let pose = test_pose(
            (2.5384130305016694, 1.1411976970010749, -2.130228238973029),
            (0.06196926143311985, 0.0, -0.03135494528666981),
        );
        let (v, t) = test_mesh(0);
        let tau = 0.05;
        let checked = convex_matches(&v, &t, &pose, tau);
        assert!(checked.near_face >= 1);
        let mut g = grid(Point3::new(-1.0, -1.0, -1.0), tau, [40, 40, 40]);
        rasterize_trimesh(&mut g, &v, &t, &pose).unwrap();
        let spec = *g.spec();
        let c = spec.center([25, 17, 11]);
        let posed: Vec<Point3<f64>> = v.iter().map(|p| pose * p).collect();
        let snapped = snapped(&posed, &spec);
        let d = plane_distance(&face_planes(&posed, &t), &c);
        let ds = plane_distance(&face_planes(&snapped, &t), &c);
        assert!(d < -3.0e-7 && d > -4.0e-7, "d = {d}");
        assert!(ds > 2.0e-8 && ds < 4.0e-8, "snapped plane distance {ds}");
        assert!((winding_number(&posed, &t, &c) - 1.0).abs() < 1e-6);
        assert!((winding_number(&snapped, &t, &c) - 1.0).abs() < 1e-6);
        assert!(g.get([25, 17, 11]));
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(24))]
        #[test]
        fn posed_convex_meshes_are_exact(
            angles in (-3.2f64..3.2, -1.6f64..1.6, -3.2f64..3.2),
            shift in (-0.2f64..0.2, -0.2f64..0.2, -0.2f64..0.2),
            which in 0usize..2,
        ) {
            convex_matches(&test_mesh(which).0, &test_mesh(which).1, &test_pose(angles, shift), 0.05);
        }
    }

    #[test]
    fn bad_index_is_an_error() {
        let mut g = grid(Point3::origin(), 0.1, [2, 2, 2]);
        let v = [Point3::origin(); 3];
        let e = rasterize_trimesh(&mut g, &v, &[[0, 1, 3]], &Isometry3::identity());
        assert!(matches!(e, Err(VoxelError::VertexIndexOutOfRange { vertex: 3, .. })));
        let v = [Point3::new(f64::NAN, 0.0, 0.0); 3];
        let e = rasterize_trimesh(&mut g, &v, &[[0, 1, 2]], &Isometry3::identity());
        assert!(matches!(e, Err(VoxelError::NonFiniteVertex { index: 0 })));
    }
}
