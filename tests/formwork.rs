//! `formwork = true`: a small wall planned in its formwork, checked in it and after striking it.

use std::path::Path;

use cairn_planner::read_mesh;
use nalgebra::{Point3, Quaternion, Translation3, UnitQuaternion};
use serde_json::Value;

use crate::util::{TestDir, assert_clean_error, assert_success};

/// Length (x) and width (y) of the wall, metres.
const LENGTH: f64 = 0.3;
const WIDTH: f64 = 0.16;

fn config(formwork: bool) -> String {
    format!(
        r#"
seed = 3
[stock]
path = "stones"
[structure]
kind = "wall"
length = {LENGTH}
width = {WIDTH}
height = 0.14
layer_height = 0.07
formwork = {formwork}
[planner]
voxel_size = 0.01
yaw_steps = 6
max_consecutive_failures = 6
layer_patience = 3
max_stones = 6
[physics]
local_check = true
global_check = true
duration = 2.0
[output]
mcap = false
"#
    )
}

fn read_json(path: &Path) -> Value {
    let text = std::fs::read_to_string(path).expect("reading json");
    serde_json::from_str(&text).expect("valid json")
}

/// How far the stone of layout entry `entry` reaches beyond the wall's four vertical faces at the
/// settled pose `settled` (world = R·(scale·p) + t), metres (negative: inside all four).
fn breach(layout: &Value, entry: &Value, settled: &Value) -> f64 {
    let root = Path::new(layout["mesh_root"].as_str().expect("mesh_root"));
    let mesh = read_mesh(&root.join(entry["mesh"].as_str().expect("mesh"))).expect("mesh file");
    let scale = entry["scale"].as_f64().expect("scale");
    let f = |v: &Value| v.as_f64().expect("number");
    let (p, o) = (&settled["position"], &settled["orientation"]);
    let rotation = UnitQuaternion::from_quaternion(Quaternion::new(
        f(&o["w"]),
        f(&o["x"]),
        f(&o["y"]),
        f(&o["z"]),
    ));
    let pose = Translation3::new(f(&p[0]), f(&p[1]), f(&p[2])) * rotation;
    mesh.vertices
        .iter()
        .map(|v| pose * Point3::from(v.coords * scale))
        .map(|w| (-w.x).max(w.x - LENGTH).max(-w.y).max(w.y - WIDTH))
        .fold(f64::NEG_INFINITY, f64::max)
}

#[test]
fn a_wall_in_formwork_is_held_by_it_then_checked_without_it() {
    let dir = TestDir::new();
    dir.small_stones(16, 5);
    dir.write("wall.toml", config(true));
    assert_success(&dir.cairn(&["plan", "wall.toml", "--quiet", "--out", "out"]));
    let layout = read_json(&dir.path().join("out/layout.json"));
    assert_eq!(layout["config"]["structure"]["formwork"], Value::Bool(true));
    let stones = layout["stones"].as_array().expect("stones");
    assert!(stones.len() >= 3, "only {} stones placed", stones.len());

    let settle = read_json(&dir.path().join("out/settle.json"));
    assert_eq!(settle["formwork"], Value::Bool(true));
    assert!((settle["simulated_s"].as_f64().unwrap() - 4.0).abs() < 1e-9, "{settle}");
    let held = &settle["with_formwork"];
    assert!((held["simulated_s"].as_f64().unwrap() - 2.0).abs() < 1e-9, "{held}");
    assert!(held["stands"].is_boolean() && settle["stands"].is_boolean());
    let (first, last) = (held["stones"].as_array().unwrap(), settle["stones"].as_array().unwrap());
    assert_eq!((first.len(), last.len()), (stones.len(), stones.len()));
    for (entry, phase1) in stones.iter().zip(first) {
        assert_eq!(phase1["order"], entry["order"]);
        // A fixed half-space stops a stone: none gets beyond a formwork face by more than 2 mm
        // (f32 and the contact solver's slop leave about 0.5 mm) further than it started. A
        // blueprint pose that itself reaches past the boundary (a voxel-exact pose can, by up to
        // a voxel; measured here: stone 0 planned 10 mm out, 5.1 mm after its local check, 4.9 mm
        // at the strike) is pushed back only slowly against the ground's friction, so the bound
        // is taken from the pose the global check starts from; with exact blueprints that is
        // within 1 mm and the bound is a couple of millimetres outright.
        let start = breach(&layout, entry, entry).max(0.0);
        let out = breach(&layout, entry, &phase1["settled"]);
        // Exact blueprints start inside the boundary (within 1 mm).
        assert!(start <= 0.001, "stone {} starts {start} m beyond the formwork", entry["order"]);
        assert!(
            out < start + 0.002,
            "stone {} is {out} m beyond the formwork, {start} m at the start",
            entry["order"]
        );
    }
    // The displacement is measured from the blueprint in both phases: each phase's maximum is
    // its stones' maximum.
    for phase in [held, &settle] {
        let max = phase["stones"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| s["displacement"].as_f64().unwrap())
            .fold(0.0, f64::max);
        assert_eq!(phase["max_displacement"].as_f64(), Some(max));
    }

    // `cairn settle` reads the formwork from the layout's config and gives the same two phases.
    assert_success(&dir.cairn(&["settle", "out/layout.json", "--out", "again"]));
    let again = read_json(&dir.path().join("again/settle.json"));
    assert_eq!(again["with_formwork"], settle["with_formwork"]);
    assert_eq!(again["stones"], settle["stones"]);
}

#[test]
fn a_wall_without_formwork_reports_one_phase() {
    let dir = TestDir::new();
    dir.small_stones(16, 5);
    dir.write("wall.toml", config(false).replace("max_stones = 6", "max_stones = 3"));
    assert_success(&dir.cairn(&["plan", "wall.toml", "--quiet", "--out", "out"]));
    let settle = read_json(&dir.path().join("out/settle.json"));
    assert_eq!(settle["formwork"], Value::Bool(false));
    assert!(settle.get("with_formwork").is_none(), "{settle}");
    assert!((settle["simulated_s"].as_f64().unwrap() - 2.0).abs() < 1e-9, "{settle}");
}

#[test]
fn the_step_cap_bounds_both_phases_of_the_check_in_formwork() {
    let dir = TestDir::new();
    // 600 s at 0.01 s: 60 000 steps a phase, within the cap of 100 000 for one phase; the check
    // with formwork simulates two, 120 000 steps. Refused before anything is planned.
    let long = |formwork: bool| config(formwork).replace("duration = 2.0", "duration = 600.0");
    dir.write("long.toml", long(true));
    let out = dir.cairn(&["plan", "long.toml", "--quiet"]);
    assert_clean_error(&out, &["long.toml", "duration", "120000 steps", "100000", "formwork"]);
    // One phase over the cap is refused as before.
    dir.write("longer.toml", long(false).replace("duration = 600.0", "duration = 1001.0"));
    let out = dir.cairn(&["plan", "longer.toml", "--quiet"]);
    assert_clean_error(&out, &["longer.toml", "duration", "100100 steps"]);
}
