use nalgebra::{Point3, UnitQuaternion, Vector3};

use cairn_physics::{PhysicsConfig, RapierSettler};
use cairn_planner::{Ground, LocalVerdict, PlacedStone, Settler};

use crate::util::{box_stone, place_box, world_box};

fn settler() -> RapierSettler {
    RapierSettler { config: PhysicsConfig::default() }
}

fn ground_plane() -> Ground {
    Ground::plane(0.0)
}

/// A 0.3 × 0.1 × 0.05 m box resting on a 0.2 × 0.2 × 0.25 m support box, its centre of mass
/// `overhang` metres beyond the support's +x edge (negative: inside). The support is tall
/// enough that a toppling box cannot come to rest leaning between its edge and the ground.
fn box_on_support(overhang: f64) -> LocalVerdict {
    let support = box_stone(0, Vector3::new(0.2, 0.2, 0.25));
    let top = box_stone(1, Vector3::new(0.3, 0.1, 0.05));
    let fixed = [place_box(&support, Point3::new(0.0, 0.0, 0.0))];
    let new = place_box(&top, Point3::new(0.2 + overhang - 0.15, 0.05, 0.25));
    settler().settle_one(&ground_plane(), &fixed, new).expect("a verdict")
}

/// A 0.2 × 0.2 × 0.05 m box on a plane tilted by `slope_deg` about y (a ground mesh).
fn box_on_slope(slope_deg: f64) -> LocalVerdict {
    let tilt = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), -slope_deg.to_radians());
    // A 10 × 1 × 0.2 m slab whose top face passes through the origin; the box starts 4 m up
    // the slope, so that it cannot slide off the slab (3.7 m) within 5 s.
    let slab = world_box(Vector3::new(10.0, 1.0, 0.2), tilt * Point3::new(0.0, 0.0, -0.1), tilt);
    let ground = Ground { plane_z: Some(-5.0), meshes: vec![slab], formwork: None };
    let stone = box_stone(0, Vector3::new(0.2, 0.2, 0.05));
    let world_from_file = nalgebra::Isometry3::from_parts(
        nalgebra::Translation3::from(tilt * Vector3::new(4.0 - 0.1, -0.1, 0.0)),
        tilt,
    );
    let new = PlacedStone { stone: &stone, pose: crate::util::pose(&stone, world_from_file) };
    settler().settle_one(&ground, &[], new).expect("a verdict")
}

#[test]
fn box_flat_on_ground_stays() {
    let stone = box_stone(0, Vector3::new(0.25, 0.15, 0.08));
    let verdict = settler()
        .settle_one(&ground_plane(), &[], place_box(&stone, Point3::new(0.1, -0.2, 0.0)))
        .expect("a verdict");
    assert!(verdict.stable, "{verdict:?}");
    assert!(verdict.displacement < 1e-3, "{verdict:?}");
    assert!(verdict.rotation_deg < 0.5, "{verdict:?}");
    assert_eq!(verdict.simulated_s, 5.0);
}

#[test]
fn box_with_com_outside_support_topples() {
    let verdict = box_on_support(0.03);
    assert!(!verdict.stable, "{verdict:?}");
    assert!(verdict.rotation_deg > 36.0, "{verdict:?}");
}

#[test]
fn box_with_com_inside_support_stands() {
    let verdict = box_on_support(-0.04);
    assert!(verdict.stable, "{verdict:?}");
    assert!(verdict.displacement < 1e-3, "{verdict:?}");
}

#[test]
fn box_sticks_on_25_degree_slope() {
    let verdict = box_on_slope(25.0);
    assert!(verdict.stable, "{verdict:?}");
    assert!(verdict.displacement < 5e-3, "{verdict:?}");
}

#[test]
fn box_slides_on_40_degree_slope() {
    let verdict = box_on_slope(40.0);
    assert!(!verdict.stable, "{verdict:?}");
    assert!(verdict.rotation_deg < 5.0, "slides rather than tips: {verdict:?}");
    // Coulomb friction: a = g (sin 40° − 0.6 cos 40°) = 0.297 m/s², 1.48 m/s after 5 s.
    assert!((verdict.final_speed - 1.484).abs() < 0.02, "{verdict:?}");
}

#[test]
fn box_sticks_just_below_the_friction_angle() {
    // atan 0.6 = 30.96°: a friction model weaker than Coulomb's lets the box slide here.
    let verdict = box_on_slope(30.0);
    assert!(verdict.stable, "{verdict:?}");
    assert!(verdict.displacement < 5e-3, "{verdict:?}");
}

#[test]
fn box_slides_just_above_the_friction_angle_at_the_coulomb_rate() {
    let verdict = box_on_slope(32.5);
    // a = g (sin 32.5° − 0.6 cos 32.5°) = 0.0507 m/s²: 0.253 m/s after 5 s (still "stable" by
    // the speed limit of 1 m/s; the point here is the rate).
    let expected = 1.62 * (32.5f64.to_radians().sin() - 0.6 * 32.5f64.to_radians().cos()) * 5.0;
    assert!((verdict.final_speed - expected).abs() < 0.02, "{expected}: {verdict:?}");
}

/// The support of `box_on_support` plus, when `with_catcher`, a 0.3 m tall fixed box 0.12 m
/// beyond its toppling edge: outside the first neighbourhood, inside the path of the fall.
fn toppling_box(margin: f64, with_catcher: bool) -> LocalVerdict {
    let support = box_stone(0, Vector3::new(0.2, 0.2, 0.25));
    let catcher = box_stone(2, Vector3::new(0.2, 0.2, 0.2));
    let top = box_stone(1, Vector3::new(0.3, 0.1, 0.05));
    let mut fixed = vec![place_box(&support, Point3::new(0.0, 0.0, 0.0))];
    if with_catcher {
        fixed.push(place_box(&catcher, Point3::new(0.5, 0.0, 0.0)));
    }
    let new = place_box(&top, Point3::new(0.2 + 0.03 - 0.15, 0.05, 0.25));
    let config = PhysicsConfig { neighbourhood_margin: margin, ..PhysicsConfig::default() };
    RapierSettler { config }.settle_one(&ground_plane(), &fixed, new).expect("a verdict")
}

#[test]
fn neighbourhood_restarts_give_the_full_simulation() {
    // With a 5 cm margin the catcher is left out at first; the falling box leaves the
    // neighbourhood, and the restart must include the catcher.
    let narrow = toppling_box(0.05, true);
    let full = toppling_box(10.0, true);
    assert_eq!(narrow, full);
    // The catcher matters: without it the box ends elsewhere.
    let without = toppling_box(10.0, false);
    assert!(
        (without.settled_pose.translation.vector - full.settled_pose.translation.vector).norm()
            > 0.01,
        "{without:?} vs {full:?}"
    );
}

#[test]
fn convex_decomposition_box_stays_on_the_ground() {
    let stone = box_stone(0, Vector3::new(0.25, 0.15, 0.08));
    let config = PhysicsConfig {
        collider: cairn_physics::ColliderMode::ConvexDecomposition,
        ..PhysicsConfig::default()
    };
    let verdict = RapierSettler { config }
        .settle_one(&ground_plane(), &[], place_box(&stone, Point3::new(0.0, 0.0, 0.0)))
        .expect("a verdict");
    assert!(verdict.stable && verdict.displacement < 1e-3, "{verdict:?}");
}

#[test]
fn invalid_config_is_an_error_not_a_verdict() {
    let stone = box_stone(0, Vector3::new(0.2, 0.1, 0.05));
    let config = PhysicsConfig { dt: -0.01, ..PhysicsConfig::default() };
    let res = RapierSettler { config }.settle_one(
        &ground_plane(),
        &[],
        place_box(&stone, Point3::new(0.0, 0.0, 0.0)),
    );
    assert!(
        matches!(&res, Err(cairn_planner::SettleError::Engine(msg)) if msg.contains("`dt`")),
        "{res:?}"
    );
}

/// A box released onto a support box that overhangs a fixed block's edge (its centre of mass
/// 1 cm inside it), the new box's centre of mass at `top_x` (the support spans −0.06 … 0.04 m,
/// the fixed block ends at 0), with the support free (`released`) or held. Both boxes are
/// 0.1 × 0.15 × 0.1 m, so their common centre of mass lies half-way between theirs.
fn released_on_overhanging_support(top_x: f64, released: bool) -> bool {
    let block = box_stone(0, Vector3::new(0.2, 0.15, 0.1));
    let support = box_stone(1, Vector3::new(0.1, 0.15, 0.1));
    let top = box_stone(2, Vector3::new(0.1, 0.15, 0.1));
    let fixed = [
        place_box(&block, Point3::new(-0.2, 0.0, 0.0)),
        place_box(&support, Point3::new(-0.06, 0.0, 0.1)),
    ];
    let new = place_box(&top, Point3::new(top_x - 0.05, 0.0, 0.2));
    let released: &[usize] = if released { &[1] } else { &[] };
    settler().settle_with_supports(&ground_plane(), &fixed, released, new).expect("a verdict")
}

#[test]
fn a_released_support_tips_under_a_load_it_holds_when_fixed() {
    // The new box's centre of mass at 0.03 m: 1 cm inside the support's edge, so it stands on
    // the support held; free, the two together have theirs at 0.01 m, beyond the fixed
    // block's edge at 0, and tip off it.
    assert!(released_on_overhanging_support(0.03, false));
    assert!(!released_on_overhanging_support(0.03, true));
    // Centred over the support (at −0.01 m) both stand, free or held.
    assert!(released_on_overhanging_support(-0.01, true));
    assert!(released_on_overhanging_support(-0.01, false));
}

/// A U-shaped channel 0.3 m wide and 0.1 m high along y (its posts 0.1 m wide, the channel floor
/// 2 cm below their tops), as one closed mesh: an extruded outline turned so that it opens up.
fn channel() -> cairn_planner::TriMesh {
    let outline = [
        [0.0, 0.0],
        [0.3, 0.0],
        [0.3, 0.1],
        [0.2, 0.1],
        [0.2, 0.08],
        [0.1, 0.08],
        [0.1, 0.1],
        [0.0, 0.1],
    ];
    // Three convex quads cover the outline: the floor bar and the two posts.
    let quads = [[0, 1, 4, 5], [1, 2, 3, 4], [5, 6, 7, 0]];
    let n = outline.len() as u32;
    let turn = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2);
    let mut vertices = Vec::new();
    for z in [0.0, 0.2] {
        vertices.extend(outline.iter().map(|[x, y]| turn * Point3::new(*x, *y, z)));
    }
    let mut triangles = Vec::new();
    for [a, b, c, d] in quads {
        triangles.extend([[a, c, b], [a, d, c], [n + a, n + b, n + c], [n + a, n + c, n + d]]);
    }
    for i in 0..n {
        let j = (i + 1) % n;
        triangles.push([i, j, n + j]);
        triangles.push([i, n + j, n + i]);
    }
    cairn_planner::TriMesh { vertices, triangles }
}

/// A 6 cm cube let go 1 mm above the posts of a fixed channel, over its 2 cm deep floor: on the
/// channel's convex hull (which bridges it) the cube stays up there and would still fall 2 cm on
/// the real meshes; on its convex decomposition it drops onto the floor and rests on it.
#[test]
fn a_stone_rests_on_the_real_floor_of_a_channel_only_with_decompositions() {
    use cairn_planner::exact::{Solid, support_drops};
    let channel = crate::util::stone(0, channel());
    let cube = box_stone(1, Vector3::new(0.06, 0.06, 0.06));
    let fixed = [PlacedStone {
        stone: &channel,
        pose: crate::util::pose(&channel, nalgebra::Isometry3::identity()),
    }];
    let new = place_box(&cube, Point3::new(0.12, -0.13, 0.101));
    let solids = [Solid::new(&channel.mesh), Solid::new(&cube.mesh)];
    for (collider, floor) in [
        (cairn_physics::ColliderMode::ConvexHull, false),
        (cairn_physics::ColliderMode::ConvexDecomposition, true),
    ] {
        let config = PhysicsConfig { collider, ..PhysicsConfig::default() };
        let verdict =
            RapierSettler { config }.settle_one(&ground_plane(), &fixed, new).expect("a verdict");
        let bottom = solids[1].world_aabb(&verdict.settled_pose).min.z;
        let fall = support_drops(
            &ground_plane(),
            &[(&solids[0], fixed[0].pose), (&solids[1], verdict.settled_pose)],
        )[1];
        if floor {
            assert!((bottom - 0.08).abs() < 2e-3 && fall < 1e-3, "{collider:?}: {bottom} {fall}");
        } else {
            assert!((bottom - 0.1).abs() < 2e-3, "{collider:?}: {bottom}");
            assert!((fall - (bottom - 0.08)).abs() < 1e-9, "{collider:?}: {bottom} {fall}");
        }
    }
}

/// A box toppling off its support beside a row of fixed boxes near and far: the local check
/// told the fixed stones' boxes gives `settle_one`'s verdict, number for number, and refuses
/// boxes that do not match the fixed stones.
#[test]
fn the_fixed_stones_boxes_given_give_the_same_verdict() {
    let support = box_stone(0, Vector3::new(0.2, 0.2, 0.25));
    let block = box_stone(1, Vector3::new(0.1, 0.1, 0.1));
    let top = box_stone(2, Vector3::new(0.3, 0.1, 0.05));
    let mut fixed = vec![place_box(&support, Point3::new(0.0, 0.0, 0.0))];
    // Blocks from beside the support to 3 m away: near ones reach the neighbourhood, far ones
    // do not, and the toppling box's restarts take more of them.
    for n in 0..12 {
        fixed.push(place_box(&block, Point3::new(0.25 + 0.25 * f64::from(n), 0.0, 0.0)));
    }
    let new = place_box(&top, Point3::new(0.2 + 0.03 - 0.15, 0.05, 0.25));
    let boxes: Vec<_> = fixed.iter().map(|p| p.stone.world_aabb(&p.pose)).collect();
    let plain = settler().settle_one(&ground_plane(), &fixed, new).expect("a verdict");
    let told =
        settler().settle_one_with_boxes(&ground_plane(), &fixed, &boxes, new).expect("a verdict");
    assert!(!plain.stable, "{plain:?}");
    assert_eq!(plain, told);
    let err = settler().settle_one_with_boxes(&ground_plane(), &fixed, &boxes[1..], new);
    assert!(err.is_err(), "{err:?}");
}

/// A check that may be abandoned gives the plain verdict (stands, topples) while its flag stays
/// clear, and gives up with no verdict once the flag is set.
#[test]
fn a_check_abandoned_gives_no_verdict_and_one_not_abandoned_the_plain_one() {
    use std::sync::atomic::AtomicBool;
    let support = box_stone(0, Vector3::new(0.2, 0.2, 0.25));
    let top = box_stone(1, Vector3::new(0.3, 0.1, 0.05));
    let fixed = vec![place_box(&support, Point3::new(0.0, 0.0, 0.0))];
    let boxes: Vec<_> = fixed.iter().map(|p| p.stone.world_aabb(&p.pose)).collect();
    for (x, stands) in [(0.0, true), (0.2 + 0.03 - 0.15, false)] {
        let new = place_box(&top, Point3::new(x, 0.05, 0.25));
        let plain = settler().settle_one(&ground_plane(), &fixed, new).expect("a verdict");
        assert_eq!(plain.stable, stands, "{plain:?}");
        let clear = AtomicBool::new(false);
        let kept = settler()
            .settle_one_unless(&ground_plane(), &fixed, &boxes, new, &clear)
            .expect("a verdict");
        assert_eq!(kept, Some(plain));
        let set = AtomicBool::new(true);
        let abandoned = settler()
            .settle_one_unless(&ground_plane(), &fixed, &boxes, new, &set)
            .expect("no error");
        assert_eq!(abandoned, None);
    }
    let new = place_box(&top, Point3::new(0.0, 0.05, 0.25));
    let err = settler().settle_one_unless(
        &ground_plane(),
        &fixed,
        &boxes[1..],
        new,
        &AtomicBool::new(false),
    );
    assert!(err.is_err(), "{err:?}");
}
