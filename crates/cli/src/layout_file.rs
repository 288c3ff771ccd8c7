//! `layout.json`: the blueprint a robot executes. The schema is versioned and documented in the
//! README; these serde types are the format boundary, kept apart from the library types.

use std::path::Path;

use anyhow::Context;
use cairn_planner::{
    LocalVerdict, PlacedRecord, Placement, RejectReason, RejectedStep, Stability, StoneId,
};
use cairn_voxel::PointMetrics;
use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// Schema identifier written into every layout.
pub const LAYOUT_SCHEMA: &str = "cairn.layout";
/// Schema version; bumped on any incompatible change (2: mirror-image stones, `mirrored`; 3:
/// `complete` and the partial blueprint's `resume` state).
pub const LAYOUT_VERSION: u32 = 3;
/// The oldest version this one reads (a version 1 file has no mirrored stones; files before
/// version 3 are complete).
pub const LAYOUT_OLDEST_READ: u32 = 1;

/// The whole file.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct LayoutFile {
    /// Always [`LAYOUT_SCHEMA`].
    pub schema: String,
    /// Always [`LAYOUT_VERSION`] for files this version writes.
    pub version: u32,
    /// False while the run goes on, and for a run that was interrupted or killed: the stones so
    /// far, with the state `cairn plan --resume` continues from in `resume`. Absent (files
    /// before version 3): true.
    #[serde(default = "complete_default")]
    pub complete: bool,
    /// The cairn version that wrote the file.
    pub cairn_version: String,
    /// The seed of the run.
    pub seed: u64,
    /// The config file's path, as given on the command line.
    pub config_path: String,
    /// The folder `mesh` paths are relative to (the config's folder), absolute.
    pub mesh_root: String,
    /// The structure kind.
    pub structure: String,
    /// The voxel size τ of the plan, metres.
    pub voxel_size: f64,
    /// The config as it was used, after defaults and command-line overrides.
    pub config: serde_json::Value,
    /// Placed stones in placement order.
    pub stones: Vec<StoneEntry>,
    /// Run figures.
    pub summary: SummaryEntry,
    /// A partial blueprint's state for `cairn plan --resume`; absent in a complete one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub resume: Option<ResumeEntry>,
}

fn complete_default() -> bool {
    true
}

/// A rigid transform: world = R·(scale·p) + t for a point p of the mesh file.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
pub struct PoseEntry {
    /// t, metres.
    pub position: [f64; 3],
    /// R as a unit quaternion.
    pub orientation: QuaternionEntry,
}

/// A unit quaternion, scalar first.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
pub struct QuaternionEntry {
    /// Scalar part.
    pub w: f64,
    /// i part.
    pub x: f64,
    /// j part.
    pub y: f64,
    /// k part.
    pub z: f64,
}

/// One line of audit.jsonl (`cairn plan --audit`): a placement that stood on fixed supports
/// and settled in place, with the verdict of each assembly test and of the global check.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct AuditEntry {
    /// The draw it belongs to, 0 first (layout.json's `step`).
    pub step: usize,
    /// The drawn stone's id in its stock.
    pub stone_id: u32,
    /// Which of the draw's placements it was, 0 (the optimum) first.
    pub attempt: usize,
    /// The pose judged (where the local check left it), as a pose of its mesh file.
    pub pose: PoseEntry,
    /// Stones in the structure with it.
    pub stones: usize,
    /// Rigid-block equilibrium: the structure with it stands.
    pub equilibrium: bool,
    /// The equilibrium's largest residual over the free stones (fraction of a stone's weight).
    pub residual: f64,
    /// The new stone's support margin in the equilibrium test, millimetres; `null` with no
    /// upward-facing contact.
    pub support_margin_mm: Option<f64>,
    /// Released in rapier with the stones within two contacts of it: every one stays put.
    pub release: bool,
    /// The global check of the whole structure with it, every stone free: it stands.
    pub global: bool,
    /// The global check's largest displacement, metres (for a structure the check gave up on as
    /// fallen, 20 cm out at the defaults, the displacement then).
    pub max_displacement: f64,
    /// The global check's largest final speed, m/s.
    pub max_speed: f64,
    /// The plan placed it.
    pub accepted: bool,
}

/// One placed stone.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct StoneEntry {
    /// Placement order, 0 first.
    pub order: usize,
    /// The stone's id in its stock (index in sorted file order).
    pub stone_id: u32,
    /// The stone's name (file stem).
    pub name: String,
    /// Its mesh file, relative to `mesh_root` (the path as the config gives it).
    pub mesh: String,
    /// Factor from the mesh file's units to metres.
    pub scale: f64,
    /// The stone's mirror image is placed, not the stone: the mesh file's points p are reflected
    /// to (−p_x, p_y, p_z) before the scale and the pose (world = R·(scale·(−p_x, p_y, p_z)) + t).
    /// Written only when true; absent, false.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub mirrored: bool,
    /// In a whole dome: the planned placement this one is the image of, and across which mirror
    /// planes; absent for a planned placement.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub image_of: Option<ImageEntry>,
    /// The final pose (settled, when the local physical check ran).
    pub position: [f64; 3],
    /// The final orientation.
    pub orientation: QuaternionEntry,
    /// The optimised pose before settling: the voxel pose moved by the push-out that clears the
    /// real mesh of every obstacle.
    pub planned: PoseEntry,
    /// The pose at the grid position, whose voxels the search saw (`planned` is within a voxel
    /// of it); absent in files of earlier versions.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub voxel_pose: Option<PoseEntry>,
    /// The layer (0 without layers).
    pub layer: usize,
    /// The design-loop step at which it was placed.
    pub step: usize,
    /// The winning pose index (0–23 with the default 24 poses).
    pub pose_index: usize,
    /// The kernel's minimum-corner voxel.
    pub voxel: [usize; 3],
    /// w1·P_G + w2·P_B + w3·P_U.
    pub objective: f64,
    /// The constraint metrics at the placement.
    pub metrics: MetricsEntry,
    /// The geometric stability test at the placement.
    pub stability: StabilityEntry,
    /// The local physical check; null when it did not run.
    pub physics: Option<PhysicsEntry>,
    /// The assembly test of the finished structure at this stone (null with
    /// `planner.stability = "local"` and for domes).
    #[serde(default)]
    pub assembly: Option<AssemblyEntry>,
    /// How far it would fall straight down if let go at this pose when it is set, onto the
    /// ground and the stones before it, on the real meshes, metres (`cairn check`; at most 0.05);
    /// absent in a partial blueprint and in files of earlier versions.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fall_m: Option<f64>,
}

/// How much margin one stone has in the assembly test of the finished structure.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
pub struct AssemblyEntry {
    /// The help it needs to stand, as a fraction of its weight (0: in equilibrium).
    pub residual: f64,
    /// How far its centre of mass lies inside the polygon of its upward-facing contacts, seen
    /// from above, metres (negative: it leans on a neighbour; null: no upward contact).
    pub support_margin: Option<f64>,
}

/// Where an image placement of a whole dome comes from.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct ImageEntry {
    /// The `order` of the planned placement (in the quarter 0° ≤ φ ≤ 90°).
    pub order: usize,
    /// The mirror planes it is reflected across, `"phi0"` (y → −y) and/or `"phi90"` (x → −x);
    /// across both it is the planned stone turned 180° about the dome's axis, not mirrored.
    pub planes: Vec<String>,
}

/// docs/method.md's metrics at one placement.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
pub struct MetricsEntry {
    /// Stone voxels inside the ground (0 for a valid placement).
    pub overlap_ground: u32,
    /// Stone voxels outside the boundary (0 for a valid placement).
    pub overlap_boundary: u32,
    /// P_G, metres·voxels.
    pub proximity_ground: f64,
    /// P_B.
    pub proximity_boundary: f64,
    /// P_U, null without a guiding surface.
    pub proximity_guide: Option<f64>,
    /// Contacts of the left, right, front and back halves.
    pub contact: [u32; 4],
}

/// ST at one placement.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
pub struct StabilityEntry {
    /// ST = 1.
    pub stable: bool,
    /// d(c, s), metres (null when the contacts span no area).
    pub margin: Option<f64>,
    /// Distinct contact columns.
    pub contacts: usize,
}

/// The local physical check of one stone.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
pub struct PhysicsEntry {
    /// Verdict.
    pub stable: bool,
    /// Final speed, m/s.
    pub final_speed: f64,
    /// Rotation between initial and final orientation, degrees.
    pub rotation_deg: f64,
    /// Displacement of the centre of mass, metres.
    pub displacement: f64,
}

/// Run figures, also printed on stdout.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct SummaryEntry {
    /// Stones drawn.
    pub drawn: usize,
    /// Stones placed.
    pub placed: usize,
    /// Rejections by reason.
    pub rejected: RejectedEntry,
    /// Whether the local physical check ran.
    pub physics_checked: bool,
    /// Why the run stopped.
    pub stop_reason: String,
    /// Highest stone point, metres.
    pub height: f64,
    /// Stone volume, m³.
    pub stone_volume: f64,
    /// Structure volume up to `height`, m³.
    pub structure_volume: f64,
    /// Packing density.
    pub packing_density: f64,
    /// Arches: whether one contact graph joins both bases; null for other structures.
    pub closed: Option<bool>,
    /// Whether the finished structure passes the assembly test (null when it did not run).
    #[serde(default)]
    pub assembly_stands: Option<bool>,
    /// The global check at each construction stage (the end of each layer, an arch's closure),
    /// in order; empty when the stages were not checked (`[physics] global_check` off).
    #[serde(default)]
    pub stages: Vec<StageEntry>,
    /// Energy per m³, dry joints, GJ/m³.
    pub energy_dry_gj_per_m3: f64,
    /// Energy per m³, mortar joints, GJ/m³.
    pub energy_mortar_gj_per_m3: f64,
    /// Median planning time per drawn stone, seconds (varies run to run).
    pub median_step_s: f64,
    /// Total planning time, seconds (varies run to run).
    pub total_s: f64,
    /// The exact validator at the end of the run (`cairn check`): deepest interpenetration of two
    /// stones' real meshes, metres; absent in a partial blueprint (and in early version 1
    /// files).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_overlap_m: Option<f64>,
    /// Farthest reach of a stone out of the structure's boundary, metres.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_boundary_breach_m: Option<f64>,
    /// Deepest reach of a stone into the ground, metres.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_ground_penetration_m: Option<f64>,
    /// Farthest a stone would fall straight down if let go at its pose when it is set, onto the
    /// ground and the stones before it, on the real meshes, metres (`cairn check`; at most 0.05).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_fall_m: Option<f64>,
    /// Stones that would fall farther than the tolerance when let go.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub falls_over_tolerance: Option<usize>,
}

/// The global check of one construction stage: the first `placed` stones, every one free.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct StageEntry {
    /// The layer that ended at this stage, from 1 (1 for a structure without layers).
    pub layer: usize,
    /// Stones in the structure at this stage: placements 0 to `placed − 1`.
    pub placed: usize,
    /// Whether every stone's speed and displacement stayed under the global limits.
    pub stands: bool,
    /// The largest displacement of a stone, metres.
    pub max_displacement: f64,
    /// The largest final speed of a stone, m/s.
    pub max_speed: f64,
    /// The `order` of the stone that moved farthest.
    pub worst: Option<usize>,
}

/// Rejections by reason.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
pub struct RejectedEntry {
    /// No position satisfied overlap, boundary and contacts.
    pub no_feasible_position: usize,
    /// Feasible positions all failed ST.
    pub not_stable: usize,
    /// The local physical check failed.
    pub physics: usize,
    /// ST-stable positions existed, but the real mesh could be cleared at none of them.
    #[serde(default)]
    pub no_exact_position: usize,
    /// The stone settled out of the boundary, into the ground or into a neighbour.
    #[serde(default)]
    pub settled_out_of_place: usize,
    /// The stone stood on fixed supports, but the assembly with it did not stand.
    #[serde(default)]
    pub assembly: usize,
    /// Checking the stone failed (engine error, panic, search over the memory bound): it was set
    /// aside for the rest of the run.
    #[serde(default)]
    pub check_failed: usize,
}

/// What `cairn plan --resume` needs to continue a partial blueprint: the run's identity, the
/// command line's stock flags, and every step so far exactly (floats as their IEEE-754 bits, so
/// the replayed placements are the very ones the run made).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ResumeEntry {
    /// A hash (64-bit FNV-1a, hex) of the cairn version, the config as used, the seed and every
    /// stone of the stock as loaded: a resume with anything else is refused.
    pub fingerprint: String,
    /// The folder the run was started in (`config_path` and a relative `--stones` are relative
    /// to it), absolute.
    pub working_dir: String,
    /// `--seed`, `--stones`, `--scale` and `--strict` as the run was given them.
    pub flags: FlagsEntry,
    /// Wall-clock seconds of every step so far.
    pub step_seconds: Vec<f64>,
    /// The rejected draws in step order.
    pub rejected: Vec<RejectedStepEntry>,
    /// The placed stones in placement order, exactly.
    pub placed: Vec<ExactRecord>,
    /// A dome's: the number of steps of each segment so far, in planning order (entry `n` is
    /// the segment with sequence number `n`, the last one possibly unfinished); they add up to
    /// the steps. Absent for every other structure.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub segment_steps: Vec<usize>,
}

/// The command-line flags of a run that change what is planned.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct FlagsEntry {
    /// `--seed`.
    pub seed: Option<u64>,
    /// `--stones`.
    pub stones: Option<String>,
    /// `--scale`.
    pub scale: Option<f64>,
    /// `--strict`.
    pub strict: bool,
}

/// One rejected draw.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RejectedStepEntry {
    /// The step.
    pub step: usize,
    /// The drawn stone's id in the stock.
    pub stone: u32,
    /// Why it was not placed (`RejectReason::as_str`).
    pub reason: String,
}

/// An isometry's translation and unit quaternion (w, i, j, k), as f64 bits.
pub type PoseBits = [u64; 7];

/// One placed stone as the planner holds it (canonical frame, floats as bits).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ExactRecord {
    /// The stone's id in the stock.
    pub stone: u32,
    /// The step it was placed at.
    pub step: usize,
    /// Its layer.
    pub layer: usize,
    /// The final pose (world from canonical).
    pub pose: PoseBits,
    /// The winning pose index.
    pub pose_index: usize,
    /// The kernel's minimum-corner voxel.
    pub voxel: [usize; 3],
    /// The objective.
    pub objective: u64,
    /// The pose to build, before settling.
    pub planned: PoseBits,
    /// The pose at the grid position.
    pub voxel_pose: PoseBits,
    /// The centre of mass at the placement.
    pub center_of_mass: [u64; 3],
    /// O_G, O_B.
    pub overlap: [u32; 2],
    /// P_G, P_B.
    pub proximity: [u64; 2],
    /// P_U.
    pub proximity_guide: Option<u64>,
    /// C_M of the four halves.
    pub contact: [u32; 4],
    /// ST's verdict.
    pub stable: bool,
    /// ST's margin.
    pub margin: u64,
    /// ST's contact columns.
    pub contacts: usize,
    /// The local physical check.
    pub physics: Option<ExactVerdict>,
}

/// A local physical check, floats as bits.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ExactVerdict {
    /// Verdict.
    pub stable: bool,
    /// The settled pose.
    pub settled_pose: PoseBits,
    /// Final speed (m/s), rotation (degrees), displacement (metres), simulated seconds.
    pub figures: [u64; 4],
}

impl PoseEntry {
    /// From an isometry.
    pub fn from_isometry(iso: &Isometry3<f64>) -> PoseEntry {
        let q = iso.rotation.into_inner();
        let t = iso.translation.vector;
        PoseEntry {
            position: [t.x, t.y, t.z],
            orientation: QuaternionEntry { w: q.w, x: q.i, y: q.j, z: q.k },
        }
    }

    /// To an isometry (the quaternion is renormalised).
    pub fn to_isometry(self) -> Isometry3<f64> {
        let o = self.orientation;
        let rotation = UnitQuaternion::from_quaternion(Quaternion::new(o.w, o.x, o.y, o.z));
        let [x, y, z] = self.position;
        Isometry3::from_parts(Translation3::from(Vector3::new(x, y, z)), rotation)
    }
}

impl StoneEntry {
    /// The final pose: world = R·(scale·p) + t.
    pub fn pose(&self) -> PoseEntry {
        PoseEntry { position: self.position, orientation: self.orientation }
    }
}

/// The bits of a pose.
pub fn pose_bits(iso: &Isometry3<f64>) -> PoseBits {
    let t = iso.translation.vector;
    let q = iso.rotation.into_inner();
    [t.x, t.y, t.z, q.w, q.i, q.j, q.k].map(f64::to_bits)
}

/// The pose of its bits, exactly (the quaternion is not renormalised: it is the one written).
pub fn pose_of_bits(bits: &PoseBits) -> Isometry3<f64> {
    let [x, y, z, w, i, j, k] = bits.map(f64::from_bits);
    Isometry3::from_parts(
        Translation3::from(Vector3::new(x, y, z)),
        UnitQuaternion::new_unchecked(Quaternion::new(w, i, j, k)),
    )
}

impl ExactRecord {
    /// The record of a placed stone.
    pub fn of(record: &PlacedRecord) -> ExactRecord {
        let p = &record.placement;
        let c = p.center_of_mass;
        ExactRecord {
            stone: record.stone.0,
            step: record.step,
            layer: record.layer,
            pose: pose_bits(&record.pose),
            pose_index: p.pose_index,
            voxel: p.position,
            objective: p.objective.to_bits(),
            planned: pose_bits(&p.pose),
            voxel_pose: pose_bits(&p.voxel_pose),
            center_of_mass: [c.x, c.y, c.z].map(f64::to_bits),
            overlap: [p.metrics.o_g, p.metrics.o_b],
            proximity: [p.metrics.p_g, p.metrics.p_b].map(f64::to_bits),
            proximity_guide: p.metrics.p_u.map(f64::to_bits),
            contact: p.metrics.contact,
            stable: p.stability.stable,
            margin: p.stability.margin.to_bits(),
            contacts: p.stability.n_contacts,
            physics: record.physics.map(|v| ExactVerdict {
                stable: v.stable,
                settled_pose: pose_bits(&v.settled_pose),
                figures: [v.final_speed, v.rotation_deg, v.displacement, v.simulated_s]
                    .map(f64::to_bits),
            }),
        }
    }

    /// The placed stone, bit for bit as [`ExactRecord::of`] read it.
    pub fn record(&self) -> PlacedRecord {
        let [cx, cy, cz] = self.center_of_mass.map(f64::from_bits);
        let [p_g, p_b] = self.proximity.map(f64::from_bits);
        PlacedRecord {
            stone: StoneId(self.stone),
            step: self.step,
            layer: self.layer,
            placement: Placement {
                pose_index: self.pose_index,
                position: self.voxel,
                objective: f64::from_bits(self.objective),
                pose: pose_of_bits(&self.planned),
                voxel_pose: pose_of_bits(&self.voxel_pose),
                center_of_mass: Point3::new(cx, cy, cz),
                metrics: PointMetrics {
                    o_g: self.overlap[0],
                    o_b: self.overlap[1],
                    p_g,
                    p_b,
                    p_u: self.proximity_guide.map(f64::from_bits),
                    contact: self.contact,
                },
                stability: Stability {
                    stable: self.stable,
                    margin: f64::from_bits(self.margin),
                    n_contacts: self.contacts,
                },
            },
            physics: self.physics.as_ref().map(|v| {
                let [final_speed, rotation_deg, displacement, simulated_s] =
                    v.figures.map(f64::from_bits);
                LocalVerdict {
                    stable: v.stable,
                    settled_pose: pose_of_bits(&v.settled_pose),
                    final_speed,
                    rotation_deg,
                    displacement,
                    simulated_s,
                }
            }),
            pose: pose_of_bits(&self.pose),
        }
    }
}

impl RejectedStepEntry {
    /// The entry of a rejected draw.
    pub fn of(step: &RejectedStep) -> RejectedStepEntry {
        RejectedStepEntry {
            step: step.step,
            stone: step.stone.0,
            reason: step.reason.as_str().into(),
        }
    }

    /// The rejected draw; `None` for an unknown reason.
    pub fn step(&self) -> Option<RejectedStep> {
        let reason = RejectReason::from_name(&self.reason)?;
        Some(RejectedStep { step: self.step, stone: StoneId(self.stone), reason })
    }
}

impl LayoutFile {
    /// Reads and checks a layout file.
    pub fn read(path: &Path) -> anyhow::Result<LayoutFile> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("reading layout {}", path.display()))?;
        let layout: LayoutFile = serde_json::from_str(&text)
            .with_context(|| format!("{}: not a cairn layout", path.display()))?;
        if layout.schema != LAYOUT_SCHEMA
            || !(LAYOUT_OLDEST_READ..=LAYOUT_VERSION).contains(&layout.version)
        {
            anyhow::bail!(
                "{}: schema {} version {} is not {LAYOUT_SCHEMA} version {LAYOUT_OLDEST_READ} to \
                 {LAYOUT_VERSION}",
                path.display(),
                layout.schema,
                layout.version
            );
        }
        layout.check().map_err(|err| anyhow::anyhow!("{}: {err}", path.display()))?;
        Ok(layout)
    }

    /// Checks every number the physics and geometry will use: each stone's `scale` within the
    /// config's unit-scale bounds, every pose's position finite and within
    /// [`MAX_COORDINATE`] of the origin, every orientation a finite quaternion that can be
    /// normalised. The error names the stone (its index, `order` and `stone_id`) and the field.
    pub fn check(&self) -> Result<(), String> {
        let scale = crate::config::validate::UNIT_SCALE;
        for (index, entry) in self.stones.iter().enumerate() {
            let stone = format!(
                "stones[{index}] (order {}, stone_id {}, {})",
                entry.order, entry.stone_id, entry.name
            );
            if !(entry.scale >= scale.min && entry.scale <= scale.max) {
                return Err(format!(
                    "{stone}: `scale` must be between {} and {}, got {}",
                    scale.min, scale.max, entry.scale
                ));
            }
            let mut poses = vec![("", entry.pose()), ("planned.", entry.planned)];
            poses.extend(entry.voxel_pose.map(|p| ("voxel_pose.", p)));
            for (prefix, pose) in poses {
                pose.check().map_err(|field| format!("{stone}: `{prefix}{field}"))?;
            }
        }
        Ok(())
    }
}

/// The largest magnitude of a position coordinate a layout may hold, metres (a million
/// kilometres: far beyond any structure, and well within `f64`'s millimetre precision).
pub const MAX_COORDINATE: f64 = 1e9;

impl PoseEntry {
    /// Checks that the position is finite and within [`MAX_COORDINATE`] and the orientation a
    /// finite quaternion of norm between 10⁻⁶ and 10⁶ (it is renormalised when read). The error
    /// is the field's name, a backtick and the problem.
    fn check(&self) -> Result<(), String> {
        for (axis, value) in ["x", "y", "z"].iter().zip(self.position) {
            if !(value.is_finite() && value.abs() <= MAX_COORDINATE) {
                return Err(format!(
                    "position.{axis}` must be finite and within ±{MAX_COORDINATE:e} m, got {value}"
                ));
            }
        }
        let o = self.orientation;
        for (name, value) in [("w", o.w), ("x", o.x), ("y", o.y), ("z", o.z)] {
            if !value.is_finite() {
                return Err(format!("orientation.{name}` must be finite, got {value}"));
            }
        }
        let norm = (o.w * o.w + o.x * o.x + o.y * o.y + o.z * o.z).sqrt();
        if !(1e-6..=1e6).contains(&norm) {
            return Err(format!(
                "orientation` must be a quaternion of norm about 1 (it is renormalised; between \
                 1e-6 and 1e6 will do), got norm {norm:e}"
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn pose(seed: f64) -> Isometry3<f64> {
        // Not a normalised-then-rounded quaternion: the bits must come back as they went in.
        Isometry3::from_parts(
            Translation3::new(0.1 * seed, -1.0 / 3.0, 1e-17),
            UnitQuaternion::from_scaled_axis(Vector3::new(0.3, -0.7 * seed, 0.11)),
        )
    }

    fn record(physics: bool, guide: Option<f64>, margin: f64) -> PlacedRecord {
        PlacedRecord {
            stone: StoneId(7),
            step: 12,
            layer: 1,
            placement: Placement {
                pose_index: 5,
                position: [3, 4, 5],
                objective: std::f64::consts::PI,
                pose: pose(1.0),
                voxel_pose: pose(2.0),
                center_of_mass: Point3::new(0.1, 0.2, 1.0 / 7.0),
                metrics: PointMetrics {
                    o_g: 0,
                    o_b: 2,
                    p_g: 0.123_456_789_012_345_67,
                    p_b: -0.0,
                    p_u: guide,
                    contact: [1, 2, 3, 4],
                },
                stability: Stability { stable: true, margin, n_contacts: 9 },
            },
            physics: physics.then(|| LocalVerdict {
                stable: true,
                settled_pose: pose(3.0),
                final_speed: 1e-9,
                rotation_deg: 0.5,
                displacement: 2e-4,
                simulated_s: 0.75,
            }),
            pose: pose(4.0),
        }
    }

    #[test]
    fn exact_records_come_back_bit_for_bit_through_json() {
        for (physics, guide, margin) in
            [(false, None, f64::NEG_INFINITY), (true, Some(0.1 + 0.2), 0.003), (true, None, -0.0)]
        {
            let original = record(physics, guide, margin);
            let json = serde_json::to_string_pretty(&ExactRecord::of(&original)).expect("json");
            let back: ExactRecord = serde_json::from_str(&json).expect("parse");
            let record = back.record();
            // PartialEq on f64 would take -0.0 for 0.0: compare the bits of what was written.
            assert_eq!(ExactRecord::of(&record), ExactRecord::of(&original));
            assert_eq!(record.pose.rotation.coords, original.pose.rotation.coords);
            assert_eq!(record.placement.stability.margin.to_bits(), margin.to_bits());
            assert_eq!(record.physics.is_some(), physics);
        }
    }

    #[test]
    fn every_rejection_reason_comes_back() {
        for reason in [
            RejectReason::NoFeasiblePosition,
            RejectReason::NotStable,
            RejectReason::Physics,
            RejectReason::NoExactPosition,
            RejectReason::SettledOutOfPlace,
        ] {
            let step = RejectedStep { step: 3, stone: StoneId(2), reason };
            assert_eq!(RejectedStepEntry::of(&step).step(), Some(step));
        }
        let unknown = RejectedStepEntry { step: 0, stone: 0, reason: "tired".into() };
        assert_eq!(unknown.step(), None);
    }

    #[test]
    fn files_before_version_3_are_complete() {
        let dir = tempfile::tempdir().expect("dir");
        let path = dir.path().join("layout.json");
        let v2 = r#"{"schema": "cairn.layout", "version": 2, "cairn_version": "0.1.0", "seed": 1,
            "config_path": "a.toml", "mesh_root": "/", "structure": "wall", "voxel_size": 0.01,
            "config": {}, "stones": [], "summary": {"drawn": 0, "placed": 0, "rejected":
            {"no_feasible_position": 0, "not_stable": 0, "physics": 0}, "physics_checked": false,
            "stop_reason": "complete", "height": 0.0, "stone_volume": 0.0,
            "structure_volume": 0.0, "packing_density": 0.0, "closed": null,
            "energy_dry_gj_per_m3": 0.0, "energy_mortar_gj_per_m3": 0.0, "median_step_s": 0.0,
            "total_s": 0.0}}"#;
        std::fs::write(&path, v2).expect("write");
        let layout = LayoutFile::read(&path).expect("a version 2 file");
        assert!(layout.complete);
        assert!(layout.resume.is_none());
        assert_eq!(layout.summary.max_overlap_m, None);
        std::fs::write(&path, v2.replace("\"version\": 2", "\"version\": 4")).expect("write");
        let err = LayoutFile::read(&path).expect_err("a future version");
        assert!(err.to_string().contains("version 4"), "{err}");
    }
}
