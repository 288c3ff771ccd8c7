use nalgebra::{Point3, Vector3};

use super::Shape;

/// The spherical shell `inner_radius ≤ ‖p − center‖ ≤ outer_radius` (metres); a solid ball when
/// `inner_radius ≤ 0`. Exact signed distance.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SphereShell {
    /// Centre, metres.
    pub center: Point3<f64>,
    /// Inner radius, metres.
    pub inner_radius: f64,
    /// Outer radius, metres.
    pub outer_radius: f64,
}

impl Shape for SphereShell {
    fn signed_distance(&self, p: &Point3<f64>) -> f64 {
        let r = (p - self.center).norm();
        (r - self.outer_radius).max(self.inner_radius - r)
    }
    fn aabb(&self) -> (Point3<f64>, Point3<f64>) {
        let e = Vector3::repeat(self.outer_radius.max(0.0));
        (self.center - e, self.center + e)
    }
}
