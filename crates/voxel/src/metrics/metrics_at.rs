//! The metrics of one placement, computed directly.

use crate::{HalfMask, Kernel, MetricInputs};

/// The docs/method.md metrics of one kernel at one position (see [`crate::MetricMaps`] for units).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PointMetrics {
    /// O_G, stone voxels in the ground.
    pub o_g: u32,
    /// O_B, stone voxels outside the boundary.
    pub o_b: u32,
    /// P_G, metres.
    pub p_g: f64,
    /// P_B, metres.
    pub p_b: f64,
    /// P_U, metres; `None` without a guide.
    pub p_u: Option<f64>,
    /// C_M for Left, Right, Front, Back ([`HalfMask::ALL`] order), voxels.
    pub contact: [u32; 4],
}

/// The metrics of `kernel` placed at grid voxel `position` (kernel voxel u on grid voxel
/// position + u), summed directly over the kernel's voxels. `None` when the kernel does not fit
/// inside the grid there (such a placement is infeasible).
///
/// # Panics
/// If the tensors of `inputs` are not all on the same [`crate::GridSpec`].
pub fn metrics_at(
    inputs: &MetricInputs,
    kernel: &Kernel,
    position: [usize; 3],
) -> Option<PointMetrics> {
    let spec = inputs.checked_spec();
    let kd = kernel.dims();
    if (0..3).any(|a| position[a].checked_add(kd[a]).is_none_or(|e| e > spec.dims[a])) {
        return None;
    }
    let mut m = PointMetrics {
        o_g: 0,
        o_b: 0,
        p_g: 0.0,
        p_b: 0.0,
        p_u: inputs.dist_guide.map(|_| 0.0),
        contact: [0; 4],
    };
    for u in kernel.iter_ones() {
        let v = [0, 1, 2].map(|a| position[a] + u[a]);
        m.o_g += u32::from(inputs.ground.get(v));
        m.o_b += u32::from(inputs.boundary.get(v));
        m.p_g += f64::from(inputs.dist_ground.get(v));
        m.p_b += f64::from(inputs.dist_boundary.get(v));
        if let (Some(p), Some(d)) = (&mut m.p_u, inputs.dist_guide) {
            *p += f64::from(d.get(v));
        }
        if inputs.ground_dilated.get(v) {
            for (c, mask) in m.contact.iter_mut().zip(HalfMask::ALL) {
                *c += u32::from(mask.keeps(u[0], u[1], kd[0], kd[1]));
            }
        }
    }
    Some(m)
}
