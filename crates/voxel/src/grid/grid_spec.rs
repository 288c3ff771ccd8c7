//! The geometry of a regular voxel grid.

use nalgebra::Point3;

use crate::VoxelError;

/// The largest number of voxels a [`GridSpec`] may hold (2^31).
pub const MAX_VOXELS: usize = 1 << 31;

/// A regular, axis-aligned voxel grid: `dims` voxels of edge `voxel_size` (τ, metres) starting at
/// `origin` (the minimum corner of voxel `[0, 0, 0]`, metres).
///
/// Voxel `(i, j, k)` covers `[origin + (i, j, k)·τ, origin + (i+1, j+1, k+1)·τ)`; its linear index
/// is `(i·ny + j)·nz + k`, so z is contiguous (a run of `nz` voxels is one column).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GridSpec {
    /// Minimum corner of voxel `[0, 0, 0]`, metres.
    pub origin: Point3<f64>,
    /// Voxel edge length τ, metres.
    pub voxel_size: f64,
    /// Number of voxels along x, y, z.
    pub dims: [usize; 3],
}

impl GridSpec {
    /// A validated grid spec: the origin must be finite, `voxel_size` finite and > 0 (metres),
    /// every dimension > 0 and the total number of voxels at most [`MAX_VOXELS`].
    pub fn new(origin: Point3<f64>, voxel_size: f64, dims: [usize; 3]) -> Result<Self, VoxelError> {
        if !(voxel_size.is_finite() && voxel_size > 0.0) {
            return Err(VoxelError::InvalidVoxelSize { voxel_size });
        }
        if !(origin.x.is_finite() && origin.y.is_finite() && origin.z.is_finite()) {
            return Err(VoxelError::NonFiniteOrigin { x: origin.x, y: origin.y, z: origin.z });
        }
        if dims.contains(&0) {
            return Err(VoxelError::EmptyDims { dims });
        }
        let total = dims[0].checked_mul(dims[1]).and_then(|n| n.checked_mul(dims[2]));
        match total {
            Some(n) if n <= MAX_VOXELS => Ok(Self { origin, voxel_size, dims }),
            _ => Err(VoxelError::TooLarge { dims, limit: MAX_VOXELS }),
        }
    }

    /// Total number of voxels, `nx·ny·nz`.
    pub fn n_voxels(&self) -> usize {
        self.dims[0] * self.dims[1] * self.dims[2]
    }

    /// The voxel containing point `p` (metres): `⌊(p − origin)/τ⌋` per axis. May lie outside the
    /// grid (see [`GridSpec::contains`]).
    pub fn voxel_of(&self, p: &Point3<f64>) -> [i64; 3] {
        let f = |x: f64, x0: f64| ((x - x0) / self.voxel_size).floor() as i64;
        [f(p.x, self.origin.x), f(p.y, self.origin.y), f(p.z, self.origin.z)]
    }

    /// Centre of voxel `idx`, metres: `origin + (idx + 0.5)·τ`.
    pub fn center(&self, idx: [usize; 3]) -> Point3<f64> {
        let t = self.voxel_size;
        Point3::new(
            self.origin.x + (idx[0] as f64 + 0.5) * t,
            self.origin.y + (idx[1] as f64 + 0.5) * t,
            self.origin.z + (idx[2] as f64 + 0.5) * t,
        )
    }

    /// Minimum corner of voxel `idx`, metres: `origin + idx·τ`.
    pub fn min_corner(&self, idx: [usize; 3]) -> Point3<f64> {
        let t = self.voxel_size;
        Point3::new(
            self.origin.x + idx[0] as f64 * t,
            self.origin.y + idx[1] as f64 * t,
            self.origin.z + idx[2] as f64 * t,
        )
    }

    /// Linear index `(i·ny + j)·nz + k` of voxel `idx` (no bounds check beyond debug asserts).
    pub fn linear(&self, idx: [usize; 3]) -> usize {
        debug_assert!(idx[0] < self.dims[0] && idx[1] < self.dims[1] && idx[2] < self.dims[2]);
        (idx[0] * self.dims[1] + idx[1]) * self.dims[2] + idx[2]
    }

    /// Whether the (possibly negative) voxel index lies inside the grid.
    pub fn contains(&self, idx: [i64; 3]) -> bool {
        (0..3).all(|a| idx[a] >= 0 && (idx[a] as u64) < self.dims[a] as u64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn validation() {
        let o = Point3::origin();
        assert!(GridSpec::new(o, 0.01, [2, 3, 4]).is_ok());
        assert!(matches!(
            GridSpec::new(o, 0.0, [1, 1, 1]),
            Err(VoxelError::InvalidVoxelSize { .. })
        ));
        assert!(matches!(
            GridSpec::new(o, f64::NAN, [1, 1, 1]),
            Err(VoxelError::InvalidVoxelSize { .. })
        ));
        assert!(matches!(
            GridSpec::new(Point3::new(f64::INFINITY, 0.0, 0.0), 0.1, [1, 1, 1]),
            Err(VoxelError::NonFiniteOrigin { .. })
        ));
        assert!(matches!(GridSpec::new(o, 0.1, [1, 0, 1]), Err(VoxelError::EmptyDims { .. })));
        assert!(matches!(
            GridSpec::new(o, 0.1, [1 << 11, 1 << 10, 1 << 11]),
            Err(VoxelError::TooLarge { .. })
        ));
        assert!(GridSpec::new(o, 0.1, [1 << 10, 1 << 10, 1 << 11]).is_ok());
        assert!(matches!(
            GridSpec::new(o, 0.1, [usize::MAX, 2, 2]),
            Err(VoxelError::TooLarge { .. })
        ));
    }

    #[test]
    fn indexing() {
        let g = GridSpec::new(Point3::new(1.0, -1.0, 0.5), 0.5, [3, 4, 5]).unwrap();
        assert_eq!(g.n_voxels(), 60);
        assert_eq!(g.linear([1, 2, 3]), (4 + 2) * 5 + 3);
        assert_eq!(g.voxel_of(&Point3::new(1.74, -1.01, 0.5)), [1, -1, 0]);
        assert_eq!(g.center([0, 0, 0]), Point3::new(1.25, -0.75, 0.75));
        assert_eq!(g.min_corner([2, 1, 0]), Point3::new(2.0, -0.5, 0.5));
        assert!(g.contains([2, 3, 4]));
        assert!(!g.contains([3, 0, 0]));
        assert!(!g.contains([0, -1, 0]));
    }
}
