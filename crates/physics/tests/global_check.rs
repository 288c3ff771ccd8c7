use nalgebra::{Isometry3, Point3, Vector3};

use cairn_physics::{
    GlobalReport, PhysicsConfig, SettleFrame, settle_structure, settle_structure_until,
};
use cairn_planner::{Ground, PlacedStone, Stone};

use crate::util::{arch_voussoirs, box_stone, place_box, pose, stone};

fn ground_plane() -> Ground {
    Ground::plane(0.0)
}

/// Three 0.3 × 0.15 × 0.1 m boxes stacked, each overhanging the one below by `fraction` of its
/// length along +x.
fn corbel(fraction: f64) -> GlobalReport {
    let boxes: Vec<Stone> = (0..3).map(|i| box_stone(i, Vector3::new(0.3, 0.15, 0.1))).collect();
    let placed: Vec<PlacedStone<'_>> = boxes
        .iter()
        .enumerate()
        .map(|(i, b)| place_box(b, Point3::new(0.3 * fraction * i as f64, 0.0, 0.1 * i as f64)))
        .collect();
    settle_structure(&ground_plane(), &placed, &PhysicsConfig::default(), &mut |_| {})
        .expect("a report")
}

/// A semicircular arch of 12 voussoirs (inner radius 0.4 m, 0.15 m thick, 0.2 m deep) on the
/// ground, leaving out the voussoirs listed in `missing`.
fn arch(missing: &[usize]) -> GlobalReport {
    let stones: Vec<Stone> = arch_voussoirs(12, 0.4, 0.55, 0.2)
        .into_iter()
        .enumerate()
        .map(|(k, mesh)| stone(k as u32, mesh))
        .collect();
    let placed: Vec<PlacedStone<'_>> = stones
        .iter()
        .enumerate()
        .filter(|(k, _)| !missing.contains(k))
        .map(|(_, s)| PlacedStone { stone: s, pose: pose(s, Isometry3::identity()) })
        .collect();
    settle_structure(&ground_plane(), &placed, &PhysicsConfig::default(), &mut |_| {})
        .expect("a report")
}

#[test]
fn corbel_overhanging_20_percent_stands() {
    let report = corbel(0.2);
    assert!(report.stands, "{report:#?}");
}

#[test]
fn corbel_overhanging_60_percent_falls() {
    let report = corbel(0.6);
    assert!(!report.stands, "{report:#?}");
    // The top box falls off.
    assert!(report.stones[2].displacement > 0.05, "{report:#?}");
}

#[test]
fn semicircular_arch_stands() {
    let report = arch(&[]);
    assert!(report.stands, "{report:#?}");
}

#[test]
fn arch_without_keystone_falls() {
    // Twelve equal voussoirs meet in a joint at the crown; the stone on the +x side of it
    // (75°–90°) plays the keystone here.
    let report = arch(&[5]);
    assert!(!report.stands, "{report:#?}");
}

#[test]
fn frames_arrive_at_the_configured_rate() {
    let boxes = [box_stone(0, Vector3::new(0.2, 0.1, 0.05))];
    let placed = [place_box(&boxes[0], Point3::new(0.0, 0.0, 0.0))];
    let config = PhysicsConfig { duration: 1.0, ..PhysicsConfig::default() };
    let mut times = Vec::new();
    let report = settle_structure(&ground_plane(), &placed, &config, &mut |frame: &SettleFrame| {
        assert_eq!(frame.stones.len(), 1);
        times.push(frame.time_s);
    })
    .expect("a report");
    assert!(report.stands);
    // Frames at 0, then the first step at or after each k/30 s, k = 1..=30.
    assert_eq!(times.len(), 31, "{times:?}");
    assert_eq!(times[0], 0.0);
    assert!((times[30] - 1.0).abs() < 1e-12, "{times:?}");
    for (k, t) in times.iter().enumerate() {
        let due = k as f64 / 30.0;
        assert!(*t >= due - 1e-9 && *t < due + 0.01 + 1e-9, "frame {k} at {t}");
    }
}

/// A running-bond wall of 8 courses of bricks 0.2 × 0.1 × 0.07 m, two bricks deep: every brick
/// rests flat on the course below. A tall stack of many contacts must stand still, or the solver
/// cannot be trusted with planned walls.
#[test]
fn running_bond_brick_wall_stands() {
    let size = Vector3::new(0.2, 0.1, 0.07);
    let mut corners = Vec::new();
    for course in 0..8 {
        let offset = if course % 2 == 0 { 0.0 } else { 0.1 };
        for row in 0..2 {
            // Odd courses are shifted by half a brick and one brick shorter, so no brick
            // overhangs the course below.
            for col in 0..(5 - course % 2) {
                corners.push(Point3::new(
                    offset + 0.2 * col as f64,
                    0.1 * row as f64,
                    0.07 * course as f64,
                ));
            }
        }
    }
    let bricks: Vec<Stone> = (0..corners.len()).map(|i| box_stone(i as u32, size)).collect();
    let placed: Vec<PlacedStone<'_>> =
        bricks.iter().zip(&corners).map(|(b, c)| place_box(b, *c)).collect();
    let report = settle_structure(&ground_plane(), &placed, &PhysicsConfig::default(), &mut |_| {})
        .expect("a report");
    let worst = report.stones.iter().map(|s| s.displacement).fold(0.0, f64::max);
    assert!(report.stands, "worst displacement {worst} m");
    // Measured: 2.0 mm with the default 8 substeps × 2 iterations.
    assert!(worst < 0.005, "bricks crept {worst} m");
}

/// Given up at 5 cm, the check of the falling corbel stops early, its top box that far out, with
/// the whole check's verdict; the standing corbel gets exactly the whole check's report.
#[test]
fn a_check_given_up_early_stops_a_fall_and_leaves_a_standing_structure_alone() {
    let boxes: Vec<Stone> = (0..3).map(|i| box_stone(i, Vector3::new(0.3, 0.15, 0.1))).collect();
    let corbel = |fraction: f64| -> Vec<PlacedStone<'_>> {
        boxes
            .iter()
            .enumerate()
            .map(|(i, b)| place_box(b, Point3::new(0.3 * fraction * i as f64, 0.0, 0.1 * i as f64)))
            .collect()
    };
    let config = PhysicsConfig::default();
    let (full, early) = {
        let falling = corbel(0.6);
        (
            settle_structure(&ground_plane(), &falling, &config, &mut |_| {}).expect("a report"),
            settle_structure_until(&ground_plane(), &falling, &config, &mut |_| {}, 0.05)
                .expect("a report"),
        )
    };
    assert!(!full.stands && !early.stands);
    assert!(early.simulated_s < 0.5 * full.simulated_s, "{} s", early.simulated_s);
    assert!(early.stones[2].displacement > 0.05, "{early:#?}");
    assert!(early.stones.iter().all(|s| s.displacement < 0.05 + 0.01), "{early:#?}");
    let standing = corbel(0.2);
    let full = settle_structure(&ground_plane(), &standing, &config, &mut |_| {}).expect("report");
    let early = settle_structure_until(&ground_plane(), &standing, &config, &mut |_| {}, 0.05)
        .expect("a report");
    assert!(full.stands);
    assert_eq!(early, full);
}

#[test]
fn a_check_given_up_early_stops_a_stone_at_rest_beyond_the_limit() {
    // A box released 4 cm above the ground, beside a box standing on it: it drops 4 cm (beyond
    // the 2 cm limit), lands after √(2 · 0.04 / 1.62) = 0.22 s and lies still. The full check
    // runs its 5 s and finds it fallen; given up only beyond 20 cm, the check stops about half
    // a second after the landing (its pace over the last 0.5 s cannot bring it back) with the
    // same verdict.
    let boxes: Vec<Stone> = (0..2).map(|i| box_stone(i, Vector3::new(0.2, 0.15, 0.1))).collect();
    let placed = [
        place_box(&boxes[0], Point3::new(0.0, 0.0, 0.0)),
        place_box(&boxes[1], Point3::new(0.5, 0.0, 0.04)),
    ];
    let config = PhysicsConfig::default();
    let full = settle_structure(&ground_plane(), &placed, &config, &mut |_| {}).expect("report");
    let early = settle_structure_until(&ground_plane(), &placed, &config, &mut |_| {}, 0.2)
        .expect("a report");
    assert!(!full.stands && !early.stands);
    assert!((full.stones[1].displacement - 0.04).abs() < 2e-3, "{full:#?}");
    assert!(full.stones[0].displacement < 1e-3, "{full:#?}");
    assert!((0.6..=1.5).contains(&early.simulated_s), "{} s", early.simulated_s);
    assert!((early.stones[1].displacement - 0.04).abs() < 2e-3, "{early:#?}");
}
