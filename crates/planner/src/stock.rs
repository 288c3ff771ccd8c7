//! Loading, validating and generating stone stocks.
//!
//! * [`read_mesh`] reads one PLY or OBJ file into a [`TriMesh`](crate::TriMesh),
//!   [`write_ply_binary`] and [`write_ply_binary_f32`] write one atomically; [`encode_ply_binary`]
//!   encodes several meshes, optionally coloured, as one PLY, and [`write_atomic`] writes any file
//!   atomically.
//! * [`load_stock`] loads a whole folder or glob of meshes into [`Stone`](crate::Stone)s; files
//!   that fail are reported in [`LoadedStock::rejected`] rather than failing the whole stock.
//! * [`LoadedStock::refuse_misfits`] refuses the stones too large for a structure or too small for
//!   its voxel ([`SizeLimits`]), with the unit scale that would fit; [`LoadedStock::size_outliers`]
//!   names stones far from the stock's median size (mixed units). A mesh closed once its
//!   coincident vertices are welded loads, and is listed in [`LoadedStock::repaired`].
//! * [`generate_stones`] makes realistic synthetic stones from a seed.

mod error;
mod fit;
mod generate;
mod io;
mod load;

pub use error::{LoadProblem, StockError, StoneLoadError};
pub use fit::{
    MIN_STONE_VOXELS, SIZE_OUTLIER_FACTOR, SizeLimits, SizeOutlier, SizeProblem, unit_name,
};
pub use generate::{GeneratorError, GeneratorParams, generate_stones};
pub use io::{
    PlyCoordinates, encode_ply_binary, read_mesh, write_atomic, write_ply_binary,
    write_ply_binary_f32,
};
pub use load::{LoadedStock, StockSource, StoneRepair, WELD_TOLERANCE, load_stock, load_stone};
