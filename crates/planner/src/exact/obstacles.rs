//! Everything a new stone must stay clear of, as exact geometry: the ground, the stacking region
//! and the stones already placed.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use nalgebra::{Isometry3, Translation3, Vector3};
use rayon::prelude::*;

use super::{
    DEPTH_RESOLUTION, Penetration, Region, Solid, below_plane, breach, breaches_beyond, intersects,
    penetrates_beyond, penetration, penetration_beyond,
};
use crate::mesh::Aabb;
use crate::settle::Ground;

/// Depth up to which a cleared pose counts as free, metres: the push-out stops here.
pub const CLEAR_DEPTH: f64 = 1e-4;
/// Each push-out step moves the stone this much further than the deepest point needs, metres, so
/// that it ends just clear of the surface instead of on it.
const PUSH_MARGIN: f64 = 5e-5;
/// Push-out steps before a candidate counts as blocked.
const MAX_PUSHES: usize = 12;
/// Resolution of the depth searches that aim a push-out step, metres. A step needs the deepest
/// point only roughly (the march along the push finds how far to go), and the branch and bound
/// costs far less at this resolution than at [`DEPTH_RESOLUTION`]; whether a pose is clear is
/// still decided at [`DEPTH_RESOLUTION`].
const PUSH_RESOLUTION: f64 = 2.5e-4;

/// The fixed obstacles of one planning region with the stones placed so far.
#[derive(Clone, Debug)]
pub struct Obstacles {
    region: Region,
    plane_z: Option<f64>,
    ground: Vec<(Arc<Solid>, Aabb)>,
    stones: Vec<(Arc<Solid>, Isometry3<f64>, Aabb)>,
}

/// The worst violations of one stone at one pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Violations {
    /// Deepest interpenetration with another stone, metres, and that stone's index among the
    /// obstacles' stones (in the order they were added).
    pub overlap: (f64, Option<usize>),
    /// How far it reaches into the ground (plane or meshes), metres.
    pub ground: f64,
    /// How far it reaches out of the region, metres.
    pub boundary: f64,
}

impl Violations {
    /// The largest of the three.
    pub fn worst(&self) -> f64 {
        self.overlap.0.max(self.ground).max(self.boundary)
    }
}

impl Obstacles {
    /// The obstacles of a structure with no stone yet: its region and ground.
    pub fn new(region: Region, ground: &Ground) -> Obstacles {
        let ground_solids = ground
            .meshes
            .iter()
            .map(|mesh| {
                let solid = Arc::new(Solid::new(mesh));
                let aabb = *solid.aabb();
                (solid, aabb)
            })
            .collect();
        Obstacles { region, plane_z: ground.plane_z, ground: ground_solids, stones: Vec::new() }
    }

    /// Adds a placed stone at its world pose (world from the solid's frame).
    pub fn add_stone(&mut self, solid: Arc<Solid>, pose: Isometry3<f64>) {
        let aabb = solid.world_aabb(&pose);
        self.stones.push((solid, pose, aabb));
    }

    /// Every violation of `solid` at `pose`, each obstacle's deepest.
    pub fn violations(&self, solid: &Solid, pose: &Isometry3<f64>) -> Violations {
        let own = solid.world_aabb(pose);
        let near: Vec<usize> =
            (0..self.stones.len()).filter(|&idx| self.stones[idx].2.intersects(&own)).collect();
        // Independent searches: in parallel, the deepest overlap taken in the stones' order.
        let (depths, (ground, boundary)) = rayon::join(
            || {
                near.par_iter()
                    .map(|&idx| {
                        let (other, other_pose, _) = &self.stones[idx];
                        let depth = if intersects(solid, pose, other, other_pose) {
                            penetration(solid, pose, other, other_pose, DEPTH_RESOLUTION).depth
                        } else {
                            0.0
                        };
                        (idx, depth)
                    })
                    .collect::<Vec<_>>()
            },
            || self.ground_and_boundary(solid, pose),
        );
        let mut overlap = (0.0, None);
        for (idx, depth) in depths {
            if depth > overlap.0 {
                overlap = (depth, Some(idx));
            }
        }
        Violations { overlap, ground, boundary }
    }

    /// How far `solid` at `pose` reaches into the ground (plane or meshes) and out of the region,
    /// metres: [`Violations::ground`] and [`Violations::boundary`] without the stones.
    pub fn ground_and_boundary(&self, solid: &Solid, pose: &Isometry3<f64>) -> (f64, f64) {
        let own = solid.world_aabb(pose);
        let mut ground = self.plane_z.map_or(0.0, |z| below_plane(solid, pose, z).depth);
        for (mesh, mesh_box) in &self.ground {
            if mesh_box.intersects(&own) && intersects(solid, pose, mesh, &Isometry3::identity()) {
                let depth =
                    penetration(solid, pose, mesh, &Isometry3::identity(), DEPTH_RESOLUTION).depth;
                ground = ground.max(depth);
            }
        }
        (ground, breach(solid, pose, &self.region, DEPTH_RESOLUTION).depth)
    }

    /// Moves `solid` from `pose` by the smallest push-out that clears every obstacle to within
    /// [`CLEAR_DEPTH`], found by cutting planes: each step finds, obstacle by obstacle, the
    /// deepest point and the translation that takes it out, and keeps it as a half-space of the
    /// stone's total shift `t` (`n · t ≥ n · s + depth`, plus a hair, with `s` the shift it was
    /// found at and `n` the push's direction); the next shift is the shortest `t` in every
    /// half-space found so far (`shortest_in_halfspaces`), and the steps repeat until nothing
    /// penetrates deeper. Keeping the earlier steps' half-spaces is what lets the search settle in
    /// a pocket between obstacles instead of bouncing from one wall to the other. The steps are
    /// aimed with depth searches at a coarse resolution (0.25 mm); a pose they find clear is
    /// confirmed at [`DEPTH_RESOLUTION`] before it is returned (if the fine check finds a deeper
    /// point, the steps go on at full resolution). `None` when that takes more than `MAX_PUSHES`
    /// (12) steps, or when no shift of at most `max_shift` metres lies in every half-space (the
    /// stone is blocked there: wedged between obstacles, or too far in).
    pub fn clear(
        &self,
        solid: &Solid,
        pose: &Isometry3<f64>,
        max_shift: f64,
    ) -> Option<Isometry3<f64>> {
        let reach = solid.world_aabb(pose).loosened(max_shift);
        let (near, near_ground) = self.near(&reach);
        let mut shift = Vector3::zeros();
        let mut cuts: Vec<Cut> = Vec::new();
        // The depth searches aim at PUSH_RESOLUTION until they find the pose clear; if the check
        // at DEPTH_RESOLUTION then disagrees, the steps go on at DEPTH_RESOLUTION.
        let mut resolution = PUSH_RESOLUTION;
        for _ in 0..=MAX_PUSHES {
            let current = Translation3::from(shift) * pose;
            let found = cuts.len();
            let mut add = |p: Penetration| {
                let norm = p.push.norm();
                if p.depth > CLEAR_DEPTH && norm > 0.0 {
                    let normal = p.push / norm;
                    cuts.push(Cut { normal, offset: normal.dot(&shift) + norm + PUSH_MARGIN });
                }
            };
            if let Some(z) = self.plane_z {
                add(below_plane(solid, &current, z));
            }
            // The region's and the meshes' depth searches are independent: they run in parallel,
            // and their pushes are kept in the order region, ground meshes, stones.
            let id = Isometry3::identity();
            let meshes = near_ground
                .iter()
                .map(|&idx| (&*self.ground[idx].0, &id))
                .chain(near.iter().map(|&idx| (&*self.stones[idx].0, &self.stones[idx].1)));
            let (out, pushes): (Penetration, Vec<Option<Penetration>>) = rayon::join(
                || breach(solid, &current, &self.region, DEPTH_RESOLUTION),
                || {
                    meshes
                        .collect::<Vec<_>>()
                        .into_par_iter()
                        .map(|(other, other_pose)| {
                            // Only depths beyond CLEAR_DEPTH push: the search need not refine
                            // below it.
                            intersects(solid, &current, other, other_pose).then(|| {
                                penetration_beyond(
                                    solid,
                                    &current,
                                    other,
                                    other_pose,
                                    resolution,
                                    CLEAR_DEPTH,
                                )
                            })
                        })
                        .collect()
                },
            );
            add(out);
            pushes.into_iter().flatten().for_each(&mut add);
            if cuts.len() == found {
                if resolution == DEPTH_RESOLUTION
                    || self.within_depth(solid, &current, &near, &near_ground, CLEAR_DEPTH)
                {
                    return Some(current);
                }
                // A depth the coarse searches missed: this step again, at full resolution.
                resolution = DEPTH_RESOLUTION;
                continue;
            }
            // No short enough shift lies in every half-space: the stone is blocked here.
            shift = shortest_in_halfspaces(&cuts).filter(|t| t.norm() <= max_shift)?;
        }
        None
    }

    /// Lowers `solid` from `pose` straight down onto what is under it: the largest drop, at most
    /// `max_drop` metres, that keeps every obstacle's depth within [`CLEAR_DEPTH`] (found to
    /// [`DEPTH_RESOLUTION`]). A pose cleared on the voxel grid can hang up to about a voxel above
    /// its support; a stone is built resting on it. The pose comes back unchanged when nothing lies
    /// within `max_drop` below (or the stone already rests).
    pub fn lower(&self, solid: &Solid, pose: &Isometry3<f64>, max_drop: f64) -> Isometry3<f64> {
        let reach = solid.world_aabb(pose).loosened(max_drop);
        let (near, near_ground) = self.near(&reach);
        let at = |drop: f64| Translation3::new(0.0, 0.0, -drop) * pose;
        let clear =
            |drop: f64| self.within_depth(solid, &at(drop), &near, &near_ground, CLEAR_DEPTH);
        // March down in quarters of the reach to the first blocked drop, then bisect.
        let step = max_drop / 4.0;
        let mut free = 0.0;
        let mut blocked = None;
        for n in 1..=4 {
            let drop = step * f64::from(n);
            if clear(drop) {
                free = drop;
            } else {
                blocked = Some(drop);
                break;
            }
        }
        let Some(mut blocked) = blocked else { return *pose };
        while blocked - free > DEPTH_RESOLUTION {
            let mid = 0.5 * (free + blocked);
            if clear(mid) { free = mid } else { blocked = mid }
        }
        at(free)
    }

    /// The stones and ground meshes whose boxes meet `reach`, by index.
    fn near(&self, reach: &Aabb) -> (Vec<usize>, Vec<usize>) {
        let stones =
            (0..self.stones.len()).filter(|&idx| self.stones[idx].2.intersects(reach)).collect();
        let ground =
            (0..self.ground.len()).filter(|&idx| self.ground[idx].1.intersects(reach)).collect();
        (stones, ground)
    }

    /// Whether `solid` at `pose` reaches no deeper than `limit` into any obstacle among the given
    /// stones and ground meshes, the plane and the region.
    fn within_depth(
        &self,
        solid: &Solid,
        pose: &Isometry3<f64>,
        near: &[usize],
        near_ground: &[usize],
        limit: f64,
    ) -> bool {
        if self.plane_z.is_some_and(|z| below_plane(solid, pose, z).depth > limit) {
            return false;
        }
        let id = Isometry3::identity();
        // Only depths beyond the limit matter: the search need not refine below it.
        let within = |other: &Solid, other_pose: &Isometry3<f64>| {
            !intersects(solid, pose, other, other_pose)
                || !penetrates_beyond(solid, pose, other, other_pose, DEPTH_RESOLUTION, limit)
        };
        // Independent tests: in parallel (the answer is the same whichever fails first). Once
        // the region's test fails the answer is no, so the stones' tests stop there (on one
        // thread the region's runs first and the stones' are then skipped, as one by one).
        let breached = AtomicBool::new(false);
        let (inside, clear) = rayon::join(
            || {
                let inside = !breaches_beyond(solid, pose, &self.region, DEPTH_RESOLUTION, limit);
                breached.store(!inside, Ordering::Relaxed);
                inside
            },
            || {
                let within = |other: &Solid, other_pose: &Isometry3<f64>| {
                    !breached.load(Ordering::Relaxed) && within(other, other_pose)
                };
                near_ground.par_iter().all(|&idx| within(&self.ground[idx].0, &id))
                    && near.par_iter().all(|&idx| {
                        let (other, other_pose, _) = &self.stones[idx];
                        within(other, other_pose)
                    })
            },
        );
        inside && clear
    }
}

/// A half-space of a stone's shift `t`: `normal · t ≥ offset` (`normal` a unit vector).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Cut {
    pub(crate) normal: Vector3<f64>,
    pub(crate) offset: f64,
}

impl Cut {
    /// Whether `t` lies in the half-space, up to a hair of rounding.
    fn holds(&self, t: &Vector3<f64>) -> bool {
        self.normal.dot(t) >= self.offset - CUT_SLACK
    }
}

/// Rounding allowance of [`Cut::holds`], metres.
const CUT_SLACK: f64 = 1e-12;

/// The shortest vector in every half-space of `cuts`, `None` when they have no common point.
///
/// The shortest point of an intersection of half-spaces in three dimensions is the projection of
/// the origin onto the plane, line or point where at most three of them meet (its active
/// constraints, of linearly independent normals): every such projection that lies in every
/// half-space is a candidate, and the shortest candidate is the answer. With the few half-spaces
/// of a push-out (one or two per obstacle and step) the enumeration costs far less than one depth
/// search.
pub(crate) fn shortest_in_halfspaces(cuts: &[Cut]) -> Option<Vector3<f64>> {
    let mut best: Option<Vector3<f64>> = None;
    let mut consider = |t: Vector3<f64>| {
        if best.is_none_or(|b| t.norm_squared() < b.norm_squared())
            && cuts.iter().all(|c| c.holds(&t))
        {
            best = Some(t);
        }
    };
    consider(Vector3::zeros());
    for (i, a) in cuts.iter().enumerate() {
        // The projection onto one plane.
        consider(a.normal * a.offset);
        for (j, b) in cuts.iter().enumerate().skip(i + 1) {
            // Onto the line where two planes meet: t = x a + y b, solving the Gram system.
            let ab = a.normal.dot(&b.normal);
            let det = 1.0 - ab * ab;
            if det > 1e-12 {
                let x = (a.offset - ab * b.offset) / det;
                let y = (b.offset - ab * a.offset) / det;
                consider(a.normal * x + b.normal * y);
            }
            for c in cuts.iter().skip(j + 1) {
                // Onto the point where three planes meet.
                let m = nalgebra::Matrix3::from_rows(&[
                    a.normal.transpose(),
                    b.normal.transpose(),
                    c.normal.transpose(),
                ]);
                if m.determinant().abs() > 1e-9
                    && let Some(inv) = m.try_inverse()
                {
                    consider(inv * Vector3::new(a.offset, b.offset, c.offset));
                }
            }
        }
    }
    best
}
