use nalgebra::{Isometry3, Point3, Vector3};

use cairn_physics::{PhysicsConfig, RapierSettler, settle_structure};
use cairn_planner::{Ground, PlacedStone, Settler};

use crate::util::{box_stone, icosphere, place_box, stone};

fn settler() -> RapierSettler {
    RapierSettler { config: PhysicsConfig::default() }
}

/// A 0.1 m ball of 20 480 triangles (a 5 times subdivided icosahedron) released just touching the
/// ground stays where it is: its hull's lowest point is within a sagitta (< 0.1 mm) of the sphere,
/// so the ball rests with its centre 0.1 m up. parry panicked on this hull before.
#[test]
fn a_dense_icosphere_goes_through_the_local_check() {
    let ball = stone(0, icosphere(0.1, 5));
    assert_eq!(ball.mesh.triangles().len(), 20_480);
    let pose = Isometry3::translation(0.0, 0.0, 0.1);
    let verdict = settler()
        .settle_one(&Ground::plane(0.0), &[], PlacedStone { stone: &ball, pose })
        .expect("a verdict");
    let z = verdict.settled_pose.translation.vector.z;
    assert!((z - 0.1).abs() < 1e-3, "{verdict:?}");
    assert!(verdict.final_speed.is_finite(), "{verdict:?}");
}

/// Dense balls as fixed neighbours and as the new stone: a ball dropped into the hollow between
/// four dense balls, all inside a box, rests on them (the contacts between two simplified hulls).
#[test]
fn a_dense_ball_rests_on_dense_balls() {
    let balls: Vec<_> = (0..5).map(|id| stone(id, icosphere(0.1, 5))).collect();
    let floor = box_stone(9, Vector3::new(1.0, 1.0, 0.05));
    let mut fixed = vec![place_box(&floor, Point3::new(-0.5, -0.5, -0.05))];
    for (k, (dx, dy)) in [(-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0), (1.0, 1.0)].iter().enumerate() {
        fixed.push(PlacedStone {
            stone: &balls[k],
            pose: Isometry3::translation(0.1 * dx, 0.1 * dy, 0.1),
        });
    }
    // Touching the four: centres 0.2 m apart, so 0.1·√2 horizontally, 0.1·√2 up.
    let top = 0.1 + 0.1 * 2f64.sqrt();
    let new = PlacedStone { stone: &balls[4], pose: Isometry3::translation(0.0, 0.0, top + 1e-3) };
    let verdict = settler().settle_one(&Ground::plane(-0.05), &fixed, new).expect("a verdict");
    assert!(verdict.stable, "{verdict:?}");
    let z = verdict.settled_pose.translation.vector.z;
    assert!((z - top).abs() < 2e-3, "rests at {z}, expected {top}: {verdict:?}");

    // The global check of the same pile, every stone free, runs too.
    let mut all = fixed.clone();
    all.push(PlacedStone { stone: &balls[4], pose: Isometry3::translation(0.0, 0.0, top) });
    let report =
        settle_structure(&Ground::plane(-0.05), &all, &PhysicsConfig::default(), &mut |_| {})
            .expect("a report");
    assert_eq!(report.stones.len(), all.len());
}
