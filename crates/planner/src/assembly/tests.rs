use super::*;
use crate::mesh::{ClosedMesh, TriMesh};

/// A free (or fixed) box block with corners `min` and `max`, in world coordinates.
fn cuboid(min: [f64; 3], max: [f64; 3], fixed: bool) -> Block {
    let mesh = ClosedMesh::new(TriMesh::cuboid(Point3::from(min), Point3::from(max)))
        .expect("a valid box");
    let mass = MassProperties::of(&mesh);
    Block::new(Arc::new(Solid::new(&mesh)), Isometry3::identity(), &mass, fixed)
}

fn on_ground(blocks: Vec<Block>) -> Assembly {
    let mut assembly = Assembly::new(&Ground::plane(0.0), AssemblyParams::default());
    for block in blocks {
        assembly.push(block);
    }
    assembly
}

#[test]
fn a_box_on_the_ground_rests_on_its_four_corners() {
    let assembly = on_ground(vec![cuboid([0.0, 0.0, 0.0], [0.2, 0.1, 0.1], false)]);
    let patches = assembly.patches();
    assert_eq!(patches.len(), 1, "{patches:?}");
    let patch = &patches[0];
    assert_eq!(patch.support, Support::Fixed);
    assert!((patch.normal.z - 1.0).abs() < 1e-12);
    let mut corners: Vec<[i64; 2]> = patch
        .points
        .iter()
        .map(|p| [(p.x * 1e3).round() as i64, (p.y * 1e3).round() as i64])
        .collect();
    corners.sort_unstable();
    assert_eq!(corners, vec![[0, 0], [0, 100], [200, 0], [200, 100]]);
    let report = assembly.assess().expect("a verdict");
    assert!(report.stands, "{report:?}");
    // The centre of mass is 5 cm from the nearest edge of the footprint.
    assert!((report.support_margin[0] - 0.05).abs() < 1e-6, "{report:?}");
}

#[test]
fn a_box_on_a_box_stands_with_its_centre_of_mass_a_millimetre_inside_and_not_outside() {
    for (offset, stands) in [(0.05, true), (0.099, true), (0.101, false), (0.15, false)] {
        let assembly = on_ground(vec![
            cuboid([0.0, 0.0, 0.0], [0.2, 0.2, 0.1], false),
            cuboid([offset, 0.0, 0.1], [offset + 0.2, 0.2, 0.2], false),
        ]);
        let report = assembly.assess().expect("a verdict");
        assert_eq!(report.stands, stands, "offset {offset}: {report:?}");
        if !stands {
            assert_eq!(report.worst, Some(1), "offset {offset}: {report:?}");
        }
        // The top box's centre of mass, seen from above, against the lower box's top face.
        let expected = 0.2 - (offset + 0.1);
        assert!((report.support_margin[1] - expected.min(0.1)).abs() < 1e-6, "{report:?}");
    }
}

#[test]
fn boxes_a_few_millimetres_apart_do_not_touch() {
    // 3 mm above its support (beyond the 1 mm gap), a box is unsupported.
    let assembly = on_ground(vec![
        cuboid([0.0, 0.0, 0.0], [0.2, 0.2, 0.1], false),
        cuboid([0.0, 0.0, 0.103], [0.2, 0.2, 0.2], false),
    ]);
    assert!(assembly.patches().iter().all(|p| p.body == 0), "{:?}", assembly.patches());
    let report = assembly.assess().expect("a verdict");
    assert!(!report.stands);
    assert_eq!(report.worst, Some(1));
    // The whole weight needs help: the L1 slack of a free-floating block is its weight.
    assert!((report.residual[1] - 1.0).abs() < 1e-4, "{report:?}");
    assert!(report.residual[0] < 1e-6, "{report:?}");
}

#[test]
fn a_block_on_a_slope_sticks_below_the_friction_angle_and_slides_above_it() {
    // μ = 0.6: the friction angle is atan 0.6 = 30.96°.
    for (degrees, stands) in [(29.0, true), (30.5, true), (31.5, false), (35.0, false)] {
        let tilt = Isometry3::rotation(Vector3::y() * f64::to_radians(degrees));
        let tilted = |min: [f64; 3], max: [f64; 3], fixed: bool| {
            let mesh = ClosedMesh::new(TriMesh::cuboid(Point3::from(min), Point3::from(max)))
                .expect("a valid box")
                .transformed(&tilt);
            let mass = MassProperties::of(&mesh);
            Block::new(Arc::new(Solid::new(&mesh)), Isometry3::identity(), &mass, fixed)
        };
        let mut assembly = Assembly::new(&Ground::default(), AssemblyParams::default());
        assembly.push(tilted([-0.5, -0.2, -0.1], [0.5, 0.2, 0.0], true));
        assembly.push(tilted([-0.05, -0.05, 0.0], [0.05, 0.05, 0.05], false));
        let report = assembly.assess().expect("a verdict");
        assert_eq!(report.stands, stands, "{degrees}°: {report:?}");
    }
}

#[test]
fn a_block_wedged_between_fixed_walls_stands_in_rigid_block_theory() {
    // Between two fixed vertical walls with no gap, rigid-block equilibrium admits any clamping
    // force, so friction holds the block: the known optimism of the static theory (a real block
    // with no preload falls), which is why the dynamic check stays the arbiter.
    let mut assembly = Assembly::new(&Ground::default(), AssemblyParams::default());
    assembly.push(cuboid([-0.1, 0.0, 0.0], [0.0, 0.2, 0.3], true));
    assembly.push(cuboid([0.2, 0.0, 0.0], [0.3, 0.2, 0.3], true));
    assembly.push(cuboid([0.0, 0.0, 0.1], [0.2, 0.2, 0.2], false));
    assert!(assembly.assess().expect("a verdict").stands);
    // With one wall gone nothing clamps it.
    let mut assembly = Assembly::new(&Ground::default(), AssemblyParams::default());
    assembly.push(cuboid([-0.1, 0.0, 0.0], [0.0, 0.2, 0.3], true));
    assembly.push(cuboid([0.0, 0.0, 0.1], [0.2, 0.2, 0.2], false));
    let report = assembly.assess().expect("a verdict");
    assert!(!report.stands);
    assert_eq!(report.worst, Some(1));
}

#[test]
fn a_samples_depth_is_bounded_by_its_corners_and_the_bounded_search_finds_the_same_point() {
    // The contact sampling skips a sample whose depth, bounded from its triangle's corners
    // (the signed depth is 1-Lipschitz), is surely beyond the gap, and bounds the search of the
    // others by the same argument: both rest on these two facts, checked here on a lumpy
    // stone's hull at points around it (inside, on and outside the surface).
    let stone = crate::testutil::lumpy_stone(3, [0.12, 0.08, 0.06]);
    let solid = hull_solid(&stone.mesh);
    let corners: Vec<Point3<f64>> = solid.vertices().to_vec();
    let mut n_compared = 0;
    for (k, corner) in corners.iter().enumerate() {
        let (corner_depth, ..) = solid.signed_depth_and_normal(corner);
        for step in 0..12 {
            // Points up to 3 cm from the corner, in directions that sweep round it.
            let angle = 0.7 * (k * 12 + step) as f64;
            let direction = Vector3::new(angle.cos(), angle.sin(), (1.3 * angle).cos());
            let p = corner + direction.normalize() * (0.0025 * step as f64);
            let (depth, nearest, normal) = solid.signed_depth_and_normal(&p);
            let d = (p - corner).norm();
            assert!(depth <= corner_depth + d + LIPSCHITZ_SLACK, "{depth} {corner_depth} {d}");
            let bound = corner_depth.abs() + d;
            assert!(depth.abs() <= bound + LIPSCHITZ_SLACK, "{depth} {bound}");
            let bounded = solid.signed_depth_and_normal_within(&p, bound);
            assert_eq!(bounded, (depth, nearest, normal), "at {p}");
            n_compared += 1;
        }
    }
    assert!(n_compared > 100, "{n_compared}");
}
