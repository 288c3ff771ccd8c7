//! The static scene of a structure: ground, boundary and guiding surface as meshes.

use cairn_planner::{Ground, Stone, Structure, TriMesh};
use cairn_voxel::GridSpec;
use nalgebra::{Isometry3, Point3};

use super::{SceneGeometry, voxel_surface_mesh};

/// Thickness of the slab drawn for a ground plane, metres.
const GROUND_SLAB_M: f64 = 0.02;

/// The scene of `structure` at the start of planning, in world coordinates:
///
/// - ground: its fixed meshes, plus a slab whose top is the ground plane (if any), reaching a
///   quarter of the grid's larger horizontal side beyond the grid on every side; when the
///   structure has neither, the surface of its ground voxels G;
/// - boundary: the surface of the fixed boundary voxels B (without layer tops);
/// - guide: the surface of the guiding-surface voxels U.
///
/// Empty parts are left out.
pub fn scene_of(structure: &Structure) -> SceneGeometry {
    let space = &structure.space;
    let mut ground: Vec<TriMesh> =
        structure.ground.meshes.iter().map(|m| m.mesh().clone()).collect();
    if let Some(z) = structure.ground.plane_z {
        ground.push(ground_slab(space.spec(), z));
    }
    if ground.is_empty() {
        ground = non_empty(voxel_surface_mesh(space.ground()));
    }
    SceneGeometry {
        ground,
        boundary: non_empty(voxel_surface_mesh(space.base_boundary())),
        guide: non_empty(voxel_surface_mesh(space.guide())),
    }
}

/// The scene of a settle run that has no design space: `ground`'s meshes and a slab under its
/// plane (if any) reaching a quarter of the larger horizontal side (at least 0.25 m) beyond the
/// footprint of the `placed` stones (world from canonical poses).
pub fn ground_scene(ground: &Ground, placed: &[(&Stone, Isometry3<f64>)]) -> SceneGeometry {
    let mut meshes: Vec<TriMesh> = ground.meshes.iter().map(|m| m.mesh().clone()).collect();
    if let Some(z) = ground.plane_z {
        let (mut lo, mut hi) = ([0.0f64; 2], [0.0f64; 2]);
        let mut first = true;
        for (stone, pose) in placed {
            for v in &stone.mesh.mesh().vertices {
                let p = pose * v;
                for axis in 0..2 {
                    if first {
                        (lo[axis], hi[axis]) = (p[axis], p[axis]);
                    }
                    lo[axis] = lo[axis].min(p[axis]);
                    hi[axis] = hi[axis].max(p[axis]);
                }
                first = false;
            }
        }
        let margin = (0.25 * (hi[0] - lo[0]).max(hi[1] - lo[1])).max(0.25);
        meshes.push(TriMesh::cuboid(
            Point3::new(lo[0] - margin, lo[1] - margin, z - GROUND_SLAB_M),
            Point3::new(hi[0] + margin, hi[1] + margin, z),
        ));
    }
    SceneGeometry { ground: meshes, ..SceneGeometry::default() }
}

fn non_empty(mesh: TriMesh) -> Vec<TriMesh> {
    if mesh.triangles.is_empty() { Vec::new() } else { vec![mesh] }
}

/// A slab under the plane `z`, around the grid's footprint.
fn ground_slab(spec: &GridSpec, z: f64) -> TriMesh {
    let extent = |axis: usize| spec.dims[axis] as f64 * spec.voxel_size;
    let margin = 0.25 * extent(0).max(extent(1));
    let min = Point3::new(spec.origin.x - margin, spec.origin.y - margin, z - GROUND_SLAB_M);
    let max =
        Point3::new(spec.origin.x + extent(0) + margin, spec.origin.y + extent(1) + margin, z);
    TriMesh::cuboid(min, max)
}

#[cfg(test)]
mod tests {
    use cairn_planner::{WallParams, wall};

    use super::*;

    #[test]
    fn a_settle_ground_reaches_around_the_stones() {
        let stone = crate::run_log::tests::stone(0);
        let pose = Isometry3::translation(2.0, 3.0, 0.03);
        let ground = Ground::plane(0.0);
        let scene = ground_scene(&ground, &[(&stone, pose)]);
        assert_eq!(scene.ground.len(), 1);
        assert!(scene.boundary.is_empty() && scene.guide.is_empty());
        let xs: Vec<f64> = scene.ground[0].vertices.iter().map(|p| p.x).collect();
        let min = xs.iter().copied().fold(f64::MAX, f64::min);
        let max = xs.iter().copied().fold(f64::MIN, f64::max);
        assert!((min - (1.95 - 0.25)).abs() < 1e-12 && (max - (2.05 + 0.25)).abs() < 1e-12);
        assert!(ground_scene(&Ground::default(), &[]).ground.is_empty());
    }

    #[test]
    fn a_wall_scene_has_a_ground_slab_and_a_boundary() {
        let params = WallParams { length: 0.6, width: 0.2, height: 0.4, layer_height: None };
        let structure = wall(&params, 0.05).unwrap();
        let scene = scene_of(&structure);
        assert_eq!(scene.ground.len(), 1);
        let top = scene.ground[0].vertices.iter().map(|p| p.z).fold(f64::MIN, f64::max);
        assert_eq!(top, 0.0);
        let xs = scene.ground[0].vertices.iter().map(|p| p.x);
        assert!(xs.clone().fold(f64::MAX, f64::min) < -0.1);
        assert!(xs.fold(f64::MIN, f64::max) > 0.7);
        assert_eq!(scene.boundary.len(), 1);
        assert!(!scene.boundary[0].triangles.is_empty());
        assert!(scene.guide.is_empty(), "a wall has no guiding surface");
    }
}
