//! Mass properties of closed triangle meshes.

use nalgebra::{Isometry3, Matrix3, Point3};

use crate::mesh::{ClosedMesh, mean_point};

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

impl MassProperties {
    /// The exact mass properties of the solid bounded by `mesh`, at unit density.
    ///
    /// Uses the divergence theorem on the triangles (Eberly, "Polyhedral Mass Properties
    /// (Revisited)", 2002): the volume integrals of 1, x, y, z, x², y², z², xy, yz and zx are sums
    /// of closed-form terms per triangle. Coordinates are taken relative to the mean vertex first,
    /// so meshes far from the origin keep full precision.
    ///
    /// The inertia tensor is the usual one about the centre of mass,
    /// `I = ∫ (|r|² Id − r rᵀ) dV` with `r` measured from the centre of mass: diagonal
    /// `Ixx = ∫ (y² + z²) dV`, off-diagonal `Ixy = −∫ x y dV`. Multiply by a density to get kg·m².
    #[must_use]
    pub fn of(mesh: &ClosedMesh) -> MassProperties {
        let vertices = mesh.vertices();
        let reference = mean_point(vertices);
        // [1, x, y, z, x², y², z², xy, yz, zx]
        let mut integral = [0.0f64; 10];
        for t in mesh.triangles() {
            let p0 = vertices[t[0] as usize] - reference;
            let p1 = vertices[t[1] as usize] - reference;
            let p2 = vertices[t[2] as usize] - reference;
            let e1 = p1 - p0;
            let e2 = p2 - p0;
            let d = e1.cross(&e2);
            let (f1x, f2x, f3x, g0x, g1x, g2x) = subexpressions(p0.x, p1.x, p2.x);
            let (_, f2y, f3y, g0y, g1y, g2y) = subexpressions(p0.y, p1.y, p2.y);
            let (_, f2z, f3z, g0z, g1z, g2z) = subexpressions(p0.z, p1.z, p2.z);
            integral[0] += d.x * f1x;
            integral[1] += d.x * f2x;
            integral[2] += d.y * f2y;
            integral[3] += d.z * f2z;
            integral[4] += d.x * f3x;
            integral[5] += d.y * f3y;
            integral[6] += d.z * f3z;
            integral[7] += d.x * (p0.y * g0x + p1.y * g1x + p2.y * g2x);
            integral[8] += d.y * (p0.z * g0y + p1.z * g1y + p2.z * g2y);
            integral[9] += d.z * (p0.x * g0z + p1.x * g1z + p2.x * g2z);
        }
        let factor = [
            1.0 / 6.0,
            1.0 / 24.0,
            1.0 / 24.0,
            1.0 / 24.0,
            1.0 / 60.0,
            1.0 / 60.0,
            1.0 / 60.0,
            1.0 / 120.0,
            1.0 / 120.0,
            1.0 / 120.0,
        ];
        for (v, f) in integral.iter_mut().zip(factor) {
            *v *= f;
        }
        let volume = integral[0];
        let (cx, cy, cz) = (integral[1] / volume, integral[2] / volume, integral[3] / volume);
        let ixx = integral[5] + integral[6] - volume * (cy * cy + cz * cz);
        let iyy = integral[4] + integral[6] - volume * (cz * cz + cx * cx);
        let izz = integral[4] + integral[5] - volume * (cx * cx + cy * cy);
        let ixy = -(integral[7] - volume * cx * cy);
        let iyz = -(integral[8] - volume * cy * cz);
        let izx = -(integral[9] - volume * cz * cx);
        MassProperties {
            volume,
            center_of_mass: reference + nalgebra::Vector3::new(cx, cy, cz),
            inertia: Matrix3::new(ixx, ixy, izx, ixy, iyy, iyz, izx, iyz, izz),
        }
    }

    /// The same properties for the mesh moved by `iso`: the centre of mass moves, the inertia
    /// tensor rotates (`R I Rᵀ`), the volume stays.
    #[must_use]
    pub fn transformed(&self, iso: &Isometry3<f64>) -> MassProperties {
        let r = iso.rotation.to_rotation_matrix();
        let r = r.matrix();
        MassProperties {
            volume: self.volume,
            center_of_mass: iso * self.center_of_mass,
            inertia: r * self.inertia * r.transpose(),
        }
    }
}

/// Eberly's per-coordinate subexpressions `(f1, f2, f3, g0, g1, g2)`.
fn subexpressions(w0: f64, w1: f64, w2: f64) -> (f64, f64, f64, f64, f64, f64) {
    let temp0 = w0 + w1;
    let f1 = temp0 + w2;
    let temp1 = w0 * w0;
    let temp2 = temp1 + w1 * temp0;
    let f2 = temp2 + w2 * f1;
    let f3 = w0 * temp1 + w1 * temp2 + w2 * f2;
    let g0 = f2 + w0 * (f1 + w0);
    let g1 = f2 + w1 * (f1 + w1);
    let g2 = f2 + w2 * (f1 + w2);
    (f1, f2, f3, g0, g1, g2)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::fixtures::{box_mesh, tetrahedron, uv_sphere};
    use nalgebra::{Translation3, UnitQuaternion};

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol * b.abs().max(1.0)
    }

    #[test]
    fn box_properties() {
        let (a, b, c) = (2.0, 3.0, 5.0);
        let mesh =
            ClosedMesh::new(box_mesh([10.0, -4.0, 1.0], [10.0 + a, -4.0 + b, 1.0 + c])).unwrap();
        let m = MassProperties::of(&mesh);
        let v = a * b * c;
        assert!(close(m.volume, v, 1e-12));
        assert!((m.center_of_mass - Point3::new(11.0, -2.5, 3.5)).norm() < 1e-12);
        let expected = Matrix3::from_diagonal(&nalgebra::Vector3::new(
            v * (b * b + c * c) / 12.0,
            v * (a * a + c * c) / 12.0,
            v * (a * a + b * b) / 12.0,
        ));
        assert!((m.inertia - expected).norm() < 1e-10, "{}", m.inertia);
    }

    #[test]
    fn tetrahedron_properties() {
        // Unit right tetrahedron: V = 1/6, COM = (1/4, 1/4, 1/4).
        // About the origin: ∫x² = 1/60, ∫xy = 1/120.
        let m = MassProperties::of(&ClosedMesh::new(tetrahedron(1.0)).unwrap());
        let v = 1.0 / 6.0;
        assert!(close(m.volume, v, 1e-12));
        assert!((m.center_of_mass - Point3::new(0.25, 0.25, 0.25)).norm() < 1e-12);
        let xx = 1.0 / 60.0 - v / 16.0; // ∫(x-cx)²
        let xy = 1.0 / 120.0 - v / 16.0; // ∫(x-cx)(y-cy)
        let diag = 2.0 * xx;
        let expected = Matrix3::new(diag, -xy, -xy, -xy, diag, -xy, -xy, -xy, diag);
        assert!((m.inertia - expected).norm() < 1e-14, "{}", m.inertia);
    }

    #[test]
    fn sphere_properties_converge() {
        let r = 0.5;
        let m = MassProperties::of(&ClosedMesh::new(uv_sphere(r, 96, 192)).unwrap());
        let v = 4.0 / 3.0 * std::f64::consts::PI * r.powi(3);
        assert!(close(m.volume, v, 1e-3), "{} vs {v}", m.volume);
        assert!(m.center_of_mass.coords.norm() < 1e-12);
        let i = 0.4 * v * r * r;
        for k in 0..3 {
            assert!(close(m.inertia[(k, k)], i, 2e-3), "{}", m.inertia);
        }
        assert!(m.inertia[(0, 1)].abs() < 1e-12 && m.inertia[(1, 2)].abs() < 1e-12);
    }

    #[test]
    fn transformed_matches_recomputation() {
        let mesh = ClosedMesh::new(box_mesh([0.0; 3], [1.0, 2.0, 4.0])).unwrap();
        let iso = Isometry3::from_parts(
            Translation3::new(0.3, 0.2, -1.0),
            UnitQuaternion::from_euler_angles(0.4, 0.1, -0.7),
        );
        let a = MassProperties::of(&mesh).transformed(&iso);
        let b = MassProperties::of(&mesh.transformed(&iso));
        assert!(close(a.volume, b.volume, 1e-12));
        assert!((a.center_of_mass - b.center_of_mass).norm() < 1e-12);
        assert!((a.inertia - b.inertia).norm() < 1e-10);
    }
}
