//! The paper's dome, planned segment by segment (docs/method.md, "The structures of the paper" → Dome):
//! the design loop over the rings and segments of the shell whose geometry (shell coordinates
//! `s`, `w`, `φ`) `structure/dome.rs` defines.
//!
//! # Segments and order
//!
//! The quarter is cut into **rings** of [`DomeParams::segment_height`] along `s` (the last ring
//! ends at the outer apex, `s_max = ρ·e + (R + t)·cot e`), and each ring into azimuthal
//! **segments**: with `r_m` the mid-surface radius at the ring's mid height, the quarter's arc
//! `r_m·π/2` is split into `n = max(1, round(r_m·π/2 / segment_width))` parts of `Δ = 90°/n`
//! (higher rings have fewer segments). The ring's *regular* segments are the `n − 1` full
//! segments `[Δ/2 + mΔ, Δ/2 + (m+1)Δ]`; the two half segments at the ends belong to the
//! **converging segments** centred on the mirror planes φ = 0° and φ = 90°.
//!
//! The paper plans the rings from the ground up, in each ring the regular segments **clockwise
//! seen from above** (from φ = 90° towards φ = 0°, decreasing φ), then the converging segment on
//! φ = 0°, then the one on φ = 90°, each seeing every stone placed before it, real or
//! fictitious: the real stones mirrored across the planes φ = 0° (the x-z plane, `y → −y`) and
//! φ = 90° (the y-z plane, `x → −x`). A converging segment's grid straddles its plane
//! (`[−Δ/2 − ext, Δ/2 + ext]` about it) so the mirrored stones beyond it are part of G and held
//! fixed in the physical check, but its stacking region keeps only the half on the quarter's side
//! (the plane is boundary): real stones never cross the planes, so the quarter stays a quarter
//! and a stone never meets its own mirror image. In a full dome the converging segment is the
//! ring's last, closed between stones on both sides; by symmetry its stones on the far side are
//! the mirror images of those on the near side, which the plane-as-boundary stands in for.
//!
//! # Waves (a deviation from the paper's order)
//!
//! cairn plans segments that cannot interact at the same time. Two segments **interact**
//! (`interacts`) when the azimuth range one's real stones can occupy (its extended region) or
//! its mirror image across either plane comes within a margin of the other's grid range
//! (`5 τ` plus the placement tolerance, at the smallest radius either region reaches), and their
//! `s` ranges within twice the margin. The **schedule** (`schedule`) takes each ring's regular
//! segments in classes of the smallest stride `k ≥ 2` at which segments `k` apart do not
//! interact (the clockwise order's 1st, `(k+1)`-th, …, then its 2nd, `(k+2)`-th, …; with no such
//! `k`, the clockwise order), then the converging segments (φ = 0° first); over that order, rings
//! from the ground up, a segment's wave is one past the latest wave of an earlier segment it
//! interacts with. Geometric disjointness is computed from the regions' azimuth and `s` ranges,
//! not from the grids' bounding boxes: the boxes of two arcs of a 0.4 m thick shell overlap even
//! when the arcs lie 10° apart, so boxes would leave nothing to plan at once.
//!
//! The run plans wave by wave. At the start of each wave every real stone not mirrored yet is
//! mirrored across both planes; each segment of the wave sees the real and fictitious stones of
//! the earlier waves, never those of its wave-mates (they stay out of its reach: a segment's
//! exact region is the quarter shell within its extended azimuth range grown by `2 τ`, so a
//! stone that settles further out of its segment is rejected as settled out of place, and each
//! placed stone is checked to lie within it, `check_in_region`). A segment's sequence
//! number (and so its seed) is its position in the schedule, and the run's record, events and
//! checkpoints follow the schedule: the wave's segments are planned at the same time on up to
//! [`rayon::current_num_threads`] threads while the caller's thread hands each segment's events on
//! in order, or one after the other on one thread or when the run has a stone or draw budget,
//! with the same result. In a wave planned at once a stop request ([`PlanObserver::should_stop`])
//! takes effect at each segment's next draw, so the observer may see a few more draws of the
//! segment it was polled in; the later segments' work is dropped and a resume plans them again.
//!
//! # One segment
//!
//! Each segment is planned with [`crate::plan_among`] in its own small axis-aligned grid: the
//! bounding box of the *extended* segment (the segment grown by [`DomeParams::extension`] along
//! the mid-surface on both sides in width, and along `s` below and above, clipped to the quarter
//! and, for the last planned ring, to its top), on the global voxel lattice (voxel faces on
//! multiples of τ, so x = 0, y = 0 and z = 0 lie on voxel faces and every grid rasterizes a stone
//! alike). G = the ground `z < 0` plus every placed stone, real or fictitious, rasterized at its
//! world pose; B = every voxel above the ground outside the shell or outside the extended segment;
//! U = the voxels the inner surface passes through, above the ground and within the extended
//! segment's `s` and φ range. Stones are drawn with replacement with a seed derived from the
//! run's seed and the segment's sequence number; the placed and fictitious stones whose bounding
//! boxes reach the grid are the fixed neighbours of the local physical check.
use std::f64::consts::FRAC_PI_2;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, OnceLock, mpsc};

use cairn_voxel::{BitGrid, GridSpec, rasterize_surface, rasterize_trimesh};
use nalgebra::Point3;

use super::{
    DrawMode, Layout, PlacedRecord, PlanConfig, PlanSummary, Progress, RejectedStep, Shared,
    StopReason, design_loop, stock_solids,
};
use crate::design_space::DesignSpace;
use crate::error::{Parameter, PlanError};
use crate::exact::Solid;
use crate::mesh::Aabb;
use crate::observer::{LogLevel, PlanObserver, RejectReason, StepEvent};
use crate::placement::KernelCache;
use crate::settle::{PlacedStone, Settler};
use crate::stone::{Stone, StoneId};
use crate::structure::dome::{
    DomeParams, Geometry, MirrorPlane, MirroredStone, QuarterRegion, ShellRegion, SphereCone,
    mirror_stone,
};
use crate::structure::{Completion, Structure};

/// What happened in one segment.
#[derive(Clone, Debug, PartialEq)]
pub struct SegmentReport {
    /// Ring, 0 at the ground.
    pub ring: usize,
    /// Position in the ring's planning order (the schedule's, module documentation).
    pub index: usize,
    /// The wave of the schedule the segment was planned in, 0 first: segments of one wave do
    /// not interact and are planned at the same time.
    pub wave: usize,
    /// `Some(plane)` for a converging segment centred on that plane.
    pub converging: Option<MirrorPlane>,
    /// Azimuth range of the segment itself (without the extension; the quarter's half for a
    /// converging segment), degrees.
    pub azimuth_deg: [f64; 2],
    /// Meridian coordinate range `s` of the segment itself (its ring), metres.
    pub meridian: [f64; 2],
    /// World z range of the segment itself across the shell's thickness, metres.
    pub z_range: [f64; 2],
    /// Dimensions of the segment's grid, voxels.
    pub grid_dims: [usize; 3],
    /// The seed of the segment's stone draws (derived from the run's seed).
    pub seed: u64,
    /// Stones placed in the segment.
    pub n_placed: usize,
    /// Stones drawn for the segment.
    pub n_drawn: usize,
}

/// The result of [`plan_dome`].
#[derive(Clone, Debug)]
pub struct DomeLayout {
    /// Every real placed stone in placement order. `pose` is in world coordinates;
    /// `placement.position` is the voxel in its segment's grid; `step` counts the draws of the
    /// whole run; `layer` is the ring. The summary's counts and `step_seconds` run over all
    /// segments; `structure_volume` is [`DomeLayout::envelope_volume`] and `density` the
    /// filling ratio.
    pub layout: Layout,
    /// The segments in planning order.
    pub segments: Vec<SegmentReport>,
    /// The fictitious mirrored neighbours made so far, in creation order.
    pub mirrored: Vec<MirroredStone>,
    /// Number of rings planned.
    pub rings: usize,
    /// Meridian coordinate `s` of the top of the planned rings, metres.
    pub envelope_top: f64,
    /// The envelope: volume of the quarter shell (0° ≤ φ ≤ 90°, between the inner and outer
    /// surfaces, above the ground) below `s = envelope_top`, exact, cubic metres.
    pub envelope_volume: f64,
    /// Filling ratio: total volume of the real stones over the envelope volume (the paper's
    /// 0.62). The last planned ring's stacking region stops at `envelope_top`, so every stone lies
    /// in the envelope.
    pub filling_ratio: f64,
    /// The largest segment grid, voxels.
    pub peak_grid_voxels: usize,
}

/// Plans a quarter dome (φ from 0° to 90°) segment by segment, as the module documentation
/// describes.
///
/// `config` gives the placement constants, the seed (each segment gets its own seed derived from
/// it and the segment's sequence number) and the stone budget (`max_stones`, over the whole run);
/// its draw mode is ignored (stones are always drawn with replacement, as in the paper) and so
/// are `max_consecutive_failures` and `layer_patience` (a segment ends after
/// [`DomeParams::segment_patience`] consecutive failures). `stones[i].id` must be `StoneId(i)`.
/// With a `settler` every stone passes the local physical check with the ground plane z = 0 and
/// the placed and fictitious stones around its segment held fixed.
///
/// The segments are planned in waves (module documentation), a wave's segments at the same time
/// when the run has more than one thread and no stone or draw budget. The result and the
/// observer's events depend only on the inputs and the seed, not on the thread count. When the
/// observer asks to stop ([`PlanObserver::should_stop`], polled before each draw), the run ends
/// with [`StopReason::Interrupted`] and the stones placed so far (in a wave planned at once, at
/// the polling segment's next draw). The observer gets a checkpoint
/// ([`PlanObserver::on_checkpoint`]) of the quarter so far after each placement, at the end of
/// each segment that drew stones since the last one, and when the run is interrupted: every
/// step so far and the steps of each segment ([`Progress::segment_steps`]), which
/// [`resume_dome`] continues.
///
/// # Errors
/// [`PlanError::EmptyStock`] for no stones, [`PlanError::InvalidParameter`] for impossible
/// parameters or stone ids out of order, [`PlanError::Voxel`] for a grid too large,
/// [`PlanError::Settle`] when the physics engine fails.
pub fn plan_dome(
    params: &DomeParams,
    stones: &[Stone],
    config: &PlanConfig,
    settler: Option<&dyn Settler>,
    observer: &mut dyn PlanObserver,
) -> Result<DomeLayout, PlanError> {
    dome_loop(params, stones, config, settler, observer, None)
}

/// Continues a [`plan_dome`] run from `progress` (a [`PlanObserver::on_checkpoint`] of a run
/// with the same parameters, stones and config) to the result the uninterrupted run gives, at
/// any thread count. The segments are planned again in their order, each with its recorded
/// steps replayed without a search (each placed stone drawn again and added where it was
/// placed, each rejected draw drawn again and rejected); a finished segment ends where it ended,
/// and the one the run was in goes on from its last recorded step.
///
/// The observer sees the replayed steps as [`StepEvent`]s (with their recorded seconds and no
/// phase times) but no checkpoint until the first new placement.
///
/// # Errors
/// [`PlanError::ResumeMismatch`] when `progress` is not a dome run of these inputs (its steps do
/// not add up, a replayed draw names another stone, a segment would end elsewhere, or the run
/// would stop before the recorded steps end); otherwise as [`plan_dome`].
pub fn resume_dome(
    params: &DomeParams,
    stones: &[Stone],
    config: &PlanConfig,
    settler: Option<&dyn Settler>,
    observer: &mut dyn PlanObserver,
    progress: &Progress<'_>,
) -> Result<DomeLayout, PlanError> {
    let n_steps = progress.step_seconds.len();
    let in_segments: usize = progress.segment_steps.iter().sum();
    if progress.placed.len() + progress.rejected.len() != n_steps || in_segments != n_steps {
        return Err(PlanError::ResumeMismatch {
            step: n_steps,
            reason: format!(
                "{} placed and {} rejected stones in segments of {in_segments} steps are not the \
                 {n_steps} steps recorded",
                progress.placed.len(),
                progress.rejected.len()
            ),
        });
    }
    dome_loop(params, stones, config, settler, observer, Some(progress))
}

/// The design loop of [`plan_dome`], continuing `replay` when given.
fn dome_loop(
    params: &DomeParams,
    stones: &[Stone],
    config: &PlanConfig,
    settler: Option<&dyn Settler>,
    observer: &mut dyn PlanObserver,
    replay: Option<&Progress<'_>>,
) -> Result<DomeLayout, PlanError> {
    params.validate()?;
    if stones.is_empty() {
        return Err(PlanError::EmptyStock);
    }
    if let Some((i, s)) = stones.iter().enumerate().find(|(i, s)| s.id != StoneId(*i as u32)) {
        return Err(PlanError::InvalidParameter {
            parameter: Parameter::Stones,
            reason: format!("stone {i} has id {}; ids must equal the stock order", s.id.0),
        });
    }
    let geo = Geometry::new(params);
    let tau = params.voxel_size;
    let n_rings_total = geo.ring_count(params.segment_height, tau);
    let n_rings = params.max_rings.map_or(n_rings_total, |m| m.min(n_rings_total));
    let ring_s = |ring: usize| ring_range(&geo, params, ring);
    let envelope_top = ring_s(n_rings - 1)[1];
    observer.on_message(
        LogLevel::Info,
        &format!(
            "dome: {n_rings} of {n_rings_total} rings, shell top at s = {:.3} m, planned to s = {envelope_top:.3} m",
            geo.s_max
        ),
    );

    let margin = SCHEDULE_MARGIN_VOXELS * tau + config.tolerance;
    let schedule = schedule(&geo, params, n_rings, &ring_s, margin);
    let n_waves = schedule.last().map_or(0, |p| p.wave + 1);
    observer.on_message(
        LogLevel::Info,
        &format!("dome: {} segments in {n_waves} waves", schedule.len()),
    );
    let threads = rayon::current_num_threads();

    let kernels = KernelCache::new(stones.len(), tau, &config.placement.rotations);
    let solids = stock_solids(stones);
    let mut run = Run {
        geo: &geo,
        params,
        stones,
        config,
        settler,
        record: Record::default(),
        placed_boxes: Vec::new(),
        mirrored: Vec::new(),
        mirrored_boxes: Vec::new(),
        mirrored_solids: Vec::new(),
        n_mirrored_sources: 0,
        segments: Vec::new(),
        peak_grid_voxels: 0,
        sequence: 0,
        replay,
        checkpointed_steps: replay.map_or(0, |r| r.step_seconds.len()),
        kernels: &kernels,
        solids: &solids,
    };
    let mut stop = StopReason::Complete;
    for wave in schedule.chunk_by(|a, b| a.wave == b.wave) {
        run.mirror_new_stones()?;
        if let Some(wave_stop) = run.plan_wave(wave, threads, observer)? {
            stop = wave_stop;
            break;
        }
    }
    if stop == StopReason::Complete {
        run.mirror_new_stones()?;
    }
    if let Some(progress) = replay
        && (run.sequence as usize) < progress.segment_steps.len()
    {
        return Err(PlanError::ResumeMismatch {
            step: run.record.step_seconds.len(),
            reason: format!(
                "this run stops ({}) after {} segments, before the {} recorded ones end",
                stop.as_str(),
                run.sequence,
                progress.segment_steps.len()
            ),
        });
    }
    let rings = run.segments.last().map_or(0, |s| s.ring + 1);
    let envelope_volume = geo.envelope(envelope_top);
    let summary = run.record.summary(stop, envelope_volume, settler.is_some());
    let filling_ratio = summary.density;
    Ok(DomeLayout {
        layout: Layout { placed: run.record.placed, summary },
        segments: run.segments,
        mirrored: run.mirrored,
        rings,
        envelope_top,
        envelope_volume,
        filling_ratio,
        peak_grid_voxels: run.peak_grid_voxels,
    })
}

/// One segment to plan: its own range, its extended stacking region and its place in the
/// schedule.
#[derive(Clone, Debug)]
struct SegmentPlan {
    ring: usize,
    /// Position in the ring's schedule order.
    index: usize,
    converging: Option<MirrorPlane>,
    /// The ring's `s` range.
    s: [f64; 2],
    /// The extended stacking region's `s` range.
    ext_s: [f64; 2],
    /// The segment's own azimuth range, radians.
    phi: [f64; 2],
    /// The extended stacking region's azimuth range (inside the quarter), radians.
    allowed_phi: [f64; 2],
    /// The azimuth range the grid covers, radians.
    grid_phi: [f64; 2],
    /// Volume of the quarter shell up to the top of the ring's stacking region (the ring's top
    /// and the extension above it; the last ring's top), cubic metres: every stone of this ring
    /// and the ones below lies in it, so the running filling ratio against it never overstates
    /// (stones of the next ring fill the extension later).
    envelope: f64,
    /// Position in the run's schedule: the segment's sequence number.
    sequence: u64,
    /// The wave the segment is planned in.
    wave: usize,
    /// The ring's last segment in the schedule.
    last_of_ring: bool,
}

/// Two segments whose extended regions lie further apart than this many voxels plus the
/// placement tolerance (the real stones and their mirror images across both planes) may be
/// planned in the same wave. A segment's stones stay within its extended azimuth range grown by
/// [`SEGMENT_REGION_SLACK_VOXELS`] and half the tolerance (its exact region, which a settled
/// stone may not leave by more than the segment's tolerance, `check_in_region`), so wave-mates'
/// stones keep a voxel between them: neither could have touched or supported the other's.
const SCHEDULE_MARGIN_VOXELS: f64 = 5.0;

/// A segment's exact region is the quarter shell within its extended azimuth range grown by
/// this many voxels: room for the voxel placement's stone (whose mesh reaches less than a voxel
/// beyond its voxels' centres) and for settling, but a stone that settles further out of its
/// segment, towards ground a wave-mate may be planning at the same time, is rejected (settled
/// out of place).
const SEGMENT_REGION_SLACK_VOXELS: f64 = 2.0;

/// The exact region of a segment: the quarter shell within the segment's extended azimuth range
/// grown by `slack` metres (the distance to the two half-planes through the axis that bound it).
fn segment_region(geo: &Geometry, plan: &SegmentPlan, slack: f64) -> crate::exact::Region {
    crate::exact::Region::from_shape(SegmentRegion {
        quarter: QuarterRegion { shell: ShellRegion::new(geo) },
        lo: plan.allowed_phi[0].sin_cos(),
        hi: plan.allowed_phi[1].sin_cos(),
        slack,
    })
}

/// [`segment_region`]'s solid. The azimuth range is less than 180° wide, so the larger of the
/// two half-planes' signed distances is the wedge's, exact inside and conservative outside.
struct SegmentRegion {
    quarter: QuarterRegion,
    /// `(sin, cos)` of the range's lower bound.
    lo: (f64, f64),
    /// `(sin, cos)` of its upper bound.
    hi: (f64, f64),
    slack: f64,
}

impl cairn_voxel::Shape for SegmentRegion {
    fn signed_distance(&self, p: &Point3<f64>) -> f64 {
        let below = p.x * self.lo.0 - p.y * self.lo.1;
        let above = p.y * self.hi.1 - p.x * self.hi.0;
        self.quarter.signed_distance(p).max(below.max(above) - self.slack)
    }

    fn aabb(&self) -> (Point3<f64>, Point3<f64>) {
        self.quarter.aabb()
    }
}

/// The meridian range `[s0, s1]` of ring `ring` (the last ring ends at the outer apex).
fn ring_range(geo: &Geometry, params: &DomeParams, ring: usize) -> [f64; 2] {
    let n_rings_total = geo.ring_count(params.segment_height, params.voxel_size);
    let s0 = ring as f64 * params.segment_height;
    let s1 = if ring + 1 == n_rings_total {
        geo.s_max
    } else {
        ((ring + 1) as f64 * params.segment_height).min(geo.s_max)
    };
    [s0, s1]
}

/// The segments of the first `n_rings` rings in the paper's order (rings from the ground up;
/// in each ring the regular segments clockwise, then the converging ones on φ = 0° and φ = 90°)
/// before scheduling: `index`, `sequence`, `wave` and `last_of_ring` are not set yet.
fn paper_order(
    geo: &Geometry,
    params: &DomeParams,
    n_rings: usize,
    ring_s: &dyn Fn(usize) -> [f64; 2],
) -> Vec<Vec<SegmentPlan>> {
    (0..n_rings)
        .map(|ring| {
            let [s0, s1] = ring_s(ring);
            let s_hi =
                if ring + 1 == n_rings { s1 } else { (s1 + params.extension).min(geo.s_max) };
            let ext_s = [s0 - params.extension, s_hi];
            let r_mid = geo.mid_radius((s0 + s1) / 2.0);
            let n_parts = ((r_mid * FRAC_PI_2 / params.segment_width).round() as usize).max(1);
            let delta = FRAC_PI_2 / n_parts as f64;
            let phi_ext =
                if r_mid > 1e-9 { (params.extension / r_mid).min(FRAC_PI_2) } else { FRAC_PI_2 };
            let envelope = geo.envelope(s_hi);
            let base = SegmentPlan {
                ring,
                index: 0,
                converging: None,
                s: [s0, s1],
                ext_s,
                phi: [0.0; 2],
                allowed_phi: [0.0; 2],
                grid_phi: [0.0; 2],
                envelope,
                sequence: 0,
                wave: 0,
                last_of_ring: false,
            };
            let mut plans = Vec::new();
            for m in (0..n_parts - 1).rev() {
                let phi = [delta / 2.0 + m as f64 * delta, delta / 2.0 + (m + 1) as f64 * delta];
                let allowed = [(phi[0] - phi_ext).max(0.0), (phi[1] + phi_ext).min(FRAC_PI_2)];
                plans.push(SegmentPlan {
                    phi,
                    allowed_phi: allowed,
                    grid_phi: allowed,
                    ..base.clone()
                });
            }
            for plane in [MirrorPlane::Phi0, MirrorPlane::Phi90] {
                let c = match plane {
                    MirrorPlane::Phi0 => 0.0,
                    MirrorPlane::Phi90 => FRAC_PI_2,
                };
                let half = delta / 2.0 + phi_ext;
                let phi = match plane {
                    MirrorPlane::Phi0 => [0.0, delta / 2.0],
                    MirrorPlane::Phi90 => [FRAC_PI_2 - delta / 2.0, FRAC_PI_2],
                };
                plans.push(SegmentPlan {
                    converging: Some(plane),
                    phi,
                    allowed_phi: [(c - half).max(0.0), (c + half).min(FRAC_PI_2)],
                    grid_phi: [c - half, c + half],
                    ..base.clone()
                });
            }
            plans
        })
        .collect()
}

/// Whether segments `a` and `b` may interact: the extended region of one (its real stones'
/// azimuths, and their mirror images across φ = 0° and φ = 90°), grown by `margin` metres,
/// meets the other's grid. Their `s` ranges are compared grown by `2 margin` (a step in `s` is
/// at least `ρ_in/ρ_mid ≥ 1/2` of its length in space); their azimuths at the smallest radius
/// either region reaches (the inner surface at the higher top), where an angle spans the
/// least.
fn interacts(geo: &Geometry, margin: f64, a: &SegmentPlan, b: &SegmentPlan) -> bool {
    use std::f64::consts::{PI, TAU};
    let sm = 2.0 * margin;
    if a.ext_s[1] + sm < b.ext_s[0] || b.ext_s[1] + sm < a.ext_s[0] {
        return false;
    }
    let s_top = a.ext_s[1].max(b.ext_s[1]).clamp(0.0, geo.s_max);
    let r_min = geo.meridian_point(s_top, -geo.half_t).0;
    if r_min <= margin {
        return true;
    }
    let grow = (margin / r_min).asin();
    let reaches = |x: &SegmentPlan, y: &SegmentPlan| {
        let [lo, hi] = x.allowed_phi;
        [[lo, hi], [-hi, -lo], [PI - hi, PI - lo]].iter().any(|&[l, h]| {
            [-TAU, 0.0, TAU]
                .iter()
                .any(|&k| l + k - grow <= y.grid_phi[1] && y.grid_phi[0] <= h + k + grow)
        })
    };
    reaches(a, b) || reaches(b, a)
}

/// The run's schedule: every segment with its sequence number and wave, in sequence order.
///
/// In each ring the regular segments are taken in classes of a stride `k`, the smallest `k ≥ 2`
/// for which segments `k` apart do not interact ([`interacts`]; `k` = their number when none
/// does, which keeps the paper's clockwise order): first the segments `0, k, 2k, …` of the
/// clockwise order, then `1, k + 1, …`, and so on; then the converging segments on φ = 0° and
/// φ = 90°. Over that order, rings from the ground up, each segment's wave is one more than the
/// latest wave of an earlier segment it interacts with (0 when none does), and the schedule
/// runs wave by wave, each wave in that order. Segments of one wave never interact, so they can
/// be planned at the same time; each sees every stone of the earlier waves.
fn schedule(
    geo: &Geometry,
    params: &DomeParams,
    n_rings: usize,
    ring_s: &dyn Fn(usize) -> [f64; 2],
    margin: f64,
) -> Vec<SegmentPlan> {
    let mut order: Vec<SegmentPlan> = Vec::new();
    for plans in paper_order(geo, params, n_rings, ring_s) {
        let (regular, converging): (Vec<_>, Vec<_>) =
            plans.into_iter().partition(|p| p.converging.is_none());
        let n = regular.len();
        let stride = (2..n)
            .find(|&k| (0..n - k).all(|i| !interacts(geo, margin, &regular[i], &regular[i + k])))
            .unwrap_or(n.max(1));
        for class in 0..stride {
            order.extend(regular.iter().skip(class).step_by(stride).cloned());
        }
        order.extend(converging);
    }
    let mut wave = vec![0usize; order.len()];
    for j in 0..order.len() {
        wave[j] = (0..j)
            .filter(|&i| interacts(geo, margin, &order[i], &order[j]))
            .map(|i| wave[i] + 1)
            .max()
            .unwrap_or(0);
    }
    let mut by_wave: Vec<usize> = (0..order.len()).collect();
    by_wave.sort_by_key(|&i| (wave[i], i));
    let mut in_ring = vec![0usize; n_rings];
    let mut schedule: Vec<SegmentPlan> = by_wave
        .iter()
        .enumerate()
        .map(|(sequence, &i)| {
            let ring = order[i].ring;
            in_ring[ring] += 1;
            SegmentPlan {
                index: in_ring[ring] - 1,
                sequence: sequence as u64,
                wave: wave[i],
                ..order[i].clone()
            }
        })
        .collect();
    for ring in 0..n_rings {
        if let Some(last) = schedule.iter_mut().rev().find(|p| p.ring == ring) {
            last.last_of_ring = true;
        }
    }
    schedule
}

/// The state of a run.
struct Run<'a> {
    geo: &'a Geometry,
    params: &'a DomeParams,
    stones: &'a [Stone],
    config: &'a PlanConfig,
    settler: Option<&'a dyn Settler>,
    /// Every step so far.
    record: Record,
    /// The world bounding box of each placed stone.
    placed_boxes: Vec<Aabb>,
    mirrored: Vec<MirroredStone>,
    mirrored_boxes: Vec<Aabb>,
    /// The solid of each mirrored stone, in the order of `mirrored`.
    mirrored_solids: Vec<Arc<Solid>>,
    /// Real stones `0..n_mirrored_sources` have been mirrored.
    n_mirrored_sources: usize,
    segments: Vec<SegmentReport>,
    peak_grid_voxels: usize,
    /// The next segment's sequence number (the segments planned so far).
    sequence: u64,
    /// The progress being resumed.
    replay: Option<&'a Progress<'a>>,
    /// The steps the last checkpoint held (or the resumed progress).
    checkpointed_steps: usize,
    /// The stones' kernels, shared by every segment.
    kernels: &'a KernelCache,
    /// The stones' solids, shared by every segment: built once each, not once per segment
    /// that draws the stone or holds it as a neighbour.
    solids: &'a [OnceLock<Arc<Solid>>],
}

/// The quarter's steps so far, as a checkpoint hands them on and [`resume_dome`] replays them,
/// with the placed stones' volume and top.
#[derive(Clone, Debug, Default)]
struct Record {
    /// The placed stones; `step` counts the draws of the whole run, `layer` is the ring.
    placed: Vec<PlacedRecord>,
    /// The rejected draws, `step` counting the draws of the whole run.
    rejected: Vec<RejectedStep>,
    step_seconds: Vec<f64>,
    /// The steps of each segment, by sequence number.
    segment_steps: Vec<usize>,
    stone_volume: f64,
    top_z: f64,
}

impl Record {
    /// Appends the steps of a segment of ring `ring` (its own `step` numbers, from 0, as
    /// [`design_loop`] counts them) as the run's next ones.
    fn add_segment(
        &mut self,
        stones: &[Stone],
        ring: usize,
        placed: &[PlacedRecord],
        rejected: &[RejectedStep],
        step_seconds: &[f64],
    ) {
        let offset = self.step_seconds.len();
        for record in placed {
            let stone = &stones[record.stone.0 as usize];
            self.top_z = self.top_z.max(stone.world_aabb(&record.pose).max.z);
            self.stone_volume += stone.volume();
            self.placed.push(PlacedRecord {
                step: record.step + offset,
                layer: ring,
                ..record.clone()
            });
        }
        self.rejected.extend(rejected.iter().map(|r| RejectedStep { step: r.step + offset, ..*r }));
        self.step_seconds.extend_from_slice(step_seconds);
        self.segment_steps.push(step_seconds.len());
    }

    fn progress(&self) -> Progress<'_> {
        Progress {
            placed: &self.placed,
            rejected: &self.rejected,
            step_seconds: &self.step_seconds,
            segment_steps: &self.segment_steps,
            stages: &[],
        }
    }

    /// The quarter's summary so far against the envelope volume `envelope`, the filling ratio as
    /// its density. Each segment is judged free on its neighbours held fixed, so there is no
    /// assembly report of the whole.
    fn summary(&self, stop: StopReason, envelope: f64, physics_checked: bool) -> PlanSummary {
        let count =
            |reason: RejectReason| self.rejected.iter().filter(|r| r.reason == reason).count();
        PlanSummary {
            n_drawn: self.step_seconds.len(),
            n_placed: self.placed.len(),
            n_no_feasible: count(RejectReason::NoFeasiblePosition),
            n_not_stable: count(RejectReason::NotStable),
            n_physics_rejected: count(RejectReason::Physics),
            n_no_exact: count(RejectReason::NoExactPosition),
            n_settled_out_of_place: count(RejectReason::SettledOutOfPlace),
            n_assembly_rejected: count(RejectReason::Assembly),
            n_check_failed: count(RejectReason::CheckFailed),
            physics_checked,
            stop,
            top_z: self.top_z,
            stone_volume: self.stone_volume,
            structure_volume: envelope,
            density: if envelope > 0.0 { self.stone_volume / envelope } else { 0.0 },
            step_seconds: self.step_seconds.clone(),
            closed: None,
            assembly: None,
            stages: Vec::new(),
        }
    }
}

/// The recorded steps of one segment, numbered from 0 in the segment as [`design_loop`] replays
/// them.
struct SegmentReplay {
    placed: Vec<PlacedRecord>,
    rejected: Vec<RejectedStep>,
    step_seconds: Vec<f64>,
}

impl SegmentReplay {
    fn progress(&self) -> Progress<'_> {
        Progress {
            placed: &self.placed,
            rejected: &self.rejected,
            step_seconds: &self.step_seconds,
            segment_steps: &[],
            stages: &[],
        }
    }
}

/// SplitMix64 of the run's seed and a segment's sequence number.
fn segment_seed(seed: u64, sequence: u64) -> u64 {
    let mut z = seed ^ sequence.wrapping_add(1).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl<'a> Run<'a> {
    /// Hands the observer the quarter so far ([`PlanObserver::on_checkpoint`]), its summary
    /// against the envelope `envelope` (up to the current ring).
    fn checkpoint(&mut self, envelope: f64, observer: &mut dyn PlanObserver) {
        let summary =
            self.record.summary(StopReason::Interrupted, envelope, self.settler.is_some());
        observer.on_checkpoint(&self.record.progress(), &summary);
        self.checkpointed_steps = self.record.step_seconds.len();
    }

    /// The recorded steps of the segment with sequence number `sequence` of ring `ring`, when
    /// the run resumes one that planned it: the next `n` steps of the record after `cursor`
    /// (which it then moves past them), where `n` is the segment's count.
    fn segment_replay(
        &self,
        sequence: u64,
        ring: usize,
        cursor: &mut Cursor,
    ) -> Result<Option<SegmentReplay>, PlanError> {
        let Some(progress) = self.replay else { return Ok(None) };
        let Some(&n) = progress.segment_steps.get(sequence as usize) else { return Ok(None) };
        let offset = cursor.steps;
        let end = offset + n;
        let mismatch = |reason: String| PlanError::ResumeMismatch { step: offset, reason };
        let placed: Vec<PlacedRecord> = progress
            .placed
            .get(cursor.placed..)
            .unwrap_or_default()
            .iter()
            .take_while(|r| r.step < end)
            .map(|r| {
                if r.step < offset || r.layer != ring {
                    return Err(mismatch(format!(
                        "segment {sequence} (ring {ring}, steps {offset}–{end}) holds a stone \
                         placed at step {} in ring {}",
                        r.step, r.layer
                    )));
                }
                Ok(PlacedRecord { step: r.step - offset, layer: 0, ..r.clone() })
            })
            .collect::<Result<_, _>>()?;
        let rejected: Vec<RejectedStep> = progress
            .rejected
            .get(cursor.rejected..)
            .unwrap_or_default()
            .iter()
            .take_while(|r| r.step < end)
            .map(|r| {
                if r.step < offset {
                    return Err(mismatch(format!(
                        "segment {sequence} (steps {offset}–{end}) holds a draw rejected at step {}",
                        r.step
                    )));
                }
                Ok(RejectedStep { step: r.step - offset, ..*r })
            })
            .collect::<Result<_, _>>()?;
        if placed.len() + rejected.len() != n {
            return Err(mismatch(format!(
                "segment {sequence} records {n} steps but {} placed and {} rejected stones",
                placed.len(),
                rejected.len()
            )));
        }
        let step_seconds = progress
            .step_seconds
            .get(offset..end)
            .ok_or_else(|| mismatch(format!("segment {sequence} ends past the recorded steps")))?
            .to_vec();
        *cursor = Cursor {
            steps: end,
            placed: cursor.placed + placed.len(),
            rejected: cursor.rejected + rejected.len(),
        };
        Ok(Some(SegmentReplay { placed, rejected, step_seconds }))
    }

    /// Mirrors every real stone not mirrored yet across both planes.
    fn mirror_new_stones(&mut self) -> Result<(), PlanError> {
        use rayon::prelude::*;
        let first = self.n_mirrored_sources;
        let base = self.stones.len() + self.mirrored.len();
        let planes = [MirrorPlane::Phi0, MirrorPlane::Phi90];
        // Each image's id is its place in the list, as when they were made one by one.
        let images = (0..2 * (self.record.placed.len() - first))
            .into_par_iter()
            .map(|k| {
                let (source, plane) = (first + k / 2, planes[k % 2]);
                let record = &self.record.placed[source];
                let stone = &self.stones[record.stone.0 as usize];
                let id = StoneId((base + k) as u32);
                let (mirror, pose) = mirror_stone(stone, &record.pose, plane, id)?;
                let solid = Arc::new(Solid::new(&mirror.mesh));
                Ok((MirroredStone { source, plane, stone: mirror, pose }, solid))
            })
            .collect::<Result<Vec<_>, PlanError>>()?;
        for (image, solid) in images {
            self.mirrored_boxes.push(image.stone.world_aabb(&image.pose));
            self.mirrored_solids.push(solid);
            self.mirrored.push(image);
        }
        self.n_mirrored_sources = self.record.placed.len();
        Ok(())
    }

    /// The grid of a segment: the bounding box of its extended region on the global lattice.
    fn segment_grid(&self, plan: &SegmentPlan) -> Result<GridSpec, PlanError> {
        let geo = self.geo;
        let tau = self.params.voxel_size;
        let s_lo = plan.ext_s[0].max(0.0);
        let s_hi = plan.ext_s[1].min(geo.s_max);
        let n = 32;
        let mut ss: Vec<f64> =
            (0..=n).map(|a| s_lo + (s_hi - s_lo) * a as f64 / n as f64).collect();
        ss.push((geo.rho_mid * geo.e).clamp(s_lo, s_hi));
        let mut phis: Vec<f64> = (0..=n)
            .map(|a| plan.grid_phi[0] + (plan.grid_phi[1] - plan.grid_phi[0]) * a as f64 / n as f64)
            .collect();
        for axis in [-FRAC_PI_2, 0.0, FRAC_PI_2, 2.0 * FRAC_PI_2] {
            if axis > plan.grid_phi[0] && axis < plan.grid_phi[1] {
                phis.push(axis);
            }
        }
        let mut lo = Point3::new(f64::INFINITY, f64::INFINITY, f64::INFINITY);
        let mut hi = Point3::new(f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
        for &s in &ss {
            for w in [-geo.half_t, 0.0, geo.half_t] {
                let (r, z) = geo.meridian_point(s, w);
                for &phi in &phis {
                    let p = Point3::new(r * phi.cos(), r * phi.sin(), z);
                    lo = lo.inf(&p);
                    hi = hi.sup(&p);
                }
            }
        }
        let cell_lo = |x: f64| (x / tau).floor() as i64 - 2;
        let cell_hi = |x: f64| (x / tau).ceil() as i64 + 2;
        let lo_idx = [cell_lo(lo.x), cell_lo(lo.y), cell_lo(lo.z).max(-2)];
        let hi_idx = [cell_hi(hi.x), cell_hi(hi.y), cell_hi(hi.z)];
        let origin =
            Point3::new(lo_idx[0] as f64 * tau, lo_idx[1] as f64 * tau, lo_idx[2] as f64 * tau);
        let dims = [0, 1, 2].map(|a| (hi_idx[a] - lo_idx[a]).max(1) as usize);
        Ok(GridSpec::new(origin, tau, dims)?)
    }

    /// Everything a segment's planning needs, from the stones of the earlier waves (the real
    /// ones in `self.record`, the fictitious ones in `mirrored`) and, when resuming, its
    /// recorded steps after `cursor`.
    fn prepare<'m>(
        &self,
        plan: &SegmentPlan,
        mirrored: &'m [MirroredStone],
        cursor: &mut Cursor,
    ) -> Result<Prepared<'m>, PlanError>
    where
        'a: 'm,
    {
        let stones: &'a [Stone] = self.stones;
        let geo = *self.geo;
        let tau = self.params.voxel_size;
        let spec = self.segment_grid(plan)?;
        let [nx, ny, nz] = spec.dims;

        // G (ground), B and the stacking region's slice areas.
        let mut ground = BitGrid::new(spec);
        let mut boundary = BitGrid::new(spec);
        let mut region_count = vec![0usize; nz];
        let mut base_k = nz;
        let in_phi = |phi: f64, range: &[f64; 2]| phi >= range[0] && phi <= range[1];
        let in_s = |s: f64| s >= plan.ext_s[0] && s <= plan.ext_s[1];
        for i in 0..nx {
            for j in 0..ny {
                let c = spec.center([i, j, 0]);
                let r = c.x.hypot(c.y);
                let phi = c.y.atan2(c.x);
                let phi_ok = in_phi(phi, &plan.allowed_phi);
                for (k, count) in region_count.iter_mut().enumerate() {
                    let z = spec.center([i, j, k]).z;
                    if z < 0.0 {
                        ground.set([i, j, k], true);
                        continue;
                    }
                    let (s, w) = geo.shell_coords(r, z);
                    if phi_ok && in_s(s) && w.abs() <= geo.half_t {
                        *count += 1;
                        base_k = base_k.min(k);
                    } else {
                        boundary.set([i, j, k], true);
                    }
                }
            }
        }
        // U: the inner surface within the extended segment's s and azimuth range.
        let mut guide = BitGrid::new(spec);
        rasterize_surface(
            &mut guide,
            &SphereCone { rho: geo.rho_in, sin_e: geo.sin_e, cos_e: geo.cos_e },
        );
        let outside: Vec<[usize; 3]> = guide
            .iter_ones()
            .filter(|&v| {
                let c = spec.center(v);
                let (s, _) = geo.shell_coords(c.x.hypot(c.y), c.z);
                c.z < 0.0 || !in_s(s) || !in_phi(c.y.atan2(c.x), &plan.allowed_phi)
            })
            .collect();
        for v in outside {
            guide.set(v, false);
        }
        // Neighbours: every placed stone, real or fictitious, whose box reaches the grid.
        let lo = spec.origin;
        let hi = spec.origin + nalgebra::Vector3::new(nx as f64, ny as f64, nz as f64) * tau;
        let reach = Aabb { min: lo, max: hi }.loosened(tau);
        let mut neighbours: Vec<PlacedStone<'m>> = Vec::new();
        let mut neighbour_solids: Vec<Arc<Solid>> = Vec::new();
        for (record, bounds) in self.record.placed.iter().zip(&self.placed_boxes) {
            if bounds.intersects(&reach) {
                let stone = &stones[record.stone.0 as usize];
                neighbours.push(PlacedStone { stone, pose: record.pose });
                neighbour_solids.push(
                    self.solids[record.stone.0 as usize]
                        .get_or_init(|| Arc::new(Solid::new(&stone.mesh)))
                        .clone(),
                );
            }
        }
        for ((mirror, bounds), solid) in
            mirrored.iter().zip(&self.mirrored_boxes).zip(&self.mirrored_solids)
        {
            if bounds.intersects(&reach) {
                neighbours.push(PlacedStone { stone: &mirror.stone, pose: mirror.pose });
                neighbour_solids.push(solid.clone());
            }
        }
        for n in &neighbours {
            rasterize_trimesh(
                &mut ground,
                n.stone.mesh.vertices(),
                n.stone.mesh.triangles(),
                &n.pose,
            )?;
        }

        let z_range = {
            let mut z = [f64::INFINITY, f64::NEG_INFINITY];
            for a in 0..=16 {
                let s = plan.s[0] + (plan.s[1] - plan.s[0]) * a as f64 / 16.0;
                for w in [-geo.half_t, geo.half_t] {
                    let (_, zz) = geo.meridian_point(s, w);
                    z = [z[0].min(zz), z[1].max(zz)];
                }
            }
            [z[0].max(0.0), z[1]]
        };
        let report = SegmentReport {
            ring: plan.ring,
            index: plan.index,
            wave: plan.wave,
            converging: plan.converging,
            azimuth_deg: plan.phi.map(f64::to_degrees),
            meridian: plan.s,
            z_range,
            grid_dims: spec.dims,
            seed: segment_seed(self.config.seed, plan.sequence),
            n_placed: 0,
            n_drawn: 0,
        };
        let header = format!(
            "dome ring {} segment {}, wave {}{}: φ {:.1}°–{:.1}°, s {:.3}–{:.3} m, grid {nx}×{ny}×{nz}, {} neighbours",
            plan.ring + 1,
            plan.index + 1,
            plan.wave + 1,
            match plan.converging {
                Some(MirrorPlane::Phi0) => " (converging on φ = 0°)",
                Some(MirrorPlane::Phi90) => " (converging on φ = 90°)",
                None => "",
            },
            report.azimuth_deg[0],
            report.azimuth_deg[1],
            plan.s[0],
            plan.s[1],
            neighbours.len()
        );
        let replay = self.segment_replay(plan.sequence, plan.ring, cursor)?;
        // A segment is the last of the record when the record ends within it (or with it).
        let last_recorded =
            self.replay.is_some_and(|r| r.segment_steps.len() == plan.sequence as usize + 1);
        let body = if base_k == nz {
            None
        } else {
            let base_z = spec.origin.z + base_k as f64 * tau;
            let structure = Structure {
                kind: "dome",
                space: DesignSpace::new(ground, boundary, guide),
                ground: self.params.ground(),
                region: segment_region(&geo, plan, SEGMENT_REGION_SLACK_VOXELS * tau),
                layers: Vec::new(),
                slice_area: region_count.iter().map(|&n| n as f64 * tau * tau).collect(),
                base_z,
                completion: Completion::Filled,
                formwork: None,
            };
            let mut config = self.config.clone();
            config.draw = DrawMode::WithReplacement;
            config.seed = report.seed;
            // A segment is no construction stage of the dome (the first one has no neighbours
            // yet).
            config.stage_checks = false;
            // A stone that settles across a mirror plane by b overlaps its image in the whole
            // dome by 2b: half the tolerance keeps the mirrored layout within the whole
            // tolerance.
            config.tolerance = self.config.tolerance / 2.0;
            config.max_consecutive_failures = self.params.segment_patience;
            config.layer_patience = self.params.segment_patience;
            // The run's budgets are set when the segment starts (run_in_order).
            config.max_stones = None;
            config.max_draws = None;
            Some(Body { structure, neighbours, neighbour_solids, config })
        };
        Ok(Prepared { plan: plan.clone(), report, header, body, replay, last_recorded })
    }

    /// Plans one wave of the schedule (segments that do not interact, [`interacts`]), each
    /// from the stones of the earlier waves: at the same time on up to `threads` threads when
    /// the run has no stone or draw budget, otherwise one after the other; the same layout and
    /// the same events either way. Returns the run's stop reason when it ends in this wave.
    fn plan_wave(
        &mut self,
        wave: &[SegmentPlan],
        threads: usize,
        observer: &mut dyn PlanObserver,
    ) -> Result<Option<StopReason>, PlanError> {
        let mirrored = std::mem::take(&mut self.mirrored);
        let result = (|| {
            let mut cursor = Cursor {
                steps: self.record.step_seconds.len(),
                placed: self.record.placed.len(),
                rejected: self.record.rejected.len(),
            };
            let mut prepared = Vec::with_capacity(wave.len());
            for plan in wave {
                let p = self.prepare(plan, &mirrored, &mut cursor)?;
                let [nx, ny, nz] = p.report.grid_dims;
                self.peak_grid_voxels = self.peak_grid_voxels.max(nx * ny * nz);
                prepared.push(p);
            }
            let budgets = self.config.max_stones.is_some() || self.config.max_draws.is_some();
            let n_planned = prepared.iter().filter(|p| p.body.is_some()).count();
            if threads > 1 && n_planned > 1 && !budgets {
                self.run_parallel(&prepared, threads, observer)
            } else {
                self.run_in_order(&prepared, observer)
            }
        })();
        self.mirrored = mirrored;
        result
    }

    /// Plans the prepared segments of a wave one after the other.
    fn run_in_order(
        &mut self,
        prepared: &[Prepared<'_>],
        observer: &mut dyn PlanObserver,
    ) -> Result<Option<StopReason>, PlanError> {
        for p in prepared {
            if self.config.max_stones.is_some_and(|max| self.record.placed.len() >= max) {
                return Ok(Some(StopReason::StoneBudget));
            }
            if self.config.max_draws.is_some_and(|max| self.record.step_seconds.len() >= max) {
                return Ok(Some(StopReason::DrawBudget));
            }
            observer.on_message(LogLevel::Info, &p.header);
            let Some(body) = &p.body else {
                self.finish_empty(p, observer)?;
                continue;
            };
            let mut config = body.config.clone();
            config.max_stones =
                self.config.max_stones.map(|max| max.saturating_sub(self.record.placed.len()));
            config.max_draws =
                self.config.max_draws.map(|max| max.saturating_sub(self.record.step_seconds.len()));
            let mut wrapped = SegmentObserver::new(observer, self, &p.plan);
            let layout = body.plan(
                &config,
                (self.stones, self.kernels, self.solids),
                self.settler,
                p.replay.as_ref(),
                &mut wrapped,
            )?;
            let SegmentObserver { rejected, checkpointed, .. } = wrapped;
            if let Some(stop) = self.finish(p, layout, rejected, checkpointed, observer)? {
                return Ok(Some(stop));
            }
        }
        Ok(None)
    }

    /// Plans the prepared segments of a wave at the same time, on up to `threads` threads (the
    /// segments taken in order), while this thread hands the observer each segment's events in
    /// the wave's order, as [`Run::run_in_order`] would: the events of a segment wait until
    /// the segments before it have ended. The observer is polled ([`PlanObserver::should_stop`])
    /// where a segment polls it, in that order; a stop makes every segment end before its next
    /// draw: the run ends after the segment being handed on, and the later segments' work is
    /// dropped (a resume plans them again from the same stones).
    fn run_parallel(
        &mut self,
        prepared: &[Prepared<'_>],
        threads: usize,
        observer: &mut dyn PlanObserver,
    ) -> Result<Option<StopReason>, PlanError> {
        let stop = AtomicBool::new(false);
        let next = AtomicUsize::new(0);
        let (senders, receivers): (Vec<_>, Vec<_>) =
            prepared.iter().map(|_| mpsc::channel::<Event>()).unzip();
        let senders = Mutex::new(senders.into_iter().map(Some).collect::<Vec<_>>());
        let (stones, settler, kernels, solids) =
            (self.stones, self.settler, self.kernels, self.solids);
        std::thread::scope(|scope| {
            for _ in 0..threads.min(prepared.len()) {
                scope.spawn(|| {
                    loop {
                        let k = next.fetch_add(1, Ordering::SeqCst);
                        let Some(p) = prepared.get(k) else { break };
                        let Some(tx) = senders.lock().ok().and_then(|mut s| s[k].take()) else {
                            break;
                        };
                        let Some(body) = &p.body else { continue };
                        if stop.load(Ordering::SeqCst) {
                            continue;
                        }
                        let mut relay = Relay { tx, stop: &stop };
                        let result = body.plan(
                            &body.config,
                            (stones, kernels, solids),
                            settler,
                            p.replay.as_ref(),
                            &mut relay,
                        );
                        // The receiver is gone only when the run has ended.
                        let _ = relay.tx.send(Event::Done(Box::new(result)));
                    }
                });
            }
            let outcome = self.hand_on(prepared, &receivers, &stop, observer);
            // Whatever ended the run, the segments still running end at their next draw.
            stop.store(true, Ordering::SeqCst);
            outcome
        })
    }

    /// The observer's side of [`Run::run_parallel`].
    fn hand_on(
        &mut self,
        prepared: &[Prepared<'_>],
        receivers: &[mpsc::Receiver<Event>],
        stop: &AtomicBool,
        observer: &mut dyn PlanObserver,
    ) -> Result<Option<StopReason>, PlanError> {
        let mut stopping = false;
        for (p, rx) in prepared.iter().zip(receivers) {
            observer.on_message(LogLevel::Info, &p.header);
            if p.body.is_none() {
                self.finish_empty(p, observer)?;
                continue;
            }
            let mut wrapped = SegmentObserver::new(observer, self, &p.plan);
            // Once the run is stopping, no segment's observer is polled again: each is told.
            wrapped.stopping = stopping;
            let result = loop {
                // A closed channel: the segment's thread panicked (the scope passes it on).
                let Ok(event) = rx.recv() else { return Ok(Some(StopReason::Interrupted)) };
                match event {
                    Event::Step(event) => wrapped.on_step(&event),
                    Event::Message(level, text) => wrapped.on_message(level, &text),
                    Event::Checkpoint(c) => wrapped.on_checkpoint(&c.steps.progress(), &c.summary),
                    Event::Poll => {
                        if !stopping && wrapped.should_stop() {
                            stopping = true;
                            stop.store(true, Ordering::SeqCst);
                        }
                    }
                    Event::Done(result) => break *result,
                }
            };
            let SegmentObserver { rejected, checkpointed, .. } = wrapped;
            let layout = result?;
            if let Some(end) = self.finish(p, layout, rejected, checkpointed, observer)? {
                return Ok(Some(end));
            }
            if stopping {
                return Ok(Some(StopReason::Interrupted));
            }
        }
        Ok(None)
    }

    /// Ends a segment without a stacking region.
    fn finish_empty(
        &mut self,
        p: &Prepared<'_>,
        observer: &mut dyn PlanObserver,
    ) -> Result<(), PlanError> {
        if let Some(replay) = p.replay.as_ref().filter(|r| !r.step_seconds.is_empty()) {
            return Err(PlanError::ResumeMismatch {
                step: self.record.step_seconds.len(),
                reason: format!(
                    "segment {} has no stacking region but records {} steps",
                    p.plan.sequence,
                    replay.step_seconds.len()
                ),
            });
        }
        self.record.segment_steps.push(0);
        self.segments.push(p.report.clone());
        self.sequence += 1;
        if p.plan.last_of_ring {
            self.ring_done(&p.plan, observer);
        }
        Ok(())
    }

    /// Adds a planned segment to the run (`rejected` and `checkpointed` from its
    /// [`SegmentObserver`]), makes the quarter's checkpoint at its end, and returns the run's
    /// stop reason when it ends here.
    fn finish(
        &mut self,
        p: &Prepared<'_>,
        layout: Layout,
        rejected: Vec<RejectedStep>,
        checkpointed: Option<usize>,
        observer: &mut dyn PlanObserver,
    ) -> Result<Option<StopReason>, PlanError> {
        let sequence = p.plan.sequence;
        let n_replayed = p.replay.as_ref().map_or(0, |r| r.step_seconds.len());
        if p.replay.is_some() && !p.last_recorded && layout.summary.n_drawn != n_replayed {
            // A finished segment goes on past its recorded end only when the record is not this
            // run's (design_loop refuses one that would end before it).
            return Err(PlanError::ResumeMismatch {
                step: self.record.step_seconds.len() + n_replayed,
                reason: format!(
                    "segment {sequence} goes on past its {n_replayed} recorded steps, but the \
                     record continues with the next segment"
                ),
            });
        }
        let n_before = self.record.placed.len();
        let offset = self.record.step_seconds.len();
        if let Some(steps) = checkpointed {
            self.checkpointed_steps = offset + steps;
        }
        self.record.add_segment(
            self.stones,
            p.plan.ring,
            &layout.placed,
            &rejected,
            &layout.summary.step_seconds,
        );
        for record in &self.record.placed[n_before..] {
            let stone = &self.stones[record.stone.0 as usize];
            check_in_region(
                stone,
                &record.pose,
                &p.plan,
                self.params.voxel_size,
                self.config.tolerance,
            );
            self.placed_boxes.push(stone.world_aabb(&record.pose));
        }
        let mut report = p.report.clone();
        report.n_placed = layout.summary.n_placed;
        report.n_drawn = layout.summary.n_drawn;
        self.segments.push(report);
        self.sequence += 1;
        let stop = layout.summary.stop;
        if self.record.step_seconds.len() > self.checkpointed_steps
            && stop != StopReason::Interrupted
        {
            // The quarter so far, after each segment that drew since the last checkpoint (its
            // last draws may have placed nothing); an interrupted segment ended with its own.
            self.checkpoint(p.plan.envelope, observer);
        }
        if matches!(
            stop,
            StopReason::StoneBudget | StopReason::DrawBudget | StopReason::Interrupted
        ) {
            return Ok(Some(stop));
        }
        if p.plan.last_of_ring {
            self.ring_done(&p.plan, observer);
        }
        Ok(None)
    }

    /// Reports a ring whose segments have all been planned (`plan` its last): its stones' filling
    /// of the shell up to the top of its stacking region ([`SegmentPlan::envelope`]).
    fn ring_done(&self, plan: &SegmentPlan, observer: &mut dyn PlanObserver) {
        let (ring, s_top) = (plan.ring, plan.ext_s[1]);
        let (n, volume) = self
            .record
            .placed
            .iter()
            .filter(|r| r.layer <= ring)
            .fold((0, 0.0), |(n, v), r| (n + 1, v + self.stones[r.stone.0 as usize].volume()));
        observer.on_message(
            LogLevel::Info,
            &format!(
                "dome ring {}: {n} stones in rings 1–{}, filling ratio {:.3} of the shell up to \
                 s = {s_top:.3} m (the next ring fills the part above this ring's top)",
                ring + 1,
                ring + 1,
                volume / plan.envelope
            ),
        );
    }
}

/// Holds the schedule's premise: every vertex of a stone placed in segment `plan` lies within
/// the segment's extended azimuth range, grown by [`SEGMENT_REGION_SLACK_VOXELS`] and the
/// tolerance (the schedule keeps wave-mates [`SCHEDULE_MARGIN_VOXELS`] voxels and the tolerance
/// apart, so no stone of a wave reaches a wave-mate's). The segment's exact region
/// ([`segment_region`]) holds its settled stones within that up to half the tolerance: a stone
/// beyond is a bug, not an input.
fn check_in_region(
    stone: &Stone,
    pose: &nalgebra::Isometry3<f64>,
    plan: &SegmentPlan,
    tau: f64,
    tolerance: f64,
) {
    for v in stone.mesh.vertices() {
        let p = pose * v;
        let r = p.x.hypot(p.y);
        let slack = (SEGMENT_REGION_SLACK_VOXELS * tau + tolerance) / r;
        if slack >= 1.0 {
            continue;
        }
        let phi = p.y.atan2(p.x);
        let grow = slack.asin();
        assert!(
            phi >= plan.allowed_phi[0] - grow && phi <= plan.allowed_phi[1] + grow,
            "a stone of dome segment {} lies at azimuth {:.3}° outside its region {:.3}°–{:.3}°",
            plan.sequence,
            phi.to_degrees(),
            plan.allowed_phi[0].to_degrees(),
            plan.allowed_phi[1].to_degrees()
        );
    }
}

/// Where [`Run::segment_replay`] reads the record being resumed: the steps, placed stones and
/// rejected draws before the next segment's.
#[derive(Clone, Copy, Debug)]
struct Cursor {
    steps: usize,
    placed: usize,
    rejected: usize,
}

/// A segment ready to plan.
struct Prepared<'m> {
    plan: SegmentPlan,
    /// Its report before planning (no stones placed or drawn).
    report: SegmentReport,
    /// The message that opens the segment.
    header: String,
    /// `None` for a segment without a stacking region.
    body: Option<Body<'m>>,
    /// Its recorded steps, when the run resumes one that planned it.
    replay: Option<SegmentReplay>,
    /// The record being resumed ends within (or with) this segment.
    last_recorded: bool,
}

/// The design loop's inputs of a segment.
struct Body<'m> {
    structure: Structure,
    /// The placed and fictitious stones whose boxes reach the grid.
    neighbours: Vec<PlacedStone<'m>>,
    /// Their solids, in the same order.
    neighbour_solids: Vec<Arc<Solid>>,
    /// The segment's config, without the run's budgets.
    config: PlanConfig,
}

impl Body<'_> {
    /// Plans the segment from `stones` with their kernel cache.
    fn plan(
        &self,
        config: &PlanConfig,
        (stones, kernels, solids): (&[Stone], &KernelCache, &[OnceLock<Arc<Solid>>]),
        settler: Option<&dyn Settler>,
        replay: Option<&SegmentReplay>,
        observer: &mut dyn PlanObserver,
    ) -> Result<Layout, PlanError> {
        let progress = replay.map(SegmentReplay::progress);
        design_loop(
            &self.structure,
            stones,
            &self.neighbours,
            config,
            settler,
            observer,
            progress.as_ref(),
            Shared { kernels, solids, existing_solids: Some(&self.neighbour_solids) },
        )
    }
}

/// What a segment planned on another thread tells [`Run::hand_on`], in its order.
enum Event {
    Step(StepEvent),
    Message(LogLevel, String),
    Checkpoint(Box<SavedCheckpoint>),
    /// The segment polled [`PlanObserver::should_stop`] (before a draw).
    Poll,
    Done(Box<Result<Layout, PlanError>>),
}

/// An owned copy of a segment's checkpoint: its steps so far and its summary.
struct SavedCheckpoint {
    steps: SegmentReplay,
    summary: PlanSummary,
}

/// The observer of a segment planned on another thread: sends its events on; stops when the
/// run has been asked to.
struct Relay<'s> {
    tx: mpsc::Sender<Event>,
    stop: &'s AtomicBool,
}

impl PlanObserver for Relay<'_> {
    fn on_step(&mut self, event: &StepEvent) {
        let _ = self.tx.send(Event::Step(event.clone()));
    }

    fn on_message(&mut self, level: LogLevel, text: &str) {
        let _ = self.tx.send(Event::Message(level, text.to_owned()));
    }

    fn on_checkpoint(&mut self, progress: &Progress<'_>, summary: &PlanSummary) {
        let _ = self.tx.send(Event::Checkpoint(Box::new(SavedCheckpoint {
            steps: SegmentReplay {
                placed: progress.placed.to_vec(),
                rejected: progress.rejected.to_vec(),
                step_seconds: progress.step_seconds.to_vec(),
            },
            summary: summary.clone(),
        })));
    }

    fn should_stop(&mut self) -> bool {
        let _ = self.tx.send(Event::Poll);
        self.stop.load(Ordering::SeqCst)
    }
}

/// Forwards a segment's events with run-wide step and stone counts, the ring as layer and the
/// running filling ratio (against the envelope up to the current ring's stacking top) as density; turns
/// the segment's checkpoints into the quarter's; keeps the segment's rejected draws.
struct SegmentObserver<'a> {
    inner: &'a mut dyn PlanObserver,
    stones: &'a [Stone],
    /// The quarter before this segment.
    before: &'a Record,
    ring: usize,
    stone_volume: f64,
    envelope: f64,
    physics_checked: bool,
    /// The segment's rejected draws, numbered in the segment.
    rejected: Vec<RejectedStep>,
    /// The segment's steps at its last checkpoint.
    checkpointed: Option<usize>,
    /// The run has been asked to stop: the segment's next checkpoint is its last, always made.
    stopping: bool,
}

impl<'a> SegmentObserver<'a> {
    fn new(inner: &'a mut dyn PlanObserver, run: &'a Run<'_>, plan: &SegmentPlan) -> Self {
        SegmentObserver {
            inner,
            stones: run.stones,
            before: &run.record,
            ring: plan.ring,
            stone_volume: run.record.stone_volume,
            envelope: plan.envelope,
            physics_checked: run.settler.is_some(),
            rejected: Vec::new(),
            checkpointed: None,
            stopping: false,
        }
    }
}

impl PlanObserver for SegmentObserver<'_> {
    fn on_step(&mut self, event: &StepEvent) {
        match event.rejected {
            None => self.stone_volume += self.stones[event.stone.0 as usize].volume(),
            Some(reason) => {
                self.rejected.push(RejectedStep { step: event.step, stone: event.stone, reason });
            }
        }
        let mut event = event.clone();
        event.step += self.before.step_seconds.len();
        event.n_placed += self.before.placed.len();
        event.layer = self.ring;
        event.density = if self.envelope > 0.0 { self.stone_volume / self.envelope } else { 0.0 };
        self.inner.on_step(&event);
    }

    fn on_message(&mut self, level: LogLevel, text: &str) {
        self.inner.on_message(level, text);
    }

    fn wants_checkpoint(&mut self) -> bool {
        self.inner.wants_checkpoint()
    }

    fn on_checkpoint(&mut self, progress: &Progress<'_>, _summary: &PlanSummary) {
        // A segment planned beside others reaches here through its relay, which always wants
        // one; the quarter's copy is made only when the run's observer wants it. A segment's
        // end makes the quarter's checkpoint anyway when the last one it took is older.
        if !self.stopping && !self.inner.wants_checkpoint() {
            return;
        }
        let mut quarter = self.before.clone();
        quarter.add_segment(
            self.stones,
            self.ring,
            progress.placed,
            progress.rejected,
            progress.step_seconds,
        );
        let summary = quarter.summary(StopReason::Interrupted, self.envelope, self.physics_checked);
        self.inner.on_checkpoint(&quarter.progress(), &summary);
        self.checkpointed = Some(progress.step_seconds.len());
    }

    fn should_stop(&mut self) -> bool {
        self.stopping = self.inner.should_stop();
        self.stopping
    }
}

mod full;
pub use full::{Quarter, QuarterImage, WholeDome, mirror_image, whole_dome};

#[cfg(test)]
mod tests;
