//! The planner's error type.

use std::fmt;

use cairn_voxel::VoxelError;

use crate::settle::SettleError;
use crate::stone::StoneId;

/// A parameter of the planner's typed inputs, named after its Rust field. The CLI maps each to the
/// config key it came from; the planner itself knows nothing of config files.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Parameter {
    /// The voxel size τ given to a structure builder, or [`crate::DomeParams::voxel_size`]; also
    /// blamed for a design grid too large for memory.
    VoxelSize,
    /// [`crate::WallParams::length`].
    WallLength,
    /// [`crate::WallParams::width`].
    WallWidth,
    /// [`crate::WallParams::height`].
    WallHeight,
    /// [`crate::WallParams::layer_height`] or [`crate::CustomParams::layer_height`].
    LayerHeight,
    /// [`crate::ArchParams::span`].
    ArchSpan,
    /// [`crate::ArchParams::base_thickness`].
    ArchBaseThickness,
    /// [`crate::ArchParams::crown_height`].
    ArchCrownHeight,
    /// [`crate::ArchParams::depth`].
    ArchDepth,
    /// The `base_angle_deg` of [`crate::ArchProfile::Triangle`].
    ArchBaseAngle,
    /// [`crate::CustomParams::region`].
    CustomRegion,
    /// [`crate::PlanConfig::boundary_margin`].
    BoundaryMargin,
    /// [`crate::DomeParams::inner_radius`].
    DomeInnerRadius,
    /// [`crate::DomeParams::transition_elevation_deg`].
    DomeTransitionElevation,
    /// [`crate::DomeParams::thickness`].
    DomeThickness,
    /// [`crate::DomeParams::segment_width`].
    DomeSegmentWidth,
    /// [`crate::DomeParams::segment_height`].
    DomeSegmentHeight,
    /// [`crate::DomeParams::extension`].
    DomeExtension,
    /// [`crate::DomeParams::max_rings`].
    DomeMaxRings,
    /// [`crate::DomeParams::segment_patience`].
    DomeSegmentPatience,
    /// The `stones` slice given to a planning function.
    Stones,
    /// [`crate::Structure::set_formwork`] for a structure without a formwork.
    Formwork,
}

impl Parameter {
    /// The Rust path of the parameter, e.g. `WallParams::length`.
    pub fn rust_name(self) -> &'static str {
        match self {
            Parameter::VoxelSize => "voxel_size",
            Parameter::WallLength => "WallParams::length",
            Parameter::WallWidth => "WallParams::width",
            Parameter::WallHeight => "WallParams::height",
            Parameter::LayerHeight => "layer_height",
            Parameter::ArchSpan => "ArchParams::span",
            Parameter::ArchBaseThickness => "ArchParams::base_thickness",
            Parameter::ArchCrownHeight => "ArchParams::crown_height",
            Parameter::ArchDepth => "ArchParams::depth",
            Parameter::ArchBaseAngle => "ArchProfile::Triangle::base_angle_deg",
            Parameter::CustomRegion => "CustomParams::region",
            Parameter::BoundaryMargin => "PlanConfig::boundary_margin",
            Parameter::DomeInnerRadius => "DomeParams::inner_radius",
            Parameter::DomeTransitionElevation => "DomeParams::transition_elevation_deg",
            Parameter::DomeThickness => "DomeParams::thickness",
            Parameter::DomeSegmentWidth => "DomeParams::segment_width",
            Parameter::DomeSegmentHeight => "DomeParams::segment_height",
            Parameter::DomeExtension => "DomeParams::extension",
            Parameter::DomeMaxRings => "DomeParams::max_rings",
            Parameter::DomeSegmentPatience => "DomeParams::segment_patience",
            Parameter::Stones => "stones",
            Parameter::Formwork => "Structure::formwork",
        }
    }
}

impl fmt::Display for Parameter {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.rust_name())
    }
}

/// Everything that can stop a planning run.
#[derive(Debug, thiserror::Error)]
pub enum PlanError {
    /// A structure or planner parameter is impossible (negative size, voxel larger than the
    /// structure, a grid too large for memory, …).
    #[error("invalid parameter `{parameter}`: {reason}")]
    InvalidParameter {
        /// The parameter.
        parameter: Parameter,
        /// What is wrong with its value.
        reason: String,
    },
    /// The stock holds no stone.
    #[error("the stone stock is empty")]
    EmptyStock,
    /// The voxel engine refused the grid (e.g. too large for memory).
    #[error(transparent)]
    Voxel(#[from] VoxelError),
    /// The physics engine could not run a check.
    #[error(transparent)]
    Settle(#[from] SettleError),
    /// The assembly test could not give a verdict.
    #[error(transparent)]
    Assembly(#[from] crate::assembly::AssemblyError),
    /// The progress given to [`crate::resume`] is not a run of these inputs.
    #[error("the recorded run does not match this one at step {step}: {reason}")]
    ResumeMismatch {
        /// The first step that differs.
        step: usize,
        /// How it differs.
        reason: String,
    },
    /// A stone's placement search would take more memory than
    /// [`crate::MAX_PLACEMENT_BYTES`] ([`crate::placement_memory`]); refused before anything is
    /// allocated. The design loop sets the stone aside with a warning.
    #[error(
        "its placement search would need about {:.1} GiB for its kernels, more than the bound of \
         {:.0} GiB (is the stone far larger than the structure, or the voxel far too small?)",
        *bytes as f64 / (1u64 << 30) as f64,
        *limit as f64 / (1u64 << 30) as f64
    )]
    PlacementMemory {
        /// The stone.
        stone: StoneId,
        /// The estimate, bytes.
        bytes: u64,
        /// The bound, bytes.
        limit: u64,
    },
    /// Checking a stone panicked (a bug in the planner or an engine); the design loop sets the
    /// stone aside with a warning and goes on.
    #[error("its check panicked: {message}")]
    CheckPanicked {
        /// The stone.
        stone: StoneId,
        /// The panic's message.
        message: String,
    },
}
