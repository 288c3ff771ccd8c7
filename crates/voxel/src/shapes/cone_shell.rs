use nalgebra::{Point3, Unit, Vector3};

use super::{Shape, infinite_aabb};

/// A shell around an infinite single-nappe cone.
///
/// The cone `K` has its apex at `apex`, opens along the unit vector `axis` and has half-angle
/// `half_angle` (radians, between the axis and the cone surface, in (0, π/2)); K is the convex set
/// of points whose direction from the apex is within `half_angle` of `axis`. With `s(p)` the exact
/// signed distance to K (negative inside), the shell is `{p : inner_offset ≤ s(p) ≤ outer_offset}`
/// (metres): e.g. `inner_offset = 0, outer_offset = 0.4` is the 0.4 m thick layer outside the cone
/// (the dome's conical top has its apex up and `axis = −z`). Conservative signed distance
/// `max(inner_offset − s, s − outer_offset)`. Unbounded (cut it with an [`crate::Intersection`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ConeShell {
    /// Apex of the cone, metres.
    pub apex: Point3<f64>,
    /// Direction in which the cone opens.
    pub axis: Unit<Vector3<f64>>,
    /// Half-angle between axis and surface, radians.
    pub half_angle: f64,
    /// Inner offset from the cone surface, metres (negative: inside the cone).
    pub inner_offset: f64,
    /// Outer offset from the cone surface, metres.
    pub outer_offset: f64,
}

impl ConeShell {
    /// Exact signed distance to the solid cone K.
    fn cone_distance(&self, p: &Point3<f64>) -> f64 {
        let w = p - self.apex;
        let h = w.dot(&self.axis);
        let r = (w - self.axis.into_inner() * h).norm();
        let (sin, cos) = self.half_angle.sin_cos();
        // Beyond the apex' polar cone the nearest point of K is the apex.
        if h * cos + r * sin < 0.0 { w.norm() } else { r * cos - h * sin }
    }
}

impl Shape for ConeShell {
    fn signed_distance(&self, p: &Point3<f64>) -> f64 {
        let s = self.cone_distance(p);
        (self.inner_offset - s).max(s - self.outer_offset)
    }
    fn aabb(&self) -> (Point3<f64>, Point3<f64>) {
        infinite_aabb()
    }
}
