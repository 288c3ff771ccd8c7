//! The discrete poses a stone is tried in (docs/method.md, "Poses").
//!
//! A stone's mesh is stored in its canonical frame (shortest principal dimension along z, centre of
//! mass at the origin), so a pose is only a rotation of that frame about the centre of mass: a yaw
//! about the vertical axis, optionally preceded by a flip (180° about the horizontal x axis).

use std::f64::consts::PI;

use nalgebra::{UnitQuaternion, Vector3};

/// The paper's number of yaw steps (docs/method.md, "Poses"): 12 rotations of 30° about z, each
/// with and without a flip, give 24 poses.
pub const DEFAULT_YAW_STEPS: usize = 12;

/// The rotation of pose `index` out of `2·n_yaw` (canonical frame → posed frame, about the centre
/// of mass).
///
/// Pose `p` turns the stone by `(p % n_yaw)·360°/n_yaw` about +z; poses `p ≥ n_yaw` are first
/// flipped by 180° about +x (the stone upside down), then turned by the same yaw. Returns `None`
/// when `n_yaw` is zero or `index ≥ 2·n_yaw`.
#[must_use]
pub fn pose_rotation(n_yaw: usize, index: usize) -> Option<UnitQuaternion<f64>> {
    if n_yaw == 0 || index >= 2 * n_yaw {
        return None;
    }
    let yaw = 2.0 * PI * (index % n_yaw) as f64 / n_yaw as f64;
    let turn = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw);
    Some(if index >= n_yaw {
        turn * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), PI)
    } else {
        turn
    })
}

/// All `2·n_yaw` pose rotations, in pose index order (see [`pose_rotation`]); empty for
/// `n_yaw = 0`. With [`DEFAULT_YAW_STEPS`] this gives the paper's 24 poses.
#[must_use]
pub fn pose_rotations(n_yaw: usize) -> Vec<UnitQuaternion<f64>> {
    (0..2 * n_yaw).filter_map(|p| pose_rotation(n_yaw, p)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn twenty_four_distinct_poses_keep_z_vertical() {
        let poses = pose_rotations(DEFAULT_YAW_STEPS);
        assert_eq!(poses.len(), 24);
        for (i, a) in poses.iter().enumerate() {
            let z = a * Vector3::z();
            let expected = if i < 12 { 1.0 } else { -1.0 };
            assert!((z - Vector3::z() * expected).norm() < 1e-12, "pose {i}: {z}");
            for b in &poses[i + 1..] {
                assert!(a.angle_to(b) > 1e-6, "pose {i} repeated");
            }
        }
        assert!(poses[0].angle() < 1e-15);
        // Pose 1 is a 30° yaw; pose 12 is the flip alone.
        assert!((poses[1].angle() - PI / 6.0).abs() < 1e-12);
        let x = poses[1] * Vector3::x();
        assert!((x - Vector3::new(0.5f64.sqrt() * 1.5f64.sqrt(), 0.5, 0.0)).norm() < 1e-12);
        assert!((poses[12] * Vector3::y() + Vector3::y()).norm() < 1e-12);
        // Flip first, then yaw.
        let p13 = poses[13];
        let expected = poses[1] * poses[12];
        assert!(p13.angle_to(&expected) < 1e-12);
    }

    #[test]
    fn out_of_range() {
        assert!(pose_rotations(0).is_empty());
        assert!(pose_rotation(12, 24).is_none());
        assert_eq!(pose_rotations(1).len(), 2);
    }
}
