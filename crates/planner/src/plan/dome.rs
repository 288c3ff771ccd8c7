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
//! Rings are planned from the ground up. In each ring the regular segments are planned
//! **clockwise seen from above** (from φ = 90° towards φ = 0°, decreasing φ); then every real
//! stone placed so far is mirrored across the planes φ = 0° (the x-z plane, `y → −y`) and
//! φ = 90° (the y-z plane, `x → −x`) into fictitious neighbours, and the converging segment on
//! φ = 0° is planned, then the one on φ = 90°. A converging segment's grid straddles its plane
//! (`[−Δ/2 − ext, Δ/2 + ext]` about it) so the mirrored stones beyond it are part of G and held
//! fixed in the physical check, but its stacking region keeps only the half on the quarter's side
//! (the plane is boundary): real stones never cross the planes, so the quarter stays a quarter
//! and a stone never meets its own mirror image. In a full dome the converging segment is the
//! ring's last, closed between stones on both sides; by symmetry its stones on the far side are
//! the mirror images of those on the near side, which the plane-as-boundary stands in for.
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

use cairn_voxel::{BitGrid, GridSpec, rasterize_surface, rasterize_trimesh};
use nalgebra::Point3;

use super::{
    DrawMode, Layout, PlacedRecord, PlanConfig, PlanSummary, Progress, RejectedStep, StopReason,
    design_loop,
};
use crate::design_space::DesignSpace;
use crate::error::{Parameter, PlanError};
use crate::mesh::Aabb;
use crate::observer::{LogLevel, PlanObserver, RejectReason, StepEvent};
use crate::settle::{PlacedStone, Settler};
use crate::stone::{Stone, StoneId};
use crate::structure::dome::{
    DomeParams, Geometry, MirrorPlane, MirroredStone, SphereCone, mirror_stone,
};
use crate::structure::{Completion, Structure};

/// What happened in one segment.
#[derive(Clone, Debug, PartialEq)]
pub struct SegmentReport {
    /// Ring, 0 at the ground.
    pub ring: usize,
    /// Position in the ring's planning order (regular segments clockwise, then the converging
    /// segments on φ = 0° and φ = 90°).
    pub index: usize,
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
/// The result depends only on the inputs and the seed, not on the thread count. When the
/// observer asks to stop ([`PlanObserver::should_stop`], polled before each draw), the run ends
/// with [`StopReason::Interrupted`] and the stones placed so far. The observer gets a checkpoint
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
    let ring_s = |ring: usize| {
        let s0 = ring as f64 * params.segment_height;
        let s1 = if ring + 1 == n_rings_total {
            geo.s_max
        } else {
            ((ring + 1) as f64 * params.segment_height).min(geo.s_max)
        };
        [s0, s1]
    };
    let envelope_top = ring_s(n_rings - 1)[1];
    observer.on_message(
        LogLevel::Info,
        &format!(
            "dome: {n_rings} of {n_rings_total} rings, shell top at s = {:.3} m, planned to s = {envelope_top:.3} m",
            geo.s_max
        ),
    );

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
        n_mirrored_sources: 0,
        segments: Vec::new(),
        peak_grid_voxels: 0,
        sequence: 0,
        replay,
        checkpointed_steps: replay.map_or(0, |r| r.step_seconds.len()),
    };
    let mut stop = StopReason::Complete;
    'rings: for ring in 0..n_rings {
        let [s0, s1] = ring_s(ring);
        let s_hi = if ring + 1 == n_rings { s1 } else { (s1 + params.extension).min(geo.s_max) };
        let ext_s = [s0 - params.extension, s_hi];
        let r_mid = geo.mid_radius((s0 + s1) / 2.0);
        let n_parts = ((r_mid * FRAC_PI_2 / params.segment_width).round() as usize).max(1);
        let delta = FRAC_PI_2 / n_parts as f64;
        let phi_ext =
            if r_mid > 1e-9 { (params.extension / r_mid).min(FRAC_PI_2) } else { FRAC_PI_2 };
        let envelope_now = geo.envelope(s1);
        let mut plans = Vec::new();
        for m in (0..n_parts - 1).rev() {
            let phi = [delta / 2.0 + m as f64 * delta, delta / 2.0 + (m + 1) as f64 * delta];
            plans.push(SegmentPlan {
                ring,
                index: plans.len(),
                converging: None,
                s: [s0, s1],
                ext_s,
                phi,
                allowed_phi: [(phi[0] - phi_ext).max(0.0), (phi[1] + phi_ext).min(FRAC_PI_2)],
                grid_phi: [(phi[0] - phi_ext).max(0.0), (phi[1] + phi_ext).min(FRAC_PI_2)],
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
                ring,
                index: plans.len(),
                converging: Some(plane),
                s: [s0, s1],
                ext_s,
                phi,
                allowed_phi: [(c - half).max(0.0), (c + half).min(FRAC_PI_2)],
                grid_phi: [c - half, c + half],
            });
        }
        for plan in &plans {
            if plan.converging.is_some() {
                run.mirror_new_stones()?;
            }
            if config.max_stones.is_some_and(|max| run.record.placed.len() >= max) {
                stop = StopReason::StoneBudget;
                break 'rings;
            }
            if config.max_draws.is_some_and(|max| run.record.step_seconds.len() >= max) {
                stop = StopReason::DrawBudget;
                break 'rings;
            }
            let segment_stop = run.plan_segment(plan, envelope_now, observer)?;
            if run.record.step_seconds.len() > run.checkpointed_steps
                && segment_stop != StopReason::Interrupted
            {
                // The quarter so far, after each segment that drew since the last checkpoint
                // (its last draws may have placed nothing); an interrupted segment ended with
                // its own.
                run.checkpoint(envelope_now, observer);
            }
            if matches!(
                segment_stop,
                StopReason::StoneBudget | StopReason::DrawBudget | StopReason::Interrupted
            ) {
                stop = segment_stop;
                break 'rings;
            }
        }
        run.mirror_new_stones()?;
        observer.on_message(
            LogLevel::Info,
            &format!(
                "dome ring {}: {} stones placed so far, filling ratio {:.3}",
                ring + 1,
                run.record.placed.len(),
                run.record.stone_volume / envelope_now
            ),
        );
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

/// One segment to plan: its own range and its extended stacking region.
#[derive(Clone, Debug)]
struct SegmentPlan {
    ring: usize,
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

impl Run<'_> {
    /// Hands the observer the quarter so far ([`PlanObserver::on_checkpoint`]), its summary
    /// against the envelope `envelope` (up to the current ring).
    fn checkpoint(&mut self, envelope: f64, observer: &mut dyn PlanObserver) {
        let summary =
            self.record.summary(StopReason::Interrupted, envelope, self.settler.is_some());
        observer.on_checkpoint(&self.record.progress(), &summary);
        self.checkpointed_steps = self.record.step_seconds.len();
    }

    /// The recorded steps of the segment with sequence number `sequence` of ring `ring`, when
    /// the run resumes one that planned it: the next `n` steps of the record, where `n` is the
    /// segment's count.
    fn segment_replay(
        &self,
        sequence: u64,
        ring: usize,
    ) -> Result<Option<SegmentReplay>, PlanError> {
        let Some(progress) = self.replay else { return Ok(None) };
        let Some(&n) = progress.segment_steps.get(sequence as usize) else { return Ok(None) };
        let offset = self.record.step_seconds.len();
        let end = offset + n;
        let mismatch = |reason: String| PlanError::ResumeMismatch { step: offset, reason };
        let placed: Vec<PlacedRecord> = progress
            .placed
            .get(self.record.placed.len()..)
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
            .get(self.record.rejected.len()..)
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
        Ok(Some(SegmentReplay { placed, rejected, step_seconds }))
    }

    /// Mirrors every real stone not mirrored yet across both planes.
    fn mirror_new_stones(&mut self) -> Result<(), PlanError> {
        while self.n_mirrored_sources < self.record.placed.len() {
            let source = self.n_mirrored_sources;
            let record = &self.record.placed[source];
            let stone = &self.stones[record.stone.0 as usize];
            for plane in [MirrorPlane::Phi0, MirrorPlane::Phi90] {
                let id = StoneId((self.stones.len() + self.mirrored.len()) as u32);
                let (mirror, pose) = mirror_stone(stone, &record.pose, plane, id)?;
                self.mirrored_boxes.push(mirror.world_aabb(&pose));
                self.mirrored.push(MirroredStone { source, plane, stone: mirror, pose });
            }
            self.n_mirrored_sources += 1;
        }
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

    fn plan_segment(
        &mut self,
        plan: &SegmentPlan,
        envelope_now: f64,
        observer: &mut dyn PlanObserver,
    ) -> Result<StopReason, PlanError> {
        let geo = *self.geo;
        let tau = self.params.voxel_size;
        let spec = self.segment_grid(plan)?;
        let [nx, ny, nz] = spec.dims;
        self.peak_grid_voxels = self.peak_grid_voxels.max(spec.n_voxels());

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
        let mut neighbours: Vec<PlacedStone<'_>> = Vec::new();
        for (record, bounds) in self.record.placed.iter().zip(&self.placed_boxes) {
            if bounds.intersects(&reach) {
                neighbours.push(PlacedStone {
                    stone: &self.stones[record.stone.0 as usize],
                    pose: record.pose,
                });
            }
        }
        for (mirror, bounds) in self.mirrored.iter().zip(&self.mirrored_boxes) {
            if bounds.intersects(&reach) {
                neighbours.push(PlacedStone { stone: &mirror.stone, pose: mirror.pose });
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
        let mut report = SegmentReport {
            ring: plan.ring,
            index: plan.index,
            converging: plan.converging,
            azimuth_deg: plan.phi.map(f64::to_degrees),
            meridian: plan.s,
            z_range,
            grid_dims: spec.dims,
            seed: segment_seed(self.config.seed, self.sequence),
            n_placed: 0,
            n_drawn: 0,
        };
        observer.on_message(
            LogLevel::Info,
            &format!(
                "dome ring {} segment {}{}: φ {:.1}°–{:.1}°, s {:.3}–{:.3} m, grid {nx}×{ny}×{nz}, {} neighbours",
                plan.ring + 1,
                plan.index + 1,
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
            ),
        );
        let sequence = self.sequence;
        self.sequence += 1;
        let replay = self.segment_replay(sequence, plan.ring)?;
        // A segment is the last of the record when the record ends within it (or with it).
        let last_recorded =
            self.replay.is_some_and(|r| r.segment_steps.len() == sequence as usize + 1);
        if base_k == nz {
            if let Some(replay) = replay.filter(|r| !r.step_seconds.is_empty()) {
                return Err(PlanError::ResumeMismatch {
                    step: self.record.step_seconds.len(),
                    reason: format!(
                        "segment {sequence} has no stacking region but records {} steps",
                        replay.step_seconds.len()
                    ),
                });
            }
            self.record.segment_steps.push(0);
            self.segments.push(report);
            return Ok(StopReason::Complete);
        }
        let base_z = spec.origin.z + base_k as f64 * tau;
        let structure = Structure {
            kind: "dome",
            space: DesignSpace::new(ground, boundary, guide),
            ground: self.params.ground(),
            region: self.params.quarter_region(),
            layers: Vec::new(),
            slice_area: region_count.iter().map(|&n| n as f64 * tau * tau).collect(),
            base_z,
            completion: Completion::Filled,
            formwork: None,
        };
        let mut seg_config = self.config.clone();
        seg_config.draw = DrawMode::WithReplacement;
        seg_config.seed = report.seed;
        // A segment is no construction stage of the dome (the first one has no neighbours yet).
        seg_config.stage_checks = false;
        // A stone that settles across a mirror plane by b overlaps its image in the whole dome
        // by 2b: half the tolerance keeps the mirrored layout within the whole tolerance.
        seg_config.tolerance = self.config.tolerance / 2.0;
        seg_config.max_consecutive_failures = self.params.segment_patience;
        seg_config.layer_patience = self.params.segment_patience;
        seg_config.max_stones =
            self.config.max_stones.map(|max| max.saturating_sub(self.record.placed.len()));
        seg_config.max_draws =
            self.config.max_draws.map(|max| max.saturating_sub(self.record.step_seconds.len()));
        let mut wrapped = SegmentObserver {
            inner: observer,
            stones: self.stones,
            before: &self.record,
            ring: plan.ring,
            stone_volume: self.record.stone_volume,
            envelope: envelope_now,
            physics_checked: self.settler.is_some(),
            rejected: Vec::new(),
            checkpointed: None,
        };
        let replay_progress = replay.as_ref().map(SegmentReplay::progress);
        let layout = design_loop(
            &structure,
            self.stones,
            &neighbours,
            &seg_config,
            self.settler,
            &mut wrapped,
            replay_progress.as_ref(),
        )?;
        let SegmentObserver { rejected, checkpointed, .. } = wrapped;
        drop(neighbours);
        let n_replayed = replay.as_ref().map_or(0, |r| r.step_seconds.len());
        if replay.is_some() && !last_recorded && layout.summary.n_drawn != n_replayed {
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
            plan.ring,
            &layout.placed,
            &rejected,
            &layout.summary.step_seconds,
        );
        for record in &self.record.placed[n_before..] {
            self.placed_boxes.push(self.stones[record.stone.0 as usize].world_aabb(&record.pose));
        }
        report.n_placed = layout.summary.n_placed;
        report.n_drawn = layout.summary.n_drawn;
        self.segments.push(report);
        Ok(layout.summary.stop)
    }
}

/// Forwards a segment's events with run-wide step and stone counts, the ring as layer and the
/// running filling ratio (against the envelope up to the current ring's top) as density; turns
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

    fn on_checkpoint(&mut self, progress: &Progress<'_>, _summary: &PlanSummary) {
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
        self.inner.should_stop()
    }
}

mod full;
pub use full::{Quarter, QuarterImage, WholeDome, mirror_image, whole_dome};

#[cfg(test)]
mod tests;
