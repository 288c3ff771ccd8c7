//! The paper's dome, planned segment by segment (METHOD.md, "The structures of the paper" → Dome).
//!
//! # Geometry (world frame: metres, z up, the dome's axis is the z axis)
//!
//! The inner surface is the *sphere-cone* of radius `R` ([`DomeParams::inner_radius`]): the sphere
//! of radius `R` centred on the ground at the axis, from the ground up to elevation `e`
//! ([`DomeParams::transition_elevation_deg`], where the inclination of the sphere is `90° − e`),
//! then the tangent cone of constant inclination `90° − e` up to its apex at `z = R / sin e`.
//! It is the convex hull of the ball of radius `R` and the apex. The outer surface is the
//! sphere-cone of radius `R + t` (`t` = [`DomeParams::thickness`]): on the spherical and the
//! conical part it is the inner surface offset by `t` along the normal; only the apex stays sharp
//! (`z = (R + t) / sin e`) instead of rounded.
//!
//! Points of the shell are located by orthogonal *shell coordinates* relative to the
//! mid-surface (the sphere-cone of radius `ρ = R + t/2`), in the meridian half-plane
//! `(r, z)`, `r = √(x² + y²)`:
//! * `s`, the **meridian coordinate**: arc length along the mid-curve from the ground
//!   (`s = ρ·θ` on the spherical part, θ the elevation seen from the centre; `s = ρ·e + u` on the
//!   conical part, `u` the distance along the cone line from the tangent circle);
//! * `w`, the **normal offset** from the mid-surface (`−t/2` on the inner, `+t/2` on the outer
//!   surface);
//! * `φ = atan2(y, x)`, the **azimuth**, counter-clockwise seen from above (from +x towards +y).
//!
//! The shell is exactly `{z ≥ 0, |w| ≤ t/2}`; the quarter planned here is `0 ≤ φ ≤ 90°`.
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
use std::path::PathBuf;

use cairn_voxel::{BitGrid, GridSpec, Shape, rasterize_surface, rasterize_trimesh};
use nalgebra::{Isometry3, Point3};

use crate::design_space::DesignSpace;
use crate::error::{Parameter, PlanError};
use crate::mesh::{Aabb, TriMesh};
use crate::observer::{LogLevel, PlanObserver, StepEvent};
use crate::plan::{
    DrawMode, Layout, PlacedRecord, PlanConfig, PlanSummary, StopReason, plan_among,
};
use crate::settle::{Ground, PlacedStone, Settler};
use crate::stone::{Stone, StoneId};
use crate::structure::{Completion, Structure, positive};

/// Parameters of the dome (METHOD.md defaults in brackets, [`Default`] gives them). Lengths in
/// metres, angles in degrees.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DomeParams {
    /// `R`: radius of the inner sphere, centred on the ground at the axis, metres [1.0; span 2 m].
    pub inner_radius: f64,
    /// `e`: elevation at which the inner sphere turns into the tangent cone, degrees, in (0, 90]
    /// [30: z = R·sin 30° = 0.5 m, r = 0.866 m; the cone has a constant 60° inclination and its
    /// apex at z = R / sin e = 2.0 m].
    pub transition_elevation_deg: f64,
    /// `t`: wall thickness, metres: the outer surface is the inner one offset by `t` along the
    /// normal [0.4].
    pub thickness: f64,
    /// Width of a segment along the mid-surface, at its ring's mid height, metres [0.4].
    pub segment_width: f64,
    /// Height of a ring along the meridian of the mid-surface (arc length), metres [0.3].
    pub segment_height: f64,
    /// How far each segment's stacking region extends beyond it, along the mid-surface, on both
    /// sides in width and below and above in height, metres [0.2].
    pub extension: f64,
    /// Voxel size τ of every segment's grid, metres [0.01].
    pub voxel_size: f64,
    /// Plan at most this many rings from the ground up; `None` plans up to the apex.
    pub max_rings: Option<usize>,
    /// A segment is finished after this many consecutive drawn stones fail to be placed in it
    /// (its `max_consecutive_failures`) [default 30].
    pub segment_patience: usize,
}

impl Default for DomeParams {
    fn default() -> Self {
        DomeParams {
            inner_radius: 1.0,
            transition_elevation_deg: 30.0,
            thickness: 0.4,
            segment_width: 0.4,
            segment_height: 0.3,
            extension: 0.2,
            voxel_size: 0.01,
            max_rings: None,
            segment_patience: 30,
        }
    }
}

impl DomeParams {
    /// Height of the inner surface's apex above the ground, `R / sin e`, metres.
    pub fn inner_apex_height(&self) -> f64 {
        self.inner_radius / self.transition_elevation_deg.to_radians().sin()
    }

    /// The meridian coordinate `s` of the outer apex, the top of the shell, metres (see the
    /// module documentation).
    pub fn meridian_top(&self) -> f64 {
        Geometry::new(self).s_max
    }

    /// Number of rings up to the apex (ignoring [`DomeParams::max_rings`]).
    pub fn ring_count(&self) -> usize {
        Geometry::new(self).ring_count(self.segment_height, self.voxel_size)
    }

    /// Volume of the quarter shell (0° ≤ φ ≤ 90°, `z ≥ 0`, `|w| ≤ t/2`) below the meridian
    /// coordinate `s_top`, cubic metres, computed exactly (no discretisation of the surfaces).
    /// `s_top ≥` [`DomeParams::meridian_top`] gives the whole quarter shell.
    pub fn envelope_volume(&self, s_top: f64) -> f64 {
        Geometry::new(self).envelope(s_top)
    }

    /// The dome's fixed ground for the physics checks: the ground plane z = 0 its sphere is
    /// centred on.
    pub fn ground(&self) -> Ground {
        Ground { plane_z: Some(0.0), meshes: Vec::new() }
    }

    /// Checks every parameter (what [`plan_dome`] checks first).
    ///
    /// # Errors
    /// [`PlanError::InvalidParameter`] naming the first impossible one.
    pub fn validate(&self) -> Result<(), PlanError> {
        positive(Parameter::DomeInnerRadius, self.inner_radius)?;
        positive(Parameter::DomeThickness, self.thickness)?;
        positive(Parameter::DomeSegmentWidth, self.segment_width)?;
        positive(Parameter::DomeSegmentHeight, self.segment_height)?;
        positive(Parameter::VoxelSize, self.voxel_size)?;
        let e = self.transition_elevation_deg;
        if !(e.is_finite() && e > 0.0 && e <= 90.0) {
            return Err(PlanError::InvalidParameter {
                parameter: Parameter::DomeTransitionElevation,
                reason: format!("must lie in (0, 90] degrees, got {e}"),
            });
        }
        if !(self.extension.is_finite() && self.extension >= 0.0) {
            return Err(PlanError::InvalidParameter {
                parameter: Parameter::DomeExtension,
                reason: format!("must be zero or positive, got {}", self.extension),
            });
        }
        if self.segment_patience == 0 {
            return Err(PlanError::InvalidParameter {
                parameter: Parameter::DomeSegmentPatience,
                reason: "must be at least 1".into(),
            });
        }
        if self.voxel_size * 2.0 > self.thickness {
            return Err(PlanError::InvalidParameter {
                parameter: Parameter::VoxelSize,
                reason: format!(
                    "{} m is more than half the dome's thickness ({} m)",
                    self.voxel_size, self.thickness
                ),
            });
        }
        if self.max_rings == Some(0) {
            return Err(PlanError::InvalidParameter {
                parameter: Parameter::DomeMaxRings,
                reason: "must be at least 1".into(),
            });
        }
        Ok(())
    }
}

/// A vertical mirror plane through the dome's axis bounding the quarter.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum MirrorPlane {
    /// φ = 0°: the x-z plane; the mirror image of (x, y, z) is (x, −y, z).
    Phi0,
    /// φ = 90°: the y-z plane; the mirror image of (x, y, z) is (−x, y, z).
    Phi90,
}

impl MirrorPlane {
    /// The mirror image of a world point (metres).
    pub fn reflect(self, p: &Point3<f64>) -> Point3<f64> {
        match self {
            MirrorPlane::Phi0 => Point3::new(p.x, -p.y, p.z),
            MirrorPlane::Phi90 => Point3::new(-p.x, p.y, p.z),
        }
    }

    /// The plane's azimuth, degrees.
    pub fn azimuth_deg(self) -> f64 {
        match self {
            MirrorPlane::Phi0 => 0.0,
            MirrorPlane::Phi90 => 90.0,
        }
    }
}

/// A fictitious neighbour: the mirror image of a real placed stone across a [`MirrorPlane`].
#[derive(Clone, Debug)]
pub struct MirroredStone {
    /// Index of the real stone in [`DomeLayout::layout`]'s `placed`.
    pub source: usize,
    /// The plane it is mirrored across.
    pub plane: MirrorPlane,
    /// The reflected stone, built with [`Stone::from_mesh`] from the reflected world mesh
    /// (triangle winding flipped so it stays outward); its id is the stock's size plus its index
    /// in [`DomeLayout::mirrored`].
    pub stone: Stone,
    /// World from the reflected stone's canonical frame (metres): `pose * stone.mesh` is the
    /// mirror image of the real stone's world mesh.
    pub pose: Isometry3<f64>,
}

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
/// The result depends only on the inputs and the seed, not on the thread count.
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
        placed: Vec::new(),
        placed_boxes: Vec::new(),
        mirrored: Vec::new(),
        mirrored_boxes: Vec::new(),
        n_mirrored_sources: 0,
        segments: Vec::new(),
        step_seconds: Vec::new(),
        counts: [0; 3],
        stone_volume: 0.0,
        top_z: 0.0,
        peak_grid_voxels: 0,
        sequence: 0,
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
            if config.max_stones.is_some_and(|max| run.placed.len() >= max) {
                stop = StopReason::StoneBudget;
                break 'rings;
            }
            let segment_stop = run.plan_segment(plan, envelope_now, observer)?;
            if segment_stop == StopReason::StoneBudget {
                stop = StopReason::StoneBudget;
                break 'rings;
            }
        }
        run.mirror_new_stones()?;
        observer.on_message(
            LogLevel::Info,
            &format!(
                "dome ring {}: {} stones placed so far, filling ratio {:.3}",
                ring + 1,
                run.placed.len(),
                run.stone_volume / envelope_now
            ),
        );
    }
    let rings = run.segments.last().map_or(0, |s| s.ring + 1);
    let envelope_volume = geo.envelope(envelope_top);
    let filling_ratio =
        if envelope_volume > 0.0 { run.stone_volume / envelope_volume } else { 0.0 };
    let summary = PlanSummary {
        n_drawn: run.step_seconds.len(),
        n_placed: run.placed.len(),
        n_no_feasible: run.counts[0],
        n_not_stable: run.counts[1],
        n_physics_rejected: run.counts[2],
        physics_checked: settler.is_some(),
        stop,
        top_z: run.top_z,
        stone_volume: run.stone_volume,
        structure_volume: envelope_volume,
        density: filling_ratio,
        step_seconds: run.step_seconds,
        closed: None,
    };
    Ok(DomeLayout {
        layout: Layout { placed: run.placed, summary },
        segments: run.segments,
        mirrored: run.mirrored,
        rings,
        envelope_top,
        envelope_volume,
        filling_ratio,
        peak_grid_voxels: run.peak_grid_voxels,
    })
}

/// The mirror image of a stone at a world pose across `plane`: a new [`Stone`] built from the
/// reflected world mesh (winding flipped), with `id`, and its pose (world from its canonical
/// frame). `pose * mesh` of the result is the reflection of `stone_pose * stone.mesh`.
///
/// # Errors
/// [`PlanError::InvalidParameter`] if the reflected mesh cannot be made a stone (it always can
/// for a valid stone and a finite pose).
pub fn mirror_stone(
    stone: &Stone,
    stone_pose: &Isometry3<f64>,
    plane: MirrorPlane,
    id: StoneId,
) -> Result<(Stone, Isometry3<f64>), PlanError> {
    let vertices = stone.mesh.vertices().iter().map(|v| plane.reflect(&(stone_pose * v))).collect();
    let triangles = stone.mesh.triangles().iter().map(|&[a, b, c]| [a, c, b]).collect();
    let name = format!(
        "{}_mirror_{}",
        stone.name,
        match plane {
            MirrorPlane::Phi0 => "phi0",
            MirrorPlane::Phi90 => "phi90",
        }
    );
    let source: PathBuf = stone.source.clone();
    let mirrored = Stone::from_mesh(id, name, source, 1.0, TriMesh { vertices, triangles })
        .map_err(|err| PlanError::InvalidParameter {
            parameter: Parameter::Stones,
            reason: format!("cannot mirror stone {}: {err}", stone.id.0),
        })?;
    let pose = mirrored.canonical_from_file.inverse();
    Ok((mirrored, pose))
}

/// The shell's analytic geometry (see the module documentation).
#[derive(Clone, Copy, Debug)]
struct Geometry {
    rho_in: f64,
    rho_out: f64,
    rho_mid: f64,
    half_t: f64,
    e: f64,
    sin_e: f64,
    cos_e: f64,
    /// Meridian coordinate of the outer apex.
    s_max: f64,
}

impl Geometry {
    fn new(params: &DomeParams) -> Geometry {
        let e = params.transition_elevation_deg.to_radians();
        let (sin_e, cos_e) = e.sin_cos();
        let rho_in = params.inner_radius;
        let rho_out = params.inner_radius + params.thickness;
        let rho_mid = params.inner_radius + params.thickness / 2.0;
        Geometry {
            rho_in,
            rho_out,
            rho_mid,
            half_t: params.thickness / 2.0,
            e,
            sin_e,
            cos_e,
            s_max: rho_mid * e + rho_out * cos_e / sin_e,
        }
    }

    fn ring_count(&self, height: f64, tau: f64) -> usize {
        // A last sliver thinner than a voxel joins the ring below.
        (((self.s_max - tau) / height).ceil() as usize).max(1)
    }

    /// `(s, w)` of a point of the meridian half-plane `(r ≥ 0, z)`.
    fn shell_coords(&self, r: f64, z: f64) -> (f64, f64) {
        let u = -r * self.sin_e + z * self.cos_e;
        if u <= 0.0 {
            (self.rho_mid * z.atan2(r), r.hypot(z) - self.rho_mid)
        } else {
            (self.rho_mid * self.e + u, r * self.cos_e + z * self.sin_e - self.rho_mid)
        }
    }

    /// The meridian point `(r, z)` at `(s, w)`; beyond the apex of the offset line, the apex.
    fn meridian_point(&self, s: f64, w: f64) -> (f64, f64) {
        let rho = self.rho_mid + w;
        let s_break = self.rho_mid * self.e;
        if s <= s_break {
            let theta = s / self.rho_mid;
            (rho * theta.cos(), rho * theta.sin())
        } else {
            let u = (s - s_break).min(rho * self.cos_e / self.sin_e);
            ((rho * self.cos_e - u * self.sin_e).max(0.0), rho * self.sin_e + u * self.cos_e)
        }
    }

    fn mid_radius(&self, s: f64) -> f64 {
        self.meridian_point(s, 0.0).0
    }

    /// Exact volume of the quarter shell below `s_top`.
    fn envelope(&self, s_top: f64) -> f64 {
        let s_break = self.rho_mid * self.e;
        let theta = (s_top / self.rho_mid).clamp(0.0, self.e);
        let sphere = (self.rho_out.powi(3) - self.rho_in.powi(3)) / 3.0 * theta.sin();
        let u_top = s_top - s_break;
        let cone = if u_top > 0.0 {
            // ∫ dw ∫_0^U ((ρ+w)cos e − u sin e) du, U = min(u_top, (ρ+w) cot e): a quadratic in w
            // on each side of the kink, so Simpson's rule on the two pieces is exact.
            let f = |w: f64| {
                let rho = self.rho_mid + w;
                let big_u = u_top.min(rho * self.cos_e / self.sin_e);
                rho * self.cos_e * big_u - big_u * big_u * self.sin_e / 2.0
            };
            let simpson = |a: f64, b: f64| (b - a) / 6.0 * (f(a) + 4.0 * f((a + b) / 2.0) + f(b));
            let kink =
                (u_top * self.sin_e / self.cos_e - self.rho_mid).clamp(-self.half_t, self.half_t);
            simpson(-self.half_t, kink) + simpson(kink, self.half_t)
        } else {
            0.0
        };
        FRAC_PI_2 * (sphere + cone)
    }
}

/// The inner solid (the sphere-cone of radius `rho`) as a [`Shape`] for the guiding surface.
struct SphereCone {
    rho: f64,
    sin_e: f64,
    cos_e: f64,
}

impl Shape for SphereCone {
    fn signed_distance(&self, p: &Point3<f64>) -> f64 {
        let r = p.x.hypot(p.y);
        let u = -r * self.sin_e + p.z * self.cos_e;
        if u <= 0.0 {
            r.hypot(p.z) - self.rho
        } else if u < self.rho * self.cos_e / self.sin_e {
            r * self.cos_e + p.z * self.sin_e - self.rho
        } else {
            r.hypot(p.z - self.rho / self.sin_e)
        }
    }

    fn aabb(&self) -> (Point3<f64>, Point3<f64>) {
        (
            Point3::new(-self.rho, -self.rho, -self.rho),
            Point3::new(self.rho, self.rho, self.rho / self.sin_e),
        )
    }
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
    placed: Vec<PlacedRecord>,
    placed_boxes: Vec<Aabb>,
    mirrored: Vec<MirroredStone>,
    mirrored_boxes: Vec<Aabb>,
    /// Real stones `0..n_mirrored_sources` have been mirrored.
    n_mirrored_sources: usize,
    segments: Vec<SegmentReport>,
    step_seconds: Vec<f64>,
    counts: [usize; 3],
    stone_volume: f64,
    top_z: f64,
    peak_grid_voxels: usize,
    sequence: u64,
}

fn world_aabb(stone: &Stone, pose: &Isometry3<f64>) -> Aabb {
    let points: Vec<Point3<f64>> = stone.mesh.vertices().iter().map(|v| pose * v).collect();
    Aabb::of_points(&points).expect("a closed mesh has vertices")
}

fn boxes_meet(a: &Aabb, lo: &Point3<f64>, hi: &Point3<f64>) -> bool {
    a.min.x <= hi.x
        && a.max.x >= lo.x
        && a.min.y <= hi.y
        && a.max.y >= lo.y
        && a.min.z <= hi.z
        && a.max.z >= lo.z
}

/// SplitMix64 of the run's seed and a segment's sequence number.
fn segment_seed(seed: u64, sequence: u64) -> u64 {
    let mut z = seed ^ sequence.wrapping_add(1).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl Run<'_> {
    /// Mirrors every real stone not mirrored yet across both planes.
    fn mirror_new_stones(&mut self) -> Result<(), PlanError> {
        while self.n_mirrored_sources < self.placed.len() {
            let source = self.n_mirrored_sources;
            let record = &self.placed[source];
            let stone = &self.stones[record.stone.0 as usize];
            for plane in [MirrorPlane::Phi0, MirrorPlane::Phi90] {
                let id = StoneId((self.stones.len() + self.mirrored.len()) as u32);
                let (mirror, pose) = mirror_stone(stone, &record.pose, plane, id)?;
                self.mirrored_boxes.push(world_aabb(&mirror, &pose));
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
        let margin = nalgebra::Vector3::repeat(tau);
        let (lo_m, hi_m) = (lo - margin, hi + margin);
        let mut neighbours: Vec<PlacedStone<'_>> = Vec::new();
        for (record, bounds) in self.placed.iter().zip(&self.placed_boxes) {
            if boxes_meet(bounds, &lo_m, &hi_m) {
                neighbours.push(PlacedStone {
                    stone: &self.stones[record.stone.0 as usize],
                    pose: record.pose,
                });
            }
        }
        for (mirror, bounds) in self.mirrored.iter().zip(&self.mirrored_boxes) {
            if boxes_meet(bounds, &lo_m, &hi_m) {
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
        self.sequence += 1;
        if base_k == nz {
            self.segments.push(report);
            return Ok(StopReason::Complete);
        }
        let base_z = spec.origin.z + base_k as f64 * tau;
        let structure = Structure {
            kind: "dome",
            space: DesignSpace::new(ground, boundary, guide),
            ground: Ground { plane_z: Some(0.0), meshes: Vec::new() },
            layers: Vec::new(),
            slice_area: region_count.iter().map(|&n| n as f64 * tau * tau).collect(),
            base_z,
            completion: Completion::Filled,
        };
        let mut seg_config = self.config.clone();
        seg_config.draw = DrawMode::WithReplacement;
        seg_config.seed = report.seed;
        seg_config.max_consecutive_failures = self.params.segment_patience;
        seg_config.layer_patience = self.params.segment_patience;
        seg_config.max_stones =
            self.config.max_stones.map(|max| max.saturating_sub(self.placed.len()));
        let mut wrapped = SegmentObserver {
            inner: observer,
            stones: self.stones,
            step_offset: self.step_seconds.len(),
            placed_offset: self.placed.len(),
            ring: plan.ring,
            stone_volume: self.stone_volume,
            envelope: envelope_now,
        };
        let layout = plan_among(
            &structure,
            self.stones,
            &neighbours,
            &seg_config,
            self.settler,
            &mut wrapped,
        )?;
        drop(neighbours);
        let step_offset = self.step_seconds.len();
        report.n_placed = layout.summary.n_placed;
        report.n_drawn = layout.summary.n_drawn;
        self.counts[0] += layout.summary.n_no_feasible;
        self.counts[1] += layout.summary.n_not_stable;
        self.counts[2] += layout.summary.n_physics_rejected;
        self.step_seconds.extend(&layout.summary.step_seconds);
        for mut record in layout.placed {
            record.step += step_offset;
            record.layer = plan.ring;
            let stone = &self.stones[record.stone.0 as usize];
            let bounds = world_aabb(stone, &record.pose);
            self.top_z = self.top_z.max(bounds.max.z);
            self.stone_volume += stone.volume();
            self.placed_boxes.push(bounds);
            self.placed.push(record);
        }
        self.segments.push(report);
        Ok(layout.summary.stop)
    }
}

/// Forwards a segment's events with run-wide step and stone counts, the ring as layer and the
/// running filling ratio (against the envelope up to the current ring's top) as density.
struct SegmentObserver<'a> {
    inner: &'a mut dyn PlanObserver,
    stones: &'a [Stone],
    step_offset: usize,
    placed_offset: usize,
    ring: usize,
    stone_volume: f64,
    envelope: f64,
}

impl PlanObserver for SegmentObserver<'_> {
    fn on_step(&mut self, event: &StepEvent) {
        if event.rejected.is_none() {
            self.stone_volume += self.stones[event.stone.0 as usize].volume();
        }
        let mut event = event.clone();
        event.step += self.step_offset;
        event.n_placed += self.placed_offset;
        event.layer = self.ring;
        event.density = if self.envelope > 0.0 { self.stone_volume / self.envelope } else { 0.0 };
        self.inner.on_step(&event);
    }

    fn on_message(&mut self, level: LogLevel, text: &str) {
        self.inner.on_message(level, text);
    }
}

#[cfg(test)]
mod tests;
