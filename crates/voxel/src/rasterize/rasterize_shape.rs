//! Rasterization of [`Shape`]s: solids (inside test at voxel centres) and surfaces.

use rayon::prelude::*;

use crate::{BitGrid, GridSpec, Shape};

/// Index range `[lo, hi]` of voxels whose centres may lie within `[a − pad, b + pad]` on one
/// axis; `None` when empty.
fn axis_range(a: f64, b: f64, pad: f64, x0: f64, tau: f64, n: usize) -> Option<(usize, usize)> {
    let lo = ((a - pad - x0) / tau - 0.5).ceil();
    let hi = ((b + pad - x0) / tau - 0.5).floor();
    let lo = if lo.is_nan() { 0.0 } else { lo.max(0.0) };
    let hi = if hi.is_nan() { n as f64 - 1.0 } else { hi.min(n as f64 - 1.0) };
    (lo <= hi).then_some((lo as usize, hi as usize))
}

/// Sets, in parallel over x-slices, every voxel in the shape's (padded) AABB for which `test`
/// holds.
fn rasterize_with(
    grid: &mut BitGrid,
    shape: &dyn Shape,
    pad: f64,
    test: &(dyn Fn(&GridSpec, [usize; 3]) -> bool + Sync),
) {
    let spec = *grid.spec();
    let (lo, hi) = shape.aabb();
    let t = spec.voxel_size;
    let o = spec.origin;
    let [nx, ny, nz] = spec.dims;
    let (Some(ri), Some(rj), Some(rk)) = (
        axis_range(lo.x, hi.x, pad, o.x, t, nx),
        axis_range(lo.y, hi.y, pad, o.y, t, ny),
        axis_range(lo.z, hi.z, pad, o.z, t, nz),
    ) else {
        return;
    };
    let wpc = grid.words_per_column();
    grid.words_mut()
        .par_chunks_mut(ny * wpc)
        .enumerate()
        .filter(|(i, _)| (ri.0..=ri.1).contains(i))
        .for_each(|(i, slice)| {
            for j in rj.0..=rj.1 {
                let col = &mut slice[j * wpc..(j + 1) * wpc];
                for k in rk.0..=rk.1 {
                    if test(&spec, [i, j, k]) {
                        col[k / 64] |= 1u64 << (k % 64);
                    }
                }
            }
        });
}

/// Sets (OR) every voxel whose centre `c` has `shape.signed_distance(c) ≤ 0`.
pub fn rasterize_solid(grid: &mut BitGrid, shape: &dyn Shape) {
    rasterize_with(grid, shape, 0.0, &|spec, idx| shape.signed_distance(&spec.center(idx)) <= 0.0);
}

/// Sets (OR) every voxel the shape's surface passes through: the voxel's 8 corners do not all
/// lie on the same side (`sdf ≤ 0` inside, `> 0` outside). The surface layer is docs/method.md's
/// guiding tensor U.
///
/// For speed, voxels with `|sdf(centre)| > τ·√3/2` are skipped first; this never drops a voxel
/// with a sign change as long as the signed distance is exact or conservative (the [`Shape`]
/// contract). A surface lying exactly on voxel faces marks the voxels on its outer side (whose
/// corners touch it with `sdf = 0`, counted inside); a surface on the grid's outer faces, or
/// a solid feature thinner than a voxel that misses every corner, marks nothing.
pub fn rasterize_surface(grid: &mut BitGrid, shape: &dyn Shape) {
    let reach = grid.spec().voxel_size * 3f64.sqrt() / 2.0;
    rasterize_with(grid, shape, reach, &|spec, idx| {
        let c = spec.center(idx);
        if shape.signed_distance(&c).abs() > reach {
            return false;
        }
        let h = spec.voxel_size / 2.0;
        let (mut inside, mut outside) = (false, false);
        for n in 0..8 {
            let corner = nalgebra::Point3::new(
                c.x + if n & 1 == 0 { -h } else { h },
                c.y + if n & 2 == 0 { -h } else { h },
                c.z + if n & 4 == 0 { -h } else { h },
            );
            if shape.signed_distance(&corner) <= 0.0 {
                inside = true;
            } else {
                outside = true;
            }
            if inside && outside {
                return true;
            }
        }
        false
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shapes::*;
    use nalgebra::{Point2, Point3, Unit, Vector3};

    fn grid(n: usize, tau: f64, o: f64) -> BitGrid {
        BitGrid::new(GridSpec::new(Point3::new(o, o, o), tau, [n, n, n]).unwrap())
    }

    #[test]
    fn solid_box_and_halfspace() {
        let mut g = grid(10, 0.1, 0.0);
        rasterize_solid(
            &mut g,
            &BoxShape { min: Point3::new(0.1, 0.2, 0.3), max: Point3::new(0.5, 0.5, 0.5) },
        );
        // centres 0.05 + 0.1 n: x ∈ {1..4}, y ∈ {2..4}, z ∈ {3, 4}
        assert_eq!(g.count_ones(), 4 * 3 * 2);
        assert!(g.get([1, 2, 3]) && g.get([4, 4, 4]) && !g.get([5, 4, 4]));
        let mut h = grid(10, 0.1, 0.0);
        rasterize_solid(
            &mut h,
            &HalfSpace { point: Point3::new(0.0, 0.0, 0.32), normal: Vector3::new(0.0, 0.0, 2.0) },
        );
        assert_eq!(h.count_ones(), 100 * 3);
        let mut s = grid(10, 0.1, 0.0);
        rasterize_solid(
            &mut s,
            &HalfSpace { point: Point3::new(0.5, 0.5, 0.5), normal: Vector3::new(1.0, 1.0, 1.0) },
        );
        let expect = (0..1000).filter(|n| n / 100 + (n / 10) % 10 + n % 10 <= 13).count();
        assert_eq!(s.count_ones(), expect);
    }

    #[test]
    fn sphere_shell_volume_and_surface() {
        let shell = SphereShell {
            center: Point3::new(0.0, 0.0, 0.0),
            inner_radius: 0.5,
            outer_radius: 0.9,
        };
        let n = 80;
        let tau = 2.0 / n as f64;
        let mut g = grid(n, tau, -1.0);
        rasterize_solid(&mut g, &shell);
        let exact = 4.0 / 3.0 * std::f64::consts::PI * (0.9f64.powi(3) - 0.5f64.powi(3));
        let vol = g.count_ones() as f64 * tau.powi(3);
        assert!((vol - exact).abs() / exact < 0.01, "{vol} vs {exact}");
        let mut s = grid(n, tau, -1.0);
        rasterize_surface(&mut s, &shell);
        // Every surface voxel is within half a diagonal of one of the two spheres, and the layer
        // separates: along the x axis the ray through the centre row meets surface voxels.
        let spec = *s.spec();
        for v in s.iter_ones() {
            let r = (spec.center(v) - shell.center).norm();
            let d = (r - 0.9).abs().min((r - 0.5).abs());
            assert!(d <= tau * 3f64.sqrt() / 2.0 + 1e-12);
        }
        let area = 4.0 * std::f64::consts::PI * (0.81 + 0.25);
        let layer = s.count_ones() as f64 * tau * tau;
        assert!(layer > area && layer < 3.0 * area, "{layer} vs {area}");
        // 6-connected separation: no face-neighbour pair straddles the surface without a
        // surface voxel.
        for i in 0..n - 1 {
            for j in 0..n {
                for k in 0..n {
                    let a = g.get([i, j, k]);
                    let b = g.get([i + 1, j, k]);
                    if a != b {
                        assert!(s.get([i, j, k]) || s.get([i + 1, j, k]));
                    }
                }
            }
        }
    }

    #[test]
    fn profiles() {
        // A unit-square profile extruded over y ∈ [0, 0.5] is a box.
        let sq = vec![
            Point2::new(0.0, 0.0),
            Point2::new(0.6, 0.0),
            Point2::new(0.6, 0.4),
            Point2::new(0.0, 0.4),
        ];
        let ex = ExtrudedProfile::new(sq.clone(), 0.0, 0.5);
        let bx = BoxShape { min: Point3::new(0.0, 0.0, 0.0), max: Point3::new(0.6, 0.5, 0.4) };
        for p in
            [Point3::new(0.3, 0.2, 0.1), Point3::new(1.0, 0.7, -0.3), Point3::new(0.7, 0.25, 0.2)]
        {
            assert!((ex.signed_distance(&p) - bx.signed_distance(&p)).abs() < 1e-12);
        }
        // Revolving a rectangle [0.5, 0.9] × [0, 0.3] gives an annular cylinder.
        let rev = RevolvedProfile {
            polygon: vec![
                Point2::new(0.5, 0.0),
                Point2::new(0.9, 0.0),
                Point2::new(0.9, 0.3),
                Point2::new(0.5, 0.3),
            ],
            axis: Point2::new(0.0, 0.0),
        };
        let n = 60;
        let tau = 2.0 / n as f64;
        let mut g = grid(n, tau, -1.0);
        rasterize_solid(&mut g, &rev);
        let exact = std::f64::consts::PI * (0.81 - 0.25) * 0.3;
        let vol = g.count_ones() as f64 * tau.powi(3);
        assert!((vol - exact).abs() / exact < 0.03, "{vol} vs {exact}");
        assert!((rev.signed_distance(&Point3::new(0.0, 0.7, 0.1)) + 0.1).abs() < 1e-12);
    }

    #[test]
    fn cone_and_csg() {
        let cone = ConeShell {
            apex: Point3::new(0.0, 0.0, 1.0),
            axis: Unit::new_normalize(Vector3::new(0.0, 0.0, -1.0)),
            half_angle: std::f64::consts::FRAC_PI_4,
            inner_offset: 0.0,
            outer_offset: 0.2,
        };
        // On the axis below the apex: inside the cone, s = −h·sin α.
        let p = Point3::new(0.0, 0.0, 0.5);
        assert!((cone.signed_distance(&p) - 0.5 * std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-12);
        // A point 0.1 outside the cone surface is inside the shell.
        let q = Point3::new(0.5 + 0.1 * std::f64::consts::SQRT_2, 0.0, 0.5);
        assert!((cone.signed_distance(&q) + 0.1).abs() < 1e-12);
        // Above the apex: distance from the apex.
        let r = Point3::new(0.0, 0.0, 1.5);
        // s = 0.5 from the apex; the shell's outer offset is 0.2.
        assert!((cone.signed_distance(&r) - 0.3).abs() < 1e-12);
        let b = |lo: f64, hi: f64| -> Box<dyn Shape> {
            Box::new(BoxShape { min: Point3::new(lo, lo, lo), max: Point3::new(hi, hi, hi) })
        };
        let mut g = grid(10, 0.1, 0.0);
        rasterize_solid(&mut g, &Difference(b(0.0, 1.0), b(0.2, 0.8)));
        assert_eq!(g.count_ones(), 1000 - 216);
        let mut u = grid(10, 0.1, 0.0);
        rasterize_solid(&mut u, &Union(vec![b(0.0, 0.3), b(0.7, 1.0)]));
        assert_eq!(u.count_ones(), 27 * 2);
        let mut x = grid(10, 0.1, 0.0);
        rasterize_solid(&mut x, &Intersection(vec![b(0.0, 0.5), b(0.3, 1.0)]));
        assert_eq!(x.count_ones(), 8);
        let mut c = grid(10, 0.1, 0.0);
        rasterize_solid(&mut c, &Complement(b(0.1, 0.9)));
        assert_eq!(c.count_ones(), 1000 - 512);
    }
}
