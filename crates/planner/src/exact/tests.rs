use std::sync::Arc;

use cairn_voxel::BoxShape;
use nalgebra::{Translation3, UnitQuaternion};

use super::*;
use crate::mesh::TriMesh;
use crate::settle::Ground;
use crate::testutil::lumpy_stone;

const RES: f64 = 1e-5;

fn cube(min: [f64; 3], max: [f64; 3]) -> Solid {
    Solid::new(
        &ClosedMesh::new(TriMesh::cuboid(Point3::from(min), Point3::from(max))).expect("cube"),
    )
}

fn at(x: f64, y: f64, z: f64) -> Isometry3<f64> {
    Isometry3::translation(x, y, z)
}

/// An L-shaped prism: the square [0, 2]² minus [1, 2]², extruded over z ∈ [0, 1].
fn l_shape() -> Solid {
    let outline = [[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [1.0, 1.0], [1.0, 2.0], [0.0, 2.0]];
    let mut vertices = Vec::new();
    for z in [0.0, 1.0] {
        vertices.extend(outline.iter().map(|[x, y]| Point3::new(*x, *y, z)));
    }
    let n = outline.len() as u32;
    let mut triangles = Vec::new();
    // Both caps are fans from (0, 0), which sees the whole outline.
    for i in 1..n - 1 {
        triangles.push([0, i + 1, i]);
        triangles.push([n, n + i, n + i + 1]);
    }
    for i in 0..n {
        let j = (i + 1) % n;
        triangles.push([i, j, n + j]);
        triangles.push([i, n + j, n + i]);
    }
    Solid::new(&ClosedMesh::new(TriMesh { vertices, triangles }).expect("L shape"))
}

#[test]
fn cubes_three_millimetres_into_each_other_give_three_millimetres() {
    let a = cube([0.0; 3], [0.1; 3]);
    // Face to face, and with the second cube also offset sideways (no shared edges).
    for (dy, dz) in [(0.0, 0.0), (0.02, -0.013)] {
        let p = penetration(&a, &at(0.0, 0.0, 0.0), &a, &at(0.097, dy, dz), RES);
        assert!((p.depth - 0.003).abs() <= 1e-4, "{p:?}");
        // The push takes the first cube out along −x.
        assert!((p.push - Vector3::new(-p.depth, 0.0, 0.0)).norm() < 1e-4, "{p:?}");
        assert!(intersects(&a, &at(0.0, 0.0, 0.0), &a, &at(0.097, dy, dz)));
    }
}

#[test]
fn touching_and_apart_cubes_give_zero() {
    let a = cube([0.0; 3], [0.1; 3]);
    for x in [0.1, 0.1005, 0.3] {
        let p = penetration(&a, &at(0.0, 0.0, 0.0), &a, &at(x, 0.01, 0.0), RES);
        assert!(p.depth < 1e-6, "{x}: {p:?}");
    }
    assert!(!intersects(&a, &at(0.0, 0.0, 0.0), &a, &at(0.1005, 0.0, 0.0)));
}

#[test]
fn a_concave_stone_does_not_touch_a_cube_inside_its_hull() {
    let l = l_shape();
    let c = cube([1.3, 1.3, 0.3], [1.7, 1.7, 0.7]);
    let id = Isometry3::identity();
    assert_eq!(penetration(&l, &id, &c, &id, RES).depth, 0.0);
    assert!(!intersects(&l, &id, &c, &id));
    // Moved 5 mm into the L's inner face, it does penetrate.
    let p = penetration(&l, &id, &c, &at(-0.305, 0.0, 0.0), RES);
    assert!((p.depth - 0.005).abs() < 1e-4, "{p:?}");
}

#[test]
fn a_cube_inside_another_is_found() {
    let big = cube([0.0; 3], [1.0; 3]);
    let small = cube([0.4; 3], [0.6; 3]);
    let id = Isometry3::identity();
    // The small cube's surface lies 0.4 m deep in the big one at its farthest point; its faces'
    // centres are 0.4 m from the big cube's faces.
    let p = penetration(&big, &id, &small, &id, RES);
    assert!((p.depth - 0.4).abs() < 1e-4, "{p:?}");
    assert!(intersects(&big, &id, &small, &id));
}

#[test]
fn a_stone_four_millimetres_through_a_boundary_face_gives_four_millimetres() {
    let region = Region::convex(BoxShape {
        min: Point3::new(0.0, 0.0, 0.0),
        max: Point3::new(0.7, 0.4, 0.7),
    });
    let c = cube([0.0; 3], [0.1; 3]);
    let b = breach(&c, &at(0.604, 0.2, 0.3), &region, RES);
    assert!((b.depth - 0.004).abs() < 1e-4, "{b:?}");
    assert!((b.push - Vector3::new(-0.004, 0.0, 0.0)).norm() < 1e-4, "{b:?}");
    // Rotated 30° about z and pushed through the y = 0 face by a corner.
    let pose = Isometry3::from_parts(
        Translation3::new(0.3, -0.004, 0.2),
        UnitQuaternion::from_euler_angles(0.0, 0.0, 30f64.to_radians()),
    );
    let lowest_y = c.vertices().iter().map(|v| (pose * v).y).fold(f64::INFINITY, f64::min);
    let b = breach(&c, &pose, &region, RES);
    assert!((b.depth + lowest_y).abs() < 1e-4, "{b:?} vs {lowest_y}");
    assert_eq!(breach(&c, &at(0.3, 0.2, 0.3), &region, RES).depth, 0.0);
}

#[test]
fn below_plane_is_the_lowest_vertex() {
    let c = cube([0.0; 3], [0.1; 3]);
    let pose = Isometry3::from_parts(
        Translation3::new(0.0, 0.0, 0.05),
        UnitQuaternion::from_euler_angles(0.3, 0.2, 0.0),
    );
    let lowest = c.vertices().iter().map(|v| (pose * v).z).fold(f64::INFINITY, f64::min);
    assert!((below_plane(&c, &pose, 0.0).depth - (-lowest).max(0.0)).abs() < 1e-12);
}

/// The depth of A in B by brute force: a dense lattice of points on every triangle of A.
fn sampled_depth(a: &Solid, pose_a: &Isometry3<f64>, b: &Solid, pose_b: &Isometry3<f64>) -> f64 {
    let a_to_b = pose_b.inverse() * pose_a;
    let n = 24;
    let mut best: f64 = 0.0;
    for t in &a.triangles {
        let [p, q, r] = t.map(|i| a_to_b * a.vertices[i as usize]);
        for i in 0..=n {
            for j in 0..=n - i {
                let (u, v) = (i as f64 / n as f64, j as f64 / n as f64);
                let x = p + (q - p) * u + (r - p) * v;
                best = best.max(b.signed_depth(&x).0);
            }
        }
    }
    best
}

#[test]
fn branch_and_bound_agrees_with_dense_sampling() {
    let a = Solid::new(&lumpy_stone(0, [0.08, 0.05, 0.04]).mesh);
    let b = Solid::new(&lumpy_stone(1, [0.06, 0.07, 0.05]).mesh);
    let mut compared = 0;
    for step in 0..30 {
        let f = f64::from(step);
        let pose_a = Isometry3::from_parts(
            Translation3::new(0.0, 0.0, 0.0),
            UnitQuaternion::from_euler_angles(0.1 * f, 0.05 * f, -0.07 * f),
        );
        let pose_b = Isometry3::from_parts(
            Translation3::new(0.04 + 0.002 * (f % 7.0), 0.01 * (f % 3.0), -0.01 + 0.001 * f),
            UnitQuaternion::from_euler_angles(-0.04 * f, 0.11 * f, 0.02 * f),
        );
        let exact = depth_in(&a, &pose_a, &b, &pose_b, RES).depth;
        let sampled = sampled_depth(&a, &pose_a, &b, &pose_b);
        // The search's value is a real point's depth, and at least what any sample found.
        assert!(exact + RES + 1e-6 >= sampled, "step {step}: {exact} < {sampled}");
        // The lattice spacing bounds how much a sample can miss (1-Lipschitz).
        let edge = 0.1 / 24.0;
        assert!(exact <= sampled + edge, "step {step}: {exact} vs {sampled}");
        compared += usize::from(sampled > 0.0);
    }
    assert!(compared > 5, "only {compared} of the poses interpenetrate");
}

/// The early-ending tests answer as the full searches do, and as dense sampling does wherever
/// the sampled depth is clear of the limit by more than the lattice can miss.
#[test]
fn the_early_ending_tests_agree_with_the_full_searches_and_sampling() {
    let a = Solid::new(&lumpy_stone(2, [0.08, 0.05, 0.04]).mesh);
    let b = Solid::new(&lumpy_stone(3, [0.06, 0.07, 0.05]).mesh);
    let region = Region::from_shape(cairn_voxel::BoxShape {
        min: Point3::new(-0.2, -0.2, -0.2),
        max: Point3::new(0.2, 0.2, 0.035),
    });
    let edge = 0.1 / 24.0;
    let (mut yes, mut no) = (0, 0);
    for step in 0..30 {
        let f = f64::from(step);
        let pose_a = Isometry3::from_parts(
            Translation3::new(0.0, 0.0, 0.0),
            UnitQuaternion::from_euler_angles(0.1 * f, 0.05 * f, -0.07 * f),
        );
        let pose_b = Isometry3::from_parts(
            Translation3::new(0.055 + 0.003 * (f % 7.0), 0.01 * (f % 3.0), -0.01 + 0.001 * f),
            UnitQuaternion::from_euler_angles(-0.04 * f, 0.11 * f, 0.02 * f),
        );
        let sampled =
            sampled_depth(&a, &pose_a, &b, &pose_b).max(sampled_depth(&b, &pose_b, &a, &pose_a));
        for limit in [0.0, 1e-4, 2e-3, 8e-3, 0.02] {
            let full = penetration_beyond(&a, &pose_a, &b, &pose_b, RES, limit).depth > limit;
            let early = penetrates_beyond(&a, &pose_a, &b, &pose_b, RES, limit);
            assert_eq!(early, full, "step {step}, limit {limit}");
            if sampled > limit + RES {
                assert!(early, "step {step}, limit {limit}: sampled {sampled}");
            }
            if sampled + edge < limit {
                assert!(!early, "step {step}, limit {limit}: sampled {sampled}");
            }
            yes += usize::from(early);
            no += usize::from(!early);
            let full = breach(&a, &pose_b, &region, RES).depth > limit;
            assert_eq!(breaches_beyond(&a, &pose_b, &region, RES, limit), full);
        }
    }
    assert!(yes > 10 && no > 10, "{yes} beyond, {no} within");
}

#[test]
fn gaps_between_cubes_and_to_a_box_are_their_distances() {
    let a = cube([0.0; 3], [0.1; 3]);
    let id = at(0.0, 0.0, 0.0);
    let gap = |a: &Solid, pa: &Isometry3<f64>, b: &Solid, pb: &Isometry3<f64>| {
        gap_within(a, pa, b, pb, 0.01).expect("within 1 cm")
    };
    // 3 mm apart face to face, and 3 mm and 4 mm apart across an edge (5 mm by Pythagoras).
    assert!((gap(&a, &id, &a, &at(0.103, 0.02, 0.0)) - 0.003).abs() < 1e-9);
    assert!((gap(&a, &id, &a, &at(0.103, 0.104, 0.0)) - 0.005).abs() < 1e-9);
    // Beyond the limit: none.
    assert_eq!(gap_within(&a, &id, &a, &at(0.103, 0.104, 0.0), 0.0049), None);
    assert_eq!(gap_within(&a, &id, &a, &at(0.5, 0.0, 0.0), 0.01), None);
    // Touching, interpenetrating, and one inside the other: no gap.
    assert!(gap(&a, &id, &a, &at(0.1, 0.0, 0.0)) < 1e-6);
    assert_eq!(gap(&a, &id, &a, &at(0.05, 0.0, 0.0)), 0.0);
    let small = cube([0.04; 3], [0.06; 3]);
    assert_eq!(gap(&small, &id, &a, &id), 0.0);
    // A cube 2 mm above a ground block and 7 mm beside it.
    let block = Aabb { min: Point3::new(-1.0, -1.0, -1.0), max: Point3::new(0.0, 1.0, 0.0) };
    let to_box = |pose: &Isometry3<f64>| gap_to_box_within(&a, pose, &block, 0.01).expect("near");
    assert!((to_box(&at(-0.05, 0.0, 0.002)) - 0.002).abs() < 1e-9);
    assert!((to_box(&at(0.007, 0.0, -0.05)) - 0.007).abs() < 1e-9);
    assert_eq!(to_box(&at(-0.05, 0.0, -0.001)), 0.0);
    assert_eq!(gap_to_box_within(&a, &at(-0.05, 0.0, 0.02), &block, 0.01), None);
    // A bar across another, turned 45° about its length so that its lowest edge runs 2 mm above
    // the other's top face: the nearest points lie inside an edge of each, no corner among them.
    let bar = |min: [f64; 3], max: [f64; 3]| cube(min, max);
    let below = bar([-0.05, -0.005, 0.0], [0.05, 0.005, 0.01]);
    let across = bar([-0.005, -0.05, -0.005], [0.005, 0.05, 0.005]);
    let lift = 0.012 + 0.005 * std::f64::consts::SQRT_2;
    let pose = Isometry3::from_parts(
        Translation3::new(0.0, 0.0, lift),
        UnitQuaternion::from_axis_angle(&Vector3::y_axis(), std::f64::consts::FRAC_PI_4),
    );
    let g = gap_within(&below, &id, &across, &pose, 0.01).expect("near");
    assert!((g - 0.002).abs() < 1e-12, "{g}");
}

#[test]
fn a_stone_is_lowered_onto_what_is_under_it() {
    let region = Region::convex(BoxShape {
        min: Point3::new(-1.0, -1.0, -1.0),
        max: Point3::new(1.0, 1.0, 1.0),
    });
    let mut obstacles = Obstacles::new(region, &crate::settle::Ground::plane(0.0));
    let c = cube([0.0; 3], [0.1; 3]);
    let rest_z = |pose: &Isometry3<f64>| {
        c.vertices().iter().map(|v| (pose * v).z).fold(f64::INFINITY, f64::min)
    };
    // 7 mm above the ground plane: lowered onto it, to within the depth resolution.
    let lowered = obstacles.lower(&c, &at(0.0, 0.0, 0.007), 0.02);
    assert!(rest_z(&lowered).abs() <= CLEAR_DEPTH + DEPTH_RESOLUTION, "{lowered:?}");
    assert_eq!((lowered.translation.x, lowered.translation.y), (0.0, 0.0));
    // On a stone whose top is at 0.1 m, 9 mm above it, half overhanging it.
    obstacles.add_stone(Arc::new(c.clone()), at(0.0, 0.0, 0.0));
    let lowered = obstacles.lower(&c, &at(0.05, 0.0, 0.109), 0.02);
    let gap_z = rest_z(&lowered) - 0.1;
    assert!(gap_z.abs() <= CLEAR_DEPTH + DEPTH_RESOLUTION, "{gap_z}");
    // Nothing within reach below (3 cm up, 2 cm of reach): unchanged. Already resting: it stays
    // (within the depth it may reach).
    let high = at(0.05, 0.0, 0.13);
    assert_eq!(obstacles.lower(&c, &high, 0.02), high);
    let again = obstacles.lower(&c, &lowered, 0.02);
    assert!((lowered.translation.z - again.translation.z).abs() <= CLEAR_DEPTH + DEPTH_RESOLUTION);
}

#[test]
fn the_push_out_clears_within_its_reach_and_refuses_beyond_it() {
    let region = Region::convex(BoxShape {
        min: Point3::new(-1.0, -1.0, -1.0),
        max: Point3::new(1.0, 1.0, 1.0),
    });
    let mut obstacles = Obstacles::new(region, &crate::settle::Ground::plane(-0.5));
    let c = cube([0.0; 3], [0.1; 3]);
    obstacles.add_stone(Arc::new(c.clone()), at(0.0, 0.0, 0.0));
    // 9 mm into the cube below: one push of 9 mm (plus a hair) clears it within a 1 cm reach.
    let cleared = obstacles.clear(&c, &at(0.0, 0.0, 0.091), 0.01).expect("within reach");
    let lowest = c.vertices().iter().map(|v| (cleared * v).z).fold(f64::INFINITY, f64::min);
    assert!((lowest - 0.1).abs() < 2.0 * CLEAR_DEPTH, "{lowest}");
    // 25 mm in: no translation of at most 1 cm takes its corners out.
    assert!(obstacles.clear(&c, &at(0.0, 0.0, 0.075), 0.01).is_none());
    // 2 cm below the ground plane, and 2 cm out of the region: the same.
    assert!(obstacles.clear(&c, &at(0.3, 0.3, -0.52), 0.01).is_none());
    assert!(obstacles.clear(&c, &at(0.92, 0.3, 0.3), 0.01).is_none());
}

/// The projection of the origin onto the intersection of half-spaces by Dykstra's alternating
/// projections: an independent (slow, iterative) reference for [`shortest_in_halfspaces`].
fn dykstra(cuts: &[obstacles::Cut]) -> Vector3<f64> {
    let mut x = Vector3::zeros();
    let mut increments = vec![Vector3::zeros(); cuts.len()];
    for _ in 0..20_000 {
        for (cut, p) in cuts.iter().zip(increments.iter_mut()) {
            let y = x + *p;
            let gap = cut.offset - cut.normal.dot(&y);
            let projected = if gap > 0.0 { y + cut.normal * gap } else { y };
            *p = y - projected;
            x = projected;
        }
    }
    x
}

#[test]
fn the_shortest_shift_in_half_spaces_is_the_hand_computed_one() {
    use obstacles::{Cut, shortest_in_halfspaces};
    let cut = |n: [f64; 3], offset: f64| Cut { normal: Vector3::from(n).normalize(), offset };
    // No constraint, or one the origin meets: no shift.
    assert_eq!(shortest_in_halfspaces(&[]), Some(Vector3::zeros()));
    assert_eq!(shortest_in_halfspaces(&[cut([1.0, 0.0, 0.0], -1.0)]), Some(Vector3::zeros()));
    // x ≥ 1 and y ≥ 2: the corner (1, 2, 0).
    let t = shortest_in_halfspaces(&[cut([1.0, 0.0, 0.0], 1.0), cut([0.0, 1.0, 0.0], 2.0)]);
    assert!((t.expect("feasible") - Vector3::new(1.0, 2.0, 0.0)).norm() < 1e-12);
    // x ≥ 1, y ≥ 3 and x + y ≥ 5: the plane x + y = 5 alone gives (2.5, 2.5), below y = 3, and
    // the corner (1, 3) has x + y = 4; the line where y = 3 meets x + y = 5 gives (2, 3).
    let t = shortest_in_halfspaces(&[
        cut([1.0, 0.0, 0.0], 1.0),
        cut([0.0, 1.0, 0.0], 3.0),
        cut([1.0, 1.0, 0.0], 5.0 / 2f64.sqrt()),
    ]);
    assert!((t.expect("feasible") - Vector3::new(2.0, 3.0, 0.0)).norm() < 1e-12);
    // Three faces of a corner: the corner itself.
    let t = shortest_in_halfspaces(&[
        cut([1.0, 0.0, 0.0], 1.0),
        cut([0.0, 1.0, 0.0], 1.0),
        cut([0.0, 0.0, 1.0], 1.0),
    ]);
    assert!((t.expect("feasible") - Vector3::new(1.0, 1.0, 1.0)).norm() < 1e-12);
    // x ≥ 1 and x ≤ 0: no common point.
    assert_eq!(
        shortest_in_halfspaces(&[cut([1.0, 0.0, 0.0], 1.0), cut([-1.0, 0.0, 0.0], 0.0)]),
        None
    );
}

#[test]
fn the_shortest_shift_in_half_spaces_agrees_with_alternating_projections() {
    use obstacles::{Cut, shortest_in_halfspaces};
    // A small deterministic generator (splitmix64): uniform numbers in [-1, 1).
    let mut state = 0x9e37_79b9_7f4a_7c15_u64;
    let mut uniform = move || {
        state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    };
    for case in 0..200 {
        // Half-spaces that all hold a common point q, so that the intersection is not empty.
        let q = Vector3::new(uniform(), uniform(), uniform()) * 0.01;
        let cuts: Vec<Cut> = (0..1 + case % 9)
            .filter_map(|_| {
                let normal = Vector3::new(uniform(), uniform(), uniform()).try_normalize(1e-6)?;
                Some(Cut { normal, offset: normal.dot(&q) - 0.005 * (uniform() + 1.0) })
            })
            .collect();
        let t = shortest_in_halfspaces(&cuts).expect("q lies in every half-space");
        let reference = dykstra(&cuts);
        assert!((t - reference).norm() < 1e-7, "case {case}: {t:?} against {reference:?}");
        assert!(cuts.iter().all(|c| c.normal.dot(&t) >= c.offset - 1e-9));
    }
}

#[test]
fn the_push_out_settles_a_stone_in_a_slot_between_two_stones() {
    let region = Region::convex(BoxShape {
        min: Point3::new(-1.0, -1.0, -1.0),
        max: Point3::new(1.0, 1.0, 1.0),
    });
    // A slot 4 mm wider than the cube, between two stones, on the ground plane z = 0.
    let slot = |width: f64| {
        let mut obstacles = Obstacles::new(region.clone(), &crate::settle::Ground::plane(0.0));
        let wall = Arc::new(cube([0.0; 3], [0.1, 0.1, 0.2]));
        obstacles.add_stone(wall.clone(), at(-0.1, 0.0, 0.0));
        obstacles.add_stone(wall, at(width, 0.0, 0.0));
        obstacles
    };
    let c = cube([0.0; 3], [0.1; 3]);
    let obstacles = slot(0.104);
    // 3 mm into the left stone and 2 mm into the ground: the shortest shift that clears both is
    // (3, 0, 2) mm, √13 = 3.61 mm long, and it leaves the right stone 1 mm away.
    let start = at(-0.003, 0.0, -0.002);
    let cleared = obstacles.clear(&c, &start, 0.01).expect("the slot is wide enough");
    let shift = cleared.translation.vector - start.translation.vector;
    assert!((shift - Vector3::new(0.003, 0.0, 0.002)).norm() < 0.3e-3, "{shift:?}");
    assert!(obstacles.violations(&c, &cleared).worst() <= CLEAR_DEPTH + DEPTH_RESOLUTION);
    // Pushed 3 mm into both sides of a slot 4 mm narrower than the cube: wedged.
    let narrow = slot(0.096);
    assert!(narrow.clear(&c, &at(-0.001, 0.0, 0.001), 0.01).is_none());
}

/// A random point in the cube `[-h, h]³` around `c`.
fn jitter(rng: &mut impl rand::RngExt, c: Point3<f64>, h: f64) -> Point3<f64> {
    c + Vector3::from_fn(|_, _| rng.random_range(-h..h))
}

#[test]
fn triangles_apart_only_when_they_are_and_whenever_they_clearly_are() {
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let (mut apart, mut crossing, mut clearly_apart) = (0, 0, 0);
    for _ in 0..20_000 {
        let c = Point3::origin();
        let p = [0; 3].map(|_| jitter(&mut rng, c, 0.01));
        let q = [0; 3].map(|_| jitter(&mut rng, c, 0.012));
        let said = triangles_apart(&p, &q, SEPARATION);
        if triangles_cross(&p, &q) {
            crossing += 1;
            assert!(!said, "crossing triangles called apart: {p:?} {q:?}");
            continue;
        }
        if said {
            apart += 1;
        }
        if rng.random_range(0..10) == 0 && sampled_distance(&p, &q) > 3e-3 {
            clearly_apart += 1;
            // Two triangles in general position that do not touch have a separating axis among
            // the eleven.
            assert!(said, "triangles millimetres apart, not found: {p:?} {q:?}");
        }
    }
    assert!(
        crossing > 1000 && clearly_apart > 300 && apart >= clearly_apart,
        "{crossing} {clearly_apart}"
    );

    // Touching at a vertex, along an edge and face to face, and a hair apart.
    let p = [Point3::new(0.0, 0.0, 0.0), Point3::new(0.01, 0.0, 0.0), Point3::new(0.0, 0.01, 0.0)];
    let shared_vertex = [p[1], Point3::new(0.02, 0.0, 0.01), Point3::new(0.02, 0.01, -0.01)];
    let shared_edge = [p[1], p[2], Point3::new(0.01, 0.01, 0.005)];
    assert!(!triangles_apart(&p, &shared_vertex, SEPARATION));
    assert!(!triangles_apart(&p, &shared_edge, SEPARATION));
    for (dz, expected) in [(0.0, false), (1e-12, false), (1e-6, true), (-1e-6, true)] {
        let lifted = p.map(|v| v + Vector3::new(0.002, 0.001, dz));
        assert_eq!(triangles_apart(&p, &lifted, SEPARATION), expected, "{dz}");
    }
    // A degenerate (zero-area) triangle through the face is never apart.
    let needle = [
        Point3::new(0.002, 0.002, -0.01),
        Point3::new(0.002, 0.002, 0.01),
        Point3::new(0.002, 0.002, 0.0),
    ];
    assert!(!triangles_apart(&p, &needle, SEPARATION));
}

#[test]
fn a_piece_crosses_a_stone_surface_when_it_meets_a_surface_triangle() {
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let (mut crossing, mut apart) = (0, 0);
    for solid in two_stones(3) {
        let surface: Vec<[Point3<f64>; 3]> =
            solid.triangles.iter().map(|t| t.map(|i| solid.vertices[i as usize])).collect();
        for _ in 0..2000 {
            // Pieces of 0.5–20 mm around a surface vertex, some crossing it and some not.
            let v = solid.vertices[rng.random_range(0..solid.vertices.len())];
            let size = 10f64.powf(rng.random_range(-3.3..-1.7));
            let c = jitter(&mut rng, v, 2.0 * size);
            let tri = [0; 3].map(|_| jitter(&mut rng, c, size));
            let said = solid.crosses(&tri);
            // Brute force over every surface triangle.
            if surface.iter().any(|s| triangles_cross(&tri, s)) {
                crossing += 1;
                assert!(said, "a crossing piece called apart: {tri:?}");
            }
            // The centre's distance to the surface (parry's point projection, which the depth
            // searches trust) less the piece's radius: a lower bound of the piece's distance.
            let centre = Point3::from((tri[0].coords + tri[1].coords + tri[2].coords) / 3.0);
            let radius = tri.iter().map(|p| (p - centre).norm()).fold(0.0, f64::max);
            let (depth, _) = solid.signed_depth(&centre);
            if depth.abs() - radius > 1e-5 {
                apart += 1;
                assert!(!said, "a piece {} m from the surface said to cross", depth.abs() - radius);
            }
        }
    }
    assert!(crossing > 500 && apart > 500, "{crossing} {apart}");
}

/// Two generated stones (the stock generator's defaults, seed `seed`).
fn two_stones(seed: u64) -> [Solid; 2] {
    let params = crate::stock::GeneratorParams { count: 2, seed, ..Default::default() };
    let meshes = crate::stock::generate_stones(&params).expect("stones");
    let mut solids = meshes.into_iter().map(|m| Solid::new(&ClosedMesh::new(m).expect("closed")));
    [solids.next().expect("two"), solids.next().expect("two")]
}

/// A pose of `b` about its box's centre, turned at random and set about `a`'s box centre at a
/// random offset of up to `reach` times `a`'s box diagonal along each axis.
fn pose_near(rng: &mut impl rand::RngExt, a: &Solid, b: &Solid, reach: f64) -> Isometry3<f64> {
    let centre = |s: &Solid| Point3::from((s.aabb.min.coords + s.aabb.max.coords) / 2.0);
    let turn = UnitQuaternion::from_euler_angles(
        rng.random_range(-3.0..3.0),
        rng.random_range(-1.5..1.5),
        rng.random_range(-3.0..3.0),
    );
    let reach = reach * (a.aabb.max - a.aabb.min).norm();
    let offset = Vector3::from_fn(|_, _| rng.random_range(-reach..reach));
    Translation3::from(centre(a).coords + offset) * turn * Translation3::from(-centre(b).coords)
}

/// The triangles of `s` at `pose`, with their boxes.
fn world_triangles(s: &Solid, pose: &Isometry3<f64>) -> (Vec<[Point3<f64>; 3]>, Vec<Aabb>) {
    let tris: Vec<[Point3<f64>; 3]> =
        s.triangles.iter().map(|t| t.map(|i| pose * s.vertices[i as usize])).collect();
    let boxes = tris.iter().map(|t| Aabb::of_points(t).expect("three points")).collect();
    (tris, boxes)
}

/// Independent bounds of the distance from triangles `tris` (world frame) to `b`'s surface at
/// `pose_b`, from parry's point projection: each triangle's centre's distance less its radius
/// (below), and the corners' distances (above).
fn distance_bounds(tris: &[[Point3<f64>; 3]], b: &Solid, pose_b: &Isometry3<f64>) -> (f64, f64) {
    let to_b = |p: &Point3<f64>| b.signed_depth(&(pose_b.inverse() * p)).0.abs();
    let above = tris.iter().flatten().map(to_b).fold(f64::INFINITY, f64::min);
    let below = tris
        .iter()
        .map(|t| {
            let c = Point3::from((t[0].coords + t[1].coords + t[2].coords) / 3.0);
            to_b(&c) - t.iter().map(|p| (p - c).norm()).fold(0.0, f64::max)
        })
        .fold(f64::INFINITY, f64::min);
    (below, above)
}

#[test]
fn stones_intersect_when_their_surfaces_cross_or_one_holds_the_other() {
    use rand::SeedableRng;
    let [a, b] = &two_stones(5);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let (mut crossing, mut apart) = (0, 0);
    for _ in 0..80 {
        let pose_b = pose_near(&mut rng, a, b, 0.45);
        let pose_a = Isometry3::identity();
        let said = intersects(a, &pose_a, b, &pose_b);
        let ((ta, ba), (tb, bb)) = (world_triangles(a, &pose_a), world_triangles(b, &pose_b));
        // Brute force: any pair of triangles crossing, or one solid inside the other (a pair
        // whose boxes do not meet cannot cross).
        let cross = (0..ta.len()).any(|i| {
            (0..tb.len()).any(|j| ba[i].intersects(&bb[j]) && triangles_cross(&ta[i], &tb[j]))
        });
        let held = a.contains(&(pose_b * b.vertices[0]))
            || b.contains(&(pose_b.inverse() * a.vertices[0]));
        if cross || held {
            crossing += 1;
            assert!(said, "intersecting stones called apart");
            continue;
        }
        // A lower bound of the surfaces' distance.
        let (bound, _) = distance_bounds(&ta, b, &pose_b);
        if bound > 1e-5 {
            apart += 1;
            assert!(!said, "stones at least {bound} m apart called intersecting");
        }
    }
    assert!(crossing > 20 && apart > 20, "{crossing} {apart}");
}

#[test]
fn the_gap_between_stones_is_the_least_distance_of_their_triangles() {
    use rand::SeedableRng;
    let [a, b] = &two_stones(5);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let (mut near, mut far) = (0, 0);
    for _ in 0..40 {
        let pose_b = pose_near(&mut rng, a, b, 0.6);
        let pose_a = Isometry3::identity();
        if intersects(a, &pose_a, b, &pose_b) {
            assert_eq!(gap_within(a, &pose_a, b, &pose_b, 0.01), Some(0.0));
            continue;
        }
        let ((ta, ba), (tb, bb)) = (world_triangles(a, &pose_a), world_triangles(b, &pose_b));
        // Brute force: every pair of triangles (skipping those whose boxes are farther apart
        // than the least distance so far: they cannot beat it).
        let box_distance = |x: &Aabb, y: &Aabb| {
            (x.min - y.max).sup(&(y.min - x.max)).sup(&Vector3::zeros()).norm()
        };
        let mut brute = f64::INFINITY;
        for (p, pb) in ta.iter().zip(&ba) {
            for (q, qb) in tb.iter().zip(&bb) {
                if box_distance(pb, qb) <= brute {
                    brute = brute.min(triangle_distance(p, q));
                }
            }
        }
        let (below, above) = distance_bounds(&ta, b, &pose_b);
        assert!(below - 1e-6 <= brute && brute <= above + 1e-6, "{below} {brute} {above}");
        for limit in [0.003, 0.01, 0.1] {
            let got = gap_within(a, &pose_a, b, &pose_b, limit);
            if brute <= limit {
                // (A's triangles are measured in B's frame here: rounding apart.)
                assert!(got.is_some_and(|g| (g - brute).abs() < 1e-12), "{got:?} {brute}");
            } else {
                assert_eq!(got, None, "limit {limit}, gap {brute}");
            }
        }
        if brute < 0.01 { near += 1 } else { far += 1 }
    }
    assert!(near >= 3 && far >= 10, "{near} {far}");
}

/// Whether segment `ab` meets triangle `t` (Möller–Trumbore, `f64`).
fn segment_meets_triangle(a: &Point3<f64>, b: &Point3<f64>, t: &[Point3<f64>; 3]) -> bool {
    let (e1, e2, d) = (t[1] - t[0], t[2] - t[0], b - a);
    let h = d.cross(&e2);
    let det = e1.dot(&h);
    if det.abs() < 1e-30 {
        return false;
    }
    let s = a - t[0];
    let u = s.dot(&h) / det;
    let q = s.cross(&e1);
    let v = d.dot(&q) / det;
    let w = e2.dot(&q) / det;
    (0.0..=1.0).contains(&u) && v >= 0.0 && u + v <= 1.0 && (0.0..=1.0).contains(&w)
}

/// Whether two triangles in general position cross: an edge of one meets the other.
fn triangles_cross(p: &[Point3<f64>; 3], q: &[Point3<f64>; 3]) -> bool {
    (0..3).any(|i| segment_meets_triangle(&p[i], &p[(i + 1) % 3], q))
        || (0..3).any(|i| segment_meets_triangle(&q[i], &q[(i + 1) % 3], p))
}

/// The distance between two triangles that do not cross, by dense sampling of both (an upper
/// bound, within about 1 % of the triangles' size of the true distance).
fn sampled_distance(p: &[Point3<f64>; 3], q: &[Point3<f64>; 3]) -> f64 {
    let samples = |t: &[Point3<f64>; 3]| {
        let n = 20;
        let mut out = Vec::new();
        for i in 0..=n {
            for j in 0..=n - i {
                let (u, v) = (f64::from(i) / f64::from(n), f64::from(j) / f64::from(n));
                out.push(t[0] + (t[1] - t[0]) * u + (t[2] - t[0]) * v);
            }
        }
        out
    };
    let (sp, sq) = (samples(p), samples(q));
    sp.iter().flat_map(|a| sq.iter().map(move |b| (a - b).norm())).fold(f64::INFINITY, f64::min)
}

#[test]
fn a_cube_above_another_drops_by_the_gap_and_misses_it_beside_it() {
    let (a, b) = (cube([0.0, 0.0, 0.0], [1.0, 1.0, 1.0]), cube([0.0, 0.0, 0.0], [1.0, 1.0, 1.0]));
    let base = Isometry3::identity();
    // Overlapping footprints, 3 mm up: face on face.
    let up = at(0.3, -0.2, 1.003);
    let d = drop_within(&a, &up, &b, &base, 0.01).expect("within the limit");
    assert!((d - 0.003).abs() < 1e-12, "{d}");
    assert_eq!(drop_within(&a, &up, &b, &base, 0.002), None);
    // Turned about z: still face on face.
    let turned = at(0.5, 0.5, 1.003)
        * UnitQuaternion::from_euler_angles(0.0, 0.0, 0.7)
        * at(-0.5, -0.5, 0.0);
    let d = drop_within(&a, &turned, &b, &base, 0.01).expect("within the limit");
    assert!((d - 0.003).abs() < 1e-12, "{d}");
    // Beside it (1 mm clear in x), it falls past: nothing within any limit.
    assert_eq!(drop_within(&a, &at(1.001, 0.0, 1.003), &b, &base, 10.0), None);
    // Touching, and 1 mm into it: no fall.
    assert_eq!(drop_within(&a, &at(0.3, 0.3, 1.0), &b, &base, 0.01), Some(0.0));
    assert_eq!(drop_within(&a, &at(0.3, 0.3, 0.999), &b, &base, 0.01), Some(0.0));
    // Below it: moving down, never.
    assert_eq!(drop_within(&a, &at(0.0, 0.0, -1.5), &b, &base, 10.0), None);
}

#[test]
fn a_cube_on_its_corner_drops_until_the_corner_lands() {
    let (a, b) =
        (cube([-0.5, -0.5, -0.5], [0.5, 0.5, 0.5]), cube([-2.0, -2.0, -1.0], [2.0, 2.0, 0.0]));
    // The body diagonal (1, 1, 1) turned onto z: the lowest corner is √3/2 below the centre.
    let turn = UnitQuaternion::rotation_between(&Vector3::new(1.0, 1.0, 1.0), &-Vector3::z())
        .expect("not opposite");
    let centre_z = 3f64.sqrt() / 2.0 + 0.004;
    let pose = at(0.2, 0.1, centre_z) * turn;
    let d = drop_within(&a, &pose, &b, &Isometry3::identity(), 0.01).expect("within the limit");
    assert!((d - 0.004).abs() < 1e-12, "{d}");
}

#[test]
fn crossed_edges_drop_onto_each_other() {
    // Two square bars turned 45° about their axes, crossing at right angles: only an edge of one
    // meets an edge of the other (every corner lies beyond the other bar's width).
    let h = 0.05;
    let (a, b) = (cube([-1.0, -h, -h], [1.0, h, h]), cube([-h, -1.0, -h], [h, 1.0, h]));
    let quarter = std::f64::consts::FRAC_PI_4;
    let reach = h * 2f64.sqrt();
    let pose_b = Isometry3::from_parts(
        Translation3::new(0.0, 0.0, 0.0),
        UnitQuaternion::from_euler_angles(0.0, quarter, 0.0),
    );
    let pose_a = Isometry3::from_parts(
        Translation3::new(0.01, -0.02, 2.0 * reach + 0.002),
        UnitQuaternion::from_euler_angles(quarter, 0.0, 0.0),
    );
    let d = drop_within(&a, &pose_a, &b, &pose_b, 0.01).expect("within the limit");
    assert!((d - 0.002).abs() < 1e-12, "{d}");
}

#[test]
fn stones_drop_until_they_first_intersect() {
    use rand::{RngExt, SeedableRng};
    let [a, b] = &two_stones(7);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let limit = 0.05;
    let down = |pose: &Isometry3<f64>, fall: f64| Translation3::new(0.0, 0.0, -fall) * pose;
    let (mut hits, mut misses, mut touching) = (0, 0, 0);
    for _ in 0..60 {
        let pose_b = Isometry3::identity();
        // Its lowest point between 2 cm below b's top and 2 cm above, at random.
        let near = pose_near(&mut rng, b, a, 0.8);
        let rise = b.aabb.max.z - a.world_aabb(&near).min.z + rng.random_range(-0.02..0.02);
        let pose_a = Translation3::new(0.0, 0.0, rise) * near;
        if intersects(a, &pose_a, b, &pose_b) {
            assert_eq!(drop_within(a, &pose_a, b, &pose_b, limit), Some(0.0));
            touching += 1;
            continue;
        }
        let got = drop_within(a, &pose_a, b, &pose_b, limit);
        let clear_until = got.unwrap_or(limit);
        // Sampled falls before the drop: never intersecting (the separating-axis test).
        for k in 0..200 {
            let fall = (clear_until - 1e-7) * f64::from(k) / 199.0;
            assert!(!intersects(a, &down(&pose_a, fall), b, &pose_b), "fall {fall} of {got:?}");
        }
        match got {
            Some(d) => {
                hits += 1;
                assert!(intersects(a, &down(&pose_a, d + 1e-7), b, &pose_b), "{d}");
            }
            None => misses += 1,
        }
    }
    assert!(hits >= 15 && misses >= 5 && touching >= 5, "{hits} {misses} {touching}");
}

#[test]
fn a_stone_falls_onto_the_ground_or_an_earlier_stone_not_a_later_one() {
    let unit = cube([0.0, 0.0, 0.0], [0.1, 0.1, 0.1]);
    let ground = Ground::plane(0.0);
    let floor = Isometry3::identity();
    let drops = |stones: &[(&Solid, Isometry3<f64>)]| support_drops(&ground, stones);
    // On the ground; 2 mm above it; far above it.
    assert_eq!(drops(&[(&unit, floor)]), vec![0.0]);
    let d = drops(&[(&unit, at(0.0, 0.0, 0.002))])[0];
    assert!((d - 0.002).abs() < 1e-12, "{d}");
    assert_eq!(drops(&[(&unit, at(0.0, 0.0, 0.3))]), vec![DROP_LIMIT]);
    // 3 mm above an earlier stone; 0.5 mm into it (resting).
    let d = drops(&[(&unit, floor), (&unit, at(0.05, 0.0, 0.103))])[1];
    assert!((d - 0.003).abs() < 1e-12, "{d}");
    assert_eq!(drops(&[(&unit, floor), (&unit, at(0.05, 0.0, 0.0995))])[1], 0.0);
    // A slab below placed later does not hold it: its fall is to the ground.
    let slab = cube([0.0, 0.0, 0.0], [0.1, 0.1, 0.02]);
    let d = drops(&[(&unit, at(0.0, 0.0, 0.03)), (&slab, floor)])[0];
    assert!((d - 0.03).abs() < 1e-12, "{d}");
    // Overlapping a side neighbour's vertical face by 0.3 mm, 4 mm above the ground: it slides
    // down that face onto the ground (found to the press step, plus at most the overlap).
    let d = drops(&[(&unit, floor), (&unit, at(0.0997, 0.0, 0.004))])[1];
    assert!((0.004 - 1e-4..=0.004 + 3e-4).contains(&d), "{d}");
}
