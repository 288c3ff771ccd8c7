use nalgebra::Point3;

use super::{Shape, infinite_aabb};

/// Union of shapes: `min` of their distances (conservative inside).
pub struct Union(pub Vec<Box<dyn Shape>>);

/// Intersection of shapes: `max` of their distances (conservative outside).
pub struct Intersection(pub Vec<Box<dyn Shape>>);

/// `a` minus `b`: `max(d_a, −d_b)`.
pub struct Difference(pub Box<dyn Shape>, pub Box<dyn Shape>);

/// Everything outside a shape: `−d`. Handy for boundaries ("outside the stacking region").
pub struct Complement(pub Box<dyn Shape>);

impl Shape for Union {
    fn signed_distance(&self, p: &Point3<f64>) -> f64 {
        self.0.iter().map(|s| s.signed_distance(p)).fold(f64::INFINITY, f64::min)
    }
    fn aabb(&self) -> (Point3<f64>, Point3<f64>) {
        let inf = f64::INFINITY;
        let mut lo = Point3::new(inf, inf, inf);
        let mut hi = Point3::new(-inf, -inf, -inf);
        for s in &self.0 {
            let (a, b) = s.aabb();
            lo = lo.inf(&a);
            hi = hi.sup(&b);
        }
        (lo, hi)
    }
}

impl Shape for Intersection {
    fn signed_distance(&self, p: &Point3<f64>) -> f64 {
        self.0.iter().map(|s| s.signed_distance(p)).fold(f64::NEG_INFINITY, f64::max)
    }
    fn aabb(&self) -> (Point3<f64>, Point3<f64>) {
        let (mut lo, mut hi) = infinite_aabb();
        for s in &self.0 {
            let (a, b) = s.aabb();
            lo = lo.sup(&a);
            hi = hi.inf(&b);
        }
        (lo, hi)
    }
}

impl Shape for Difference {
    fn signed_distance(&self, p: &Point3<f64>) -> f64 {
        self.0.signed_distance(p).max(-self.1.signed_distance(p))
    }
    fn aabb(&self) -> (Point3<f64>, Point3<f64>) {
        self.0.aabb()
    }
}

impl Shape for Complement {
    fn signed_distance(&self, p: &Point3<f64>) -> f64 {
        -self.0.signed_distance(p)
    }
    fn aabb(&self) -> (Point3<f64>, Point3<f64>) {
        infinite_aabb()
    }
}
