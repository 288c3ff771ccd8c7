use nalgebra::{Point2, Point3};

use super::Shape;
use super::polygon::{polygon_bounds, polygon_sdf};

/// A closed simple polygon in the x-z plane (`Point2::new(x, z)`, metres) extruded along y over
/// `[y_min, y_max]`: arch profiles. Exact signed distance.
#[derive(Clone, Debug, PartialEq)]
pub struct ExtrudedProfile {
    /// The profile, vertices `(x, z)` in order (closed implicitly), metres.
    pub polygon: Vec<Point2<f64>>,
    /// Lower y of the extrusion, metres.
    pub y_min: f64,
    /// Upper y of the extrusion, metres.
    pub y_max: f64,
}

impl Shape for ExtrudedProfile {
    fn signed_distance(&self, p: &Point3<f64>) -> f64 {
        let d = polygon_sdf(&self.polygon, Point2::new(p.x, p.z));
        let c = 0.5 * (self.y_min + self.y_max);
        let h = 0.5 * (self.y_max - self.y_min);
        let e = (p.y - c).abs() - h;
        let (dx, dy) = (d.max(0.0), e.max(0.0));
        d.max(e).min(0.0) + (dx * dx + dy * dy).sqrt()
    }
    fn aabb(&self) -> (Point3<f64>, Point3<f64>) {
        let (lo, hi) = polygon_bounds(&self.polygon);
        (Point3::new(lo.x, self.y_min, lo.y), Point3::new(hi.x, self.y_max, hi.y))
    }
}
