//! Test-only direct implementations of docs/method.md's definitions, and random design spaces.

use nalgebra::Point3;

use crate::{
    BitGrid, Candidate, FieldGrid, GridSpec, HalfMask, Kernel, MetricMaps, Weights,
    dilate_vertical, distance_field,
};

/// Owned design-space tensors.
pub(crate) struct Space {
    pub(crate) ground: BitGrid,
    pub(crate) boundary: BitGrid,
    pub(crate) dilated: BitGrid,
    pub(crate) dg: FieldGrid,
    pub(crate) db: FieldGrid,
    pub(crate) du: Option<FieldGrid>,
}

impl Space {
    pub(crate) fn inputs(&self) -> crate::MetricInputs<'_> {
        crate::MetricInputs {
            ground: &self.ground,
            boundary: &self.boundary,
            ground_dilated: &self.dilated,
            dist_ground: &self.dg,
            dist_boundary: &self.db,
            dist_guide: self.du.as_ref(),
        }
    }
}

/// Deterministic xorshift generator.
pub(crate) struct Rng(pub(crate) u64);

impl Rng {
    pub(crate) fn next(&mut self) -> u64 {
        let mut x = self.0 | 1;
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        self.0 = x;
        x
    }
    pub(crate) fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
    pub(crate) fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

/// A random design space: `terrain` picks a height-field ground (else random voxels), sparse
/// random boundary voxels, and an optional random guide.
pub(crate) fn random_space(dims: [usize; 3], rng: &mut Rng, terrain: bool, guide: bool) -> Space {
    let spec = GridSpec::new(Point3::new(-0.3, 0.2, 0.0), 0.01, dims).unwrap();
    let mut ground = BitGrid::new(spec);
    let mut boundary = BitGrid::new(spec);
    let mut u = BitGrid::new(spec);
    let density = rng.unit() * 0.3;
    for i in 0..dims[0] {
        for j in 0..dims[1] {
            // Gentle terrain: a base height and ±1 voxel of roughness.
            let h = dims[2] / 4 + rng.below(2);
            for k in 0..dims[2] {
                let g = if terrain { k < h } else { rng.unit() < density };
                ground.set([i, j, k], g);
                if rng.unit() < 0.03 {
                    boundary.set([i, j, k], true);
                }
                if guide && rng.unit() < 0.05 {
                    u.set([i, j, k], true);
                }
            }
        }
    }
    let dilated = dilate_vertical(&ground);
    let (dg, db) = (distance_field(&ground), distance_field(&boundary));
    let du = guide.then(|| distance_field(&u));
    Space { ground, boundary, dilated, dg, db, du }
}

/// A random non-empty kernel of the given dims: a random blob, sometimes with holes.
pub(crate) fn random_kernel(dims: [usize; 3], rng: &mut Rng) -> Kernel {
    let spec = GridSpec::new(Point3::new(0.01, -0.02, 0.03), 0.01, dims).unwrap();
    let mut b = BitGrid::new(spec);
    let p = 0.3 + 0.7 * rng.unit();
    for i in 0..dims[0] {
        for j in 0..dims[1] {
            for k in 0..dims[2] {
                if rng.unit() < p {
                    b.set([i, j, k], true);
                }
            }
        }
    }
    if b.is_empty() {
        b.set([rng.below(dims[0]), rng.below(dims[1]), rng.below(dims[2])], true);
    }
    Kernel::from_bit_grid(b).unwrap()
}

/// docs/method.md's maps by a direct loop over positions and kernel voxels.
pub(crate) fn brute_maps(s: &Space, kernel: &Kernel) -> MetricMaps {
    let [nx, ny, nz] = s.ground.spec().dims;
    let kd = kernel.dims();
    let dims = [
        (nx + 1).saturating_sub(kd[0]),
        (ny + 1).saturating_sub(kd[1]),
        (nz + 1).saturating_sub(kd[2]),
    ];
    let mut m = MetricMaps {
        dims,
        o_g: vec![],
        o_b: vec![],
        p_g: vec![],
        p_b: vec![],
        p_u: s.du.as_ref().map(|_| vec![]),
        contact: Default::default(),
    };
    let ones: Vec<[usize; 3]> = (0..kd[0])
        .flat_map(|a| (0..kd[1]).flat_map(move |b| (0..kd[2]).map(move |c| [a, b, c])))
        .filter(|u| kernel.get(*u))
        .collect();
    for i in 0..dims[0] {
        for j in 0..dims[1] {
            for k in 0..dims[2] {
                let (mut og, mut ob, mut pg, mut pb, mut pu) = (0, 0, 0.0, 0.0, 0.0);
                let mut c = [0u32; 4];
                for u in &ones {
                    let v = [i + u[0], j + u[1], k + u[2]];
                    og += u32::from(s.ground.get(v));
                    ob += u32::from(s.boundary.get(v));
                    pg += f64::from(s.dg.get(v));
                    pb += f64::from(s.db.get(v));
                    if let Some(du) = &s.du {
                        pu += f64::from(du.get(v));
                    }
                    for (n, mask) in HalfMask::ALL.iter().enumerate() {
                        let half = match mask {
                            HalfMask::Left => (u[0] as f64 + 0.5) < kd[0] as f64 / 2.0,
                            HalfMask::Right => (u[0] as f64 + 0.5) > kd[0] as f64 / 2.0,
                            HalfMask::Front => (u[1] as f64 + 0.5) < kd[1] as f64 / 2.0,
                            HalfMask::Back => (u[1] as f64 + 0.5) > kd[1] as f64 / 2.0,
                        };
                        if half && s.dilated.get(v) {
                            c[n] += 1;
                        }
                    }
                }
                m.o_g.push(og);
                m.o_b.push(ob);
                m.p_g.push(pg);
                m.p_b.push(pb);
                if let Some(p) = &mut m.p_u {
                    p.push(pu);
                }
                for (mc, c) in m.contact.iter_mut().zip(c) {
                    mc.push(c);
                }
            }
        }
    }
    m
}

/// The feasible set by filtering [`brute_maps`], sorted as the fast path promises.
pub(crate) fn brute_candidates(s: &Space, kernel: &Kernel, w: &Weights) -> Vec<Candidate> {
    let m = brute_maps(s, kernel);
    let [_, py, pz] = m.dims;
    let mut out = Vec::new();
    for n in 0..m.o_g.len() {
        if m.o_g[n] == 0 && m.o_b[n] == 0 && m.contact.iter().all(|c| c[n] >= 1) {
            let mut objective = w.ground * m.p_g[n] + w.boundary * m.p_b[n];
            if let Some(u) = &m.p_u {
                objective += w.guide * u[n];
            }
            out.push(Candidate { position: [n / (py * pz), (n / pz) % py, n % pz], objective });
        }
    }
    // The ordering rule is the specification, shared; the metrics above are computed here
    // independently of the fast path.
    out.sort_by(Candidate::rank_cmp);
    out
}

/// `a` and `b` agree within `tol`; non-finite values must be equal.
pub(crate) fn close(a: f64, b: f64, tol: f64) -> bool {
    a == b || (a - b).abs() <= tol
}

/// Bound on the `f64` rounding difference between the fast path and [`brute_maps`] for the
/// weighted kernel sum `Σ_terms w·Σ_kernel field` at `position` (the objective, or one P map with
/// a single term of weight 1), derived from how both sides sum; u = 2⁻⁵³:
/// * brute force adds the `n_k` kernel values of each field (finite, non-negative) and then the
///   weighted sums: error ≤ `(n_k + 3)·u·Σ|w|·S`, with S the exact kernel sum of a field;
/// * the fast path takes each run's sum as the difference of two column prefix sums of
///   `Σ w·field` (each prefix off by ≤ `(nz + 3)·u·M`, M the column's mass `Σ_z Σ_terms |w|·field`
///   over its finite values), or sums a field with infinite values directly (≤ `n_k·u·S`), and
///   adds the R run sums: error ≤ `Σ_runs (2·nz + 7 + R)·u·M_run`.
///
/// `Σ|w|·S ≤ Σ_runs M_run`, so the two differ by at most `(2·nz + 2·R + n_k + 10)·u·Σ_runs M_run`;
/// twice that covers the second-order terms. A fixed relative tolerance has no such bound: with
/// a negative weight the objective can cancel to near zero while its rounding error does not.
pub(crate) fn sum_tolerance(
    kernel: &Kernel,
    terms: &[(f64, &FieldGrid)],
    position: [usize; 3],
) -> f64 {
    let Some((_, first)) = terms.first() else {
        return 0.0;
    };
    let [_, _, nz] = first.spec().dims;
    let [kx, ky, kz] = kernel.dims();
    let (mut runs, mut n_k, mut mass) = (0usize, 0usize, 0.0f64);
    for a in 0..kx {
        for b in 0..ky {
            let col_runs = (0..kz)
                .filter(|&c| kernel.get([a, b, c]) && (c == 0 || !kernel.get([a, b, c - 1])))
                .count();
            if col_runs == 0 {
                continue;
            }
            n_k += (0..kz).filter(|&c| kernel.get([a, b, c])).count();
            let (i, j) = (position[0] + a, position[1] + b);
            let col_mass: f64 = (0..nz)
                .map(|z| {
                    terms
                        .iter()
                        .map(|(w, f)| {
                            let v = f64::from(f.get([i, j, z]));
                            if v.is_finite() { w.abs() * v } else { 0.0 }
                        })
                        .sum::<f64>()
                })
                .sum();
            runs += col_runs;
            mass += col_runs as f64 * col_mass;
        }
    }
    let u = f64::EPSILON / 2.0;
    2.0 * (2 * nz + 2 * runs + n_k + 10) as f64 * u * mass
}

/// The objective's terms as the fast path sees them (the guide only when there is one).
pub(crate) fn objective_terms<'a>(s: &'a Space, w: &Weights) -> Vec<(f64, &'a FieldGrid)> {
    let mut terms = vec![(w.ground, &s.dg), (w.boundary, &s.db)];
    if let Some(u) = &s.du {
        terms.push((w.guide, u));
    }
    terms
}
