use std::f64::consts::PI;

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

use cairn_planner::{ClosedMesh, PlacedStone, Stone, StoneId, TriMesh};

/// A box of size `size` (metres) with its minimum corner at the origin of its file frame.
pub fn box_mesh(size: Vector3<f64>) -> TriMesh {
    TriMesh::cuboid(Point3::origin(), Point3::from(size))
}

/// A stone from a mesh given in metres.
pub fn stone(id: u32, mesh: TriMesh) -> Stone {
    Stone::from_mesh(StoneId(id), format!("test-{id}"), format!("test-{id}").into(), 1.0, mesh)
        .expect("a valid test stone")
}

/// A box stone of size `size`, metres.
pub fn box_stone(id: u32, size: Vector3<f64>) -> Stone {
    stone(id, box_mesh(size))
}

/// World from canonical frame of a stone whose file frame sits at `world_from_file`.
pub fn pose(stone: &Stone, world_from_file: Isometry3<f64>) -> Isometry3<f64> {
    stone.canonical_pose(&world_from_file)
}

/// A box stone of size `size` placed axis-aligned with its minimum corner at `min_corner`.
pub fn place_box(stone: &Stone, min_corner: Point3<f64>) -> PlacedStone<'_> {
    PlacedStone {
        stone,
        pose: pose(stone, Isometry3::translation(min_corner.x, min_corner.y, min_corner.z)),
    }
}

/// A closed box mesh in world coordinates: `size` centred at `centre`, turned by `rotation`.
pub fn world_box(
    size: Vector3<f64>,
    centre: Point3<f64>,
    rotation: UnitQuaternion<f64>,
) -> ClosedMesh {
    let world_from_file =
        Translation3::from(centre.coords) * rotation * Translation3::from(-size / 2.0);
    let mut mesh = box_mesh(size);
    for p in &mut mesh.vertices {
        *p = world_from_file * *p;
    }
    ClosedMesh::new(mesh).expect("a valid box")
}

/// The voussoirs of a semicircular arch in the x-z plane, centred on the origin, springing from
/// z = 0: `n` wedges between radii `r_inner` and `r_outer`, `depth` deep along y, with flat
/// intrados and extrados faces (chords) and radial joints. Each mesh is in world coordinates.
pub fn arch_voussoirs(n: usize, r_inner: f64, r_outer: f64, depth: f64) -> Vec<TriMesh> {
    (0..n)
        .map(|k| {
            let angles = [PI * k as f64 / n as f64, PI * (k + 1) as f64 / n as f64];
            TriMesh::hexahedron(std::array::from_fn(|i| {
                // a: angle, b: radius, c: depth. (angle, radius, depth) is right-handed.
                let theta = angles[i & 1];
                let r = if (i >> 1) & 1 == 0 { r_inner } else { r_outer };
                let y = depth * (i >> 2) as f64 - depth / 2.0;
                Point3::new(r * theta.cos(), y, r * theta.sin())
            }))
        })
        .collect()
}
