//! The exact validator of a blueprint: every stone against every other, the ground and the region.

use nalgebra::{Isometry3, Translation3};
use rayon::prelude::*;

use super::{
    DEPTH_RESOLUTION, Obstacles, Region, Solid, drop_within, intersects, penetrates_beyond,
    penetration,
};
use crate::mesh::Aabb;
use crate::plan::PlacementId;
use crate::settle::{Ground, PlacedStone};

/// How one placed stone stands against everything else, on the real meshes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StoneCheck {
    /// The placement (index in the checked slice).
    pub placement: PlacementId,
    /// Deepest interpenetration with another stone, metres (0 for none).
    pub overlap: f64,
    /// The stone it interpenetrates most, if any.
    pub overlap_with: Option<PlacementId>,
    /// How far it reaches into the ground, metres.
    pub ground: f64,
    /// How far it reaches out of the region, metres.
    pub boundary: f64,
    /// How far it would fall straight down when let go at its pose, onto the ground, the
    /// formwork's solids and the stones placed before it, metres ([`support_drops`], at most
    /// [`DROP_LIMIT`]); `None` where not measured ([`check_solids`]).
    pub drop: Option<f64>,
}

/// The validator's verdict on a set of placed stones.
#[derive(Clone, Debug, PartialEq)]
pub struct CheckReport {
    /// One entry per stone, in the input order.
    pub stones: Vec<StoneCheck>,
    /// The tolerance the verdict uses, metres.
    pub tolerance: f64,
}

impl CheckReport {
    /// The deepest interpenetration between two stones, metres.
    pub fn max_overlap(&self) -> f64 {
        self.stones.iter().map(|s| s.overlap).fold(0.0, f64::max)
    }

    /// The deepest reach into the ground, metres.
    pub fn max_ground(&self) -> f64 {
        self.stones.iter().map(|s| s.ground).fold(0.0, f64::max)
    }

    /// The farthest reach out of the region, metres.
    pub fn max_boundary_breach(&self) -> f64 {
        self.stones.iter().map(|s| s.boundary).fold(0.0, f64::max)
    }

    /// The farthest fall of a stone let go at its pose, metres (`None` where not measured).
    pub fn max_drop(&self) -> Option<f64> {
        self.stones.iter().filter_map(|s| s.drop).reduce(f64::max)
    }

    /// How many stones would fall farther than `limit` metres when let go.
    pub fn falling_beyond(&self, limit: f64) -> usize {
        self.stones.iter().filter(|s| s.drop.is_some_and(|d| d > limit)).count()
    }

    /// Pairs of stones that interpenetrate by more than the tolerance (each pair once, lower
    /// placement first), with their depth.
    pub fn overlapping_pairs(&self) -> Vec<(PlacementId, PlacementId, f64)> {
        let mut pairs: Vec<(PlacementId, PlacementId, f64)> = self
            .stones
            .iter()
            .filter(|s| s.overlap > self.tolerance)
            .filter_map(|s| {
                let other = s.overlap_with?;
                Some((s.placement.min(other), s.placement.max(other), s.overlap))
            })
            .collect();
        pairs.sort_by_key(|p| (p.0, p.1));
        pairs.dedup_by(|a, b| (a.0, a.1) == (b.0, b.1));
        pairs
    }

    /// Stones with any violation above the tolerance.
    pub fn failing(&self) -> impl Iterator<Item = &StoneCheck> {
        self.stones.iter().filter(|s| {
            s.overlap > self.tolerance || s.ground > self.tolerance || s.boundary > self.tolerance
        })
    }

    /// True iff nothing exceeds the tolerance.
    pub fn passes(&self) -> bool {
        self.failing().next().is_none()
    }
}

/// Checks every stone of `stones` against the others, the ground and `region`, on the real meshes
/// (see the module docs of [`crate::exact`] for the measures), and how far each would fall when
/// let go ([`support_drops`], the stones in construction order), in parallel; the result does not
/// depend on the thread count.
pub fn check_placements(
    region: &Region,
    ground: &Ground,
    stones: &[PlacedStone<'_>],
    tolerance: f64,
) -> CheckReport {
    let solids: Vec<Solid> = stones.par_iter().map(|p| Solid::new(&p.stone.mesh)).collect();
    let placed: Vec<(&Solid, Isometry3<f64>)> =
        solids.iter().zip(stones).map(|(solid, p)| (solid, p.pose)).collect();
    let mut report = check_solids(region, ground, &placed, tolerance);
    for (stone, drop) in report.stones.iter_mut().zip(support_drops(ground, &placed)) {
        stone.drop = Some(drop);
    }
    report
}

/// [`check_placements`] of stones given as their solids (already built) at their poses, without
/// their falls.
pub fn check_solids(
    region: &Region,
    ground: &Ground,
    stones: &[(&Solid, Isometry3<f64>)],
    tolerance: f64,
) -> CheckReport {
    let boxes: Vec<Aabb> = stones.iter().map(|(s, pose)| s.world_aabb(pose)).collect();
    let obstacles = Obstacles::new(region.clone(), ground);
    // Each pair once (the interpenetration is symmetric), the lower placement first.
    let pairs: Vec<Vec<(usize, f64)>> = (0..stones.len())
        .into_par_iter()
        .map(|a| {
            let (solid, pose) = (stones[a].0, &stones[a].1);
            (a + 1..stones.len())
                .filter(|&b| {
                    boxes[a].intersects(&boxes[b])
                        && intersects(solid, pose, stones[b].0, &stones[b].1)
                })
                .map(|b| {
                    let p = penetration(solid, pose, stones[b].0, &stones[b].1, DEPTH_RESOLUTION);
                    (b, p.depth)
                })
                .collect()
        })
        .collect();
    let mut deepest: Vec<(f64, Option<usize>)> = vec![(0.0, None); stones.len()];
    // Partners are visited in increasing order for every stone, so ties keep the lowest one.
    for (a, partners) in pairs.iter().enumerate() {
        for &(b, depth) in partners {
            for (stone, other) in [(a, b), (b, a)] {
                if depth > deepest[stone].0 {
                    deepest[stone] = (depth, Some(other));
                }
            }
        }
    }
    let checks = (0..stones.len())
        .into_par_iter()
        .map(|idx| {
            let (ground, boundary) = obstacles.ground_and_boundary(stones[idx].0, &stones[idx].1);
            StoneCheck {
                placement: PlacementId(idx),
                overlap: deepest[idx].0,
                overlap_with: deepest[idx].1.map(PlacementId),
                ground,
                boundary,
                drop: None,
            }
        })
        .collect();
    CheckReport { stones: checks, tolerance }
}

/// How far a stone's fall is followed, metres: [`support_drops`] reports a stone with nothing
/// within this below it as falling this far.
pub const DROP_LIMIT: f64 = 0.05;

/// Resolution of the fall onto a stone that a stone already touches, metres (see
/// [`support_drops`]).
pub const PRESS_STEP: f64 = 1e-4;

/// How far each stone of `stones` would fall straight down if it were let go at its pose when it
/// is set, onto the ground (plane and meshes), the formwork's solids (an arch's centering) and the
/// stones before it in the slice, on the real meshes, metres: 0 for a stone that rests on
/// something, [`DROP_LIMIT`] for one with nothing within that below it. In parallel; the result
/// does not depend on the thread count.
///
/// Against a solid it does not touch the fall is exact ([`drop_within`]). A stone that already
/// touches or slightly overlaps a support (within the blueprint's tolerance) rests on it when
/// sinking further presses into it: the interpenetration grows by more than half of
/// [`PRESS_STEP`] within a fall of that step (a face sloping less than about 60° from the
/// horizontal); a stone that only slides along a steeper face does not rest on it. The fall onto a
/// touched stone is found to [`PRESS_STEP`] and may be overstated by up to the overlap the two
/// already have (the deepest point of an overlap is not always where the stone presses).
pub fn support_drops(ground: &Ground, stones: &[(&Solid, Isometry3<f64>)]) -> Vec<f64> {
    let fixed: Vec<Solid> = ground
        .meshes
        .iter()
        .chain(ground.formwork.iter().flat_map(|f| &f.solids))
        .map(Solid::new)
        .collect();
    let id = Isometry3::identity();
    let fixed_boxes: Vec<Aabb> = fixed.iter().map(|s| *s.aabb()).collect();
    let boxes: Vec<Aabb> = stones.par_iter().map(|(s, pose)| s.world_aabb(pose)).collect();
    (0..stones.len())
        .into_par_iter()
        .map(|idx| {
            let (solid, pose) = (stones[idx].0, &stones[idx].1);
            let mut best = DROP_LIMIT;
            if let Some(z) = ground.plane_z {
                // The box's lowest point is a vertex's: exact.
                best = best.min((boxes[idx].min.z - z).max(0.0));
            }
            let reach = Aabb {
                min: boxes[idx].min - nalgebra::Vector3::new(0.0, 0.0, DROP_LIMIT),
                max: boxes[idx].max,
            };
            let mut touching = Vec::new();
            let supports = (fixed.iter().zip(&fixed_boxes).map(|(s, b)| ((s, id), b)))
                .chain(stones[..idx].iter().zip(&boxes).map(|((s, p), b)| ((*s, *p), b)))
                .filter(|(_, b)| b.intersects(&reach))
                .map(|(support, _)| support);
            for (other, other_pose) in supports {
                match drop_within(solid, pose, other, &other_pose, best) {
                    Some(d) if d > 0.0 => best = best.min(d),
                    Some(_) => touching.push((other, other_pose)),
                    None => {}
                }
            }
            for (other, other_pose) in touching {
                if best <= 0.0 {
                    break;
                }
                best = best.min(fall_onto_touched(solid, pose, other, &other_pose, best));
            }
            best
        })
        .collect()
}

/// How far `a` at `pose` sinks straight down into `b`, which it touches or slightly overlaps,
/// before it presses into it ([`support_drops`]); `limit` when it does not within `limit`.
fn fall_onto_touched(
    a: &Solid,
    pose: &Isometry3<f64>,
    b: &Solid,
    pose_b: &Isometry3<f64>,
    limit: f64,
) -> f64 {
    let resolution = PRESS_STEP / 10.0;
    let start = penetration(a, pose, b, pose_b, resolution).depth;
    let presses = |fall: f64| {
        let lowered = Translation3::new(0.0, 0.0, -fall) * pose;
        penetrates_beyond(a, &lowered, b, pose_b, resolution, start + 0.5 * PRESS_STEP)
    };
    // Steps that double from PRESS_STEP to the first fall that presses, then halving to PRESS_STEP.
    let (mut free, mut step) = (0.0, PRESS_STEP);
    let mut pressed = None;
    while free < limit {
        let fall = (free + step).min(limit);
        if presses(fall) {
            pressed = Some(fall);
            break;
        }
        free = fall;
        step *= 2.0;
    }
    let Some(mut pressed) = pressed else { return limit };
    while pressed - free > PRESS_STEP {
        let mid = 0.5 * (free + pressed);
        if presses(mid) { pressed = mid } else { free = mid }
    }
    free
}
