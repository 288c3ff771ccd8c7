//! Simple solids described by signed distance functions.
//!
//! Every shape gives a signed distance (negative inside, metres) that is exact or *conservative*:
//! its sign is always right and its magnitude never exceeds the true distance to the surface.
//! Set operations (`Union`, `Intersection`, `Difference`, `Complement`) of conservative shapes
//! are conservative.

mod box_shape;
mod cone_shell;
mod csg;
mod extruded_profile;
mod half_space;
mod polygon;
mod revolved_profile;
mod sphere_shell;

use nalgebra::Point3;

pub use box_shape::BoxShape;
pub use cone_shell::ConeShell;
pub use csg::{Complement, Difference, Intersection, Union};
pub use extruded_profile::ExtrudedProfile;
pub use half_space::HalfSpace;
pub use revolved_profile::RevolvedProfile;
pub use sphere_shell::SphereShell;

/// A solid given by a signed distance function.
pub trait Shape: Sync {
    /// Signed distance from `p` to the surface, metres: negative inside, positive outside; exact
    /// or conservative (right sign, magnitude at most the true distance).
    fn signed_distance(&self, p: &Point3<f64>) -> f64;
    /// An axis-aligned box (min, max corners, metres) containing the solid; components may be
    /// infinite for unbounded solids.
    fn aabb(&self) -> (Point3<f64>, Point3<f64>);
}

/// The whole space, as an AABB.
pub(crate) fn infinite_aabb() -> (Point3<f64>, Point3<f64>) {
    let inf = f64::INFINITY;
    (Point3::new(-inf, -inf, -inf), Point3::new(inf, inf, inf))
}
