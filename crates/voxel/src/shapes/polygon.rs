//! Signed distance to a closed simple 2D polygon.

use nalgebra::Point2;

/// Exact signed distance from `p` to the closed polygon `poly` (negative inside, even-odd rule).
/// A polygon with fewer than 3 vertices has no interior: the distance to its points is returned.
pub(crate) fn polygon_sdf(poly: &[Point2<f64>], p: Point2<f64>) -> f64 {
    let n = poly.len();
    if n == 0 {
        return f64::INFINITY;
    }
    let mut d2 = (p - poly[0]).norm_squared();
    let mut inside = false;
    let mut j = n - 1;
    for i in 0..n {
        let (a, b) = (poly[j], poly[i]);
        let e = b - a;
        let w = p - a;
        let len2 = e.norm_squared();
        let t = if len2 > 0.0 { (w.dot(&e) / len2).clamp(0.0, 1.0) } else { 0.0 };
        d2 = d2.min((w - e * t).norm_squared());
        if (a.y > p.y) != (b.y > p.y) {
            let x = a.x + (p.y - a.y) / (b.y - a.y) * (b.x - a.x);
            if p.x < x {
                inside = !inside;
            }
        }
        j = i;
    }
    let d = d2.sqrt();
    if inside && n >= 3 { -d } else { d }
}

/// Bounding box of a polygon: (min, max).
pub(crate) fn polygon_bounds(poly: &[Point2<f64>]) -> (Point2<f64>, Point2<f64>) {
    let mut lo = Point2::new(f64::INFINITY, f64::INFINITY);
    let mut hi = Point2::new(f64::NEG_INFINITY, f64::NEG_INFINITY);
    for p in poly {
        lo = lo.inf(p);
        hi = hi.sup(p);
    }
    (lo, hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unit_square() {
        let sq = [
            Point2::new(0.0, 0.0),
            Point2::new(1.0, 0.0),
            Point2::new(1.0, 1.0),
            Point2::new(0.0, 1.0),
        ];
        assert!((polygon_sdf(&sq, Point2::new(0.5, 0.5)) + 0.5).abs() < 1e-12);
        assert!((polygon_sdf(&sq, Point2::new(2.0, 0.5)) - 1.0).abs() < 1e-12);
        assert!((polygon_sdf(&sq, Point2::new(2.0, 2.0)) - 2f64.sqrt()).abs() < 1e-12);
        assert!((polygon_sdf(&sq, Point2::new(0.25, 0.9)) + 0.1).abs() < 1e-12);
    }
}
