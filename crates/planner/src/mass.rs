//! Mass properties of closed triangle meshes.

use nalgebra::{Matrix3, Point3};

/// Volume, centre of mass and inertia of a closed mesh of unit density.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MassProperties {
    /// Volume in cubic metres.
    pub volume: f64,
    /// Centre of mass, in the mesh's frame, metres.
    pub center_of_mass: Point3<f64>,
    /// Inertia tensor about the centre of mass at unit density (kg·m² per kg/m³).
    pub inertia: Matrix3<f64>,
}
