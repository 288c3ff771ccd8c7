//! Progress reporting: the planner tells an observer what it does, step by step.
//!
//! `cairn` implements [`PlanObserver`] with a progress bar and an MCAP recorder; the planner never
//! depends on either. Every method has an empty default so an observer implements only what it
//! needs.

use nalgebra::Isometry3;

use crate::plan::{PlacementId, PlanSummary, Progress};
use crate::stone::StoneId;

/// How serious a log message is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LogLevel {
    /// Routine information.
    Info,
    /// Something unusual that did not stop the run.
    Warning,
    /// Something failed.
    Error,
}

/// Why a drawn stone was not placed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum RejectReason {
    /// No pose and grid position satisfied the overlap, boundary and contact constraints.
    NoFeasiblePosition,
    /// Feasible positions existed but none passed the geometric stability test ST.
    NotStable,
    /// The local physical check found the stone unstable at its optimised pose.
    Physics,
    /// Positions passed ST, but at none of them could the real mesh be cleared of the ground, the
    /// boundary and the placed stones (docs/method.md, "Exact blueprints").
    NoExactPosition,
    /// The stone came to rest where it may not be: out of the boundary, into the ground or into a
    /// neighbour by more than the tolerance.
    SettledOutOfPlace,
    /// The stone stood on fixed supports, but the assembly with it does not stand with every
    /// stone free (`crate::assembly`).
    Assembly,
    /// Checking the stone failed (the physics engine could not judge it, it panicked, or its
    /// search would take too much memory): the stone is set aside for the rest of the run, with
    /// a warning, and the run goes on.
    CheckFailed,
}

impl RejectReason {
    /// Every reason, in the order of their discriminants (the counts' indices).
    pub const ALL: [RejectReason; 7] = [
        RejectReason::NoFeasiblePosition,
        RejectReason::NotStable,
        RejectReason::Physics,
        RejectReason::NoExactPosition,
        RejectReason::SettledOutOfPlace,
        RejectReason::Assembly,
        RejectReason::CheckFailed,
    ];

    /// The reason named `name` ([`RejectReason::as_str`]), if any.
    pub fn from_name(name: &str) -> Option<RejectReason> {
        RejectReason::ALL.into_iter().find(|r| r.as_str() == name)
    }

    /// A short snake_case name, used in logs and reports.
    pub fn as_str(self) -> &'static str {
        match self {
            RejectReason::NoFeasiblePosition => "no_feasible_position",
            RejectReason::NotStable => "not_stable",
            RejectReason::Physics => "physics",
            RejectReason::NoExactPosition => "no_exact_position",
            RejectReason::SettledOutOfPlace => "settled_out_of_place",
            RejectReason::Assembly => "assembly",
            RejectReason::CheckFailed => "check_failed",
        }
    }
}

/// Seconds spent in each phase of one step.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PhaseTimes {
    /// Rasterizing the stone's poses into kernels.
    pub kernels_s: f64,
    /// Evaluating all metrics over all poses and positions.
    pub metrics_s: f64,
    /// Geometric stability tests of the best candidates.
    pub stability_s: f64,
    /// Exact mesh checks of the best candidates and of the settled pose.
    pub exact_s: f64,
    /// The local physical check.
    pub physics_s: f64,
    /// The assembly mode's tests of a candidate that passed the local check: rigid-block
    /// equilibrium, the release of the stones near it, the global checks of the whole structure
    /// with it, and the check again from the poses they settled to ([`crate::StabilityMode`]).
    pub assembly_s: f64,
    /// Updating the design space (rasterization and distance fields).
    pub update_s: f64,
}

/// One step of the design loop: a drawn stone and what became of it.
#[derive(Clone, Debug)]
pub struct StepEvent {
    /// Zero-based step number (one per drawn stone).
    pub step: usize,
    /// The drawn stone.
    pub stone: StoneId,
    /// The index of the pose that won, if any.
    pub pose_index: Option<usize>,
    /// The world pose of the stone (world from canonical) if a candidate was found: the settled
    /// pose when placed, the rejected pose otherwise.
    pub pose: Option<Isometry3<f64>>,
    /// The objective value of the chosen candidate.
    pub objective: Option<f64>,
    /// Number of positions, over all poses, that satisfied overlap, boundary and contacts.
    pub n_feasible: usize,
    /// `None` when placed, otherwise why not.
    pub rejected: Option<RejectReason>,
    /// Layer index (walls built in layers), 0 otherwise.
    pub layer: usize,
    /// Packing density of the built part after this step.
    pub density: f64,
    /// Number of stones placed after this step.
    pub n_placed: usize,
    /// Time per phase.
    pub times: PhaseTimes,
}

impl StepEvent {
    /// The placement this step made, `None` for a rejected stone: the placed stone is the
    /// `n_placed`-th, so its id is `n_placed − 1`.
    pub fn placement(&self) -> Option<PlacementId> {
        match (self.rejected, self.n_placed) {
            (None, n) if n > 0 => Some(PlacementId(n - 1)),
            _ => None,
        }
    }
}

/// One placement of an audit run ([`crate::PlanConfig::audit`]): a candidate that stood on fixed
/// supports and settled in place, judged by each of the assembly tests and by the global check,
/// whatever the others said.
#[derive(Clone, Debug, PartialEq)]
pub struct AuditRecord {
    /// The draw (step) it belongs to.
    pub step: usize,
    /// The drawn stone.
    pub stone: StoneId,
    /// Which of the draw's placements it was, from 0 (the optimum) in the order judged.
    pub attempt: usize,
    /// The pose judged (world from canonical): where the local check left the stone.
    pub pose: Isometry3<f64>,
    /// Stones in the structure with it.
    pub n_stones: usize,
    /// Rigid-block equilibrium (`crate::assembly`): the structure with it stands.
    pub equilibrium_stands: bool,
    /// The equilibrium's largest residual over the free stones (the help a stone needs, as a
    /// fraction of its weight).
    pub residual: f64,
    /// The new stone's support margin in the equilibrium test, metres (negative: its centre of
    /// mass is outside the polygon of its upward-facing contacts; `-inf`: no such contact).
    pub support_margin: f64,
    /// Released in rapier with the earlier stones within two contacts of it, everything else
    /// held, every released stone stays within the global limits.
    pub release_stands: bool,
    /// The global check of the whole structure with it, every stone free: it stands.
    pub global_stands: bool,
    /// The global check's largest displacement, metres (where the engine gave up on a falling
    /// structure, the displacement then).
    pub max_displacement: f64,
    /// The global check's largest final speed, m/s.
    pub max_speed: f64,
    /// The plan placed it (every test passed, and it was the first of its draw to pass).
    pub accepted: bool,
}

/// Receives the planner's progress. All methods default to doing nothing.
pub trait PlanObserver {
    /// A step ended (stone placed or rejected).
    fn on_step(&mut self, event: &StepEvent) {
        let _ = event;
    }
    /// An audited placement ([`crate::PlanConfig::audit`]), before its step's
    /// [`PlanObserver::on_step`].
    fn on_audit(&mut self, record: &AuditRecord) {
        let _ = record;
    }
    /// A human-readable message, the same one the CLI prints.
    fn on_message(&mut self, level: LogLevel, text: &str) {
        let _ = (level, text);
    }
    /// The run's state after a placement, and once more when the run is interrupted: what
    /// [`crate::resume`] continues from. `summary` is the run's summary as if it stopped here
    /// ([`crate::StopReason::Interrupted`]). [`crate::plan`] and [`crate::resume`] make one
    /// after each placement; [`crate::plan_dome`] and [`crate::resume_dome`] one of the quarter
    /// so far after each placement and at the end of each segment that drew, which
    /// [`crate::resume_dome`] continues.
    fn on_checkpoint(&mut self, progress: &Progress<'_>, summary: &PlanSummary) {
        let _ = (progress, summary);
    }
    /// Asked before each checkpoint made after a placement: `false` skips it (the planner then
    /// does not build its progress and summary, which costs time proportional to the run so
    /// far). The checkpoint of an interrupted run is always made. An observer that writes
    /// checkpoints only now and then says here when it would not write one; the default wants
    /// every one.
    fn wants_checkpoint(&mut self) -> bool {
        true
    }
    /// Polled before each draw: `true` ends the run before it draws again, with
    /// [`crate::StopReason::Interrupted`] (a library never handles signals itself: a program
    /// sets a flag this returns).
    fn should_stop(&mut self) -> bool {
        false
    }
}

/// An observer that ignores everything (and so wants no checkpoints after placements).
#[derive(Clone, Copy, Debug, Default)]
pub struct NoObserver;

impl PlanObserver for NoObserver {
    fn wants_checkpoint(&mut self) -> bool {
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_reason_is_listed_once_in_discriminant_order_and_found_by_name() {
        for (n, reason) in RejectReason::ALL.into_iter().enumerate() {
            assert_eq!(reason as usize, n);
            assert_eq!(RejectReason::from_name(reason.as_str()), Some(reason));
        }
        // A new variant must join ALL: its discriminant would be ALL.len() and it has no name.
        assert_eq!(RejectReason::CheckFailed as usize + 1, RejectReason::ALL.len());
        assert_eq!(RejectReason::from_name("assembly"), Some(RejectReason::Assembly));
        assert_eq!(RejectReason::from_name("fell over"), None);
    }
}
