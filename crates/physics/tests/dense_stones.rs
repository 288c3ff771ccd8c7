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

/// A smooth pebble of 20 480 triangles: the subdivided icosahedron stretched to semi-axes `axes`.
fn dense_pebble(id: u32, axes: [f64; 3]) -> cairn_planner::Stone {
    let mut mesh = icosphere(1.0, 5);
    for p in &mut mesh.vertices {
        *p = Point3::new(p.x * axes[0], p.y * axes[1], p.z * axes[2]);
    }
    stone(id, mesh)
}

/// A small wall planned from dense pebbles with the real local check completes: every pebble's
/// check runs (none fails, so none is set aside), and some are placed.
#[test]
fn a_wall_of_dense_pebbles_is_planned_to_the_end() {
    use cairn_planner::{
        DrawMode, NoObserver, PlacementParams, PlanConfig, WallParams, plan, pose_rotations, wall,
    };
    let structure =
        wall(&WallParams { length: 0.3, width: 0.12, height: 0.06, layer_height: None }, 0.01)
            .expect("a wall");
    let stones: Vec<_> =
        (0..4).map(|k| dense_pebble(k, [0.05 + 0.005 * f64::from(k), 0.04, 0.022])).collect();
    let config = PlanConfig {
        placement: PlacementParams { rotations: pose_rotations(4), ..PlacementParams::default() },
        draw: DrawMode::WithoutReplacement,
        max_consecutive_failures: 4,
        placement_attempts: 2,
        ..PlanConfig::default()
    };
    let layout = plan(&structure, &stones, &config, Some(&settler()), &mut NoObserver)
        .expect("the run completes");
    let s = &layout.summary;
    assert!(s.physics_checked);
    assert_eq!(s.n_check_failed, 0, "{s:?}");
    assert!(s.n_placed >= 2, "{s:?}");
}
