//! The assembly test of `cairn_planner::assembly` and the rapier global check judge the same
//! hand-made structures, and both agree with the hand-computed answer.

use std::sync::Arc;

use nalgebra::{Isometry3, Point3, Vector3};

use cairn_physics::{PhysicsConfig, settle_structure};
use cairn_planner::assembly::{Assembly, AssemblyParams, Block};
use cairn_planner::exact::Solid;
use cairn_planner::{Ground, PlacedStone, Stone, TriMesh};

use crate::util::{arch_voussoirs, box_stone, place_box, pose, stone};

/// Both verdicts on `placed` (every stone free, the ground plane at z = 0), with the index of the
/// block the assembly test blames.
fn verdicts(placed: &[PlacedStone<'_>]) -> (bool, bool, Option<usize>) {
    let ground = Ground::plane(0.0);
    let mut assembly = Assembly::new(&ground, AssemblyParams::default());
    for p in placed {
        let solid = Arc::new(Solid::new(&p.stone.mesh));
        assembly.push(Block::new(solid, p.pose, &p.stone.mass, false));
    }
    let report = assembly.assess().expect("an assembly verdict");
    let global = settle_structure(&ground, placed, &PhysicsConfig::default(), &mut |_| {})
        .expect("a report");
    (report.stands, global.stands, report.worst)
}

fn assert_both(placed: &[PlacedStone<'_>], stands: bool, what: &str) -> Option<usize> {
    let (assembly, global, worst) = verdicts(placed);
    assert_eq!(assembly, stands, "{what}: the assembly test says stands = {assembly}");
    assert_eq!(global, stands, "{what}: the global check says stands = {global}");
    worst
}

#[test]
fn two_stacked_boxes_stand_with_the_top_centre_of_mass_over_the_support_only() {
    let boxes: Vec<Stone> = (0..2).map(|i| box_stone(i, Vector3::new(0.3, 0.2, 0.1))).collect();
    for (overhang, stands) in [(0.1, true), (0.14, true), (0.16, false), (0.2, false)] {
        let placed = [
            place_box(&boxes[0], Point3::new(0.0, 0.0, 0.0)),
            place_box(&boxes[1], Point3::new(overhang, 0.0, 0.1)),
        ];
        let worst = assert_both(&placed, stands, &format!("overhang {overhang} m of 0.3 m"));
        if !stands {
            assert_eq!(worst, Some(1));
        }
    }
}

/// A prism 0.2 m deep (along y) whose cross-section in x-z is the quadrilateral `[x0 at z0, x1
/// at z0, x0' at z1, x1' at z1]`.
fn prism(bottom: [f64; 2], top: [f64; 2], z: [f64; 2]) -> TriMesh {
    TriMesh::hexahedron(std::array::from_fn(|i| {
        let (u, v, w) = (i & 1, (i >> 1) & 1, i >> 2);
        let xs = if w == 0 { bottom } else { top };
        Point3::new(xs[u], 0.2 * v as f64, z[w])
    }))
}

#[test]
fn a_stone_stable_on_a_fixed_support_tips_a_free_support_that_flares_outwards() {
    // The support's section widens from 0.1 m at the ground to 0.2 m at its top (0.3 m up): alone
    // its centroid is at x = 0.078 over a base [0, 0.1] and it stands. A 0.1 × 0.3 m block on its
    // outer half (centroid x = 0.15, inside the top face) brings the pair's centroid to
    // x = (0.045 · 0.0778 + 0.03 · 0.15) / 0.075 = 0.107 > 0.1: the support tips over.
    let support = stone(0, prism([0.0, 0.1], [0.0, 0.2], [0.0, 0.3]));
    let load = box_stone(1, Vector3::new(0.1, 0.2, 0.3));
    let support_placed =
        PlacedStone { stone: &support, pose: pose(&support, Isometry3::identity()) };
    assert_both(&[support_placed], true, "the flared support alone");
    let placed = [support_placed, place_box(&load, Point3::new(0.1, 0.0, 0.3))];
    assert_both(&placed, false, "the flared support with the block on its outer half");
    // On a fixed support the same block stands: the assembly test with the support fixed.
    let mut assembly = Assembly::new(&Ground::plane(0.0), AssemblyParams::default());
    for (p, fixed) in placed.iter().zip([true, false]) {
        assembly.push(Block::new(
            Arc::new(Solid::new(&p.stone.mesh)),
            p.pose,
            &p.stone.mass,
            fixed,
        ));
    }
    assert!(assembly.assess().expect("a verdict").stands);
    // A lighter block (a third of the height) keeps the pair's centroid inside: x = 0.094.
    let light = box_stone(2, Vector3::new(0.1, 0.2, 0.1));
    let placed = [support_placed, place_box(&light, Point3::new(0.1, 0.0, 0.3))];
    assert_both(&placed, true, "the flared support with a lighter block");
}

#[test]
fn a_three_block_corbel_stands_only_with_its_counterweight() {
    // The base 0.2 m long; the corbel 0.25 m from x = 0.1 (centroid 0.225, 2.5 cm past the base);
    // the counterweight 0.1 × 0.3 m over the corbel's inner end brings the pair's centroid to
    // (0.025 · 0.225 + 0.03 · 0.15) / 0.055 = 0.184, 1.6 cm inside.
    let base = box_stone(0, Vector3::new(0.2, 0.2, 0.1));
    let corbel = box_stone(1, Vector3::new(0.25, 0.2, 0.1));
    let weight = box_stone(2, Vector3::new(0.1, 0.2, 0.3));
    let two = [
        place_box(&base, Point3::new(0.0, 0.0, 0.0)),
        place_box(&corbel, Point3::new(0.1, 0.0, 0.1)),
    ];
    let worst = assert_both(&two, false, "the corbel without its counterweight");
    assert_eq!(worst, Some(1));
    let three = [two[0], two[1], place_box(&weight, Point3::new(0.1, 0.0, 0.2))];
    assert_both(&three, true, "the corbel with its counterweight");
}

#[test]
fn an_arch_of_voussoirs_stands_with_its_keystone_and_falls_without() {
    // The global check's own arch: 12 voussoirs, inner radius 0.4 m, 0.15 m thick.
    let stones: Vec<Stone> = arch_voussoirs(12, 0.4, 0.55, 0.2)
        .into_iter()
        .enumerate()
        .map(|(k, mesh)| stone(k as u32, mesh))
        .collect();
    let placed = |missing: Option<usize>| -> Vec<PlacedStone<'_>> {
        stones
            .iter()
            .enumerate()
            .filter(|(k, _)| Some(*k) != missing)
            .map(|(_, s)| PlacedStone { stone: s, pose: pose(s, Isometry3::identity()) })
            .collect()
    };
    assert_both(&placed(None), true, "the whole arch");
    assert_both(&placed(Some(5)), false, "the arch without its keystone");
}

#[test]
fn a_running_bond_wall_stands_and_a_brick_on_a_corner_falls() {
    let size = Vector3::new(0.2, 0.1, 0.07);
    let mut corners = Vec::new();
    // Two courses: the second shifted half a brick and one brick shorter, each of its bricks on
    // two below.
    for course in 0..2 {
        let offset = if course % 2 == 0 { 0.0 } else { 0.1 };
        for col in 0..(4 - course % 2) {
            corners.push(Point3::new(offset + 0.2 * col as f64, 0.0, 0.07 * course as f64));
        }
    }
    let bricks: Vec<Stone> = (0..=corners.len()).map(|i| box_stone(i as u32, size)).collect();
    let wall: Vec<PlacedStone<'_>> =
        bricks.iter().zip(&corners).map(|(b, c)| place_box(b, *c)).collect();
    assert_both(&wall, true, "the running-bond wall");
    // One more brick on the top course's last brick (x in [0.5, 0.7]), shifted 0.13 m out and
    // 0.06 m aside: it rests on the corner only, its centre of mass past both edges.
    let mut corner = wall.clone();
    corner.push(place_box(&bricks[corners.len()], Point3::new(0.63, 0.06, 0.14)));
    let worst = assert_both(&corner, false, "a brick balanced on a corner");
    assert_eq!(worst, Some(corners.len()));
}
