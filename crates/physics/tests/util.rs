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

/// A sphere of radius `radius` (metres) centred on the origin: an icosahedron whose triangles are
/// split in four `subdivisions` times, every new vertex pushed out onto the sphere
/// (20 · 4^subdivisions triangles; 5 subdivisions give 20 480, a densely meshed smooth stone).
pub fn icosphere(radius: f64, subdivisions: u32) -> TriMesh {
    let t = (1.0 + 5f64.sqrt()) / 2.0;
    let mut vertices: Vec<Point3<f64>> = [
        [-1.0, t, 0.0],
        [1.0, t, 0.0],
        [-1.0, -t, 0.0],
        [1.0, -t, 0.0],
        [0.0, -1.0, t],
        [0.0, 1.0, t],
        [0.0, -1.0, -t],
        [0.0, 1.0, -t],
        [t, 0.0, -1.0],
        [t, 0.0, 1.0],
        [-t, 0.0, -1.0],
        [-t, 0.0, 1.0],
    ]
    .iter()
    .map(|&[x, y, z]| Point3::from(Vector3::new(x, y, z).normalize() * radius))
    .collect();
    let mut triangles: Vec<[u32; 3]> = vec![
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
    for _ in 0..subdivisions {
        let mut midpoints = std::collections::HashMap::new();
        let mut midpoint = |a: u32, b: u32, vertices: &mut Vec<Point3<f64>>| {
            *midpoints.entry((a.min(b), a.max(b))).or_insert_with(|| {
                let m = nalgebra::center(&vertices[a as usize], &vertices[b as usize]);
                vertices.push(Point3::from(m.coords.normalize() * radius));
                (vertices.len() - 1) as u32
            })
        };
        let mut next = Vec::with_capacity(triangles.len() * 4);
        for [a, b, c] in triangles {
            let ab = midpoint(a, b, &mut vertices);
            let bc = midpoint(b, c, &mut vertices);
            let ca = midpoint(c, a, &mut vertices);
            next.extend([[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
        }
        triangles = next;
    }
    TriMesh { vertices, triangles }
}
