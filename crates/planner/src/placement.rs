//! The placement problem of METHOD.md: the best pose and grid position for one stone.

use std::time::Instant;

use cairn_voxel::{Candidate, Kernel, PointMetrics, Weights, feasible_candidates, metrics_at};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rayon::prelude::*;

use crate::design_space::DesignSpace;
use crate::stability::{Stability, StabilityParams, stability_of_kernel};
use crate::stone::Stone;

/// The constants of one placement search.
#[derive(Clone, Debug, PartialEq)]
pub struct PlacementParams {
    /// Objective weights w1 (ground), w2 (boundary), w3 (guide).
    pub weights: Weights,
    /// δ and α of the stability test.
    pub stability: StabilityParams,
    /// The rotations of the canonical stone to try, in pose-index order.
    pub rotations: Vec<UnitQuaternion<f64>>,
}

/// The winning placement of a stone.
#[derive(Clone, Debug, PartialEq)]
pub struct Placement {
    /// Index into [`PlacementParams::rotations`].
    pub pose_index: usize,
    /// Grid voxel of the kernel's minimum corner.
    pub position: [usize; 3],
    /// w1·P_G + w2·P_B + w3·P_U at the placement.
    pub objective: f64,
    /// World from canonical frame, metres: the stone's voxels land exactly on the grid's voxels.
    pub pose: Isometry3<f64>,
    /// The stone's centre of mass in world coordinates, metres.
    pub center_of_mass: Point3<f64>,
    /// All METHOD.md metrics at the placement.
    pub metrics: PointMetrics,
    /// The stability test at the placement.
    pub stability: Stability,
}

/// The result of one search, with its counts and timings.
#[derive(Clone, Debug, PartialEq)]
pub struct PlacementSearch {
    /// The global optimum over poses and positions, if any candidate passed every constraint.
    pub best: Option<Placement>,
    /// Positions, over all poses, that satisfied overlap, boundary and contact constraints.
    pub n_feasible: usize,
    /// Wall-clock seconds spent rasterizing kernels.
    pub kernels_s: f64,
    /// Wall-clock seconds spent evaluating the metrics.
    pub metrics_s: f64,
    /// Wall-clock seconds spent in stability tests.
    pub stability_s: f64,
}

/// Solves the placement problem for `stone` in `space`: the minimum of the objective over every
/// pose and grid position subject to the overlap, boundary, contact and stability constraints.
///
/// Poses are evaluated in parallel. Ties break on the lowest k, then j, then i, then pose index,
/// so the result does not depend on the thread count.
pub fn find_placement(
    space: &DesignSpace,
    stone: &Stone,
    params: &PlacementParams,
) -> PlacementSearch {
    let tau = space.spec().voxel_size;
    let started = Instant::now();
    let kernels: Vec<Option<Kernel>> = params
        .rotations
        .par_iter()
        .map(|rotation| {
            let pose = Isometry3::from_parts(Translation3::identity(), *rotation);
            // A stone with no voxel inside at this pose cannot be placed in it.
            Kernel::from_trimesh(stone.mesh.vertices(), stone.mesh.triangles(), &pose, tau).ok()
        })
        .collect();
    let kernels_s = started.elapsed().as_secs_f64();

    let started = Instant::now();
    let inputs = space.metric_inputs();
    let candidates: Vec<Vec<Candidate>> = kernels
        .par_iter()
        .map(|kernel| match kernel {
            Some(kernel) => feasible_candidates(&inputs, kernel, &params.weights),
            None => Vec::new(),
        })
        .collect();
    let metrics_s = started.elapsed().as_secs_f64();
    let n_feasible = candidates.iter().map(Vec::len).sum();

    let started = Instant::now();
    let per_pose: Vec<Option<Placement>> = (0..kernels.len())
        .into_par_iter()
        .map(|pose_index| {
            let kernel = kernels[pose_index].as_ref()?;
            candidates[pose_index]
                .iter()
                .find_map(|candidate| stable_placement(space, kernel, params, pose_index, candidate))
        })
        .collect();
    let stability_s = started.elapsed().as_secs_f64();

    let best = per_pose.into_iter().flatten().min_by(|a, b| {
        a.objective
            .total_cmp(&b.objective)
            .then(a.position[2].cmp(&b.position[2]))
            .then(a.position[1].cmp(&b.position[1]))
            .then(a.position[0].cmp(&b.position[0]))
            .then(a.pose_index.cmp(&b.pose_index))
    });
    PlacementSearch { best, n_feasible, kernels_s, metrics_s, stability_s }
}

/// The world pose (world from canonical frame) of a stone whose kernel at `rotation` sits with its
/// minimum corner at grid voxel `position`.
pub fn kernel_world_pose(
    space: &DesignSpace,
    kernel: &Kernel,
    rotation: &UnitQuaternion<f64>,
    position: [usize; 3],
) -> Isometry3<f64> {
    let spec = space.spec();
    let corner = spec.origin.coords
        + Vector3::new(position[0] as f64, position[1] as f64, position[2] as f64) * spec.voxel_size;
    let translation = corner - kernel.origin().coords;
    Isometry3::from_parts(Translation3::from(translation), *rotation)
}

/// The placement of one candidate if it passes ST; the metrics are computed only then.
fn stable_placement(
    space: &DesignSpace,
    kernel: &Kernel,
    params: &PlacementParams,
    pose_index: usize,
    candidate: &Candidate,
) -> Option<Placement> {
    let rotation = &params.rotations[pose_index];
    let pose = kernel_world_pose(space, kernel, rotation, candidate.position);
    // The canonical frame has the centre of mass at its origin.
    let center_of_mass = Point3::from(pose.translation.vector);
    let stability = stability_of_kernel(
        space.ground(),
        kernel,
        candidate.position,
        &center_of_mass,
        &params.stability,
    );
    if !stability.stable {
        return None;
    }
    let metrics = metrics_at(&space.metric_inputs(), kernel, candidate.position);
    Some(Placement {
        pose_index,
        position: candidate.position,
        objective: candidate.objective,
        pose,
        center_of_mass,
        metrics,
        stability,
    })
}
