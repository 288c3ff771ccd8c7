//! Voxel grids, rasterization, exact distance fields and the all-positions placement metrics of
//! cairn (docs/method.md, "Tensors of the design space" and "Metrics for every position at once").
//!
//! All geometry is `f64` in metres; a grid is described by a [`GridSpec`] (origin, voxel size τ,
//! dims) and voxel `(i, j, k)` has linear index `(i·ny + j)·nz + k` (z-columns contiguous).
//!
//! * [`BitGrid`] holds the occupancy tensors G, B, U (bit-packed per column), [`FieldGrid`] the
//!   distance fields D_X ([`distance_field`]).
//! * [`rasterize_trimesh`] fills closed meshes, [`rasterize_solid`] and [`rasterize_surface`] fill
//!   simple [`Shape`]s (boxes, half-spaces, extrusions, solids of revolution, shells).
//! * [`Kernel`] is a posed stone on its own grid (tensor S); [`HalfMask`] splits it for contacts.
//! * [`metric_maps`] computes the dense, exact O_G, O_B, P_G, P_B, P_U and contact maps for every
//!   position; [`feasible_candidates`] is the fast path returning only the feasible positions,
//!   sorted by objective ([`PreparedInputs`] shares its pose-independent work between the poses
//!   of one step); [`metrics_at`] evaluates one placement directly.
//!
//! Every result is bit-identical for any rayon thread count.
//!
//! ```
//! use cairn_voxel::*;
//! use nalgebra::{Isometry3, Point3};
//!
//! // A 0.4 m × 0.4 m × 0.4 m design space at τ = 0.02 m: ground below z = 0.1 m, boundary
//! // outside the region 0.02 m ≤ x, y ≤ 0.38 m (the outer ring of voxels).
//! let spec = GridSpec::new(Point3::origin(), 0.02, [20, 20, 20]).unwrap();
//! let mut ground = BitGrid::new(spec);
//! rasterize_solid(&mut ground, &BoxShape { min: Point3::new(-1.0, -1.0, -1.0),
//!                                          max: Point3::new(1.0, 1.0, 0.1) });
//! let mut boundary = BitGrid::new(spec);
//! let region = BoxShape { min: Point3::new(0.02, 0.02, -1.0), max: Point3::new(0.38, 0.38, 1.0) };
//! rasterize_solid(&mut boundary, &Complement(Box::new(region)));
//! let dilated = dilate_vertical(&ground);
//! let (dg, db) = (distance_field(&ground), distance_field(&boundary));
//! let inputs = MetricInputs { ground: &ground, boundary: &boundary, ground_dilated: &dilated,
//!                             dist_ground: &dg, dist_boundary: &db, dist_guide: None };
//!
//! // A 0.1 m cube stone.
//! let (lo, hi) = (Point3::new(0.0, 0.0, 0.0), Point3::new(0.1, 0.1, 0.1));
//! let v: Vec<Point3<f64>> = (0..8).map(|n| Point3::new(
//!     if n & 1 == 0 { lo.x } else { hi.x },
//!     if n & 2 == 0 { lo.y } else { hi.y },
//!     if n & 4 == 0 { lo.z } else { hi.z })).collect();
//! let t = [[0, 2, 1], [1, 2, 3], [4, 5, 6], [5, 7, 6], [0, 1, 4], [1, 5, 4],
//!          [2, 6, 3], [3, 6, 7], [0, 4, 2], [2, 4, 6], [1, 3, 5], [3, 7, 5]];
//! let kernel = Kernel::from_trimesh(&v, &t, &Isometry3::identity(), 0.02).unwrap();
//! assert_eq!(kernel.n_voxels(), 125);
//!
//! let weights = Weights { ground: 1.0, boundary: 1.0, guide: 0.5 };
//! let best = &feasible_candidates(&inputs, &kernel, &weights)[0];
//! // The stone rests on the ground (z = 0.1 m, voxel 5) in a corner of the boundary.
//! assert_eq!(best.position, [1, 1, 5]);
//! let m = metrics_at(&inputs, &kernel, best.position).unwrap();
//! assert_eq!((m.o_g, m.o_b), (0, 0));
//! assert!((m.p_g + m.p_b - best.objective).abs() < 1e-9);
//! ```
#![warn(missing_docs)]

mod dilate;
mod distance;
mod error;
mod grid;
mod kernel;
mod metrics;
mod rasterize;
mod shapes;

pub use dilate::dilate_vertical::dilate_vertical;
pub use distance::distance_field::{distance_field, update_distance_field};
pub use error::VoxelError;
pub use grid::bit_grid::BitGrid;
pub use grid::field_grid::FieldGrid;
pub use grid::grid_spec::{GridSpec, MAX_VOXELS};
pub use kernel::half_mask::HalfMask;
pub use kernel::posed::Kernel;
pub use metrics::feasible_candidates::{
    Candidate, PreparedFields, PreparedInputs, Weights, feasible_candidates,
};
pub use metrics::metric_inputs::MetricInputs;
pub use metrics::metric_maps::{MetricMaps, metric_maps};
pub use metrics::metrics_at::{PointMetrics, metrics_at};
pub use rasterize::rasterize_shape::{rasterize_solid, rasterize_surface};
pub use rasterize::rasterize_trimesh::{RASTER_TOLERANCE_VOXELS, rasterize_trimesh};
pub use shapes::{
    BoxShape, Complement, ConeShell, Difference, ExtrudedProfile, HalfSpace, Intersection,
    RevolvedProfile, Shape, SphereShell, Union,
};

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::brute_force::{Rng, random_kernel, random_space};
    use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};

    /// Everything a planning step computes, as bits.
    fn pipeline() -> Vec<u64> {
        let mut rng = Rng(42);
        let s = random_space([23, 17, 90], &mut rng, true, true);
        let mut out = Vec::new();
        let d = distance_field(&s.ground);
        out.extend(d.values().iter().map(|v| u64::from(v.to_bits())));
        out.extend(dilate_vertical(&s.ground).iter_ones().map(|v| v[2] as u64));
        let mut g = BitGrid::new(*s.ground.spec());
        let shell = SphereShell {
            center: Point3::new(-0.2, 0.25, 0.3),
            inner_radius: 0.05,
            outer_radius: 0.1,
        };
        rasterize_solid(&mut g, &shell);
        rasterize_surface(
            &mut g,
            &HalfSpace { point: Point3::new(0.0, 0.0, 0.5), normal: Vector3::new(0.1, 0.2, 1.0) },
        );
        out.extend(g.iter_ones().map(|v| (v[0] * 1000 + v[1] * 100 + v[2]) as u64));
        let kernel = random_kernel([4, 3, 5], &mut rng);
        let m = metric_maps(&s.inputs(), &kernel);
        out.extend(
            m.p_g.iter().chain(&m.p_b).chain(m.p_u.as_deref().unwrap_or(&[])).map(|v| v.to_bits()),
        );
        out.extend(
            m.o_g.iter().chain(&m.o_b).chain(m.contact.iter().flatten()).map(|&v| u64::from(v)),
        );
        let w = Weights { ground: 1.0, boundary: 1.0, guide: 0.5 };
        for c in feasible_candidates(&s.inputs(), &kernel, &w) {
            out.extend(c.position.map(|x| x as u64));
            out.push(c.objective.to_bits());
        }
        // Poses in parallel on one shared PreparedInputs, as the planner does.
        let kernels: Vec<Kernel> =
            (0..6).map(|n| random_kernel([2 + n % 3, 3, 2 + 20 * n], &mut rng)).collect();
        let prepared = PreparedInputs::new(&s.inputs(), &w);
        use rayon::prelude::*;
        let per_pose: Vec<Vec<Candidate>> =
            kernels.par_iter().map(|k| prepared.feasible_candidates(k)).collect();
        for (k, c) in kernels.iter().zip(&per_pose) {
            assert_eq!(c, &feasible_candidates(&s.inputs(), k, &w));
            out.extend(c.iter().map(|c| c.objective.to_bits()));
        }
        let (v, t) = crate::rasterize::rasterize_trimesh::tests::icosphere(0.05, 2);
        let pose = Isometry3::from_parts(
            Point3::new(-0.2, 0.3, 0.2).coords.into(),
            UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3),
        );
        let mut h = BitGrid::new(*s.ground.spec());
        rasterize_trimesh(&mut h, &v, &t, &pose).unwrap();
        out.extend(h.iter_ones().map(|v| (v[0] * 1000 + v[1] * 100 + v[2]) as u64));
        out
    }

    #[test]
    fn determinism_bit_identical_for_any_thread_count() {
        let run = |n: usize| {
            rayon::ThreadPoolBuilder::new().num_threads(n).build().unwrap().install(pipeline)
        };
        let one = run(1);
        assert!(one.len() > 10_000);
        assert_eq!(one, run(2));
        assert_eq!(one, run(3));
    }
}
