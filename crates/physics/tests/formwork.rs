use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector3};

use cairn_physics::{
    GlobalReport, MAX_STEPS, PhysicsConfig, RapierSettler, SettleFrame, settle_structure,
};
use cairn_planner::{Formwork, Ground, HalfSpace, PlacedStone, Settler, Stone, WallParams, wall};

use crate::util::{box_stone, place_box, pose, world_box};

/// Width (x), depth (y) and height (z) of the leaning box, metres.
const LEANING: [f64; 3] = [0.05, 0.1, 0.3];
/// Its lean from the vertical towards −x, degrees.
const LEAN_DEG: f64 = 20.0;

/// A formwork wall on the plane x = 0, solid on x < 0.
fn wall_at_x0() -> Formwork {
    Formwork {
        walls: vec![HalfSpace {
            point: Point3::origin(),
            normal: Unit::new_normalize(Vector3::x()),
        }],
        solids: Vec::new(),
        held: false,
    }
}

/// The ground plane z = 0, with `formwork`.
fn ground_with(formwork: Option<Formwork>) -> Ground {
    Ground { formwork, ..Ground::plane(0.0) }
}

/// The tall thin box standing on its bottom edge at x = h·sin θ, z = 0, leaning by θ = 20°
/// towards −x so that its top edge touches the plane x = 0.
///
/// Hand-computed: the centre of mass lies (h/2)·sin θ − (b/2)·cos θ = 2.78 cm beyond the edge it
/// stands on (towards the wall), so the box topples without the wall. With the wall, moments
/// about that edge give the wall's push N = W·(tan θ − b/h)/2 = 0.099·W, so the ground's friction
/// must supply 0.099·W horizontally: μ = 0.6 holds it, and it stands.
fn leaning_box() -> Stone {
    box_stone(0, Vector3::from(LEANING))
}

fn leaning_pose(stone: &Stone) -> PlacedStone<'_> {
    let theta = LEAN_DEG.to_radians();
    // R_y(−θ) takes the file frame's (x, z) to (x cos θ − z sin θ, x sin θ + z cos θ): the top
    // edge at x = 0 goes to x = −h·sin θ, so the box is shifted by h·sin θ.
    let rotation = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), -theta);
    let world_from_file =
        Isometry3::from_parts(Translation3::new(LEANING[2] * theta.sin(), 0.0, 0.0), rotation);
    PlacedStone { stone, pose: pose(stone, world_from_file) }
}

/// The x of the stone's vertex nearest −x, metres, at a world pose.
fn min_x(stone: &Stone, pose: &Isometry3<f64>) -> f64 {
    stone.mesh.vertices().iter().map(|p| (pose * p).x).fold(f64::INFINITY, f64::min)
}

fn global(ground: &Ground, placed: &[PlacedStone<'_>]) -> GlobalReport {
    settle_structure(ground, placed, &PhysicsConfig::default(), &mut |_| {}).expect("a report")
}

#[test]
fn the_hand_computed_lean_needs_the_wall() {
    // The premise of the tests below, from the pose itself: the centre of mass is beyond the
    // supporting edge by (h/2)·sin θ − (b/2)·cos θ, and the top edge touches x = 0.
    let stone = leaning_box();
    let placed = leaning_pose(&stone);
    let theta = LEAN_DEG.to_radians();
    let edge_x = LEANING[2] * theta.sin();
    let com_x = (placed.pose * stone.mass.center_of_mass).x;
    let beyond = LEANING[2] / 2.0 * theta.sin() - LEANING[0] / 2.0 * theta.cos();
    assert!((edge_x - com_x - beyond).abs() < 1e-9, "{com_x} {edge_x}");
    assert!(beyond > 0.027);
    assert!(min_x(&stone, &placed.pose).abs() < 1e-9);
}

#[test]
fn a_box_leaning_on_the_formwork_stands_in_it_and_falls_when_it_is_struck() {
    let stone = leaning_box();
    let placed = [leaning_pose(&stone)];
    let report = global(&ground_with(Some(wall_at_x0())), &placed);
    let config = PhysicsConfig::default();
    let held = report.with_formwork.as_ref().expect("a phase with formwork");
    // Phase 1: held by the wall, and not through it (a fixed half-space stops it).
    assert!(held.stands, "{held:#?}");
    assert!(held.stones[0].displacement < 2e-3, "{held:#?}");
    assert!(held.stones[0].rotation_deg < 1.0, "{held:#?}");
    assert!(min_x(&stone, &held.stones[0].settled_pose) > -1e-3, "{held:#?}");
    assert!((held.simulated_s - config.duration).abs() < 1e-9);
    // Phase 2: the same stone topples once the wall is gone, measured from the blueprint pose.
    assert!(!report.stands, "{report:#?}");
    assert!(report.stones[0].rotation_deg > 45.0, "{report:#?}");
    assert!(report.stones[0].displacement > 0.05, "{report:#?}");
    assert!((report.simulated_s - 2.0 * config.duration).abs() < 1e-9);
}

#[test]
fn a_held_formwork_is_never_struck() {
    // The same box and wall, the wall held: one phase, in it, exactly the first phase of the
    // check that strikes it (the same world until the strike), and the box stands.
    let stone = leaning_box();
    let placed = [leaning_pose(&stone)];
    let struck = global(&ground_with(Some(wall_at_x0())), &placed);
    let ground = ground_with(Some(wall_at_x0())).with_formwork_held();
    assert!(ground.formwork.as_ref().is_some_and(|f| f.held));
    let held = global(&ground, &placed);
    assert!(held.with_formwork.is_none(), "{held:#?}");
    assert!(held.stands, "{held:#?}");
    assert!((held.simulated_s - PhysicsConfig::default().duration).abs() < 1e-9);
    let first = struck.with_formwork.expect("two phases");
    assert_eq!(held.stones, first.stones);
    // The planner's check (given up early on a fall) keeps a held formwork for its one phase.
    let settler = RapierSettler { config: PhysicsConfig::default() };
    let verdict = settler.stands_free(&ground, &placed).expect("a verdict").expect("a check");
    assert!(verdict.stands && verdict.max_displacement < 2e-3, "{verdict:?}");
    let verdict = settler
        .stands_free(&ground_with(Some(wall_at_x0())), &placed)
        .expect("a verdict")
        .expect("a check");
    assert!(!verdict.stands && verdict.max_displacement > 0.05, "{verdict:?}");
}

#[test]
fn without_formwork_the_leaning_box_falls_in_one_phase() {
    let stone = leaning_box();
    let report = global(&ground_with(None), &[leaning_pose(&stone)]);
    assert!(report.with_formwork.is_none());
    assert!(!report.stands, "{report:#?}");
    assert!(report.stones[0].rotation_deg > 45.0, "{report:#?}");
    assert!((report.simulated_s - PhysicsConfig::default().duration).abs() < 1e-9);
}

#[test]
fn the_local_check_holds_the_box_only_with_the_formwork() {
    let stone = leaning_box();
    let settler = RapierSettler { config: PhysicsConfig::default() };
    let with = settler.settle_one(&ground_with(Some(wall_at_x0())), &[], leaning_pose(&stone));
    let with = with.expect("a verdict");
    assert!(with.stable && with.displacement < 2e-3, "{with:?}");
    let without = settler.settle_one(&ground_with(None), &[], leaning_pose(&stone));
    let without = without.expect("a verdict");
    assert!(!without.stable && without.rotation_deg > 36.0, "{without:?}");
}

#[test]
fn a_wall_with_its_formwork_off_is_checked_as_before() {
    // The wall knows its formwork but leaves it out of the physics until asked.
    let mut structure =
        wall(&WallParams { length: 0.7, width: 0.4, height: 0.7, layer_height: None }, 0.01)
            .unwrap();
    structure.set_formwork(false).unwrap();
    let stone = leaning_box();
    // The leaning box moved inside the wall: its top edge on the wall's x = 0 face.
    let mut placed = leaning_pose(&stone);
    placed.pose = Isometry3::translation(0.0, 0.1, 0.0) * placed.pose;
    let off = global(&structure.ground, &[placed]);
    assert_eq!(off, global(&Ground::plane(0.0), &[placed]));
    assert!(off.with_formwork.is_none() && !off.stands);
    // On: the x = 0 face holds it.
    structure.set_formwork(true).unwrap();
    let on = global(&structure.ground, &[placed]);
    assert!(on.with_formwork.expect("two phases").stands);
}

#[test]
fn striking_continues_the_same_simulation() {
    // An empty formwork strikes nothing: its two phases are one run of twice the duration,
    // bit for bit (the second phase continues the state of the first, velocities included).
    let stone = leaning_box();
    let placed = [leaning_pose(&stone)];
    let config = PhysicsConfig::default();
    let two_phases =
        settle_structure(&ground_with(Some(Formwork::default())), &placed, &config, &mut |_| {})
            .expect("a report");
    let long = PhysicsConfig { duration: 2.0 * config.duration, ..config.clone() };
    let one_run = settle_structure(&ground_with(None), &placed, &long, &mut |_| {}).unwrap();
    assert_eq!(two_phases.stones, one_run.stones);
    assert_eq!(two_phases.stands, one_run.stands);
    let half = PhysicsConfig { duration: config.duration, ..config };
    let first = settle_structure(&ground_with(None), &placed, &half, &mut |_| {}).unwrap();
    assert_eq!(two_phases.with_formwork.expect("a first phase").stones, first.stones);
}

#[test]
fn a_stone_on_a_formwork_solid_drops_to_the_ground_when_it_is_struck() {
    // A 0.4 × 0.4 × 0.1 m block of formwork on the ground carries a 0.2 × 0.1 × 0.05 m box; once
    // the block is struck the box falls flat onto the ground: 0.1 m straight down.
    let block = world_box(
        Vector3::new(0.4, 0.4, 0.1),
        Point3::new(0.0, 0.0, 0.05),
        UnitQuaternion::identity(),
    );
    let formwork = Formwork { walls: Vec::new(), solids: vec![block], held: false };
    let stone = box_stone(0, Vector3::new(0.2, 0.1, 0.05));
    let placed = [place_box(&stone, Point3::new(-0.1, -0.05, 0.1))];
    let report = global(&ground_with(Some(formwork)), &placed);
    let held = report.with_formwork.as_ref().expect("a phase with formwork");
    assert!(held.stands && held.stones[0].displacement < 1e-3, "{held:#?}");
    let s = &report.stones[0];
    assert!((s.displacement - 0.1).abs() < 2e-3, "{s:?}");
    assert!(s.rotation_deg < 1.0, "{s:?}");
    assert!(!report.stands, "a 0.1 m drop is beyond the 2 cm displacement limit");
}

#[test]
fn frames_say_when_the_formwork_stands() {
    let stone = leaning_box();
    let placed = [leaning_pose(&stone)];
    let config = PhysicsConfig { duration: 1.0, ..PhysicsConfig::default() };
    let mut frames: Vec<(f64, bool)> = Vec::new();
    settle_structure(&ground_with(Some(wall_at_x0())), &placed, &config, &mut |f: &SettleFrame| {
        frames.push((f.time_s, f.formwork));
    })
    .expect("a report");
    // 31 frames in each second (0 and k/30 s), the time running on through the second phase.
    assert_eq!(frames.len(), 61, "{frames:?}");
    assert!((frames[60].0 - 2.0).abs() < 1e-9);
    for (t, formwork) in &frames {
        assert_eq!(*formwork, *t <= 1.0 + 1e-9, "{frames:?}");
    }
    assert!(frames.windows(2).all(|w| w[0].0 < w[1].0));
}

/// The step cap bounds the whole global check: with formwork, both phases together.
#[test]
fn the_step_cap_bounds_both_phases_with_formwork() {
    let stone = leaning_box();
    let placed = [leaning_pose(&stone)];
    // One step over half the cap a phase: within the cap for one phase, over it for two.
    let dt = 1.0 / (MAX_STEPS / 2 + 1) as f64;
    let config = PhysicsConfig { duration: 1.0, dt, ..PhysicsConfig::default() };
    assert!(config.validate().is_ok());
    let err = settle_structure(&ground_with(Some(wall_at_x0())), &placed, &config, &mut |_| {})
        .expect_err("2 × 50001 steps");
    let message = err.to_string();
    assert!(message.contains("100002 steps") && message.contains(&MAX_STEPS.to_string()), "{err}");
}
