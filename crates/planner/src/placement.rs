//! The placement problem of docs/method.md: the best pose and grid position for one stone.

use std::sync::{Arc, OnceLock};
use std::time::Instant;

use cairn_voxel::{
    BitGrid, Candidate, GridSpec, Kernel, PointMetrics, PreparedInputs, Weights, distance_field,
    metrics_at,
};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rayon::prelude::*;

use crate::design_space::DesignSpace;
use crate::exact::{Obstacles, Solid};
use crate::stability::{Stability, StabilityParams, stability_of_kernel, supports_of_kernel};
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
    /// The bonding term (cairn's addition; 0, the paper's objective, by default): a candidate
    /// that rests on exactly one placed stone and nothing fixed (ST's contacts all on one stone)
    /// ranks by its objective times `1 + bond`, so a placement that covers a joint (rests on two
    /// or more stones, or on the ground) wins over one balanced on a single stone unless that one
    /// is better by this factor. Needs [`DesignSpace::track_supports`] (the design loop turns it
    /// on when `bond > 0`).
    pub bond: f64,
}

impl Default for PlacementParams {
    /// docs/method.md's constants: w = (1, 1, 0.5), the default [`StabilityParams`] and the 24 poses of
    /// [`crate::DEFAULT_YAW_STEPS`].
    fn default() -> Self {
        PlacementParams {
            weights: Weights { ground: 1.0, boundary: 1.0, guide: 0.5 },
            stability: StabilityParams::default(),
            rotations: crate::pose::pose_rotations(crate::pose::DEFAULT_YAW_STEPS),
            bond: 0.0,
        }
    }
}

/// After the exact check refuses a candidate, [`PlacementSearcher::next_placement`] clears this
/// many candidates per thread at once.
const SPECULATION: usize = 1;

/// The winning placement of a stone.
#[derive(Clone, Debug, PartialEq)]
pub struct Placement {
    /// Index into [`PlacementParams::rotations`].
    pub pose_index: usize,
    /// Grid voxel of the kernel's minimum corner.
    pub position: [usize; 3],
    /// w1·P_G + w2·P_B + w3·P_U at the placement.
    pub objective: f64,
    /// World from canonical frame, metres: the pose to build. With the exact check it is
    /// `voxel_pose` moved by the push-out that clears the real mesh of every obstacle; without
    /// it, `voxel_pose` itself.
    pub pose: Isometry3<f64>,
    /// World from canonical frame at the grid position: the stone's voxels land exactly on the
    /// grid's voxels.
    pub voxel_pose: Isometry3<f64>,
    /// The stone's centre of mass in world coordinates, metres.
    pub center_of_mass: Point3<f64>,
    /// All docs/method.md metrics at the placement.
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
    /// Poses skipped without a search because their kernel is larger than the design grid along
    /// an axis or its inscribed clearance exceeds the design space's
    /// [`DesignSpace::free_clearance`]: they fit nowhere.
    pub n_poses_too_big: usize,
    /// Wall-clock seconds spent rasterizing kernels.
    pub kernels_s: f64,
    /// Wall-clock seconds spent evaluating the metrics.
    pub metrics_s: f64,
    /// Wall-clock seconds spent in stability tests.
    pub stability_s: f64,
    /// Candidates that passed ST but whose real mesh could not be cleared of the obstacles (the
    /// next-best was taken).
    pub n_exact_rejected: usize,
    /// Wall-clock seconds spent in the exact mesh checks.
    pub exact_s: f64,
}

/// The exact check of a search: the stone's solid and everything it must stay clear of.
#[derive(Clone, Copy, Debug)]
pub struct ExactCheck<'a> {
    /// The stone's closed mesh prepared for exact queries (canonical frame).
    pub solid: &'a Solid,
    /// The ground, region and placed stones.
    pub obstacles: &'a Obstacles,
}

/// Solves the placement problem for `stone` in `space`: the minimum of the objective over every
/// pose and grid position subject to the overlap, boundary, contact and stability constraints,
/// and, with `exact`, to exact feasibility: the real mesh at the position, pushed out of every
/// obstacle by at most one voxel ([`Obstacles::clear`]), interpenetrates nothing.
///
/// Poses are evaluated in parallel. Ties break on the lowest k, then j, then i, then pose index,
/// so the result does not depend on the thread count. The exact check visits the ST-stable
/// candidates of all poses in that order, best first, and takes the first one it can clear: the
/// result is the optimum among the exactly feasible positions. [`PlacementSearcher`] goes on to
/// the best placements of the other poses.
pub fn find_placement(
    space: &DesignSpace,
    stone: &Stone,
    params: &PlacementParams,
    exact: Option<ExactCheck<'_>>,
) -> PlacementSearch {
    let mut searcher = PlacementSearcher::new(space, stone, params, exact);
    let best = searcher.next_placement();
    searcher.report(best)
}

/// A stone's kernel at one pose with its inscribed clearance ([`kernel_clearance`]).
pub(crate) struct PoseKernel {
    kernel: Kernel,
    clearance: f32,
}

impl PoseKernel {
    /// Rasterizes `stone` at `rotation` (`None` when no voxel centre lies inside it there).
    fn new(stone: &Stone, rotation: &UnitQuaternion<f64>, tau: f64) -> Option<PoseKernel> {
        let pose = Isometry3::from_parts(Translation3::identity(), *rotation);
        let kernel =
            Kernel::from_trimesh(stone.mesh.vertices(), stone.mesh.triangles(), &pose, tau).ok()?;
        let clearance = kernel_clearance(&kernel);
        Some(PoseKernel { kernel, clearance })
    }
}

/// The kernels of a stock's stones at every pose, each rasterized when a search first needs it and
/// kept for the run: a kernel depends only on the stone, its rotation and τ, never on the design
/// space, so the draws of a stone after its first (with replacement, or in a dome's other
/// segments) reuse it and its clearance. A search whose rotations or voxel size are not the
/// cache's rasterizes its own.
pub(crate) struct KernelCache {
    voxel_size: f64,
    rotations: Vec<UnitQuaternion<f64>>,
    /// `[stone][pose]`.
    slots: Vec<Vec<OnceLock<Option<Arc<PoseKernel>>>>>,
}

impl KernelCache {
    /// An empty cache for `n_stones` stones at `rotations` and voxel size `voxel_size`.
    pub(crate) fn new(
        n_stones: usize,
        voxel_size: f64,
        rotations: &[UnitQuaternion<f64>],
    ) -> KernelCache {
        let slots = (0..n_stones)
            .map(|_| (0..rotations.len()).map(|_| OnceLock::new()).collect())
            .collect();
        KernelCache { voxel_size, rotations: rotations.to_vec(), slots }
    }

    /// Stone `stone`'s slots, if the cache's rotations and voxel size are those of the search.
    fn slots(
        &self,
        stone: usize,
        voxel_size: f64,
        rotations: &[UnitQuaternion<f64>],
    ) -> Option<&[OnceLock<Option<Arc<PoseKernel>>>]> {
        (self.voxel_size == voxel_size && self.rotations == rotations)
            .then(|| self.slots.get(stone).map(Vec::as_slice))
            .flatten()
    }
}

/// A placement search that can go on after its optimum: [`PlacementSearcher::next_placement`]
/// returns the best placement (as [`find_placement`] defines it) among the poses not returned
/// yet, so a design loop whose physical check rejects the optimum can try the best of another
/// pose without searching again.
pub struct PlacementSearcher<'a> {
    space: &'a DesignSpace,
    params: &'a PlacementParams,
    exact: Option<ExactCheck<'a>>,
    kernels: Vec<Option<Arc<PoseKernel>>>,
    candidates: Vec<Vec<Candidate>>,
    n_poses_too_big: usize,
    /// Per pose, its best ST-stable candidate not yet refused (by the bonding term's rank);
    /// `None` when the pose has none left (or was returned).
    heads: Vec<Option<Head>>,
    /// Per pose, the candidates the exact check refused.
    refused: Vec<Vec<usize>>,
    n_feasible: usize,
    kernels_s: f64,
    metrics_s: f64,
    stability_s: f64,
    n_exact_rejected: usize,
    exact_s: f64,
}

impl<'a> PlacementSearcher<'a> {
    /// Rasterizes the kernels, evaluates every metric and finds each pose's best ST-stable
    /// candidate, all poses in parallel.
    ///
    /// A pose whose kernel is too big for the free space (`kernel_clearance` above
    /// [`DesignSpace::free_clearance`]) is skipped before its metrics: it has no position free of
    /// G and B, so the search would find none. When every pose is skipped, so is the
    /// pose-independent preparation.
    pub fn new(
        space: &'a DesignSpace,
        stone: &'a Stone,
        params: &'a PlacementParams,
        exact: Option<ExactCheck<'a>>,
    ) -> PlacementSearcher<'a> {
        PlacementSearcher::with_kernels(space, stone, params, exact, None)
    }

    /// [`PlacementSearcher::new`] taking the kernels of stock stone `cache.1` from the run's
    /// cache (`cache.0`) where it has them, and keeping the ones it rasterizes there: the same
    /// search.
    pub(crate) fn with_kernels(
        space: &'a DesignSpace,
        stone: &'a Stone,
        params: &'a PlacementParams,
        exact: Option<ExactCheck<'a>>,
        cache: Option<(&KernelCache, usize)>,
    ) -> PlacementSearcher<'a> {
        let tau = space.spec().voxel_size;
        let free = space.free_clearance();
        let started = Instant::now();
        let grid = space.spec().dims;
        let slots = cache.and_then(|(cache, idx)| cache.slots(idx, tau, &params.rotations));
        let kernels: Vec<(Option<Arc<PoseKernel>>, bool)> = params
            .rotations
            .par_iter()
            .enumerate()
            .map(|(pose_index, rotation)| {
                let pose = Isometry3::from_parts(Translation3::identity(), *rotation);
                // A kernel larger than the grid along an axis has no position in it: skipped
                // before it is rasterized (a mis-scaled stone's kernel can take gigabytes).
                if !fits_grid(stone, &pose, tau, grid) {
                    return (None, true);
                }
                // A stone with no voxel inside at this pose cannot be placed in it.
                let build = || PoseKernel::new(stone, rotation, tau).map(Arc::new);
                // Built outside the slot's lock, then kept: the build runs rayon tasks, and a
                // thread waiting in them may steal another search's task for the same slot (a
                // dome's segments at the same time), which would wait on a lock its own thread
                // holds. Two searches may build the same kernel at once; they build the same.
                let kernel = match slots.map(|slots| &slots[pose_index]) {
                    Some(slot) => match slot.get() {
                        Some(kernel) => kernel.clone(),
                        None => {
                            let built = build();
                            // Err: another search kept its (identical) kernel first.
                            let _ = slot.set(built);
                            slot.get().cloned().flatten()
                        }
                    },
                    None => build(),
                };
                match kernel {
                    Some(kernel) if !fits_clearance(kernel.clearance, free) => (None, true),
                    kernel => (kernel, false),
                }
            })
            .collect();
        let n_poses_too_big = kernels.iter().filter(|(_, too_big)| *too_big).count();
        let kernels: Vec<Option<Arc<PoseKernel>>> = kernels.into_iter().map(|(k, _)| k).collect();
        let kernels_s = started.elapsed().as_secs_f64();

        let started = Instant::now();
        let candidates: Vec<Vec<Candidate>> = if kernels.iter().all(Option::is_none) {
            vec![Vec::new(); kernels.len()]
        } else {
            // The pose-independent work (combined field, prefix sums, blocked columns) is done
            // once, or taken from the space where it kept it ([`DesignSpace::prepare`]).
            let inputs = space.metric_inputs();
            let prepared = match space.prepared(&params.weights) {
                Some(fields) => PreparedInputs::with_fields(&inputs, fields),
                None => PreparedInputs::new(&inputs, &params.weights),
            };
            kernels
                .par_iter()
                .map(|kernel| match kernel {
                    Some(kernel) => prepared.feasible_candidates(&kernel.kernel),
                    None => Vec::new(),
                })
                .collect()
        };
        let metrics_s = started.elapsed().as_secs_f64();
        let n_feasible = candidates.iter().map(Vec::len).sum();
        let mut searcher = PlacementSearcher {
            space,
            params,
            exact,
            kernels,
            candidates,
            n_poses_too_big,
            heads: Vec::new(),
            refused: Vec::new(),
            n_feasible,
            kernels_s,
            metrics_s,
            stability_s: 0.0,
            n_exact_rejected: 0,
            exact_s: 0.0,
        };
        let started = Instant::now();
        let heads = (0..searcher.kernels.len())
            .into_par_iter()
            .map(|pose_index| searcher.next_best(pose_index, 0, &[]))
            .collect();
        searcher.heads = heads;
        searcher.refused = vec![Vec::new(); searcher.kernels.len()];
        searcher.stability_s = started.elapsed().as_secs_f64();
        searcher
    }

    /// The best candidate of a pose that passes ST and is not in `refused`, among those at or
    /// after `from` (every earlier one failed ST or was refused), by the bonding term's rank
    /// ([`PlacementParams::bond`]; without it, the first that passes ST: candidates come sorted
    /// best first). Since the term only raises a candidate's rank, the scan stops at the first
    /// candidate whose objective alone is no better than the best rank found.
    fn next_best(&self, pose_index: usize, from: usize, refused: &[usize]) -> Option<Head> {
        let kernel = &self.kernels[pose_index].as_ref()?.kernel;
        let candidates = &self.candidates[pose_index];
        let mut best: Option<Head> = None;
        let mut first_open = None;
        for (idx, candidate) in candidates.iter().enumerate().skip(from) {
            if best.is_some_and(|best| candidate.objective >= best.total) {
                break;
            }
            if refused.contains(&idx) {
                continue;
            }
            let stability = stability_at(self.space, kernel, self.params, pose_index, candidate);
            if !stability.stable {
                continue;
            }
            let lo = *first_open.get_or_insert(idx);
            let total = self.ranked_objective(kernel, candidate);
            if best.is_none_or(|best| total < best.total) {
                best = Some(Head { idx, stability, total, lo });
            }
        }
        best
    }

    /// A candidate's objective with the bonding term.
    fn ranked_objective(&self, kernel: &Kernel, candidate: &Candidate) -> f64 {
        let bond = self.params.bond;
        if bond <= 0.0 {
            return candidate.objective;
        }
        let delta = self.params.stability.delta;
        match supports_of_kernel(self.space, kernel, candidate.position, delta) {
            Some(supports) if supports.on_one_stone() => {
                candidate.objective + bond * candidate.objective.abs()
            }
            _ => candidate.objective,
        }
    }

    /// The best placement among the poses not returned yet; its pose is then used up.
    ///
    /// With the exact check, the ST-stable candidates are cleared in rank order until one
    /// clears. After a candidate is refused, the next few in rank order are cleared at once, in
    /// parallel (one per thread), and the first in rank order that clears wins: the
    /// result and the counts are those of clearing them one by one; only the wall time and the
    /// speculative work past the winner differ.
    pub fn next_placement(&mut self) -> Option<Placement> {
        let (space, params) = (self.space, self.params);
        let tau = space.spec().voxel_size;
        let mut batch_size = 1;
        let found = loop {
            // The next `batch_size` candidates in rank order, each with the head its pose has
            // once it is refused.
            let mut heads = self.heads.clone();
            let mut refused = self.refused.clone();
            let mut batch: Vec<BatchEntry> = Vec::with_capacity(batch_size);
            let started = Instant::now();
            while batch.len() < batch_size {
                let Some(pose_index) = (0..heads.len())
                    .filter_map(|p| heads[p].map(|head| (p, head)))
                    .min_by(|&(pa, a), &(pb, b)| {
                        a.total
                            .total_cmp(&b.total)
                            .then_with(|| {
                                self.candidates[pa][a.idx].rank_cmp(&self.candidates[pb][b.idx])
                            })
                            .then(pa.cmp(&pb))
                    })
                    .map(|(p, _)| p)
                else {
                    break;
                };
                let head = heads[pose_index]?;
                let (idx, stability) = (head.idx, head.stability);
                // Without the exact check the first candidate is the answer: nothing to refuse.
                let next = if self.exact.is_some() && batch_size > 1 {
                    refused[pose_index].push(idx);
                    self.next_best(pose_index, head.lo, &refused[pose_index])
                } else {
                    None
                };
                heads[pose_index] = next;
                batch.push((pose_index, idx, stability, next));
            }
            self.stability_s += started.elapsed().as_secs_f64();
            if batch.is_empty() {
                return None;
            }
            let voxel_pose = |&(pose_index, idx, ..): &(usize, usize, Stability, _)| {
                let kernel =
                    &self.kernels[pose_index].as_ref().expect("a pose with candidates").kernel;
                let position = self.candidates[pose_index][idx].position;
                kernel_world_pose(space, kernel, &params.rotations[pose_index], position)
            };
            let cleared: Vec<Option<Isometry3<f64>>> = match self.exact {
                None => batch.iter().map(|entry| Some(voxel_pose(entry))).collect(),
                Some(check) => {
                    let started = Instant::now();
                    let clear = |entry: &BatchEntry| {
                        check.obstacles.clear(check.solid, &voxel_pose(entry), tau)
                    };
                    let cleared = if batch.len() == 1 {
                        vec![clear(&batch[0])]
                    } else {
                        batch.par_iter().map(clear).collect()
                    };
                    self.exact_s += started.elapsed().as_secs_f64();
                    cleared
                }
            };
            let mut winner = None;
            for (entry, pose) in batch.iter().zip(cleared) {
                let (pose_index, idx, stability, next) = *entry;
                match pose {
                    Some(pose) => {
                        // Cleared, then lowered onto its support: the stone is built resting
                        // there.
                        let pose = match self.exact {
                            Some(check) => {
                                let started = Instant::now();
                                let drop = tau + params.stability.delta;
                                let lowered = check.obstacles.lower(check.solid, &pose, drop);
                                self.exact_s += started.elapsed().as_secs_f64();
                                lowered
                            }
                            None => pose,
                        };
                        winner = Some((pose_index, idx, stability, voxel_pose(entry), pose));
                        break;
                    }
                    None => {
                        self.n_exact_rejected += 1;
                        let lo = self.heads[pose_index].map_or(idx, |head| head.lo);
                        self.refused[pose_index].push(idx);
                        self.heads[pose_index] = if batch_size > 1 {
                            next
                        } else {
                            let started = Instant::now();
                            let next = self.next_best(pose_index, lo, &self.refused[pose_index]);
                            self.stability_s += started.elapsed().as_secs_f64();
                            next
                        };
                    }
                }
            }
            if let Some(winner) = winner {
                break winner;
            }
            batch_size = SPECULATION * rayon::current_num_threads().max(1);
        };
        let (pose_index, idx, stability, voxel_pose, pose) = found;
        self.heads[pose_index] = None;
        let kernel = &self.kernels[pose_index].as_ref()?.kernel;
        let candidate = &self.candidates[pose_index][idx];
        // The full metrics are computed for the returned placements only.
        Some(Placement {
            pose_index,
            position: candidate.position,
            objective: candidate.objective,
            pose,
            voxel_pose,
            // The canonical frame has the centre of mass at its origin.
            center_of_mass: Point3::from(pose.translation.vector),
            metrics: metrics_at(&space.metric_inputs(), kernel, candidate.position)?,
            stability,
        })
    }

    /// The counts and timings so far, with `best` as the result.
    pub fn report(&self, best: Option<Placement>) -> PlacementSearch {
        PlacementSearch {
            best,
            n_feasible: self.n_feasible,
            n_poses_too_big: self.n_poses_too_big,
            kernels_s: self.kernels_s,
            metrics_s: self.metrics_s,
            stability_s: self.stability_s,
            n_exact_rejected: self.n_exact_rejected,
            exact_s: self.exact_s,
        }
    }
}

/// One candidate of a speculative batch: pose index, candidate index, its ST, and the head its
/// pose has once the candidate is refused.
type BatchEntry = (usize, usize, Stability, Option<Head>);

/// A pose's best candidate not yet refused ([`PlacementSearcher::next_best`]).
#[derive(Clone, Copy, Debug)]
struct Head {
    /// Its index among the pose's candidates.
    idx: usize,
    /// Its ST.
    stability: Stability,
    /// Its objective with the bonding term, by which poses are ranked.
    total: f64,
    /// Every candidate of the pose before this index failed ST or was refused.
    lo: usize,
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
        + Vector3::new(position[0] as f64, position[1] as f64, position[2] as f64)
            * spec.voxel_size;
    let translation = corner - kernel.origin().coords;
    Isometry3::from_parts(Translation3::from(translation), *rotation)
}

/// The most memory the kernels of one stone's placement search may take, bytes, as
/// [`placement_memory`] estimates it (2 GiB); the design loop refuses a stone above it
/// ([`crate::PlanError::PlacementMemory`]) before anything is allocated.
pub const MAX_PLACEMENT_BYTES: u64 = 2 << 30;

/// Bytes per voxel of the padded box of a kernel being built: its bits, and the exact distance
/// transform that gives its inscribed clearance (an `i64` and an `f32` per voxel).
pub const KERNEL_BYTES_PER_VOXEL: u64 = 13;

/// An upper estimate of the memory the kernels of `stone`'s placement search in `space` take,
/// bytes: for every pose whose kernel fits in the design grid, [`KERNEL_BYTES_PER_VOXEL`] per
/// voxel of its box padded by one voxel on every side (as if every pose were built at once; the
/// estimate does not depend on the thread count). A pose larger than the grid is skipped unbuilt
/// and costs nothing. Computed from the posed vertices alone.
#[must_use]
pub fn placement_memory(space: &DesignSpace, stone: &Stone, params: &PlacementParams) -> u64 {
    let tau = space.spec().voxel_size;
    let grid = space.spec().dims;
    let bytes: f64 = params
        .rotations
        .iter()
        .filter_map(|rotation| {
            let pose = Isometry3::from_parts(Translation3::identity(), *rotation);
            let dims = Kernel::posed_dims(stone.mesh.vertices(), &pose, tau).ok()?;
            (0..3).all(|a| dims[a] <= grid[a]).then(|| {
                dims.iter().map(|&d| d as f64 + 2.0).product::<f64>()
                    * KERNEL_BYTES_PER_VOXEL as f64
            })
        })
        .sum();
    // Saturating: the sum is finite (each kernel fits in a bounded grid), the cast exact enough.
    bytes.min(u64::MAX as f64) as u64
}

/// Whether the kernel of `stone` at `pose` fits in a grid of `grid` dims along every axis (the
/// kernel's dims computed as [`Kernel::from_trimesh`] computes them). A mesh whose dims cannot be
/// computed counts as fitting: rasterizing it reports the problem.
fn fits_grid(stone: &Stone, pose: &Isometry3<f64>, tau: f64, grid: [usize; 3]) -> bool {
    match Kernel::posed_dims(stone.mesh.vertices(), pose, tau) {
        Ok(dims) => (0..3).all(|a| dims[a] <= grid[a]),
        Err(_) => true,
    }
}

/// The inscribed clearance of a kernel, metres: the largest distance from one of its voxels to
/// the nearest voxel outside it (voxel centre to voxel centre, the kernel's box counting as
/// surrounded by empty voxels), computed like [`DesignSpace::free_clearance`].
///
/// Wherever the kernel lies free of G and B, each of its voxels is at least its own distance
/// from G and B, so the kernel fits only where the free clearance is at least this.
pub fn kernel_clearance(kernel: &Kernel) -> f32 {
    let [kx, ky, kz] = kernel.dims();
    let Ok(spec) = GridSpec::new(Point3::origin(), kernel.voxel_size(), [kx + 2, ky + 2, kz + 2])
    else {
        // Never too big: the bound only skips what it can prove.
        return 0.0;
    };
    let mut outside = BitGrid::new(spec);
    for i in 0..kx + 2 {
        for j in 0..ky + 2 {
            for k in 0..kz + 2 {
                outside.set([i, j, k], true);
            }
        }
    }
    for [i, j, k] in kernel.iter_ones() {
        outside.set([i + 1, j + 1, k + 1], false);
    }
    let field = distance_field(&outside);
    kernel.iter_ones().map(|[i, j, k]| field.get([i + 1, j + 1, k + 1])).fold(0.0, f32::max)
}

/// Whether a kernel of inscribed clearance `clearance` ([`kernel_clearance`]) can fit in a space
/// of free clearance `free`. Both are `τ·√n` for integers `n`, rounded to `f32` the same way;
/// distinct `n` of kernel size differ by far more than the slack, which only guards against the
/// rounding.
fn fits_clearance(clearance: f32, free: f32) -> bool {
    clearance <= free * (1.0 + 1e-6)
}

/// ST of one candidate.
fn stability_at(
    space: &DesignSpace,
    kernel: &Kernel,
    params: &PlacementParams,
    pose_index: usize,
    candidate: &Candidate,
) -> Stability {
    let pose = kernel_world_pose(space, kernel, &params.rotations[pose_index], candidate.position);
    // The canonical frame has the centre of mass at its origin.
    let center_of_mass = Point3::from(pose.translation.vector);
    stability_of_kernel(
        space.ground(),
        kernel,
        candidate.position,
        &center_of_mass,
        &params.stability,
    )
}

#[cfg(test)]
mod tests {
    use cairn_voxel::{BitGrid, GridSpec, distance_field};

    use super::*;
    use crate::pose::pose_rotations;
    use crate::stability::stability_of_kernel;
    use crate::testutil::lumpy_stone;

    /// A small uneven ground with side boundaries: the brute-force search below is exhaustive.
    fn small_space() -> DesignSpace {
        let spec =
            GridSpec::new(Point3::new(-0.02, -0.02, -0.02), 0.02, [12, 10, 9]).expect("grid");
        let mut ground = BitGrid::new(spec);
        let mut boundary = BitGrid::new(spec);
        for i in 0..12 {
            for j in 0..10 {
                // A stepped, sloping ground surface.
                let height = 1 + (i / 4) + usize::from(j > 6 && i % 3 == 0);
                for k in 0..9 {
                    if k < height {
                        ground.set([i, j, k], true);
                    } else if i == 0 || i == 11 || j == 0 || j == 9 || k == 8 {
                        boundary.set([i, j, k], true);
                    }
                }
            }
        }
        DesignSpace::new(ground, boundary, BitGrid::new(spec))
    }

    /// docs/method.md's placement problem by its definition: every pose, every position, every sum.
    fn brute_force(
        space: &DesignSpace,
        stone: &Stone,
        params: &PlacementParams,
    ) -> Option<(f64, [usize; 3], usize)> {
        brute_force_all(space, stone, params).into_iter().next()
    }

    /// Every position of every pose that satisfies the constraints and ST, best first.
    fn brute_force_all(
        space: &DesignSpace,
        stone: &Stone,
        params: &PlacementParams,
    ) -> Vec<(f64, [usize; 3], usize)> {
        let spec = *space.spec();
        let d_g = distance_field(space.ground());
        let d_b = distance_field(space.boundary());
        let mut all: Vec<(f64, [usize; 3], usize)> = Vec::new();
        for (pose_index, rotation) in params.rotations.iter().enumerate() {
            let pose = Isometry3::from_parts(Translation3::identity(), *rotation);
            let Ok(kernel) = Kernel::from_trimesh(
                stone.mesh.vertices(),
                stone.mesh.triangles(),
                &pose,
                spec.voxel_size,
            ) else {
                continue;
            };
            let [kx, ky, kz] = kernel.dims();
            let [nx, ny, nz] = spec.dims;
            if kx > nx || ky > ny || kz > nz {
                continue;
            }
            let g_dilated = cairn_voxel::dilate_vertical(space.ground());
            for i in 0..=nx - kx {
                for j in 0..=ny - ky {
                    for k in 0..=nz - kz {
                        let mut overlap = 0;
                        let mut objective = 0.0;
                        let mut contact = [0; 4];
                        for u in kernel.iter_ones() {
                            let w = [i + u[0], j + u[1], k + u[2]];
                            overlap +=
                                usize::from(space.ground().get(w) || space.boundary().get(w));
                            objective += params.weights.ground * f64::from(d_g.get(w))
                                + params.weights.boundary * f64::from(d_b.get(w));
                            let touching = usize::from(g_dilated.get(w));
                            let (cx, cy) = (2 * u[0] + 1, 2 * u[1] + 1);
                            if cx < kx {
                                contact[0] += touching
                            }
                            if cx > kx {
                                contact[1] += touching
                            }
                            if cy < ky {
                                contact[2] += touching
                            }
                            if cy > ky {
                                contact[3] += touching
                            }
                        }
                        if overlap > 0 || contact.contains(&0) {
                            continue;
                        }
                        let world = kernel_world_pose(space, &kernel, rotation, [i, j, k]);
                        let com = Point3::from(world.translation.vector);
                        let st = stability_of_kernel(
                            space.ground(),
                            &kernel,
                            [i, j, k],
                            &com,
                            &params.stability,
                        );
                        if !st.stable {
                            continue;
                        }
                        all.push((objective, [i, j, k], pose_index));
                    }
                }
            }
        }
        all.sort_by(|(o, p, q), (oo, pp, qq)| rank_order((*o, *p, *q), (*oo, *pp, *qq)));
        all
    }

    /// The planner's rank order, restated for the brute forces: by objective (values within
    /// 10⁻⁹ relative are equal), then by position, z first, then by pose.
    fn rank_order(a: (f64, [usize; 3], usize), b: (f64, [usize; 3], usize)) -> std::cmp::Ordering {
        let ((o, p, q), (oo, pp, qq)) = (a, b);
        if (o - oo).abs() > 1e-9 * o.abs().max(1.0) {
            o.total_cmp(&oo)
        } else {
            ([p[2], p[1], p[0]], q).cmp(&([pp[2], pp[1], pp[0]], qq))
        }
    }

    #[test]
    fn placement_memory_counts_the_padded_kernels_that_fit_the_grid() {
        let space = small_space();
        let dims = space.spec().dims;
        let box_stone = |size: [f64; 3]| {
            crate::testutil::stone(0, crate::mesh::fixtures::box_mesh([0.0; 3], size))
        };
        let quarter =
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2);
        let params = |rotations| PlacementParams { rotations, ..PlacementParams::default() };
        // 0.19 × 0.09 × 0.05 m at 2 cm: 10 × 5 × 3 voxels, 12 × 7 × 5 padded, in either pose.
        let small = box_stone([0.19, 0.09, 0.05]);
        let tau = space.spec().voxel_size;
        assert_eq!(tau, 0.02);
        let one = placement_memory(&space, &small, &params(vec![UnitQuaternion::identity()]));
        assert_eq!(one, 12 * 7 * 5 * KERNEL_BYTES_PER_VOXEL);
        let two =
            placement_memory(&space, &small, &params(vec![UnitQuaternion::identity(), quarter]));
        assert_eq!(two, 2 * one);
        // A stone longer than the grid along x (and, turned, along y): no pose fits, nothing is
        // counted, and the search skips every pose unbuilt.
        let long_x = (dims[0].max(dims[1]) + 1) as f64 * tau;
        let long = box_stone([long_x, 0.09, 0.05]);
        let both = params(vec![UnitQuaternion::identity(), quarter]);
        assert_eq!(placement_memory(&space, &long, &both), 0);
        let search = find_placement(&space, &long, &both, None);
        assert_eq!(search.n_poses_too_big, 2);
        assert_eq!(search.best, None);
    }

    #[test]
    fn search_finds_the_brute_force_optimum() {
        let space = small_space();
        let params = PlacementParams {
            weights: Weights { ground: 1.0, boundary: 1.0, guide: 0.5 },
            stability: StabilityParams { delta: 0.02, alpha: 0.005 },
            rotations: pose_rotations(4),
            bond: 0.0,
        };
        let stones = [[0.07, 0.05, 0.03], [0.09, 0.04, 0.05], [0.05, 0.05, 0.05]];
        let tau = space.spec().voxel_size;
        let cache = KernelCache::new(stones.len(), tau, &params.rotations);
        // A cache of other rotations, which the searches must not take kernels from.
        let other = KernelCache::new(stones.len(), tau, &pose_rotations(2));
        for (id, size) in stones.iter().enumerate() {
            let stone = lumpy_stone(id as u32, *size);
            let search = find_placement(&space, &stone, &params, None);
            // Cold and warm caches give the search without one.
            for _ in 0..2 {
                for cache in [&cache, &other] {
                    let mut cached = PlacementSearcher::with_kernels(
                        &space,
                        &stone,
                        &params,
                        None,
                        Some((cache, id)),
                    );
                    let best = cached.next_placement();
                    assert_eq!(cached.report(best).best, search.best);
                }
            }
            let filled = cache.slots[id].iter().filter(|slot| slot.get().is_some()).count();
            assert!(filled > 0 && other.slots[id].iter().all(|slot| slot.get().is_none()));
            let expected = brute_force(&space, &stone, &params);
            match (&search.best, expected) {
                (Some(best), Some((objective, position, pose_index))) => {
                    assert!((best.objective - objective).abs() <= 1e-6 * objective.max(1.0));
                    assert_eq!((best.position, best.pose_index), (position, pose_index));
                }
                (None, None) => {}
                (got, want) => panic!("stone {id}: search {got:?}, brute force {want:?}"),
            }
        }
    }

    #[test]
    fn a_prepared_space_searches_as_a_fresh_one_as_stones_are_added() {
        let params = PlacementParams {
            weights: Weights { ground: 1.0, boundary: 1.0, guide: 0.5 },
            stability: StabilityParams { delta: 0.02, alpha: 0.005 },
            rotations: pose_rotations(4),
            bond: 0.0,
        };
        let stones: Vec<Stone> = [[0.07, 0.05, 0.03], [0.09, 0.04, 0.05], [0.05, 0.05, 0.05]]
            .iter()
            .enumerate()
            .map(|(id, size)| lumpy_stone(id as u32, *size))
            .collect();
        let report = |space: &DesignSpace, stone: &Stone| {
            let search = find_placement(space, stone, &params, None);
            (search.best, search.n_feasible)
        };
        let mut space = small_space();
        let mut fresh = space.clone();
        space.prepare(&params.weights);
        assert!(space.prepared(&params.weights).is_some());
        let other = Weights { boundary: 2.0, ..params.weights };
        assert!(space.prepared(&other).is_none(), "kept for other weights");
        for step in 0..3 {
            for stone in &stones {
                assert_eq!(report(&space, stone), report(&fresh, stone), "step {step}");
            }
            // A placement changes the space: what was kept is brought up to date with it.
            let best = find_placement(&space, &stones[step], &params, None).best.expect("placed");
            space.add_stone(&stones[step].mesh, &best.pose).expect("rasterized");
            fresh.add_stone(&stones[step].mesh, &best.pose).expect("rasterized");
            assert!(space.prepared(&params.weights).is_some(), "dropped by a placement");
            // The clearance kept column by column is the largest min(d_G, d_B) of the grid.
            let inputs = space.metric_inputs();
            let (dg, db) = (inputs.dist_ground.values(), inputs.dist_boundary.values());
            let brute = dg.iter().zip(db).map(|(g, b)| g.min(*b)).fold(0.0, f32::max);
            assert_eq!(space.free_clearance(), brute, "step {step}");
        }
        let top = BitGrid::new(*space.spec());
        space.set_extra_boundary(Some(&top));
        assert!(space.prepared(&params.weights).is_none(), "kept past a new boundary");
    }

    /// The supports under a candidate found from each placed stone's own voxels: for every
    /// bottom voxel of the kernel with G within δ below, the first G voxel below it belongs to
    /// the stone whose voxels hold it, or to the fixed G. Independent of the label grid.
    fn brute_supports(
        space: &DesignSpace,
        stones: &[BitGrid],
        kernel: &Kernel,
        position: [usize; 3],
        delta: f64,
    ) -> (usize, bool) {
        let reach = ((delta / space.spec().voxel_size - 1e-9).ceil() as usize).max(1);
        let mut found: Vec<Option<usize>> = Vec::new();
        for u in kernel.iter_ones() {
            if u[2] > 0 && kernel.get([u[0], u[1], u[2] - 1]) {
                continue;
            }
            let [i, j, k] = [position[0] + u[0], position[1] + u[1], position[2] + u[2]];
            let Some(m) = (1..=reach.min(k)).find(|&m| space.ground().get([i, j, k - m])) else {
                continue;
            };
            // The latest stone holding the voxel (a later one overwrites a shared voxel).
            let holder = (0..stones.len()).rev().find(|&n| stones[n].get([i, j, k - m]));
            if !found.contains(&holder) {
                found.push(holder);
            }
        }
        (found.len(), found.contains(&None))
    }

    /// [`brute_force_all`] ranked by the bonding term: (rank, objective, position, pose index),
    /// best first.
    fn ranked_with_bond(
        space: &DesignSpace,
        stones: &[BitGrid],
        stone: &Stone,
        params: &PlacementParams,
    ) -> Vec<(f64, f64, [usize; 3], usize)> {
        let mut all: Vec<(f64, f64, [usize; 3], usize)> = brute_force_all(space, stone, params)
            .into_iter()
            .map(|(objective, position, pose_index)| {
                let pose =
                    Isometry3::from_parts(Translation3::identity(), params.rotations[pose_index]);
                let kernel = Kernel::from_trimesh(
                    stone.mesh.vertices(),
                    stone.mesh.triangles(),
                    &pose,
                    space.spec().voxel_size,
                )
                .expect("kernel");
                let (n, fixed) =
                    brute_supports(space, stones, &kernel, position, params.stability.delta);
                let single = n == 1 && !fixed;
                let total = if single { objective * (1.0 + params.bond) } else { objective };
                (total, objective, position, pose_index)
            })
            .collect();
        all.sort_by(|(t, _, p, q), (tt, _, pp, qq)| rank_order((*t, *p, *q), (*tt, *pp, *qq)));
        all
    }

    /// The bonding term by its definition: over every ST-stable position of every pose, the
    /// objective times `1 + bond` for a candidate on exactly one placed stone, best first.
    #[test]
    fn the_bonding_term_ranks_placements_as_the_brute_force_does() {
        let mut space = small_space();
        space.track_supports();
        let params = PlacementParams {
            weights: Weights { ground: 1.0, boundary: 1.0, guide: 0.5 },
            stability: StabilityParams { delta: 0.02, alpha: 0.005 },
            rotations: pose_rotations(4),
            bond: 0.0,
        };
        // Two stones placed the paper's way make supports to tell apart.
        let mut stones = Vec::new();
        for (id, size) in [[0.09, 0.05, 0.03], [0.07, 0.06, 0.04]].iter().enumerate() {
            let stone = lumpy_stone(10 + id as u32, *size);
            let best = find_placement(&space, &stone, &params, None).best.expect("placed");
            stones.push(space.add_stone(&stone.mesh, &best.voxel_pose).expect("rasterize"));
        }
        let mut changed = 0;
        for bond in [0.0, 0.3, 5.0] {
            let params = PlacementParams { bond, ..params.clone() };
            for (id, size) in
                [[0.07, 0.05, 0.03], [0.09, 0.04, 0.05], [0.05, 0.05, 0.05], [0.11, 0.05, 0.03]]
                    .iter()
                    .enumerate()
            {
                let stone = lumpy_stone(id as u32, *size);
                let all = ranked_with_bond(&space, &stones, &stone, &params);
                let got = find_placement(&space, &stone, &params, None).best;
                match (got, all.first()) {
                    (Some(best), Some(&(_, objective, position, pose_index))) => {
                        assert!((best.objective - objective).abs() <= 1e-6 * objective.max(1.0));
                        assert_eq!(
                            (best.position, best.pose_index),
                            (position, pose_index),
                            "stone {id}, bond {bond}"
                        );
                        let paper = find_placement(
                            &space,
                            &stone,
                            &PlacementParams { bond: 0.0, ..params.clone() },
                            None,
                        )
                        .best
                        .expect("a placement");
                        changed += usize::from(paper.position != best.position);
                    }
                    (None, None) => {}
                    (got, want) => panic!("stone {id}: search {got:?}, brute force {want:?}"),
                }
            }
        }
        // The term must move some placement off a single stone, or this tests nothing.
        assert!(changed > 0);
    }

    /// With the exact check: by definition, the first candidate in rank order (over every pose)
    /// whose mesh can be cleared, against a placed stone and the region.
    #[test]
    fn exact_search_takes_the_best_clearable_candidate() {
        let mut space = small_space();
        let obstacle = lumpy_stone(7, [0.06, 0.05, 0.05]);
        let obstacle_pose = Isometry3::translation(0.09, 0.07, 0.04);
        space.add_stone(&obstacle.mesh, &obstacle_pose).expect("rasterize");
        let region = crate::exact::Region::convex(cairn_voxel::BoxShape {
            min: Point3::new(0.0, 0.0, -1.0),
            max: Point3::new(0.2, 0.16, 0.14),
        });
        let ground = crate::settle::Ground { plane_z: None, meshes: Vec::new(), formwork: None };
        let mut obstacles = Obstacles::new(region, &ground);
        obstacles.add_stone(std::sync::Arc::new(Solid::new(&obstacle.mesh)), obstacle_pose);
        let params = PlacementParams {
            weights: Weights { ground: 1.0, boundary: 1.0, guide: 0.5 },
            stability: StabilityParams { delta: 0.02, alpha: 0.005 },
            rotations: pose_rotations(4),
            bond: 0.0,
        };
        let (mut compared, mut total_refused) = (0, 0);
        for (id, size) in [[0.07, 0.05, 0.03], [0.05, 0.04, 0.05]].iter().enumerate() {
            let stone = lumpy_stone(id as u32, *size);
            let solid = Solid::new(&stone.mesh);
            let check = ExactCheck { solid: &solid, obstacles: &obstacles };
            let search = find_placement(&space, &stone, &params, Some(check));
            let tau = space.spec().voxel_size;
            let mut refused = 0;
            let expected = brute_force_all(&space, &stone, &params).into_iter().find(|c| {
                let kernel = Kernel::from_trimesh(
                    stone.mesh.vertices(),
                    stone.mesh.triangles(),
                    &Isometry3::from_parts(Translation3::identity(), params.rotations[c.2]),
                    tau,
                )
                .expect("kernel");
                let pose = kernel_world_pose(&space, &kernel, &params.rotations[c.2], c.1);
                let cleared = obstacles.clear(&solid, &pose, tau).is_some();
                refused += usize::from(!cleared);
                cleared
            });
            match (&search.best, expected) {
                (Some(best), Some((_, position, pose_index))) => {
                    assert_eq!((best.position, best.pose_index), (position, pose_index));
                    assert_eq!(search.n_exact_rejected, refused);
                    total_refused += refused;
                    let v = obstacles.violations(&solid, &best.pose);
                    assert!(v.worst() <= crate::exact::CLEAR_DEPTH + 1e-4, "{v:?}");
                    compared += 1;
                }
                (None, None) => {}
                (got, want) => panic!("stone {id}: search {got:?}, brute force {want:?}"),
            }
        }
        // The case is one where the voxel optimum's mesh cannot be cleared.
        assert!(compared > 0 && total_refused > 0);
    }

    /// With the exact check and the bonding term: the first candidate by the term's rank whose
    /// mesh can be cleared; a refused candidate gives way to the next by rank, which may be one
    /// passed over before (on one stone, worse by the term).
    #[test]
    fn exact_search_with_the_bonding_term_clears_in_the_terms_rank_order() {
        let mut space = small_space();
        space.track_supports();
        let obstacle = lumpy_stone(7, [0.06, 0.05, 0.05]);
        let obstacle_pose = Isometry3::translation(0.09, 0.07, 0.04);
        let stones = vec![space.add_stone(&obstacle.mesh, &obstacle_pose).expect("rasterize")];
        let region = crate::exact::Region::convex(cairn_voxel::BoxShape {
            min: Point3::new(0.0, 0.0, -1.0),
            max: Point3::new(0.2, 0.16, 0.14),
        });
        let ground = crate::settle::Ground { plane_z: None, meshes: Vec::new(), formwork: None };
        let mut obstacles = Obstacles::new(region, &ground);
        obstacles.add_stone(std::sync::Arc::new(Solid::new(&obstacle.mesh)), obstacle_pose);
        let tau = space.spec().voxel_size;
        let (mut compared, mut total_refused) = (0, 0);
        for bond in [0.2, 1.0, 5.0] {
            let params = PlacementParams {
                weights: Weights { ground: 1.0, boundary: 1.0, guide: 0.5 },
                stability: StabilityParams { delta: 0.02, alpha: 0.005 },
                rotations: pose_rotations(4),
                bond,
            };
            for (id, size) in
                [[0.07, 0.05, 0.03], [0.05, 0.04, 0.05], [0.04, 0.04, 0.03]].iter().enumerate()
            {
                let stone = lumpy_stone(id as u32, *size);
                let solid = Solid::new(&stone.mesh);
                for threads in [1, 3] {
                    let pool =
                        rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("pool");
                    let search = pool.install(|| {
                        let check = ExactCheck { solid: &solid, obstacles: &obstacles };
                        find_placement(&space, &stone, &params, Some(check))
                    });
                    let mut refused = 0;
                    let expected =
                        ranked_with_bond(&space, &stones, &stone, &params).into_iter().find(|c| {
                            let kernel = Kernel::from_trimesh(
                                stone.mesh.vertices(),
                                stone.mesh.triangles(),
                                &Isometry3::from_parts(
                                    Translation3::identity(),
                                    params.rotations[c.3],
                                ),
                                tau,
                            )
                            .expect("kernel");
                            let pose =
                                kernel_world_pose(&space, &kernel, &params.rotations[c.3], c.2);
                            let cleared = obstacles.clear(&solid, &pose, tau).is_some();
                            refused += usize::from(!cleared);
                            cleared
                        });
                    match (&search.best, expected) {
                        (Some(best), Some((_, _, position, pose_index))) => {
                            assert_eq!(
                                (best.position, best.pose_index),
                                (position, pose_index),
                                "stone {id}, bond {bond}, {threads} threads"
                            );
                            assert_eq!(search.n_exact_rejected, refused);
                            total_refused += refused;
                            compared += 1;
                        }
                        (None, None) => {}
                        (got, want) => panic!("stone {id}: search {got:?}, brute force {want:?}"),
                    }
                }
            }
        }
        assert!(compared > 0 && total_refused > 0);
    }

    /// The clearance bound by its definition: the inscribed clearance by brute force over the
    /// kernel's neighbourhood, and a skipped pose has no position free of G and B.
    #[test]
    fn clearance_bound_skips_only_poses_that_fit_nowhere() {
        let spec = GridSpec::new(Point3::origin(), 0.02, [12, 11, 9]).expect("grid");
        let mut ground = BitGrid::new(spec);
        let mut boundary = BitGrid::new(spec);
        // A floor, a pillar and walls: free pockets of a few voxels.
        for i in 0..12 {
            for j in 0..11 {
                for k in 0..9 {
                    let pillar = (5..7).contains(&i) && (3..8).contains(&j) && k < 6;
                    if k < 1 + (i + j) % 2 || pillar {
                        ground.set([i, j, k], true);
                    } else if i == 0 || j == 0 || i == 11 || j == 10 || k == 8 {
                        boundary.set([i, j, k], true);
                    }
                }
            }
        }
        let space = DesignSpace::new(ground, boundary, BitGrid::new(spec));
        let free = space.free_clearance();
        // Brute force: the largest distance from a free voxel to the nearest blocked one.
        let blocked = |v: [i64; 3]| {
            let inside = v.iter().zip(spec.dims).all(|(&c, n)| c >= 0 && (c as usize) < n);
            inside && {
                let v = [v[0] as usize, v[1] as usize, v[2] as usize];
                space.ground().get(v) || space.boundary().get(v)
            }
        };
        let nearest = |c: [i64; 3], is_site: &dyn Fn([i64; 3]) -> bool| {
            let mut best = f64::INFINITY;
            for a in -12i64..=12 {
                for b in -12i64..=12 {
                    for d in -12i64..=12 {
                        if is_site([c[0] + a, c[1] + b, c[2] + d]) {
                            best = best.min(((a * a + b * b + d * d) as f64).sqrt());
                        }
                    }
                }
            }
            best * 0.02
        };
        let mut expected_free: f64 = 0.0;
        for v in (0..12).flat_map(|i| (0..11).flat_map(move |j| (0..9).map(move |k| [i, j, k]))) {
            expected_free = expected_free.max(nearest(v, &blocked));
        }
        assert!((f64::from(free) - expected_free).abs() < 1e-6, "{free} {expected_free}");

        let params = PlacementParams { rotations: pose_rotations(4), ..PlacementParams::default() };
        let (mut skipped, mut kept) = (0, 0);
        for (id, size) in
            [[0.05, 0.05, 0.03], [0.09, 0.07, 0.05], [0.13, 0.11, 0.07]].iter().enumerate()
        {
            let stone = lumpy_stone(id as u32, *size);
            for rotation in &params.rotations {
                let pose = Isometry3::from_parts(Translation3::identity(), *rotation);
                let kernel = Kernel::from_trimesh(
                    stone.mesh.vertices(),
                    stone.mesh.triangles(),
                    &pose,
                    0.02,
                )
                .expect("kernel");
                let [kx, ky, kz] = kernel.dims();
                let in_kernel = |u: [i64; 3]| {
                    u.iter().zip([kx, ky, kz]).all(|(&c, n)| c >= 0 && (c as usize) < n)
                        && kernel.get([u[0] as usize, u[1] as usize, u[2] as usize])
                };
                let expected = kernel
                    .iter_ones()
                    .map(|u| nearest([u[0] as i64, u[1] as i64, u[2] as i64], &|w| !in_kernel(w)))
                    .fold(0.0, f64::max);
                assert!((f64::from(kernel_clearance(&kernel)) - expected).abs() < 1e-6);
                if fits_clearance(kernel_clearance(&kernel), free) {
                    kept += 1;
                    continue;
                }
                skipped += 1;
                // No position at all keeps every kernel voxel off G and B.
                let [nx, ny, nz] = spec.dims;
                for i in 0..nx.saturating_sub(kx - 1) {
                    for j in 0..ny.saturating_sub(ky - 1) {
                        for k in 0..nz.saturating_sub(kz - 1) {
                            let clash = kernel.iter_ones().any(|u| {
                                blocked([(i + u[0]) as i64, (j + u[1]) as i64, (k + u[2]) as i64])
                            });
                            assert!(clash, "stone {id} fits at {:?}", [i, j, k]);
                        }
                    }
                }
            }
            // The search skips exactly those poses and finds what the brute force finds.
            let search = find_placement(&space, &stone, &params, None);
            let best = brute_force(&space, &stone, &params);
            assert_eq!(search.best.map(|b| (b.position, b.pose_index)), best.map(|b| (b.1, b.2)));
        }
        assert!(skipped > 0 && kept > 0, "skipped {skipped}, kept {kept}");
    }

    #[test]
    fn placed_mesh_matches_its_kernel_voxels() {
        // The continuous pose must put the mesh's voxels exactly where the kernel said.
        let space = small_space();
        let stone = lumpy_stone(0, [0.07, 0.05, 0.03]);
        let params = PlacementParams {
            weights: Weights { ground: 1.0, boundary: 1.0, guide: 0.5 },
            stability: StabilityParams { delta: 0.02, alpha: 0.005 },
            rotations: pose_rotations(4),
            bond: 0.0,
        };
        let best = find_placement(&space, &stone, &params, None).best.expect("a placement");
        let mut placed = BitGrid::new(*space.spec());
        cairn_voxel::rasterize_trimesh(
            &mut placed,
            stone.mesh.vertices(),
            stone.mesh.triangles(),
            &best.voxel_pose,
        )
        .expect("rasterize");
        let kernel = Kernel::from_trimesh(
            stone.mesh.vertices(),
            stone.mesh.triangles(),
            &Isometry3::from_parts(Translation3::identity(), params.rotations[best.pose_index]),
            space.spec().voxel_size,
        )
        .expect("kernel");
        let expected: Vec<[usize; 3]> = kernel
            .iter_ones()
            .map(|u| [u[0] + best.position[0], u[1] + best.position[1], u[2] + best.position[2]])
            .collect();
        let mut got: Vec<[usize; 3]> = placed.iter_ones().collect();
        got.sort_unstable();
        let mut expected = expected;
        expected.sort_unstable();
        assert_eq!(got, expected);
        for v in got {
            assert!(!space.ground().get(v) && !space.boundary().get(v));
        }
    }
}
