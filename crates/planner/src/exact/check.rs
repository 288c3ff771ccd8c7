//! The exact validator of a blueprint: every stone against every other, the ground and the region.

use nalgebra::Isometry3;
use rayon::prelude::*;

use super::{DEPTH_RESOLUTION, Obstacles, Region, Solid, intersects, penetration};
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
/// (see the module docs of [`crate::exact`] for the measures), in parallel; the result does not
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
    check_solids(region, ground, &placed, tolerance)
}

/// [`check_placements`] of stones given as their solids (already built) at their poses.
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
            }
        })
        .collect();
    CheckReport { stones: checks, tolerance }
}
