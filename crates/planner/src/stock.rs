//! Loading, validating and generating stone stocks.
//!
//! * [`read_mesh`] reads one PLY or OBJ file into a [`TriMesh`](crate::TriMesh),
//!   [`write_ply_binary`] and [`write_ply_binary_f32`] write one atomically; [`encode_ply_binary`]
//!   encodes several meshes, optionally coloured, as one PLY, and [`write_atomic`] writes any file
//!   atomically.
//! * [`load_stock`] loads a whole folder or glob of meshes into [`Stone`](crate::Stone)s; files
//!   that fail are reported in [`LoadedStock::rejected`] rather than failing the whole stock.
//! * [`generate_stones`] makes realistic synthetic stones from a seed.

mod error;
mod generate;
mod io;
mod load;

pub use error::{LoadProblem, StockError, StoneLoadError};
pub use generate::{GeneratorError, GeneratorParams, generate_stones};
pub use io::{
    PlyCoordinates, encode_ply_binary, read_mesh, write_atomic, write_ply_binary,
    write_ply_binary_f32,
};
pub use load::{LoadedStock, StockSource, load_stock};
