//! Stones of the stock: a closed mesh in its canonical frame plus where it came from.

use std::path::PathBuf;

use nalgebra::Isometry3;

use crate::mass::MassProperties;
use crate::mesh::ClosedMesh;

/// Identifier of a stone in its stock: its index in load order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct StoneId(pub u32);

/// One stone, ready to be planned with.
///
/// The mesh is stored in the stone's *canonical frame*: metres, centre of mass at the origin,
/// shortest principal dimension along z and the other two principal axes along x and y.
#[derive(Clone, Debug)]
pub struct Stone {
    /// The stone's identifier in its stock.
    pub id: StoneId,
    /// A short human-readable name (the file stem).
    pub name: String,
    /// The file the mesh was read from, as given to the loader.
    pub source: PathBuf,
    /// The unit scale applied to the file's coordinates to get metres.
    pub scale: f64,
    /// The closed mesh in the canonical frame, in metres.
    pub mesh: ClosedMesh,
    /// Mass properties of `mesh` at unit density, in the canonical frame.
    pub mass: MassProperties,
    /// Maps a scaled file point `scale·p` to the canonical frame.
    pub canonical_from_file: Isometry3<f64>,
}
