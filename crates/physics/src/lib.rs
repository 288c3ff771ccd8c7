//! Rigid-body settlement and stability checks of stone structures for cairn, built on rapier.
//!
//! # Brief overview
//! - [`RapierSettler`] implements the planner's [`cairn_planner::Settler`]: the *local check*
//!   of docs/method.md (design loop step 3), one new stone released onto fixed supports.
//! - [`settle_structure`] is the *global check*: a finished structure with every stone free,
//!   reported per stone in a [`GlobalReport`] and streamed as [`SettleFrame`]s for animation.
//!   A structure built in formwork ([`cairn_planner::Formwork`], part of the ground) is checked
//!   twice: held by it, then with it struck ([`PhaseReport`]); a formwork that is
//!   [`cairn_planner::Formwork::held`] (an arch still being built on its centering) stays.
//! - [`PhysicsConfig`] holds every simulation parameter and verdict limit (SI units, gravity
//!   along −z); its `Default` is the paper's lunar setting.
//!
//! No rapier or glam type appears in this API: poses are nalgebra `Isometry3<f64>` (world from
//! the stone's canonical frame), and conversion happens in one private module. Rapier is built
//! without its `parallel` feature, so every result is bit-identical whatever the rayon thread
//! count of the caller.
//!
//! # Example
//! ```
//! use cairn_physics::{PhysicsConfig, RapierSettler};
//! use cairn_planner::{Ground, PlacedStone, Settler, Stone, StoneId, TriMesh};
//! use nalgebra::{Isometry3, Point3, Vector3};
//!
//! // A 0.2 × 0.1 × 0.05 m box with its minimum corner at the origin.
//! let (hx, hy, hz) = (0.2, 0.1, 0.05);
//! let vertices = (0..8)
//!     .map(|i| Point3::new(hx * f64::from(i & 1), hy * f64::from((i >> 1) & 1), hz * f64::from(i >> 2)))
//!     .collect();
//! let triangles = vec![
//!     [0, 2, 1], [1, 2, 3], [4, 5, 6], [5, 7, 6], [0, 1, 4], [1, 5, 4],
//!     [2, 6, 3], [3, 6, 7], [0, 4, 2], [2, 4, 6], [1, 3, 5], [3, 7, 5],
//! ];
//! let stone = Stone::from_mesh(StoneId(0), "box".into(), "box".into(), 1.0, TriMesh { vertices, triangles })?;
//! // Put the box's file frame on the ground: the stone's pose for that file pose.
//! let pose = stone.canonical_pose(&Isometry3::translation(0.0, 0.0, 0.0));
//! let ground = Ground::plane(0.0);
//! let settler = RapierSettler { config: PhysicsConfig::default() };
//! let verdict = settler.settle_one(&ground, &[], PlacedStone { stone: &stone, pose })?;
//! assert!(verdict.stable && verdict.displacement < 1e-3);
//! # let _ = Vector3::<f64>::zeros();
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![warn(missing_docs)]

mod climb;
mod config;
mod convert;
mod give_up;
mod hull;
mod scene;
mod settle_one;
mod settle_structure;

pub use config::{
    ColliderMode, ConfigError, FrictionModel, MAX_STEPS, PhysicsConfig, PhysicsField,
};
pub use scene::{DECOMPOSITION_RESOLUTION, prepare_colliders};
pub use settle_one::{GIVE_UP_FACTOR, RapierSettler};
pub use settle_structure::{
    FrameStone, GlobalReport, PhaseReport, SettleFrame, StoneSettlement, settle_structure,
    settle_structure_until,
};
