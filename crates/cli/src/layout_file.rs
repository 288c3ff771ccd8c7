//! `layout.json`: the blueprint a robot executes. The schema is versioned and documented in the
//! README; these serde types are the format boundary, kept apart from the library types.

use std::path::Path;

use anyhow::Context;
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// Schema identifier written into every layout.
pub const LAYOUT_SCHEMA: &str = "cairn.layout";
/// Schema version; bumped on any incompatible change (2: mirror-image stones, `mirrored`).
pub const LAYOUT_VERSION: u32 = 2;
/// The oldest version this one reads (a version 1 file has no mirrored stones).
pub const LAYOUT_OLDEST_READ: u32 = 1;

/// The whole file.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct LayoutFile {
    /// Always [`LAYOUT_SCHEMA`].
    pub schema: String,
    /// Always [`LAYOUT_VERSION`] for files this version writes.
    pub version: u32,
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
    /// Energy per m³, dry joints, GJ/m³.
    pub energy_dry_gj_per_m3: f64,
    /// Energy per m³, mortar joints, GJ/m³.
    pub energy_mortar_gj_per_m3: f64,
    /// Median planning time per drawn stone, seconds (varies run to run).
    pub median_step_s: f64,
    /// Total planning time, seconds (varies run to run).
    pub total_s: f64,
    /// The exact validator at the end of the run (`cairn check`): deepest interpenetration of two
    /// stones' real meshes, metres.
    #[serde(default)]
    pub max_overlap_m: f64,
    /// Farthest reach of a stone out of the structure's boundary, metres.
    #[serde(default)]
    pub max_boundary_breach_m: f64,
    /// Deepest reach of a stone into the ground, metres.
    #[serde(default)]
    pub max_ground_penetration_m: f64,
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
    /// Checking the stone failed (engine error, panic, search over the memory bound): it was set
    /// aside for the rest of the run.
    #[serde(default)]
    pub check_failed: usize,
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
        Ok(layout)
    }
}
