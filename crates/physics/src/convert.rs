//! The one place where cairn's nalgebra `f64` types meet rapier's glam `f32` types.
//!
//! Everything outside this module speaks nalgebra (the planner's types); everything passed to
//! rapier goes through these functions. Rapier runs in `f32`: coordinates handed to it are
//! within a few metres of its origin (the global check shifts each world to its stones' centre,
//! see `Scene::with_origin`), so the round trip loses about 1e-7 m, far below every tolerance
//! used here.

use nalgebra::{Isometry3, Matrix3, Point3, Quaternion, Translation3, UnitQuaternion, Vector3};
use parry3d::bounding_volume::Aabb as RapierAabb;
use rapier3d::dynamics::MassProperties as RapierMassProperties;
use rapier3d::math::{Pose, Rotation, Vector};

use cairn_planner::{Aabb, MassProperties};

pub(crate) fn point_to_rapier(p: &Point3<f64>) -> Vector {
    Vector::new(p.x as f32, p.y as f32, p.z as f32)
}

pub(crate) fn vector_to_rapier(v: &Vector3<f64>) -> Vector {
    Vector::new(v.x as f32, v.y as f32, v.z as f32)
}

pub(crate) fn vector_from_rapier(v: Vector) -> Vector3<f64> {
    Vector3::new(f64::from(v.x), f64::from(v.y), f64::from(v.z))
}

pub(crate) fn rotation_to_rapier(q: &UnitQuaternion<f64>) -> Rotation {
    let c = q.as_ref().coords;
    Rotation::from_xyzw(c.x as f32, c.y as f32, c.z as f32, c.w as f32).normalize()
}

pub(crate) fn rotation_from_rapier(q: &Rotation) -> UnitQuaternion<f64> {
    UnitQuaternion::new_normalize(Quaternion::new(
        f64::from(q.w),
        f64::from(q.x),
        f64::from(q.y),
        f64::from(q.z),
    ))
}

pub(crate) fn pose_to_rapier(iso: &Isometry3<f64>) -> Pose {
    Pose::from_parts(vector_to_rapier(&iso.translation.vector), rotation_to_rapier(&iso.rotation))
}

pub(crate) fn pose_from_rapier(pose: &Pose) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::from(vector_from_rapier(pose.translation)),
        rotation_from_rapier(&pose.rotation),
    )
}

pub(crate) fn aabb_from_rapier(aabb: &RapierAabb) -> Aabb {
    Aabb {
        min: Point3::from(vector_from_rapier(aabb.mins)),
        max: Point3::from(vector_from_rapier(aabb.maxs)),
    }
}

/// Rapier mass properties of a stone of uniform `density` (kg/m³) whose unit-density properties
/// are `unit`, in the stone's canonical frame.
///
/// The inertia tensor is diagonalised in `f64` here rather than by rapier in `f32`.
/// Returns `None` when the volume or an inertia value is not finite and positive.
pub(crate) fn mass_properties_to_rapier(
    unit: &MassProperties,
    density: f64,
) -> Option<RapierMassProperties> {
    let mass = unit.volume * density;
    let inertia: Matrix3<f64> = unit.inertia * density;
    if !(mass.is_finite() && mass > 0.0 && inertia.iter().all(|x| x.is_finite())) {
        return None;
    }
    let eigen = inertia.symmetric_eigen();
    let mut axes = eigen.eigenvectors;
    if axes.determinant() < 0.0 {
        let flipped = -axes.column(2);
        axes.set_column(2, &flipped);
    }
    let frame = UnitQuaternion::from_matrix(&axes);
    let principal = eigen.eigenvalues;
    if !principal.iter().all(|x| x.is_finite() && *x > 0.0) {
        return None;
    }
    Some(RapierMassProperties::with_principal_inertia_frame(
        point_to_rapier(&unit.center_of_mass),
        mass as f32,
        vector_to_rapier(&principal),
        rotation_to_rapier(&frame),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pose_round_trip_is_close() {
        let iso = Isometry3::new(Vector3::new(0.3, -0.2, 0.45), Vector3::new(0.1, 0.7, -0.4));
        let back = pose_from_rapier(&pose_to_rapier(&iso));
        assert!((back.translation.vector - iso.translation.vector).norm() < 1e-6);
        assert!(back.rotation.angle_to(&iso.rotation) < 1e-6);
    }

    #[test]
    fn mass_properties_keep_the_tensor() {
        let unit = MassProperties {
            volume: 0.001,
            center_of_mass: Point3::new(0.01, 0.0, -0.02),
            inertia: Matrix3::new(2e-6, 3e-7, 0.0, 3e-7, 1e-6, 0.0, 0.0, 0.0, 3e-6),
        };
        let props = mass_properties_to_rapier(&unit, 2700.0).expect("valid properties");
        assert!((props.mass() - 2.7).abs() < 1e-5);
        let rebuilt = props.reconstruct_inertia_matrix();
        let expected = unit.inertia * 2700.0;
        for i in 0..3 {
            for j in 0..3 {
                let got = f64::from(rebuilt.col(j)[i]);
                assert!((got - expected[(i, j)]).abs() < 1e-8, "({i},{j}): {got}");
            }
        }
    }
}
