//! The local physical check: one new stone released onto fixed supports (docs/method.md, design
//! loop step 3).

use std::sync::atomic::{AtomicBool, Ordering};

use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use rapier3d::dynamics::RigidBodyHandle;
use rapier3d::geometry::SharedShape;

use cairn_planner::{Aabb, FreeVerdict, Ground, LocalVerdict, PlacedStone, SettleError, Settler};

use crate::config::PhysicsConfig;
use crate::convert::{pose_from_rapier, rotation_from_rapier, vector_from_rapier};
use crate::give_up::{GiveUp, Outlook};
use crate::scene::{Scene, stone_shape};

/// Slack added to the vertex bounding box of a fixed stone when deciding whether it is near the
/// new stone, metres: covers `f32` rounding and convex-decomposition parts that bulge slightly
/// beyond the mesh.
const FIXED_AABB_SLACK: f64 = 0.002;
/// Each restart of the local check multiplies the neighbourhood margin by this.
const MARGIN_GROWTH: f64 = 4.0;
/// After this many restarts the local check takes every fixed stone (5 cm · 4⁴ = 12.8 m).
const MAX_RESTARTS: usize = 4;

/// How far, in displacement limits, a stone may get in [`Settler::stands_free`] and
/// [`Settler::settle_with_supports`] before the check gives the structure up as fallen
/// ([`crate::settle_structure_until`]).
pub const GIVE_UP_FACTOR: f64 = 3.0;

/// The rapier implementation of [`Settler`].
///
/// [`Settler::settle_one`] builds a fresh world for every call (only the collider shapes of the
/// stones' meshes are kept between calls):
/// the ground plane as a fixed half-space, the ground meshes as fixed triangle meshes, the
/// formwork when the ground has one (walls as fixed half-spaces, solids as fixed convex hulls;
/// like the ground it is always in the world, whatever the neighbourhood), the fixed
/// stones near the new stone as fixed convex colliders, and the new stone as a dynamic body with
/// `density × MassProperties` of its closed mesh. It then simulates `duration` seconds at `dt`
/// and judges the stone stable iff its final speed is below `local_max_speed`, the angle
/// between its initial and final orientations is below `local_max_rotation_deg` **and** its centre
/// of mass moved less than `local_max_displacement`.
///
/// # Neighbourhood
/// Only fixed stones whose bounding box comes within `neighbourhood_margin` of the new stone's
/// initial bounding box take part. This never changes a verdict: after every step the new
/// stone's bounding box, grown by the contact prediction distance and by twice the distance it
/// can travel in the next step, must stay inside the initial box grown by the margin. Every
/// omitted stone lies entirely outside that region, so it cannot have touched the new stone.
/// If the stone leaves the region, the simulation restarts from the beginning with a margin
/// four times as large, and after four restarts with every fixed stone and no region. A stone
/// that stays put (the common case in the design loop) is therefore simulated once with a
/// handful of neighbours; one that falls pays for a few short aborted runs.
///
/// # Early stop
/// The local check has none: a stone at rest in a soft-contact simulation can still creep or
/// start to tip, so no early-rest criterion is provably verdict-preserving, and its
/// `simulated_s` is always `duration`. The assembly mode's release check and global checks do
/// stop early where their end is plain ([`Settler::settle_with_supports`],
/// [`crate::settle_structure_until`]): they are many, and the global check of a structure that
/// stands always runs to the end.
#[derive(Clone, Debug, Default)]
pub struct RapierSettler {
    /// Simulation parameters and verdict limits.
    pub config: PhysicsConfig,
}

impl Settler for RapierSettler {
    fn settle_one(
        &self,
        ground: &Ground,
        fixed: &[PlacedStone<'_>],
        new: PlacedStone<'_>,
    ) -> Result<LocalVerdict, SettleError> {
        self.local_check(ground, fixed, None, new, None)?.ok_or_else(never_abandoned)
    }

    fn settle_one_with_boxes(
        &self,
        ground: &Ground,
        fixed: &[PlacedStone<'_>],
        fixed_boxes: &[Aabb],
        new: PlacedStone<'_>,
    ) -> Result<LocalVerdict, SettleError> {
        check_boxes(fixed, fixed_boxes)?;
        self.local_check(ground, fixed, Some(fixed_boxes), new, None)?.ok_or_else(never_abandoned)
    }

    fn settle_one_unless(
        &self,
        ground: &Ground,
        fixed: &[PlacedStone<'_>],
        fixed_boxes: &[Aabb],
        new: PlacedStone<'_>,
        abandon: &AtomicBool,
    ) -> Result<Option<LocalVerdict>, SettleError> {
        check_boxes(fixed, fixed_boxes)?;
        self.local_check(ground, fixed, Some(fixed_boxes), new, Some(abandon))
    }

    /// The new stone and the released stones free, every other stone that comes within the local
    /// check's neighbourhood margin of them held (one farther cannot meet a free stone before it
    /// has moved past every limit), for the local check's duration. Each free stone must end
    /// within the global check's speed and displacement limits, as the finished structure will be
    /// judged. The check gives up (the verdict "falls") on a free stone as
    /// [`crate::settle_structure_until`] does, with [`GIVE_UP_FACTOR`] displacement limits, and
    /// ends early with "stands" once every free stone has been at rest for 0.5 s (moved at most
    /// 1 mm) where even that pace would keep it within the limit to the end, every speed within
    /// the limit: not a proof that it stands, but the global check that follows a release
    /// that stands runs to the end for a structure that stands.
    fn settle_with_supports(
        &self,
        ground: &Ground,
        fixed: &[PlacedStone<'_>],
        released: &[usize],
        new: PlacedStone<'_>,
    ) -> Result<bool, SettleError> {
        let config = &self.config;
        config.validate().map_err(|err| SettleError::Engine(err.to_string()))?;
        // Every stone that can touch a free one within the margin is held: the box of the free
        // stones, loosened by the local check's neighbourhood margin.
        let mut region = new.stone.world_aabb(&new.pose);
        for &idx in released {
            let b = fixed[idx].stone.world_aabb(&fixed[idx].pose);
            region = Aabb { min: region.min.inf(&b.min), max: region.max.sup(&b.max) };
        }
        let region = region.loosened(config.neighbourhood_margin);
        let mut scene = Scene::new(config);
        scene.add_ground(ground, config)?;
        let mut free = vec![scene.add_dynamic_stone(
            &new,
            stone_shape(new.stone, config.collider)?,
            config,
        )?];
        for (idx, placed) in fixed.iter().enumerate() {
            if released.contains(&idx) {
                free.push(scene.add_dynamic_stone(
                    placed,
                    stone_shape(placed.stone, config.collider)?,
                    config,
                )?);
            } else if reaches(placed, &mut None, &region) {
                scene.add_fixed_stone(placed, stone_shape(placed.stone, config.collider)?, config);
            }
        }
        let initial: Vec<Vector3<f64>> = free
            .iter()
            .map(|&body| vector_from_rapier(scene.world.bodies[body].center_of_mass()))
            .collect();
        let n_steps = config.n_steps();
        let far = GIVE_UP_FACTOR * config.global_max_displacement;
        let end_s = n_steps as f64 * config.dt;
        let mut watch = GiveUp::new(config.global_max_displacement, far, config.dt, end_s);
        let mut coms = initial.clone();
        for step in 1..=n_steps {
            scene.step()?;
            for (com, &body) in coms.iter_mut().zip(&free) {
                *com = vector_from_rapier(scene.world.bodies[body].center_of_mass());
            }
            match watch.watch(step as u64, step as f64 * config.dt, &coms, &initial) {
                Some(Outlook::Falls) => return Ok(false),
                // Every free stone at rest within the limits: the global check, which runs to
                // the end for a structure that stands, is the arbiter.
                Some(Outlook::Stays) if speeds_within(&scene, &free, config) => return Ok(true),
                _ => {}
            }
        }
        Ok(speeds_within(&scene, &free, config)
            && free.iter().zip(&initial).all(|(&body, com)| {
                let rb = &scene.world.bodies[body];
                (vector_from_rapier(rb.center_of_mass()) - com).norm()
                    < config.global_max_displacement
            }))
    }

    fn stands_free(
        &self,
        ground: &Ground,
        stones: &[PlacedStone<'_>],
    ) -> Result<Option<FreeVerdict>, SettleError> {
        // A stone three times the displacement limit from its start (6 cm at the defaults) does
        // not come back within it: the check gives up there, most of a collapse's steps early.
        self.free_verdict(
            ground,
            stones,
            Some(GIVE_UP_FACTOR * self.config.global_max_displacement),
        )
    }

    fn stands_free_to_the_end(
        &self,
        ground: &Ground,
        stones: &[PlacedStone<'_>],
    ) -> Result<Option<FreeVerdict>, SettleError> {
        self.free_verdict(ground, stones, None)
    }
}

impl RapierSettler {
    /// [`Settler::settle_one`], with the fixed stones' boxes when the caller has them; `None`
    /// once `abandon` is set (watched at every step).
    fn local_check(
        &self,
        ground: &Ground,
        fixed: &[PlacedStone<'_>],
        fixed_boxes: Option<&[Aabb]>,
        new: PlacedStone<'_>,
        abandon: Option<&AtomicBool>,
    ) -> Result<Option<LocalVerdict>, SettleError> {
        let config = &self.config;
        config.validate().map_err(|err| SettleError::Engine(err.to_string()))?;
        let new_shape = stone_shape(new.stone, config.collider)?;
        let new_aabb = new.stone.world_aabb(&new.pose);
        // The fixed stones' boxes: the caller's, or computed for those whose bound reaches a
        // region.
        let mut fixed_aabbs: Vec<Option<Aabb>> = match fixed_boxes {
            Some(boxes) => boxes.iter().map(|b| Some(b.loosened(FIXED_AABB_SLACK))).collect(),
            None => vec![None; fixed.len()],
        };
        // Shapes of fixed stones, built on first use and kept across restarts of this call.
        let mut fixed_shapes: Vec<Option<SharedShape>> = vec![None; fixed.len()];
        let mut margin = config.neighbourhood_margin;
        let mut restart_idx = 0;
        loop {
            let region = new_aabb.loosened(margin);
            let mut selected: Vec<usize> = (0..fixed.len())
                .filter(|&idx| reaches(&fixed[idx], &mut fixed_aabbs[idx], &region))
                .collect();
            // The last resort takes every fixed stone, so the loop ends even for stones whose
            // boxes are not finite (rapier then reports them as an engine error).
            if restart_idx == MAX_RESTARTS {
                selected = (0..fixed.len()).collect();
            }
            let guard = (selected.len() < fixed.len()).then_some(region);
            let mut scene = Scene::new(config);
            scene.add_ground(ground, config)?;
            for &idx in &selected {
                let shape = match &fixed_shapes[idx] {
                    Some(shape) => shape.clone(),
                    None => {
                        let shape = stone_shape(fixed[idx].stone, config.collider)?;
                        fixed_shapes[idx] = Some(shape.clone());
                        shape
                    }
                };
                scene.add_fixed_stone(&fixed[idx], shape, config);
            }
            let complete = guard.is_none();
            match simulate(scene, &new, new_shape.clone(), guard, config, abandon)? {
                Simulated::Verdict(verdict) => return Ok(Some(verdict)),
                Simulated::Abandoned => return Ok(None),
                // Without a guard `simulate` always ends with a verdict.
                Simulated::LeftGuard if complete => {
                    return Err(SettleError::Engine(
                        "the local check left a neighbourhood it did not have".to_string(),
                    ));
                }
                Simulated::LeftGuard => {
                    margin *= MARGIN_GROWTH;
                    restart_idx += 1;
                }
            }
        }
    }
}

impl RapierSettler {
    /// The global check of `stones`, given up as [`crate::settle_structure_until`] gives up with
    /// `give_up` metres; `None`: never ([`crate::settle_structure`]).
    fn free_verdict(
        &self,
        ground: &Ground,
        stones: &[PlacedStone<'_>],
        give_up: Option<f64>,
    ) -> Result<Option<FreeVerdict>, SettleError> {
        let report = match give_up {
            Some(far) => {
                crate::settle_structure_until(ground, stones, &self.config, &mut |_| {}, far)?
            }
            None => crate::settle_structure(ground, stones, &self.config, &mut |_| {})?,
        };
        let worst = (0..report.stones.len()).max_by(|&a, &b| {
            report.stones[a].displacement.total_cmp(&report.stones[b].displacement)
        });
        Ok(Some(FreeVerdict {
            stands: report.stands,
            max_displacement: worst.map_or(0.0, |n| report.stones[n].displacement),
            max_speed: report.stones.iter().map(|s| s.final_speed).fold(0.0, f64::max),
            worst,
            settled: report.stones.iter().map(|s| s.settled_pose).collect(),
        }))
    }
}

/// Whether the fixed stone `placed`'s bounding box, loosened by [`FIXED_AABB_SLACK`], meets
/// `region`: the box in `aabb` when it is there, else computed (and kept in `aabb`) only when
/// the cheap bound that holds it ([`cairn_planner::Stone::world_bound`]) meets the region, so
/// the answer is the box's.
fn reaches(placed: &PlacedStone<'_>, aabb: &mut Option<Aabb>, region: &Aabb) -> bool {
    if let Some(aabb) = aabb {
        return aabb.intersects(region);
    }
    if !placed.stone.world_bound(&placed.pose).loosened(FIXED_AABB_SLACK).intersects(region) {
        return false;
    }
    aabb.get_or_insert_with(|| placed.stone.world_aabb(&placed.pose).loosened(FIXED_AABB_SLACK))
        .intersects(region)
}

/// Whether every body of `free` moves slower than the global check's speed limit.
fn speeds_within(scene: &Scene, free: &[RigidBodyHandle], config: &PhysicsConfig) -> bool {
    free.iter().all(|&body| {
        f64::from(scene.world.bodies[body].linvel().length()) < config.global_max_speed
    })
}

/// How [`simulate`] ended.
enum Simulated {
    /// The check ran to its end.
    Verdict(LocalVerdict),
    /// The stone left the guard: restart with more stones.
    LeftGuard,
    /// The caller set the abandon flag.
    Abandoned,
}

/// An error unless there is one box for each fixed stone.
fn check_boxes(fixed: &[PlacedStone<'_>], fixed_boxes: &[Aabb]) -> Result<(), SettleError> {
    if fixed_boxes.len() == fixed.len() {
        return Ok(());
    }
    Err(SettleError::Engine(format!(
        "{} boxes for {} fixed stones",
        fixed_boxes.len(),
        fixed.len()
    )))
}

/// The error for a check that was given no abandon flag and yet reports being abandoned.
fn never_abandoned() -> SettleError {
    SettleError::Engine("a local check without an abandon flag was abandoned".to_string())
}

/// Simulates the new stone in `scene` until its end, until it leaves `guard`, or until
/// `abandon` is set.
fn simulate(
    mut scene: Scene,
    new: &PlacedStone<'_>,
    shape: SharedShape,
    guard: Option<Aabb>,
    config: &PhysicsConfig,
    abandon: Option<&AtomicBool>,
) -> Result<Simulated, SettleError> {
    let body = scene.add_dynamic_stone(new, shape, config)?;
    // Initial state as rapier holds it (after `f32` rounding), so that a stone that never moves
    // reports exactly zero rotation and displacement.
    let initial_rotation = rotation_from_rapier(scene.world.bodies[body].rotation());
    let initial_com = vector_from_rapier(scene.world.bodies[body].center_of_mass());
    let reach = scene.prediction_distance();
    for _ in 0..config.n_steps() {
        if abandon.is_some_and(|flag| flag.load(Ordering::Relaxed)) {
            return Ok(Simulated::Abandoned);
        }
        scene.step()?;
        if let Some(region) = &guard {
            let rb = &scene.world.bodies[body];
            // How far the stone can get in the next step, with a factor of two for the speed
            // it may pick up during the step (gravity, contact impulses).
            let travel =
                2.0 * (f64::from(rb.linvel().length()) + config.gravity * config.dt) * config.dt;
            let inside = scene
                .body_aabb(body)
                .is_some_and(|aabb| region.contains(&aabb.loosened(reach + travel)));
            if !inside {
                return Ok(Simulated::LeftGuard);
            }
        }
    }
    let rb = &scene.world.bodies[body];
    let final_speed = f64::from(rb.linvel().length());
    let rotation_deg = rotation_angle_deg(&initial_rotation, &rotation_from_rapier(rb.rotation()));
    let displacement = (vector_from_rapier(rb.center_of_mass()) - initial_com).norm();
    let settled_pose: Isometry3<f64> = pose_from_rapier(rb.position());
    if !settled_pose.translation.vector.iter().all(|x| x.is_finite()) {
        return Err(SettleError::Engine("the settled pose is not finite".to_string()));
    }
    Ok(Simulated::Verdict(LocalVerdict {
        stable: final_speed < config.local_max_speed
            && rotation_deg < config.local_max_rotation_deg
            && displacement < config.local_max_displacement,
        settled_pose,
        final_speed,
        rotation_deg,
        displacement,
        simulated_s: config.n_steps() as f64 * config.dt,
    }))
}

/// The angle of the rotation taking orientation `from` to orientation `to`, degrees in [0, 180].
pub(crate) fn rotation_angle_deg(from: &UnitQuaternion<f64>, to: &UnitQuaternion<f64>) -> f64 {
    from.angle_to(to).to_degrees()
}
