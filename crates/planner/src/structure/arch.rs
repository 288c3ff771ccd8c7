//! The paper's arches: a stacking region between an inner profile and a rectangular exterior.

use std::f64::consts::PI;

use cairn_voxel::{BitGrid, BoxShape, ExtrudedProfile, Shape, rasterize_solid, rasterize_surface};
use nalgebra::{Point2, Point3, Vector3};

use crate::design_space::DesignSpace;
use crate::error::{Parameter, PlanError};
use crate::exact::Region;
use crate::mesh::{Aabb, ClosedMesh, TriMesh};
use crate::settle::{Formwork, Ground};
use crate::structure::{
    Completion, REGION_DEPTH, Structure, box_sides, padded_design_grid, positive,
};

/// The inner profile of an arch.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ArchProfile {
    /// A semicircle over the span (ArchRound).
    Round,
    /// A triangle over the span with these base angles in degrees (ArchTri50/60/70).
    Triangle {
        /// Base angle θ, degrees; the apex is at height span/2·tan θ.
        base_angle_deg: f64,
    },
}

/// Parameters of an arch (docs/method.md defaults in brackets).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArchParams {
    /// The inner profile.
    pub profile: ArchProfile,
    /// Inner span along x, metres [0.8].
    pub span: f64,
    /// Thickness at each base along x, metres [0.2].
    pub base_thickness: f64,
    /// Height of the exterior rectangle's top above the inner profile's apex, metres [0.2].
    pub crown_height: f64,
    /// Depth along y, metres [0.2].
    pub depth: f64,
    /// Number of line segments of a round profile (more is smoother) (default 96).
    pub arc_segments: usize,
    /// Height of each layer: a top boundary closes each layer, and rises by this once no stone
    /// fits below it, so both piers rise together. `None`: one region, no layers.
    pub layer_height: Option<f64>,
    /// Whether the centering is support in the design tensors: the opening under the inner
    /// profile is part of G (a stone may rest on it and touch it, as voussoirs are laid on a
    /// centering) instead of B. Meant with the formwork in the physics checks
    /// ([`crate::Structure::set_formwork`]), which hold what rests on the centering. `false`
    /// (default): the opening is boundary, the paper's tensors.
    pub rest_on_centering: bool,
}

impl ArchProfile {
    /// The base angle of docs/method.md's default triangular arch (ArchTri60), degrees.
    pub const DEFAULT_BASE_ANGLE_DEG: f64 = 60.0;
}

impl Default for ArchParams {
    /// The paper's round arch (ArchRound).
    fn default() -> Self {
        ArchParams {
            profile: ArchProfile::Round,
            span: 0.8,
            base_thickness: 0.2,
            crown_height: 0.2,
            depth: 0.2,
            arc_segments: 96,
            layer_height: None,
            rest_on_centering: false,
        }
    }
}

impl ArchParams {
    /// Height of the inner profile's apex above the ground, metres.
    pub fn apex_height(&self) -> f64 {
        match self.profile {
            ArchProfile::Round => self.span / 2.0,
            ArchProfile::Triangle { base_angle_deg } => {
                self.span / 2.0 * base_angle_deg.to_radians().tan()
            }
        }
    }

    /// The inner profile as a closed polygon in the x-z plane, closed one voxel below the ground
    /// so that the opening under it is boundary too.
    fn inner_polygon(&self, below: f64) -> Vec<Point2<f64>> {
        let half = self.span / 2.0;
        let mut polygon = vec![Point2::new(half, below)];
        match self.profile {
            ArchProfile::Round => {
                let n = self.arc_segments.max(8);
                polygon.extend((0..=n).map(|idx| {
                    let angle = PI * idx as f64 / n as f64;
                    Point2::new(half * angle.cos(), half * angle.sin())
                }));
            }
            ArchProfile::Triangle { .. } => {
                polygon.push(Point2::new(half, 0.0));
                polygon.push(Point2::new(0.0, self.apex_height()));
                polygon.push(Point2::new(-half, 0.0));
            }
        }
        polygon.push(Point2::new(-half, below));
        polygon
    }

    /// The opening under the inner profile down to the ground z = 0, as a convex polygon in the
    /// x-z plane (the centering's cross-section): the profile from (span/2, 0) over the apex to
    /// (−span/2, 0).
    fn opening_polygon(&self) -> Vec<Point2<f64>> {
        let half = self.span / 2.0;
        match self.profile {
            ArchProfile::Round => {
                let n = self.arc_segments.max(8);
                (0..=n)
                    .map(|idx| {
                        let angle = PI * idx as f64 / n as f64;
                        // Both ends exactly on the ground (sin π is not exactly 0).
                        let z = if idx == 0 || idx == n { 0.0 } else { half * angle.sin() };
                        Point2::new(half * angle.cos(), z)
                    })
                    .collect()
            }
            ArchProfile::Triangle { .. } => vec![
                Point2::new(half, 0.0),
                Point2::new(0.0, self.apex_height()),
                Point2::new(-half, 0.0),
            ],
        }
    }

    /// The arch's centering: the opening under the inner profile from y = 0 to y = depth, a
    /// convex prism standing on the ground.
    ///
    /// # Errors
    /// [`PlanError::InvalidParameter`] if the prism is degenerate (cannot happen for parameters
    /// that [`arch`] accepts).
    pub fn centering(&self) -> Result<ClosedMesh, PlanError> {
        let polygon = self.opening_polygon();
        let n = polygon.len();
        let vertices = [0.0, self.depth]
            .iter()
            .flat_map(|&y| polygon.iter().map(move |p| Point3::new(p.x, y, p.y)))
            .collect();
        let m = n as u32;
        let mut triangles = Vec::with_capacity(4 * n);
        for i in 1..m - 1 {
            triangles.push([0, i, i + 1]);
            triangles.push([m, m + i + 1, m + i]);
        }
        for i in 0..m {
            let j = (i + 1) % m;
            triangles.push([j, i, m + i]);
            triangles.push([j, m + i, m + j]);
        }
        ClosedMesh::new(TriMesh { vertices, triangles }).map_err(|err| {
            PlanError::InvalidParameter {
                parameter: Parameter::ArchSpan,
                reason: format!("the centering is degenerate: {err}"),
            }
        })
    }
}

/// Builds an arch: the stacking region lies between the inner profile and the rectangle
/// x ∈ [−span/2 − base, span/2 + base], z ∈ [0, apex + crown], y ∈ [0, depth]. The ground is
/// z < 0 outside the opening; the inner profile is both boundary and guiding surface. The run is
/// complete when one connected contact graph joins both bases.
///
/// # Errors
/// [`PlanError::InvalidParameter`] for impossible sizes or angles, [`PlanError::Voxel`] for a grid
/// too large.
pub fn arch(params: &ArchParams, voxel_size: f64) -> Result<Structure, PlanError> {
    positive(Parameter::VoxelSize, voxel_size)?;
    positive(Parameter::ArchSpan, params.span)?;
    positive(Parameter::ArchBaseThickness, params.base_thickness)?;
    positive(Parameter::ArchCrownHeight, params.crown_height)?;
    positive(Parameter::ArchDepth, params.depth)?;
    if let ArchProfile::Triangle { base_angle_deg } = params.profile
        && !(base_angle_deg > 0.0 && base_angle_deg < 90.0)
    {
        return Err(PlanError::InvalidParameter {
            parameter: Parameter::ArchBaseAngle,
            reason: format!("must lie strictly between 0 and 90 degrees, got {base_angle_deg}"),
        });
    }
    let min_side = params.base_thickness.min(params.depth).min(params.crown_height);
    if voxel_size * 2.0 > min_side {
        return Err(PlanError::InvalidParameter {
            parameter: Parameter::VoxelSize,
            reason: format!(
                "{voxel_size} m is more than half the arch's thinnest part ({min_side} m)"
            ),
        });
    }
    let half_outer = params.span / 2.0 + params.base_thickness;
    let top = params.apex_height() + params.crown_height;
    let tau = voxel_size;
    let spec = padded_design_grid(
        Point3::new(-half_outer, 0.0, 0.0),
        Vector3::new(2.0 * half_outer, params.depth, top),
        tau,
    )?;

    let mut ground = BitGrid::new(spec);
    let mut boundary = BitGrid::new(spec);
    let half = params.span / 2.0;
    let [nx, ny, nz] = spec.dims;
    for i in 0..nx {
        for j in 0..ny {
            for k in 0..nz {
                let c = spec.center([i, j, k]);
                let outside =
                    c.x.abs() > half_outer || c.y < 0.0 || c.y > params.depth || c.z > top;
                if c.z < 0.0 && c.x.abs() > half {
                    ground.set([i, j, k], true);
                } else if outside {
                    boundary.set([i, j, k], true);
                }
            }
        }
    }
    // The extrusion runs past both y faces so its end caps are outside the grid.
    let inner = ExtrudedProfile::new(
        params.inner_polygon(-2.0 * tau),
        -1.0 - params.depth,
        1.0 + 2.0 * params.depth,
    );
    let mut opening = BitGrid::new(spec);
    rasterize_solid(&mut opening, &inner);
    if params.rest_on_centering {
        // The centering within the arch's depth; in front of and behind it the opening stays
        // outside the boundary, as it was.
        let inside: Vec<[usize; 3]> = opening.iter_ones().filter(|&v| !boundary.get(v)).collect();
        for v in inside {
            ground.set(v, true);
        }
    } else {
        boundary.or_assign(&opening);
    }
    let region = Region::from_shape(ArchRegion {
        outer: BoxShape {
            min: Point3::new(-half_outer, 0.0, -REGION_DEPTH),
            max: Point3::new(half_outer, params.depth, top),
        },
        opening_box: inner.aabb(),
        opening: inner.clone(),
    });
    let mut guide = BitGrid::new(spec);
    rasterize_surface(&mut guide, &inner);
    let below_ground: Vec<[usize; 3]> =
        guide.iter_ones().filter(|&v| spec.center(v).z < 0.0).collect();
    for v in below_ground {
        guide.set(v, false);
    }
    let slice_area = (0..nz)
        .map(|k| {
            let z = spec.center([0, 0, k]).z;
            let inner_width = match params.profile {
                _ if z < 0.0 || z > top => return 0.0,
                ArchProfile::Round => 2.0 * (half * half - z * z).max(0.0).sqrt(),
                ArchProfile::Triangle { .. } => {
                    2.0 * half * (1.0 - z / params.apex_height()).max(0.0)
                }
            };
            (2.0 * half_outer - inner_width) * params.depth
        })
        .collect();
    Ok(Structure {
        kind: "arch",
        space: DesignSpace::new(ground, boundary, guide),
        // Physically the arch stands on a floor that runs under the opening too; only the design
        // tensor G leaves the opening out, so that no stone is planned to rest there.
        ground: Ground::plane(0.0),
        region,
        layers: match params.layer_height {
            Some(step) => crate::structure::layer_heights(0.0, top, step),
            None => Vec::new(),
        },
        slice_area,
        base_z: 0.0,
        // The ground under each pier, one base thickness wide, as deep as the grid goes.
        completion: Completion::ArchClosure {
            left: Aabb {
                min: Point3::new(-half_outer, 0.0, spec.origin.z),
                max: Point3::new(-half, params.depth, 0.0),
            },
            right: Aabb {
                min: Point3::new(half, 0.0, spec.origin.z),
                max: Point3::new(half_outer, params.depth, 0.0),
            },
        },
        // Built as arches are: between front, back and outer forms, on a centering.
        formwork: Some(Formwork {
            walls: box_sides(-half_outer, half_outer, 0.0, params.depth),
            solids: vec![params.centering()?],
            held: false,
        }),
    })
}

/// The arch's stacking region as exact geometry: the outer box minus the opening under the inner
/// profile.
struct ArchRegion {
    outer: BoxShape,
    opening: ExtrudedProfile,
    /// The opening's box (min, max corners).
    opening_box: (Point3<f64>, Point3<f64>),
}

impl Shape for ArchRegion {
    fn signed_distance(&self, p: &Point3<f64>) -> f64 {
        let outer = self.outer.signed_distance(p);
        // Outside the opening's box by g, the opening's distance is at least g, so its term
        // (−distance) is at most −g: when that is no more than the outer box's term, the maximum
        // is the outer one, exactly as if the opening had been measured (a pier's stones, and
        // every point near a front, back or outer face, skip the profile's hundred edges).
        let (lo, hi) = self.opening_box;
        let gap = Vector3::new(
            (lo.x - p.x).max(p.x - hi.x).max(0.0),
            (lo.y - p.y).max(p.y - hi.y).max(0.0),
            (lo.z - p.z).max(p.z - hi.z).max(0.0),
        )
        .norm();
        if gap > 0.0 && -gap <= outer {
            return outer;
        }
        outer.max(-self.opening.signed_distance(p))
    }

    fn aabb(&self) -> (Point3<f64>, Point3<f64>) {
        self.outer.aabb()
    }
}
