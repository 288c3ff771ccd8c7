//! Bit-packed occupancy grids.

use crate::GridSpec;

/// A bit-packed occupancy grid over a [`GridSpec`].
///
/// Storage is per `(i, j)` column: `words_per_column = ⌈nz/64⌉` `u64` words, bit `k % 64` of word
/// `k / 64` of the column is voxel `(i, j, k)`. Bits at `k ≥ nz` are always zero.
#[derive(Clone, Debug, PartialEq)]
pub struct BitGrid {
    spec: GridSpec,
    wpc: usize,
    words: Vec<u64>,
}

impl BitGrid {
    /// An all-zero grid.
    pub fn new(spec: GridSpec) -> Self {
        let wpc = spec.dims[2].div_ceil(64);
        Self { spec, wpc, words: vec![0; spec.dims[0] * spec.dims[1] * wpc] }
    }

    /// The grid's geometry.
    pub fn spec(&self) -> &GridSpec {
        &self.spec
    }

    /// Number of `u64` words per `(i, j)` column, `⌈nz/64⌉`.
    pub fn words_per_column(&self) -> usize {
        self.wpc
    }

    #[inline]
    fn col_start(&self, i: usize, j: usize) -> usize {
        assert!(
            i < self.spec.dims[0] && j < self.spec.dims[1],
            "column ({i}, {j}) outside the grid {:?}",
            self.spec.dims
        );
        (i * self.spec.dims[1] + j) * self.wpc
    }

    /// Whether voxel `idx` is set. Panics if `idx` is outside the grid.
    #[inline]
    pub fn get(&self, idx: [usize; 3]) -> bool {
        assert!(idx[2] < self.spec.dims[2], "voxel index out of range");
        let w = self.words[self.col_start(idx[0], idx[1]) + idx[2] / 64];
        (w >> (idx[2] % 64)) & 1 == 1
    }

    /// Sets or clears voxel `idx`. Panics if `idx` is outside the grid.
    #[inline]
    pub fn set(&mut self, idx: [usize; 3], value: bool) {
        assert!(idx[2] < self.spec.dims[2], "voxel index out of range");
        let at = self.col_start(idx[0], idx[1]) + idx[2] / 64;
        let bit = 1u64 << (idx[2] % 64);
        if value {
            self.words[at] |= bit;
        } else {
            self.words[at] &= !bit;
        }
    }

    /// The `words_per_column` words of column `(i, j)`; bit k is voxel `(i, j, k)`. Panics if the
    /// column is outside the grid.
    #[inline]
    pub fn column(&self, i: usize, j: usize) -> &[u64] {
        let s = self.col_start(i, j);
        &self.words[s..s + self.wpc]
    }

    /// Mutable access to column `(i, j)`. Callers must keep bits at `k ≥ nz` zero.
    #[inline]
    pub(crate) fn column_mut(&mut self, i: usize, j: usize) -> &mut [u64] {
        let s = self.col_start(i, j);
        &mut self.words[s..s + self.wpc]
    }

    /// All words, column after column.
    #[inline]
    pub(crate) fn words(&self) -> &[u64] {
        &self.words
    }

    /// All words, mutable. Callers must keep bits at `k ≥ nz` zero.
    #[inline]
    pub(crate) fn words_mut(&mut self) -> &mut [u64] {
        &mut self.words
    }

    /// Mask of the valid bits of word `w` of a column.
    #[inline]
    pub(crate) fn word_mask(&self, w: usize) -> u64 {
        let nz = self.spec.dims[2];
        let bits = nz - w * 64;
        if bits >= 64 { u64::MAX } else { (1u64 << bits) - 1 }
    }

    /// Number of set voxels.
    pub fn count_ones(&self) -> usize {
        self.words.iter().map(|w| w.count_ones() as usize).sum()
    }

    /// `self |= other`. Panics if the specs differ.
    pub fn or_assign(&mut self, other: &BitGrid) {
        assert_eq!(self.spec, other.spec, "BitGrid::or_assign needs equal specs");
        for (a, b) in self.words.iter_mut().zip(&other.words) {
            *a |= *b;
        }
    }

    /// Whether no voxel is set.
    pub fn is_empty(&self) -> bool {
        self.words.iter().all(|&w| w == 0)
    }

    /// The set voxels in linear order (i, then j, then k).
    pub fn iter_ones(&self) -> impl Iterator<Item = [usize; 3]> + '_ {
        let ny = self.spec.dims[1];
        let wpc = self.wpc;
        self.words.iter().enumerate().filter(|(_, w)| **w != 0).flat_map(move |(n, &w)| {
            let col = n / wpc;
            let (i, j) = (col / ny, col % ny);
            let base = (n % wpc) * 64;
            BitIter(w).map(move |b| [i, j, base + b])
        })
    }
}

/// Sets bits `[a, b)` of a column (`b` ≤ 64·words).
#[inline]
pub(crate) fn set_bit_range(col: &mut [u64], a: usize, b: usize) {
    let mut k = a;
    while k < b {
        let w = k / 64;
        let lo = k % 64;
        let hi = (b - w * 64).min(64);
        let mask = if hi - lo == 64 { u64::MAX } else { ((1u64 << (hi - lo)) - 1) << lo };
        col[w] |= mask;
        k = w * 64 + hi;
    }
}

/// Iterates the set bit positions of a word, lowest first.
pub(crate) struct BitIter(pub(crate) u64);

impl Iterator for BitIter {
    type Item = usize;
    #[inline]
    fn next(&mut self) -> Option<usize> {
        if self.0 == 0 {
            None
        } else {
            let b = self.0.trailing_zeros() as usize;
            self.0 &= self.0 - 1;
            Some(b)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point3;

    #[test]
    fn set_get_iter() {
        let spec = GridSpec::new(Point3::origin(), 1.0, [3, 2, 70]).unwrap();
        let mut g = BitGrid::new(spec);
        assert!(g.is_empty());
        assert_eq!(g.words_per_column(), 2);
        let pts = [[0, 0, 0], [0, 1, 63], [0, 1, 64], [2, 1, 69], [1, 0, 5]];
        for p in pts {
            g.set(p, true);
        }
        assert_eq!(g.count_ones(), 5);
        assert!(g.get([0, 1, 64]) && !g.get([0, 1, 65]));
        assert_eq!(g.column(0, 1), &[1u64 << 63, 1]);
        let ones: Vec<_> = g.iter_ones().collect();
        assert_eq!(ones, vec![[0, 0, 0], [0, 1, 63], [0, 1, 64], [1, 0, 5], [2, 1, 69]]);
        g.set([0, 0, 0], false);
        assert_eq!(g.count_ones(), 4);
        let mut h = BitGrid::new(spec);
        h.set([0, 0, 0], true);
        h.set([1, 0, 5], true);
        h.or_assign(&g);
        assert_eq!(h.count_ones(), 5);
        assert_eq!(g.word_mask(1), (1 << 6) - 1);
    }

    #[test]
    fn bit_range() {
        let mut c = [0u64; 3];
        set_bit_range(&mut c, 3, 130);
        assert_eq!(c, [!0b111, u64::MAX, 0b11]);
        let mut d = [0u64; 2];
        set_bit_range(&mut d, 0, 64);
        set_bit_range(&mut d, 70, 70);
        assert_eq!(d, [u64::MAX, 0]);
    }
}
