//! Column prefix sums shared by the metric evaluators.

use rayon::prelude::*;

use crate::{BitGrid, FieldGrid};

/// Per-column prefix counts of a bit grid: entry `col·(nz+1) + k` is the number of set voxels
/// below k in column `col = i·ny + j`.
pub(crate) fn prefix_counts(bits: &BitGrid) -> Vec<u32> {
    let [nx, ny, nz] = bits.spec().dims;
    let mut out = vec![0u32; nx * ny * (nz + 1)];
    out.par_chunks_mut(nz + 1).enumerate().for_each(|(col, p)| {
        let words = bits.column(col / ny, col % ny);
        let mut acc = 0u32;
        p[0] = 0;
        for k in 0..nz {
            acc += ((words[k / 64] >> (k % 64)) & 1) as u32;
            p[k + 1] = acc;
        }
    });
    out
}

/// Sums of a scalar field over column runs.
#[derive(Clone)]
pub(crate) enum FieldSums<'a> {
    /// All values finite: column prefix sums in f64, layout as [`prefix_counts`].
    Prefix(Vec<f64>, usize),
    /// Some value is not finite: sum the values directly.
    Direct(&'a FieldGrid),
}

impl<'a> FieldSums<'a> {
    /// Prefix sums of `Σ wᵢ·fieldᵢ` if every field is finite everywhere, else `None`.
    pub(crate) fn combined(terms: &[(f64, &FieldGrid)]) -> Option<FieldSums<'static>> {
        let (_, first) = terms.first()?;
        let [nx, ny, nz] = first.spec().dims;
        if !terms.iter().all(|(_, f)| f.values().iter().all(|v| v.is_finite())) {
            return None;
        }
        let mut out = vec![0f64; nx * ny * (nz + 1)];
        out.par_chunks_mut(nz + 1).enumerate().for_each(|(col, p)| column_prefix(terms, col, p));
        Some(FieldSums::Prefix(out, nz))
    }

    /// Recomputes the prefix sums of [`FieldSums::combined`] for the columns `cols` (indices
    /// `i·ny + j`) from `terms` as they are now, value for value as `combined` computes them.
    /// Does nothing to a [`FieldSums::Direct`].
    pub(crate) fn recompute_columns(
        &mut self,
        terms: &[(f64, &FieldGrid)],
        cols: impl Iterator<Item = usize>,
    ) {
        if let FieldSums::Prefix(out, nz) = self {
            for col in cols {
                column_prefix(terms, col, &mut out[col * (*nz + 1)..(col + 1) * (*nz + 1)]);
            }
        }
    }

    /// Sums for one field.
    pub(crate) fn new(field: &'a FieldGrid) -> FieldSums<'a> {
        Self::combined(&[(1.0, field)]).unwrap_or(FieldSums::Direct(field))
    }

    /// Sum over `[k + z0, k + z1)` of column `col`.
    #[inline]
    pub(crate) fn run_sum(&self, col: usize, k: usize, z0: usize, z1: usize) -> f64 {
        match self {
            FieldSums::Prefix(p, nz) => {
                let base = col * (nz + 1) + k;
                p[base + z1] - p[base + z0]
            }
            FieldSums::Direct(f) => {
                let nz = f.spec().dims[2];
                f.values()[col * nz + k + z0..col * nz + k + z1].iter().map(|&v| f64::from(v)).sum()
            }
        }
    }

    /// `acc[k] += Σ over [k + z0, k + z1)` of column `col`, for every k of `acc`.
    #[inline]
    pub(crate) fn add_runs(&self, col: usize, z0: usize, z1: usize, acc: &mut [f64]) {
        match self {
            FieldSums::Prefix(p, nz) => {
                let base = col * (nz + 1);
                let hi = &p[base + z1..base + z1 + acc.len()];
                let lo = &p[base + z0..base + z0 + acc.len()];
                for ((a, h), l) in acc.iter_mut().zip(hi).zip(lo) {
                    *a += h - l;
                }
            }
            FieldSums::Direct(_) => {
                for (k, a) in acc.iter_mut().enumerate() {
                    *a += self.run_sum(col, k, z0, z1);
                }
            }
        }
    }
}

/// Column `col`'s prefix sums of `Σ wᵢ·fieldᵢ` into `p` (`nz + 1` entries).
fn column_prefix(terms: &[(f64, &FieldGrid)], col: usize, p: &mut [f64]) {
    let nz = p.len() - 1;
    let mut acc = 0f64;
    p[0] = 0.0;
    for k in 0..nz {
        let mut v = 0f64;
        for (w, f) in terms {
            v += w * f64::from(f.values()[col * nz + k]);
        }
        acc += v;
        p[k + 1] = acc;
    }
}

/// `acc[k] += p[base + k + z1] − p[base + k + z0]` for integer prefix counts.
#[inline]
pub(crate) fn add_count_runs(p: &[u32], base: usize, z0: usize, z1: usize, acc: &mut [u32]) {
    let hi = &p[base + z1..base + z1 + acc.len()];
    let lo = &p[base + z0..base + z0 + acc.len()];
    for ((a, h), l) in acc.iter_mut().zip(hi).zip(lo) {
        *a += h - l;
    }
}
