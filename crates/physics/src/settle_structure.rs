//! The global check: a finished structure with every stone free (docs/method.md, "Global check").

use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};
use rapier3d::dynamics::RigidBodyHandle;
use rapier3d::geometry::ColliderHandle;

use cairn_planner::{Ground, PlacedStone, PlacementId, SettleError, StoneId};

use crate::config::PhysicsConfig;
use crate::convert::{rotation_from_rapier, vector_from_rapier};
use crate::give_up::{GiveUp, Outlook};
use crate::scene::{Scene, stone_shape};
use crate::settle_one::rotation_angle_deg;

/// The outcome of the global check of a structure.
///
/// Without formwork the check has one phase. With formwork ([`Ground::formwork`]) it has two:
/// the structure held by its formwork, then, continuing from that state, the same time with the
/// formwork struck; `stands`, `stones` and `simulated_s` then describe the end of the second
/// phase (what remains once the formwork is gone) and `with_formwork` the first. A formwork that
/// is [`cairn_planner::Formwork::held`] is never struck: one phase, in it, and no
/// `with_formwork`.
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
    /// the formwork was struck; `None` without formwork or with a held one.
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
/// contacts) is simulated for another `config.duration` seconds (both phases together within
/// [`crate::MAX_STEPS`] steps). The report has both phases ([`GlobalReport`]); displacements are
/// always measured from the blueprint poses given here. A held formwork
/// ([`cairn_planner::Formwork::held`]) stays for the one phase of `config.duration`.
///
/// Rapier runs in `f32`, so the stones are simulated relative to their own centre (rounded to a
/// whole metre): a structure a thousand kilometres from the origin settles as it does at the
/// origin. Stones that cannot meet within the check (farther apart than twice the free-fall
/// distance `g t²` of the whole check, plus a metre) are simulated in separate worlds, each about
/// its own centre, so that a stone far from the rest falls as it should. Displacements and
/// rotations are differences within a world, in `f64`; poses are reported in world coordinates.
/// Inputs are validated first: a non-finite pose is an error naming its placement.
///
/// `frames` is called with the state at time 0, then at the first step at or after each
/// multiple of `1 / config.frame_rate_hz`, and once more at the end of each phase if its last
/// step was not already a frame time. Times run on through the second phase.
///
/// The result is bit-identical for any rayon thread count: rapier is built without its
/// `parallel` feature and runs on the calling thread.
///
/// # Errors
/// [`SettleError::Engine`] for an invalid `config` (more than [`crate::MAX_STEPS`] steps in
/// all, both phases together with formwork, among others), a non-finite pose, a ground mesh
/// rapier rejects, a degenerate formwork or a state that became non-finite (naming the
/// placements rapier quarantined); [`SettleError::Collider`] for a stone whose collider or mass
/// properties cannot be built.
pub fn settle_structure(
    ground: &Ground,
    stones: &[PlacedStone<'_>],
    config: &PhysicsConfig,
    frames: &mut dyn FnMut(&SettleFrame),
) -> Result<GlobalReport, SettleError> {
    settle(ground, stones, config, frames, None)
}

/// [`settle_structure`] that gives up on a structure as soon as a stone's centre of mass is
/// farther than `give_up_beyond` from its start (at least the displacement limit), or is beyond
/// the displacement limit by more than 1 mm (a resting structure's jitter) plus what it could
/// travel back in the time left at its pace over the last 0.5 s (sampled every 0.1 s: a stone
/// that slid or dropped past the limit and came to rest there): the report is then of that
/// moment, `stands` false, `simulated_s` the time it stopped, and no last frame is recorded. A
/// structure no stone of which is given up is simulated to the end and gets exactly
/// [`settle_structure`]'s report. Without formwork or with a held one only (with a formwork to
/// strike, the whole check runs).
///
/// Giving up is not a proof (a stone could be knocked back towards its start): it is for the
/// design loop's many checks, whose verdicts the stages' and the finished structure's full
/// checks confirm.
///
/// # Errors
/// As [`settle_structure`].
pub fn settle_structure_until(
    ground: &Ground,
    stones: &[PlacedStone<'_>],
    config: &PhysicsConfig,
    frames: &mut dyn FnMut(&SettleFrame),
    give_up_beyond: f64,
) -> Result<GlobalReport, SettleError> {
    let bound = give_up_beyond.max(config.global_max_displacement);
    let one_phase = ground.formwork.as_ref().is_none_or(|formwork| formwork.held);
    settle(ground, stones, config, frames, one_phase.then_some(bound))
}

/// The global check, given up when a stone gets farther than `give_up` from its start.
fn settle(
    ground: &Ground,
    stones: &[PlacedStone<'_>],
    config: &PhysicsConfig,
    frames: &mut dyn FnMut(&SettleFrame),
    give_up: Option<f64>,
) -> Result<GlobalReport, SettleError> {
    let has_formwork = ground.formwork.is_some();
    // A held formwork stays for the whole check: one phase, in it.
    let strike = ground.formwork.as_ref().is_some_and(|formwork| !formwork.held);
    let n_phases = if strike { 2 } else { 1 };
    // The step cap bounds the whole check, both phases together.
    config.validate_phases(n_phases).map_err(|err| SettleError::Engine(err.to_string()))?;
    for (index, placed) in stones.iter().enumerate() {
        let coords =
            placed.pose.translation.vector.iter().chain(placed.pose.rotation.coords.iter());
        if !coords.copied().all(f64::is_finite) {
            return Err(SettleError::Engine(format!(
                "placement {index} (stone {}): non-finite pose {:?}",
                placed.stone.id.0, placed.pose
            )));
        }
    }
    // One world per group of stones that can meet, each simulated relative to its own centre.
    let mut worlds = Vec::new();
    // Each stone's world and body.
    let mut body_of: Vec<(usize, RigidBodyHandle)> =
        vec![(0, RigidBodyHandle::invalid()); stones.len()];
    for members in groups(stones, config.gravity, config.duration * n_phases as f64) {
        let mut scene = Scene::with_origin(config, group_origin(stones, &members));
        let formwork = scene.add_ground(ground, config)?;
        let mut bodies = Vec::with_capacity(members.len());
        for &index in &members {
            let placed = &stones[index];
            let shape = stone_shape(placed.stone, config.collider)?;
            bodies.push(scene.add_dynamic_stone(placed, shape, config)?);
            body_of[index] = (worlds.len(), bodies[bodies.len() - 1]);
        }
        worlds.push(World { scene, formwork, members, bodies });
    }
    // Rotations and centres of mass in each world's own frame: displacements are differences of
    // small numbers there, taken in `f64`.
    let initial: Vec<_> = body_of
        .iter()
        .map(|&(w, h)| {
            let rb = &worlds[w].scene.world.bodies[h];
            (rotation_from_rapier(rb.rotation()), vector_from_rapier(rb.center_of_mass()))
        })
        .collect();

    let mut frame = SettleFrame {
        time_s: 0.0,
        stones: Vec::with_capacity(stones.len()),
        formwork: has_formwork,
    };
    let mut record = |worlds: &[World], time_s: f64, formwork: bool| {
        frame.time_s = time_s;
        frame.formwork = formwork;
        frame.stones.clear();
        frame.stones.extend(stones.iter().zip(&body_of).enumerate().map(
            |(index, (placed, &(w, h)))| {
                let scene = &worlds[w].scene;
                let rb = &scene.world.bodies[h];
                FrameStone {
                    placement: PlacementId(index),
                    stone: placed.stone.id,
                    pose: scene.pose_out(rb.position()),
                    speed: f64::from(rb.linvel().length()),
                }
            },
        ));
        frames(&frame);
    };
    record(&worlds, 0.0, has_formwork);
    let n_steps = config.n_steps();
    // Given up only in a one-phase check (`settle_structure_until`).
    let mut watch = give_up.map(|far| {
        GiveUp::new(config.global_max_displacement, far, config.dt, n_steps as f64 * config.dt)
    });
    let initial_com: Vec<Vector3<f64>> = initial.iter().map(|(_, com)| *com).collect();
    let mut coms = initial_com.clone();
    let mut n_frames_done: u64 = 1;
    let mut phases = Vec::with_capacity(n_phases);
    for phase_idx in 0..n_phases {
        let formwork_stands = has_formwork && phase_idx == 0;
        if phase_idx == 1 {
            for world in &mut worlds {
                world.scene.remove_colliders(&world.formwork);
            }
        }
        let first = phase_idx * n_steps;
        for step_idx in first + 1..=first + n_steps {
            let time_s = step_idx as f64 * config.dt;
            for world in &mut worlds {
                world.scene.step().map_err(|err| world.blame(err, stones, time_s))?;
            }
            if let Some(watch) = watch.as_mut() {
                for (com, &(w, h)) in coms.iter_mut().zip(&body_of) {
                    *com = vector_from_rapier(worlds[w].scene.world.bodies[h].center_of_mass());
                }
                let outlook = watch.watch(step_idx as u64, time_s, &coms, &initial_com);
                // Only a fall ends the global check early: it is the arbiter of what stands.
                if outlook == Some(Outlook::Falls) {
                    let report = phase_report(&worlds, stones, &body_of, &initial, config, time_s);
                    return Ok(GlobalReport {
                        stands: false,
                        stones: report.stones,
                        simulated_s: time_s,
                        with_formwork: None,
                    });
                }
            }
            // Frame k is due at k / rate; a small tolerance keeps `k / rate` that equals a step
            // time up to rounding from slipping to the next step.
            let due = n_frames_done as f64 / config.frame_rate_hz <= time_s + 1e-9 * config.dt;
            if due || step_idx == first + n_steps {
                record(&worlds, time_s, formwork_stands);
                while n_frames_done as f64 / config.frame_rate_hz <= time_s + 1e-9 * config.dt {
                    n_frames_done += 1;
                }
            }
        }
        phases.push(phase_report(
            &worlds,
            stones,
            &body_of,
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

/// One rapier world of the global check: a group of stones that may meet, with the ground.
struct World {
    scene: Scene,
    /// The formwork's colliders in this world.
    formwork: Vec<ColliderHandle>,
    /// The stones in it, as indices of the input slice.
    members: Vec<usize>,
    /// Their bodies, in the same order.
    bodies: Vec<RigidBodyHandle>,
}

impl World {
    /// Names the placements rapier quarantined in a failed step, if it says which.
    fn blame(&self, err: SettleError, stones: &[PlacedStone<'_>], time_s: f64) -> SettleError {
        let quarantined = self.scene.world.quarantine().bodies();
        let named: Vec<String> = self
            .members
            .iter()
            .zip(&self.bodies)
            .filter(|(_, h)| quarantined.contains(h))
            .map(|(&index, _)| format!("placement {index} (stone {})", stones[index].stone.id.0))
            .collect();
        match (err, named.is_empty()) {
            (SettleError::Engine(message), false) => {
                SettleError::Engine(format!("{message}: {} at {time_s} s", named.join(", ")))
            }
            (err, _) => err,
        }
    }
}

/// How far the global check lets a stone travel when it decides which stones may meet: twice
/// the distance it falls freely in `seconds` (`g t²`), so stones up to twice as fast as a free
/// fall are still simulated together.
fn reach(gravity: f64, seconds: f64) -> f64 {
    gravity * seconds * seconds
}

/// Extra separation, metres, beyond the reach of both stones before two groups are simulated
/// apart: contacts are found a few millimetres before bodies touch.
const GROUP_MARGIN: f64 = 1.0;

/// The stones in groups that cannot meet within `seconds` of simulation: two stones whose
/// bounding balls (about the centre of mass) come within twice the [`reach`] plus
/// [`GROUP_MARGIN`] of each other are in one group. Groups are ordered by their first stone, and
/// list their stones in input order, so the result depends only on the input.
///
/// A structure is one group; a stone placed far away (a kilometre above it, with the default
/// 5 s) is its own, simulated in its own world near its own origin.
fn groups(stones: &[PlacedStone<'_>], gravity: f64, seconds: f64) -> Vec<Vec<usize>> {
    let balls: Vec<(Point3<f64>, f64)> = stones.iter().map(bounding_ball).collect();
    let gap = 2.0 * reach(gravity, seconds) + GROUP_MARGIN;
    let mut parent: Vec<usize> = (0..stones.len()).collect();
    fn root(parent: &mut [usize], mut i: usize) -> usize {
        while parent[i] != i {
            parent[i] = parent[parent[i]];
            i = parent[i];
        }
        i
    }
    for i in 0..balls.len() {
        for j in i + 1..balls.len() {
            let ((ci, ri), (cj, rj)) = (balls[i], balls[j]);
            if (ci - cj).norm() <= ri + rj + gap {
                let (a, b) = (root(&mut parent, i), root(&mut parent, j));
                parent[a.max(b)] = a.min(b);
            }
        }
    }
    let mut by_root: Vec<Vec<usize>> = vec![Vec::new(); stones.len()];
    for i in 0..stones.len() {
        let r = root(&mut parent, i);
        by_root[r].push(i);
    }
    by_root.into_iter().filter(|g| !g.is_empty()).collect()
}

/// A stone's world centre of mass and the radius about it of its mesh, metres.
fn bounding_ball(placed: &PlacedStone<'_>) -> (Point3<f64>, f64) {
    let com = placed.stone.mass.center_of_mass;
    let radius = placed.stone.mesh.vertices().iter().map(|v| (v - com).norm()).fold(0.0, f64::max);
    (placed.pose * com, radius)
}

/// The origin a group is simulated about: the centre of its stones' bounding box, each
/// coordinate rounded to a whole metre (so a structure moved by whole metres is simulated
/// exactly as before, and one within half a metre of the world origin about the world origin).
fn group_origin(stones: &[PlacedStone<'_>], members: &[usize]) -> Vector3<f64> {
    let mut lo = Vector3::repeat(f64::INFINITY);
    let mut hi = Vector3::repeat(f64::NEG_INFINITY);
    for &index in members {
        let (centre, radius) = bounding_ball(&stones[index]);
        lo = lo.inf(&(centre.coords - Vector3::repeat(radius)));
        hi = hi.sup(&(centre.coords + Vector3::repeat(radius)));
    }
    ((lo + hi) / 2.0).map(f64::round)
}

/// The state of every stone now, against its initial rotation and centre of mass (both in its
/// world's frame).
fn phase_report(
    worlds: &[World],
    stones: &[PlacedStone<'_>],
    body_of: &[(usize, RigidBodyHandle)],
    initial: &[(UnitQuaternion<f64>, Vector3<f64>)],
    config: &PhysicsConfig,
    simulated_s: f64,
) -> PhaseReport {
    let settlements: Vec<StoneSettlement> = stones
        .iter()
        .zip(body_of)
        .zip(initial)
        .enumerate()
        .map(|(index, ((placed, &(w, h)), (rotation0, com0)))| {
            let scene = &worlds[w].scene;
            let rb = &scene.world.bodies[h];
            StoneSettlement {
                placement: PlacementId(index),
                stone: placed.stone.id,
                final_speed: f64::from(rb.linvel().length()),
                displacement: (vector_from_rapier(rb.center_of_mass()) - com0).norm(),
                rotation_deg: rotation_angle_deg(rotation0, &rotation_from_rapier(rb.rotation())),
                settled_pose: scene.pose_out(rb.position()),
            }
        })
        .collect();
    let stands = settlements.iter().all(|s| {
        s.final_speed < config.global_max_speed && s.displacement < config.global_max_displacement
    });
    PhaseReport { stands, stones: settlements, simulated_s }
}
