//! Structures of the user's own geometry: ground, stacking region and guiding surface as meshes.

use cairn_voxel::{BitGrid, rasterize_trimesh};
use nalgebra::Isometry3;

use crate::design_space::DesignSpace;
use crate::error::{Parameter, PlanError};
use crate::exact::{Region, RegionShape, Solid};
use crate::mesh::ClosedMesh;
use crate::settle::Ground;
use crate::structure::{
    Completion, Structure, layer_heights, layer_step, padded_design_grid, positive,
};

/// The user's geometry, in world coordinates (metres, z up).
#[derive(Clone, Debug)]
pub struct CustomParams {
    /// The closed region stones may occupy; everything outside it is boundary B.
    pub region: ClosedMesh,
    /// Solid ground (G and the physics' fixed ground); `None`: a ground plane at the region's
    /// lowest point.
    pub ground: Option<ClosedMesh>,
    /// A closed solid whose surface is the guiding surface U (its voxels on the solid's boundary).
    pub guide: Option<ClosedMesh>,
    /// Layer height, metres; `None` plans the region at once.
    pub layer_height: Option<f64>,
}

/// Builds a structure from the user's meshes. The grid covers the region's bounding box with one
/// voxel of margin.
///
/// # Errors
/// [`PlanError::InvalidParameter`] for a voxel too large for the region,
/// [`PlanError::Voxel`] for a grid too large for memory.
pub fn custom(params: &CustomParams, voxel_size: f64) -> Result<Structure, PlanError> {
    positive(Parameter::VoxelSize, voxel_size)?;
    if let Some(step) = params.layer_height {
        layer_step(step, voxel_size)?;
    }
    let bounds = params.region.aabb();
    let (lo, hi) = (bounds.min, bounds.max);
    let extent = hi - lo;
    let min_side = extent.x.min(extent.y).min(extent.z);
    if voxel_size * 2.0 > min_side {
        return Err(PlanError::InvalidParameter {
            parameter: Parameter::VoxelSize,
            reason: format!(
                "{voxel_size} m is more than half the region's smallest side ({min_side} m)"
            ),
        });
    }
    let tau = voxel_size;
    let spec = padded_design_grid(lo, extent, tau)?;
    let identity = Isometry3::identity();
    let rasterize = |mesh: &ClosedMesh| -> Result<BitGrid, PlanError> {
        let mut bits = BitGrid::new(spec);
        rasterize_trimesh(&mut bits, mesh.vertices(), mesh.triangles(), &identity)?;
        Ok(bits)
    };
    let inside = rasterize(&params.region)?;
    let [nx, ny, nz] = spec.dims;
    let mut boundary = BitGrid::new(spec);
    let mut ground = match &params.ground {
        Some(mesh) => rasterize(mesh)?,
        None => BitGrid::new(spec),
    };
    for i in 0..nx {
        for j in 0..ny {
            for k in 0..nz {
                if params.ground.is_none() && spec.center([i, j, k]).z < lo.z {
                    ground.set([i, j, k], true);
                } else if !inside.get([i, j, k]) {
                    boundary.set([i, j, k], true);
                }
            }
        }
    }
    let mut guide = BitGrid::new(spec);
    if let Some(mesh) = &params.guide {
        let solid = rasterize(mesh)?;
        for v in solid.iter_ones() {
            let [i, j, k] = v;
            let neighbours = [
                [i.wrapping_sub(1), j, k],
                [i + 1, j, k],
                [i, j.wrapping_sub(1), k],
                [i, j + 1, k],
                [i, j, k.wrapping_sub(1)],
                [i, j, k + 1],
            ];
            let on_surface = neighbours
                .iter()
                .any(|&[a, b, c]| a >= nx || b >= ny || c >= nz || !solid.get([a, b, c]));
            if on_surface {
                guide.set(v, true);
            }
        }
    }
    let cell_area = tau * tau;
    let slice_area = (0..nz)
        .map(|k| {
            let free = (0..nx)
                .flat_map(|i| (0..ny).map(move |j| [i, j, k]))
                .filter(|&v| !boundary.get(v) && !ground.get(v))
                .count();
            free as f64 * cell_area
        })
        .collect();
    let physics_ground = match &params.ground {
        Some(mesh) => Ground { plane_z: None, meshes: vec![mesh.clone()], formwork: None },
        None => Ground::plane(lo.z),
    };
    let layers = match params.layer_height {
        Some(step) => layer_heights(lo.z, hi.z, step),
        None => Vec::new(),
    };
    Ok(Structure {
        kind: "custom",
        space: DesignSpace::new(ground, boundary, guide),
        ground: physics_ground,
        region: Region::new(RegionShape::Mesh(std::sync::Arc::new(Solid::new(&params.region)))),
        layers,
        slice_area,
        base_z: lo.z,
        completion: Completion::Filled,
        formwork: None,
    })
}
