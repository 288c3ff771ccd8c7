//! Dense, exact metric maps for every position.

use rayon::prelude::*;

use super::column_sums::{FieldSums, add_count_runs, prefix_counts};
use super::metric_inputs::position_dims;
use crate::{HalfMask, Kernel, MetricInputs};

/// The docs/method.md metrics of one kernel at every position `v` where it fits inside the grid.
///
/// Position `v = (i, j, k)` (the grid voxel under kernel voxel `[0, 0, 0]`) has index
/// `(i·py + j)·pz + k` with `dims = [px, py, pz]`, `p = n − kernel + 1` per axis (0 on an axis where
/// the kernel does not fit; every vector is then empty). Positions where the kernel would leave
/// the grid are infeasible and are not listed.
#[derive(Clone, Debug, PartialEq)]
pub struct MetricMaps {
    /// Number of positions along x, y, z.
    pub dims: [usize; 3],
    /// O_G = (G ⋆ S): stone voxels that would sit in the ground (voxels).
    pub o_g: Vec<u32>,
    /// O_B = (B ⋆ S): stone voxels that would sit outside the boundary (voxels).
    pub o_b: Vec<u32>,
    /// P_G = (D_G ⋆ S): proximity to the ground, metres (sum over stone voxels).
    pub p_g: Vec<f64>,
    /// P_B = (D_B ⋆ S): proximity to the boundary, metres.
    pub p_b: Vec<f64>,
    /// P_U = (D_U ⋆ S): proximity to the guiding surface, metres; `None` without a guide.
    pub p_u: Option<Vec<f64>>,
    /// C_M = (G' ⋆ (S ⊙ M)) for M in [`HalfMask::ALL`] order (Left, Right, Front, Back), voxels.
    pub contact: [Vec<u32>; 4],
}

/// Dense exact metric maps of `kernel` over the design space `inputs` (see [`MetricMaps`]).
///
/// Column prefix sums along z; each kernel column contributes one prefix difference per z-run,
/// vectorised along k; parallel over x-planes of positions. The kernel's voxel size is assumed to
/// equal the grid's. Sums run in a fixed order, so results do not depend on the thread count.
///
/// # Panics
/// If the tensors of `inputs` are not all on the same [`crate::GridSpec`].
pub fn metric_maps(inputs: &MetricInputs, kernel: &Kernel) -> MetricMaps {
    let spec = inputs.checked_spec();
    let [_, ny, nz] = spec.dims;
    let dims = position_dims(spec.dims, kernel);
    let [px, py, pz] = dims;
    let n = px * py * pz;
    let guide = inputs.dist_guide.is_some();
    if n == 0 {
        return MetricMaps {
            dims,
            o_g: vec![],
            o_b: vec![],
            p_g: vec![],
            p_b: vec![],
            p_u: guide.then(Vec::new),
            contact: Default::default(),
        };
    }
    let pg_counts = prefix_counts(inputs.ground);
    let pb_counts = prefix_counts(inputs.boundary);
    let pd_counts = prefix_counts(inputs.ground_dilated);
    let sg = FieldSums::new(inputs.dist_ground);
    let sb = FieldSums::new(inputs.dist_boundary);
    let su = inputs.dist_guide.map(FieldSums::new);
    let [kx, ky, _] = kernel.dims();
    let runs = kernel.runs();
    let masks: Vec<[bool; 4]> = runs
        .iter()
        .map(|r| HalfMask::ALL.map(|m| m.keeps(r.a as usize, r.b as usize, kx, ky)))
        .collect();

    let planes: Vec<Plane> = (0..px)
        .into_par_iter()
        .map(|i| {
            let m = py * pz;
            let mut p = Plane {
                o_g: vec![0; m],
                o_b: vec![0; m],
                p_g: vec![0.0; m],
                p_b: vec![0.0; m],
                p_u: vec![0.0; if guide { m } else { 0 }],
                contact: std::array::from_fn(|_| vec![0; m]),
            };
            for j in 0..py {
                let out = j * pz..(j + 1) * pz;
                for (r, mask) in runs.iter().zip(&masks) {
                    let col = (i + r.a as usize) * ny + j + r.b as usize;
                    let (z0, z1) = (r.z0 as usize, r.z1 as usize);
                    let base = col * (nz + 1);
                    add_count_runs(&pg_counts, base, z0, z1, &mut p.o_g[out.clone()]);
                    add_count_runs(&pb_counts, base, z0, z1, &mut p.o_b[out.clone()]);
                    sg.add_runs(col, z0, z1, &mut p.p_g[out.clone()]);
                    sb.add_runs(col, z0, z1, &mut p.p_b[out.clone()]);
                    if let Some(su) = &su {
                        su.add_runs(col, z0, z1, &mut p.p_u[out.clone()]);
                    }
                    for (c, &keep) in p.contact.iter_mut().zip(mask) {
                        if keep {
                            add_count_runs(&pd_counts, base, z0, z1, &mut c[out.clone()]);
                        }
                    }
                }
            }
            p
        })
        .collect();

    let mut maps = MetricMaps {
        dims,
        o_g: Vec::with_capacity(n),
        o_b: Vec::with_capacity(n),
        p_g: Vec::with_capacity(n),
        p_b: Vec::with_capacity(n),
        p_u: guide.then(|| Vec::with_capacity(n)),
        contact: std::array::from_fn(|_| Vec::with_capacity(n)),
    };
    for p in planes {
        maps.o_g.extend(p.o_g);
        maps.o_b.extend(p.o_b);
        maps.p_g.extend(p.p_g);
        maps.p_b.extend(p.p_b);
        if let Some(u) = &mut maps.p_u {
            u.extend(p.p_u);
        }
        for (c, pc) in maps.contact.iter_mut().zip(p.contact) {
            c.extend(pc);
        }
    }
    maps
}

/// One x-plane of positions.
struct Plane {
    o_g: Vec<u32>,
    o_b: Vec<u32>,
    p_g: Vec<f64>,
    p_b: Vec<f64>,
    p_u: Vec<f64>,
    contact: [Vec<u32>; 4],
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::brute_force::*;
    use crate::{BitGrid, FieldGrid, metrics_at};
    use proptest::prelude::*;

    fn check(s: &Space, kernel: &Kernel) {
        let fast = metric_maps(&s.inputs(), kernel);
        let slow = brute_maps(s, kernel);
        assert_eq!(fast.dims, slow.dims);
        assert_eq!(fast.o_g, slow.o_g);
        assert_eq!(fast.o_b, slow.o_b);
        assert_eq!(fast.contact, slow.contact);
        let [_, py, pz] = fast.dims;
        let pos = |n: usize| [n / (py * pz), (n / pz) % py, n % pz];
        let tol = |f: &FieldGrid, n: usize| sum_tolerance(kernel, &[(1.0, f)], pos(n));
        for (n, (a, b)) in fast.p_g.iter().zip(&slow.p_g).enumerate() {
            assert!(close(*a, *b, tol(&s.dg, n)), "p_g {a} vs {b}");
        }
        for (n, (a, b)) in fast.p_b.iter().zip(&slow.p_b).enumerate() {
            assert!(close(*a, *b, tol(&s.db, n)), "p_b {a} vs {b}");
        }
        assert_eq!(fast.p_u.is_some(), slow.p_u.is_some());
        if let (Some(f), Some(b), Some(du)) = (&fast.p_u, &slow.p_u, &s.du) {
            for (n, (a, b)) in f.iter().zip(b).enumerate() {
                assert!(close(*a, *b, tol(du, n)), "p_u {a} vs {b}");
            }
        }
        assert_eq!(fast.p_g.len(), fast.dims.iter().product::<usize>());
        // metrics_at agrees with the dense maps at a few positions.
        for n in (0..fast.o_g.len()).step_by(7) {
            let m = metrics_at(&s.inputs(), kernel, pos(n)).unwrap();
            assert_eq!((m.o_g, m.o_b), (slow.o_g[n], slow.o_b[n]));
            assert_eq!(m.contact, std::array::from_fn(|c| slow.contact[c][n]));
            assert!(close(m.p_g, slow.p_g[n], tol(&s.dg, n)));
            assert!(close(m.p_b, slow.p_b[n], tol(&s.db, n)));
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(48))]
        #[test]
        fn dense_maps_equal_brute_force(
            dims in (1usize..9, 1usize..8, 1usize..75),
            kfrac in (0.0f64..1.0, 0.0f64..1.0, 0.0f64..0.6),
            terrain in any::<bool>(),
            guide in any::<bool>(),
            seed in any::<u64>(),
        ) {
            let mut rng = Rng(seed);
            let dims = [dims.0, dims.1, dims.2];
            let s = random_space(dims, &mut rng, terrain, guide);
            let kf = [kfrac.0, kfrac.1, kfrac.2];
            let kd = [0, 1, 2].map(|a| 1 + ((dims[a] as f64) * kf[a]) as usize % dims[a]);
            let kernel = random_kernel(kd, &mut rng);
            check(&s, &kernel);
        }
    }

    #[test]
    fn kernel_as_large_as_the_grid_and_larger() {
        let mut rng = Rng(7);
        let s = random_space([4, 3, 70], &mut rng, true, true);
        check(&s, &random_kernel([4, 3, 70], &mut rng));
        check(&s, &random_kernel([4, 3, 1], &mut rng));
        let big = random_kernel([5, 3, 2], &mut rng);
        let m = metric_maps(&s.inputs(), &big);
        assert_eq!(m.dims, [0, 1, 69]);
        assert!(m.o_g.is_empty() && m.p_u.as_ref().is_some_and(|u| u.is_empty()));
        assert!(metrics_at(&s.inputs(), &big, [0, 0, 0]).is_none());
    }

    #[test]
    fn infinite_fields() {
        // Empty boundary: D_B = ∞ everywhere, P_B = ∞.
        let mut rng = Rng(3);
        let mut s = random_space([5, 4, 10], &mut rng, true, false);
        s.boundary = BitGrid::new(*s.ground.spec());
        s.db = crate::distance_field(&s.boundary);
        let k = random_kernel([2, 2, 2], &mut rng);
        let m = metric_maps(&s.inputs(), &k);
        assert!(m.p_b.iter().all(|p| *p == f64::INFINITY));
        check(&s, &k);
    }
}
