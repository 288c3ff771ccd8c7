//! The posed stone's local voxel grid (docs/method.md tensor S).

use nalgebra::{Isometry3, Point3};

use crate::rasterize::rasterize_trimesh::rasterize_posed;
use crate::{BitGrid, GridSpec, VoxelError};

/// One z-run `[z0, z1)` of set voxels in kernel column `(a, b)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Run {
    pub(crate) a: u32,
    pub(crate) b: u32,
    pub(crate) z0: u32,
    pub(crate) z1: u32,
}

/// A posed stone rasterized on its own local grid (docs/method.md's tensor S).
///
/// The kernel's grid starts at [`Kernel::origin`] (the minimum corner of the posed mesh's bounding
/// box, metres, in the posed frame) and has [`Kernel::dims`] voxels of edge [`Kernel::voxel_size`]
/// (τ, metres). Kernel voxel `u` is set iff its centre `origin + (u + 0.5)·τ` is inside the stone.
///
/// **Placement convention.** A kernel placed at grid position `v` (a voxel index of the design
/// grid) puts kernel voxel `u` on grid voxel `v + u`. The rigid motion from the posed frame to the
/// world is then the translation `grid.origin + v·τ − kernel.origin()`: a posed point `p` lands at
/// `p − kernel.origin() + grid.origin + v·τ` (coordinates, metres).
#[derive(Clone, Debug, PartialEq)]
pub struct Kernel {
    bits: BitGrid,
    runs: Vec<Run>,
    n_voxels: usize,
}

/// The minimum corner of posed vertices and the kernel dims over them, `⌈extent/τ − 10⁻⁹⌉` (at
/// least 1) per axis: the one place [`Kernel::from_trimesh`] and [`Kernel::posed_dims`] size a
/// kernel.
fn posed_box(
    posed: &[Point3<f64>],
    voxel_size: f64,
) -> Result<(Point3<f64>, [usize; 3]), VoxelError> {
    let mut lo = Point3::new(f64::INFINITY, f64::INFINITY, f64::INFINITY);
    let mut hi = Point3::new(f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
    for (index, p) in posed.iter().enumerate() {
        if !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite()) {
            return Err(VoxelError::NonFiniteVertex { index });
        }
        lo = lo.inf(p);
        hi = hi.sup(p);
    }
    let dim = |e: f64| -> usize {
        // A layer starting within 1e-9 voxel of the far side would have no centre inside.
        let n = (e / voxel_size - 1e-9).ceil();
        if n >= 1.0 {
            // Saturating: an absurd extent is caught by GridSpec::new.
            n.min(usize::MAX as f64 / 4.0) as usize
        } else {
            1
        }
    };
    Ok((lo, [dim(hi.x - lo.x), dim(hi.y - lo.y), dim(hi.z - lo.z)]))
}

impl Kernel {
    /// Rasterizes the closed mesh `(vertices, triangles)` (mesh frame, metres) posed by `pose`.
    ///
    /// The kernel's origin is the minimum corner of the posed vertices' bounding box, its dims are
    /// `⌈extent/τ − 10⁻⁹⌉` (at least 1) per axis (the tolerance only drops a layer that could
    /// hold no centre), and a voxel is set iff its centre is inside the posed
    /// mesh (same rule as [`crate::rasterize_trimesh`]).
    ///
    /// # Errors
    /// [`VoxelError::EmptyMesh`], [`VoxelError::VertexIndexOutOfRange`],
    /// [`VoxelError::NonFiniteVertex`], [`VoxelError::InvalidVoxelSize`],
    /// [`VoxelError::TooLarge`], and [`VoxelError::EmptyKernel`] when no voxel centre is inside.
    pub fn from_trimesh(
        vertices: &[Point3<f64>],
        triangles: &[[u32; 3]],
        pose: &Isometry3<f64>,
        voxel_size: f64,
    ) -> Result<Kernel, VoxelError> {
        if vertices.is_empty() || triangles.is_empty() {
            return Err(VoxelError::EmptyMesh);
        }
        if !(voxel_size.is_finite() && voxel_size > 0.0) {
            return Err(VoxelError::InvalidVoxelSize { voxel_size });
        }
        let posed: Vec<Point3<f64>> = vertices.iter().map(|v| pose * v).collect();
        let (lo, dims) = posed_box(&posed, voxel_size)?;
        let spec = GridSpec::new(lo, voxel_size, dims)?;
        let mut bits = BitGrid::new(spec);
        rasterize_posed(&mut bits, &posed, triangles)?;
        Self::from_bit_grid(bits)
    }

    /// The dims [`Kernel::from_trimesh`] gives the mesh's kernel at `pose`, computed from the
    /// posed vertices alone, without rasterizing or allocating the grid: what a kernel will cost
    /// and whether it can fit in a grid are known before it is built.
    ///
    /// # Errors
    /// [`VoxelError::EmptyMesh`] (no vertex), [`VoxelError::NonFiniteVertex`],
    /// [`VoxelError::InvalidVoxelSize`].
    pub fn posed_dims(
        vertices: &[Point3<f64>],
        pose: &Isometry3<f64>,
        voxel_size: f64,
    ) -> Result<[usize; 3], VoxelError> {
        if vertices.is_empty() {
            return Err(VoxelError::EmptyMesh);
        }
        if !(voxel_size.is_finite() && voxel_size > 0.0) {
            return Err(VoxelError::InvalidVoxelSize { voxel_size });
        }
        let posed: Vec<Point3<f64>> = vertices.iter().map(|v| pose * v).collect();
        Ok(posed_box(&posed, voxel_size)?.1)
    }

    /// A kernel from an explicit occupancy grid: its spec gives origin, voxel size and dims.
    ///
    /// # Errors
    /// [`VoxelError::EmptyKernel`] if no voxel is set.
    pub fn from_bit_grid(bits: BitGrid) -> Result<Kernel, VoxelError> {
        if bits.is_empty() {
            return Err(VoxelError::EmptyKernel {
                voxel_size: bits.spec().voxel_size,
                dims: bits.spec().dims,
            });
        }
        Ok(Self::from_bits_unchecked(bits))
    }

    /// A kernel from any grid, possibly empty (half masks of thin kernels).
    pub(crate) fn from_bits_unchecked(bits: BitGrid) -> Kernel {
        let [kx, ky, _] = bits.spec().dims;
        let nz = bits.spec().dims[2];
        let mut runs = Vec::new();
        for a in 0..kx {
            for b in 0..ky {
                let col = bits.column(a, b);
                let mut k = 0;
                while let Some(z0) = next_bit(col, k, true) {
                    let z1 = next_bit(col, z0, false).unwrap_or(nz).min(nz);
                    runs.push(Run { a: a as u32, b: b as u32, z0: z0 as u32, z1: z1 as u32 });
                    k = z1;
                }
            }
        }
        let n_voxels = bits.count_ones();
        Kernel { bits, runs, n_voxels }
    }

    /// Number of voxels of the kernel's bounding grid along x, y, z.
    pub fn dims(&self) -> [usize; 3] {
        self.bits.spec().dims
    }

    /// Minimum corner of the kernel's grid, metres, in the posed frame.
    pub fn origin(&self) -> Point3<f64> {
        self.bits.spec().origin
    }

    /// Voxel edge length τ, metres.
    pub fn voxel_size(&self) -> f64 {
        self.bits.spec().voxel_size
    }

    /// Whether kernel voxel `u` is part of the stone. Panics if `u` is outside [`Kernel::dims`].
    pub fn get(&self, u: [usize; 3]) -> bool {
        self.bits.get(u)
    }

    /// Number of set voxels (the stone's volume is `n_voxels()·τ³`).
    pub fn n_voxels(&self) -> usize {
        self.n_voxels
    }

    /// The set voxels `u`, in linear order.
    pub fn iter_ones(&self) -> impl Iterator<Item = [usize; 3]> + '_ {
        self.runs
            .iter()
            .flat_map(|r| (r.z0..r.z1).map(move |k| [r.a as usize, r.b as usize, k as usize]))
    }

    /// The kernel as an occupancy grid (its spec is the kernel's local grid).
    pub fn bits(&self) -> &BitGrid {
        &self.bits
    }

    /// The z-runs of set voxels, ordered by column `(a, b)` then z.
    pub(crate) fn runs(&self) -> &[Run] {
        &self.runs
    }
}

/// The first bit at index ≥ `from` equal to `value` in a multi-word column.
fn next_bit(col: &[u64], from: usize, value: bool) -> Option<usize> {
    let mut w = from / 64;
    if w >= col.len() {
        return None;
    }
    let flip = |x: u64| if value { x } else { !x };
    let mut word = flip(col[w]) & (u64::MAX << (from % 64));
    loop {
        if word != 0 {
            return Some(w * 64 + word.trailing_zeros() as usize);
        }
        w += 1;
        if w >= col.len() {
            return None;
        }
        word = flip(col[w]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn runs_of_columns() {
        let spec = GridSpec::new(Point3::origin(), 0.1, [2, 1, 130]).unwrap();
        let mut g = BitGrid::new(spec);
        for k in (3..70).chain(80..81).chain(127..130) {
            g.set([1, 0, k], true);
        }
        g.set([0, 0, 0], true);
        let k = Kernel::from_bit_grid(g.clone()).unwrap();
        let runs: Vec<_> = k.runs().iter().map(|r| (r.a, r.z0, r.z1)).collect();
        assert_eq!(runs, vec![(0, 0, 1), (1, 3, 70), (1, 80, 81), (1, 127, 130)]);
        assert_eq!(k.n_voxels(), 1 + 67 + 1 + 3);
        assert_eq!(k.iter_ones().collect::<Vec<_>>(), g.iter_ones().collect::<Vec<_>>());
        assert!(matches!(
            Kernel::from_bit_grid(BitGrid::new(spec)),
            Err(VoxelError::EmptyKernel { .. })
        ));
    }

    #[test]
    fn from_trimesh_box() {
        // A 0.1 × 0.06 × 0.04 m box, rotated 90° about z: dims 6 × 10 × 4 at τ = 0.01.
        let (lo, hi) = (Point3::new(0.3, 0.2, 0.1), Point3::new(0.4, 0.26, 0.14));
        let (v, t) = crate::rasterize::rasterize_trimesh::tests::box_mesh(lo, hi);
        let pose = Isometry3::rotation(nalgebra::Vector3::z() * std::f64::consts::FRAC_PI_2);
        let k = Kernel::from_trimesh(&v, &t, &pose, 0.01).unwrap();
        assert_eq!(k.dims(), [6, 10, 4]);
        assert_eq!(k.n_voxels(), 240);
        assert!((k.origin() - Point3::new(-0.26, 0.3, 0.1)).norm() < 1e-12);
        assert_eq!(k.voxel_size(), 0.01);
        assert!(matches!(
            Kernel::from_trimesh(&v, &t, &pose, 0.5),
            Err(VoxelError::EmptyKernel { .. })
        ));
        assert!(matches!(Kernel::from_trimesh(&[], &t, &pose, 0.01), Err(VoxelError::EmptyMesh)));
        assert!(matches!(
            Kernel::from_trimesh(&v, &t, &pose, -1.0),
            Err(VoxelError::InvalidVoxelSize { .. })
        ));
    }
}
