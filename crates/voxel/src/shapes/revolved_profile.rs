use nalgebra::{Point2, Point3};

use super::Shape;
use super::polygon::{polygon_bounds, polygon_sdf};

/// A solid of revolution about the vertical axis through `axis = (x, y)`: the closed simple
/// polygon `polygon` in the meridian half-plane (`Point2::new(r, z)`, r ≥ 0, metres) swept
/// around the axis. Dome shells: the region between the inner and outer profile curves. Exact
/// signed distance (for r ≥ 0 profiles).
#[derive(Clone, Debug, PartialEq)]
pub struct RevolvedProfile {
    /// The profile, vertices `(r, z)` in order (closed implicitly), metres.
    pub polygon: Vec<Point2<f64>>,
    /// The axis' position `(x, y)`, metres.
    pub axis: Point2<f64>,
}

impl Shape for RevolvedProfile {
    fn signed_distance(&self, p: &Point3<f64>) -> f64 {
        let r = (p.x - self.axis.x).hypot(p.y - self.axis.y);
        polygon_sdf(&self.polygon, Point2::new(r, p.z))
    }
    fn aabb(&self) -> (Point3<f64>, Point3<f64>) {
        let (lo, hi) = polygon_bounds(&self.polygon);
        let r = hi.x.abs().max(lo.x.abs());
        (
            Point3::new(self.axis.x - r, self.axis.y - r, lo.y),
            Point3::new(self.axis.x + r, self.axis.y + r, hi.y),
        )
    }
}
