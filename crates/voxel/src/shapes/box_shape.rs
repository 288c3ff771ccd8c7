use nalgebra::{Point3, Vector3};

use super::Shape;

/// An axis-aligned box `[min, max]` (metres), exact signed distance.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BoxShape {
    /// Minimum corner, metres.
    pub min: Point3<f64>,
    /// Maximum corner, metres.
    pub max: Point3<f64>,
}

impl Shape for BoxShape {
    fn signed_distance(&self, p: &Point3<f64>) -> f64 {
        let c = nalgebra::center(&self.min, &self.max);
        let h = (self.max - self.min) / 2.0;
        let q: Vector3<f64> = (p - c).abs() - h;
        let outside = q.sup(&Vector3::zeros()).norm();
        let inside = q.max().min(0.0);
        outside + inside
    }
    fn aabb(&self) -> (Point3<f64>, Point3<f64>) {
        (self.min, self.max)
    }
}
