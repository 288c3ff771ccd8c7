//! Scalar fields over a grid.

use crate::GridSpec;

/// One `f32` per voxel over a [`GridSpec`], in the linear layout `(i·ny + j)·nz + k`.
///
/// Distance fields ([`crate::distance_field`]) store metres.
#[derive(Clone, Debug, PartialEq)]
pub struct FieldGrid {
    spec: GridSpec,
    values: Vec<f32>,
}

impl FieldGrid {
    /// A field with every voxel set to `fill`.
    pub fn new(spec: GridSpec, fill: f32) -> Self {
        Self { spec, values: vec![fill; spec.n_voxels()] }
    }

    /// Wraps `values` (length `spec.n_voxels()`, linear layout).
    pub(crate) fn from_values(spec: GridSpec, values: Vec<f32>) -> Self {
        debug_assert_eq!(values.len(), spec.n_voxels());
        Self { spec, values }
    }

    /// The grid's geometry.
    pub fn spec(&self) -> &GridSpec {
        &self.spec
    }

    /// Value at voxel `idx`. Panics if `idx` is outside the grid.
    #[inline]
    pub fn get(&self, idx: [usize; 3]) -> f32 {
        assert!((0..3).all(|a| idx[a] < self.spec.dims[a]), "voxel index out of range");
        self.values[self.spec.linear(idx)]
    }

    /// Sets the value at voxel `idx`. Panics if `idx` is outside the grid.
    #[inline]
    pub fn set(&mut self, idx: [usize; 3], value: f32) {
        assert!((0..3).all(|a| idx[a] < self.spec.dims[a]), "voxel index out of range");
        let at = self.spec.linear(idx);
        self.values[at] = value;
    }

    /// All values in linear order `(i·ny + j)·nz + k`.
    pub fn values(&self) -> &[f32] {
        &self.values
    }

    /// All values, mutable, in linear order.
    pub(crate) fn values_mut(&mut self) -> &mut [f32] {
        &mut self.values
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point3;

    #[test]
    fn set_get() {
        let spec = GridSpec::new(Point3::origin(), 1.0, [2, 3, 4]).unwrap();
        let mut f = FieldGrid::new(spec, 1.5);
        f.set([1, 2, 3], -2.0);
        assert_eq!(f.get([1, 2, 3]), -2.0);
        assert_eq!(f.get([0, 0, 0]), 1.5);
        assert_eq!(f.values()[23], -2.0);
    }
}
