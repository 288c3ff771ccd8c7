//! The fast path: feasible positions only, sorted by objective.

use rayon::prelude::*;

use super::column_sums::FieldSums;
use super::metric_inputs::position_dims;
use crate::grid::bit_grid::BitIter;
use crate::{BitGrid, FieldGrid, HalfMask, Kernel, MetricInputs, metric_maps};

/// Weights of the placement objective `w1·P_G + w2·P_B + w3·P_U` (METHOD.md defaults 1, 1, 0.5).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Weights {
    /// w1, weight of the ground proximity P_G (per metre).
    pub ground: f64,
    /// w2, weight of the boundary proximity P_B (per metre).
    pub boundary: f64,
    /// w3, weight of the guide proximity P_U (per metre; ignored without a guide).
    pub guide: f64,
}

/// A feasible position and its objective.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Candidate {
    /// Grid voxel under kernel voxel `[0, 0, 0]` (see [`Kernel`]'s placement convention).
    pub position: [usize; 3],
    /// `w1·P_G + w2·P_B + w3·P_U`, metres (weighted); lower is better.
    pub objective: f64,
}

/// Every position `v` where the kernel fits inside the grid with `O_G(v) = 0`, `O_B(v) = 0` and
/// all four half-mask contacts `C_M(v) ≥ 1`, with its objective `w1·P_G + w2·P_B + w3·P_U` (the
/// P_U term only when `dist_guide` is `Some`; a term whose weight is 0 is left out, so an infinite
/// distance field with weight 0 contributes nothing). Sorted by objective ascending, then k, j, i.
///
/// Collision and contact tests run bit-parallel over whole columns (one word operation covers up
/// to 64 positions in k); proximity sums are evaluated only at surviving positions, with column
/// prefix sums of the combined field `w1·D_G + w2·D_B + w3·D_U` in f64. Results do not depend on
/// the thread count.
///
/// # Panics
/// If the tensors of `inputs` are not all on the same [`crate::GridSpec`].
pub fn feasible_candidates(
    inputs: &MetricInputs,
    kernel: &Kernel,
    weights: &Weights,
) -> Vec<Candidate> {
    let spec = inputs.checked_spec();
    let pdims = position_dims(spec.dims, kernel);
    if pdims.contains(&0) {
        return Vec::new();
    }
    let mut out = match inputs.ground.words_per_column() {
        1 => fast::<1>(inputs, kernel, weights),
        2 => fast::<2>(inputs, kernel, weights),
        3 => fast::<3>(inputs, kernel, weights),
        4 => fast::<4>(inputs, kernel, weights),
        5 | 6 => fast::<6>(inputs, kernel, weights),
        7 | 8 => fast::<8>(inputs, kernel, weights),
        _ => dense(inputs, kernel, weights),
    };
    out.sort_unstable_by(|a, b| {
        a.objective
            .total_cmp(&b.objective)
            .then(a.position[2].cmp(&b.position[2]))
            .then(a.position[1].cmp(&b.position[1]))
            .then(a.position[0].cmp(&b.position[0]))
    });
    out
}

/// The objective's terms: prefix sums of the finite fields, direct sums of fields with some
/// non-finite values, and a constant for fields that are +∞ everywhere.
struct Objective<'a> {
    prefix: Option<FieldSums<'a>>,
    direct: Vec<(f64, FieldSums<'a>)>,
    constant: f64,
}

impl<'a> Objective<'a> {
    fn new(inputs: &MetricInputs<'a>, weights: &Weights) -> Self {
        let mut terms: Vec<(f64, &'a FieldGrid)> = vec![
            (weights.ground, inputs.dist_ground),
            (weights.boundary, inputs.dist_boundary),
        ];
        if let Some(u) = inputs.dist_guide {
            terms.push((weights.guide, u));
        }
        let mut finite = Vec::new();
        let mut direct = Vec::new();
        let mut constant = 0.0;
        for (w, f) in terms {
            if w == 0.0 {
                continue;
            }
            let v = f.values();
            if v.iter().all(|x| x.is_finite()) {
                finite.push((w, f));
            } else if v.iter().all(|&x| x == f32::INFINITY) {
                constant += w * f64::INFINITY;
            } else {
                direct.push((w, FieldSums::Direct(f)));
            }
        }
        Objective {
            prefix: FieldSums::combined(&finite),
            direct,
            constant,
        }
    }

    /// Objective at position column `pcol` offset by each run's column, height k.
    #[inline]
    fn eval(&self, runs: &[RunPlan], pcol: usize, k: usize) -> f64 {
        let mut total = 0.0;
        if let Some(p) = &self.prefix {
            for r in runs {
                total += p.run_sum(pcol + r.dcol, k, r.z0, r.z1);
            }
        }
        for (w, d) in &self.direct {
            let mut s = 0.0;
            for r in runs {
                s += d.run_sum(pcol + r.dcol, k, r.z0, r.z1);
            }
            total += w * s;
        }
        total + self.constant
    }
}

/// One kernel run, prepared for the column sweeps.
#[derive(Clone, Copy)]
struct RunPlan {
    /// Column offset `a·ny + b`.
    dcol: usize,
    z0: usize,
    z1: usize,
    /// Doubling level m = ⌊log2 L⌋ of the run length L.
    level: usize,
    /// Second shift `z0 + L − 2^m`.
    z0b: usize,
    /// Membership in Left, Right, Front, Back.
    mask: [bool; 4],
}

/// `c >> s` over a W-word column.
#[inline(always)]
fn shr<const W: usize>(c: &[u64; W], s: usize) -> [u64; W] {
    let ws = s / 64;
    let bs = s % 64;
    let mut out = [0u64; W];
    for (w, o) in out.iter_mut().enumerate() {
        let lo = if w + ws < W { c[w + ws] } else { 0 };
        *o = if bs == 0 {
            lo
        } else {
            let hi = if w + ws + 1 < W { c[w + ws + 1] } else { 0 };
            (lo >> bs) | (hi << (64 - bs))
        };
    }
    out
}

/// Run-length dilations `R_{2^m}(c) = OR_{t < 2^m} (c >> t)` of every column for
/// `m = 0..levels`, stored `[m][col]`.
fn dilations<const W: usize>(bits: &[&BitGrid], levels: usize) -> Vec<[u64; W]> {
    let [nx, ny, _] = bits[0].spec().dims;
    let ncols = nx * ny;
    let mut out = vec![[0u64; W]; ncols * levels];
    let (first, rest) = out.split_at_mut(ncols);
    first.par_iter_mut().enumerate().for_each(|(col, c)| {
        for b in bits {
            for (w, x) in b.column(col / ny, col % ny).iter().enumerate() {
                c[w] |= x;
            }
        }
    });
    let mut prev: &mut [[u64; W]] = first;
    let mut rest = rest;
    for m in 1..levels {
        let (cur, next) = rest.split_at_mut(ncols);
        let shift = 1usize << (m - 1);
        cur.par_iter_mut().zip(prev.par_iter()).for_each(|(c, p)| {
            let s = shr(p, shift);
            for w in 0..W {
                c[w] = p[w] | s[w];
            }
        });
        prev = cur;
        rest = next;
    }
    out
}

fn fast<const W: usize>(
    inputs: &MetricInputs,
    kernel: &Kernel,
    weights: &Weights,
) -> Vec<Candidate> {
    let spec = *inputs.ground.spec();
    let [nx, ny, _] = spec.dims;
    let ncols = nx * ny;
    let [px, py, pz] = position_dims(spec.dims, kernel);
    let [kx, ky, _] = kernel.dims();
    let runs: Vec<RunPlan> = kernel
        .runs()
        .iter()
        .map(|r| {
            let len = (r.z1 - r.z0) as usize;
            let level = (usize::BITS - 1 - len.leading_zeros()) as usize;
            RunPlan {
                dcol: r.a as usize * ny + r.b as usize,
                z0: r.z0 as usize,
                z1: r.z1 as usize,
                level,
                z0b: r.z0 as usize + len - (1 << level),
                mask: HalfMask::ALL.map(|m| m.keeps(r.a as usize, r.b as usize, kx, ky)),
            }
        })
        .collect();
    let levels = runs.iter().map(|r| r.level + 1).max().unwrap_or(1);
    let blk = dilations::<W>(&[inputs.ground, inputs.boundary], levels);
    let touch = dilations::<W>(&[inputs.ground_dilated], levels);
    let objective = Objective::new(inputs, weights);
    let mut valid = [0u64; W];
    crate::grid::bit_grid::set_bit_range(&mut valid, 0, pz);
    let any = |x: &[u64; W]| x.iter().any(|&w| w != 0);

    let per_plane: Vec<Vec<Candidate>> = (0..px)
        .into_par_iter()
        .map(|i| {
            let mut found = Vec::new();
            for j in 0..py {
                let pcol = i * ny + j;
                // Collisions with G | B.
                let mut blocked = [0u64; W];
                let mut full = false;
                for r in &runs {
                    let c = &blk[r.level * ncols + pcol + r.dcol];
                    let (s1, s2) = (shr(c, r.z0), shr(c, r.z0b));
                    let mut rem = 0u64;
                    for w in 0..W {
                        blocked[w] |= s1[w] | s2[w];
                        rem |= valid[w] & !blocked[w];
                    }
                    if rem == 0 {
                        full = true;
                        break;
                    }
                }
                if full {
                    continue;
                }
                let mut free = [0u64; W];
                for w in 0..W {
                    free[w] = valid[w] & !blocked[w];
                }
                // Contacts with G' for the four half masks.
                let mut hit = [[0u64; W]; 4];
                for r in &runs {
                    let c = &touch[r.level * ncols + pcol + r.dcol];
                    if !any(c) {
                        continue;
                    }
                    let (s1, s2) = (shr(c, r.z0), shr(c, r.z0b));
                    for (h, &keep) in hit.iter_mut().zip(&r.mask) {
                        if keep {
                            for w in 0..W {
                                h[w] |= s1[w] | s2[w];
                            }
                        }
                    }
                }
                let mut feasible = free;
                for h in &hit {
                    for w in 0..W {
                        feasible[w] &= h[w];
                    }
                }
                for (w, &word) in feasible.iter().enumerate() {
                    for b in BitIter(word) {
                        let k = w * 64 + b;
                        found.push(Candidate {
                            position: [i, j, k],
                            objective: objective.eval(&runs, pcol, k),
                        });
                    }
                }
            }
            found
        })
        .collect();
    per_plane.into_iter().flatten().collect()
}

/// Fallback for very tall grids: filter the dense maps.
fn dense(inputs: &MetricInputs, kernel: &Kernel, weights: &Weights) -> Vec<Candidate> {
    let m = metric_maps(inputs, kernel);
    let [_, py, pz] = m.dims;
    let mut out = Vec::new();
    for n in 0..m.o_g.len() {
        if m.o_g[n] == 0 && m.o_b[n] == 0 && m.contact.iter().all(|c| c[n] >= 1) {
            let term = |w: f64, p: f64| if w == 0.0 { 0.0 } else { w * p };
            let mut objective = term(weights.ground, m.p_g[n]) + term(weights.boundary, m.p_b[n]);
            if let Some(u) = &m.p_u {
                objective += term(weights.guide, u[n]);
            }
            out.push(Candidate {
                position: [n / (py * pz), (n / pz) % py, n % pz],
                objective,
            });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::brute_force::*;
    use proptest::prelude::*;

    fn check(s: &Space, kernel: &Kernel, w: &Weights) -> usize {
        let fast = feasible_candidates(&s.inputs(), kernel, w);
        let slow = brute_candidates(s, kernel, w);
        assert_eq!(fast.len(), slow.len());
        let mut fp: Vec<_> = fast.iter().map(|c| (c.position, c.objective)).collect();
        let mut sp: Vec<_> = slow.iter().map(|c| (c.position, c.objective)).collect();
        fp.sort_by_key(|c| c.0);
        sp.sort_by_key(|c| c.0);
        for (a, b) in fp.iter().zip(&sp) {
            assert_eq!(a.0, b.0);
            assert!(close(a.1, b.1), "{} vs {}", a.1, b.1);
        }
        // Same order up to rounding: objectives agree rank by rank; fast is sorted by its key.
        for (a, b) in fast.iter().zip(&slow) {
            assert!(close(a.objective, b.objective));
        }
        for p in fast.windows(2) {
            let key = |c: &Candidate| (c.position[2], c.position[1], c.position[0]);
            assert!(
                p[0].objective < p[1].objective
                    || (p[0].objective == p[1].objective && key(&p[0]) < key(&p[1]))
            );
        }
        fast.len()
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        #[test]
        fn fast_path_equals_brute_force(
            dims in (1usize..10, 1usize..9, 1usize..140),
            kd in (1usize..5, 1usize..5, 1usize..8),
            terrain in any::<bool>(),
            guide in any::<bool>(),
            w in (0.0f64..2.0, 0.0f64..2.0, -1.0f64..1.0),
            seed in any::<u64>(),
        ) {
            let mut rng = Rng(seed);
            let s = random_space([dims.0, dims.1, dims.2], &mut rng, terrain, guide);
            let kernel = random_kernel([kd.0, kd.1, kd.2], &mut rng);
            let w = Weights { ground: w.0, boundary: w.1, guide: w.2 };
            check(&s, &kernel, &w);
        }
    }

    #[test]
    fn finds_candidates_on_terrain() {
        let mut total = 0;
        for seed in 1..20 {
            let mut rng = Rng(seed);
            let s = random_space([12, 10, 40], &mut rng, true, seed % 2 == 0);
            let kernel = random_kernel([3, 3, 4], &mut rng);
            let w = Weights {
                ground: 1.0,
                boundary: 1.0,
                guide: 0.5,
            };
            total += check(&s, &kernel, &w);
        }
        assert!(
            total > 50,
            "the test cases must exercise feasible positions: {total}"
        );
    }

    #[test]
    fn tall_grids_and_zero_weights() {
        // nz > 512 takes the dense fallback; nz = 300 a wide word count.
        for nz in [300, 600] {
            let mut rng = Rng(nz as u64);
            let s = random_space([4, 4, nz], &mut rng, true, false);
            let kernel = random_kernel([2, 2, 3], &mut rng);
            let w = Weights {
                ground: 1.0,
                boundary: 0.0,
                guide: 0.5,
            };
            check(&s, &kernel, &w);
        }
        // Empty boundary with weight 0 contributes nothing; with weight 1 everything is ∞.
        let mut rng = Rng(11);
        let mut s = random_space([8, 8, 20], &mut rng, true, false);
        s.boundary = BitGrid::new(*s.ground.spec());
        s.db = crate::distance_field(&s.boundary);
        let kernel = random_kernel([2, 2, 2], &mut rng);
        let w0 = Weights {
            ground: 1.0,
            boundary: 0.0,
            guide: 0.0,
        };
        let c0 = feasible_candidates(&s.inputs(), &kernel, &w0);
        assert!(!c0.is_empty() && c0.iter().all(|c| c.objective.is_finite()));
        let w1 = Weights {
            ground: 1.0,
            boundary: 1.0,
            guide: 0.0,
        };
        let c1 = feasible_candidates(&s.inputs(), &kernel, &w1);
        assert_eq!(c1.len(), c0.len());
        assert!(c1.iter().all(|c| c.objective == f64::INFINITY));
    }
}
