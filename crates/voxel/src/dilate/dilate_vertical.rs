//! Vertical dilation (docs/method.md's V3).

use rayon::prelude::*;

use crate::BitGrid;

/// `G' = [G ∗ V3 > 0]`: a voxel is set iff it, the voxel above it or the voxel below it (±1 in
/// k, within the grid) is set.
pub fn dilate_vertical(bits: &BitGrid) -> BitGrid {
    let mut out = BitGrid::new(*bits.spec());
    let wpc = bits.words_per_column();
    let last_mask = bits.word_mask(wpc - 1);
    let src = bits.words();
    out.words_mut().par_chunks_mut(wpc * 64).zip(src.par_chunks(wpc * 64)).for_each(
        |(dst, src)| {
            for (d, s) in dst.chunks_exact_mut(wpc).zip(src.chunks_exact(wpc)) {
                dilate_column(s, d);
                d[wpc - 1] &= last_mask;
            }
        },
    );
    out
}

/// `d = s | s << 1 | s >> 1` over a multi-word column (bit k = voxel k).
#[inline]
pub(crate) fn dilate_column(s: &[u64], d: &mut [u64]) {
    let n = s.len();
    for w in 0..n {
        let up = (s[w] << 1) | if w > 0 { s[w - 1] >> 63 } else { 0 };
        let down = (s[w] >> 1) | if w + 1 < n { s[w + 1] << 63 } else { 0 };
        d[w] = s[w] | up | down;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::GridSpec;
    use nalgebra::Point3;

    #[test]
    fn hand_cases() {
        let spec = GridSpec::new(Point3::origin(), 1.0, [2, 1, 130]).unwrap();
        let mut g = BitGrid::new(spec);
        for k in [0, 10, 63, 64, 129] {
            g.set([0, 0, k], true);
        }
        g.set([1, 0, 5], true);
        let d = dilate_vertical(&g);
        let mut expect: Vec<[usize; 3]> =
            [0, 1, 9, 10, 11, 62, 63, 64, 65, 128, 129].iter().map(|&k| [0, 0, k]).collect();
        expect.extend([[1, 0, 4], [1, 0, 5], [1, 0, 6]]);
        assert_eq!(d.iter_ones().collect::<Vec<_>>(), expect);
        // nz = 64 exactly: no bit leaks past the top.
        let spec = GridSpec::new(Point3::origin(), 1.0, [1, 1, 64]).unwrap();
        let mut g = BitGrid::new(spec);
        g.set([0, 0, 63], true);
        assert_eq!(dilate_vertical(&g).count_ones(), 2);
        let spec = GridSpec::new(Point3::origin(), 1.0, [1, 1, 3]).unwrap();
        let mut g = BitGrid::new(spec);
        g.set([0, 0, 2], true);
        assert_eq!(dilate_vertical(&g).column(0, 0), &[0b110]);
    }
}
