use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

use super::*;
use crate::exact::check_placements;
use crate::observer::NoObserver;
use crate::plan::{DEFAULT_TOLERANCE, DrawMode};
use crate::settle::PlacedStone;
use crate::structure::DomeParams;
use crate::testutil::{lumpy_stone, plan_config, small_dome_params};

fn world(stone: &Stone, pose: &Isometry3<f64>) -> Vec<Point3<f64>> {
    stone.mesh.vertices().iter().map(|v| pose * v).collect()
}

#[test]
fn a_hand_computed_reflection() {
    // A stone whose canonical frame we know: a 0.2 × 0.1 × 0.04 m box is canonical as it is,
    // centred on the origin (the longest side along x, the shortest along z).
    let b = crate::mesh::TriMesh::cuboid(Point3::new(0.0, 0.0, 0.0), Point3::new(0.2, 0.1, 0.04));
    let stone = crate::testutil::stone(0, b);
    assert!(stone.mass.center_of_mass.coords.norm() < 1e-12);
    let corner = stone
        .mesh
        .vertices()
        .iter()
        .position(|v| (v - Point3::new(0.1, 0.05, 0.02)).norm() < 1e-12)
        .expect("the corner (+x, +y, +z) of the box");
    // Placed at (0.5, 0.3, 0.1), turned 90° about z: the corner (0.1, 0.05, 0.02) lands at
    // (0.5 − 0.05, 0.3 + 0.1, 0.12) = (0.45, 0.4, 0.12).
    let pose = Isometry3::from_parts(
        Translation3::new(0.5, 0.3, 0.1),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2),
    );
    let at = pose * stone.mesh.vertices()[corner];
    assert!((at - Point3::new(0.45, 0.4, 0.12)).norm() < 1e-12, "{at}");
    let mirror = mirror_image(&stone, StoneId(1)).unwrap();
    // The image of that corner, by hand, in each quarter.
    let expected = [
        (Quarter::Planned, Point3::new(0.45, 0.4, 0.12)),
        (Quarter::MirrorPhi0, Point3::new(0.45, -0.4, 0.12)),
        (Quarter::MirrorPhi90, Point3::new(-0.45, 0.4, 0.12)),
        (Quarter::Opposite, Point3::new(-0.45, -0.4, 0.12)),
    ];
    for (q, want) in expected {
        assert!((q.map_point(&at) - want).norm() < 1e-15, "{q:?}");
        let shape = if q.is_mirrored() { &mirror } else { &stone };
        let got = q.image_pose(&pose) * shape.mesh.vertices()[corner];
        assert!((got - want).norm() < 1e-12, "{q:?}: {got} vs {want}");
        // The image's rotation is a rotation (determinant +1).
        let r = q.image_pose(&pose).rotation.to_rotation_matrix();
        assert!((r.matrix().determinant() - 1.0).abs() < 1e-12, "{q:?}");
    }
    // The mirror image of a box is the same box: its canonical mesh is the box reflected z → −z.
    assert!((mirror.volume() - 0.2 * 0.1 * 0.04).abs() < 1e-15);
    assert_eq!(mirror.name, "test_0_mirrored");
    assert_eq!(mirror.id, StoneId(1));
}

#[test]
fn mirror_images_are_reflections_with_outward_triangles() {
    let stone = lumpy_stone(3, [0.12, 0.07, 0.05]);
    let mirror = mirror_image(&stone, StoneId(9)).unwrap();
    // Volume and mass preserved, reflected; the mass properties match the mesh's own.
    let own = MassProperties::of(&mirror.mesh);
    assert!((mirror.volume() - stone.volume()).abs() < 1e-15);
    assert!((own.volume - mirror.mass.volume).abs() < 1e-15);
    assert!((own.center_of_mass - mirror.mass.center_of_mass).norm() < 1e-12);
    assert!((own.inertia - mirror.mass.inertia).norm() < 1e-12);
    assert!(mirror.mesh.mesh().signed_volume() > 0.0);
    // A chiral stone: its mirror image is no rotation of it (the inertia is the same, so compare
    // the meshes: no rotation in the canonical frame's symmetry group maps one onto the other).
    let same_after = |r: UnitQuaternion<f64>| {
        stone.mesh.vertices().iter().all(|v| {
            let w = r * v;
            mirror.mesh.vertices().iter().any(|m| (m - w).norm() < 1e-9)
        })
    };
    for axis in [Vector3::x_axis(), Vector3::y_axis(), Vector3::z_axis()] {
        for angle in [0.0, std::f64::consts::PI] {
            assert!(!same_after(UnitQuaternion::from_axis_angle(&axis, angle)), "{axis:?}");
        }
    }
    // The file frame: the reflected file points (x → −x), scaled, map onto the mirror's mesh.
    let m_f = |p: Point3<f64>| Point3::new(-p.x, p.y, p.z);
    for (v, w) in stone.mesh.vertices().iter().zip(mirror.mesh.vertices()) {
        let file = stone.canonical_from_file.inverse() * v; // scale·p
        let mapped = mirror.canonical_from_file * m_f(file);
        assert!((mapped - w).norm() < 1e-12, "{mapped} vs {w}");
        assert_eq!(*w, Point3::new(v.x, v.y, -v.z));
    }
    // Poses: every image is exact, and each triangle's outward normal is the reflected one.
    let pose = Isometry3::from_parts(
        Translation3::new(0.31, 0.07, 0.22),
        UnitQuaternion::from_euler_angles(0.4, -0.3, 1.2),
    );
    let planned = world(&stone, &pose);
    for q in Quarter::ALL {
        let shape = if q.is_mirrored() { &mirror } else { &stone };
        let image = world(shape, &q.image_pose(&pose));
        for (p, w) in planned.iter().zip(&image) {
            assert!((q.map_point(p) - w).norm() < 1e-12, "{q:?}");
        }
        for (t, u) in stone.mesh.triangles().iter().zip(shape.mesh.triangles()) {
            let normal = |pts: &[Point3<f64>], [a, b, c]: [u32; 3]| {
                let (a, b, c) = (pts[a as usize], pts[b as usize], pts[c as usize]);
                (b - a).cross(&(c - a))
            };
            let reflected = q.map_point(&Point3::from(normal(&planned, *t))).coords;
            assert!((normal(&image, *u) - reflected).norm() < 1e-12, "{q:?}");
        }
    }
}

fn small_stones() -> Vec<Stone> {
    [
        [0.08, 0.06, 0.04],
        [0.06, 0.05, 0.04],
        [0.10, 0.06, 0.05],
        [0.07, 0.07, 0.04],
        [0.09, 0.05, 0.04],
    ]
    .iter()
    .enumerate()
    .map(|(i, &s)| lumpy_stone(i as u32, s))
    .collect()
}

#[test]
#[allow(clippy::print_stderr)]
fn a_small_dome_mirrored_to_four_quarters_is_exact() {
    let params = DomeParams { max_rings: Some(2), ..small_dome_params() };
    let stones = small_stones();
    // A seed whose converging segments take stones (4 of them), so images meet at the planes.
    let config = plan_config(14, DrawMode::WithReplacement, 3);
    let dome = crate::plan_dome(&params, &stones, &config, None, &mut NoObserver).unwrap();
    let quarter = &dome.layout;
    let n = quarter.placed.len();
    assert!(n >= 6, "only {n} stones");
    assert!(
        dome.segments.iter().any(|s| s.converging.is_some() && s.n_placed > 0),
        "no stone in a converging segment: nothing meets the mirror planes"
    );
    let whole = whole_dome(quarter, &stones).unwrap();
    assert_eq!(whole.layout.placed.len(), 4 * n);
    assert_eq!(whole.images.len(), 4 * n);
    assert_eq!(whole.layout.summary.n_placed, 4 * n);
    assert_eq!(whole.stones.len(), 2 * stones.len());
    assert!(whole.stones.iter().enumerate().all(|(i, s)| s.id == StoneId(i as u32)));
    let s = &whole.layout.summary;
    assert!((s.stone_volume - 4.0 * quarter.summary.stone_volume).abs() < 1e-12);
    assert!((s.structure_volume - 4.0 * dome.envelope_volume).abs() < 1e-12);
    assert!((s.density - dome.filling_ratio).abs() < 1e-12);
    assert_eq!(s.n_drawn, quarter.summary.n_drawn);
    let mut crossing = f64::NEG_INFINITY;
    for (k, (image, record)) in whole.images.iter().zip(&whole.layout.placed).enumerate() {
        assert_eq!(image.source, PlacementId(k / 4));
        assert_eq!(whole.images[image.planned.0].quarter, Quarter::Planned);
        assert_eq!(whole.images[image.planned.0].source, image.source);
        assert_eq!(image.quarter, Quarter::ALL[k % 4]);
        let planned = &quarter.placed[k / 4];
        let stock = planned.stone.0 as usize;
        let want = if image.quarter.is_mirrored() { stones.len() + stock } else { stock };
        assert_eq!(record.stone, StoneId(want as u32));
        assert_eq!((record.step, record.layer), (planned.step, planned.layer));
        // Every vertex of an image lies in its quarter's wedge [lo, hi] (to a voxel).
        let [lo, hi] = image.quarter.azimuth_deg().map(f64::to_radians);
        for p in world(&whole.stones[want], &record.pose) {
            let after_lo = lo.cos() * p.y - lo.sin() * p.x;
            let before_hi = hi.sin() * p.x - hi.cos() * p.y;
            crossing = crossing.max(-after_lo).max(-before_hi);
            assert!(after_lo.min(before_hi) > -params.voxel_size, "{image:?}: {p}");
        }
    }
    // The exact check on the real, reflected meshes: no two stones of the whole dome overlap,
    // across the planes or anywhere, and every stone stays in the whole shell and above ground.
    let placed: Vec<PlacedStone<'_>> = whole
        .layout
        .placed
        .iter()
        .map(|r| PlacedStone { stone: &whole.stones[r.stone.0 as usize], pose: r.pose })
        .collect();
    let report = check_placements(&params.region(), &params.ground(), &placed, DEFAULT_TOLERANCE);
    let across = report
        .stones
        .iter()
        .filter(|c| {
            c.overlap_with
                .is_some_and(|o| whole.images[o.0].quarter != whole.images[c.placement.0].quarter)
        })
        .map(|c| c.overlap)
        .fold(0.0, f64::max);
    eprintln!(
        "small whole dome: {} stones, deepest overlap {:.4} mm ({:.4} mm across the planes), \
         breach {:.4} mm, ground {:.4} mm, farthest beyond a plane {:.4} mm",
        placed.len(),
        report.max_overlap() * 1e3,
        across * 1e3,
        report.max_boundary_breach() * 1e3,
        report.max_ground() * 1e3,
        crossing * 1e3
    );
    assert!(report.passes(), "{:?}", report.failing().collect::<Vec<_>>());
    // The same check on the quarter alone agrees with the planned quarter's own images.
    let quarter_only: Vec<PlacedStone<'_>> = placed.iter().step_by(4).cloned().collect();
    let q_report =
        check_placements(&params.region(), &params.ground(), &quarter_only, DEFAULT_TOLERANCE);
    assert!(q_report.max_overlap() <= report.max_overlap());
}

#[test]
fn whole_dome_refuses_a_foreign_stock() {
    let stones = small_stones();
    let params = small_dome_params();
    let config = plan_config(3, DrawMode::WithReplacement, 6);
    let dome = crate::plan_dome(
        &DomeParams { max_rings: Some(1), ..params },
        &stones,
        &config,
        None,
        &mut NoObserver,
    )
    .unwrap();
    let err = whole_dome(&dome.layout, &stones[..1]).unwrap_err();
    assert!(err.to_string().contains("stock of 1 stones"), "{err}");
    let mut shuffled = stones.clone();
    shuffled.swap(0, 1);
    assert!(whole_dome(&dome.layout, &shuffled).is_err());
}
