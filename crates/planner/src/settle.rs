//! The settlement interface: how the planner asks a physics engine whether a placement stands.
//!
//! The planner never depends on a physics engine. It defines [`Settler`]; `cairn-physics`
//! implements it with rapier, and tests use simple stand-ins.

use std::sync::atomic::AtomicBool;

use nalgebra::{Isometry3, Point3, Unit, Vector3};

use crate::mesh::{Aabb, ClosedMesh};
use crate::stone::{Stone, StoneId};

/// A stone of the stock at a world pose.
#[derive(Clone, Copy, Debug)]
pub struct PlacedStone<'a> {
    /// The stone (its mesh is in the canonical frame).
    pub stone: &'a Stone,
    /// World from canonical frame: world point = `pose * canonical point`, metres, z up.
    pub pose: Isometry3<f64>,
}

/// The fixed supporting geometry that is not a stone.
#[derive(Clone, Debug, Default)]
pub struct Ground {
    /// A horizontal ground plane at this height (metres); the half-space below it is solid.
    pub plane_z: Option<f64>,
    /// Further fixed closed meshes in world coordinates (scanned ground, abutments).
    pub meshes: Vec<ClosedMesh>,
    /// The formwork the structure is built in, when it is (fixed like the rest of the ground in
    /// the local checks; the global check strikes it half-way unless it is
    /// [`Formwork::held`], see `cairn_physics`).
    pub formwork: Option<Formwork>,
}

impl Ground {
    /// A horizontal ground plane at `z` (metres), nothing else.
    pub fn plane(z: f64) -> Ground {
        Ground { plane_z: Some(z), meshes: Vec::new(), formwork: None }
    }

    /// The same ground without its formwork (the formwork struck).
    pub fn without_formwork(&self) -> Ground {
        Ground { formwork: None, ..self.clone() }
    }

    /// The same ground with its formwork (if any) [`Formwork::held`]: a global check on it keeps
    /// the formwork for the whole time, as while a structure is still being built on it.
    pub fn with_formwork_held(&self) -> Ground {
        let mut ground = self.clone();
        if let Some(formwork) = ground.formwork.as_mut() {
            formwork.held = true;
        }
        ground
    }
}

/// A fixed solid bounded by an infinite plane: every point `p` with `(p − point) · normal < 0` is
/// inside it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HalfSpace {
    /// A point of the bounding plane, metres.
    pub point: Point3<f64>,
    /// The plane's unit normal pointing out of the solid (towards where stones may be).
    pub normal: Unit<Vector3<f64>>,
}

impl HalfSpace {
    /// How deep `p` lies inside the solid, metres (negative: outside, at that distance from the
    /// plane).
    pub fn depth(&self, p: &Point3<f64>) -> f64 {
        -(p - self.point).dot(&self.normal)
    }
}

/// Temporary fixed walls a structure is built in, as a mason builds on formwork (the paper's wall
/// stood in a timber frame; an arch is built on its centering). It is part of the physics checks'
/// [`Ground`] only when the user builds that way.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Formwork {
    /// Flat walls, infinite (the exact shape of a formwork face: a stone can neither slide off its
    /// edge nor tunnel through it).
    pub walls: Vec<HalfSpace>,
    /// Convex closed solids in world coordinates (an arch's centering); the physics engine uses
    /// their convex hull.
    pub solids: Vec<ClosedMesh>,
    /// Still in place for the whole global check (one phase, in the formwork) instead of struck
    /// half-way (two phases): the construction stages of an arch, which stands on its centering
    /// until it closes. `false` for a finished structure.
    pub held: bool,
}

impl Formwork {
    /// True when the formwork has neither walls nor solids.
    pub fn is_empty(&self) -> bool {
        self.walls.is_empty() && self.solids.is_empty()
    }
}

/// The outcome of the local physical check of one new stone (docs/method.md, design loop step 3).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LocalVerdict {
    /// True iff the final speed, the rotation and (where the engine limits it) the displacement
    /// all stay under the configured limits.
    pub stable: bool,
    /// The stone's pose at the end of the simulation (world from canonical frame).
    pub settled_pose: Isometry3<f64>,
    /// Speed of the stone's centre of mass at the end, m/s.
    pub final_speed: f64,
    /// Angle between the initial and final orientation, degrees.
    pub rotation_deg: f64,
    /// Distance the centre of mass moved, metres.
    pub displacement: f64,
    /// Simulated time, seconds (less than the configured duration after a proven early stop).
    pub simulated_s: f64,
}

/// Why a settlement could not be computed at all (not a verdict: an unstable stone is `Ok`).
#[derive(Debug, thiserror::Error)]
pub enum SettleError {
    /// The physics engine could not build a collider for a stone.
    #[error("stone {stone:?}: cannot build a collider: {reason}")]
    Collider {
        /// The stone whose collider failed.
        stone: StoneId,
        /// What went wrong.
        reason: String,
    },
    /// Any other failure inside the engine.
    #[error("physics engine failure: {0}")]
    Engine(String),
}

/// A physics engine that can judge a new stone resting on fixed supports.
pub trait Settler: Sync {
    /// Releases `new` under gravity with `fixed` stones and `ground` held in place and reports
    /// whether it comes to rest (docs/method.md design loop step 3).
    ///
    /// # Errors
    /// [`SettleError`] when the simulation cannot be set up; an unstable stone is an `Ok` verdict.
    fn settle_one(
        &self,
        ground: &Ground,
        fixed: &[PlacedStone<'_>],
        new: PlacedStone<'_>,
    ) -> Result<LocalVerdict, SettleError>;

    /// [`Settler::settle_one`] told the fixed stones' world bounding boxes: `fixed_boxes[i]` is
    /// `fixed[i].stone.world_aabb(&fixed[i].pose)`. A caller that keeps them passes them, so
    /// that an engine that picks the fixed stones near the new one by their boxes need not
    /// compute them again on every call. The verdict is `settle_one`'s; the default
    /// implementation ignores the boxes.
    ///
    /// # Errors
    /// As [`Settler::settle_one`].
    fn settle_one_with_boxes(
        &self,
        ground: &Ground,
        fixed: &[PlacedStone<'_>],
        fixed_boxes: &[Aabb],
        new: PlacedStone<'_>,
    ) -> Result<LocalVerdict, SettleError> {
        let _ = fixed_boxes;
        self.settle_one(ground, fixed, new)
    }

    /// [`Settler::settle_one_with_boxes`] for a check whose verdict may stop being wanted
    /// while it runs (one judged beside another, wanted only if the other fails): an engine
    /// that watches `abandon` gives up once it is set and returns `Ok(None)`; a check that
    /// runs to its end returns `settle_one_with_boxes`'s verdict. The default implementation
    /// does not watch the flag.
    ///
    /// # Errors
    /// As [`Settler::settle_one`].
    fn settle_one_unless(
        &self,
        ground: &Ground,
        fixed: &[PlacedStone<'_>],
        fixed_boxes: &[Aabb],
        new: PlacedStone<'_>,
        abandon: &AtomicBool,
    ) -> Result<Option<LocalVerdict>, SettleError> {
        let _ = abandon;
        self.settle_one_with_boxes(ground, fixed, fixed_boxes, new).map(Some)
    }

    /// Releases `new` together with the earlier stones `released` (indices into `fixed`: the
    /// stones near it), everything else held, and reports whether every released stone and the
    /// new one stay put within the global check's limits: whether the new stone's load topples
    /// the structure around it.
    ///
    /// The default implementation, for engines that cannot release stones, holds them fixed
    /// ([`Settler::settle_one`]).
    ///
    /// # Errors
    /// As [`Settler::settle_one`].
    fn settle_with_supports(
        &self,
        ground: &Ground,
        fixed: &[PlacedStone<'_>],
        released: &[usize],
        new: PlacedStone<'_>,
    ) -> Result<bool, SettleError> {
        let _ = released;
        Ok(self.settle_one(ground, fixed, new)?.stable)
    }

    /// The global check of `stones` with every one free and only `ground` fixed: whether they
    /// stand, and how far the worst of them moved. `None` for engines that cannot judge a whole
    /// structure (the default): the design loop then takes the structure as standing.
    ///
    /// # Errors
    /// As [`Settler::settle_one`].
    fn stands_free(
        &self,
        ground: &Ground,
        stones: &[PlacedStone<'_>],
    ) -> Result<Option<FreeVerdict>, SettleError> {
        let _ = (ground, stones);
        Ok(None)
    }

    /// [`Settler::stands_free`] simulated to the end, even for a structure that falls: the
    /// figures are then the whole check's (as `cairn settle` reports them), not those of the
    /// moment an engine gave up on it. The construction stages are judged so. The default
    /// implementation is [`Settler::stands_free`], for engines that never give up.
    ///
    /// # Errors
    /// As [`Settler::settle_one`].
    fn stands_free_to_the_end(
        &self,
        ground: &Ground,
        stones: &[PlacedStone<'_>],
    ) -> Result<Option<FreeVerdict>, SettleError> {
        self.stands_free(ground, stones)
    }
}

/// The global check's verdict on a whole structure ([`Settler::stands_free`]).
#[derive(Clone, Debug, PartialEq)]
pub struct FreeVerdict {
    /// True iff every stone's final speed and displacement stay under the global limits.
    pub stands: bool,
    /// The largest displacement of a stone's centre of mass, metres.
    pub max_displacement: f64,
    /// The largest final speed of a stone, m/s.
    pub max_speed: f64,
    /// The index (into the judged stones) of the stone that moved farthest; `None` for none.
    pub worst: Option<usize>,
    /// Each judged stone's pose at the end of the check, in input order (world from canonical).
    pub settled: Vec<Isometry3<f64>>,
}
