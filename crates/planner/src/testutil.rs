//! Fixtures shared by the planner's unit tests.

use std::path::PathBuf;

use cairn_voxel::{GridSpec, Weights};
use nalgebra::Point3;

use crate::mesh::TriMesh;
use crate::placement::PlacementParams;
use crate::plan::{DrawMode, PlanConfig};
use crate::pose::pose_rotations;
use crate::settle::{LocalVerdict, PlacedStone};
use crate::stability::StabilityParams;
use crate::stone::{Stone, StoneId};
use crate::structure::DomeParams;

/// A stone made from a mesh in metres.
pub(crate) fn stone(id: u32, mesh: TriMesh) -> Stone {
    Stone::from_mesh(StoneId(id), format!("test_{id}"), PathBuf::from("test"), 1.0, mesh)
        .expect("test stone is valid")
}

/// A lumpy closed stone: a box with its top face's centre raised into a low pyramid and one
/// bottom corner cut, so poses differ. Not a box, so spelled out: the box's corners go round the
/// bottom face, then the top one.
pub(crate) fn lumpy_stone(id: u32, size: [f64; 3]) -> Stone {
    let [sx, sy, sz] = size;
    let vertices = vec![
        Point3::new(0.0, 0.0, 0.0),
        // The cut corner: (sx, 0, 0) pulled inwards and up.
        Point3::new(0.8 * sx, 0.1 * sy, 0.25 * sz),
        Point3::new(sx, sy, 0.0),
        Point3::new(0.0, sy, 0.0),
        Point3::new(0.0, 0.0, sz),
        Point3::new(sx, 0.0, sz),
        Point3::new(sx, sy, sz),
        Point3::new(0.0, sy, sz),
        // The apex of the ridge over the top face.
        Point3::new(0.3 * sx, 0.6 * sy, 1.4 * sz),
    ];
    let triangles = vec![
        [0, 2, 1],
        [0, 3, 2],
        [0, 1, 5],
        [0, 5, 4],
        [1, 2, 6],
        [1, 6, 5],
        [2, 3, 7],
        [2, 7, 6],
        [3, 0, 4],
        [3, 4, 7],
        [4, 5, 8],
        [5, 6, 8],
        [6, 7, 8],
        [7, 4, 8],
    ];
    stone(id, TriMesh { vertices, triangles })
}

/// A small quarter dome of two rings on a 2 cm lattice, quick to plan.
pub(crate) fn small_dome_params() -> DomeParams {
    DomeParams {
        inner_radius: 0.4,
        transition_elevation_deg: 30.0,
        thickness: 0.12,
        segment_width: 0.15,
        segment_height: 0.12,
        extension: 0.06,
        voxel_size: 0.02,
        max_rings: Some(2),
        segment_patience: 6,
    }
}

/// A grid on the global lattice over the whole quarter shell (with a margin beyond the planes).
pub(crate) fn dome_shell_grid(params: &DomeParams) -> GridSpec {
    let tau = params.voxel_size;
    let reach = params.inner_radius + params.thickness + 4.0 * tau;
    let n_lo = (reach / tau).ceil() as i64;
    let n_z = ((params.meridian_top() + reach) / tau).ceil() as usize;
    let origin = Point3::new(-(n_lo as f64) * tau, -(n_lo as f64) * tau, -2.0 * tau);
    let n = 2 * n_lo as usize;
    GridSpec::new(origin, tau, [n, n, n_z.min(4 * n_lo as usize)]).unwrap()
}

/// The design loop's settings of the unit tests: docs/method.md's weights, δ and α, four yaw steps
/// (eight poses), a layer patience of 3, no stone budget and no displacement limit.
pub(crate) fn plan_config(
    seed: u64,
    draw: DrawMode,
    max_consecutive_failures: usize,
) -> PlanConfig {
    PlanConfig {
        placement: PlacementParams {
            weights: Weights { ground: 1.0, boundary: 1.0, guide: 0.5 },
            stability: StabilityParams { delta: 0.01, alpha: 0.005 },
            rotations: pose_rotations(4),
            bond: 0.0,
        },
        seed,
        draw,
        max_consecutive_failures,
        layer_patience: 3,
        max_stones: None,
        max_draws: None,
        tolerance: crate::plan::DEFAULT_TOLERANCE,
        placement_attempts: 1,
        contact_tolerance: crate::plan::DEFAULT_CONTACT_TOLERANCE,
        ..PlanConfig::default()
    }
}

/// A stand-in engine's local check: the stone rests where placed.
pub(crate) fn rests_where_placed(new: &PlacedStone<'_>) -> LocalVerdict {
    LocalVerdict {
        stable: true,
        settled_pose: new.pose,
        final_speed: 0.0,
        rotation_deg: 0.0,
        displacement: 0.0,
        simulated_s: 1.0,
    }
}

/// The small arch of the planner's tests: span 0.12 m, piers 0.08 m thick, 0.06 m deep, voxel
/// 0.01 m.
pub fn small_arch_structure(
    profile: crate::structure::ArchProfile,
    crown_height: f64,
    rest_on_centering: bool,
) -> crate::structure::Structure {
    crate::structure::arch(
        &crate::structure::ArchParams {
            profile,
            span: 0.12,
            base_thickness: 0.08,
            crown_height,
            depth: 0.06,
            arc_segments: 32,
            layer_height: None,
            rest_on_centering,
        },
        0.01,
    )
    .expect("arch")
}

/// Stones long enough to bridge the small arch's 0.12 m span once the two sides have risen.
pub fn small_arch_stock() -> Vec<Stone> {
    (0..6).map(|idx| lumpy_stone(idx, [0.07 + 0.04 * f64::from(idx % 3), 0.04, 0.03])).collect()
}
