//! Building a rapier world from cairn's ground and stones, with every engine setting chosen here.

use std::collections::HashMap;
use std::sync::{Mutex, OnceLock, PoisonError};

use nalgebra::{Isometry3, Point3, Translation3, Vector3};
use parry3d::transformation::vhacd::VHACDParameters;
use rapier3d::dynamics::{
    CoefficientCombineRule, FrictionModel as RapierFrictionModel, IntegrationParameters,
    RigidBodyBuilder, RigidBodyHandle,
};
use rapier3d::geometry::{ColliderBuilder, ColliderHandle, SharedShape, TriMeshFlags};
use rapier3d::math::{Pose, Vector};
use rapier3d::pipeline::PhysicsWorld;

use cairn_planner::{Aabb, Formwork, Ground, PlacedStone, SettleError, Stone};

use crate::config::{ColliderMode, FrictionModel, PhysicsConfig};
use crate::convert::{
    aabb_from_rapier, mass_properties_to_rapier, point_to_rapier, pose_from_rapier, pose_to_rapier,
    vector_to_rapier,
};

/// Rapier's `length_unit`: the typical size of the simulated objects, metres.
///
/// Rapier's tolerances are tuned for objects about 1 m large; stones are 0.05–0.35 m, so every
/// length tolerance below is scaled by 0.1.
const LENGTH_UNIT: f32 = 0.1;
/// Penetration slop, in units of [`LENGTH_UNIT`]: 0.5 mm (rapier's default would be 5 mm).
const NORMALIZED_ALLOWED_LINEAR_ERROR: f32 = 0.005;
/// Speculative-contact distance, in units of [`LENGTH_UNIT`]: 5 mm. Larger than rapier's scaled
/// default (2 mm) so that a stone released up to a few millimetres above its support (one voxel
/// of the planner is 1 cm) gets its contacts before it arrives, at ≤ 0.5 m/s per 10 ms step.
const NORMALIZED_PREDICTION_DISTANCE: f32 = 0.05;

/// A rapier world with everything of one check in it.
///
/// Rapier works in `f32`, whose resolution is 6 cm a thousand kilometres from its origin, so the
/// world is simulated relative to `origin` (cairn's world point that is rapier's zero): every
/// pose and point goes in as `p − origin` and comes out as `origin + p`, both in `f64`.
pub(crate) struct Scene {
    pub(crate) world: PhysicsWorld,
    /// Cairn's world coordinates of rapier's origin, metres.
    origin: Vector3<f64>,
}

impl Scene {
    /// An empty world configured from `config`: gravity, step and solver settings; its origin is
    /// the world's.
    pub(crate) fn new(config: &PhysicsConfig) -> Scene {
        Scene::with_origin(config, Vector3::zeros())
    }

    /// As [`Scene::new`], simulated relative to `origin` (world coordinates, metres).
    pub(crate) fn with_origin(config: &PhysicsConfig, origin: Vector3<f64>) -> Scene {
        let mut world = PhysicsWorld::new();
        world.gravity = Vector::new(0.0, 0.0, -(config.gravity as f32));
        world.integration_parameters = integration_parameters(config);
        Scene { world, origin }
    }

    /// A world pose (world from canonical frame) as rapier's pose, relative to the origin.
    fn pose_in(&self, iso: &Isometry3<f64>) -> Pose {
        pose_to_rapier(&(Translation3::from(-self.origin) * iso))
    }

    /// A world point as rapier's, relative to the origin.
    fn point_in(&self, p: &Point3<f64>) -> Vector {
        point_to_rapier(&(p - self.origin))
    }

    /// A rapier pose as a world pose (world from canonical frame).
    pub(crate) fn pose_out(&self, pose: &Pose) -> Isometry3<f64> {
        Translation3::from(self.origin) * pose_from_rapier(pose)
    }

    /// The distance within which rapier creates (speculative) contacts, metres.
    pub(crate) fn prediction_distance(&self) -> f64 {
        f64::from(self.world.integration_parameters.prediction_distance())
    }

    /// Adds the ground plane, the fixed ground meshes and the formwork (if any); returns the
    /// formwork's colliders, so that it can be struck ([`Scene::remove_colliders`]).
    ///
    /// # Errors
    /// [`SettleError::Engine`] when a ground mesh cannot become a triangle-mesh collider, or a
    /// formwork wall or solid is degenerate.
    pub(crate) fn add_ground(
        &mut self,
        ground: &Ground,
        config: &PhysicsConfig,
    ) -> Result<Vec<ColliderHandle>, SettleError> {
        if let Some(plane_z) = ground.plane_z {
            // A half-space is exact for an infinite floor: no box edge a stone could slide off,
            // no thin slab it could tunnel through.
            let collider =
                material(ColliderBuilder::new(SharedShape::halfspace(Vector::Z)), config)
                    .translation(Vector::new(0.0, 0.0, (plane_z - self.origin.z) as f32));
            self.world.colliders.insert(collider);
        }
        for (mesh_idx, mesh) in ground.meshes.iter().enumerate() {
            let vertices: Vec<Vector> = mesh.vertices().iter().map(|p| self.point_in(p)).collect();
            let triangles: Vec<[u32; 3]> = mesh.triangles().to_vec();
            // The ground meshes are closed and wound counter-clockwise seen from outside:
            // `ORIENTED` lets rapier push a penetrating stone out on the correct side, and
            // `FIX_INTERNAL_EDGES` stops a stone from catching on the seams between triangles.
            let flags = TriMeshFlags::ORIENTED | TriMeshFlags::FIX_INTERNAL_EDGES;
            let shape = SharedShape::trimesh_with_flags(vertices, triangles, flags)
                .map_err(|err| SettleError::Engine(format!("ground mesh {mesh_idx}: {err}")))?;
            self.world.colliders.insert(material(ColliderBuilder::new(shape), config));
        }
        match &ground.formwork {
            Some(formwork) => self.add_formwork(formwork, config),
            None => Ok(Vec::new()),
        }
    }

    /// Adds the formwork as fixed colliders: each wall a half-space (exact for an infinite flat
    /// form), each solid the convex hull of its vertices.
    fn add_formwork(
        &mut self,
        formwork: &Formwork,
        config: &PhysicsConfig,
    ) -> Result<Vec<ColliderHandle>, SettleError> {
        let mut handles = Vec::with_capacity(formwork.walls.len() + formwork.solids.len());
        for (wall_idx, wall) in formwork.walls.iter().enumerate() {
            let normal = vector_to_rapier(&wall.normal);
            if !(normal.is_finite() && wall.point.iter().all(|x| x.is_finite())) {
                return Err(SettleError::Engine(format!(
                    "formwork wall {wall_idx}: non-finite plane {wall:?}"
                )));
            }
            let collider =
                material(ColliderBuilder::new(SharedShape::halfspace(normal.normalize())), config)
                    .translation(self.point_in(&wall.point));
            handles.push(self.world.colliders.insert(collider));
        }
        for (solid_idx, solid) in formwork.solids.iter().enumerate() {
            let vertices: Vec<Vector> = solid.vertices().iter().map(|p| self.point_in(p)).collect();
            let shape = hull_shape(&vertices).ok_or_else(|| {
                SettleError::Engine(format!(
                    "formwork solid {solid_idx}: the convex hull of its vertices is degenerate"
                ))
            })?;
            handles
                .push(self.world.colliders.insert(material(ColliderBuilder::new(shape), config)));
        }
        Ok(handles)
    }

    /// Removes fixed colliders (strikes the formwork); the stones touching them wake up.
    pub(crate) fn remove_colliders(&mut self, handles: &[ColliderHandle]) {
        for handle in handles {
            self.world.remove_collider(*handle);
        }
    }

    /// Adds a stone held in place (a collider without a body, which rapier treats as fixed).
    pub(crate) fn add_fixed_stone(
        &mut self,
        placed: &PlacedStone<'_>,
        shape: SharedShape,
        config: &PhysicsConfig,
    ) {
        let collider =
            material(ColliderBuilder::new(shape), config).position(self.pose_in(&placed.pose));
        self.world.colliders.insert(collider);
    }

    /// Adds a free stone at its pose, at rest, and returns its body.
    ///
    /// The body frame is the stone's canonical frame, so the body pose is the stone's
    /// world-from-canonical pose. Its mass properties are `density × MassProperties` of the
    /// closed mesh, set explicitly: rapier does not recompute them from the collider.
    ///
    /// # Errors
    /// [`SettleError::Collider`] when the stone's mass properties are degenerate.
    pub(crate) fn add_dynamic_stone(
        &mut self,
        placed: &PlacedStone<'_>,
        shape: SharedShape,
        config: &PhysicsConfig,
    ) -> Result<RigidBodyHandle, SettleError> {
        let stone = placed.stone;
        let mass = mass_properties_to_rapier(&stone.mass, config.density).ok_or_else(|| {
            SettleError::Collider {
                stone: stone.id,
                reason: format!("degenerate mass properties {:?}", stone.mass),
            }
        })?;
        // Sleeping is off: a slowly toppling or creeping stone must never be frozen before the
        // verdict is taken. Damping stays at rapier's 0, so nothing but friction stops a stone.
        let body = RigidBodyBuilder::dynamic().pose(self.pose_in(&placed.pose)).can_sleep(false);
        let handle = self.world.bodies.insert(body);
        let collider = material(ColliderBuilder::new(shape), config).mass_properties(mass);
        self.world.colliders.insert_with_parent(collider, handle, &mut self.world.bodies);
        Ok(handle)
    }

    /// Advances the world by one step of `config.dt`.
    ///
    /// # Errors
    /// [`SettleError::Engine`] when rapier quarantined a body whose state became non-finite.
    pub(crate) fn step(&mut self) -> Result<(), SettleError> {
        self.world.step();
        let quarantine = self.world.quarantine();
        if quarantine.is_empty() {
            Ok(())
        } else {
            Err(SettleError::Engine(format!(
                "rapier quarantined {} bodies and {} colliders with non-finite state",
                quarantine.bodies().len(),
                quarantine.colliders().len()
            )))
        }
    }

    /// The world-space bounding box of the colliders of `body`, metres.
    pub(crate) fn body_aabb(&self, body: RigidBodyHandle) -> Option<Aabb> {
        let rb = &self.world.bodies[body];
        rb.colliders()
            .iter()
            .map(|h| aabb_from_rapier(&self.world.colliders[*h].compute_aabb()))
            .reduce(|a, b| Aabb { min: a.min.inf(&b.min), max: a.max.sup(&b.max) })
            .map(|a| Aabb { min: a.min + self.origin, max: a.max + self.origin })
    }
}

/// The collider shape of a stone in its canonical frame.
///
/// Shapes are kept for the life of the process, keyed by the mesh itself (the exact `f32`
/// vertices rapier receives, with the triangles for a decomposition) and the mode: the design
/// loop checks every new stone against its fixed neighbours, and building their hulls again in
/// every call was most of the local check's time. A hull depends only on its key, so a kept
/// shape is the shape that would be built again.
///
/// # Errors
/// [`SettleError::Collider`] when the hull or decomposition cannot be built.
pub(crate) fn stone_shape(stone: &Stone, mode: ColliderMode) -> Result<SharedShape, SettleError> {
    let vertices: Vec<Vector> = stone.mesh.vertices().iter().map(point_to_rapier).collect();
    let triangles: Vec<[u32; 3]> = match mode {
        ColliderMode::ConvexHull => Vec::new(),
        ColliderMode::ConvexDecomposition => stone.mesh.triangles().to_vec(),
    };
    let key = ShapeKey {
        decomposition: mode == ColliderMode::ConvexDecomposition,
        vertices: vertices
            .iter()
            .flat_map(|v| [v.x.to_bits(), v.y.to_bits(), v.z.to_bits()])
            .collect(),
        triangles: triangles.iter().flatten().copied().collect(),
    };
    let cache = SHAPES.get_or_init(|| Mutex::new(HashMap::new()));
    if let Some(shape) = cache.lock().unwrap_or_else(PoisonError::into_inner).get(&key) {
        return Ok(shape.clone());
    }
    let shape = match mode {
        // A hull parry can collide ([`crate::hull`]): parry's own where it is sound, else one
        // from spaced-out vertices (smooth, densely meshed stones).
        ColliderMode::ConvexHull => hull_shape(&vertices).ok_or_else(|| SettleError::Collider {
            stone: stone.id,
            reason: "no sound convex hull of the mesh vertices (degenerate)".to_string(),
        })?,
        ColliderMode::ConvexDecomposition => SharedShape::convex_decomposition_with_params(
            &vertices,
            &triangles,
            &VHACDParameters { resolution: DECOMPOSITION_RESOLUTION, ..VHACDParameters::default() },
        ),
    };
    cache.lock().unwrap_or_else(PoisonError::into_inner).insert(key, shape.clone());
    Ok(shape)
}

/// The resolution of the voxel grid of the V-HACD convex decomposition (parry's default is 64). At 64 the decomposition of one scanned limestone took
/// 0.19 s, at 32 0.05 s, with as many parts (median 11 against 12), and a wall planned on either
/// leaves as few stones hanging above their real supports (`benches/RESULTS.md`, "stones that
/// would fall when let go").
pub const DECOMPOSITION_RESOLUTION: u32 = 32;

/// Builds the collider shapes of `stones` for `mode` ahead of their first use, in parallel (each
/// is kept for the process): a planning run then does not build them one at a time as its
/// local checks first meet each stone. A stone whose shape cannot be built is skipped here; its
/// first use reports the error as before. The shapes, and so every verdict, are the same.
pub fn prepare_colliders(stones: &[Stone], mode: ColliderMode) {
    use rayon::prelude::*;
    stones.par_iter().for_each(|stone| {
        let _ = stone_shape(stone, mode);
    });
}

/// The collider of the convex hull of `vertices` ([`crate::hull::triangulated_hull`]), with
/// support points found by climbing ([`crate::climb`]) where the hull's triangulation joins
/// every point; `None` when no sound hull exists.
fn hull_shape(vertices: &[Vector]) -> Option<SharedShape> {
    let (poly, triangles, _) = crate::hull::triangulated_hull(vertices)?;
    Some(match crate::climb::ClimbingHull::new(poly, &triangles) {
        Ok(hull) => SharedShape::new(hull),
        Err(poly) => SharedShape::new(*poly),
    })
}

/// What a collider shape is built from: the bits of the `f32` vertices, and the triangles for a
/// decomposition (empty for a hull).
#[derive(PartialEq, Eq, Hash)]
struct ShapeKey {
    decomposition: bool,
    vertices: Vec<u32>,
    triangles: Vec<u32>,
}

/// The shapes built so far ([`stone_shape`]).
static SHAPES: OnceLock<Mutex<HashMap<ShapeKey, SharedShape>>> = OnceLock::new();

/// Rapier's integration parameters for cairn, from `config`.
///
/// Every departure from rapier's (game-oriented) defaults is explained inline.
fn integration_parameters(config: &PhysicsConfig) -> IntegrationParameters {
    IntegrationParameters {
        dt: config.dt as f32,
        // Substeps and inner iterations: stacks of stones need more than a game's 4 × 1.
        num_solver_iterations: config.solver_substeps,
        num_internal_pgs_iterations: config.pgs_iterations,
        length_unit: LENGTH_UNIT,
        normalized_allowed_linear_error: NORMALIZED_ALLOWED_LINEAR_ERROR,
        normalized_prediction_distance: NORMALIZED_PREDICTION_DISTANCE,
        // See `FrictionModel` in the config: rapier's per-point model under-delivers friction.
        friction_model: match config.friction_model {
            FrictionModel::Manifold => RapierFrictionModel::Simplified,
            FrictionModel::PerContact => RapierFrictionModel::Coulomb,
        },
        // Contact recycling reuses contact points while a pair moves less than a few
        // millimetres and turns less than ~11°; a toppling stone pivots on an edge whose
        // contacts must be recomputed every step, so it is off.
        contact_recycling: false,
        // Everything else keeps rapier's defaults: soft contacts at 30 Hz (60 Hz against fixed
        // bodies) with damping ratio 10, warm starting, friction only in the unbiased pass
        // (load-bearing for tall stacks), contact clustering, one CCD substep for fast bodies.
        ..IntegrationParameters::default()
    }
}

/// Sets the contact material shared by every collider: friction and restitution from `config`,
/// combined by averaging (every collider has the same values, so the rule is moot).
fn material(builder: ColliderBuilder, config: &PhysicsConfig) -> ColliderBuilder {
    builder
        .friction(config.friction as f32)
        .friction_combine_rule(CoefficientCombineRule::Average)
        .restitution(config.restitution as f32)
        .restitution_combine_rule(CoefficientCombineRule::Average)
}
