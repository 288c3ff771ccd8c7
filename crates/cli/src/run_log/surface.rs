//! The surface of a voxel set as a triangle mesh, to draw design-space grids.

use cairn_planner::TriMesh;
use cairn_voxel::BitGrid;
use nalgebra::Point3;

/// The faces between set and unset voxels of `grid` (voxels outside the grid count as unset), in
/// world coordinates (metres), wound counter-clockwise seen from the unset side.
///
/// Faces that are neighbours along one axis of their plane are merged into strips; nothing else is
/// merged, so the mesh is not closed at T-junctions: it is meant for drawing, not for geometry.
pub fn voxel_surface_mesh(grid: &BitGrid) -> TriMesh {
    let spec = *grid.spec();
    let dims = spec.dims;
    let mut mesh = TriMesh { vertices: Vec::new(), triangles: Vec::new() };
    let corner = |idx: [usize; 3]| {
        let t = spec.voxel_size;
        Point3::new(
            spec.origin.x + idx[0] as f64 * t,
            spec.origin.y + idx[1] as f64 * t,
            spec.origin.z + idx[2] as f64 * t,
        )
    };
    // (a, b, c) is a cyclic permutation of the axes, so e_b × e_c = e_a.
    for a in 0..3 {
        let (b, c) = ((a + 1) % 3, (a + 2) % 3);
        for positive in [false, true] {
            let has_face = |v: [usize; 3]| {
                if !grid.get(v) {
                    return false;
                }
                let mut n = v;
                if positive {
                    n[a] += 1;
                    n[a] >= dims[a] || !grid.get(n)
                } else if v[a] == 0 {
                    true
                } else {
                    n[a] -= 1;
                    !grid.get(n)
                }
            };
            for ia in 0..dims[a] {
                let plane = ia + usize::from(positive);
                for ib in 0..dims[b] {
                    let mut ic = 0;
                    while ic < dims[c] {
                        let mut v = [0; 3];
                        (v[a], v[b], v[c]) = (ia, ib, ic);
                        if !has_face(v) {
                            ic += 1;
                            continue;
                        }
                        let start = ic;
                        while ic < dims[c] {
                            v[c] = ic;
                            if !has_face(v) {
                                break;
                            }
                            ic += 1;
                        }
                        let at = |jb: usize, jc: usize| {
                            let mut p = [0; 3];
                            (p[a], p[b], p[c]) = (plane, jb, jc);
                            corner(p)
                        };
                        let base = mesh.vertices.len() as u32;
                        mesh.vertices.extend([
                            at(ib, start),
                            at(ib + 1, start),
                            at(ib + 1, ic),
                            at(ib, ic),
                        ]);
                        if positive {
                            mesh.triangles.push([base, base + 1, base + 2]);
                            mesh.triangles.push([base, base + 2, base + 3]);
                        } else {
                            mesh.triangles.push([base, base + 2, base + 1]);
                            mesh.triangles.push([base, base + 3, base + 2]);
                        }
                    }
                }
            }
        }
    }
    mesh
}

#[cfg(test)]
mod tests {
    use cairn_voxel::GridSpec;
    use nalgebra::Vector3;

    use super::*;

    fn grid(dims: [usize; 3], set: &[[usize; 3]]) -> BitGrid {
        let spec = GridSpec::new(Point3::new(1.0, 2.0, 3.0), 0.5, dims).unwrap();
        let mut g = BitGrid::new(spec);
        for &v in set {
            g.set(v, true);
        }
        g
    }

    /// Sum over triangles of area-weighted normals and total area.
    fn normal_sum_and_area(m: &TriMesh) -> (Vector3<f64>, f64) {
        let mut sum = Vector3::zeros();
        let mut area = 0.0;
        for t in &m.triangles {
            let [p, q, r] = t.map(|i| m.vertices[i as usize]);
            let n = (q - p).cross(&(r - p)) / 2.0;
            sum += n;
            area += n.norm();
        }
        (sum, area)
    }

    #[test]
    fn a_block_gives_its_six_faces_outward() {
        let set: Vec<_> =
            (0..2).flat_map(|i| (0..3).flat_map(move |j| (0..4).map(move |k| [i, j, k]))).collect();
        let m = voxel_surface_mesh(&grid([2, 3, 4], &set));
        let (sum, area) = normal_sum_and_area(&m);
        // 1 × 1.5 × 2 m box: surface 2(1.5 + 2 + 3) = 13 m².
        assert!((area - 13.0).abs() < 1e-9, "area {area}");
        assert!(sum.norm() < 1e-9);
        // Outward: the signed volume (divergence theorem) is positive, 3 m³.
        let volume = m.signed_volume();
        assert!((volume - 3.0).abs() < 1e-9, "volume {volume}");
        // Strips: each face is merged along one axis, so far fewer than 2·(number of voxel faces).
        assert!(m.triangles.len() < 2 * 52);
    }

    #[test]
    fn an_empty_grid_has_no_surface_and_a_hole_has_inner_faces() {
        assert!(voxel_surface_mesh(&grid([3, 3, 3], &[])).triangles.is_empty());
        let all_but_centre: Vec<_> =
            (0..27).map(|n| [n / 9, (n / 3) % 3, n % 3]).filter(|&v| v != [1, 1, 1]).collect();
        let m = voxel_surface_mesh(&grid([3, 3, 3], &all_but_centre));
        let (_, area) = normal_sum_and_area(&m);
        // Outer 6 · 1.5² = 13.5 m² plus the cavity 6 · 0.5² = 1.5 m².
        assert!((area - 15.0).abs() < 1e-9, "area {area}");
    }
}
