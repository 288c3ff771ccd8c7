//! The planner's error type.

use cairn_voxel::VoxelError;

use crate::settle::SettleError;

/// Everything that can stop a planning run.
#[derive(Debug, thiserror::Error)]
pub enum PlanError {
    /// A structure or planner parameter is impossible (negative size, voxel larger than the
    /// structure, …). `name` is the parameter, `reason` says what is wrong with its value.
    #[error("invalid parameter `{name}`: {reason}")]
    InvalidParameter {
        /// The parameter's name, as in the config file.
        name: &'static str,
        /// What is wrong.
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
}
