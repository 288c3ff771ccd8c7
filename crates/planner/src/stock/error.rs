//! Errors of stock loading.

use std::path::PathBuf;

use crate::stone::StoneError;

/// Why one stone file could not be loaded. Its `Display` is one line naming the file, e.g.
/// `stones/s_012.ply: not closed (14 open edges)`.
#[derive(Debug, thiserror::Error)]
#[error("{}: {problem}", .path.display())]
pub struct StoneLoadError {
    /// The file, as found by the loader.
    pub path: PathBuf,
    /// What is wrong with it.
    pub problem: LoadProblem,
}

/// What is wrong with one stone file (see [`StoneLoadError`]).
#[derive(Debug, thiserror::Error)]
pub enum LoadProblem {
    /// The file could not be read.
    #[error("cannot read: {0}")]
    Io(#[source] std::io::Error),
    /// The file's extension is neither `.ply` nor `.obj`.
    #[error("unsupported file type {extension:?} (expected .ply or .obj)")]
    UnsupportedFormat {
        /// The extension found (empty when there is none).
        extension: String,
    },
    /// The file is not a PLY file that cairn understands.
    #[error("malformed PLY: {0}")]
    Ply(String),
    /// A line of an OBJ file is malformed.
    #[error("malformed OBJ, line {line}: {message}")]
    Obj {
        /// 1-based line number.
        line: usize,
        /// What is wrong with the line.
        message: String,
    },
    /// The mesh was read but is not a valid stone (not closed, zero volume, ...).
    #[error(transparent)]
    Stone(#[from] StoneError),
    /// The stone is valid but of a size the structure cannot use (too large to fit in any
    /// orientation, or a couple of voxels across): see [`crate::SizeLimits`].
    #[error(transparent)]
    Size(#[from] super::fit::SizeProblem),
}

/// Why a stock could not be loaded at all.
#[derive(Debug, thiserror::Error)]
pub enum StockError {
    /// The unit scale is not a positive finite number.
    #[error("invalid stock scale {scale} (must be a positive finite number)")]
    InvalidScale {
        /// The scale given.
        scale: f64,
    },
    /// The folder, or the literal path, does not exist.
    #[error("stock not found: {} does not exist", .path.display())]
    NotFound {
        /// The missing path.
        path: PathBuf,
    },
    /// The folder could not be listed.
    #[error("cannot read stock folder {}: {source}", .path.display())]
    Io {
        /// The folder.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The glob pattern is not valid.
    #[error("invalid stock pattern {pattern:?}: {message}")]
    BadPattern {
        /// The pattern given.
        pattern: String,
        /// What is wrong with it.
        message: String,
    },
    /// The folder holds no `.ply`/`.obj` file, or the glob matches no file.
    #[error("stock {pattern:?} matches no mesh file")]
    NoMatch {
        /// The folder or pattern given.
        pattern: String,
    },
    /// Every file failed, or (in strict mode) some did.
    #[error("{count} of {total} stone files failed to load; first: {first}")]
    Rejected {
        /// Number of files that failed.
        count: usize,
        /// Number of files found.
        total: usize,
        /// The first failure, in file order.
        first: Box<StoneLoadError>,
    },
}
