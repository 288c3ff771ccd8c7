//! The stacking region as exact geometry: where a stone may be, as a signed distance.

use std::sync::Arc;

use cairn_voxel::Shape;
use nalgebra::{Point3, Vector3};

use super::Solid;

/// The solid a structure's stones must stay inside (its boundary B as continuous geometry, without
/// the ground, which is checked on its own).
#[derive(Clone)]
pub struct Region {
    shape: RegionShape,
    convex: bool,
}

/// What a [`Region`] is made of.
#[derive(Clone)]
pub enum RegionShape {
    /// A signed-distance solid (negative inside), exact or the max/min of exact ones, so that it is
    /// 1-Lipschitz.
    Shape(Arc<dyn Shape + Send + Sync>),
    /// The inside of a closed mesh (world frame).
    Mesh(Arc<Solid>),
}

/// A signed-distance solid shrunk by a margin ([`Region::inset`]).
struct Inset {
    inner: Arc<dyn Shape + Send + Sync>,
    margin: f64,
}

impl Shape for Inset {
    fn signed_distance(&self, p: &Point3<f64>) -> f64 {
        self.inner.signed_distance(p) + self.margin
    }

    fn aabb(&self) -> (Point3<f64>, Point3<f64>) {
        self.inner.aabb()
    }
}

impl std::fmt::Debug for Region {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match &self.shape {
            RegionShape::Shape(shape) => write!(f, "Region::Shape({:?})", shape.aabb()),
            RegionShape::Mesh(solid) => write!(f, "Region::Mesh({solid:?})"),
        }
    }
}

impl Region {
    /// A region from its shape.
    pub fn new(shape: RegionShape) -> Region {
        Region { shape, convex: false }
    }

    /// The region of a signed-distance solid.
    pub fn from_shape(shape: impl Shape + Send + 'static) -> Region {
        Region::new(RegionShape::Shape(Arc::new(shape)))
    }

    /// The region of a convex signed-distance solid whose distance outside is exact (a box):
    /// a stone's breach is then found at its vertices, exactly.
    pub fn convex(shape: impl Shape + Send + 'static) -> Region {
        Region { shape: RegionShape::Shape(Arc::new(shape)), convex: true }
    }

    /// The region shrunk by `margin` metres (its points at least `margin` inside this one), for
    /// a signed-distance region; `None` for a mesh region. Its signed distance is this one's plus
    /// `margin`: exact inside, conservative outside, and convex where this one is.
    pub fn inset(&self, margin: f64) -> Option<Region> {
        match &self.shape {
            RegionShape::Shape(shape) => Some(Region {
                shape: RegionShape::Shape(Arc::new(Inset { inner: shape.clone(), margin })),
                convex: self.convex,
            }),
            RegionShape::Mesh(_) => None,
        }
    }

    /// What the region is made of.
    pub fn shape(&self) -> &RegionShape {
        &self.shape
    }

    /// Whether the region was declared convex ([`Region::convex`]).
    pub fn is_convex(&self) -> bool {
        self.convex
    }

    /// Signed distance to the region's surface, metres: negative inside, positive outside (how far
    /// a point is out of the region).
    pub fn signed_distance(&self, p: &Point3<f64>) -> f64 {
        match &self.shape {
            RegionShape::Shape(shape) => shape.signed_distance(p),
            RegionShape::Mesh(solid) => -solid.signed_depth(p).0,
        }
    }

    /// The outward normal at (or near) `p`: the normalised gradient of the signed distance, by
    /// central differences; +z where the gradient vanishes.
    pub fn outward_normal(&self, p: &Point3<f64>) -> Vector3<f64> {
        const H: f64 = 1e-6;
        if let RegionShape::Mesh(solid) = &self.shape {
            // Differences of an `f32` projection would be noise: the direction to the nearest
            // surface point is the normal.
            // Outside the mesh (depth < 0) the normal points away from the nearest point, inside
            // towards it.
            let (depth, nearest) = solid.signed_depth(p);
            let away = p - nearest;
            let norm = away.norm();
            return if norm > 0.0 { away / norm * -depth.signum() } else { Vector3::z() };
        }
        let d =
            |dx: Vector3<f64>| self.signed_distance(&(p + dx)) - self.signed_distance(&(p - dx));
        let g = Vector3::new(d(Vector3::x() * H), d(Vector3::y() * H), d(Vector3::z() * H));
        let norm = g.norm();
        if norm.is_finite() && norm > 0.0 { g / norm } else { Vector3::z() }
    }
}
