use nalgebra::{Point3, Vector3};

use super::{Shape, infinite_aabb};

/// The half-space `{x : (x − point)·normal ≤ 0}`: the solid lies opposite to `normal` (which need
/// not be unit length). Exact signed distance.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HalfSpace {
    /// A point on the bounding plane, metres.
    pub point: Point3<f64>,
    /// Outward normal of the bounding plane (pointing away from the solid).
    pub normal: Vector3<f64>,
}

impl Shape for HalfSpace {
    fn signed_distance(&self, p: &Point3<f64>) -> f64 {
        (p - self.point).dot(&self.normal) / self.normal.norm()
    }
    fn aabb(&self) -> (Point3<f64>, Point3<f64>) {
        let (mut lo, mut hi) = infinite_aabb();
        let n = self.normal;
        // Axis-aligned normals bound one side.
        if n.y == 0.0 && n.z == 0.0 {
            if n.x > 0.0 {
                hi.x = self.point.x;
            } else if n.x < 0.0 {
                lo.x = self.point.x;
            }
        } else if n.x == 0.0 && n.z == 0.0 {
            if n.y > 0.0 {
                hi.y = self.point.y;
            } else if n.y < 0.0 {
                lo.y = self.point.y;
            }
        } else if n.x == 0.0 && n.y == 0.0 {
            if n.z > 0.0 {
                hi.z = self.point.z;
            } else if n.z < 0.0 {
                lo.z = self.point.z;
            }
        }
        (lo, hi)
    }
}
