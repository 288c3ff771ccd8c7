use nalgebra::{Point2, Point3};

use super::Shape;
use super::polygon::{PolygonIndex, polygon_bounds};

/// A closed simple polygon in the x-z plane (`Point2::new(x, z)`, metres) extruded along y over
/// `[y_min, y_max]`: arch profiles. Exact signed distance, with the polygon's edges indexed in a
/// box tree (a round profile's hundred edges cost a few edge tests per query).
#[derive(Clone, Debug, PartialEq)]
pub struct ExtrudedProfile {
    /// The profile, vertices `(x, z)` in order (closed implicitly), metres, with its edge tree.
    index: PolygonIndex,
    /// Lower y of the extrusion, metres.
    y_min: f64,
    /// Upper y of the extrusion, metres.
    y_max: f64,
}

impl ExtrudedProfile {
    /// The profile `polygon` (vertices `(x, z)` in order, closed implicitly, metres) extruded
    /// over y ∈ `[y_min, y_max]`.
    pub fn new(polygon: Vec<Point2<f64>>, y_min: f64, y_max: f64) -> ExtrudedProfile {
        ExtrudedProfile { index: PolygonIndex::new(polygon), y_min, y_max }
    }

    /// The profile's vertices `(x, z)`, metres.
    pub fn polygon(&self) -> &[Point2<f64>] {
        self.index.polygon()
    }

    /// The extrusion's y range `(y_min, y_max)`, metres.
    pub fn y_range(&self) -> (f64, f64) {
        (self.y_min, self.y_max)
    }
}

impl Shape for ExtrudedProfile {
    fn signed_distance(&self, p: &Point3<f64>) -> f64 {
        let d = self.index.sdf(Point2::new(p.x, p.z));
        let c = 0.5 * (self.y_min + self.y_max);
        let h = 0.5 * (self.y_max - self.y_min);
        let e = (p.y - c).abs() - h;
        let (dx, dy) = (d.max(0.0), e.max(0.0));
        d.max(e).min(0.0) + (dx * dx + dy * dy).sqrt()
    }
    fn aabb(&self) -> (Point3<f64>, Point3<f64>) {
        let (lo, hi) = polygon_bounds(self.index.polygon());
        (Point3::new(lo.x, self.y_min, lo.y), Point3::new(hi.x, self.y_max, hi.y))
    }
}
