//! The fast path: feasible positions only, sorted by objective.

use std::borrow::Cow;
use std::sync::OnceLock;

use rayon::prelude::*;

use super::column_sums::FieldSums;
use super::metric_inputs::position_dims;
use crate::grid::bit_grid::{BitIter, set_bit_range};
use crate::{BitGrid, FieldGrid, GridSpec, HalfMask, Kernel, MetricInputs};

/// Weights of the placement objective `w1·P_G + w2·P_B + w3·P_U` (defaults 1, 1, 0.5;
/// docs/method.md, "The placement problem").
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

impl Candidate {
    /// The order of candidates, best first: the lower objective (by [`f64::total_cmp`]), then
    /// the lower k, j and i of the position. It is total, so a sort by it does not depend on the
    /// input order or the thread count.
    pub fn rank_cmp(&self, other: &Candidate) -> std::cmp::Ordering {
        let [i, j, k] = self.position;
        let [oi, oj, ok] = other.position;
        self.objective.total_cmp(&other.objective).then((k, j, i).cmp(&(ok, oj, oi)))
    }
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
/// Positions are voxel indices (see [`Kernel`]'s placement convention); the kernel's voxel size is
/// assumed to equal the grid's. A kernel one voxel wide in x or y has an empty half mask, so by
/// the contact rule of docs/method.md it has no feasible position.
///
/// Evaluating several kernels (poses) on the same design space? [`PreparedInputs`] shares the
/// pose-independent work between them.
///
/// # Panics
/// If the tensors of `inputs` are not all on the same [`crate::GridSpec`].
pub fn feasible_candidates(
    inputs: &MetricInputs,
    kernel: &Kernel,
    weights: &Weights,
) -> Vec<Candidate> {
    PreparedInputs::new(inputs, weights).feasible_candidates(kernel)
}

/// The pose-independent part of [`feasible_candidates`] for one design space and weights: the
/// combined proximity field's column prefix sums and the run-length dilations of `G | B` and `G'`.
/// Build it once per placement step and call [`PreparedInputs::feasible_candidates`] for every
/// pose (it is `Sync`: poses can run in parallel).
///
/// The work itself is a [`PreparedFields`], which owns it: a caller that evaluates many stones on
/// a design space that does not change between them keeps one and builds each step's
/// `PreparedInputs` on it ([`PreparedInputs::with_fields`]).
pub struct PreparedInputs<'a> {
    inputs: MetricInputs<'a>,
    spec: GridSpec,
    fields: Cow<'a, PreparedFields>,
    /// The objective's fields with some non-finite value, summed directly, with their weights.
    direct: Vec<(f64, FieldSums<'a>)>,
}

/// The pose-independent work of [`PreparedInputs`], owned, so that it can be kept for as long as
/// the design space it was made from does not change: the prefix sums of the objective's finite
/// fields combined, which fields are summed directly, and the run-length dilations of `G | B`
/// and `G'` (each level computed on first use).
#[derive(Clone)]
pub struct PreparedFields {
    spec: GridSpec,
    weights: Weights,
    /// Column prefix sums of `Σ w·field` over the finite fields of the objective.
    prefix: Option<FieldSums<'static>>,
    /// Those finite fields, with their weights.
    finite: Vec<(f64, Term)>,
    /// The fields with some non-finite value (not +∞ everywhere), with their weights.
    direct: Vec<(f64, Term)>,
    /// The weighted fields that are +∞ everywhere.
    constant: f64,
    /// Run-length dilations of `G | B`, computed on first use.
    blk: Dilations,
    /// Run-length dilations of `G'`.
    touch: Dilations,
}

/// One distance field of the objective.
#[derive(Clone, Copy, Debug)]
enum Term {
    Ground,
    Boundary,
    Guide,
}

impl Term {
    fn field<'a>(self, inputs: &MetricInputs<'a>) -> &'a FieldGrid {
        match self {
            Term::Ground => inputs.dist_ground,
            Term::Boundary => inputs.dist_boundary,
            // Fields have a guide term only when prepared from inputs with a guide field, and
            // are used only with inputs equal to those.
            Term::Guide => inputs.dist_guide.expect("a guide term without a guide field"),
        }
    }
}

impl std::fmt::Debug for PreparedFields {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PreparedFields")
            .field("spec", &self.spec)
            .field("weights", &self.weights)
            .finish_non_exhaustive()
    }
}

impl PreparedFields {
    /// Does the pose-independent work of [`PreparedInputs::new`] for `inputs` and `weights`.
    ///
    /// # Panics
    /// If the tensors of `inputs` are not all on the same [`crate::GridSpec`].
    pub fn new(inputs: &MetricInputs<'_>, weights: &Weights) -> PreparedFields {
        let spec = inputs.checked_spec();
        let levels = (usize::BITS - spec.dims[2].leading_zeros()) as usize;
        let mut terms = vec![(weights.ground, Term::Ground), (weights.boundary, Term::Boundary)];
        if inputs.dist_guide.is_some() {
            terms.push((weights.guide, Term::Guide));
        }
        let mut finite = Vec::new();
        let mut direct = Vec::new();
        let mut constant = 0.0;
        for (w, term) in terms {
            if w == 0.0 {
                continue;
            }
            let v = term.field(inputs).values();
            // Branch-free within blocks, so the scans vectorise.
            let all =
                |p: fn(f32) -> bool| v.chunks(4096).all(|c| c.iter().fold(true, |a, &x| a & p(x)));
            if all(f32::is_finite) {
                finite.push((w, term));
            } else if all(|x| x == f32::INFINITY) {
                constant += w * f64::INFINITY;
            } else {
                direct.push((w, term));
            }
        }
        let fields: Vec<(f64, &FieldGrid)> =
            finite.iter().map(|&(w, term)| (w, term.field(inputs))).collect();
        PreparedFields {
            spec,
            weights: *weights,
            prefix: FieldSums::combined(&fields),
            finite,
            direct,
            constant,
            blk: Dilations::new(levels),
            touch: Dilations::new(levels),
        }
    }

    /// Brings these fields up to date with `inputs` after G grew: the inputs must differ from
    /// those the fields were prepared from only in G, G' and G's distance field D_G, only in the
    /// columns `i` × `j` (grid indices), and D_G only by decreasing, as adding voxels to G does
    /// ([`crate::update_distance_field`]'s window gives such columns). Only those columns are
    /// recomputed, value for value as [`PreparedFields::new`] computes them, so the fields are
    /// then the ones `new` would prepare from `inputs`. Returns `false`, changing nothing, where
    /// that cannot hold: `inputs` on another grid, or a D_G that was not finite everywhere (its
    /// term was summed directly or constant, and may have become finite).
    pub fn refresh(
        &mut self,
        inputs: &MetricInputs<'_>,
        i: std::ops::Range<usize>,
        j: std::ops::Range<usize>,
    ) -> bool {
        if inputs.checked_spec() != self.spec
            || self.direct.iter().any(|(_, t)| matches!(t, Term::Ground))
            || (self.weights.ground != 0.0
                && !self.finite.iter().any(|(_, t)| matches!(t, Term::Ground)))
        {
            return false;
        }
        let [nx, ny, _] = self.spec.dims;
        let (i, j) = (i.start..i.end.min(nx), j.start..j.end.min(ny));
        let cols = || i.clone().flat_map(|i| j.clone().map(move |j| i * ny + j));
        let fields: Vec<(f64, &FieldGrid)> =
            self.finite.iter().map(|&(w, term)| (w, term.field(inputs))).collect();
        if let Some(prefix) = self.prefix.as_mut() {
            prefix.recompute_columns(&fields, cols());
        }
        self.blk.recompute_columns(&[inputs.ground, inputs.boundary], cols);
        self.touch.recompute_columns(&[inputs.ground_dilated], cols);
        true
    }

    /// Whether these fields were prepared for inputs on `spec` with `weights`.
    pub fn matches(&self, spec: &GridSpec, weights: &Weights) -> bool {
        self.spec == *spec && self.weights == *weights
    }
}

impl<'a> PreparedInputs<'a> {
    /// Prepares `inputs` for many [`PreparedInputs::feasible_candidates`] calls.
    ///
    /// # Panics
    /// If the tensors of `inputs` are not all on the same [`crate::GridSpec`].
    pub fn new(inputs: &MetricInputs<'a>, weights: &Weights) -> Self {
        PreparedInputs::assemble(inputs, Cow::Owned(PreparedFields::new(inputs, weights)))
    }

    /// [`PreparedInputs::new`] on work done before: `fields` must have been prepared
    /// ([`PreparedFields::new`]) from inputs equal to `inputs`, with the weights of the search
    /// (the candidates are then the same as [`PreparedInputs::new`]'s, bit for bit).
    ///
    /// # Panics
    /// If the tensors of `inputs` are not all on the same [`crate::GridSpec`], or `fields` were
    /// prepared on another grid.
    pub fn with_fields(inputs: &MetricInputs<'a>, fields: &'a PreparedFields) -> Self {
        assert_eq!(inputs.checked_spec(), fields.spec, "fields prepared on another grid");
        PreparedInputs::assemble(inputs, Cow::Borrowed(fields))
    }

    fn assemble(inputs: &MetricInputs<'a>, fields: Cow<'a, PreparedFields>) -> Self {
        let direct = fields
            .direct
            .iter()
            .map(|&(w, term)| (w, FieldSums::Direct(term.field(inputs))))
            .collect();
        PreparedInputs { inputs: *inputs, spec: fields.spec, fields, direct }
    }

    /// The objective at position column `pcol` offset by each run's column, height k.
    #[inline]
    fn objective(&self, runs: &[RunPlan], pcol: usize, k: usize) -> f64 {
        let mut total = 0.0;
        if let Some(p) = &self.fields.prefix {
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
        total + self.fields.constant
    }

    /// [`feasible_candidates`] for one kernel (pose) on the prepared design space.
    pub fn feasible_candidates(&self, kernel: &Kernel) -> Vec<Candidate> {
        let pdims = position_dims(self.spec.dims, kernel);
        if pdims.contains(&0) {
            return Vec::new();
        }
        let mut out = self.fast(kernel);
        out.sort_unstable_by(Candidate::rank_cmp);
        out
    }

    fn fast(&self, kernel: &Kernel) -> Vec<Candidate> {
        let [nx, ny, _] = self.spec.dims;
        let ncols = nx * ny;
        let wpc = self.inputs.ground.words_per_column();
        let [px, py, pz] = position_dims(self.spec.dims, kernel);
        let [kx, ky, _] = kernel.dims();
        let runs: Vec<RunPlan> = kernel
            .runs()
            .iter()
            .map(|r| {
                let (a, b) = (r.a as usize, r.b as usize);
                let len = (r.z1 - r.z0) as usize;
                let level = (usize::BITS - 1 - len.leading_zeros()) as usize;
                let side = |m: HalfMask, n: usize| if m.keeps(a, b, kx, ky) { n } else { 4 };
                RunPlan {
                    dcol: a * ny + b,
                    z0: r.z0 as usize,
                    z1: r.z1 as usize,
                    level,
                    z0b: r.z0 as usize + len - (1 << level),
                    lr: side(HalfMask::Left, 0).min(side(HalfMask::Right, 1)),
                    fb: side(HalfMask::Front, 2).min(side(HalfMask::Back, 3)),
                }
            })
            .collect();
        // The collision sweep below narrows to the columns still open and ends once a row is
        // blocked everywhere; the longest runs block the most positions, so they go first (the
        // OR does not depend on the order).
        let mut by_length: Vec<&RunPlan> = runs.iter().collect();
        by_length.sort_by_key(|r| std::cmp::Reverse(r.z1 - r.z0));
        let max_level = runs.iter().map(|r| r.level).max().unwrap_or(0);
        let (inputs, fields) = (&self.inputs, &*self.fields);
        let blocking = [inputs.ground, inputs.boundary];
        let blk: Vec<&[u64]> = (0..=max_level).map(|m| fields.blk.level(&blocking, m)).collect();
        let touching = [inputs.ground_dilated];
        let touch: Vec<&[u64]> =
            (0..=max_level).map(|m| fields.touch.level(&touching, m)).collect();
        let mut valid = vec![0u64; wpc];
        set_bit_range(&mut valid, 0, pz);
        let n = wpc * py;

        let per_plane: Vec<Vec<Candidate>> = (0..px)
            .into_par_iter()
            .map(|i| {
                let mut found = Vec::new();
                let row = i * ny;
                // Collisions with G | B for a whole row of position columns (all j) at once,
                // word-planar ([word][j]): blocked k = OR over runs of R_L(col) >> z0.
                // Every so often the sweep narrows to the columns j that still have an
                // unblocked position (the others stay blocked whatever is ORed in), and ends
                // when none has.
                let mut free = vec![0u64; n];
                let mut open = (0, py);
                for (m, r) in by_length.iter().enumerate() {
                    let (src, base) = (blk[r.level], r.dcol + row);
                    or_shifted(src, base, ncols, wpc, (py, open), (r.z0, r.z0b), &mut free, None);
                    if m % BLOCKED_CHECK == BLOCKED_CHECK - 1 {
                        match open_columns(&free, &valid, py, open) {
                            Some(narrowed) => open = narrowed,
                            None => return found,
                        }
                    }
                }
                let Some(open) = open_columns(&free, &valid, py, open) else {
                    return found;
                };
                for (w, plane) in free.chunks_exact_mut(py).enumerate() {
                    for f in plane {
                        *f = valid[w] & !*f;
                    }
                }
                // Contacts with G' for the four half masks, same layout.
                let mut hit: [Vec<u64>; 4] = std::array::from_fn(|_| vec![0u64; n]);
                for r in &runs {
                    let (src, base) = (touch[r.level], r.dcol + row);
                    let (d1, d2): (&mut [u64], Option<&mut [u64]>) = match (r.lr, r.fb) {
                        (4, 4) => continue,
                        (4, t) => (&mut hit[t], None),
                        (s, 4) => (&mut hit[s], None),
                        (s, t) => {
                            let (x, y) = hit.split_at_mut(t);
                            (&mut x[s], Some(&mut y[0]))
                        }
                    };
                    or_shifted(src, base, ncols, wpc, (py, open), (r.z0, r.z0b), d1, d2);
                }
                for j in open.0..open.1 {
                    for w in 0..wpc {
                        let at = w * py + j;
                        let word = free[at] & hit[0][at] & hit[1][at] & hit[2][at] & hit[3][at];
                        for b in BitIter(word) {
                            let k = w * 64 + b;
                            found.push(Candidate {
                                position: [i, j, k],
                                objective: self.objective(&runs, row + j, k),
                            });
                        }
                    }
                }
                found
            })
            .collect();
        per_plane.into_iter().flatten().collect()
    }
}

/// How many kernel runs the collision sweep of a row ORs in between two narrowings to the
/// columns still open (a narrowing costs about as much as one run).
const BLOCKED_CHECK: usize = 8;

/// The smallest range of columns within `open` (`[j0, j1)`) outside which every valid position
/// is blocked in the word-planar bits `blocked` (`[word][j]`, `py` columns), or `None` when every
/// valid position is.
fn open_columns(
    blocked: &[u64],
    valid: &[u64],
    py: usize,
    (j0, j1): (usize, usize),
) -> Option<(usize, usize)> {
    let is_open = |j: usize| valid.iter().enumerate().any(|(w, &v)| blocked[w * py + j] & v != v);
    let first = (j0..j1).find(|&j| is_open(j))?;
    let last = (first..j1).rev().find(|&j| is_open(j)).unwrap_or(first);
    Some((first, last + 1))
}

/// One kernel run, prepared for the column sweeps.
#[derive(Clone, Copy)]
struct RunPlan {
    /// Column offset `a·ny + b`.
    dcol: usize,
    z0: usize,
    z1: usize,
    /// Dilation level m = ⌊log2 L⌋ for the run length L.
    level: usize,
    /// Second shift `z0 + L − 2^m`.
    z0b: usize,
    /// Contact slot along x: 0 Left, 1 Right, 4 neither.
    lr: usize,
    /// Contact slot along y: 2 Front, 3 Back, 4 neither.
    fb: usize,
}

/// For the columns `j` in `[j0, j1)` of a row of `py` columns starting at column `base` of a
/// word-planar array (`src[w·stride + col]` is word w of column col), `dst[w·py + j] |= word w of
/// ((column(base + j) >> s1) | (column(base + j) >> s2))`, and the same into `dst2` if given. The
/// shifts are the same for the whole row, so the loops vectorise.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn or_shifted(
    src: &[u64],
    base: usize,
    stride: usize,
    wpc: usize,
    (py, (j0, j1)): (usize, (usize, usize)),
    (s1, s2): (usize, usize),
    dst: &mut [u64],
    mut dst2: Option<&mut [u64]>,
) {
    let (w1, b1) = (s1 / 64, (s1 % 64) as u32);
    let (w2, b2) = (s2 / 64, (s2 % 64) as u32);
    let row = (py, (j0, j1));
    if w1 != w2 {
        or_shifted(src, base, stride, wpc, row, (s1, s1), dst, dst2.as_deref_mut());
        or_shifted(src, base, stride, wpc, row, (s2, s2), dst, dst2);
        return;
    }
    let (base, width) = (base + j0, j1 - j0);
    let ws = w1;
    // (h << (64 − b)) without the undefined shift by 64 when b = 0.
    let f =
        |l: u64, h: u64| (l >> b1) | ((h << (63 - b1)) << 1) | (l >> b2) | ((h << (63 - b2)) << 1);
    let g = |l: u64| (l >> b1) | (l >> b2);
    for w in 0..wpc.saturating_sub(ws) {
        let lo = &src[(w + ws) * stride + base..][..width];
        let d = &mut dst[w * py + j0..w * py + j1];
        if w + ws + 1 < wpc {
            let hi = &src[(w + ws + 1) * stride + base..][..width];
            for ((d, &l), &h) in d.iter_mut().zip(lo).zip(hi) {
                *d |= f(l, h);
            }
            if let Some(d2) = dst2.as_deref_mut() {
                let d2 = &mut d2[w * py + j0..w * py + j1];
                for ((d, &l), &h) in d2.iter_mut().zip(lo).zip(hi) {
                    *d |= f(l, h);
                }
            }
        } else {
            for (d, &l) in d.iter_mut().zip(lo) {
                *d |= g(l);
            }
            if let Some(d2) = dst2.as_deref_mut() {
                let d2 = &mut d2[w * py + j0..w * py + j1];
                for (d, &l) in d2.iter_mut().zip(lo) {
                    *d |= g(l);
                }
            }
        }
    }
}

/// Run-length dilations `R_{2^m}(c) = OR_{t < 2^m} (c >> t)` of every column (c = the OR of
/// `bits`), level m stored word-planar (`[word][col]`) and computed on first use from level m − 1,
/// so memory follows the tallest kernel run actually seen. Deterministic whichever thread fills a
/// level first. A level is computed serially: a rayon join inside `get_or_init` could let the
/// waiting thread steal another pose's task and re-enter the same `OnceLock`.
#[derive(Clone)]
struct Dilations {
    levels: Vec<OnceLock<Vec<u64>>>,
}

impl Dilations {
    fn new(levels: usize) -> Self {
        Dilations { levels: (0..levels).map(|_| OnceLock::new()).collect() }
    }

    /// Level m, `[word][col]`, of the dilations of `bits` (always the same grids for one
    /// `Dilations`).
    fn level(&self, bits: &[&BitGrid], m: usize) -> &[u64] {
        self.levels[m].get_or_init(|| {
            let [nx, ny, _] = bits[0].spec().dims;
            let ncols = nx * ny;
            let wpc = bits[0].words_per_column();
            let mut out = vec![0u64; ncols * wpc];
            let prev = (m > 0).then(|| self.level(bits, m - 1));
            for col in 0..ncols {
                dilate_column(bits, prev, m, col, &mut out);
            }
            out
        })
    }

    /// Recomputes the columns `cols` of every level computed so far from `bits` as they are
    /// now (lowest level first, as each level is made from the one below).
    fn recompute_columns<I: Iterator<Item = usize>>(
        &mut self,
        bits: &[&BitGrid],
        cols: impl Fn() -> I,
    ) {
        for m in 0..self.levels.len() {
            let (below, rest) = self.levels.split_at_mut(m);
            let Some(out) = rest[0].get_mut() else { break };
            let prev = below.last().and_then(|l| l.get()).map(Vec::as_slice);
            for col in cols() {
                dilate_column(bits, prev, m, col, out);
            }
        }
    }
}

/// Column `col` of dilation level `m` into `out` (`[word][col]`): the OR of `bits` at level 0,
/// else from level `m − 1`, `prev`.
fn dilate_column(bits: &[&BitGrid], prev: Option<&[u64]>, m: usize, col: usize, out: &mut [u64]) {
    let [nx, ny, _] = bits[0].spec().dims;
    let ncols = nx * ny;
    let wpc = bits[0].words_per_column();
    match prev {
        None => {
            for w in 0..wpc {
                out[w * ncols + col] = bits.iter().fold(0, |acc, b| acc | b.words()[col * wpc + w]);
            }
        }
        Some(prev) => {
            let shift = 1usize << (m - 1);
            let (ws, bs) = (shift / 64, (shift % 64) as u32);
            let get = |word: usize| if word < wpc { prev[word * ncols + col] } else { 0 };
            for w in 0..wpc {
                let (lo, hi) = (get(w + ws), get(w + ws + 1));
                out[w * ncols + col] = get(w) | (lo >> bs) | ((hi << (63 - bs)) << 1);
            }
        }
    }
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
        let terms = objective_terms(s, w);
        let mut worst = 0.0f64;
        for (a, b) in fp.iter().zip(&sp) {
            assert_eq!(a.0, b.0);
            let tol = sum_tolerance(kernel, &terms, a.0);
            assert!(close(a.1, b.1, tol), "{} vs {} (tolerance {tol})", a.1, b.1);
            worst = worst.max(tol);
        }
        // Same order up to rounding: two sorted lists of values, each within `worst` of the
        // other's, agree rank by rank within `worst`; fast is sorted by its key.
        for (a, b) in fast.iter().zip(&slow) {
            assert!(close(a.objective, b.objective, worst));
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
    fn prepared_inputs_are_reusable() {
        let mut rng = Rng(5);
        let s = random_space([10, 9, 70], &mut rng, true, true);
        let w = Weights { ground: 1.0, boundary: 0.5, guide: 0.5 };
        let prepared = PreparedInputs::new(&s.inputs(), &w);
        for n in 0..6 {
            let kernel = random_kernel([1 + n % 3, 2 + n % 2, 1 + n], &mut rng);
            assert_eq!(
                prepared.feasible_candidates(&kernel),
                feasible_candidates(&s.inputs(), &kernel, &w)
            );
            check(&s, &kernel, &w);
        }
    }

    #[test]
    fn kept_fields_give_the_candidates_of_fresh_ones() {
        let mut rng = Rng(11);
        for (terrain, guide, empty_boundary) in
            [(true, true, false), (false, false, false), (true, false, true), (false, true, true)]
        {
            let mut s = random_space([9, 8, 90], &mut rng, terrain, guide);
            if empty_boundary {
                // +∞ everywhere: the boundary term is the objective's constant.
                s.boundary = BitGrid::new(*s.ground.spec());
                s.db = crate::distance_field(&s.boundary);
            }
            let w = Weights { ground: 1.0, boundary: 0.7, guide: 0.5 };
            let fields = PreparedFields::new(&s.inputs(), &w);
            assert!(fields.matches(s.ground.spec(), &w));
            assert!(!fields.matches(s.ground.spec(), &Weights { guide: 0.4, ..w }));
            // One set of fields serves many searches, each filling dilation levels in turn.
            for n in 0..6 {
                let kernel = random_kernel([1 + n % 3, 2 + n % 2, 1 + 9 * n], &mut rng);
                let kept = PreparedInputs::with_fields(&s.inputs(), &fields);
                let got = kept.feasible_candidates(&kernel);
                let fresh = feasible_candidates(&s.inputs(), &kernel, &w);
                let bits = |c: &[Candidate]| {
                    c.iter().map(|c| (c.position, c.objective.to_bits())).collect::<Vec<_>>()
                };
                assert_eq!(bits(&got), bits(&fresh));
                check(&s, &kernel, &w);
            }
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(24))]
        /// Fields refreshed in the window of each addition to G are the fields prepared afresh,
        /// number for number, and give the same candidates.
        #[test]
        fn refreshed_fields_are_fresh_ones(
            dims in (3usize..12, 3usize..12, 20usize..140),
            terrain in any::<bool>(),
            guide in any::<bool>(),
            blobs in proptest::collection::vec((0usize..12, 0usize..12, 0usize..140, 1usize..5), 1..4),
            seed in any::<u64>(),
        ) {
            let mut rng = Rng(seed);
            let mut s = random_space([dims.0, dims.1, dims.2], &mut rng, terrain, guide);
            let w = Weights { ground: 1.0, boundary: 0.8, guide: 0.5 };
            let mut fields = PreparedFields::new(&s.inputs(), &w);
            // Some levels computed before the additions, so that they are refreshed too.
            let kernel = random_kernel([2, 2, 1 + dims.2 / 3], &mut rng);
            let _ = PreparedInputs::with_fields(&s.inputs(), &fields).feasible_candidates(&kernel);
            for (bi, bj, bk, size) in blobs {
                let mut added = BitGrid::new(*s.ground.spec());
                let (bi, bj, bk) = (bi % dims.0, bj % dims.1, bk % dims.2);
                for i in bi..(bi + size).min(dims.0) {
                    for j in bj..(bj + size).min(dims.1) {
                        for k in bk..(bk + 2 * size).min(dims.2) {
                            added.set([i, j, k], true);
                        }
                    }
                }
                s.ground.or_assign(&added);
                s.dilated = crate::dilate_vertical(&s.ground);
                let window = crate::update_distance_field(&mut s.dg, &added);
                let (start, end) = window.expect("a blob is never empty");
                let finite = s.dg.values().iter().all(|v| v.is_finite());
                let refreshed = fields.refresh(&s.inputs(), start[0]..end[0], start[1]..end[1]);
                let fresh = PreparedFields::new(&s.inputs(), &w);
                if !refreshed {
                    // Only a D_G that was not finite everywhere is refused.
                    prop_assert!(!fields.finite.iter().any(|(_, t)| matches!(t, Term::Ground)));
                    fields = fresh;
                    continue;
                }
                prop_assert!(finite);
                let prefix = |f: &PreparedFields| match &f.prefix {
                    Some(FieldSums::Prefix(p, _)) => p.iter().map(|x| x.to_bits()).collect(),
                    _ => Vec::new(),
                };
                prop_assert_eq!(prefix(&fields), prefix(&fresh));
                for k in 0..4 {
                    let kernel = random_kernel([1 + k % 3, 2, 1 + k * dims.2 / 5], &mut rng);
                    let kept = PreparedInputs::with_fields(&s.inputs(), &fields);
                    let new = PreparedInputs::with_fields(&s.inputs(), &fresh);
                    prop_assert_eq!(kept.feasible_candidates(&kernel), new.feasible_candidates(&kernel));
                }
                for (a, b) in fields.blk.levels.iter().zip(&fresh.blk.levels)
                    .chain(fields.touch.levels.iter().zip(&fresh.touch.levels))
                {
                    if let (Some(a), Some(b)) = (a.get(), b.get()) {
                        prop_assert_eq!(a, b);
                    }
                }
            }
        }
    }

    #[test]
    #[should_panic(expected = "another grid")]
    fn fields_of_another_grid_are_refused() {
        let mut rng = Rng(3);
        let a = random_space([5, 5, 20], &mut rng, true, false);
        let b = random_space([5, 6, 20], &mut rng, true, false);
        let w = Weights { ground: 1.0, boundary: 1.0, guide: 0.5 };
        let fields = PreparedFields::new(&a.inputs(), &w);
        let _ = PreparedInputs::with_fields(&b.inputs(), &fields);
    }

    #[test]
    fn tall_kernels_on_multiword_columns() {
        // Runs starting at z0 ≥ 64 exercise word offsets in the shifts.
        let mut total = 0;
        for seed in 0..8u64 {
            let mut rng = Rng(seed + 100);
            let mut s = random_space([6, 5, 230], &mut rng, true, seed % 2 == 1);
            // Boundary: the top layer only, so that the tall kernels fit somewhere.
            s.boundary = BitGrid::new(*s.ground.spec());
            for i in 0..6 {
                for j in 0..5 {
                    s.boundary.set([i, j, 229], true);
                }
            }
            s.db = crate::distance_field(&s.boundary);
            let mut b = BitGrid::new(
                crate::GridSpec::new(
                    nalgebra::Point3::origin(),
                    0.01,
                    [2, 2, 100 + 15 * seed as usize],
                )
                .unwrap(),
            );
            let kz = b.spec().dims[2];
            for k in 0..kz {
                for (a, c) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
                    // Solid bottom and top, a sparse middle: many runs, some beyond 64 and 128.
                    if k < 3 || k + 3 >= kz || rng.unit() < 0.3 {
                        b.set([a, c, k], true);
                    }
                }
            }
            let kernel = Kernel::from_bit_grid(b).unwrap();
            assert!(kernel.runs().iter().any(|r| r.z0 >= 64));
            let w = Weights { ground: 1.0, boundary: 1.0, guide: 0.5 };
            total += check(&s, &kernel, &w);
        }
        assert!(total > 0);
    }

    #[test]
    fn a_solid_space_with_one_pocket_has_one_candidate() {
        // Every voxel is ground but a pocket the shape of the kernel (a 3 x 3 x 4 box: 9 runs,
        // more than the sweep ORs in before it first tests for a row blocked everywhere), so the
        // sweep gives up on every row but the pocket's, and the kernel fits there alone.
        let mut rng = Rng(3);
        let mut s = random_space([8, 7, 20], &mut rng, true, false);
        let at = [2, 3, 5];
        for i in 0..8 {
            for j in 0..7 {
                for k in 0..20 {
                    let pocket = (at[0]..at[0] + 3).contains(&i)
                        && (at[1]..at[1] + 3).contains(&j)
                        && (at[2]..at[2] + 4).contains(&k);
                    s.ground.set([i, j, k], !pocket);
                }
            }
        }
        // The boundary: the top layer (inside the solid, so it changes nothing but P_B).
        s.boundary = BitGrid::new(*s.ground.spec());
        for i in 0..8 {
            for j in 0..7 {
                s.boundary.set([i, j, 19], true);
            }
        }
        s.dilated = crate::dilate_vertical(&s.ground);
        s.dg = crate::distance_field(&s.ground);
        s.db = crate::distance_field(&s.boundary);
        let mut b = BitGrid::new(
            crate::GridSpec::new(nalgebra::Point3::origin(), 0.01, [3, 3, 4]).unwrap(),
        );
        for i in 0..3 {
            for j in 0..3 {
                for k in 0..4 {
                    b.set([i, j, k], true);
                }
            }
        }
        let kernel = Kernel::from_bit_grid(b).unwrap();
        assert!(kernel.runs().len() > BLOCKED_CHECK);
        let w = Weights { ground: 1.0, boundary: 1.0, guide: 0.0 };
        assert_eq!(check(&s, &kernel, &w), 1);
        let found = feasible_candidates(&s.inputs(), &kernel, &w);
        assert_eq!(found[0].position, at);
    }

    #[test]
    fn finds_candidates_on_terrain() {
        let mut total = 0;
        for seed in 1..20 {
            let mut rng = Rng(seed);
            let s = random_space([12, 10, 40], &mut rng, true, seed % 2 == 0);
            let kernel = random_kernel([3, 3, 4], &mut rng);
            let w = Weights { ground: 1.0, boundary: 1.0, guide: 0.5 };
            total += check(&s, &kernel, &w);
        }
        assert!(total > 50, "the test cases must exercise feasible positions: {total}");
    }

    #[test]
    fn tall_grids_and_zero_weights() {
        // Many words per column (5, 10 and 66).
        for (n, nz) in [(4, 300), (4, 600), (2, 4200)] {
            let mut rng = Rng(nz as u64);
            let s = random_space([n, n, nz], &mut rng, true, false);
            let kernel = random_kernel([2, 2, 3], &mut rng);
            let w = Weights { ground: 1.0, boundary: 0.0, guide: 0.5 };
            check(&s, &kernel, &w);
        }
        // Empty boundary with weight 0 contributes nothing; with weight 1 everything is ∞.
        let mut rng = Rng(11);
        let mut s = random_space([8, 8, 20], &mut rng, true, false);
        s.boundary = BitGrid::new(*s.ground.spec());
        s.db = crate::distance_field(&s.boundary);
        let kernel = random_kernel([2, 2, 2], &mut rng);
        let w0 = Weights { ground: 1.0, boundary: 0.0, guide: 0.0 };
        let c0 = feasible_candidates(&s.inputs(), &kernel, &w0);
        assert!(!c0.is_empty() && c0.iter().all(|c| c.objective.is_finite()));
        let w1 = Weights { ground: 1.0, boundary: 1.0, guide: 0.0 };
        let c1 = feasible_candidates(&s.inputs(), &kernel, &w1);
        assert_eq!(c1.len(), c0.len());
        assert!(c1.iter().all(|c| c.objective == f64::INFINITY));
    }
}
