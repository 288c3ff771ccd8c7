//! The design space (docs/method.md, "Tensors of the design space"): ground G, boundary B,
//! guiding surface U and their distance fields.

use std::sync::Arc;

use cairn_voxel::{
    BitGrid, FieldGrid, GridSpec, MetricInputs, PreparedFields, VoxelError, Weights,
    dilate_vertical, distance_field, rasterize_trimesh, update_distance_field,
};
use nalgebra::Isometry3;
use rayon::prelude::*;

use crate::mesh::ClosedMesh;

/// The voxel tensors of one planning region, kept up to date as stones are added.
///
/// G holds the ground and every stone placed so far; B is the fixed boundary plus, for layered
/// structures, the current layer's top; U is the guiding surface (possibly empty).
#[derive(Clone, Debug)]
pub struct DesignSpace {
    ground: BitGrid,
    ground_dilated: BitGrid,
    dist_ground: FieldGrid,
    base_boundary: BitGrid,
    boundary: BitGrid,
    dist_boundary: FieldGrid,
    guide: BitGrid,
    dist_guide: Option<FieldGrid>,
    /// [`DesignSpace::free_clearance`], kept up to date with G and B.
    free_clearance: f32,
    /// Per column (`i·ny + j`), the largest `min(d_G, d_B)` in it (0 at least): a stone's
    /// window changes only its columns' ([`DesignSpace::add_stone`]).
    column_clearance: Vec<f32>,
    /// With [`DesignSpace::track_supports`]: per voxel of G, which stone added by
    /// [`DesignSpace::add_stone`] holds it (1 for the first, 2 for the second, …; a later stone
    /// overwrites the voxels it shares), 0 for the initial G (ground and fixed supports).
    labels: Option<Vec<u32>>,
    /// Stones added so far (the last label given).
    n_added: u32,
    /// The placement metrics' pose-independent work on the tensors as they are now
    /// ([`DesignSpace::prepare`]): brought up to date where a stone is added, dropped by a new
    /// boundary.
    prepared: Option<Arc<PreparedFields>>,
}

impl DesignSpace {
    /// Builds the design space from the initial tensors (all on one grid) and computes their
    /// distance fields.
    ///
    /// # Panics
    /// Panics if the three grids do not share one [`GridSpec`]; structures always build them on one.
    pub fn new(ground: BitGrid, boundary: BitGrid, guide: BitGrid) -> DesignSpace {
        assert_eq!(ground.spec(), boundary.spec(), "G and B must share one grid");
        assert_eq!(ground.spec(), guide.spec(), "G and U must share one grid");
        let ground_dilated = dilate_vertical(&ground);
        let dist_ground = distance_field(&ground);
        let dist_boundary = distance_field(&boundary);
        let dist_guide = if guide.is_empty() { None } else { Some(distance_field(&guide)) };
        let column_clearance = column_clearances(&dist_ground, &dist_boundary);
        let free_clearance = column_clearance.iter().copied().fold(0.0, f32::max);
        DesignSpace {
            ground,
            ground_dilated,
            dist_ground,
            base_boundary: boundary.clone(),
            boundary,
            dist_boundary,
            guide,
            dist_guide,
            free_clearance,
            column_clearance,
            labels: None,
            n_added: 0,
            prepared: None,
        }
    }

    /// Does the placement metrics' pose-independent work for `weights` on the tensors as they
    /// are now (the combined proximity field's prefix sums and the dilations of `G | B` and
    /// `G'`, [`PreparedFields`]) and keeps it, so that every search shares it
    /// ([`DesignSpace::prepared`]): [`DesignSpace::add_stone`] recomputes it only in the columns
    /// the stone changed ([`PreparedFields::refresh`]), a new boundary drops it. A design loop's draws between two placements
    /// search the same space: without this each would redo the work (a sixth of the quarter
    /// dome's time). It runs rayon tasks, so it is called before parallel searches, not from
    /// them.
    pub fn prepare(&mut self, weights: &Weights) {
        if self.prepared(weights).is_none() {
            self.prepared = Some(Arc::new(PreparedFields::new(&self.metric_inputs(), weights)));
        }
    }

    /// The work [`DesignSpace::prepare`] kept for `weights`, if the space has not changed since.
    pub fn prepared(&self, weights: &Weights) -> Option<&PreparedFields> {
        self.prepared.as_deref().filter(|fields| fields.matches(self.spec(), weights))
    }

    /// From now on, remembers which added stone holds each voxel of G, so that
    /// [`DesignSpace::support_label`] can tell one support from another (the bonding term,
    /// [`crate::PlacementParams::bond`]). Stones added before are counted with the initial G.
    pub fn track_supports(&mut self) {
        if self.labels.is_none() {
            self.labels = Some(vec![0; self.spec().n_voxels()]);
        }
    }

    /// Which support holds voxel `idx` of G: 0 for the initial G (the ground, fixed supports,
    /// stones added before [`DesignSpace::track_supports`]), `n` for the `n`-th stone added;
    /// `None` when supports are not tracked.
    pub fn support_label(&self, idx: [usize; 3]) -> Option<u32> {
        let labels = self.labels.as_ref()?;
        Some(labels[self.spec().linear(idx)])
    }

    /// The largest distance, metres, from any voxel of the grid to the nearest voxel of G or B
    /// (voxel centre to voxel centre): the radius of the largest ball of free voxels about one
    /// voxel. A stone's kernel fits only where each of its voxels is at least as far from G and B
    /// as it is from the nearest voxel outside the kernel (`Kernel`'s inscribed clearance), so a
    /// kernel whose clearance exceeds this fits nowhere. `f32::INFINITY` when G and B are empty.
    pub fn free_clearance(&self) -> f32 {
        self.free_clearance
    }

    /// The grid all tensors live on.
    pub fn spec(&self) -> &GridSpec {
        self.ground.spec()
    }

    /// G: ground and placed stones.
    pub fn ground(&self) -> &BitGrid {
        &self.ground
    }

    /// B: the boundary in force now (fixed boundary plus any extra, e.g. a layer top).
    pub fn boundary(&self) -> &BitGrid {
        &self.boundary
    }

    /// The fixed boundary without any layer top.
    pub fn base_boundary(&self) -> &BitGrid {
        &self.base_boundary
    }

    /// U: the guiding surface (empty for walls).
    pub fn guide(&self) -> &BitGrid {
        &self.guide
    }

    /// The borrowed inputs of the voxel metrics.
    pub fn metric_inputs(&self) -> MetricInputs<'_> {
        MetricInputs {
            ground: &self.ground,
            boundary: &self.boundary,
            ground_dilated: &self.ground_dilated,
            dist_ground: &self.dist_ground,
            dist_boundary: &self.dist_boundary,
            dist_guide: self.dist_guide.as_ref(),
        }
    }

    /// Adds a stone to G at a world pose (world from the mesh's frame) by rasterizing its mesh there,
    /// then refreshes G' and the distance field of G.
    ///
    /// The distance field is updated around the stone ([`update_distance_field`]: the same
    /// values as recomputing it in full, which cost the quarter dome about 8% of its time).
    ///
    /// Returns the stone's own voxels.
    ///
    /// # Errors
    /// [`VoxelError`] when the posed mesh has a non-finite vertex (a non-finite pose).
    pub fn add_stone(
        &mut self,
        mesh: &ClosedMesh,
        pose: &Isometry3<f64>,
    ) -> Result<BitGrid, VoxelError> {
        let mut stone = BitGrid::new(*self.spec());
        rasterize_trimesh(&mut stone, mesh.vertices(), mesh.triangles(), pose)?;
        self.ground.or_assign(&stone);
        self.n_added += 1;
        if let Some(labels) = self.labels.as_mut() {
            let spec = *stone.spec();
            for idx in stone.iter_ones() {
                labels[spec.linear(idx)] = self.n_added;
            }
        }
        self.ground_dilated = dilate_vertical(&self.ground);
        let window = update_distance_field(&mut self.dist_ground, &stone);
        if let Some((start, end)) = window {
            let [_, ny, nz] = self.spec().dims;
            for i in start[0]..end[0] {
                for j in start[1]..end[1] {
                    let col = i * ny + j;
                    self.column_clearance[col] = column_clearance(
                        &self.dist_ground.values()[col * nz..][..nz],
                        &self.dist_boundary.values()[col * nz..][..nz],
                    );
                }
            }
            self.free_clearance = self.column_clearance.iter().copied().fold(0.0, f32::max);
        }
        // The kept metrics work is brought up to date in the window's columns (G, G' and D_G
        // changed nowhere else), or dropped.
        if let Some((start, end)) = window {
            let mut prepared = self.prepared.take();
            let refreshed = prepared.as_mut().and_then(Arc::get_mut).is_some_and(|fields| {
                fields.refresh(&self.metric_inputs(), start[0]..end[0], start[1]..end[1])
            });
            self.prepared = if refreshed { prepared } else { None };
        }
        Ok(stone)
    }

    /// Replaces the extra boundary (e.g. a layer's top) and recomputes B's distance field.
    ///
    /// `extra` must be on this space's grid; `None` restores the fixed boundary.
    pub fn set_extra_boundary(&mut self, extra: Option<&BitGrid>) {
        self.prepared = None;
        let mut boundary = self.base_boundary.clone();
        if let Some(extra) = extra {
            boundary.or_assign(extra);
        }
        self.dist_boundary = distance_field(&boundary);
        self.boundary = boundary;
        self.column_clearance = column_clearances(&self.dist_ground, &self.dist_boundary);
        self.free_clearance = self.column_clearance.iter().copied().fold(0.0, f32::max);
    }
}

/// Per column of the grid, the largest of `min(d_G, d_B)` in it (0 at least).
fn column_clearances(dist_ground: &FieldGrid, dist_boundary: &FieldGrid) -> Vec<f32> {
    let nz = dist_ground.spec().dims[2];
    dist_ground
        .values()
        .par_chunks(nz)
        .zip(dist_boundary.values().par_chunks(nz))
        .map(|(g, b)| column_clearance(g, b))
        .collect()
}

/// The largest of `min(d_G, d_B)` over one column's values (0 at least).
fn column_clearance(dist_ground: &[f32], dist_boundary: &[f32]) -> f32 {
    dist_ground.iter().zip(dist_boundary).map(|(g, b)| g.min(*b)).fold(0.0, f32::max)
}
