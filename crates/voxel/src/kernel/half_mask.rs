//! The four half masks of docs/method.md's contact metric.

use crate::{BitGrid, Kernel};

/// One of the four halves a posed kernel is split into for the contact metric.
///
/// With kernel dims `[kx, ky, kz]`, a voxel `u` belongs to
/// * `Left` iff `u_x + 0.5 < kx/2`, `Right` iff `u_x + 0.5 > kx/2`,
/// * `Front` iff `u_y + 0.5 < ky/2`, `Back` iff `u_y + 0.5 > ky/2`.
///
/// With an odd dimension the middle slice belongs to neither half of that axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum HalfMask {
    /// x below the kernel's mid-x.
    Left,
    /// x above the kernel's mid-x.
    Right,
    /// y below the kernel's mid-y.
    Front,
    /// y above the kernel's mid-y.
    Back,
}

impl HalfMask {
    /// All four masks, in the order used by [`crate::MetricMaps::contact`]: Left, Right, Front,
    /// Back.
    pub const ALL: [HalfMask; 4] =
        [HalfMask::Left, HalfMask::Right, HalfMask::Front, HalfMask::Back];

    /// Whether kernel column `(a, b)` belongs to this half of a kernel with dims `kx × ky`.
    #[inline]
    pub(crate) fn keeps(self, a: usize, b: usize, kx: usize, ky: usize) -> bool {
        // (a + 0.5) < k/2  <=>  2a + 1 < k
        match self {
            HalfMask::Left => 2 * a + 1 < kx,
            HalfMask::Right => 2 * a + 1 > kx,
            HalfMask::Front => 2 * b + 1 < ky,
            HalfMask::Back => 2 * b + 1 > ky,
        }
    }
}

impl Kernel {
    /// The kernel restricted to one half (see [`HalfMask`]); same dims, origin and voxel size.
    /// The result may have no voxels (a kernel one voxel wide has no left or right half).
    pub fn half_mask(&self, mask: HalfMask) -> Kernel {
        let [kx, ky, _] = self.dims();
        let mut bits = BitGrid::new(*self.bits().spec());
        for a in 0..kx {
            for b in 0..ky {
                if mask.keeps(a, b, kx, ky) {
                    bits.column_mut(a, b).copy_from_slice(self.bits().column(a, b));
                }
            }
        }
        Kernel::from_bits_unchecked(bits)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::GridSpec;
    use nalgebra::Point3;

    fn full(dims: [usize; 3]) -> Kernel {
        let mut b = BitGrid::new(GridSpec::new(Point3::new(0.5, 0.0, -1.0), 0.1, dims).unwrap());
        for i in 0..dims[0] {
            for j in 0..dims[1] {
                for k in 0..dims[2] {
                    b.set([i, j, k], true);
                }
            }
        }
        Kernel::from_bit_grid(b).unwrap()
    }

    #[test]
    fn odd_and_even_halves() {
        let k = full([3, 4, 2]);
        let l = k.half_mask(HalfMask::Left);
        let r = k.half_mask(HalfMask::Right);
        let f = k.half_mask(HalfMask::Front);
        let b = k.half_mask(HalfMask::Back);
        assert_eq!(l.dims(), [3, 4, 2]);
        assert_eq!(l.origin(), k.origin());
        // kx = 3: the middle x slice (a = 1) belongs to neither half.
        assert_eq!(l.iter_ones().map(|u| u[0]).max(), Some(0));
        assert_eq!(l.n_voxels(), 8);
        assert_eq!(r.iter_ones().map(|u| u[0]).min(), Some(2));
        assert_eq!(r.n_voxels(), 8);
        // ky = 4: b ∈ {0, 1} front, {2, 3} back.
        assert!(f.iter_ones().all(|u| u[1] < 2));
        assert!(b.iter_ones().all(|u| u[1] >= 2));
        assert_eq!(f.n_voxels() + b.n_voxels(), k.n_voxels());
        let thin = full([1, 1, 3]);
        assert_eq!(thin.half_mask(HalfMask::Left).n_voxels(), 0);
        assert_eq!(thin.half_mask(HalfMask::Back).n_voxels(), 0);
    }

    #[test]
    fn hand_checked_pattern() {
        // kx = 2, ky = 1: left is a = 0, right is a = 1; front/back are empty (ky = 1).
        let mut g = BitGrid::new(GridSpec::new(Point3::origin(), 1.0, [2, 1, 3]).unwrap());
        g.set([0, 0, 1], true);
        g.set([1, 0, 0], true);
        g.set([1, 0, 2], true);
        let k = Kernel::from_bit_grid(g).unwrap();
        let l: Vec<_> = k.half_mask(HalfMask::Left).iter_ones().collect();
        let r: Vec<_> = k.half_mask(HalfMask::Right).iter_ones().collect();
        assert_eq!(l, vec![[0, 0, 1]]);
        assert_eq!(r, vec![[1, 0, 0], [1, 0, 2]]);
        assert_eq!(k.half_mask(HalfMask::Front).n_voxels(), 0);
    }
}
