//! Structures: the design space, supporting ground and stacking rules of what is being built.

mod arch;
mod custom;
pub(crate) mod dome;

use cairn_voxel::{BitGrid, GridSpec};
use nalgebra::{Point3, Unit, Vector3};

use crate::design_space::DesignSpace;
use crate::error::{Parameter, PlanError};
use crate::exact::Region;
use crate::mesh::Aabb;
use crate::settle::{Formwork, Ground, HalfSpace};

pub use arch::{ArchParams, ArchProfile, arch};
pub use custom::{CustomParams, custom};
pub use dome::{DomeParams, MirrorPlane, MirroredStone, mirror_stone};

/// When a structure is complete.
#[derive(Clone, Debug)]
pub enum Completion {
    /// When the last layer (or the single region) takes no more stones.
    Filled,
    /// When one connected graph of stones in contact joins the two bases: the arch has closed.
    /// Contacts are measured on the real meshes at the stones' final poses
    /// ([`crate::PlanConfig::contact_tolerance`]).
    ArchClosure {
        /// The ground under the left pier, a box (world frame, metres).
        left: Aabb,
        /// The ground under the right pier.
        right: Aabb,
    },
}

/// A structure to plan: its tensors, its physical ground and how it is stacked.
#[derive(Clone, Debug)]
pub struct Structure {
    /// A short name of the kind ("wall", "arch", …).
    pub kind: &'static str,
    /// The design space at the start (no stone placed).
    pub space: DesignSpace,
    /// The fixed supporting geometry for the physics checks.
    pub ground: Ground,
    /// The stacking region as exact geometry (the boundary B without the voxels): where a stone's
    /// real mesh must stay. The ground is not part of it; it is checked on its own.
    pub region: Region,
    /// Top-boundary heights of successive layers, metres, increasing; empty when the structure is
    /// planned in one region.
    pub layers: Vec<f64>,
    /// The stacking region's horizontal area in each z slice of the grid, m² (index k), used for
    /// packing density: the structure's volume up to a height is the sum of these areas times the
    /// slice thickness below that height.
    pub slice_area: Vec<f64>,
    /// z of the bottom of the stacking region, metres.
    pub base_z: f64,
    /// When the structure is complete.
    pub completion: Completion,
    /// The formwork this structure can be built in (`None`: it has none), whether or not it is in
    /// the physics checks (that is [`Ground::formwork`], see [`Structure::set_formwork`]).
    pub formwork: Option<Formwork>,
}

/// docs/method.md's voxel size τ, metres.
pub const DEFAULT_VOXEL_SIZE: f64 = 0.01;

/// The paper's wall: a box-shaped stacking region on a ground plane at z = 0 (docs/method.md defaults
/// in brackets, [`Default`] gives them).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WallParams {
    /// Length along x, metres [0.7].
    pub length: f64,
    /// Width along y, metres [0.4].
    pub width: f64,
    /// Height, metres [0.7].
    pub height: f64,
    /// Height of each layer's top boundary step, metres; `None` plans the whole height at once
    /// [0.12].
    pub layer_height: Option<f64>,
}

impl Default for WallParams {
    fn default() -> Self {
        WallParams { length: 0.7, width: 0.4, height: 0.7, layer_height: Some(0.12) }
    }
}

impl Structure {
    /// Puts the structure's formwork into the fixed ground of the physics checks (`on`), or takes
    /// it out.
    ///
    /// # Errors
    /// [`PlanError::InvalidParameter`] naming [`Parameter::Formwork`] when `on` and the structure
    /// has no formwork (custom structures and domes).
    pub fn set_formwork(&mut self, on: bool) -> Result<(), PlanError> {
        self.ground.formwork = match (on, &self.formwork) {
            (false, _) => None,
            (true, Some(formwork)) => Some(formwork.clone()),
            (true, None) => {
                return Err(PlanError::InvalidParameter {
                    parameter: Parameter::Formwork,
                    reason: format!("a {} has no formwork", self.kind),
                });
            }
        };
        Ok(())
    }

    /// Volume of the structure's stacking region from its base up to `top_z`, cubic metres.
    pub fn volume_up_to(&self, top_z: f64) -> f64 {
        let spec = self.space.spec();
        let tau = spec.voxel_size;
        self.slice_area
            .iter()
            .enumerate()
            .map(|(k, area)| {
                let z0 = (spec.origin.z + k as f64 * tau).max(self.base_z);
                let z1 = (spec.origin.z + (k + 1) as f64 * tau).min(top_z);
                area * (z1 - z0).max(0.0)
            })
            .sum()
    }

    /// The extra boundary that closes a layer: every voxel whose centre lies above `top_z`.
    pub fn layer_top(&self, top_z: f64) -> BitGrid {
        let spec = *self.space.spec();
        let mut top = BitGrid::new(spec);
        let [nx, ny, nz] = spec.dims;
        for k in 0..nz {
            if spec.center([0, 0, k]).z > top_z {
                for i in 0..nx {
                    for j in 0..ny {
                        top.set([i, j, k], true);
                    }
                }
            }
        }
        top
    }
}

/// Builds the wall (docs/method.md, "The structures"): stacking region [0, length] × [0, width] ×
/// [0, height], ground below z = 0, boundary on the four vertical faces and the top, no guiding
/// surface.
///
/// The grid has one voxel of margin on every side, so the ground and boundary are one voxel thick.
///
/// # Errors
/// [`PlanError::InvalidParameter`] for non-positive or non-finite sizes, a voxel larger than the
/// wall, or a layer height that is not positive; [`PlanError::Voxel`] for a grid too large.
pub fn wall(params: &WallParams, voxel_size: f64) -> Result<Structure, PlanError> {
    positive(Parameter::VoxelSize, voxel_size)?;
    positive(Parameter::WallLength, params.length)?;
    positive(Parameter::WallWidth, params.width)?;
    positive(Parameter::WallHeight, params.height)?;
    if let Some(layer) = params.layer_height {
        layer_step(layer, voxel_size)?;
    }
    let min_side = params.length.min(params.width).min(params.height);
    if voxel_size * 2.0 > min_side {
        return Err(PlanError::InvalidParameter {
            parameter: Parameter::VoxelSize,
            reason: format!(
                "{voxel_size} m is more than half the wall's smallest side ({min_side} m)"
            ),
        });
    }
    let extent = Vector3::new(params.length, params.width, params.height);
    let spec = padded_design_grid(Point3::origin(), extent, voxel_size)?;
    let mut ground = BitGrid::new(spec);
    let mut boundary = BitGrid::new(spec);
    let [nx, ny, nz] = spec.dims;
    for i in 0..nx {
        for j in 0..ny {
            for k in 0..nz {
                let c = spec.center([i, j, k]);
                if c.z < 0.0 {
                    ground.set([i, j, k], true);
                } else if c.x < 0.0
                    || c.x > params.length
                    || c.y < 0.0
                    || c.y > params.width
                    || c.z > params.height
                {
                    boundary.set([i, j, k], true);
                }
            }
        }
    }
    let guide = BitGrid::new(spec);
    let layers = match params.layer_height {
        Some(step) => layer_heights(0.0, params.height, step),
        None => Vec::new(),
    };
    Ok(Structure {
        kind: "wall",
        space: DesignSpace::new(ground, boundary, guide),
        ground: Ground::plane(0.0),
        // The ground below z = 0 is checked on its own, so the box reaches far below it.
        region: Region::convex(cairn_voxel::BoxShape {
            min: Point3::new(0.0, 0.0, -REGION_DEPTH),
            max: Point3::new(params.length, params.width, params.height),
        }),
        layers,
        slice_area: vec![params.length * params.width; nz],
        base_z: 0.0,
        completion: Completion::Filled,
        formwork: Some(Formwork {
            walls: box_sides(0.0, params.length, 0.0, params.width),
            solids: Vec::new(),
            held: false,
        }),
    })
}

/// How far below the ground a structure's region reaches, metres: far enough that only the ground
/// check sees a stone below the ground.
pub(crate) const REGION_DEPTH: f64 = 1e3;

/// The four vertical faces of the box [x0, x1] × [y0, y1] as formwork walls, each solid outside
/// the box.
pub(crate) fn box_sides(x0: f64, x1: f64, y0: f64, y1: f64) -> Vec<HalfSpace> {
    let wall = |point: Point3<f64>, normal: Vector3<f64>| HalfSpace {
        point,
        normal: Unit::new_normalize(normal),
    };
    vec![
        wall(Point3::new(x0, y0, 0.0), Vector3::x()),
        wall(Point3::new(x1, y0, 0.0), -Vector3::x()),
        wall(Point3::new(x0, y0, 0.0), Vector3::y()),
        wall(Point3::new(x0, y1, 0.0), -Vector3::y()),
    ]
}

/// The most voxels a design space may have: it holds about 40 bytes per voxel (G, G', B, U and
/// layer bits, three f32 distance fields, the f64 prefix sums of the objective and the per-voxel
/// owners of the contact graph), so 2²⁸ voxels take about 10 GiB.
pub const MAX_DESIGN_VOXELS: usize = 1 << 28;

/// The design grid over the box from `lo` to `lo + extent` (metres) with one voxel of margin on
/// every side, so a structure's ground and boundary can be one voxel thick around it; each axis
/// has `⌈extent/τ − 10⁻⁹⌉ + 2` voxels of `voxel_size` τ (the tolerance drops a layer of rounding
/// error), the first one starting at `lo − τ`. Refused like [`design_grid`], and before any cast
/// can overflow ([`padded_dims`]).
pub(crate) fn padded_design_grid(
    lo: Point3<f64>,
    extent: Vector3<f64>,
    voxel_size: f64,
) -> Result<GridSpec, PlanError> {
    let dims = padded_dims([extent.x, extent.y, extent.z], voxel_size)?;
    design_grid(lo - Vector3::repeat(voxel_size), voxel_size, dims)
}

/// The grid dimensions of a design space covering `extents` (metres) with one voxel of margin on
/// every side, refused when the product exceeds [`MAX_DESIGN_VOXELS`] (before any cast can
/// overflow or anything is allocated).
pub(crate) fn padded_dims(extents: [f64; 3], voxel_size: f64) -> Result<[usize; 3], PlanError> {
    let cells = extents.map(|extent| (extent / voxel_size - 1e-9).ceil().max(0.0) + 2.0);
    let voxels: f64 = cells.iter().product();
    if !(voxels.is_finite() && voxels <= MAX_DESIGN_VOXELS as f64) {
        return Err(grid_too_large(cells));
    }
    Ok(cells.map(|c| c as usize))
}

fn grid_too_large(cells: [f64; 3]) -> PlanError {
    let voxels: f64 = cells.iter().product();
    PlanError::InvalidParameter {
        parameter: Parameter::VoxelSize,
        reason: format!(
            "a grid of {:.0} × {:.0} × {:.0} voxels needs about {:.0} GiB, more than the limit of \
             {} voxels; use a larger voxel or a smaller structure",
            cells[0],
            cells[1],
            cells[2],
            voxels * 40.0 / (1u64 << 30) as f64,
            MAX_DESIGN_VOXELS
        ),
    }
}

/// A design-space grid, refused before anything is allocated when it would not fit in memory.
pub(crate) fn design_grid(
    origin: Point3<f64>,
    voxel_size: f64,
    dims: [usize; 3],
) -> Result<GridSpec, PlanError> {
    let n = dims.iter().try_fold(1usize, |acc, &d| acc.checked_mul(d));
    match n {
        Some(n) if n <= MAX_DESIGN_VOXELS => Ok(GridSpec::new(origin, voxel_size, dims)?),
        _ => Err(grid_too_large(dims.map(|d| d as f64))),
    }
}

/// Refuses a value that is not a finite positive number.
pub(crate) fn positive(parameter: Parameter, value: f64) -> Result<(), PlanError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(PlanError::InvalidParameter {
            parameter,
            reason: format!("must be positive, got {value}"),
        })
    }
}

/// Refuses a layer height that is not positive or is below one voxel (each layer would then be
/// an empty slice and a wall would have thousands of them).
pub(crate) fn layer_step(layer_height: f64, voxel_size: f64) -> Result<(), PlanError> {
    positive(Parameter::LayerHeight, layer_height)?;
    if layer_height < voxel_size {
        return Err(PlanError::InvalidParameter {
            parameter: Parameter::LayerHeight,
            reason: format!("{layer_height} m is less than one voxel ({voxel_size} m)"),
        });
    }
    Ok(())
}

/// Top-boundary heights of layers of `step` from `base` up to `top` (the last one is `top`).
pub(crate) fn layer_heights(base: f64, top: f64, step: f64) -> Vec<f64> {
    let n = ((top - base) / step - 1e-9).ceil().max(1.0) as usize;
    (1..=n).map(|idx| (base + idx as f64 * step).min(top)).collect()
}

#[cfg(test)]
mod formwork_tests {
    use super::*;
    use crate::structure::{ArchParams, ArchProfile, CustomParams, arch, custom};
    use crate::{ClosedMesh, TriMesh};

    /// The distance of `inside` from each wall's plane, on the free side (metres, walls' order).
    fn clearances(formwork: &Formwork, inside: Point3<f64>) -> Vec<f64> {
        formwork.walls.iter().map(|w| -w.depth(&inside)).collect()
    }

    #[test]
    fn a_wall_is_formed_on_its_four_vertical_faces() {
        let params = WallParams { length: 0.7, width: 0.4, height: 0.7, layer_height: None };
        let mut structure = wall(&params, 0.01).unwrap();
        let formwork = structure.formwork.clone().expect("a wall has a formwork");
        assert!(formwork.solids.is_empty());
        // A point at (0.1, 0.3): 0.1 from x = 0, 0.6 from x = 0.7, 0.3 from y = 0, 0.1 from y = 0.4.
        let c = clearances(&formwork, Point3::new(0.1, 0.3, 0.5));
        let expected = [0.1, 0.6, 0.3, 0.1];
        for (got, want) in c.iter().zip(expected) {
            assert!((got - want).abs() < 1e-12, "{c:?}");
        }
        // Outside each face by 5 mm: inside exactly one solid, 5 mm deep.
        for p in [[-0.005, 0.2], [0.705, 0.2], [0.35, -0.005], [0.35, 0.405]] {
            let depths: Vec<f64> =
                formwork.walls.iter().map(|w| w.depth(&Point3::new(p[0], p[1], 0.3))).collect();
            let inside: Vec<&f64> = depths.iter().filter(|&&d| d > 0.0).collect();
            assert_eq!(inside.len(), 1, "{p:?}: {depths:?}");
            assert!((inside[0] - 0.005).abs() < 1e-12);
        }
        // Off by default; on puts it into the physics ground; off takes it out again.
        assert!(structure.ground.formwork.is_none());
        structure.set_formwork(true).unwrap();
        assert_eq!(structure.ground.formwork.as_ref(), Some(&formwork));
        structure.set_formwork(false).unwrap();
        assert!(structure.ground.formwork.is_none());
    }

    #[test]
    fn an_arch_is_formed_front_back_outside_and_on_its_centering() {
        for (profile, segments) in
            [(ArchProfile::Round, 96), (ArchProfile::Triangle { base_angle_deg: 60.0 }, 96)]
        {
            let params = ArchParams { profile, arc_segments: segments, ..ArchParams::default() };
            let structure = arch(&params, 0.01).unwrap();
            let formwork = structure.formwork.expect("an arch has a formwork");
            let half_outer = params.span / 2.0 + params.base_thickness;
            // Clearances of a point 0.05 inside the −x outer face, 0.05 behind the front.
            let c = clearances(&formwork, Point3::new(-half_outer + 0.05, 0.05, 0.1));
            let expected = [0.05, 2.0 * half_outer - 0.05, 0.05, params.depth - 0.05];
            for (got, want) in c.iter().zip(expected) {
                assert!((got - want).abs() < 1e-12, "{c:?}");
            }
            assert_eq!(formwork.solids.len(), 1);
            let centering = &formwork.solids[0];
            // The opening's area: n isosceles triangles of the inscribed polygon, or the triangle.
            let half = params.span / 2.0;
            let area = match profile {
                ArchProfile::Round => {
                    let n = segments as f64;
                    n * 0.5 * half * half * (std::f64::consts::PI / n).sin()
                }
                ArchProfile::Triangle { .. } => half * params.apex_height(),
            };
            let volume = area * params.depth;
            assert!(
                (centering.volume() - volume).abs() < 1e-12,
                "{} vs {volume}",
                centering.volume()
            );
            let bounds = centering.aabb();
            assert!((bounds.min - Point3::new(-half, 0.0, 0.0)).norm() < 1e-12);
            assert!(
                (bounds.max - Point3::new(half, params.depth, params.apex_height())).norm() < 1e-9
            );
        }
    }

    #[test]
    fn resting_on_the_centering_moves_the_opening_from_b_to_g() {
        for profile in [ArchProfile::Round, ArchProfile::Triangle { base_angle_deg: 50.0 }] {
            let paper = ArchParams { profile, ..ArchParams::default() };
            let half = paper.span / 2.0;
            let apex = paper.apex_height();
            let resting = ArchParams { rest_on_centering: true, ..paper };
            let (a, b) = (arch(&paper, 0.01).unwrap(), arch(&resting, 0.01).unwrap());
            let spec = *a.space.spec();
            let [nx, ny, nz] = spec.dims;
            let (mut moved, mut opening) = (0, 0);
            for i in 0..nx {
                for j in 0..ny {
                    for k in 0..nz {
                        let v = [i, j, k];
                        let c = spec.center(v);
                        // Well inside the opening and within the arch's depth, or well clear of
                        // it (half a voxel's diagonal and more from the profile).
                        let (x, z) = (c.x.abs(), c.z);
                        let inner = match profile {
                            ArchProfile::Round => (x * x + z * z).sqrt() - half,
                            ArchProfile::Triangle { .. } => {
                                (z - apex * (1.0 - x / half)) * (half / apex).atan().cos()
                            }
                        };
                        let in_depth = c.y > 0.0 && c.y < paper.depth;
                        let in_opening = inner < -0.009 && x < half - 0.009 && z > 0.0;
                        let (ga, gb) = (a.space.ground().get(v), b.space.ground().get(v));
                        let (ba, bb) = (a.space.boundary().get(v), b.space.boundary().get(v));
                        if in_opening && in_depth {
                            opening += 1;
                            // The paper's tensors: boundary; resting on the centering: ground.
                            assert!(ba && !ga && gb && !bb, "{profile:?} {c:?}");
                        } else if ga != gb || ba != bb {
                            moved += 1;
                            // Nothing else changes but the opening's rim within the depth.
                            assert!(in_depth && inner < 0.009 && ba && gb, "{profile:?} {c:?}");
                        }
                    }
                }
            }
            assert!(opening > 1000, "{opening}");
            assert!(moved < opening, "{moved} {opening}");
            // The guide and the exact region are the paper's.
            assert_eq!(a.space.guide(), b.space.guide());
        }
    }

    #[test]
    fn a_custom_structure_has_no_formwork() {
        let region =
            ClosedMesh::new(TriMesh::cuboid(Point3::origin(), Point3::new(0.2, 0.2, 0.2))).unwrap();
        let params = CustomParams { region, ground: None, guide: None, layer_height: None };
        let mut structure = custom(&params, 0.02).unwrap();
        assert!(structure.formwork.is_none());
        let err = structure.set_formwork(true).unwrap_err();
        assert!(
            matches!(err, PlanError::InvalidParameter { parameter: Parameter::Formwork, .. }),
            "{err}"
        );
        structure.set_formwork(false).unwrap();
    }
}
