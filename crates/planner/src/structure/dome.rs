//! The paper's dome: its shell, parameters and mirror planes (docs/method.md, "The structures" →
//! Dome). The segment-wise design loop that plans it is [`crate::plan_dome`].
//!
//! # Geometry (world frame: metres, z up, the dome's axis is the z axis)
//!
//! The inner surface is the *sphere-cone* of radius `R` ([`DomeParams::inner_radius`]): the sphere
//! of radius `R` centred on the ground at the axis, from the ground up to elevation `e`
//! ([`DomeParams::transition_elevation_deg`], where the inclination of the sphere is `90° − e`),
//! then the tangent cone of constant inclination `90° − e` up to its apex at `z = R / sin e`.
//! It is the convex hull of the ball of radius `R` and the apex. The outer surface is the
//! sphere-cone of radius `R + t` (`t` = [`DomeParams::thickness`]): on the spherical and the
//! conical part it is the inner surface offset by `t` along the normal; only the apex stays sharp
//! (`z = (R + t) / sin e`) instead of rounded.
//!
//! Points of the shell are located by orthogonal *shell coordinates* relative to the
//! mid-surface (the sphere-cone of radius `ρ = R + t/2`), in the meridian half-plane
//! `(r, z)`, `r = √(x² + y²)`:
//! * `s`, the **meridian coordinate**: arc length along the mid-curve from the ground
//!   (`s = ρ·θ` on the spherical part, θ the elevation seen from the centre; `s = ρ·e + u` on the
//!   conical part, `u` the distance along the cone line from the tangent circle);
//! * `w`, the **normal offset** from the mid-surface (`−t/2` on the inner, `+t/2` on the outer
//!   surface);
//! * `φ = atan2(y, x)`, the **azimuth**, counter-clockwise seen from above (from +x towards +y).
//!
//! The shell is exactly `{z ≥ 0, |w| ≤ t/2}`; the quarter planned here is `0 ≤ φ ≤ 90°`.
use std::f64::consts::FRAC_PI_2;
use std::path::PathBuf;

use cairn_voxel::Shape;
use nalgebra::{Isometry3, Point3};

use crate::error::{Parameter, PlanError};
use crate::mesh::TriMesh;
use crate::settle::Ground;
use crate::stone::{Stone, StoneId};
use crate::structure::positive;

/// Parameters of the dome (docs/method.md defaults in brackets, [`Default`] gives them). Lengths in
/// metres, angles in degrees.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DomeParams {
    /// `R`: radius of the inner sphere, centred on the ground at the axis, metres [1.0; span 2 m].
    pub inner_radius: f64,
    /// `e`: elevation at which the inner sphere turns into the tangent cone, degrees, in (0, 90]
    /// [30: z = R·sin 30° = 0.5 m, r = 0.866 m; the cone has a constant 60° inclination and its
    /// apex at z = R / sin e = 2.0 m].
    pub transition_elevation_deg: f64,
    /// `t`: wall thickness, metres: the outer surface is the inner one offset by `t` along the
    /// normal [0.4].
    pub thickness: f64,
    /// Width of a segment along the mid-surface, at its ring's mid height, metres [0.4].
    pub segment_width: f64,
    /// Height of a ring along the meridian of the mid-surface (arc length), metres [0.3].
    pub segment_height: f64,
    /// How far each segment's stacking region extends beyond it, along the mid-surface, on both
    /// sides in width and below and above in height, metres [0.2].
    pub extension: f64,
    /// Voxel size τ of every segment's grid, metres [0.01].
    pub voxel_size: f64,
    /// Plan at most this many rings from the ground up; `None` plans up to the apex.
    pub max_rings: Option<usize>,
    /// A segment is finished after this many consecutive drawn stones fail to be placed in it
    /// (its `max_consecutive_failures`) [default 30].
    pub segment_patience: usize,
}

impl Default for DomeParams {
    fn default() -> Self {
        DomeParams {
            inner_radius: 1.0,
            transition_elevation_deg: 30.0,
            thickness: 0.4,
            segment_width: 0.4,
            segment_height: 0.3,
            extension: 0.2,
            voxel_size: 0.01,
            max_rings: None,
            segment_patience: 30,
        }
    }
}

impl DomeParams {
    /// Height of the inner surface's apex above the ground, `R / sin e`, metres.
    pub fn inner_apex_height(&self) -> f64 {
        self.inner_radius / self.transition_elevation_deg.to_radians().sin()
    }

    /// The meridian coordinate `s` of the outer apex, the top of the shell, metres (see the
    /// module documentation).
    pub fn meridian_top(&self) -> f64 {
        Geometry::new(self).s_max
    }

    /// Number of rings up to the apex (ignoring [`DomeParams::max_rings`]).
    pub fn ring_count(&self) -> usize {
        Geometry::new(self).ring_count(self.segment_height, self.voxel_size)
    }

    /// Volume of the quarter shell (0° ≤ φ ≤ 90°, `z ≥ 0`, `|w| ≤ t/2`) below the meridian
    /// coordinate `s_top`, cubic metres, computed exactly (no discretisation of the surfaces).
    /// `s_top ≥` [`DomeParams::meridian_top`] gives the whole quarter shell.
    pub fn envelope_volume(&self, s_top: f64) -> f64 {
        Geometry::new(self).envelope(s_top)
    }

    /// The dome's fixed ground for the physics checks: the ground plane z = 0 its sphere is
    /// centred on.
    pub fn ground(&self) -> Ground {
        Ground::plane(0.0)
    }

    /// The dome's stacking region as exact geometry: the shell between the inner and the outer
    /// sphere-cone (the ground below z = 0 is checked on its own).
    pub fn region(&self) -> crate::exact::Region {
        crate::exact::Region::from_shape(ShellRegion::new(&Geometry::new(self)))
    }

    /// The planned quarter's stacking region as exact geometry: the shell on the quarter's side of
    /// both mirror planes (`x ≥ 0`, `y ≥ 0`). Every segment is planned in it, so the pose in a
    /// blueprint stays on its side of the planes (to the planner's clearance) and the mirror
    /// images of the quarter ([`crate::whole_dome`]) do not overlap it.
    pub fn quarter_region(&self) -> crate::exact::Region {
        crate::exact::Region::from_shape(QuarterRegion {
            shell: ShellRegion::new(&Geometry::new(self)),
        })
    }

    /// Checks every parameter (what [`crate::plan_dome`] checks first).
    ///
    /// # Errors
    /// [`PlanError::InvalidParameter`] naming the first impossible one.
    pub fn validate(&self) -> Result<(), PlanError> {
        positive(Parameter::DomeInnerRadius, self.inner_radius)?;
        positive(Parameter::DomeThickness, self.thickness)?;
        positive(Parameter::DomeSegmentWidth, self.segment_width)?;
        positive(Parameter::DomeSegmentHeight, self.segment_height)?;
        positive(Parameter::VoxelSize, self.voxel_size)?;
        let e = self.transition_elevation_deg;
        if !(e.is_finite() && e > 0.0 && e <= 90.0) {
            return Err(PlanError::InvalidParameter {
                parameter: Parameter::DomeTransitionElevation,
                reason: format!("must lie in (0, 90] degrees, got {e}"),
            });
        }
        if !(self.extension.is_finite() && self.extension >= 0.0) {
            return Err(PlanError::InvalidParameter {
                parameter: Parameter::DomeExtension,
                reason: format!("must be zero or positive, got {}", self.extension),
            });
        }
        if self.segment_patience == 0 {
            return Err(PlanError::InvalidParameter {
                parameter: Parameter::DomeSegmentPatience,
                reason: "must be at least 1".into(),
            });
        }
        if self.voxel_size * 2.0 > self.thickness {
            return Err(PlanError::InvalidParameter {
                parameter: Parameter::VoxelSize,
                reason: format!(
                    "{} m is more than half the dome's thickness ({} m)",
                    self.voxel_size, self.thickness
                ),
            });
        }
        if self.max_rings == Some(0) {
            return Err(PlanError::InvalidParameter {
                parameter: Parameter::DomeMaxRings,
                reason: "must be at least 1".into(),
            });
        }
        Ok(())
    }
}

/// A vertical mirror plane through the dome's axis bounding the quarter.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum MirrorPlane {
    /// φ = 0°: the x-z plane; the mirror image of (x, y, z) is (x, −y, z).
    Phi0,
    /// φ = 90°: the y-z plane; the mirror image of (x, y, z) is (−x, y, z).
    Phi90,
}

impl MirrorPlane {
    /// The mirror image of a world point (metres).
    pub fn reflect(self, p: &Point3<f64>) -> Point3<f64> {
        match self {
            MirrorPlane::Phi0 => Point3::new(p.x, -p.y, p.z),
            MirrorPlane::Phi90 => Point3::new(-p.x, p.y, p.z),
        }
    }

    /// The plane's azimuth, degrees.
    pub fn azimuth_deg(self) -> f64 {
        match self {
            MirrorPlane::Phi0 => 0.0,
            MirrorPlane::Phi90 => 90.0,
        }
    }
}

/// A fictitious neighbour: the mirror image of a real placed stone across a [`MirrorPlane`].
#[derive(Clone, Debug)]
pub struct MirroredStone {
    /// Index of the real stone in [`crate::DomeLayout::layout`]'s `placed`.
    pub source: usize,
    /// The plane it is mirrored across.
    pub plane: MirrorPlane,
    /// The reflected stone, built with [`Stone::from_mesh`] from the reflected world mesh
    /// (triangle winding flipped so it stays outward); its id is the stock's size plus its index
    /// in [`crate::DomeLayout::mirrored`].
    pub stone: Stone,
    /// World from the reflected stone's canonical frame (metres): `pose * stone.mesh` is the
    /// mirror image of the real stone's world mesh.
    pub pose: Isometry3<f64>,
}

/// The mirror image of a stone at a world pose across `plane`: a new [`Stone`] built from the
/// reflected world mesh (winding flipped), with `id`, and its pose (world from its canonical
/// frame). `pose * mesh` of the result is the reflection of `stone_pose * stone.mesh`.
///
/// # Errors
/// [`PlanError::InvalidParameter`] if the reflected mesh cannot be made a stone (it always can
/// for a valid stone and a finite pose).
pub fn mirror_stone(
    stone: &Stone,
    stone_pose: &Isometry3<f64>,
    plane: MirrorPlane,
    id: StoneId,
) -> Result<(Stone, Isometry3<f64>), PlanError> {
    let vertices = stone.mesh.vertices().iter().map(|v| plane.reflect(&(stone_pose * v))).collect();
    let triangles = stone.mesh.triangles().iter().map(|&[a, b, c]| [a, c, b]).collect();
    let name = format!(
        "{}_mirror_{}",
        stone.name,
        match plane {
            MirrorPlane::Phi0 => "phi0",
            MirrorPlane::Phi90 => "phi90",
        }
    );
    let source: PathBuf = stone.source.clone();
    let mirrored = Stone::from_mesh(id, name, source, 1.0, TriMesh { vertices, triangles })
        .map_err(|err| PlanError::InvalidParameter {
            parameter: Parameter::Stones,
            reason: format!("cannot mirror stone {}: {err}", stone.id.0),
        })?;
    let pose = mirrored.canonical_pose(&Isometry3::identity());
    Ok((mirrored, pose))
}

/// The shell's analytic geometry (see the module documentation).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Geometry {
    pub(crate) rho_in: f64,
    pub(crate) rho_out: f64,
    pub(crate) rho_mid: f64,
    pub(crate) half_t: f64,
    pub(crate) e: f64,
    pub(crate) sin_e: f64,
    pub(crate) cos_e: f64,
    /// Meridian coordinate of the outer apex.
    pub(crate) s_max: f64,
}

impl Geometry {
    pub(crate) fn new(params: &DomeParams) -> Geometry {
        let e = params.transition_elevation_deg.to_radians();
        let (sin_e, cos_e) = e.sin_cos();
        let rho_in = params.inner_radius;
        let rho_out = params.inner_radius + params.thickness;
        let rho_mid = params.inner_radius + params.thickness / 2.0;
        Geometry {
            rho_in,
            rho_out,
            rho_mid,
            half_t: params.thickness / 2.0,
            e,
            sin_e,
            cos_e,
            s_max: rho_mid * e + rho_out * cos_e / sin_e,
        }
    }

    pub(crate) fn ring_count(&self, height: f64, tau: f64) -> usize {
        // A last sliver thinner than a voxel joins the ring below.
        (((self.s_max - tau) / height).ceil() as usize).max(1)
    }

    /// `(s, w)` of a point of the meridian half-plane `(r ≥ 0, z)`.
    pub(crate) fn shell_coords(&self, r: f64, z: f64) -> (f64, f64) {
        let u = -r * self.sin_e + z * self.cos_e;
        if u <= 0.0 {
            (self.rho_mid * z.atan2(r), r.hypot(z) - self.rho_mid)
        } else {
            (self.rho_mid * self.e + u, r * self.cos_e + z * self.sin_e - self.rho_mid)
        }
    }

    /// The meridian point `(r, z)` at `(s, w)`; beyond the apex of the offset line, the apex.
    pub(crate) fn meridian_point(&self, s: f64, w: f64) -> (f64, f64) {
        let rho = self.rho_mid + w;
        let s_break = self.rho_mid * self.e;
        if s <= s_break {
            let theta = s / self.rho_mid;
            (rho * theta.cos(), rho * theta.sin())
        } else {
            let u = (s - s_break).min(rho * self.cos_e / self.sin_e);
            ((rho * self.cos_e - u * self.sin_e).max(0.0), rho * self.sin_e + u * self.cos_e)
        }
    }

    pub(crate) fn mid_radius(&self, s: f64) -> f64 {
        self.meridian_point(s, 0.0).0
    }

    /// Exact volume of the quarter shell below `s_top`.
    pub(crate) fn envelope(&self, s_top: f64) -> f64 {
        let s_break = self.rho_mid * self.e;
        let theta = (s_top / self.rho_mid).clamp(0.0, self.e);
        let sphere = (self.rho_out.powi(3) - self.rho_in.powi(3)) / 3.0 * theta.sin();
        let u_top = s_top - s_break;
        let cone = if u_top > 0.0 {
            // ∫ dw ∫_0^U ((ρ+w)cos e − u sin e) du, U = min(u_top, (ρ+w) cot e): a quadratic in w
            // on each side of the kink, so Simpson's rule on the two pieces is exact.
            let f = |w: f64| {
                let rho = self.rho_mid + w;
                let big_u = u_top.min(rho * self.cos_e / self.sin_e);
                rho * self.cos_e * big_u - big_u * big_u * self.sin_e / 2.0
            };
            let simpson = |a: f64, b: f64| (b - a) / 6.0 * (f(a) + 4.0 * f((a + b) / 2.0) + f(b));
            let kink =
                (u_top * self.sin_e / self.cos_e - self.rho_mid).clamp(-self.half_t, self.half_t);
            simpson(-self.half_t, kink) + simpson(kink, self.half_t)
        } else {
            0.0
        };
        FRAC_PI_2 * (sphere + cone)
    }
}

/// The shell between the inner and the outer sphere-cone: the dome's stacking region as exact
/// geometry.
pub(crate) struct ShellRegion {
    pub(crate) inner: SphereCone,
    pub(crate) outer: SphereCone,
}

impl ShellRegion {
    pub(crate) fn new(geo: &Geometry) -> ShellRegion {
        ShellRegion {
            inner: SphereCone { rho: geo.rho_in, sin_e: geo.sin_e, cos_e: geo.cos_e },
            outer: SphereCone { rho: geo.rho_out, sin_e: geo.sin_e, cos_e: geo.cos_e },
        }
    }
}

impl Shape for ShellRegion {
    fn signed_distance(&self, p: &Point3<f64>) -> f64 {
        self.outer.signed_distance(p).max(-self.inner.signed_distance(p))
    }

    fn aabb(&self) -> (Point3<f64>, Point3<f64>) {
        self.outer.aabb()
    }
}

/// The shell on the planned quarter's side of both mirror planes: the intersection of the shell
/// and the half-spaces `x ≥ 0` and `y ≥ 0` (the maximum of their signed distances, so a lower
/// bound of the distance outside and exact inside).
pub(crate) struct QuarterRegion {
    pub(crate) shell: ShellRegion,
}

impl Shape for QuarterRegion {
    fn signed_distance(&self, p: &Point3<f64>) -> f64 {
        self.shell.signed_distance(p).max(-p.x).max(-p.y)
    }

    fn aabb(&self) -> (Point3<f64>, Point3<f64>) {
        let (lo, hi) = self.shell.aabb();
        (Point3::new(0.0, 0.0, lo.z), hi)
    }
}

/// The inner solid (the sphere-cone of radius `rho`) as a [`Shape`] for the guiding surface.
pub(crate) struct SphereCone {
    pub(crate) rho: f64,
    pub(crate) sin_e: f64,
    pub(crate) cos_e: f64,
}

impl Shape for SphereCone {
    fn signed_distance(&self, p: &Point3<f64>) -> f64 {
        let r = p.x.hypot(p.y);
        let u = -r * self.sin_e + p.z * self.cos_e;
        if u <= 0.0 {
            r.hypot(p.z) - self.rho
        } else if u < self.rho * self.cos_e / self.sin_e {
            r * self.cos_e + p.z * self.sin_e - self.rho
        } else {
            r.hypot(p.z - self.rho / self.sin_e)
        }
    }

    fn aabb(&self) -> (Point3<f64>, Point3<f64>) {
        (
            Point3::new(-self.rho, -self.rho, -self.rho),
            Point3::new(self.rho, self.rho, self.rho / self.sin_e),
        )
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::{Translation3, UnitQuaternion};

    use super::*;
    use crate::testutil::{dome_shell_grid, lumpy_stone, small_dome_params};

    #[test]
    fn default_geometry_matches_the_paper() {
        let p = DomeParams::default();
        assert!((p.inner_apex_height() - 2.0).abs() < 1e-12);
        let g = Geometry::new(&p);
        // The sphere turns into the cone at z = 0.5 m, r = 0.866 m on the inner surface.
        let s_break = g.rho_mid * g.e;
        let (r, z) = g.meridian_point(s_break, -g.half_t);
        assert!((r - 0.75f64.sqrt()).abs() < 1e-12 && (z - 0.5).abs() < 1e-12, "{r} {z}");
        // The inner cone's apex: r = 0 at z = 2.
        let (r, z) = g.meridian_point(1e3, -g.half_t);
        assert!(r.abs() < 1e-12 && (z - 2.0).abs() < 1e-12, "{r} {z}");
        // Shell coordinates invert the meridian map on both parts.
        for &(s, w) in &[(0.1, 0.0), (0.4, -0.15), (0.9, 0.1), (1.8, -0.19), (2.3, 0.19)] {
            let (r, z) = g.meridian_point(s, w);
            let (s2, w2) = g.shell_coords(r, z);
            assert!((s - s2).abs() < 1e-12 && (w - w2).abs() < 1e-12, "({s}, {w}) → ({s2}, {w2})");
        }
        assert_eq!(p.ring_count(), 11); // s_max = 1.2·π/6 + 1.4·√3 = 3.053 m
    }

    #[test]
    fn envelope_volume_matches_a_voxel_count() {
        let mut params = small_dome_params();
        params.voxel_size = 0.005;
        let g = Geometry::new(&params);
        let spec = dome_shell_grid(&params);
        for s_top in [0.1, 0.3, 0.5, 10.0] {
            let mut count = 0usize;
            let [nx, ny, nz] = spec.dims;
            for i in 0..nx {
                for j in 0..ny {
                    let c = spec.center([i, j, 0]);
                    if c.x < 0.0 || c.y < 0.0 {
                        continue;
                    }
                    for k in 0..nz {
                        let z = spec.center([i, j, k]).z;
                        let (s, w) = g.shell_coords(c.x.hypot(c.y), z);
                        if z >= 0.0 && w.abs() <= g.half_t && s <= s_top {
                            count += 1;
                        }
                    }
                }
            }
            let voxels = count as f64 * params.voxel_size.powi(3);
            let exact = params.envelope_volume(s_top);
            assert!((voxels - exact).abs() < 0.01 * exact, "s_top {s_top}: {voxels} vs {exact}");
        }
        // The whole quarter shell: a quarter of the difference of two similar solids.
        let solid = |rho: f64| {
            let e = g.e;
            let sphere = 2.0 / 3.0 * std::f64::consts::PI * rho.powi(3) * e.sin();
            // Above the elevation e: two cones on the circle (r0, z0), apices at 0 and at the apex.
            let r0 = rho * e.cos();
            let cone = std::f64::consts::PI * r0 * r0 * (rho / e.sin()) / 3.0;
            (sphere + cone) / 4.0
        };
        let whole = solid(g.rho_out) - solid(g.rho_in);
        assert!((params.envelope_volume(1e3) - whole).abs() < 1e-12, "{whole}");
    }

    #[test]
    fn mirrored_stones_are_exact_mirror_images() {
        let stone = lumpy_stone(0, [0.1, 0.07, 0.05]);
        let pose = Isometry3::from_parts(
            Translation3::new(0.3, 0.05, 0.2),
            UnitQuaternion::from_euler_angles(0.3, -0.2, 1.1),
        );
        for plane in [MirrorPlane::Phi0, MirrorPlane::Phi90] {
            let (mirror, mpose) = mirror_stone(&stone, &pose, plane, StoneId(7)).unwrap();
            assert_eq!(mirror.id, StoneId(7));
            assert!((mirror.volume() - stone.volume()).abs() < 1e-12);
            let world: Vec<Point3<f64>> =
                mirror.mesh.vertices().iter().map(|v| mpose * v).collect();
            for v in stone.mesh.vertices() {
                let image = plane.reflect(&(pose * v));
                let nearest =
                    world.iter().map(|w| (w - image).norm()).fold(f64::INFINITY, f64::min);
                assert!(nearest < 1e-9, "{plane:?}: {nearest}");
            }
            // The centre of mass is mirrored too, and the mesh stays outward (positive volume).
            let com = plane.reflect(&Point3::from(pose.translation.vector));
            assert!((Point3::from(mpose.translation.vector) - com).norm() < 1e-9);
            assert!(mirror.mesh.mesh().signed_volume() > 0.0);
        }
    }
}
