//! The global check: a finished structure with every stone free (docs/method.md, "Global check").

use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use rapier3d::dynamics::RigidBodyHandle;

use cairn_planner::{Ground, PlacedStone, PlacementId, SettleError, StoneId};

use crate::config::PhysicsConfig;
use crate::convert::{pose_from_rapier, rotation_from_rapier, vector_from_rapier};
use crate::scene::{Scene, stone_shape};
use crate::settle_one::rotation_angle_deg;

/// The outcome of the global check of a structure.
///
/// Without formwork the check has one phase. With formwork ([`Ground::formwork`]) it has two:
/// the structure held by its formwork, then, continuing from that state, the same time with the
/// formwork struck; `stands`, `stones` and `simulated_s` then describe the end of the second
/// phase (what remains once the formwork is gone) and `with_formwork` the first.
#[derive(Clone, Debug, PartialEq)]
pub struct GlobalReport {
    /// True iff every stone's final speed is below `global_max_speed` and its displacement below
    /// `global_max_displacement`. Vacuously true for no stones.
    pub stands: bool,
    /// One entry per input stone, in input order.
    pub stones: Vec<StoneSettlement>,
    /// Simulated time, seconds (both phases with formwork).
    pub simulated_s: f64,
    /// The first phase when the structure had formwork: how it stood inside it, at the moment
    /// the formwork was struck; `None` without formwork.
    pub with_formwork: Option<PhaseReport>,
}

/// How a structure ended one phase of the global check (see [`GlobalReport`]).
#[derive(Clone, Debug, PartialEq)]
pub struct PhaseReport {
    /// As [`GlobalReport::stands`], at the end of the phase.
    pub stands: bool,
    /// One entry per input stone, in input order, at the end of the phase; displacements and
    /// rotations are measured from the blueprint pose (the start of the simulation).
    pub stones: Vec<StoneSettlement>,
    /// Simulated time at the end of the phase, seconds from the start.
    pub simulated_s: f64,
}

/// How one stone of a structure ended the global check.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StoneSettlement {
    /// The placement: the stone's index in the `stones` slice given to [`settle_structure`] (the
    /// blueprint's order when the slice is a layout's placements).
    pub placement: PlacementId,
    /// The stone's identifier in its stock (a stock stone may be placed more than once, so it is
    /// not unique).
    pub stone: StoneId,
    /// Speed of the stone's centre of mass at the end, m/s.
    pub final_speed: f64,
    /// Distance its centre of mass moved from start to end, metres.
    pub displacement: f64,
    /// Angle between its initial and final orientation, degrees.
    pub rotation_deg: f64,
    /// Its pose at the end (world from canonical frame, metres).
    pub settled_pose: Isometry3<f64>,
}

/// A snapshot of every stone during the global check, for animation.
#[derive(Clone, Debug, PartialEq)]
pub struct SettleFrame {
    /// Simulated time of the snapshot, seconds from the start.
    pub time_s: f64,
    /// One entry per input stone, in input order.
    pub stones: Vec<FrameStone>,
    /// Whether the formwork stands at this instant (false without formwork and after it is
    /// struck; the frame at the end of the first phase still has it).
    pub formwork: bool,
}

/// One stone in a [`SettleFrame`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameStone {
    /// The placement: the stone's index in the `stones` slice given to [`settle_structure`].
    pub placement: PlacementId,
    /// The stone's identifier in its stock.
    pub stone: StoneId,
    /// World from canonical frame at this instant, metres.
    pub pose: Isometry3<f64>,
    /// Speed of the stone's centre of mass at this instant, m/s.
    pub speed: f64,
}

/// Simulates a finished structure with the ground fixed and every stone free (docs/method.md,
/// "Global check") and reports how each stone ended.
///
/// Every stone becomes a dynamic body at its pose, at rest, with `density × MassProperties` of
/// its closed mesh, colliding through the shape chosen by `config.collider`; the ground is built
/// as in the local check. The world is simulated for `config.duration` seconds at `config.dt`.
///
/// With formwork in `ground` (its walls fixed half-spaces, its solids fixed convex hulls) the
/// formwork is then struck: its colliders are removed and the same world (poses, velocities,
/// contacts) is simulated for another `config.duration` seconds. The report has both phases
/// ([`GlobalReport`]); displacements are always measured from the blueprint poses given here.
///
/// `frames` is called with the state at time 0, then at the first step at or after each
/// multiple of `1 / config.frame_rate_hz`, and once more at the end of each phase if its last
/// step was not already a frame time. Times run on through the second phase.
///
/// The result is bit-identical for any rayon thread count: rapier is built without its
/// `parallel` feature and runs on the calling thread.
///
/// # Errors
/// [`SettleError::Engine`] for an invalid `config`, a ground mesh rapier rejects, a degenerate
/// formwork or a state that became non-finite; [`SettleError::Collider`] for a stone whose
/// collider or mass properties cannot be built.
pub fn settle_structure(
    ground: &Ground,
    stones: &[PlacedStone<'_>],
    config: &PhysicsConfig,
    frames: &mut dyn FnMut(&SettleFrame),
) -> Result<GlobalReport, SettleError> {
    config.validate().map_err(|err| SettleError::Engine(err.to_string()))?;
    let mut scene = Scene::new(config);
    let formwork = scene.add_ground(ground, config)?;
    let mut bodies: Vec<RigidBodyHandle> = Vec::with_capacity(stones.len());
    for placed in stones {
        let shape = stone_shape(placed.stone, config.collider)?;
        bodies.push(scene.add_dynamic_stone(placed, shape, config)?);
    }
    let initial: Vec<_> = bodies
        .iter()
        .map(|h| {
            let rb = &scene.world.bodies[*h];
            (rotation_from_rapier(rb.rotation()), vector_from_rapier(rb.center_of_mass()))
        })
        .collect();

    let has_formwork = ground.formwork.is_some();
    let mut frame = SettleFrame {
        time_s: 0.0,
        stones: Vec::with_capacity(stones.len()),
        formwork: has_formwork,
    };
    let mut record = |scene: &Scene, time_s: f64, formwork: bool| {
        frame.time_s = time_s;
        frame.formwork = formwork;
        frame.stones.clear();
        frame.stones.extend(stones.iter().zip(&bodies).enumerate().map(|(index, (placed, h))| {
            let rb = &scene.world.bodies[*h];
            FrameStone {
                placement: PlacementId(index),
                stone: placed.stone.id,
                pose: pose_from_rapier(rb.position()),
                speed: f64::from(rb.linvel().length()),
            }
        }));
        frames(&frame);
    };
    record(&scene, 0.0, has_formwork);
    let n_steps = config.n_steps();
    let n_phases = if has_formwork { 2 } else { 1 };
    let mut n_frames_done: u64 = 1;
    let mut phases = Vec::with_capacity(n_phases);
    for phase_idx in 0..n_phases {
        let formwork_stands = has_formwork && phase_idx == 0;
        if phase_idx == 1 {
            scene.remove_colliders(&formwork);
        }
        let first = phase_idx * n_steps;
        for step_idx in first + 1..=first + n_steps {
            scene.step()?;
            let time_s = step_idx as f64 * config.dt;
            // Frame k is due at k / rate; a small tolerance keeps `k / rate` that equals a step
            // time up to rounding from slipping to the next step.
            let due = n_frames_done as f64 / config.frame_rate_hz <= time_s + 1e-9 * config.dt;
            if due || step_idx == first + n_steps {
                record(&scene, time_s, formwork_stands);
                while n_frames_done as f64 / config.frame_rate_hz <= time_s + 1e-9 * config.dt {
                    n_frames_done += 1;
                }
            }
        }
        phases.push(phase_report(
            &scene,
            stones,
            &bodies,
            &initial,
            config,
            (first + n_steps) as f64 * config.dt,
        ));
    }
    let last = phases.pop().expect("at least one phase");
    Ok(GlobalReport {
        stands: last.stands,
        stones: last.stones,
        simulated_s: last.simulated_s,
        with_formwork: phases.pop(),
    })
}

/// The state of every stone now, against its initial rotation and centre of mass.
fn phase_report(
    scene: &Scene,
    stones: &[PlacedStone<'_>],
    bodies: &[RigidBodyHandle],
    initial: &[(UnitQuaternion<f64>, Vector3<f64>)],
    config: &PhysicsConfig,
    simulated_s: f64,
) -> PhaseReport {
    let settlements: Vec<StoneSettlement> = stones
        .iter()
        .zip(bodies)
        .zip(initial)
        .enumerate()
        .map(|(index, ((placed, h), (rotation0, com0)))| {
            let rb = &scene.world.bodies[*h];
            StoneSettlement {
                placement: PlacementId(index),
                stone: placed.stone.id,
                final_speed: f64::from(rb.linvel().length()),
                displacement: (vector_from_rapier(rb.center_of_mass()) - com0).norm(),
                rotation_deg: rotation_angle_deg(rotation0, &rotation_from_rapier(rb.rotation())),
                settled_pose: pose_from_rapier(rb.position()),
            }
        })
        .collect();
    let stands = settlements.iter().all(|s| {
        s.final_speed < config.global_max_speed && s.displacement < config.global_max_displacement
    });
    PhaseReport { stands, stones: settlements, simulated_s }
}
