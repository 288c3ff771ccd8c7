//! Far from the origin: rapier's `f32` has 6 cm resolution a thousand kilometres out, so the
//! global check simulates each group of stones that can meet about its own centre, and reports
//! in `f64`.

use nalgebra::{Point3, Translation3, Vector3};

use cairn_physics::{GlobalReport, MAX_STEPS, PhysicsConfig, settle_structure};
use cairn_planner::{Ground, PlacedStone, Stone};

use crate::util::{box_stone, place_box};

/// Three 0.3 × 0.15 × 0.1 m boxes stacked, each overhanging the one below by `fraction` of its
/// length, the lowest one's minimum corner at `corner`; plus `extra` stones placed as given.
fn corbel_at(boxes: &[Stone], fraction: f64, corner: Point3<f64>) -> Vec<PlacedStone<'_>> {
    boxes
        .iter()
        .take(3)
        .enumerate()
        .map(|(i, b)| {
            place_box(b, corner + Vector3::new(0.3 * fraction * i as f64, 0.0, 0.1 * i as f64))
        })
        .collect()
}

fn boxes() -> Vec<Stone> {
    (0..4).map(|i| box_stone(i, Vector3::new(0.3, 0.15, 0.1))).collect()
}

fn settle(ground: &Ground, placed: &[PlacedStone<'_>]) -> GlobalReport {
    settle_structure(ground, placed, &PhysicsConfig::default(), &mut |_| {}).expect("a report")
}

/// A box released 1000 km above the ground falls freely: ½ g t² = 20.25 m in the 5 s at lunar
/// gravity, reaching g t = 8.1 m/s (rapier's semi-implicit Euler steps give 20.29 m).
#[test]
fn a_stone_a_thousand_km_up_falls_half_g_t_squared() {
    let boxes = boxes();
    let config = PhysicsConfig::default();
    let t = config.duration;
    let fall = 0.5 * config.gravity * t * t;
    let alone = [place_box(&boxes[3], Point3::new(0.2, -0.4, 1e6))];
    // With a structure on the ground beside (1000 km below) it, the structure is unchanged.
    let mut beside = corbel_at(&boxes, 0.2, Point3::origin());
    beside.push(alone[0]);
    let only_corbel = settle(&Ground::plane(0.0), &beside[..3]);
    for (placed, what) in [(&alone[..], "alone"), (&beside[..], "above a corbel")] {
        let report = settle(&Ground::plane(0.0), placed);
        let fallen = report.stones.last().expect("the high stone");
        assert!(
            (fallen.displacement - fall).abs() < 0.01 * fall,
            "{what}: fell {} m, expected {fall} m",
            fallen.displacement
        );
        assert!((fallen.final_speed - config.gravity * t).abs() < 1e-3 * config.gravity * t);
        let dz = fallen.settled_pose.translation.z - placed.last().unwrap().pose.translation.z;
        assert!((dz + fall).abs() < 0.01 * fall, "{what}: moved {dz} m in z");
        assert!(!report.stands, "a falling stone does not stand");
        if placed.len() > 1 {
            assert_eq!(report.stones[..3], only_corbel.stones[..], "the corbel changed");
        }
    }
}

/// The same corbels moved 1000 km along the ground and 1000 km up with their ground settle as
/// they do at the origin: the same verdict, displacements and settled poses to a micrometre.
#[test]
fn a_structure_far_from_the_origin_settles_as_at_the_origin() {
    let boxes = boxes();
    for fraction in [0.2, 0.6] {
        let home = settle(&Ground::plane(0.0), &corbel_at(&boxes, fraction, Point3::origin()));
        for offset in [Vector3::new(1e6, -2e6, 0.0), Vector3::new(-3e5, 0.0, 1e6)] {
            let placed = corbel_at(&boxes, fraction, Point3::from(offset));
            let far = settle(&Ground::plane(offset.z), &placed);
            assert_eq!(far.stands, home.stands, "{fraction} at {offset:?}");
            for (a, b) in far.stones.iter().zip(&home.stones) {
                assert!((a.displacement - b.displacement).abs() < 1e-6, "{a:?} vs {b:?}");
                assert!((a.rotation_deg - b.rotation_deg).abs() < 1e-4, "{a:?} vs {b:?}");
                let back = Translation3::from(-offset) * a.settled_pose;
                let moved = back.translation.vector - b.settled_pose.translation.vector;
                assert!(moved.norm() < 1e-6, "{fraction} at {offset:?}: {moved:?}");
            }
            if fraction > 0.5 {
                assert!(far.stones[2].displacement > 0.05, "the top box must fall off: {far:#?}");
            }
        }
    }
}

/// The global check takes at most `MAX_STEPS` steps in all, whoever calls it.
#[test]
fn the_global_check_refuses_more_than_max_steps() {
    let boxes = boxes();
    let placed = corbel_at(&boxes, 0.2, Point3::origin());
    let config = PhysicsConfig { duration: 1e9, ..PhysicsConfig::default() };
    let err = settle_structure(&Ground::plane(0.0), &placed, &config, &mut |_| {})
        .expect_err("1e11 steps");
    assert!(err.to_string().contains(&MAX_STEPS.to_string()), "{err}");
}
