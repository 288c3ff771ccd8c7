//! The JSON messages of `/metrics` and `/settle`, and their JSON schemas.

use cairn_planner::StepEvent;
use serde::Serialize;

/// Schema name of `/metrics`.
pub(crate) const STEP_SCHEMA_NAME: &str = "cairn.StepMetrics";
/// Schema name of `/settle`.
pub(crate) const SETTLE_SCHEMA_NAME: &str = "cairn.SettleMetrics";

/// JSON schema of the `/metrics` messages ([`StepMetrics`]).
///
/// Every property has one type name: the JSON-schema readers of Foxglove and Lichtblick do not take
/// a list of types (`["number", "null"]`) and drop the whole channel for one. A value that can be
/// missing is left out of the message instead of written as `null`.
pub(crate) const STEP_SCHEMA: &str = r#"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "cairn.StepMetrics",
  "description": "One step of the cairn design loop: a drawn stone and what became of it",
  "type": "object",
  "properties": {
    "step": { "type": "integer", "minimum": 0, "description": "Zero-based step number" },
    "stone_id": { "type": "integer", "minimum": 0, "description": "Stone id (index in the stock)" },
    "stone_name": { "type": "string", "description": "Stone name (file stem), empty if unknown" },
    "pose_index": { "type": "integer", "minimum": 0, "description": "Index of the winning pose (absent when no pose was chosen)" },
    "objective": { "type": "number", "description": "Objective of the chosen candidate (absent when none)" },
    "n_feasible": { "type": "integer", "minimum": 0, "description": "Feasible positions over all poses" },
    "verdict": {
      "type": "string",
      "enum": ["placed", "no_feasible_position", "not_stable", "physics", "no_exact_position",
               "settled_out_of_place", "assembly", "check_failed"],
      "description": "placed, or why the stone was rejected"
    },
    "placed": { "type": "boolean", "description": "Whether the stone was placed" },
    "density": { "type": "number", "description": "Packing density of the built part after this step (absent when undefined)" },
    "n_placed": { "type": "integer", "minimum": 0, "description": "Stones placed after this step" },
    "layer": { "type": "integer", "minimum": 0, "description": "Layer index (0 when not layered)" },
    "times": {
      "type": "object",
      "description": "Wall-clock seconds per phase of this step",
      "properties": {
        "kernels_s": { "type": "number" },
        "metrics_s": { "type": "number" },
        "stability_s": { "type": "number" },
        "exact_s": { "type": "number" },
        "physics_s": { "type": "number" },
        "assembly_s": { "type": "number" },
        "update_s": { "type": "number" },
        "total_s": { "type": "number" }
      },
      "required": ["kernels_s", "metrics_s", "stability_s", "exact_s", "physics_s",
                   "assembly_s", "update_s", "total_s"]
    }
  },
  "required": ["step", "stone_id", "stone_name", "n_feasible", "verdict", "placed", "n_placed",
               "layer", "times"]
}"#;

/// JSON schema of the `/settle` messages ([`SettleMetrics`]).
pub(crate) const SETTLE_SCHEMA: &str = r#"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "cairn.SettleMetrics",
  "description": "One recorded frame of a settle simulation",
  "type": "object",
  "properties": {
    "sim_time_s": { "type": "number", "description": "Simulated time since the start of the settle" },
    "n_stones": { "type": "integer", "minimum": 0 },
    "max_speed_mps": { "type": "number", "description": "Largest stone speed, m/s" },
    "mean_speed_mps": { "type": "number", "description": "Mean stone speed, m/s" },
    "n_moving": { "type": "integer", "minimum": 0, "description": "Stones faster than 0.01 m/s" },
    "formwork": { "type": "boolean", "description": "Whether the formwork stands (false without formwork and once it is struck)" }
  },
  "required": ["sim_time_s", "n_stones", "max_speed_mps", "mean_speed_mps", "n_moving", "formwork"]
}"#;

/// Seconds per phase, as in [`cairn_planner::PhaseTimes`] plus their sum.
#[derive(Serialize)]
pub(crate) struct Times {
    kernels_s: f64,
    metrics_s: f64,
    stability_s: f64,
    exact_s: f64,
    physics_s: f64,
    assembly_s: f64,
    update_s: f64,
    total_s: f64,
}

/// One `/metrics` message.
#[derive(Serialize)]
pub(crate) struct StepMetrics<'a> {
    step: usize,
    stone_id: u32,
    stone_name: &'a str,
    #[serde(skip_serializing_if = "Option::is_none")]
    pose_index: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    objective: Option<f64>,
    n_feasible: usize,
    verdict: &'static str,
    placed: bool,
    #[serde(skip_serializing_if = "Option::is_none")]
    density: Option<f64>,
    n_placed: usize,
    layer: usize,
    times: Times,
}

impl<'a> StepMetrics<'a> {
    /// The metrics of `event`; `stone_name` is the name registered for its stone.
    pub(crate) fn new(event: &StepEvent, stone_name: &'a str) -> Self {
        let t = event.times;
        let finite = |x: f64| x.is_finite().then_some(x);
        StepMetrics {
            step: event.step,
            stone_id: event.stone.0,
            stone_name,
            pose_index: event.pose_index,
            objective: event.objective.and_then(finite),
            n_feasible: event.n_feasible,
            verdict: event.rejected.map_or("placed", |r| r.as_str()),
            placed: event.rejected.is_none(),
            density: finite(event.density),
            n_placed: event.n_placed,
            layer: event.layer,
            times: Times {
                kernels_s: t.kernels_s,
                metrics_s: t.metrics_s,
                stability_s: t.stability_s,
                exact_s: t.exact_s,
                physics_s: t.physics_s,
                assembly_s: t.assembly_s,
                update_s: t.update_s,
                total_s: t.kernels_s
                    + t.metrics_s
                    + t.stability_s
                    + t.exact_s
                    + t.physics_s
                    + t.assembly_s
                    + t.update_s,
            },
        }
    }
}

/// One `/settle` message.
#[derive(Serialize)]
pub(crate) struct SettleMetrics {
    /// Simulated seconds since the start of the settle.
    pub(crate) sim_time_s: f64,
    /// Number of stones in the frame.
    pub(crate) n_stones: usize,
    /// Largest speed, m/s.
    pub(crate) max_speed_mps: f64,
    /// Mean speed, m/s.
    pub(crate) mean_speed_mps: f64,
    /// Stones faster than [`MOVING_SPEED`].
    pub(crate) n_moving: usize,
    /// Whether the structure's formwork stands at this frame.
    pub(crate) formwork: bool,
}

/// A stone faster than this (m/s) counts as moving in [`SettleMetrics::n_moving`].
pub(crate) const MOVING_SPEED: f64 = 0.01;

impl SettleMetrics {
    /// Summary statistics of the speeds (m/s) of one frame; non-finite speeds count as moving.
    pub(crate) fn new(sim_time_s: f64, formwork: bool, speeds: impl Iterator<Item = f64>) -> Self {
        let (mut n, mut max, mut sum, mut moving) = (0usize, 0.0f64, 0.0f64, 0usize);
        for s in speeds {
            n += 1;
            if s.is_finite() {
                max = max.max(s);
                sum += s;
            }
            if !(s.is_finite() && s <= MOVING_SPEED) {
                moving += 1;
            }
        }
        SettleMetrics {
            sim_time_s,
            n_stones: n,
            max_speed_mps: max,
            mean_speed_mps: if n == 0 { 0.0 } else { sum / n as f64 },
            n_moving: moving,
            formwork,
        }
    }
}
