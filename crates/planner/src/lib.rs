//! Stone stock, placement optimisation, geometric stability and the design loop of cairn.
#![warn(missing_docs)]

pub mod assembly;
mod design_space;
mod error;
pub mod exact;
mod mass;
mod mesh;
mod observer;
mod placement;
mod plan;
mod pose;
mod settle;
mod stability;
mod stock;
mod stone;
mod structure;
#[cfg(test)]
mod testutil;

pub use design_space::DesignSpace;
pub use error::{Parameter, PlanError};
pub use mass::MassProperties;
pub use mesh::{Aabb, MeshError};
pub use mesh::{ClosedMesh, TriMesh};
pub use observer::{
    AuditRecord, LogLevel, NoObserver, PhaseTimes, PlanObserver, RejectReason, StepEvent,
};
pub use placement::{
    ExactCheck, KERNEL_BYTES_PER_VOXEL, MAX_PLACEMENT_BYTES, Placement, PlacementParams,
    PlacementSearch, PlacementSearcher, find_placement, kernel_world_pose, placement_memory,
};
pub use plan::{
    DEFAULT_TOLERANCE, DomeLayout, DrawMode, Layout, PlacedRecord, PlacementId, PlanConfig,
    PlanSummary, Progress, Quarter, QuarterImage, RejectedStep, SegmentReport, StabilityMode,
    StageReport, StopReason, WholeDome, closure_stage, energy_per_cubic_metre, mirror_image, plan,
    plan_among, plan_dome, resume, resume_dome, stage_ground, whole_dome,
};
pub use pose::pose_rotations;
pub use pose::{DEFAULT_YAW_STEPS, pose_rotation};
pub use settle::{
    Formwork, FreeVerdict, Ground, HalfSpace, LocalVerdict, PlacedStone, SettleError, Settler,
};
pub use stability::{Stability, StabilityParams, stability_of_kernel, stability_of_voxels};
pub use stock::{
    GeneratorError, GeneratorParams, LoadProblem, LoadedStock, MIN_STONE_VOXELS, PlyCoordinates,
    SIZE_OUTLIER_FACTOR, SizeLimits, SizeOutlier, SizeProblem, StockError, StockSource,
    StoneLoadError, StoneRepair, WELD_TOLERANCE, encode_ply_binary, generate_stones, load_stock,
    load_stone, read_mesh, unit_name, write_atomic, write_ply_binary, write_ply_binary_f32,
};
pub use stone::StoneError;
pub use stone::{Stone, StoneId};
pub use structure::{
    ArchParams, ArchProfile, Completion, CustomParams, DEFAULT_VOXEL_SIZE, DomeParams,
    MAX_DESIGN_VOXELS, MirrorPlane, MirroredStone, Structure, WallParams, arch, custom,
    mirror_stone, wall,
};
