//! The design loop of docs/method.md: draw, place, check, add, until done.

use std::collections::{HashMap, VecDeque};
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, OnceLock};
use std::time::Instant;

use nalgebra::Isometry3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::assembly::{
    Assembly, AssemblyParams, AssemblyReport, Block, CandidateContacts, hull_solid,
};
use crate::design_space::DesignSpace;
use crate::error::PlanError;
use crate::exact::{self, Obstacles, Region, Solid};
use crate::mesh::Aabb;
use crate::observer::{AuditRecord, LogLevel, PhaseTimes, PlanObserver, RejectReason, StepEvent};
use crate::placement::{
    ExactCheck, KernelCache, MAX_PLACEMENT_BYTES, Placement, PlacementParams, PlacementSearcher,
    placement_memory,
};
use crate::settle::{
    Formwork, FreeVerdict, Ground, LocalVerdict, PlacedStone, SettleError, Settler,
};
use crate::stone::{Stone, StoneId};
use crate::structure::{Completion, Structure};

mod dome;

pub use dome::{
    DomeLayout, Quarter, QuarterImage, SegmentReport, WholeDome, mirror_image, plan_dome,
    resume_dome, whole_dome,
};

/// How stones are drawn from the stock.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DrawMode {
    /// A placed stone leaves the stock.
    WithoutReplacement,
    /// Every stone can be drawn again after it is placed.
    WithReplacement,
}

/// The design loop's own settings; the placement constants are in [`PlacementParams`].
#[derive(Clone, Debug, PartialEq)]
pub struct PlanConfig {
    /// The placement constants (weights, δ, α, poses).
    pub placement: PlacementParams,
    /// Seed of the stone draws.
    pub seed: u64,
    /// With or without replacement.
    pub draw: DrawMode,
    /// Stop after this many consecutive drawn stones fail to be placed.
    pub max_consecutive_failures: usize,
    /// In a layered structure, raise the layer's top after this many consecutive failures (or
    /// once every stone left in the stock has failed in a row, whichever comes first).
    pub layer_patience: usize,
    /// Stop after placing this many stones.
    pub max_stones: Option<usize>,
    /// Stop after this many draws ([`StopReason::DrawBudget`]). An arch with a draw budget is
    /// planned until it closes or the budget runs out: a run of failed draws does not stop it.
    pub max_draws: Option<usize>,
    /// How far a settled stone may reach into a neighbour or the ground, or out of the boundary,
    /// metres, before it is rejected ([`RejectReason::SettledOutOfPlace`]).
    pub tolerance: f64,
    /// How many placements of one drawn stone the local physical check may judge: when it rejects
    /// the optimum, the best placement of another pose is tried next (1: the paper's rule, the
    /// stone goes back after one rejection). Only the physical checks use further attempts: a
    /// stone with no exactly feasible, stable position is rejected at once.
    pub placement_attempts: usize,
    /// Two stones (or a stone and an arch's base) are in contact when their real meshes come
    /// within this distance, metres: the contact graph that closes an arch.
    pub contact_tolerance: f64,
    /// How a placement's stability is judged: on fixed supports only (the paper's method), or
    /// with the whole assembly free.
    pub stability: StabilityMode,
    /// The settings of the assembly test ([`StabilityMode::Assembly`]).
    pub assembly: AssemblyParams,
    /// With [`StabilityMode::Assembly`] and physics: a placement must also pass rigid-block
    /// equilibrium, judged after its release and global check have passed (`true`, the
    /// default); `false` leaves the decision to the two rapier checks, and the equilibrium only
    /// reports the finished structure's margins. Without physics the equilibrium always decides.
    pub equilibrium_gate: bool,
    /// Construction-stage checks: with a settler, the global check ([`Settler::stands_free`]) of
    /// the structure built so far at the end of each layer and at the end of the run (an arch's
    /// closure), each verdict in [`PlanSummary::stages`]. Not in a dome's segments.
    pub stage_checks: bool,
    /// The global check of the design loop and of the stages judges each structure twice, with
    /// the stones given to the engine in their order and in reverse, and it stands only if it
    /// stands both ways (its figures are the worse of the two): a marginal structure's verdict
    /// depends on the solver's order, and one chosen among many tries for passing a single
    /// order may pass by chance. `false`: once, in order (as before).
    pub global_both_orders: bool,
    /// Stones are planned at least this far inside the boundary, metres (the exact push-out and
    /// the local check's out-of-place test use the region shrunk by it), while a settled stone is
    /// in place up to [`PlanConfig::tolerance`] beyond the boundary itself: room for a structure
    /// to settle outwards (walls and arches; 0: the boundary itself, as the paper).
    pub boundary_margin: f64,
    /// Audit the assembly tests ([`StabilityMode::Assembly`], with a settler, not in a dome's
    /// segments): every placement that stands on fixed supports and settles in place is judged
    /// by all three tests (rigid-block equilibrium, the release of the stones near it, the global
    /// check of the whole structure with it) whatever the earlier ones say, and each verdict goes
    /// to [`PlanObserver::on_audit`]. The plan is the same as without it (the tests still decide
    /// in their order); only the extra checks cost time.
    pub audit: bool,
}

/// How the design loop judges whether a placement stands.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum StabilityMode {
    /// The paper's method: ST, then the local physical check of the new stone with every earlier
    /// stone fixed. The default until the assembly test makes structures stand (see
    /// `benches/RESULTS.md`, "the assembly test").
    #[default]
    Local,
    /// As `Local`, and then the assembly test (`crate::assembly`): the structure with the new
    /// stone must stand with every stone free and only the ground fixed. A placement that fails
    /// gives way to the next best one, as a physical rejection does. With physics, a placement
    /// whose assembly stands is then released in rapier together with the earlier stones within
    /// two contacts of it ([`Settler::settle_with_supports`]), and last the whole structure with
    /// it must pass the global check ([`Settler::stands_free`]; not in a dome's segments).
    Assembly,
}

impl Default for PlanConfig {
    /// The default [`PlacementParams`], seed 1, without replacement, 30 consecutive failures,
    /// a layer patience of 8, no stone budget, a tolerance of 1 mm and 6 placement attempts.
    fn default() -> Self {
        PlanConfig {
            placement: PlacementParams::default(),
            seed: 1,
            draw: DrawMode::WithoutReplacement,
            max_consecutive_failures: 30,
            layer_patience: 8,
            max_stones: None,
            max_draws: None,
            tolerance: DEFAULT_TOLERANCE,
            placement_attempts: 6,
            contact_tolerance: DEFAULT_CONTACT_TOLERANCE,
            stability: StabilityMode::default(),
            assembly: AssemblyParams::default(),
            equilibrium_gate: true,
            stage_checks: false,
            global_both_orders: false,
            boundary_margin: 0.0,
            audit: false,
        }
    }
}

/// The default [`PlanConfig::tolerance`]: 1 mm.
pub const DEFAULT_TOLERANCE: f64 = 1e-3;

/// The default [`PlanConfig::contact_tolerance`]: 2 mm. A settled stone rests on its
/// neighbours' convex colliders, which bridge the real surfaces' small hollows by a millimetre
/// or so.
pub const DEFAULT_CONTACT_TOLERANCE: f64 = 2e-3;

/// The identity of one placement: its index in [`Layout::placed`], the blueprint's order.
///
/// With [`DrawMode::WithReplacement`] one stock stone ([`StoneId`]) is placed many times; each of
/// its placements has its own `PlacementId`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct PlacementId(pub usize);

/// Why the design loop stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StopReason {
    /// The structure is complete: the last layer (or the single region) takes no more stones.
    Complete,
    /// Every stone of the stock has been placed.
    StockExhausted,
    /// The configured number of consecutive failures was reached.
    ConsecutiveFailures,
    /// The configured stone budget was reached.
    StoneBudget,
    /// The configured draw budget ran out before the structure was complete.
    DrawBudget,
    /// The observer asked the run to stop ([`PlanObserver::should_stop`]): the layout holds the
    /// stones placed so far, and the last [`PlanObserver::on_checkpoint`] can [`resume`] it.
    Interrupted,
}

impl StopReason {
    /// A short snake_case name for reports.
    pub fn as_str(self) -> &'static str {
        match self {
            StopReason::Complete => "complete",
            StopReason::StockExhausted => "stock_exhausted",
            StopReason::ConsecutiveFailures => "consecutive_failures",
            StopReason::StoneBudget => "stone_budget",
            StopReason::DrawBudget => "draw_budget",
            StopReason::Interrupted => "interrupted",
        }
    }
}

/// One placed stone of a layout.
#[derive(Clone, Debug, PartialEq)]
pub struct PlacedRecord {
    /// The stone.
    pub stone: StoneId,
    /// The step at which it was drawn and placed.
    pub step: usize,
    /// The layer it belongs to (0 without layers).
    pub layer: usize,
    /// The optimised placement (voxel-exact pose, metrics, stability).
    pub placement: Placement,
    /// The local physical check, when one ran.
    pub physics: Option<LocalVerdict>,
    /// The stone's final world pose (world from canonical): settled when physics ran, else the
    /// optimised pose.
    pub pose: Isometry3<f64>,
}

/// Counts and figures of a run.
#[derive(Clone, Debug, PartialEq)]
pub struct PlanSummary {
    /// Stones drawn (steps).
    pub n_drawn: usize,
    /// Stones placed.
    pub n_placed: usize,
    /// Draws that found no feasible position.
    pub n_no_feasible: usize,
    /// Draws whose feasible positions all failed ST.
    pub n_not_stable: usize,
    /// Draws the local physical check rejected.
    pub n_physics_rejected: usize,
    /// Draws whose ST-stable positions could not be cleared exactly.
    pub n_no_exact: usize,
    /// Draws whose settled pose left the boundary or interpenetrated.
    pub n_settled_out_of_place: usize,
    /// Draws whose placements all stood on fixed supports but not in the free assembly.
    pub n_assembly_rejected: usize,
    /// Draws whose check failed ([`RejectReason::CheckFailed`]): the stone was set aside.
    pub n_check_failed: usize,
    /// Whether the local physical check ran.
    pub physics_checked: bool,
    /// Why the loop stopped.
    pub stop: StopReason,
    /// Highest point of the placed stones, metres.
    pub top_z: f64,
    /// Total volume of the placed stones, m³.
    pub stone_volume: f64,
    /// Volume of the structure up to `top_z`, m³.
    pub structure_volume: f64,
    /// Packing density: stone volume over structure volume.
    pub density: f64,
    /// Wall-clock seconds of every step, in order.
    pub step_seconds: Vec<f64>,
    /// For arches: whether one contact graph joins both bases. `None` for other structures.
    pub closed: Option<bool>,
    /// The assembly test of the finished structure ([`StabilityMode::Assembly`]): per placement
    /// its residual and support margin. `None` in `Local` mode.
    pub assembly: Option<AssemblyReport>,
    /// The construction stages' global checks ([`PlanConfig::stage_checks`]), in order.
    pub stages: Vec<StageReport>,
}

/// The global check of the structure at one construction stage ([`PlanConfig::stage_checks`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StageReport {
    /// The layer that ended at this stage (zero-based; 0 for a structure without layers).
    pub layer: usize,
    /// Placements in the structure at this stage: the first `n_placed` of [`Layout::placed`].
    pub n_placed: usize,
    /// Whether they stand ([`FreeVerdict::stands`]).
    pub stands: bool,
    /// The largest displacement of a stone, metres.
    pub max_displacement: f64,
    /// The largest final speed of a stone, m/s.
    pub max_speed: f64,
    /// The placement that moved farthest.
    pub worst: Option<usize>,
}

/// The result of planning: placed stones in order and the summary.
#[derive(Clone, Debug, PartialEq)]
pub struct Layout {
    /// Placed stones in placement order: entry `n` is placement [`PlacementId`]`(n)`.
    pub placed: Vec<PlacedRecord>,
    /// Counts and figures.
    pub summary: PlanSummary,
}

impl Layout {
    /// Every placement with its id, in placement order.
    pub fn placements(&self) -> impl Iterator<Item = (PlacementId, &PlacedRecord)> {
        self.placed.iter().enumerate().map(|(n, record)| (PlacementId(n), record))
    }
}

/// Energy per cubic metre of structure for a packing density (docs/method.md, "Packing density
/// and energy"), GJ/m³:
/// `(dry joints, mortar joints)`.
pub fn energy_per_cubic_metre(density: f64) -> (f64, f64) {
    let dry = 0.0416 * density;
    (dry, dry + 3.888 * (1.0 - density))
}

/// Plans `structure` from `stones` with the design loop of docs/method.md.
///
/// With a `settler`, each optimised placement goes through the local physical check and the stone
/// is added at its settled pose; without one, stones are added at their optimised pose.
///
/// A failure inside one stone's check (the settler's [`crate::SettleError`], a panic anywhere in
/// its search or check, [`PlanError::PlacementMemory`]) does not end the run: the draw is
/// rejected as [`RejectReason::CheckFailed`], the stone is set aside (drawn no more) and the
/// observer gets a warning naming it and the failure.
///
/// # Errors
/// [`PlanError::EmptyStock`] for no stones; [`PlanError::Voxel`] when a placed stone cannot be
/// rasterized into the design space.
pub fn plan(
    structure: &Structure,
    stones: &[Stone],
    config: &PlanConfig,
    settler: Option<&dyn Settler>,
    observer: &mut dyn PlanObserver,
) -> Result<Layout, PlanError> {
    plan_among(structure, stones, &[], config, settler, observer)
}

/// [`plan`] in a structure that already holds `existing` stones: they must already be part of the
/// structure's G, and the local physical check holds them fixed with the new stones. Segment-wise
/// planning (domes) plans each segment this way among its neighbours.
///
/// # Errors
/// As [`plan`].
pub fn plan_among(
    structure: &Structure,
    stones: &[Stone],
    existing: &[PlacedStone<'_>],
    config: &PlanConfig,
    settler: Option<&dyn Settler>,
    observer: &mut dyn PlanObserver,
) -> Result<Layout, PlanError> {
    let kernels = run_kernels(structure, stones, config);
    let solids = stock_solids(stones);
    let shared = Shared { kernels: &kernels, solids: &solids, existing_solids: None };
    design_loop(structure, stones, existing, config, settler, observer, None, shared)
}

/// A rejected draw of a run: its step and why.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RejectedStep {
    /// The step (draw) number.
    pub step: usize,
    /// The drawn stone.
    pub stone: StoneId,
    /// Why the drawn stone was not placed.
    pub reason: RejectReason,
}

/// The state of a [`plan`] run after some steps: every step so far, placed or rejected, in order.
/// The planner hands it to [`PlanObserver::on_checkpoint`] after each placement (and when the
/// run is interrupted); [`resume`] continues the run from it to the result the uninterrupted run
/// gives.
///
/// The run's other state (the draws' random numbers, the stock left, the layer, the failure
/// counts, the design space, the exact obstacles, an arch's contact graph) is a function of these
/// steps and the run's inputs, and [`resume`] rebuilds it by replaying them. A dome's progress
/// ([`plan_dome`]) also counts the steps of each segment, and [`resume_dome`] continues it.
#[derive(Clone, Copy, Debug)]
pub struct Progress<'a> {
    /// The placed stones in placement order, exactly as the run placed them.
    pub placed: &'a [PlacedRecord],
    /// The rejected draws in step order.
    pub rejected: &'a [RejectedStep],
    /// Wall-clock seconds of every step so far: its length is the number of draws, each of which
    /// is in `placed` or in `rejected`.
    pub step_seconds: &'a [f64],
    /// The construction stages judged so far ([`PlanSummary::stages`]): a replay takes their
    /// verdicts as recorded (with `stability = "assembly"` the poses they judged are gone, each
    /// placement having settled the structure).
    pub stages: &'a [StageReport],
    /// A dome's ([`plan_dome`], [`resume_dome`]): the number of steps of each segment so far,
    /// indexed by the segment's sequence number (its planning order), the last one possibly
    /// unfinished; they add up to the steps. Empty for every other structure.
    pub segment_steps: &'a [usize],
}

/// Continues a [`plan`] run of `structure` from `progress` (a [`PlanObserver::on_checkpoint`] of
/// a run with the same structure, stones and config): the steps of `progress` are replayed
/// without a search (each placed stone is drawn again and added where it was placed), then the
/// loop goes on. The layout equals the one the uninterrupted run gives, at any thread count.
///
/// The observer sees the replayed steps as [`StepEvent`]s (with their recorded seconds and no
/// phase times) but no checkpoint until the first new placement.
///
/// # Errors
/// [`PlanError::ResumeMismatch`] when `progress` is not a run of these inputs (a replayed draw
/// names another stone, a step is missing, the run would have stopped earlier, or it is a
/// dome's, which [`resume_dome`] continues); otherwise as [`plan`].
pub fn resume(
    structure: &Structure,
    stones: &[Stone],
    config: &PlanConfig,
    settler: Option<&dyn Settler>,
    observer: &mut dyn PlanObserver,
    progress: &Progress<'_>,
) -> Result<Layout, PlanError> {
    let n_steps = progress.step_seconds.len();
    if !progress.segment_steps.is_empty() {
        return Err(PlanError::ResumeMismatch {
            step: 0,
            reason: "the steps are a dome's segments (resume_dome continues them)".into(),
        });
    }
    if progress.placed.len() + progress.rejected.len() != n_steps {
        return Err(PlanError::ResumeMismatch {
            step: n_steps,
            reason: format!(
                "{} placed and {} rejected stones are not the {n_steps} steps recorded",
                progress.placed.len(),
                progress.rejected.len()
            ),
        });
    }
    let kernels = run_kernels(structure, stones, config);
    let solids = stock_solids(stones);
    let shared = Shared { kernels: &kernels, solids: &solids, existing_solids: None };
    design_loop(structure, stones, &[], config, settler, observer, Some(progress), shared)
}

/// An empty kernel cache for a run of `config` planning `structure` from `stones`.
fn run_kernels(structure: &Structure, stones: &[Stone], config: &PlanConfig) -> KernelCache {
    let voxel_size = structure.space.spec().voxel_size;
    KernelCache::new(stones.len(), voxel_size, &config.placement.rotations)
}

/// One empty solid slot per stock stone ([`Shared::solids`]).
pub(crate) fn stock_solids(stones: &[Stone]) -> Vec<OnceLock<Arc<Solid>>> {
    (0..stones.len()).map(|_| OnceLock::new()).collect()
}

/// What the design loops of one run share (a dome's segments): the stock's kernels and solids,
/// each built when first needed, and the solids of the existing stones.
#[derive(Clone, Copy)]
pub(crate) struct Shared<'s> {
    /// The stock's kernels.
    pub(crate) kernels: &'s KernelCache,
    /// One slot per stock stone for its solid ([`stock_solids`]).
    pub(crate) solids: &'s [OnceLock<Arc<Solid>>],
    /// The solid of each existing stone, in their order, where the caller kept them; `None`:
    /// the loop builds them.
    pub(crate) existing_solids: Option<&'s [Arc<Solid>]>,
}

/// The design loop of [`plan_among`], continuing `replay` when given, with what the run's loops
/// share (`shared`).
#[allow(clippy::too_many_arguments)]
fn design_loop(
    structure: &Structure,
    stones: &[Stone],
    existing: &[PlacedStone<'_>],
    config: &PlanConfig,
    settler: Option<&dyn Settler>,
    observer: &mut dyn PlanObserver,
    replay: Option<&Progress<'_>>,
    shared: Shared<'_>,
) -> Result<Layout, PlanError> {
    if stones.is_empty() {
        return Err(PlanError::EmptyStock);
    }
    let Shared { kernels, solids, existing_solids } = shared;
    // Each stone's solid is built when it is first drawn (in `shared`, so a dome's segments,
    // each drawing a few stones of the stock, build each once), then kept: with replacement it
    // is placed many times.
    assert_eq!(solids.len(), stones.len(), "one solid slot per stock stone");
    let hulls: Vec<OnceLock<Arc<Solid>>> = (0..stones.len()).map(|_| OnceLock::new()).collect();
    let mut obstacles = Obstacles::new(planning_region(structure, config)?, &structure.ground);
    let mut assembly = (config.stability == StabilityMode::Assembly)
        .then(|| Assembly::new(&structure.ground, config.assembly));
    if let Some(kept) = existing_solids {
        assert_eq!(kept.len(), existing.len(), "one solid per existing stone");
    }
    for (n, placed) in existing.iter().enumerate() {
        let solid = match existing_solids {
            Some(kept) => {
                // The caller's solid is this stone's (checked where debug assertions are on,
                // as in the tests of the dome, which keeps them).
                debug_assert_eq!(kept[n].vertices(), placed.stone.mesh.vertices());
                kept[n].clone()
            }
            None => Arc::new(Solid::new(&placed.stone.mesh)),
        };
        // The stones of earlier segments hold the new ones as fixed supports.
        if let Some(assembly) = assembly.as_mut() {
            let shape = if config.assembly.convex_hulls {
                Arc::new(hull_solid(&placed.stone.mesh))
            } else {
                solid.clone()
            };
            assembly.push(Block::new(shape, placed.pose, &placed.stone.mass, true));
        }
        obstacles.add_stone(solid, placed.pose);
    }
    let mut ctx = Ctx {
        structure,
        stones,
        kernels,
        config,
        settler,
        existing,
        boxes: existing.iter().map(|p| p.stone.world_aabb(&p.pose)).collect(),
        solids,
        hulls,
        obstacles,
        assembly,
        space: structure.space.clone(),
        placed: Vec::new(),
        stone_volume: 0.0,
        top_z: structure.base_z,
        stages: Vec::new(),
        last_free: None,
        replay_stages: replay.map_or_else(Vec::new, |r| r.stages.to_vec()),
        layer_top: None,
        building_ground: stage_ground(structure, false),
        contacts: match &structure.completion {
            Completion::Filled => None,
            Completion::ArchClosure { left, right } => {
                Some(ContactGraph::new(*left, *right, config.contact_tolerance))
            }
        },
    };
    if config.placement.bond > 0.0 {
        // The bonding term tells the stones under a candidate apart.
        ctx.space.track_supports();
    }
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    let mut pool: Vec<usize> = (0..stones.len()).collect();
    let mut layer = 0;
    if let Some(&top) = structure.layers.first() {
        ctx.space.set_extra_boundary(Some(&structure.layer_top(top)));
        ctx.layer_top = Some(top);
        observer.on_message(LogLevel::Info, &format!("layer 1: top boundary at {top:.3} m"));
    }
    let mut step_seconds = Vec::new();
    let mut rejected_steps: Vec<RejectedStep> = Vec::new();
    let mut counts = [0usize; 7];
    let mut failures = 0usize;
    let mut layer_failures = 0usize;
    let mut finished = false;
    let n_replay = replay.map_or(0, |r| r.step_seconds.len());
    // The next replayed placement and rejection.
    let (mut next_placed, mut next_rejected) = (0usize, 0usize);
    let mut memory = DrawMemory::default();
    let speculate = config.stability == StabilityMode::Assembly && settler.is_some();
    let stop = loop {
        if finished {
            break StopReason::Complete;
        }
        if pool.is_empty() {
            break StopReason::StockExhausted;
        }
        if config.max_stones.is_some_and(|max| ctx.placed.len() >= max) {
            break StopReason::StoneBudget;
        }
        if config.max_draws.is_some_and(|max| step_seconds.len() >= max) {
            break StopReason::DrawBudget;
        }
        // An arch with a draw budget is planned until it closes: its piers may need many draws.
        let arch_with_budget = ctx.contacts.is_some() && config.max_draws.is_some();
        if failures >= config.max_consecutive_failures && !arch_with_budget {
            break if ctx.contacts.is_none() && layer + 1 >= structure.layers.len() {
                StopReason::Complete
            } else {
                StopReason::ConsecutiveFailures
            };
        }
        let step = step_seconds.len();
        let replaying = step < n_replay;
        if !replaying && observer.should_stop() {
            break StopReason::Interrupted;
        }
        if layer + 1 < structure.layers.len()
            && layer_failures >= config.layer_patience.min(pool.len()).max(1)
        {
            memory.forget();
            ctx.stage_check(layer, replaying, observer)?;
            layer += 1;
            layer_failures = 0;
            let top = structure.layers[layer];
            ctx.space.set_extra_boundary(Some(&structure.layer_top(top)));
            ctx.layer_top = Some(top);
            observer.on_message(
                LogLevel::Info,
                &format!("layer {}: top boundary at {top:.3} m", layer + 1),
            );
        }
        let started = Instant::now();
        // The time the draw's own judgement took, and when its turn came.
        let mut judged = None;
        let pool_idx = rng.random_range(0..pool.len());
        let stone_idx = pool[pool_idx];
        let outcome = match replay {
            Some(progress) if replaying => {
                let mismatch = |reason: String| PlanError::ResumeMismatch { step, reason };
                let result = match (
                    progress.placed.get(next_placed),
                    progress.rejected.get(next_rejected),
                ) {
                    (Some(record), _) if record.step == step => {
                        next_placed += 1;
                        if record.stone != stones[stone_idx].id || record.layer != layer {
                            return Err(mismatch(format!(
                                "placed stone {} in layer {} where this run draws stone {} in \
                                 layer {}",
                                record.stone.0, record.layer, stones[stone_idx].id.0, layer
                            )));
                        }
                        Ok(record.clone())
                    }
                    (_, Some(rejection)) if rejection.step == step => {
                        next_rejected += 1;
                        if rejection.stone != stones[stone_idx].id {
                            return Err(mismatch(format!(
                                "rejected stone {} where this run draws stone {}",
                                rejection.stone.0, stones[stone_idx].id.0
                            )));
                        }
                        Err((rejection.reason, None))
                    }
                    _ => return Err(mismatch("no placed or rejected stone recorded".into())),
                };
                Outcome {
                    result,
                    n_feasible: 0,
                    times: PhaseTimes::default(),
                    free: None,
                    settled_check: None,
                    audit: Vec::new(),
                }
            }
            // A failure inside one stone's check (the physics engine refusing it, a panic, a
            // search too large for memory) sets that stone aside and the run goes on.
            _ => {
                // A draw judged ahead is this one unless the state changed since, and every
                // change drops them (the check only keeps that so).
                let attempt = match memory.ahead.pop_front() {
                    Some((idx, attempt)) if idx == stone_idx => attempt,
                    _ if memory.rejected.contains_key(&stone_idx) => {
                        Attempt::known(&memory.rejected[&stone_idx])
                    }
                    _ => {
                        // The draws that follow for sure if this one and those before them are
                        // rejected: none past a budget, a stop for failures or a new layer.
                        // Only the assembly mode judges draws ahead: its draws are mostly
                        // rejected and their rapier checks run on one thread each, so two draws
                        // at once nearly halve the wait; the paper's mode spends its time in
                        // searches that already use every thread, and draws ahead of an
                        // accepted one would be wasted work (benches/RESULTS.md, 2026-12-17
                        // "draws judged ahead").
                        let mut horizon =
                            if speculate { rayon::current_num_threads().max(1) } else { 1 };
                        if let Some(max) = config.max_draws {
                            horizon = horizon.min(max - step);
                        }
                        if !arch_with_budget {
                            horizon = horizon.min(config.max_consecutive_failures - failures);
                        }
                        if layer + 1 < structure.layers.len() {
                            let patience = config.layer_patience.min(pool.len()).max(1);
                            horizon = horizon.min(patience - layer_failures);
                        }
                        // The draws until the next change search the same space: its
                        // pose-independent work is done once, before the searches run.
                        ctx.space.prepare(&config.placement.weights);
                        let (first, rest) = ctx.judge_ahead(
                            stone_idx,
                            rng.clone(),
                            &pool,
                            horizon,
                            &memory.rejected,
                        );
                        memory.ahead = rest;
                        first
                    }
                };
                judged = Some((attempt.seconds, Instant::now()));
                match attempt.result {
                    Ok(Ok(outcome)) => outcome,
                    Ok(Err(err)) => {
                        set_aside(stones, stone_idx, &err, observer);
                        Outcome::failed()
                    }
                    Err(payload) => {
                        let err = PlanError::CheckPanicked {
                            stone: stones[stone_idx].id,
                            message: panic_message(payload.as_ref()),
                        };
                        set_aside(stones, stone_idx, &err, observer);
                        Outcome::failed()
                    }
                }
            }
        };
        let check_failed = matches!(outcome.result, Err((RejectReason::CheckFailed, _)));
        if let Err((reason, placement)) = &outcome.result
            && !check_failed
            && !replaying
            && !config.audit
        {
            memory.rejected.entry(stone_idx).or_insert_with(|| Rejection {
                reason: *reason,
                placement: placement.clone(),
                n_feasible: outcome.n_feasible,
            });
        }
        let (rejected, pose_index, pose, objective) = match &outcome.result {
            Ok(record) => (
                None,
                Some(record.placement.pose_index),
                Some(record.pose),
                Some(record.placement.objective),
            ),
            Err((reason, placement)) => (
                Some(*reason),
                placement.as_ref().map(|p| p.pose_index),
                placement.as_ref().map(|p| p.pose),
                placement.as_ref().map(|p| p.objective),
            ),
        };
        let placed_now = outcome.result.is_ok();
        let mut times = outcome.times;
        match outcome.result {
            Ok(mut record) => {
                record.step = step;
                record.layer = layer;
                memory.forget();
                let updating = Instant::now();
                let mut closed = ctx.add(record)?;
                if let Some(free) = outcome.free {
                    // With the assembly test the structure settles with every placement: the
                    // blueprint holds every stone where the global check left it, once the
                    // structure stood again from there; that second check is then the
                    // blueprint's verdict (a stage's).
                    let verdict = if config.stability == StabilityMode::Assembly
                        && !free.settled.is_empty()
                    {
                        closed = ctx.resettle(&free.settled)?;
                        outcome.settled_check
                    } else {
                        Some(free)
                    };
                    ctx.last_free = verdict.map(|v| (ctx.placed.len(), v));
                }
                times.update_s = updating.elapsed().as_secs_f64();
                if config.draw == DrawMode::WithoutReplacement {
                    pool.remove(pool_idx);
                }
                failures = 0;
                layer_failures = 0;
                if closed {
                    observer.on_message(
                        LogLevel::Info,
                        "the arch has closed: one contact graph joins both bases",
                    );
                    finished = true;
                }
            }
            Err((reason, _)) => {
                counts[reason as usize] += 1;
                rejected_steps.push(RejectedStep { step, stone: stones[stone_idx].id, reason });
                failures += 1;
                layer_failures += 1;
                if check_failed {
                    memory.forget();
                    pool.remove(pool_idx);
                }
            }
        }
        let seconds = match replay {
            Some(progress) if replaying => progress.step_seconds[step],
            _ => {
                // A draw judged ahead, beside others, counts its own judgement's time, not the
                // wait for the others.
                match judged {
                    Some((judged_s, after)) => judged_s + after.elapsed().as_secs_f64(),
                    None => started.elapsed().as_secs_f64(),
                }
            }
        };
        step_seconds.push(seconds);
        for mut record in outcome.audit {
            record.step = step;
            observer.on_audit(&record);
        }
        observer.on_step(&StepEvent {
            step,
            stone: stones[stone_idx].id,
            pose_index,
            pose,
            objective,
            n_feasible: outcome.n_feasible,
            rejected,
            layer,
            density: ctx.density(),
            n_placed: ctx.placed.len(),
            times,
        });
        if replaying && step + 1 == n_replay {
            observer.on_message(
                LogLevel::Info,
                &format!(
                    "resumed after step {}: {} stones placed so far",
                    n_replay,
                    ctx.placed.len()
                ),
            );
        }
        if placed_now && !replaying && observer.wants_checkpoint() {
            let summary = ctx.summary(StopReason::Interrupted, &counts, step_seconds.clone());
            let progress = Progress {
                placed: &ctx.placed,
                rejected: &rejected_steps,
                step_seconds: &step_seconds,
                stages: &ctx.stages,
                segment_steps: &[],
            };
            observer.on_checkpoint(&progress, &summary);
        }
    };
    if step_seconds.len() < n_replay {
        return Err(PlanError::ResumeMismatch {
            step: step_seconds.len(),
            reason: format!("this run stops ({}) before the recorded steps end", stop.as_str()),
        });
    }
    if stop != StopReason::Interrupted {
        ctx.stage_check(layer, false, observer)?;
    }
    let mut summary = ctx.summary(stop, &counts, step_seconds);
    // The assembly test of the whole structure, once, at the end (not at every checkpoint).
    summary.assembly = match &ctx.assembly {
        Some(assembly) => Some(assembly.assess()?),
        None => None,
    };
    if stop == StopReason::Interrupted {
        let progress = Progress {
            placed: &ctx.placed,
            rejected: &rejected_steps,
            step_seconds: &summary.step_seconds,
            stages: &summary.stages,
            segment_steps: &[],
        };
        observer.on_checkpoint(&progress, &summary);
    }
    Ok(Layout { placed: ctx.placed, summary })
}

struct Ctx<'a> {
    structure: &'a Structure,
    stones: &'a [Stone],
    kernels: &'a KernelCache,
    config: &'a PlanConfig,
    settler: Option<&'a dyn Settler>,
    existing: &'a [PlacedStone<'a>],
    /// The world bounding box of each existing stone, then of each placed one, in order (the
    /// fixed stones of a local check, [`Settler::settle_one_with_boxes`]).
    boxes: Vec<Aabb>,
    solids: &'a [OnceLock<Arc<Solid>>],
    /// The stones' shapes in the assembly test (their convex hulls, or their solids).
    hulls: Vec<OnceLock<Arc<Solid>>>,
    obstacles: Obstacles,
    assembly: Option<Assembly>,
    space: DesignSpace,
    placed: Vec<PlacedRecord>,
    stone_volume: f64,
    top_z: f64,
    contacts: Option<ContactGraph>,
    /// The construction stages judged so far ([`PlanConfig::stage_checks`]).
    stages: Vec<StageReport>,
    /// The global check of the blueprint after the last placement, with its number of
    /// placements: the placement's own check, or, when the blueprint took the poses that check
    /// settled to, the check again from them ([`Outcome::settled_check`]).
    last_free: Option<(usize, FreeVerdict)>,
    /// The stages a replayed run recorded ([`Progress::stages`]).
    replay_stages: Vec<StageReport>,
    /// The current layer's top, metres (layered structures).
    layer_top: Option<f64>,
    /// The ground of the design loop's global checks and of the stages of a structure still
    /// being built: the structure's own, with an arch's formwork [`crate::Formwork::held`] until the
    /// arch closes (it stands on its centering until then; the check at closure strikes it).
    building_ground: Ground,
}

/// The ground on which [`plan`]'s global checks judge a stage of `structure`: an arch's formwork
/// is [`crate::Formwork::held`] until the arch has `closed` (it stands on its centering until
/// then) and struck from its closure on; every other structure's formwork is struck.
pub fn stage_ground(structure: &Structure, closed: bool) -> Ground {
    match structure.completion {
        Completion::ArchClosure { .. } if !closed => structure.ground.with_formwork_held(),
        _ => structure.ground.clone(),
    }
}

/// How many of `stones` (in placement order, at their poses) an arch has when it first closes:
/// when one contact graph of real contacts (meshes within `contact_tolerance`) first joins both
/// bases, as [`plan`] judges it. `None` when it never closes, or `structure` is not an arch.
pub fn closure_stage(
    structure: &Structure,
    contact_tolerance: f64,
    stones: &[PlacedStone<'_>],
) -> Option<usize> {
    let Completion::ArchClosure { left, right } = &structure.completion else {
        return None;
    };
    let mut graph = ContactGraph::new(*left, *right, contact_tolerance);
    let mut solids: std::collections::BTreeMap<StoneId, Arc<Solid>> = Default::default();
    stones.iter().enumerate().find_map(|(n, placed)| {
        let solid = solids
            .entry(placed.stone.id)
            .or_insert_with(|| Arc::new(Solid::new(&placed.stone.mesh)))
            .clone();
        graph.add(solid, placed.pose);
        graph.closed().then_some(n + 1)
    })
}

/// Which stones touch which, and the two bases, as a union-find: two stones are in contact when
/// their real meshes, at their final poses, come within the contact tolerance of each other; a
/// stone touches a base when its mesh comes that near the base's box.
struct ContactGraph {
    bases: [Aabb; 2],
    tolerance: f64,
    /// Node 0 is the left base, 1 the right base, 2 + n the n-th placed stone.
    parent: Vec<u32>,
    stones: Vec<(Arc<Solid>, Isometry3<f64>, Aabb)>,
}

impl ContactGraph {
    fn new(left: Aabb, right: Aabb, tolerance: f64) -> ContactGraph {
        ContactGraph { bases: [left, right], tolerance, parent: vec![0, 1], stones: Vec::new() }
    }

    fn find(&mut self, node: u32) -> u32 {
        let mut root = node;
        while self.parent[root as usize] != root {
            root = self.parent[root as usize];
        }
        let mut node = node;
        while self.parent[node as usize] != root {
            let next = self.parent[node as usize];
            self.parent[node as usize] = root;
            node = next;
        }
        root
    }

    fn union(&mut self, a: u32, b: u32) {
        let (ra, rb) = (self.find(a), self.find(b));
        if ra != rb {
            // The smaller root wins, so the structure does not depend on the order of unions.
            let (lo, hi) = (ra.min(rb), ra.max(rb));
            self.parent[hi as usize] = lo;
        }
    }

    /// Adds a placed stone at its final pose and joins it to everything it touches.
    fn add(&mut self, solid: Arc<Solid>, pose: Isometry3<f64>) {
        let node = self.parent.len() as u32;
        self.parent.push(node);
        let aabb = solid.world_aabb(&pose);
        let reach = aabb.loosened(self.tolerance);
        for base in 0..2 {
            let base_box = self.bases[base];
            if reach.intersects(&base_box)
                && exact::gap_to_box_within(&solid, &pose, &base_box, self.tolerance).is_some()
            {
                self.union(node, base as u32);
            }
        }
        let touching: Vec<u32> = self
            .stones
            .iter()
            .enumerate()
            .filter(|(_, (other, other_pose, other_box))| {
                other_box.intersects(&reach)
                    && exact::gap_within(&solid, &pose, other, other_pose, self.tolerance).is_some()
            })
            .map(|(idx, _)| 2 + idx as u32)
            .collect();
        for other in touching {
            self.union(node, other);
        }
        self.stones.push((solid, pose, aabb));
    }

    fn closed(&mut self) -> bool {
        self.find(0) == self.find(1)
    }
}

/// What the design loop knows of draws in its present state. While draws are rejected the state
/// does not change (a rejection changes no stone, no space and, unless the stone's check failed,
/// no pool), so:
/// - the next draws can be judged at once, in parallel, from the same state, and give exactly
///   what judging them one by one would (`ahead`, in draw order);
/// - a stone drawn again is rejected again the same way, so it is not judged again (`rejected`;
///   an audit judges every draw by every test, so it keeps none).
///
/// Anything that changes the state (a placement, a new layer, a stone set aside) forgets both.
#[derive(Default)]
struct DrawMemory {
    ahead: VecDeque<(usize, Attempt)>,
    rejected: HashMap<usize, Rejection>,
}

impl DrawMemory {
    /// Forgets what was known: the state changed.
    fn forget(&mut self) {
        self.ahead.clear();
        self.rejected.clear();
    }
}

/// A draw's judgement ([`Ctx::try_stone`], a panic caught) and the time it took.
struct Attempt {
    result: std::thread::Result<Result<Outcome, PlanError>>,
    seconds: f64,
}

impl Attempt {
    /// A draw of a stone already rejected as `known` in the present state: the same rejection,
    /// judged in no time and by no test (so with no audit records).
    fn known(known: &Rejection) -> Attempt {
        let outcome = Outcome {
            result: Err((known.reason, known.placement.clone())),
            n_feasible: known.n_feasible,
            ..Outcome::failed()
        };
        Attempt { result: Ok(Ok(outcome)), seconds: 0.0 }
    }
}

/// How a drawn stone was rejected: the reason, the placement rejected last, and the number of
/// feasible positions its search found.
struct Rejection {
    reason: RejectReason,
    placement: Option<Placement>,
    n_feasible: usize,
}

struct Outcome {
    result: Result<PlacedRecord, (RejectReason, Option<Placement>)>,
    n_feasible: usize,
    times: PhaseTimes,
    /// The global check of the structure with the placed stone, when it ran.
    free: Option<FreeVerdict>,
    /// The global check of that structure again, at the poses `free` left it in, when the
    /// blueprint takes them (`free.settled` is then not empty): it stood again from there.
    settled_check: Option<FreeVerdict>,
    /// The audited placements of this draw, in the order judged ([`PlanConfig::audit`]).
    audit: Vec<AuditRecord>,
}

impl Outcome {
    /// The outcome of a draw whose check failed.
    fn failed() -> Outcome {
        Outcome {
            result: Err((RejectReason::CheckFailed, None)),
            n_feasible: 0,
            times: PhaseTimes::default(),
            free: None,
            settled_check: None,
            audit: Vec::new(),
        }
    }
}

/// Warns that stock stone `idx` is set aside because its check failed with `err`.
/// The region the design loop plans in: the structure's, shrunk by
/// [`PlanConfig::boundary_margin`].
fn planning_region(structure: &Structure, config: &PlanConfig) -> Result<Region, PlanError> {
    if config.boundary_margin == 0.0 {
        return Ok(structure.region.clone());
    }
    structure.region.inset(config.boundary_margin).ok_or_else(|| PlanError::InvalidParameter {
        parameter: crate::error::Parameter::BoundaryMargin,
        reason: "a structure bounded by a mesh cannot be planned inside its boundary by a margin"
            .into(),
    })
}

/// The farthest [`Ctx::cleared`] moves a stone of a structure settled in its formwork, metres.
const HELD_CLEAR_SHIFT: f64 = 3e-3;

/// The global check of `stones` ([`Settler::stands_free`]; with `to_the_end`,
/// [`Settler::stands_free_to_the_end`]); with `both_orders`, when it stands, once more with the
/// stones given to the engine in reverse order ([`PlanConfig::global_both_orders`]): the verdict
/// stands only if both do, the figures are the worse of the two, the settled poses the first
/// check's.
fn global_check(
    settler: &dyn Settler,
    ground: &crate::settle::Ground,
    stones: &[PlacedStone<'_>],
    both_orders: bool,
    to_the_end: bool,
) -> Result<Option<FreeVerdict>, PlanError> {
    let check = |stones: &[PlacedStone<'_>]| {
        if to_the_end {
            settler.stands_free_to_the_end(ground, stones)
        } else {
            settler.stands_free(ground, stones)
        }
    };
    let Some(mut verdict) = check(stones)? else { return Ok(None) };
    if both_orders && verdict.stands {
        let reversed: Vec<PlacedStone<'_>> = stones.iter().rev().copied().collect();
        if let Some(other) = check(&reversed)? {
            verdict.stands = other.stands;
            verdict.max_speed = verdict.max_speed.max(other.max_speed);
            if other.max_displacement > verdict.max_displacement {
                verdict.max_displacement = other.max_displacement;
                verdict.worst = other.worst.map(|n| stones.len() - 1 - n);
            }
        }
    }
    Ok(Some(verdict))
}

fn set_aside(stones: &[Stone], idx: usize, err: &PlanError, observer: &mut dyn PlanObserver) {
    let stone = &stones[idx];
    observer.on_message(
        LogLevel::Warning,
        &format!("stone {} ({}) is set aside: {err}", stone.name, stone.source.display()),
    );
}

/// The message of a caught panic (a `&str` or `String` payload, as `panic!` gives).
fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    payload
        .downcast_ref::<&str>()
        .map(|s| (*s).to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "a panic without a message".to_string())
}

impl Ctx<'_> {
    /// Judges draw `first` and the `horizon − 1` draws after it (drawn from `pool` with `rng`,
    /// the run's generator after drawing `first`) at once, each from the present state, in
    /// parallel: what [`Ctx::try_stone`] gives `first`, a panic caught, and the later draws with
    /// theirs, in order (fewer when their searches together would need more than
    /// [`MAX_PLACEMENT_BYTES`]); a later draw of a stone in `rejected` takes its known
    /// rejection.
    fn judge_ahead(
        &self,
        first: usize,
        mut rng: ChaCha8Rng,
        pool: &[usize],
        horizon: usize,
        rejected: &HashMap<usize, Rejection>,
    ) -> (Attempt, VecDeque<(usize, Attempt)>) {
        // The searches at once stay within one search's memory bound between them (each
        // search alone is bounded by it in `try_stone`).
        let bytes =
            |idx: usize| placement_memory(&self.space, &self.stones[idx], &self.config.placement);
        let mut total = if horizon > 1 { bytes(first) } else { 0 };
        let later: Vec<usize> = (1..horizon)
            .map(|_| pool[rng.random_range(0..pool.len())])
            .take_while(|&idx| {
                total = total.saturating_add(bytes(idx));
                total <= MAX_PLACEMENT_BYTES
            })
            .collect();
        let attempt = |idx: usize| {
            let started = Instant::now();
            let result = catch_unwind(AssertUnwindSafe(|| self.try_stone(idx)));
            Attempt { result, seconds: started.elapsed().as_secs_f64() }
        };
        if later.is_empty() {
            return (attempt(first), VecDeque::new());
        }
        rayon::join(
            || attempt(first),
            || {
                later
                    .par_iter()
                    .map(|&idx| match rejected.get(&idx) {
                        Some(known) => (idx, Attempt::known(known)),
                        None => (idx, attempt(idx)),
                    })
                    .collect::<Vec<_>>()
                    .into()
            },
        )
    }

    fn try_stone(&self, stone_idx: usize) -> Result<Outcome, PlanError> {
        /// A placement's judgement: the local verdict, the worst exact violation at the settled
        /// pose, whether the assembly stands, the free check, the audit record, and the seconds
        /// of the physics, exact and assembly phases.
        type Judged =
            (LocalVerdict, f64, bool, Option<FreeVerdict>, Option<AuditRecord>, f64, f64, f64);
        let stone = &self.stones[stone_idx];
        let bytes = placement_memory(&self.space, stone, &self.config.placement);
        if bytes > MAX_PLACEMENT_BYTES {
            return Err(PlanError::PlacementMemory {
                stone: stone.id,
                bytes,
                limit: MAX_PLACEMENT_BYTES,
            });
        }
        let solid = self.solid(stone_idx);
        let check = ExactCheck { solid, obstacles: &self.obstacles };
        let mut searcher = PlacementSearcher::with_kernels(
            &self.space,
            stone,
            &self.config.placement,
            Some(check),
            Some((self.kernels, stone_idx)),
        );
        let mut physics_s = 0.0;
        let mut exact_s = 0.0;
        let mut assembly_s = 0.0;
        // The last physical rejection, if the attempts ended on one.
        let mut rejected: Option<(RejectReason, Placement)> = None;
        let mut fixed: Option<Vec<PlacedStone<'_>>> = None;
        let mut accepted = None;
        let mut accepted_free = None;
        let mut audit = Vec::new();
        // Placements judged so far by the physical check.
        let mut n_judged = 0;
        // After the physical check rejects a placement, the next ones (one per thread) are judged
        // at once, in parallel, and the first in order that passes wins: the same placement, and
        // the same rejection when none does, as judging them one by one.
        let mut remaining = self.config.placement_attempts.max(1);
        let mut batch_size = 1;
        while remaining > 0 && accepted.is_none() {
            let mut batch = Vec::with_capacity(batch_size);
            while batch.len() < batch_size.min(remaining) {
                match searcher.next_placement() {
                    Some(placement) => batch.push(placement),
                    None => break,
                }
            }
            if batch.is_empty() {
                break;
            }
            remaining -= batch.len();
            let Some(settler) = self.settler else {
                // Without physics the assembly test judges the placements one by one.
                for placement in batch {
                    let test = self.assembly_test(stone_idx, &placement.pose)?;
                    if test.is_none_or(|report| report.stands) {
                        accepted = Some((placement, None));
                        break;
                    }
                    rejected = Some((RejectReason::Assembly, placement));
                }
                continue;
            };
            // The fixed stones are the same for every attempt of this draw.
            let fixed = &*fixed.get_or_insert_with(|| {
                self.existing
                    .iter()
                    .copied()
                    .chain(self.placed.iter().map(|record| PlacedStone {
                        stone: &self.stones[record.stone.0 as usize],
                        pose: record.pose,
                    }))
                    .collect::<Vec<PlacedStone<'_>>>()
            });
            // `None` when `abandon` is given and set during the local check.
            let judge_unless = |placement: &Placement, abandon: Option<&AtomicBool>| {
                let started = Instant::now();
                let new = PlacedStone { stone, pose: placement.pose };
                let ground = &self.structure.ground;
                let verdict = match abandon {
                    Some(flag) => {
                        settler.settle_one_unless(ground, fixed, &self.boxes, new, flag)?
                    }
                    None => Some(settler.settle_one_with_boxes(ground, fixed, &self.boxes, new)?),
                };
                let Some(verdict) = verdict else { return Ok(None) };
                let physics_s = started.elapsed().as_secs_f64();
                let started = Instant::now();
                let worst = if verdict.stable {
                    self.obstacles.violations(solid, &verdict.settled_pose).worst()
                } else {
                    0.0
                };
                let exact_s = started.elapsed().as_secs_f64();
                let started = Instant::now();
                let mut free = None;
                let mut audit = None;
                let stands = if verdict.stable && worst <= self.config.tolerance {
                    let whole = self.existing.is_empty();
                    let audited = self.config.audit && whole;
                    let gate = self.config.equilibrium_gate;
                    match self.assembly_contacts(stone_idx, &verdict.settled_pose) {
                        None => true,
                        // The new stone's load must not topple the stones near it once they are
                        // free, the whole structure must stand free (the global check, at every
                        // stage; not for a dome's segments, which hold their neighbours fixed),
                        // and the assembly must stand in rigid-block equilibrium. A placement
                        // must pass all three, so they run cheapest-to-refute first: the release
                        // (a short rapier check that refutes most), the global check, and only
                        // then the equilibrium, whose conic program costs more than the release
                        // and refutes few of what the rapier checks let through. An audit runs
                        // all three whatever the earlier ones say.
                        Some((candidate, contacts)) => {
                            let ground = &self.structure.ground;
                            let new = PlacedStone { stone, pose: verdict.settled_pose };
                            let release =
                                settler.settle_with_supports(ground, fixed, &contacts.near, new)?;
                            if whole && (release || audited) {
                                let mut all = fixed.clone();
                                all.push(new);
                                free = global_check(
                                    settler,
                                    &self.building_ground,
                                    &all,
                                    self.config.global_both_orders,
                                    false,
                                )?;
                                // Where the check left the stones, each must be in place for
                                // the blueprint to take those poses (and the structure must
                                // stand again from them: `Ctx::settled_check`); else the
                                // blueprint keeps the poses it has.
                                if let Some(free) = free.as_mut() {
                                    let in_place =
                                        free.stands && self.settled_in_place(&all, &free.settled);
                                    if !in_place {
                                        free.settled.clear();
                                    }
                                }
                            }
                            let global = !whole || free.as_ref().is_none_or(|free| free.stands);
                            let report = if gate && release && global || audited {
                                Some(self.assembly_solve(&candidate, &contacts)?)
                            } else {
                                None
                            };
                            if let (true, Some(free), Some(report)) = (audited, &free, &report) {
                                let n = report.residual.len() - 1;
                                audit = Some(AuditRecord {
                                    step: 0,
                                    stone: stone.id,
                                    attempt: 0,
                                    pose: verdict.settled_pose,
                                    n_stones: fixed.len() + 1,
                                    equilibrium_stands: report.stands,
                                    residual: report.residual.iter().copied().fold(0.0, f64::max),
                                    support_margin: report.support_margin[n],
                                    release_stands: release,
                                    global_stands: free.stands,
                                    max_displacement: free.max_displacement,
                                    max_speed: free.max_speed,
                                    accepted: false,
                                });
                            }
                            let equilibrium = !gate || report.as_ref().is_none_or(|r| r.stands);
                            release && global && equilibrium
                        }
                    }
                } else {
                    true
                };
                let assembly_s = started.elapsed().as_secs_f64();
                Ok::<_, PlanError>(Some((
                    verdict, worst, stands, free, audit, physics_s, exact_s, assembly_s,
                )))
            };
            let judge = |placement: &Placement| judge_unless(placement, None);
            let passes = |judged: &Result<Option<Judged>, PlanError>| {
                judged.as_ref().is_ok_and(|judged| {
                    judged.as_ref().is_some_and(|(verdict, worst, stands, ..)| {
                        verdict.stable && *worst <= self.config.tolerance && *stands
                    })
                })
            };
            let started = Instant::now();
            let judged: Vec<Result<Option<Judged>, PlanError>> = if batch.len() > 1 {
                batch.par_iter().map(judge).collect()
            } else if remaining > 0
                && rayon::current_num_threads() > 1
                && self.config.stability == StabilityMode::Local
            {
                // The first placement's local check runs alone, one thread busy: the next
                // placement is found and judged beside it, wanted only if the first is rejected
                // (the first in order that passes wins, as one by one), and its check abandoned
                // once the first passes. A panic on the side comes back only where the one-by-one
                // run would have met it. (The assembly mode's checks cannot be abandoned, and its
                // draws are judged ahead on every thread already.)
                let abandon = AtomicBool::new(false);
                let (first, ahead) = rayon::join(
                    || {
                        let first = judge(&batch[0]);
                        if passes(&first) {
                            abandon.store(true, Ordering::Relaxed);
                        }
                        first
                    },
                    || {
                        catch_unwind(AssertUnwindSafe(|| {
                            let next = searcher.next_placement()?;
                            if abandon.load(Ordering::Relaxed) {
                                return None;
                            }
                            let judged = judge_unless(&next, Some(&abandon));
                            Some((next, judged))
                        }))
                    },
                );
                // An error is the one-by-one run's answer too.
                let rejected_first = first.is_ok() && !passes(&first);
                let mut judged = vec![first];
                if rejected_first {
                    match ahead {
                        Ok(Some((next, next_judged))) => {
                            batch.push(next);
                            judged.push(next_judged);
                            remaining -= 1;
                        }
                        Ok(None) => {}
                        Err(payload) => std::panic::resume_unwind(payload),
                    }
                }
                judged
            } else {
                vec![judge(&batch[0])]
            };
            let wall_s = started.elapsed().as_secs_f64();
            // Phase times of a parallel batch: its wall time, split in the phases' proportion.
            let (batch_physics, batch_exact, batch_assembly) = judged
                .iter()
                .flatten()
                .flatten()
                .fold((0.0, 0.0, 0.0), |(p, e, a), (.., ps, es, as_)| (p + ps, e + es, a + as_));
            let scale =
                wall_s / (batch_physics + batch_exact + batch_assembly).max(f64::MIN_POSITIVE);
            physics_s += batch_physics * scale.min(1.0);
            exact_s += batch_exact * scale.min(1.0);
            assembly_s += batch_assembly * scale.min(1.0);
            for (placement, judged) in batch.into_iter().zip(judged) {
                // Only a check judged beside a placement that passed is abandoned, and the
                // placements after one that passes are never looked at.
                let Some((verdict, worst, stands, free, audited, ..)) = judged? else {
                    return Err(SettleError::Engine(
                        "a wanted placement's check was abandoned".to_string(),
                    )
                    .into());
                };
                if let Some(mut record) = audited {
                    record.attempt = n_judged;
                    record.accepted = verdict.stable && worst <= self.config.tolerance && stands;
                    audit.push(record);
                }
                n_judged += 1;
                if !verdict.stable {
                    rejected = Some((RejectReason::Physics, placement));
                } else if worst > self.config.tolerance {
                    rejected = Some((RejectReason::SettledOutOfPlace, placement));
                } else if !stands {
                    rejected = Some((RejectReason::Assembly, placement));
                } else {
                    accepted = Some((placement, Some(verdict)));
                    accepted_free = free;
                    break;
                }
            }
            batch_size = rayon::current_num_threads().max(1);
        }
        // The blueprint takes the accepted placement's settled poses only if the structure stands
        // again from them.
        let mut settled_check = None;
        if let (Some(free), Some((_, Some(local))), Some(settler), Some(fixed)) =
            (accepted_free.as_mut(), &accepted, self.settler, &fixed)
            && free.stands
        {
            let started = Instant::now();
            let mut all = fixed.clone();
            all.push(PlacedStone { stone, pose: local.settled_pose });
            if !free.settled.is_empty() {
                settled_check = self.settled_check(settler, &all, free)?;
                if settled_check.is_none() {
                    free.settled.clear();
                }
            }
            // Where the blueprint does not take the free check's poses (a wall's face stones tip
            // out past the boundary by millimetres, or the structure moves on from them), it
            // takes instead the poses the structure settles to with its formwork walls held,
            // pushed clear where they press into each other, if the assembly is in equilibrium
            // there and the structure stands free from them: the formwork only finds a resting
            // state inside the boundary, and the verdict is the free check's from there.
            if free.settled.is_empty()
                && let Some(ground) = self.holding_ground()
                && let Some(held) = settler.stands_free(&ground, &all)?
                && held.stands
                && let Some(cleared) = self.cleared(&all, &held.settled)
                && self.equilibrium_at(&all, &cleared)?
            {
                let candidate = FreeVerdict { settled: cleared, ..free.clone() };
                if let Some(check) = self.settled_check(settler, &all, &candidate)? {
                    free.settled = candidate.settled;
                    settled_check = Some(check);
                }
            }
            assembly_s += started.elapsed().as_secs_f64();
        }
        let search = searcher.report(None);
        let times = PhaseTimes {
            kernels_s: search.kernels_s,
            metrics_s: search.metrics_s,
            stability_s: search.stability_s,
            exact_s: search.exact_s + exact_s,
            physics_s,
            assembly_s,
            ..PhaseTimes::default()
        };
        let n_feasible = search.n_feasible;
        let result = match (accepted, rejected) {
            (Some((placement, physics)), _) => {
                let pose = physics.map_or(placement.pose, |v| v.settled_pose);
                Ok(PlacedRecord { stone: stone.id, step: 0, layer: 0, placement, physics, pose })
            }
            (None, Some((reason, placement))) => Err((reason, Some(placement))),
            (None, None) => Err((
                if n_feasible == 0 {
                    RejectReason::NoFeasiblePosition
                } else if search.n_exact_rejected > 0 {
                    RejectReason::NoExactPosition
                } else {
                    RejectReason::NotStable
                },
                None,
            )),
        };
        Ok(Outcome { result, n_feasible, times, free: accepted_free, settled_check, audit })
    }

    /// Adds a placed stone; returns whether this closed the structure (arches).
    fn add(&mut self, record: PlacedRecord) -> Result<bool, PlanError> {
        let stone = &self.stones[record.stone.0 as usize];
        // Without physics the voxel pose goes into G: it is what the search saw, on the lattice
        // the kernels are rasterized on (the pose to build is within a voxel of it, lowered onto its
        // support, and the exact obstacles hold that pose). Rasterized at the pose to build, G's
        // tops would come out ragged under the next stones' lattice-aligned kernels, and ST fails.
        let in_grid =
            if record.physics.is_some() { &record.pose } else { &record.placement.voxel_pose };
        self.space.add_stone(&stone.mesh, in_grid)?;
        let solid = self.solid(record.stone.0 as usize).clone();
        self.obstacles.add_stone(solid.clone(), record.pose);
        let block =
            self.assembly.is_some().then(|| self.free_block(record.stone.0 as usize, &record.pose));
        if let (Some(assembly), Some(block)) = (self.assembly.as_mut(), block) {
            assembly.push(block);
        }
        self.stone_volume += stone.mass.volume;
        let aabb = stone.world_aabb(&record.pose);
        self.top_z = self.top_z.max(aabb.max.z);
        self.boxes.push(aabb);
        let pose = record.pose;
        self.placed.push(record);
        Ok(match self.contacts.as_mut() {
            Some(graph) => {
                graph.add(solid, pose);
                graph.closed()
            }
            None => false,
        })
    }

    /// Moves every placed stone to `settled` (one pose per placement, in order: where the global
    /// check left it) and rebuilds what depends on the poses (G, the exact obstacles, the
    /// assembly, an arch's contact graph) by adding the stones again in order, as a replay does.
    /// Returns whether the arch is closed. Only without earlier segments (`existing`).
    fn resettle(&mut self, settled: &[Isometry3<f64>]) -> Result<bool, PlanError> {
        debug_assert!(self.existing.is_empty());
        if settled.len() != self.placed.len() {
            return Err(PlanError::Settle(SettleError::Engine(format!(
                "the global check gave {} settled poses for {} stones",
                settled.len(),
                self.placed.len()
            ))));
        }
        let mut records = std::mem::take(&mut self.placed);
        self.boxes.truncate(self.existing.len());
        for (record, pose) in records.iter_mut().zip(settled) {
            record.pose = *pose;
        }
        let structure = self.structure;
        self.space = structure.space.clone();
        if self.config.placement.bond > 0.0 {
            self.space.track_supports();
        }
        if let Some(top) = self.layer_top {
            self.space.set_extra_boundary(Some(&structure.layer_top(top)));
        }
        self.obstacles =
            Obstacles::new(planning_region(structure, self.config)?, &structure.ground);
        if self.assembly.is_some() {
            self.assembly = Some(Assembly::new(&structure.ground, self.config.assembly));
        }
        if let Completion::ArchClosure { left, right } = &structure.completion {
            self.contacts = Some(ContactGraph::new(*left, *right, self.config.contact_tolerance));
        }
        self.stone_volume = 0.0;
        self.top_z = structure.base_z;
        let mut closed = false;
        for record in records {
            closed = self.add(record)?;
        }
        Ok(closed)
    }

    /// The global check of `stones` (a placement's structure, which `free` judged) again from
    /// the poses `free` left them in, at rest, when it stands there: `None` when it does not (a
    /// settled state restarted need not stand again: a marginal structure can move on). The
    /// same poses give the same check (the engine is deterministic), so `free` itself then.
    fn settled_check(
        &self,
        settler: &dyn Settler,
        stones: &[PlacedStone<'_>],
        free: &FreeVerdict,
    ) -> Result<Option<FreeVerdict>, PlanError> {
        if stones.iter().zip(&free.settled).all(|(s, pose)| s.pose == *pose) {
            return Ok(Some(free.clone()));
        }
        let again: Vec<PlacedStone<'_>> = stones
            .iter()
            .zip(&free.settled)
            .map(|(s, pose)| PlacedStone { stone: s.stone, pose: *pose })
            .collect();
        let check = global_check(
            settler,
            &self.building_ground,
            &again,
            self.config.global_both_orders,
            false,
        )?;
        Ok(check.filter(|check| check.stands))
    }

    /// The ground of the design loop's global checks with the structure's formwork walls held in
    /// place (its centering too, when the loop holds it): where a settle finds a resting state
    /// inside the boundary. `None` for a structure without formwork walls, or with stones of
    /// earlier segments.
    fn holding_ground(&self) -> Option<Ground> {
        let walls = &self.structure.formwork.as_ref()?.walls;
        if walls.is_empty() || !self.existing.is_empty() {
            return None;
        }
        let mut ground = self.building_ground.clone();
        let solids = ground.formwork.take().map(|f| f.solids).unwrap_or_default();
        ground.formwork = Some(Formwork { walls: walls.clone(), solids, held: true });
        Some(ground)
    }

    /// `settled` (one pose per stone of `stones`, in order) with each stone that reaches deeper
    /// than the tolerance into an earlier one, the ground or out of the boundary, on the real
    /// meshes, pushed clear of them ([`Obstacles::clear`], by at most [`HELD_CLEAR_SHIFT`]): a
    /// structure settled against its formwork is pressed together, and soft contacts let a loaded
    /// stone sink a little more than a millimetre into the one below. Every pair is judged once,
    /// the later stone against the earlier one at its final pose, so the poses returned are in
    /// place. `None` when a stone cannot be cleared.
    fn cleared(
        &self,
        stones: &[PlacedStone<'_>],
        settled: &[Isometry3<f64>],
    ) -> Option<Vec<Isometry3<f64>>> {
        let mut obstacles = Obstacles::new(self.structure.region.clone(), &self.structure.ground);
        let mut poses = Vec::with_capacity(settled.len());
        for (placed, pose) in stones.iter().zip(settled) {
            let solid = self.solid(placed.stone.id.0 as usize);
            let pose = if obstacles.violations(solid, pose).worst() > self.config.tolerance {
                obstacles.clear(solid, pose, HELD_CLEAR_SHIFT)?
            } else {
                *pose
            };
            obstacles.add_stone(solid.clone(), pose);
            poses.push(pose);
        }
        Some(poses)
    }

    /// Whether `stones` at `poses` (one per stone, in order) stand in rigid-block equilibrium
    /// ([`Assembly::assess`]); `true` without the assembly test or its gate
    /// ([`PlanConfig::equilibrium_gate`]). Pushed clear, stones can lose the contacts that held
    /// them.
    fn equilibrium_at(
        &self,
        stones: &[PlacedStone<'_>],
        poses: &[Isometry3<f64>],
    ) -> Result<bool, PlanError> {
        if self.assembly.is_none() || !self.config.equilibrium_gate {
            return Ok(true);
        }
        let mut assembly = Assembly::new(&self.structure.ground, self.config.assembly);
        for (placed, pose) in stones.iter().zip(poses) {
            assembly.push(self.free_block(placed.stone.id.0 as usize, pose));
        }
        Ok(assembly.assess()?.stands)
    }

    /// Whether every stone of `stones` at its pose in `settled` stays within the tolerance of
    /// the others, the ground and the boundary, on the real meshes (the loop's own solids).
    fn settled_in_place(&self, stones: &[PlacedStone<'_>], settled: &[Isometry3<f64>]) -> bool {
        let moved: Vec<(&Solid, Isometry3<f64>)> = stones
            .iter()
            .zip(settled)
            .map(|(placed, pose)| (&**self.solid(placed.stone.id.0 as usize), *pose))
            .collect();
        let report = exact::check_solids(
            &self.structure.region,
            &self.structure.ground,
            &moved,
            self.config.tolerance,
        );
        report.passes()
    }

    /// The assembly test's report on stock stone `stone_idx` added at `pose`; `None` without the
    /// test ([`StabilityMode::Local`]).
    fn assembly_test(
        &self,
        stone_idx: usize,
        pose: &Isometry3<f64>,
    ) -> Result<Option<AssemblyReport>, PlanError> {
        let Some((candidate, contacts)) = self.assembly_contacts(stone_idx, pose) else {
            return Ok(None);
        };
        Ok(Some(self.assembly_solve(&candidate, &contacts)?))
    }

    /// Stock stone `stone_idx` at `pose` as a block of the assembly test, with its contacts
    /// there; `None` without the test ([`StabilityMode::Local`]).
    fn assembly_contacts(
        &self,
        stone_idx: usize,
        pose: &Isometry3<f64>,
    ) -> Option<(Block, CandidateContacts)> {
        let assembly = self.assembly.as_ref()?;
        let candidate = self.free_block(stone_idx, pose);
        let contacts = assembly.contacts(&candidate);
        Some((candidate, contacts))
    }

    /// Stock stone `idx` at `pose` as a free block of the assembly test.
    fn free_block(&self, idx: usize, pose: &Isometry3<f64>) -> Block {
        Block::new(self.shape(idx).clone(), *pose, &self.stones[idx].mass, false)
    }

    /// The assembly test's report on `candidate` with its `contacts` ([`Ctx::assembly_contacts`]).
    fn assembly_solve(
        &self,
        candidate: &Block,
        contacts: &CandidateContacts,
    ) -> Result<AssemblyReport, PlanError> {
        let assembly = self.assembly.as_ref().expect("contacts come from the assembly test");
        Ok(assembly.assess_candidate(candidate, contacts)?)
    }

    /// Stock stone `idx`'s shape in the assembly test, built on first use.
    fn shape(&self, idx: usize) -> &Arc<Solid> {
        if !self.config.assembly.convex_hulls {
            // The solid the exact checks already built.
            return self.solid(idx);
        }
        self.hulls[idx].get_or_init(|| Arc::new(hull_solid(&self.stones[idx].mesh)))
    }

    /// The solid of stock stone `idx`, built on first use.
    fn solid(&self, idx: usize) -> &Arc<Solid> {
        self.solids[idx].get_or_init(|| Arc::new(Solid::new(&self.stones[idx].mesh)))
    }

    fn density(&self) -> f64 {
        let volume = self.structure.volume_up_to(self.top_z);
        if volume > 0.0 { self.stone_volume / volume } else { 0.0 }
    }

    /// The run's summary with `stop`, the rejection counts (by [`RejectReason`] index) and the
    /// steps' seconds.
    fn summary(
        &mut self,
        stop: StopReason,
        counts: &[usize; 7],
        step_seconds: Vec<f64>,
    ) -> PlanSummary {
        PlanSummary {
            n_drawn: step_seconds.len(),
            n_placed: self.placed.len(),
            n_no_feasible: counts[RejectReason::NoFeasiblePosition as usize],
            n_not_stable: counts[RejectReason::NotStable as usize],
            n_physics_rejected: counts[RejectReason::Physics as usize],
            n_no_exact: counts[RejectReason::NoExactPosition as usize],
            n_settled_out_of_place: counts[RejectReason::SettledOutOfPlace as usize],
            n_assembly_rejected: counts[RejectReason::Assembly as usize],
            n_check_failed: counts[RejectReason::CheckFailed as usize],
            physics_checked: self.settler.is_some(),
            stop,
            top_z: self.top_z,
            stone_volume: self.stone_volume,
            structure_volume: self.structure.volume_up_to(self.top_z),
            density: self.density(),
            step_seconds,
            closed: self.contacts.as_mut().map(ContactGraph::closed),
            assembly: None,
            stages: self.stages.clone(),
        }
    }

    /// The global check of the structure so far at the end of `layer` ([`PlanConfig::stage_checks`]),
    /// told to the observer and kept for the summary. The verdict of the last placement's own
    /// global check is reused when it judged this very structure.
    fn stage_check(
        &mut self,
        layer: usize,
        replaying: bool,
        observer: &mut dyn PlanObserver,
    ) -> Result<(), PlanError> {
        let Some(settler) = self.settler.filter(|_| self.config.stage_checks) else {
            return Ok(());
        };
        let n_placed = self.placed.len();
        if !self.existing.is_empty()
            || n_placed == 0
            || self.stages.last().is_some_and(|stage| stage.n_placed == n_placed)
        {
            return Ok(());
        }
        let recorded =
            self.replay_stages.iter().find(|s| s.n_placed == n_placed && s.layer == layer);
        // A closed arch is judged with its formwork struck; before, on the ground the design
        // loop's checks used (the last one of which may stand for this stage).
        let closed = self.contacts.as_mut().is_some_and(ContactGraph::closed);
        let (ground, reuse) = if closed && self.building_ground.formwork.is_some() {
            (&self.structure.ground, false)
        } else {
            (&self.building_ground, true)
        };
        // A design-loop check that stood ran to the end; one that fell may have been given up.
        let last_free = self.last_free.as_ref().filter(|(_, verdict)| reuse && verdict.stands);
        let verdict = match (last_free, recorded) {
            (_, Some(stage)) if replaying => Some(FreeVerdict {
                stands: stage.stands,
                max_displacement: stage.max_displacement,
                max_speed: stage.max_speed,
                worst: stage.worst,
                settled: Vec::new(),
            }),
            (Some((n, verdict)), _) if *n == n_placed => Some(verdict.clone()),
            _ => {
                let stones: Vec<PlacedStone<'_>> = self
                    .placed
                    .iter()
                    .map(|r| PlacedStone { stone: &self.stones[r.stone.0 as usize], pose: r.pose })
                    .collect();
                global_check(settler, ground, &stones, self.config.global_both_orders, true)?
            }
        };
        let Some(verdict) = verdict else { return Ok(()) };
        let text = format!(
            "stage {}: {} stones {}, with every stone free (max displacement {:.4} m, max speed \
             {:.4} m/s{})",
            self.stages.len() + 1,
            n_placed,
            if verdict.stands { "stand" } else { "do not stand" },
            verdict.max_displacement,
            verdict.max_speed,
            match verdict.worst {
                Some(n) if !verdict.stands => format!("; placement {n} moved most"),
                _ => String::new(),
            }
        );
        let level = if verdict.stands { LogLevel::Info } else { LogLevel::Warning };
        observer.on_message(level, &text);
        self.stages.push(StageReport {
            layer,
            n_placed,
            stands: verdict.stands,
            max_displacement: verdict.max_displacement,
            max_speed: verdict.max_speed,
            worst: verdict.worst,
        });
        Ok(())
    }
}

/// The exact validator on a planned layout: no stone reaches deeper than `tolerance` into the
/// ground, another stone or out of the region.
#[cfg(test)]
fn assert_within(structure: &Structure, stock: &[Stone], layout: &Layout, tolerance: f64) {
    let placed: Vec<PlacedStone<'_>> = layout
        .placed
        .iter()
        .map(|r| PlacedStone { stone: &stock[r.stone.0 as usize], pose: r.pose })
        .collect();
    let report =
        crate::exact::check_placements(&structure.region, &structure.ground, &placed, tolerance);
    assert!(report.passes(), "{:?}", report.failing().collect::<Vec<_>>());
}

/// The layout without the steps' wall-clock seconds (which vary run to run), for tests that
/// compare runs.
#[cfg(test)]
fn timeless(mut layout: Layout) -> Layout {
    layout.summary.step_seconds.clear();
    layout
}

#[cfg(test)]
mod tests {

    use super::*;
    use crate::observer::NoObserver;
    use nalgebra::Point3;

    use crate::structure::{ArchProfile, WallParams, wall};
    use crate::testutil::{lumpy_stone, plan_config, small_arch_stock, small_arch_structure};

    fn stones(n: usize) -> Vec<Stone> {
        (0..n)
            .map(|idx| {
                let f = idx as f64;
                lumpy_stone(
                    idx as u32,
                    [0.06 + 0.01 * (f % 4.0), 0.04 + 0.01 * (f % 3.0), 0.03 + 0.005 * (f % 2.0)],
                )
            })
            .collect()
    }

    fn config(seed: u64, draw: DrawMode) -> PlanConfig {
        plan_config(seed, draw, 5)
    }

    fn small_wall() -> Structure {
        wall(&WallParams { length: 0.24, width: 0.12, height: 0.1, layer_height: Some(0.05) }, 0.01)
            .expect("wall")
    }

    /// With a boundary margin every stone's mesh stays that far inside the wall's box, by its
    /// vertices (up to the exact push-out's 0.1 mm); without it some stone comes closer.
    #[test]
    fn a_boundary_margin_keeps_every_stone_that_far_inside_the_box() {
        let structure = small_wall();
        let stock = stones(12);
        // The closest any vertex of any placed stone comes to the box's sides and top.
        let closest = |layout: &Layout| {
            layout
                .placed
                .iter()
                .flat_map(|r| {
                    let mesh = &stock[r.stone.0 as usize].mesh;
                    mesh.vertices().iter().map(|v| r.pose * v).collect::<Vec<_>>()
                })
                .map(|p| p.x.min(0.24 - p.x).min(p.y).min(0.12 - p.y).min(0.1 - p.z))
                .fold(f64::INFINITY, f64::min)
        };
        let mut config = config(3, DrawMode::WithoutReplacement);
        let plain = plan(&structure, &stock, &config, None, &mut NoObserver).expect("plan");
        config.boundary_margin = 0.004;
        let inset = plan(&structure, &stock, &config, None, &mut NoObserver).expect("plan");
        assert!(inset.placed.len() >= 3, "{:?}", inset.summary);
        assert!(closest(&inset) >= 0.004 - 1e-4, "{}", closest(&inset));
        assert!(closest(&plain) < 0.004 - 1e-4, "{}", closest(&plain));
    }

    #[test]
    fn wall_loop_places_stones_without_overlap_and_counts_right() {
        let structure = small_wall();
        let stock = stones(12);
        let layout = plan(
            &structure,
            &stock,
            &config(3, DrawMode::WithoutReplacement),
            None,
            &mut NoObserver,
        )
        .expect("plan");
        let s = &layout.summary;
        assert!(s.n_placed >= 3, "{s:?}");
        assert_eq!(
            s.n_drawn,
            s.n_placed
                + s.n_no_feasible
                + s.n_not_stable
                + s.n_physics_rejected
                + s.n_no_exact
                + s.n_settled_out_of_place
                + s.n_check_failed
        );
        assert!(!s.physics_checked);
        // Without replacement no stone is placed twice.
        let mut ids: Vec<_> = layout.placed.iter().map(|r| r.stone).collect();
        ids.sort_unstable();
        ids.dedup();
        assert_eq!(ids.len(), layout.placed.len());
        // Density by hand: stone volume over 0.24 × 0.12 × top.
        let volume: f64 = layout.placed.iter().map(|r| stock[r.stone.0 as usize].mass.volume).sum();
        assert!((s.density - volume / (0.24 * 0.12 * s.top_z)).abs() < 1e-9);
        assert!(s.density > 0.0 && s.density < 1.0);
        // On the real meshes every placed pose is clear, within the push-out's reach of its
        // grid pose (one voxel) and lowered by at most τ + δ.
        assert_exactly_clear(&structure, &stock, &layout);
        for r in &layout.placed {
            let shift = r.pose.translation.vector - r.placement.voxel_pose.translation.vector;
            assert!(shift.xy().norm() <= 0.01 + 1e-9, "{shift:?}");
            assert!(shift.z <= 0.01 + 1e-9 && shift.z >= -0.04 - 1e-9, "{shift:?}");
        }
        // Each stone rests on something: the ground, or another stone within the depths the
        // lowering stops at.
        let solids: Vec<Solid> =
            layout.placed.iter().map(|r| Solid::new(&stock[r.stone.0 as usize].mesh)).collect();
        for (n, r) in layout.placed.iter().enumerate() {
            let lowest =
                solids[n].vertices().iter().map(|v| (r.pose * v).z).fold(f64::MAX, f64::min);
            let on_stone = layout.placed.iter().enumerate().any(|(m, other)| {
                m != n
                    && exact::gap_within(&solids[n], &r.pose, &solids[m], &other.pose, 1e-4)
                        .is_some()
            });
            assert!(lowest < 2e-4 || on_stone, "stone {n} floats: lowest point at {lowest} m");
            assert_eq!(r.pose.rotation, r.placement.voxel_pose.rotation);
        }
    }

    #[test]
    fn determinism_across_thread_counts_and_runs() {
        let structure = small_wall();
        let stock = stones(10);
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("pool");
            pool.install(|| {
                plan(
                    &structure,
                    &stock,
                    &config(9, DrawMode::WithoutReplacement),
                    None,
                    &mut NoObserver,
                )
                .expect("plan")
                .placed
            })
        };
        let one = run(1);
        assert!(!one.is_empty());
        assert_eq!(one, run(2));
        assert_eq!(one, run(2));
    }

    #[test]
    fn stone_budget_stops_the_loop() {
        let structure = small_wall();
        let stock = stones(10);
        let mut cfg = config(1, DrawMode::WithReplacement);
        cfg.max_stones = Some(2);
        let layout = plan(&structure, &stock, &cfg, None, &mut NoObserver).expect("plan");
        assert_eq!(layout.placed.len(), 2);
        assert_eq!(layout.summary.stop, StopReason::StoneBudget);
    }

    #[test]
    fn energy_matches_method_md() {
        let (dry, mortar) = energy_per_cubic_metre(0.42);
        assert!((dry - 0.017472).abs() < 1e-9);
        // docs/method.md: the physical wall with mortar needs 2.27 GJ/m³.
        assert!((mortar - 2.27).abs() < 0.005, "{mortar}");
    }

    fn small_arch(profile: ArchProfile, crown_height: f64, seed: u64) -> Layout {
        let structure = small_arch_structure(profile, crown_height, false);
        let stock = small_arch_stock();
        let mut cfg = config(seed, DrawMode::WithReplacement);
        cfg.max_draws = Some(60);
        plan(&structure, &stock, &cfg, None, &mut NoObserver).expect("plan")
    }

    /// The exact validator on a planned layout: every planned pose is clear of the ground, the
    /// region and every other stone (within the push-out's depth and the search's resolution).
    fn assert_exactly_clear(structure: &Structure, stock: &[Stone], layout: &Layout) {
        let depth = crate::exact::CLEAR_DEPTH + crate::exact::DEPTH_RESOLUTION;
        assert_within(structure, stock, layout, depth);
    }

    #[test]
    fn the_arch_closes_through_real_contacts_only() {
        let cube = |size: f64| {
            let mesh = crate::mesh::TriMesh::cuboid(Point3::origin(), Point3::new(size, 0.1, 0.1));
            Arc::new(Solid::new(&crate::mesh::ClosedMesh::new(mesh).expect("cube")))
        };
        let at = |x: f64, z: f64| Isometry3::translation(x, 0.0, z);
        let left = Aabb { min: Point3::new(-0.6, 0.0, -0.1), max: Point3::new(-0.4, 0.1, 0.0) };
        let right = Aabb { min: Point3::new(0.4, 0.0, -0.1), max: Point3::new(0.6, 0.1, 0.0) };
        let mut graph = ContactGraph::new(left, right, 0.002);
        // A pier stone on each base, 1 mm above the left one (within the tolerance) and resting on
        // the right one.
        graph.add(cube(0.2), at(-0.6, 0.001));
        graph.add(cube(0.2), at(0.4, 0.0));
        assert!(!graph.closed());
        // A stone on the right pier, and a lintel on the left pier whose end stops 3 mm short of
        // it...
        graph.add(cube(0.1), at(0.4, 0.1));
        graph.add(cube(0.897), at(-0.5, 0.1));
        assert!(!graph.closed(), "3 mm is not a contact");
        // ...a stone on the lintel only...
        graph.add(cube(0.1), at(0.2, 0.2));
        assert!(!graph.closed());
        // ...until a 2 mm stone fills the gap, 0.5 mm from each side.
        graph.add(cube(0.002), at(0.3975, 0.1));
        assert!(graph.closed());
    }

    #[test]
    fn an_arch_with_a_draw_budget_is_planned_until_the_budget_runs_out() {
        // With a 6 cm crown the small round arch does not close (there is no room for a course
        // over the piers' second one): with a budget, a run of failed draws
        // does not stop it, the budget does, after exactly that many draws.
        let structure = small_arch_structure(ArchProfile::Round, 0.06, false);
        let stock = small_arch_stock();
        let mut cfg = config(2, DrawMode::WithReplacement);
        cfg.max_consecutive_failures = 1;
        cfg.max_draws = Some(30);
        let layout = plan(&structure, &stock, &cfg, None, &mut NoObserver).expect("plan");
        assert_eq!(layout.summary.stop, StopReason::DrawBudget);
        assert_eq!(layout.summary.n_drawn, 30);
        assert_eq!(layout.summary.closed, Some(false));
        // Without a budget the same arch stops at its first failed draw.
        cfg.max_draws = None;
        let layout = plan(&structure, &stock, &cfg, None, &mut NoObserver).expect("plan");
        assert_eq!(layout.summary.stop, StopReason::ConsecutiveFailures);
        assert!(layout.summary.n_drawn < 30);
    }

    /// Whether the placed stones join the two bases through contacts within `tolerance`, by
    /// brute force over every pair (a breadth-first search, independent of the union-find).
    fn joined_by_brute_force(structure: &Structure, stock: &[Stone], layout: &Layout) -> bool {
        let Completion::ArchClosure { left, right } = &structure.completion else {
            panic!("not an arch")
        };
        let tolerance = DEFAULT_CONTACT_TOLERANCE;
        let solids: Vec<Solid> =
            layout.placed.iter().map(|r| Solid::new(&stock[r.stone.0 as usize].mesh)).collect();
        let poses: Vec<Isometry3<f64>> = layout.placed.iter().map(|r| r.pose).collect();
        let touches = |n: usize, base: &Aabb| {
            exact::gap_to_box_within(&solids[n], &poses[n], base, tolerance).is_some()
        };
        let mut reached: Vec<bool> = (0..solids.len()).map(|n| touches(n, left)).collect();
        let mut frontier: Vec<usize> = (0..solids.len()).filter(|&n| reached[n]).collect();
        while let Some(n) = frontier.pop() {
            for m in 0..solids.len() {
                if !reached[m]
                    && exact::gap_within(&solids[n], &poses[n], &solids[m], &poses[m], tolerance)
                        .is_some()
                {
                    reached[m] = true;
                    frontier.push(m);
                }
            }
        }
        (0..solids.len()).any(|n| reached[n] && touches(n, right))
    }

    #[test]
    fn small_round_arch_closes_through_real_contacts() {
        // A 12 cm span under a 10 cm crown, with 7–15 cm stones on a 1 cm lattice.
        let structure = small_arch_structure(ArchProfile::Round, 0.1, false);
        let stock = small_arch_stock();
        for seed in 1..=5 {
            let layout = small_arch(ArchProfile::Round, 0.1, seed);
            assert_eq!(layout.summary.closed, Some(true), "seed {seed}: {:?}", layout.summary);
            assert_eq!(layout.summary.stop, StopReason::Complete);
            assert_exactly_clear(&structure, &stock, &layout);
            assert!(joined_by_brute_force(&structure, &stock, &layout), "seed {seed}");
            // Closed at the last stone, not before.
            let mut before = layout.clone();
            before.placed.pop();
            assert!(!joined_by_brute_force(&structure, &stock, &before), "seed {seed}");
        }
    }

    #[test]
    fn small_triangle_arches_place_exactly_clear_stones() {
        // These toy triangular arches stop open, and are not asked to close here: planned without
        // physics, nothing holds a stone that leans out over the slanted opening but ST, and the
        // toy stones' tops are pyramids, so a stone laid across two pier tops rests on two points
        // and ST refuses it (6–7 stones placed of 60 draws, 13–40 of them not stable). Small
        // triangular arches close in `tests/small_arches.rs`, with the local physical check on
        // their centering as the shipped arch configs plan; the round one closes here.
        for angle in [50.0, 60.0, 70.0] {
            let profile = ArchProfile::Triangle { base_angle_deg: angle };
            let layout = small_arch(profile, 0.1, 2);
            assert!(layout.summary.n_placed >= 5, "{profile:?}: {:?}", layout.summary);
            let structure = small_arch_structure(profile, 0.1, false);
            let stock = small_arch_stock();
            assert_exactly_clear(&structure, &stock, &layout);
            assert_eq!(
                layout.summary.closed,
                Some(joined_by_brute_force(&structure, &stock, &layout)),
                "{profile:?}"
            );
        }
    }
}

#[cfg(test)]
mod resume_determinism_tests {
    use super::*;
    use crate::observer::NoObserver;
    use crate::structure::{ArchProfile, WallParams, wall};
    use crate::testutil::{lumpy_stone, plan_config, small_arch_stock, small_arch_structure};

    /// An owned copy of one checkpoint.
    #[derive(Clone, Debug)]
    struct Saved {
        placed: Vec<PlacedRecord>,
        rejected: Vec<RejectedStep>,
        step_seconds: Vec<f64>,
        summary: PlanSummary,
    }

    impl Saved {
        fn progress(&self) -> Progress<'_> {
            Progress {
                placed: &self.placed,
                rejected: &self.rejected,
                step_seconds: &self.step_seconds,
                stages: &self.summary.stages,
                segment_steps: &[],
            }
        }
    }

    /// Keeps every checkpoint; asks to stop once `stop_after` checkpoints were made (with
    /// `declines`, once `stop_after` draws were made, and wants no checkpoint after a placement).
    #[derive(Default)]
    struct Recorder {
        saved: Vec<Saved>,
        stop_after: Option<usize>,
        polls: usize,
        steps: Vec<StepEvent>,
        declines: bool,
    }

    impl PlanObserver for Recorder {
        fn wants_checkpoint(&mut self) -> bool {
            !self.declines
        }
        fn on_step(&mut self, event: &StepEvent) {
            self.steps.push(event.clone());
        }
        fn on_checkpoint(&mut self, progress: &Progress<'_>, summary: &PlanSummary) {
            self.saved.push(Saved {
                placed: progress.placed.to_vec(),
                rejected: progress.rejected.to_vec(),
                step_seconds: progress.step_seconds.to_vec(),
                summary: summary.clone(),
            });
        }
        fn should_stop(&mut self) -> bool {
            self.polls += 1;
            let made = if self.declines { self.steps.len() } else { self.saved.len() };
            self.stop_after.is_some_and(|k| made >= k)
        }
    }

    fn stones(n: usize) -> Vec<Stone> {
        (0..n)
            .map(|idx| {
                let f = idx as f64;
                lumpy_stone(
                    idx as u32,
                    [0.06 + 0.01 * (f % 4.0), 0.04 + 0.01 * (f % 3.0), 0.03 + 0.005 * (f % 2.0)],
                )
            })
            .collect()
    }

    fn layered_wall() -> Structure {
        wall(&WallParams { length: 0.24, width: 0.12, height: 0.1, layer_height: Some(0.05) }, 0.01)
            .expect("wall")
    }

    #[test]
    fn a_resumed_wall_ends_as_the_uninterrupted_one_from_every_checkpoint() {
        let structure = layered_wall();
        let stock = stones(12);
        let config = plan_config(3, DrawMode::WithoutReplacement, 5);
        let mut whole = Recorder::default();
        let full = plan(&structure, &stock, &config, None, &mut whole).expect("plan");
        // One checkpoint per placement, each holding exactly the steps so far.
        assert!(full.placed.len() >= 4, "{:?}", full.summary);
        assert_eq!(whole.saved.len(), full.placed.len());
        for (n, saved) in whole.saved.iter().enumerate() {
            assert_eq!(saved.placed, full.placed[..=n]);
            let steps = full.placed[n].step + 1;
            assert_eq!(saved.step_seconds.len(), steps);
            assert_eq!(saved.placed.len() + saved.rejected.len(), steps);
            assert_eq!(saved.summary.stop, StopReason::Interrupted);
            assert_eq!(saved.summary.n_drawn, steps);
        }
        // Layers were raised: the replay must cross the layer boundary where the run did.
        assert!(full.placed.iter().any(|r| r.layer > 0), "one layer only");
        let want = timeless(full.clone());
        for saved in &whole.saved {
            let mut observer = Recorder::default();
            let resumed =
                resume(&structure, &stock, &config, None, &mut observer, &saved.progress())
                    .expect("resume");
            assert_eq!(timeless(resumed.clone()), want, "from step {}", saved.step_seconds.len());
            // The replayed steps keep their recorded seconds; the observer saw every step once.
            assert_eq!(
                resumed.summary.step_seconds[..saved.step_seconds.len()],
                saved.step_seconds
            );
            let seen: Vec<usize> = observer.steps.iter().map(|e| e.step).collect();
            assert_eq!(seen, (0..full.summary.n_drawn).collect::<Vec<_>>());
            // No checkpoint for the replayed placements, one for each new one.
            assert_eq!(observer.saved.len(), full.placed.len() - saved.placed.len());
        }
        // An observer that wants no checkpoint after a placement gets the same wall and none;
        // stopped after 3 draws, it gets the interrupted run's checkpoint, all 3 steps in it.
        let mut declines = Recorder { declines: true, ..Recorder::default() };
        let same = plan(&structure, &stock, &config, None, &mut declines).expect("plan");
        assert_eq!(timeless(same), want);
        assert!(declines.saved.is_empty());
        let mut cut = Recorder { declines: true, stop_after: Some(3), ..Recorder::default() };
        let stopped = plan(&structure, &stock, &config, None, &mut cut).expect("plan");
        assert_eq!(stopped.summary.stop, StopReason::Interrupted);
        assert_eq!(cut.saved.len(), 1);
        assert_eq!(cut.saved[0].step_seconds.len(), 3);
        assert_eq!(cut.saved[0].placed, full.placed[..stopped.placed.len()]);
    }

    #[test]
    fn an_interrupted_run_stops_at_once_and_resumes_to_the_same_layout_at_any_thread_count() {
        let structure = layered_wall();
        let stock = stones(12);
        let config = plan_config(5, DrawMode::WithReplacement, 5);
        let in_pool = |threads: usize, f: &(dyn Fn() -> Layout + Sync)| {
            rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("pool").install(f)
        };
        let full =
            in_pool(1, &|| plan(&structure, &stock, &config, None, &mut NoObserver).expect("plan"));
        assert!(full.placed.len() >= 3);
        for (stop_after, threads) in [(1, 2), (2, 1), (full.placed.len() - 1, 2)] {
            let mut first = Recorder { stop_after: Some(stop_after), ..Recorder::default() };
            let cut = plan(&structure, &stock, &config, None, &mut first).expect("plan");
            assert_eq!(cut.summary.stop, StopReason::Interrupted);
            assert_eq!(cut.placed, full.placed[..stop_after]);
            // Stopped before the next draw: the last placement was the last step, and the
            // final checkpoint repeats it with the same steps.
            assert_eq!(cut.summary.n_drawn, full.placed[stop_after - 1].step + 1);
            let last = first.saved.last().expect("checkpoint").clone();
            assert_eq!(first.saved.len(), stop_after + 1);
            assert_eq!(last.placed, cut.placed);
            let resumed = in_pool(threads, &|| {
                resume(&structure, &stock, &config, None, &mut NoObserver, &last.progress())
                    .expect("resume")
            });
            assert_eq!(timeless(resumed), timeless(full.clone()), "stopped after {stop_after}");
        }
    }

    #[test]
    fn a_resumed_arch_closes_as_the_uninterrupted_one() {
        let structure = small_arch_structure(ArchProfile::Round, 0.1, false);
        let stock = small_arch_stock();
        let mut config = plan_config(1, DrawMode::WithReplacement, 5);
        config.max_draws = Some(60);
        let mut whole = Recorder::default();
        let full = plan(&structure, &stock, &config, None, &mut whole).expect("plan");
        assert_eq!(full.summary.closed, Some(true));
        // From the checkpoint before the closing stone, and from the closing one itself.
        for saved in &whole.saved[whole.saved.len() - 2..] {
            let resumed =
                resume(&structure, &stock, &config, None, &mut NoObserver, &saved.progress())
                    .expect("resume");
            assert_eq!(timeless(resumed), timeless(full.clone()));
        }
    }

    #[test]
    fn a_resume_with_other_inputs_is_refused() {
        let structure = layered_wall();
        let stock = stones(12);
        let config = plan_config(3, DrawMode::WithoutReplacement, 5);
        let mut whole = Recorder::default();
        plan(&structure, &stock, &config, None, &mut whole).expect("plan");
        let saved = whole.saved.last().expect("checkpoint").clone();
        // Another seed draws other stones: the first replayed placement names the wrong one.
        let other_seed =
            (4..40).map(|seed| plan_config(seed, DrawMode::WithoutReplacement, 5)).find(|other| {
                resume(&structure, &stock, other, None, &mut NoObserver, &saved.progress()).is_ok()
            });
        assert!(other_seed.is_none(), "a resume with another seed was accepted");
        let err = resume(
            &structure,
            &stock,
            &plan_config(4, DrawMode::WithoutReplacement, 5),
            None,
            &mut NoObserver,
            &saved.progress(),
        )
        .expect_err("another seed");
        assert!(matches!(err, PlanError::ResumeMismatch { .. }), "{err}");
        // Steps that do not add up.
        let mut broken = saved.clone();
        broken.step_seconds.push(0.0);
        let err = resume(&structure, &stock, &config, None, &mut NoObserver, &broken.progress())
            .expect_err("a missing step");
        assert!(err.to_string().contains("are not the"), "{err}");
        // A stone budget that ends the run before the recorded steps do.
        let mut budget = config.clone();
        budget.max_stones = Some(1);
        let err = resume(&structure, &stock, &budget, None, &mut NoObserver, &saved.progress())
            .expect_err("a smaller budget");
        assert!(err.to_string().contains("before the recorded steps end"), "{err}");
    }
}

#[cfg(test)]
mod attempt_tests {
    use std::sync::Mutex;

    use super::*;
    use crate::observer::NoObserver;
    use crate::settle::{Ground, LocalVerdict, SettleError};
    use crate::structure::{WallParams, wall};
    use crate::testutil::{lumpy_stone, plan_config};

    /// A stand-in engine that rejects the given poses (every pose with `None`), leaves every
    /// other stone at rest where placed, and records every pose it judged.
    struct Picky {
        reject: Option<Vec<Isometry3<f64>>>,
        judged: Mutex<Vec<Isometry3<f64>>>,
    }

    impl Settler for Picky {
        fn settle_one(
            &self,
            _ground: &Ground,
            _fixed: &[PlacedStone<'_>],
            new: PlacedStone<'_>,
        ) -> Result<LocalVerdict, SettleError> {
            self.judged.lock().expect("lock").push(new.pose);
            Ok(LocalVerdict {
                stable: self.reject.as_ref().is_some_and(|poses| !poses.contains(&new.pose)),
                settled_pose: new.pose,
                final_speed: 0.0,
                rotation_deg: 0.0,
                displacement: 0.0,
                simulated_s: 1.0,
            })
        }
    }

    /// Plans one stone in a pool of `threads`; returns the layout and the poses judged, sorted
    /// in the order they were first judged.
    fn one_stone_plan(
        attempts: usize,
        reject: Option<Vec<Isometry3<f64>>>,
        threads: usize,
    ) -> (Layout, Vec<Isometry3<f64>>) {
        let structure =
            wall(&WallParams { length: 0.24, width: 0.12, height: 0.1, layer_height: None }, 0.01)
                .expect("wall");
        let stock = vec![lumpy_stone(0, [0.07, 0.05, 0.03])];
        let mut config = plan_config(1, DrawMode::WithoutReplacement, 1);
        config.placement_attempts = attempts;
        let settler = Picky { reject, judged: Mutex::new(Vec::new()) };
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("pool");
        let layout = pool.install(|| {
            plan(&structure, &stock, &config, Some(&settler), &mut NoObserver).expect("plan")
        });
        (layout, settler.judged.into_inner().expect("lock"))
    }

    #[test]
    fn a_rejected_optimum_gives_way_to_the_best_of_another_pose() {
        // Every attempt rejected, one by one (one thread): the placements in rank order, one
        // physics failure for the draw, not three.
        let (layout, ranked) = one_stone_plan(3, None, 1);
        assert_eq!(
            (layout.placed.len(), ranked.len(), layout.summary.n_physics_rejected),
            (0, 3, 1)
        );
        // Judged in parallel, the same three (the speculative batch may judge them in any order).
        let (layout, mut judged) = one_stone_plan(3, None, 4);
        assert_eq!((layout.placed.len(), layout.summary.n_physics_rejected), (0, 1));
        judged.sort_by_key(|pose| ranked.iter().position(|r| r == pose));
        assert_eq!(judged, ranked);
        // One attempt: the paper's rule, the draw fails after the optimum alone.
        let optimum = ranked[0];
        for threads in [1, 4] {
            let (layout, judged) = one_stone_plan(1, Some(vec![optimum]), threads);
            assert_eq!((layout.placed.len(), judged), (0, vec![optimum]));
            assert_eq!(layout.summary.n_physics_rejected, 1);
        }
        // Three attempts, the optimum rejected: the second placement in rank order is placed,
        // in another pose than the optimum and no worse than it, whatever the thread count.
        let (best, _) = one_stone_plan(1, Some(Vec::new()), 1);
        let best = &best.placed[0].placement;
        assert_eq!(best.pose, optimum);
        for threads in [1, 2, 4] {
            let (layout, judged) = one_stone_plan(3, Some(vec![optimum]), threads);
            assert_eq!(layout.placed.len(), 1);
            let placed = &layout.placed[0].placement;
            // Judged beside others, the optimum need not be the first to reach the engine.
            assert!(judged.contains(&optimum));
            assert_eq!(placed.pose, ranked[1]);
            assert_ne!(placed.pose_index, best.pose_index);
            assert!(placed.objective >= best.objective);
            // One by one, nothing past the placed one is judged.
            if threads == 1 {
                assert_eq!(judged, ranked[..2].to_vec());
            }
        }
    }

    /// A stand-in engine whose check of `slow` waits (up to 5 s) until another pose has been
    /// judged; every stone stays at rest where placed.
    struct Patient {
        slow: Isometry3<f64>,
        judged: Mutex<Vec<Isometry3<f64>>>,
        another: std::sync::Condvar,
    }

    impl Settler for Patient {
        fn settle_one(
            &self,
            _ground: &Ground,
            _fixed: &[PlacedStone<'_>],
            new: PlacedStone<'_>,
        ) -> Result<LocalVerdict, SettleError> {
            let mut judged = self.judged.lock().expect("lock");
            judged.push(new.pose);
            if new.pose == self.slow {
                let wait = std::time::Duration::from_secs(5);
                judged = self
                    .another
                    .wait_timeout_while(judged, wait, |judged| judged.len() < 2)
                    .expect("lock")
                    .0;
            } else {
                self.another.notify_all();
            }
            drop(judged);
            Ok(crate::testutil::rests_where_placed(&new))
        }
    }

    /// On two threads the optimum's local check runs beside the next placement's search and
    /// check (the engine sees that placement while it still judges the optimum); the optimum
    /// passes, so the layout is the one-thread run's, which judged the optimum alone.
    #[test]
    fn the_next_placement_is_judged_beside_the_first_and_dropped_when_it_passes() {
        let (one, ranked) = one_stone_plan(3, Some(Vec::new()), 1);
        assert_eq!(ranked.len(), 1);
        let optimum = ranked[0];
        let structure =
            wall(&WallParams { length: 0.24, width: 0.12, height: 0.1, layer_height: None }, 0.01)
                .expect("wall");
        let stock = vec![lumpy_stone(0, [0.07, 0.05, 0.03])];
        let mut config = plan_config(1, DrawMode::WithoutReplacement, 1);
        config.placement_attempts = 3;
        let settler = Patient {
            slow: optimum,
            judged: Mutex::new(Vec::new()),
            another: std::sync::Condvar::new(),
        };
        let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().expect("pool");
        let layout = pool.install(|| {
            plan(&structure, &stock, &config, Some(&settler), &mut NoObserver).expect("plan")
        });
        let judged = settler.judged.into_inner().expect("lock");
        assert_eq!(layout.placed, one.placed);
        // The optimum, and the next placement while the optimum's check waits for it (without
        // the judging beside it the wait would time out with the optimum alone judged).
        assert_eq!(judged.len(), 2, "{judged:?}");
        assert!(judged.contains(&optimum) && judged.iter().any(|pose| *pose != optimum));
    }
}

#[cfg(test)]
mod failure_tests {
    use super::*;
    use crate::settle::{Ground, LocalVerdict, SettleError};
    use crate::structure::{WallParams, wall};
    use crate::testutil::{lumpy_stone, plan_config};

    /// How [`Faulty`] fails on its stone.
    #[derive(Clone, Copy, PartialEq)]
    enum Fault {
        Panic,
        Error,
    }

    /// A stand-in engine that fails on one stone (panics or returns an error) and leaves every
    /// other stone at rest where placed.
    struct Faulty {
        stone: StoneId,
        fault: Fault,
    }

    impl Settler for Faulty {
        fn settle_one(
            &self,
            _ground: &Ground,
            _fixed: &[PlacedStone<'_>],
            new: PlacedStone<'_>,
        ) -> Result<LocalVerdict, SettleError> {
            if new.stone.id == self.stone {
                match self.fault {
                    Fault::Panic => panic!("index out of bounds: the len is 0 but the index is 0"),
                    Fault::Error => {
                        return Err(SettleError::Collider {
                            stone: new.stone.id,
                            reason: "no hull".into(),
                        });
                    }
                }
            }
            Ok(crate::testutil::rests_where_placed(&new))
        }
    }

    /// Collects the warnings and the steps' outcomes.
    #[derive(Default)]
    struct Log {
        warnings: Vec<String>,
        rejected: Vec<(StoneId, Option<RejectReason>)>,
    }

    impl PlanObserver for Log {
        fn on_step(&mut self, event: &StepEvent) {
            self.rejected.push((event.stone, event.rejected));
        }
        fn on_message(&mut self, level: LogLevel, text: &str) {
            if level == LogLevel::Warning {
                self.warnings.push(text.to_string());
            }
        }
    }

    fn small_wall() -> Structure {
        wall(&WallParams { length: 0.24, width: 0.12, height: 0.1, layer_height: None }, 0.01)
            .expect("wall")
    }

    fn stock() -> Vec<Stone> {
        (0..8)
            .map(|k| {
                let f = f64::from(k);
                lumpy_stone(k, [0.06 + 0.01 * (f % 3.0), 0.045, 0.03 + 0.005 * (f % 2.0)])
            })
            .collect()
    }

    #[test]
    fn a_stone_whose_check_fails_is_set_aside_and_the_run_goes_on() {
        let structure = small_wall();
        let stock = stock();
        let config = plan_config(4, DrawMode::WithReplacement, 6);
        for fault in [Fault::Panic, Fault::Error] {
            let settler = Faulty { stone: StoneId(2), fault };
            let mut log = Log::default();
            let layout =
                plan(&structure, &stock, &config, Some(&settler), &mut log).expect("the run");
            let s = &layout.summary;
            assert!(s.n_placed >= 3, "{s:?}");
            // With replacement every stone is drawn again and again, but the faulty one only
            // once: it is set aside after its check fails.
            let draws_of_2: Vec<_> =
                log.rejected.iter().filter(|(stone, _)| *stone == StoneId(2)).collect();
            assert_eq!(draws_of_2, [&(StoneId(2), Some(RejectReason::CheckFailed))]);
            assert_eq!(s.n_check_failed, 1);
            assert!(layout.placed.iter().all(|r| r.stone != StoneId(2)));
            assert_eq!(log.warnings.len(), 1, "{:?}", log.warnings);
            let expected = match fault {
                Fault::Panic => "its check panicked: index out of bounds",
                Fault::Error => "cannot build a collider: no hull",
            };
            assert!(
                log.warnings[0].starts_with("stone test_2 (test) is set aside: "),
                "{}",
                log.warnings[0]
            );
            assert!(log.warnings[0].contains(expected), "{}", log.warnings[0]);
        }
    }

    #[test]
    fn a_stone_whose_search_would_not_fit_in_memory_is_set_aside() {
        let structure = small_wall();
        // A 0.195 × 0.095 × 0.075 m box's kernel at 1 cm is 20 × 10 × 8 voxels, 22 × 12 × 10
        // padded, 34 320 bytes at 13 bytes a voxel: 70 000 poses of it come to 2.40 GB, over
        // 2 GiB (2.15 GB).
        let stone = crate::testutil::stone(
            0,
            crate::mesh::fixtures::box_mesh([0.0; 3], [0.195, 0.095, 0.075]),
        );
        let mut config = plan_config(1, DrawMode::WithoutReplacement, 3);
        config.placement.rotations = vec![nalgebra::UnitQuaternion::identity(); 70_000];
        let bytes = placement_memory(&structure.space, &stone, &config.placement);
        assert_eq!(bytes, 70_000 * 22 * 12 * 10 * 13);
        let mut log = Log::default();
        let layout = plan(&structure, std::slice::from_ref(&stone), &config, None, &mut log)
            .expect("the run");
        assert_eq!(layout.summary.n_placed, 0);
        assert_eq!(layout.summary.n_check_failed, 1);
        assert_eq!(layout.summary.stop, StopReason::StockExhausted);
        assert_eq!(log.warnings.len(), 1, "{:?}", log.warnings);
        assert!(
            log.warnings[0].contains("its placement search would need about 2.")
                && log.warnings[0].contains("more than the bound of 2 GiB"),
            "{}",
            log.warnings[0]
        );
    }
}

#[cfg(test)]
mod stage_tests {
    use std::sync::Mutex;

    use super::*;
    use crate::observer::NoObserver;
    use crate::settle::{Ground, LocalVerdict, SettleError};
    use crate::structure::{WallParams, wall};
    use crate::testutil::{
        lumpy_stone, plan_config, rests_where_placed, small_arch_stock, small_arch_structure,
    };

    /// The layered wall of these tests (0.24 × 0.12 × 0.12 m, layers of 4 cm) and its 14
    /// lumpy stones.
    fn layered_wall_and_stock() -> (Structure, Vec<Stone>) {
        let structure = wall(
            &WallParams { length: 0.24, width: 0.12, height: 0.12, layer_height: Some(0.04) },
            0.01,
        )
        .expect("wall");
        let stock =
            (0..14).map(|k| lumpy_stone(k, [0.07 + 0.002 * k as f64, 0.05, 0.03])).collect();
        (structure, stock)
    }

    /// A stand-in engine: every stone rests where placed; a whole structure "stands" iff it has
    /// at most `standing` stones, its max displacement is its stone count in millimetres, every
    /// stone drifts `drift` along x in each check, and the size of every structure it judged
    /// goes to `judged`.
    fn counting(
        standing: usize,
        drift: f64,
        judged: &Mutex<Vec<usize>>,
    ) -> StandIn<impl Fn(&Ground, &[PlacedStone<'_>]) -> FreeVerdict + Sync + '_> {
        StandIn(move |_: &Ground, stones: &[PlacedStone<'_>]| {
            judged.lock().expect("lock").push(stones.len());
            FreeVerdict {
                stands: stones.len() <= standing,
                max_displacement: stones.len() as f64 * 1e-3,
                max_speed: 0.0,
                worst: stones.len().checked_sub(1),
                settled: stones
                    .iter()
                    .map(|s| Isometry3::translation(drift, 0.0, 0.0) * s.pose)
                    .collect(),
            }
        })
    }

    fn layered_plan(stage_checks: bool, standing: usize) -> (Layout, Vec<usize>) {
        let (structure, stock) = layered_wall_and_stock();
        let mut config = plan_config(2, DrawMode::WithoutReplacement, 4);
        config.layer_patience = 2;
        config.stage_checks = stage_checks;
        let judged = Mutex::new(Vec::new());
        let layout = plan(
            &structure,
            &stock,
            &config,
            Some(&counting(standing, 0.0, &judged)),
            &mut NoObserver,
        )
        .expect("plan");
        (layout, judged.into_inner().expect("lock"))
    }

    /// A stand-in engine: every stone rests where placed, and the function gives every global
    /// check's verdict.
    struct StandIn<F>(F);

    impl<F: Fn(&Ground, &[PlacedStone<'_>]) -> FreeVerdict + Sync> Settler for StandIn<F> {
        fn settle_one(
            &self,
            _ground: &Ground,
            _fixed: &[PlacedStone<'_>],
            new: PlacedStone<'_>,
        ) -> Result<LocalVerdict, SettleError> {
            Ok(rests_where_placed(&new))
        }

        fn stands_free(
            &self,
            ground: &Ground,
            stones: &[PlacedStone<'_>],
        ) -> Result<Option<FreeVerdict>, SettleError> {
            Ok(Some((self.0)(ground, stones)))
        }
    }

    /// A stand-in engine under which every structure stands where placed, recording the size of
    /// each structure it judged whole and whether its ground had the formwork held (`None`: no
    /// formwork) in `judged`.
    fn formwork_seen(
        judged: &Mutex<Vec<(usize, Option<bool>)>>,
    ) -> StandIn<impl Fn(&Ground, &[PlacedStone<'_>]) -> FreeVerdict + Sync + '_> {
        StandIn(move |ground: &Ground, stones: &[PlacedStone<'_>]| {
            let held = ground.formwork.as_ref().map(|formwork| formwork.held);
            judged.lock().expect("lock").push((stones.len(), held));
            FreeVerdict {
                stands: true,
                max_displacement: 0.0,
                max_speed: 0.0,
                worst: None,
                settled: stones.iter().map(|s| s.pose).collect(),
            }
        })
    }

    #[test]
    fn an_open_arch_is_judged_on_its_centering_and_a_wall_without_its_formwork() {
        // The small round arch resting on its formwork, in the assembly mode, with a stand-in
        // engine: it does not close (the stand-in's stones rest at their exact poses, so ST
        // fails after a few), and every global check, of each placement and of the stage that
        // ends the run, keeps the centering (its closure is struck: tests/small_arches.rs, with
        // rapier).
        let mut structure = small_arch_structure(crate::structure::ArchProfile::Round, 0.1, true);
        structure.set_formwork(true).expect("an arch has a formwork");
        let stock = small_arch_stock();
        let mut config = plan_config(1, DrawMode::WithReplacement, 20);
        config.max_draws = Some(40);
        config.stability = StabilityMode::Assembly;
        config.equilibrium_gate = false;
        config.stage_checks = true;
        let judged = Mutex::new(Vec::new());
        // On one thread: with more, draws judged ahead of their turn add checks to `judged`.
        let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().expect("pool");
        let layout = one
            .install(|| {
                plan(&structure, &stock, &config, Some(&formwork_seen(&judged)), &mut NoObserver)
            })
            .expect("plan");
        assert_eq!(layout.summary.closed, Some(false));
        let n = layout.placed.len();
        assert!(n > 1, "{n}");
        let judged = judged.into_inner().expect("lock");
        // One check per placement (each stands), the stage's reusing the last.
        let expected: Vec<(usize, Option<bool>)> = (1..=n).map(|k| (k, Some(true))).collect();
        assert_eq!(judged, expected);
        assert_eq!(layout.summary.stages.len(), 1);
        // A wall's formwork is struck in every check, held only while an arch is open.
        let (mut wall, wall_stock) = layered_wall_and_stock();
        wall.set_formwork(true).expect("a wall has a formwork");
        let judged = Mutex::new(Vec::new());
        plan(&wall, &wall_stock, &config, Some(&formwork_seen(&judged)), &mut NoObserver)
            .expect("plan");
        let judged = judged.into_inner().expect("lock");
        assert!(!judged.is_empty());
        assert!(judged.iter().all(|&(_, held)| held == Some(false)), "{judged:?}");
    }

    #[test]
    fn each_layers_end_is_judged_with_every_stone_so_far() {
        let (layout, judged) = layered_plan(true, 3);
        let stages = &layout.summary.stages;
        // By hand from the placements' layers: a stage ends each layer that holds stones (the
        // stones placed before the next layer's first), and the last one ends the run.
        let mut expected = Vec::new();
        for (n, record) in layout.placed.iter().enumerate() {
            if layout.placed.get(n + 1).is_none_or(|next| next.layer != record.layer) {
                expected.push(n + 1);
            }
        }
        assert!(expected.len() >= 2, "a plan of one layer tests nothing: {:?}", layout.summary);
        let got: Vec<usize> = stages.iter().map(|stage| stage.n_placed).collect();
        assert_eq!(got, expected);
        // Each stage judged once, on exactly its stones, with the engine's verdict.
        assert_eq!(judged, expected);
        for stage in stages {
            assert_eq!(stage.stands, stage.n_placed <= 3);
            assert_eq!(stage.max_displacement, stage.n_placed as f64 * 1e-3);
            assert_eq!(stage.layer, layout.placed[stage.n_placed - 1].layer);
        }
        // Report only: the stages do not change the plan.
        let (unchecked, judged) = layered_plan(false, 3);
        assert!(judged.is_empty() && unchecked.summary.stages.is_empty());
        assert_eq!(unchecked.placed, layout.placed);
    }

    /// Keeps every audited placement.
    #[derive(Default)]
    struct Audits(Vec<AuditRecord>);

    impl PlanObserver for Audits {
        fn on_audit(&mut self, record: &AuditRecord) {
            self.0.push(record.clone());
        }
    }

    /// An audit judges every placement that stands on fixed supports by every test and changes
    /// nothing. The stand-in engine lets a structure of up to 4 stones stand, so every audited
    /// verdict is known by hand: the global check's is `stones <= 4`, the release's is "stands"
    /// (the engine's local check keeps every stone where it is).
    #[test]
    fn an_audit_judges_every_placement_by_every_test_and_changes_nothing() {
        let (structure, stock) = layered_wall_and_stock();
        let mut config = plan_config(2, DrawMode::WithoutReplacement, 14);
        config.layer_patience = 2;
        config.stability = StabilityMode::Assembly;
        let judged = Mutex::new(Vec::new());
        let settler = counting(4, 0.0, &judged);
        let plain =
            plan(&structure, &stock, &config, Some(&settler), &mut NoObserver).expect("plan");
        config.audit = true;
        let mut audits = Audits::default();
        let audited = plan(&structure, &stock, &config, Some(&settler), &mut audits).expect("plan");
        assert_eq!(timeless(audited.clone()), timeless(plain.clone()));
        // The engine's limit binds: no fifth stone can be placed.
        assert_eq!(plain.placed.len(), 4, "{:?}", plain.summary);

        let records = &audits.0;
        for r in records {
            let before = plain.placed.iter().filter(|p| p.step < r.step).count();
            assert_eq!(r.n_stones, before + 1, "{r:?}");
            assert_eq!(r.global_stands, r.n_stones <= 4, "{r:?}");
            assert!(r.release_stands);
            assert_eq!(r.max_displacement, r.n_stones as f64 * 1e-3);
            let passes = r.equilibrium_stands && r.release_stands && r.global_stands;
            assert_eq!(r.accepted, passes, "{r:?}");
        }
        // The placed stones are the accepted placements, at their steps and poses.
        let accepted: Vec<_> =
            records.iter().filter(|r| r.accepted).map(|r| (r.step, r.stone, r.pose)).collect();
        let placed: Vec<_> = plain.placed.iter().map(|p| (p.step, p.stone, p.pose)).collect();
        assert_eq!(accepted, placed);
        // Each draw the assembly tests rejected has its audited placements, none accepted
        // (the engine's local check passes every stone, so every rejection is theirs); among
        // them placements the equilibrium refused and a fifth stone the global check refused.
        let mut rejected_steps: Vec<usize> = records.iter().map(|r| r.step).collect();
        rejected_steps.dedup();
        rejected_steps.retain(|&step| records.iter().all(|r| r.step != step || !r.accepted));
        assert_eq!(rejected_steps.len(), plain.summary.n_assembly_rejected);
        assert!(plain.summary.n_assembly_rejected > 0);
        assert!(records.iter().any(|r| !r.equilibrium_stands && r.global_stands));
        assert!(records.iter().any(|r| r.n_stones == 5 && r.equilibrium_stands));
        // Within a draw the attempts are judged in order, and at any thread count the same.
        for pair in records.windows(2) {
            if pair[0].step == pair[1].step {
                assert!(pair[0].attempt < pair[1].attempt);
            }
        }
        let pool = rayon::ThreadPoolBuilder::new().num_threads(3).build().expect("pool");
        let mut threaded = Audits::default();
        pool.install(|| plan(&structure, &stock, &config, Some(&settler), &mut threaded))
            .expect("plan");
        assert_eq!(&threaded.0, records);
    }

    /// Without the equilibrium as a gate the rapier checks decide alone. The stand-in engine
    /// passes every stone in them (nothing falls, nothing moves), so the plan is exactly the
    /// paper's method's, while with the gate the equilibrium refuses some of those placements.
    #[test]
    fn without_the_equilibrium_gate_the_rapier_checks_decide() {
        let (structure, stock) = layered_wall_and_stock();
        let mut config = plan_config(2, DrawMode::WithoutReplacement, 14);
        config.layer_patience = 2;
        let judged = Mutex::new(Vec::new());
        let settler = counting(usize::MAX, 0.0, &judged);
        let run = |config: &PlanConfig| {
            plan(&structure, &stock, config, Some(&settler), &mut NoObserver).expect("plan")
        };
        let local = run(&config);
        config.stability = StabilityMode::Assembly;
        let gated = run(&config);
        config.equilibrium_gate = false;
        let ungated = run(&config);
        assert_eq!(ungated.placed, local.placed);
        assert_eq!(ungated.summary.n_assembly_rejected, 0);
        assert!(gated.summary.n_assembly_rejected > 0, "{:?}", gated.summary);
        assert_ne!(gated.placed, local.placed);
        // The finished structure's equilibrium is still reported.
        assert!(ungated.summary.assembly.is_some());
    }

    /// A stand-in engine whose verdict depends on the order of the stones it is given: every
    /// stone rests where placed, and a structure stands iff its first stone's id is at most its
    /// last one's.
    fn order_sensitive() -> StandIn<impl Fn(&Ground, &[PlacedStone<'_>]) -> FreeVerdict + Sync> {
        StandIn(|_: &Ground, stones: &[PlacedStone<'_>]| {
            let (first, last) = (stones[0].stone.id, stones[stones.len() - 1].stone.id);
            FreeVerdict {
                stands: first <= last,
                max_displacement: 0.0,
                max_speed: 0.0,
                worst: None,
                settled: stones.iter().map(|s| s.pose).collect(),
            }
        })
    }

    /// Judged in both orders, a structure of two or more stones never stands with the
    /// order-sensitive engine (one of the two orders puts the larger id first), so only the first
    /// stone is placed; judged in order, every placed stone's id is at least the first one's.
    #[test]
    fn judged_in_both_orders_a_structure_stands_only_if_it_stands_both_ways() {
        let (structure, stock) = layered_wall_and_stock();
        let mut config = plan_config(2, DrawMode::WithoutReplacement, 14);
        config.layer_patience = 2;
        config.stability = StabilityMode::Assembly;
        config.equilibrium_gate = false;
        let settler = order_sensitive();
        let run = |config: &PlanConfig| {
            plan(&structure, &stock, config, Some(&settler), &mut NoObserver).expect("plan")
        };
        let once = run(&config);
        assert!(once.placed.len() > 1, "{:?}", once.summary);
        let first = once.placed[0].stone;
        assert!(once.placed.iter().all(|p| p.stone >= first));
        assert!(once.summary.n_assembly_rejected > 0, "{:?}", once.summary);
        config.global_both_orders = true;
        let both = run(&config);
        assert_eq!(both.placed.len(), 1, "{:?}", both.summary);
        assert_eq!(both.placed[0], once.placed[0]);
    }

    /// The low layered wall of the settling tests, its 10 lumpy stones, and a plan in the
    /// assembly mode with stage checks, the rapier checks deciding.
    fn settling_wall() -> (Structure, Vec<Stone>, PlanConfig) {
        let structure = wall(
            &WallParams { length: 0.24, width: 0.12, height: 0.08, layer_height: Some(0.04) },
            0.01,
        )
        .expect("wall");
        let stock: Vec<Stone> =
            (0..10).map(|k| lumpy_stone(k, [0.07 + 0.002 * k as f64, 0.05, 0.03])).collect();
        let mut config = plan_config(2, DrawMode::WithoutReplacement, 4);
        config.layer_patience = 2;
        config.stability = StabilityMode::Assembly;
        config.stage_checks = true;
        // The equilibrium runs after the global check, so a placement it refuses would add a
        // global check to the counts below; without the gate the stand-in engine decides alone.
        config.equilibrium_gate = false;
        (structure, stock, config)
    }

    /// Asserts that placement `k` of the `n` in `layout` lies `step · (n − k)` along x from where
    /// its own local check left it, and has not moved otherwise: each of the `n − k` placements
    /// from its own on moved every stone by `step`.
    fn assert_drifted_along_x(layout: &Layout, step: f64) {
        let n = layout.placed.len();
        for (k, record) in layout.placed.iter().enumerate() {
            let local = record.physics.expect("a local check").settled_pose;
            let moved = record.pose.translation.vector - local.translation.vector;
            let expected = step * (n - k) as f64;
            assert!(
                (moved.x - expected).abs() < 1e-12 && moved.yz().norm() < 1e-12,
                "{k}: {moved}"
            );
        }
    }

    #[test]
    fn the_blueprint_takes_the_settled_poses_only_where_the_structure_stands_again_from_them() {
        let (structure, stock, config) = settling_wall();
        // In a global check every stone drifts 0.1 mm along x, and a structure stands unless a
        // stone starts where an earlier check left one: each placement stands, and falls when
        // judged again from where it settled.
        let calls = Mutex::new(0);
        let seen: Mutex<Vec<Isometry3<f64>>> = Mutex::new(Vec::new());
        let settler = StandIn(|_: &Ground, stones: &[PlacedStone<'_>]| {
            *calls.lock().expect("lock") += 1;
            let mut seen = seen.lock().expect("lock");
            let stands = stones.iter().all(|s| !seen.contains(&s.pose));
            let settled: Vec<Isometry3<f64>> =
                stones.iter().map(|s| Isometry3::translation(1e-4, 0.0, 0.0) * s.pose).collect();
            seen.extend(settled.iter().copied());
            FreeVerdict { stands, max_displacement: 1e-4, max_speed: 0.0, worst: Some(0), settled }
        });
        let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().expect("pool");
        let layout = pool
            .install(|| plan(&structure, &stock, &config, Some(&settler), &mut NoObserver))
            .expect("plan");
        let n = layout.placed.len();
        assert!(n >= 3, "{:?}", layout.summary);
        // Every re-check fell, so every stone kept the pose of its own local check.
        for record in &layout.placed {
            assert_eq!(record.pose, record.physics.expect("a local check").settled_pose);
        }
        // Four checks per placement: it stands, then falls from its settled poses; it stands
        // again held in its formwork (the blueprint's poses are new to the engine), and falls
        // from where that left it. The first is the blueprint's verdict, so each stage takes it
        // and has no check of its own.
        assert!(!layout.summary.stages.is_empty());
        assert!(layout.summary.stages.iter().all(|stage| stage.stands));
        assert_eq!(*calls.lock().expect("lock"), 4 * n);
    }

    /// A stand-in engine under which every structure stands and every stone moves by
    /// `shift(formwork)` (`formwork`: the ground's, if any), recording the size of each structure
    /// it judged and whether its ground had the formwork held (`None`: no formwork) in `judged`.
    fn shifting<'a>(
        judged: &'a Mutex<Vec<(usize, Option<bool>)>>,
        shift: impl Fn(Option<&Formwork>) -> Isometry3<f64> + Sync + 'a,
    ) -> StandIn<impl Fn(&Ground, &[PlacedStone<'_>]) -> FreeVerdict + Sync + 'a> {
        StandIn(move |ground: &Ground, stones: &[PlacedStone<'_>]| {
            let formwork = ground.formwork.as_ref();
            judged.lock().expect("lock").push((stones.len(), formwork.map(|f| f.held)));
            let shift = shift(formwork);
            let settled: Vec<Isometry3<f64>> = stones.iter().map(|s| shift * s.pose).collect();
            let max_displacement = shift.translation.vector.norm();
            FreeVerdict { stands: true, max_displacement, max_speed: 0.0, worst: None, settled }
        })
    }

    /// [`plan`] on one thread (with more, draws judged ahead of their turn add checks).
    fn plan_on_one_thread(
        structure: &Structure,
        stock: &[Stone],
        config: &PlanConfig,
        settler: &dyn Settler,
    ) -> Layout {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().expect("pool");
        pool.install(|| plan(structure, stock, config, Some(settler), &mut NoObserver))
            .expect("plan")
    }

    /// Where the free structure leaves stones out of place, the blueprint takes the poses it
    /// settles to with the wall's faces held as formwork, once it stands free from those. The
    /// stand-in engine sinks every stone 5 mm into the ground when nothing holds the faces (out
    /// of place: the ground's tolerance is 1 mm) and moves it 0.1 mm along x when the formwork is
    /// held; so placement `k` of `n` ends `0.1 mm · (n − k)` from its local check's pose, and each
    /// placement costs three checks: free, held, and free again from the held poses.
    #[test]
    fn out_of_place_the_blueprint_takes_the_poses_the_structure_settles_to_in_its_formwork() {
        let (structure, stock, config) = settling_wall();
        let judged = Mutex::new(Vec::new());
        let settler = shifting(&judged, |formwork| match formwork {
            Some(formwork) => {
                assert!(formwork.held && formwork.walls.len() == 4 && formwork.solids.is_empty());
                Isometry3::translation(1e-4, 0.0, 0.0)
            }
            None => Isometry3::translation(0.0, 0.0, -5e-3),
        });
        let layout = plan_on_one_thread(&structure, &stock, &config, &settler);
        let n = layout.placed.len();
        assert!(n >= 3, "{:?}", layout.summary);
        assert_drifted_along_x(&layout, 1e-4);
        let judged = judged.lock().expect("lock").clone();
        let expected: Vec<(usize, Option<bool>)> =
            (1..=n).flat_map(|m| [(m, None), (m, Some(true)), (m, None)]).collect();
        assert_eq!(judged, expected);
        assert!(layout.summary.stages.iter().all(|stage| stage.stands));
    }

    /// Held poses that leave the assembly out of rigid-block equilibrium are not taken. The
    /// stand-in engine sinks every stone 5 mm when nothing holds the faces (out of place) and
    /// lifts it 3 mm when the formwork is held: in place (nothing penetrates), but every stone
    /// floats, so no contact holds it up. With the equilibrium gate on, every stone keeps its
    /// local check's pose although the held settles ran.
    #[test]
    fn held_poses_out_of_equilibrium_are_not_taken() {
        let (structure, stock, mut config) = settling_wall();
        config.equilibrium_gate = true;
        let judged = Mutex::new(Vec::new());
        let settler = shifting(&judged, |formwork| {
            Isometry3::translation(0.0, 0.0, if formwork.is_some() { 3e-3 } else { -5e-3 })
        });
        let layout = plan_on_one_thread(&structure, &stock, &config, &settler);
        assert!(layout.placed.len() >= 3, "{:?}", layout.summary);
        for record in &layout.placed {
            assert_eq!(record.pose, record.physics.expect("a local check").settled_pose);
        }
        let judged = judged.lock().expect("lock").clone();
        let held = judged.iter().filter(|(_, held)| *held == Some(true)).count();
        assert_eq!(held, layout.placed.len(), "{judged:?}");
    }

    /// A structure settled against its formwork comes back pressed together, its stones deeper
    /// in each other and the ground than the tolerance: the blueprint takes those poses with
    /// each such stone pushed clear on the real meshes. The stand-in engine sinks every stone
    /// 2 mm when nothing holds the faces and 1.5 mm when the formwork is held (both out of
    /// place: 1 mm is the tolerance), so the held poses are taken only once cleared: the
    /// blueprint then passes the exact check, with stones moved from where their local checks
    /// left them, by less than 2 mm. Without the push it keeps the local checks' poses.
    #[test]
    fn a_structure_pressed_together_in_its_formwork_is_pushed_clear_before_the_blueprint_takes_it()
    {
        let (structure, stock, config) = settling_wall();
        let judged = Mutex::new(Vec::new());
        let settler = shifting(&judged, |formwork| {
            Isometry3::translation(0.0, 0.0, if formwork.is_some() { -1.5e-3 } else { -2e-3 })
        });
        let layout = plan_on_one_thread(&structure, &stock, &config, &settler);
        let n = layout.placed.len();
        assert!(n >= 3, "{:?}", layout.summary);
        assert_within(&structure, &stock, &layout, config.tolerance);
        // The last placement's held poses were taken, cleared: every stone moved from its local
        // check's pose (by the held sink, less the push back up), and by at most 2 mm.
        let mut moved_any = false;
        for record in &layout.placed {
            let local = record.physics.expect("a local check").settled_pose;
            let moved = record.pose.translation.vector - local.translation.vector;
            assert!(moved.norm() < 2e-3, "{moved}");
            moved_any |= moved.norm() > 1e-6;
        }
        assert!(moved_any);
        let judged = judged.lock().expect("lock").clone();
        assert!(judged.iter().any(|(_, held)| *held == Some(true)), "{judged:?}");
    }

    /// One checkpoint, owned: placements, rejections, step seconds, stages.
    type Saved = (Vec<PlacedRecord>, Vec<RejectedStep>, Vec<f64>, Vec<StageReport>);

    /// Keeps every checkpoint.
    #[derive(Default)]
    struct Checkpoints(Vec<Saved>);

    impl PlanObserver for Checkpoints {
        fn on_checkpoint(&mut self, progress: &Progress<'_>, _summary: &PlanSummary) {
            self.0.push((
                progress.placed.to_vec(),
                progress.rejected.to_vec(),
                progress.step_seconds.to_vec(),
                progress.stages.to_vec(),
            ));
        }
    }

    /// With the assembly test every placement's global check settles the structure: the
    /// blueprint holds every stone where the last check left it. The stand-in engine moves every
    /// stone 0.1 mm along x in each check, so placement `k` of `n` ends `0.1 mm · (n − k)` from
    /// where its own local check left it; a resumed run gives the same blueprint and stages.
    #[test]
    fn with_the_assembly_test_the_blueprint_is_the_structure_as_it_settled() {
        let (structure, stock, config) = settling_wall();
        let judged = Mutex::new(Vec::new());
        let settler = counting(usize::MAX, 1e-4, &judged);
        let mut checkpoints = Checkpoints::default();
        // On one thread: with more, draws judged ahead of their turn add checks to `judged`.
        let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().expect("pool");
        let layout = one
            .install(|| plan(&structure, &stock, &config, Some(&settler), &mut checkpoints))
            .expect("plan");
        let n = layout.placed.len();
        assert!(n >= 3, "{:?}", layout.summary);
        assert_drifted_along_x(&layout, 1e-4);
        // Each placement's check moved every stone (0.1 mm), so before the blueprint took those
        // poses the structure was judged again from them (it stands: the stand-in says so for
        // any size); that second check is the blueprint's, and each stage takes it: no check of
        // its own.
        let judged = judged.lock().expect("lock").clone();
        let expected: Vec<usize> = (1..=n).flat_map(|m| [m, m]).collect();
        assert_eq!(judged, expected);
        assert!(!layout.summary.stages.is_empty());

        // Resumed from a checkpoint in the middle, at another thread count: the same layout.
        let (placed, rejected, seconds, stages) = checkpoints.0[n / 2].clone();
        let progress = Progress {
            placed: &placed,
            rejected: &rejected,
            step_seconds: &seconds,
            segment_steps: &[],
            stages: &stages,
        };
        let pool = rayon::ThreadPoolBuilder::new().num_threads(3).build().expect("pool");
        let resumed = pool
            .install(|| {
                resume(&structure, &stock, &config, Some(&settler), &mut NoObserver, &progress)
            })
            .expect("resume");
        assert_eq!(timeless(resumed), timeless(layout));
    }

    /// A stand-in engine: stone `faulty`'s check fails (an error, so it is set aside), the
    /// `restless` stones never come to rest, every other stone rests where placed, and a
    /// structure stands free unless its newest stone's id is a multiple of 3. It counts the
    /// structures it judged free and the local checks of the restless stones.
    #[derive(Default)]
    struct Choosy {
        faulty: Option<StoneId>,
        restless: Vec<StoneId>,
        free_checks: Mutex<usize>,
        restless_checks: Mutex<usize>,
    }

    impl Settler for Choosy {
        fn settle_one(
            &self,
            _ground: &Ground,
            _fixed: &[PlacedStone<'_>],
            new: PlacedStone<'_>,
        ) -> Result<LocalVerdict, SettleError> {
            if self.faulty == Some(new.stone.id) {
                return Err(SettleError::Collider {
                    stone: new.stone.id,
                    reason: "no hull".into(),
                });
            }
            let restless = self.restless.contains(&new.stone.id);
            if restless {
                *self.restless_checks.lock().expect("lock") += 1;
            }
            Ok(LocalVerdict { stable: !restless, ..rests_where_placed(&new) })
        }

        fn stands_free(
            &self,
            _ground: &Ground,
            stones: &[PlacedStone<'_>],
        ) -> Result<Option<FreeVerdict>, SettleError> {
            *self.free_checks.lock().expect("lock") += 1;
            Ok(Some(FreeVerdict {
                stands: stones.last().is_none_or(|s| s.stone.id.0 % 3 != 0),
                max_displacement: 0.0,
                max_speed: 0.0,
                worst: None,
                settled: Vec::new(),
            }))
        }
    }

    /// The step events of a run, without their times, and its warnings.
    #[derive(Default)]
    struct Steps {
        steps: Vec<(usize, StoneId, Option<RejectReason>, usize, usize)>,
        warnings: Vec<String>,
    }

    impl PlanObserver for Steps {
        fn on_step(&mut self, e: &StepEvent) {
            self.steps.push((e.step, e.stone, e.rejected, e.layer, e.n_placed));
        }
        fn on_message(&mut self, level: LogLevel, text: &str) {
            if level == LogLevel::Warning {
                self.warnings.push(text.to_string());
            }
        }
    }

    /// In the assembly mode draws are judged ahead of their turn on every thread: the run is
    /// the one-thread run, draw for draw (rejections, a stone set aside, layers, the stop), and
    /// more structures were judged than the one-thread run judged (the draws judged ahead of an
    /// accepted one), so the draws really were judged ahead.
    #[test]
    fn draws_judged_ahead_give_the_run_judged_one_by_one() {
        let (structure, stock) = layered_wall_and_stock();
        let mut config = plan_config(1, DrawMode::WithReplacement, 6);
        config.layer_patience = 3;
        config.stability = StabilityMode::Assembly;
        config.stage_checks = true;
        config.equilibrium_gate = false;
        let run = |threads: usize| {
            let settler = Choosy { faulty: Some(StoneId(5)), ..Choosy::default() };
            let mut steps = Steps::default();
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("pool");
            let layout = pool
                .install(|| plan(&structure, &stock, &config, Some(&settler), &mut steps))
                .expect("plan");
            (layout, steps, settler.free_checks.into_inner().expect("lock"))
        };
        let (one, one_steps, one_checks) = run(1);
        let s = &one.summary;
        assert!(s.n_placed >= 3, "{s:?}");
        assert_eq!(s.n_check_failed, 1, "{s:?}");
        assert!(s.n_assembly_rejected >= 2 && s.n_drawn > s.n_placed + 3, "{s:?}");
        for threads in [2, 3] {
            let (many, many_steps, many_checks) = run(threads);
            assert_eq!(timeless(many), timeless(one.clone()));
            assert_eq!(many_steps.steps, one_steps.steps);
            assert_eq!(many_steps.warnings, one_steps.warnings);
            assert!(many_checks > one_checks, "{threads} threads: {many_checks} <= {one_checks}");
        }
    }

    /// A stone drawn again before anything changed is rejected as it was, without a new search
    /// or check: the run equals one that judges every draw (an audit keeps no rejections), step
    /// for step, with fewer local checks of the rejected stones.
    #[test]
    fn a_stone_rejected_since_the_last_change_is_rejected_again_unjudged() {
        let (structure, stock) = layered_wall_and_stock();
        let stock = &stock[..6];
        let mut config = plan_config(2, DrawMode::WithReplacement, 12);
        config.layer_patience = 6;
        let run = |audit: bool| {
            let mut config = config.clone();
            config.audit = audit;
            let restless = vec![StoneId(1), StoneId(3), StoneId(4)];
            let settler = Choosy { restless, ..Choosy::default() };
            let mut steps = Steps::default();
            let layout =
                plan(&structure, stock, &config, Some(&settler), &mut steps).expect("plan");
            (layout, steps, settler.restless_checks.into_inner().expect("lock"))
        };
        let (remembered, remembered_steps, few) = run(false);
        let (judged, judged_steps, all) = run(true);
        assert!(remembered.summary.n_physics_rejected > 2, "{:?}", remembered.summary);
        assert_eq!(timeless(remembered), timeless(judged));
        assert_eq!(remembered_steps.steps, judged_steps.steps);
        assert!(0 < few && few < all, "{few} local checks of stones 1, 3 and 4, {all} without");
    }
}
