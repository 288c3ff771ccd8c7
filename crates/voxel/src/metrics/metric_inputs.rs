//! The design-space tensors the metrics read.

use crate::{BitGrid, FieldGrid, GridSpec, Kernel};

/// The design space of one placement step, all on the same [`GridSpec`].
///
/// Build `ground_dilated` with [`crate::dilate_vertical`]`(ground)` and the distance fields with
/// [`crate::distance_field`] (metres).
#[derive(Clone, Copy, Debug)]
pub struct MetricInputs<'a> {
    /// G: voxels below the ground surface or occupied by placed stones.
    pub ground: &'a BitGrid,
    /// B: voxels outside the allowed stacking region.
    pub boundary: &'a BitGrid,
    /// G' = dilate_vertical(G), used by the contact metric.
    pub ground_dilated: &'a BitGrid,
    /// D_G, distance to the nearest ground voxel, metres.
    pub dist_ground: &'a FieldGrid,
    /// D_B, distance to the nearest boundary voxel, metres.
    pub dist_boundary: &'a FieldGrid,
    /// D_U, distance to the nearest guiding-surface voxel, metres; `None` when U is empty.
    pub dist_guide: Option<&'a FieldGrid>,
}

impl MetricInputs<'_> {
    /// The common spec. Panics if the tensors are not all on the same spec.
    pub(crate) fn checked_spec(&self) -> GridSpec {
        let spec = *self.ground.spec();
        assert!(
            *self.boundary.spec() == spec
                && *self.ground_dilated.spec() == spec
                && *self.dist_ground.spec() == spec
                && *self.dist_boundary.spec() == spec
                && self.dist_guide.is_none_or(|u| *u.spec() == spec),
            "MetricInputs: all tensors must share one GridSpec"
        );
        spec
    }
}

/// Number of positions per axis at which `kernel` fits inside a grid of `dims` (0 on an axis where
/// it does not fit).
pub(crate) fn position_dims(dims: [usize; 3], kernel: &Kernel) -> [usize; 3] {
    let k = kernel.dims();
    [0, 1, 2].map(|a| (dims[a] + 1).saturating_sub(k[a]))
}
