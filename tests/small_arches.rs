//! Small arches planned with the local physical check on their centering (`formwork = true`, as the
//! shipped arch configs are) close, and the closure is checked independently on the real meshes:
//! the triangular ones of 50°, 60° and 70°, and the round and 50° ones whose stones also rest on
//! the centering (`rest_on_centering = true`, as `assets/arch-round.toml` and `arch-tri50.toml`
//! plan). Without the centering the 60° arch does not close, nor does the round one without
//! resting on it. In the assembly mode (`stability = "assembly"`) the round one closes standing
//! on its centering with every stone free, as rapier judges the blueprint (`cairn settle`).

use std::collections::VecDeque;
use std::path::Path;

use cairn_planner::exact::{Solid, gap_to_box_within, gap_within};
use cairn_planner::{Aabb, ClosedMesh, read_mesh};
use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion};
use serde_json::Value;

use crate::util::{TestDir, assert_success};

/// Inner span, base thickness and depth of the small arches, metres.
const SPAN: f64 = 0.24;
const BASE: f64 = 0.1;
const DEPTH: f64 = 0.08;
/// docs/method.md's contact tolerance.
const CONTACT_TOLERANCE: f64 = 0.002;

/// The inner profile of a small arch: `None` for the round one, or a triangle's base angle.
fn config(
    base_angle_deg: Option<f64>,
    formwork: bool,
    rest_on_centering: bool,
    seed: u64,
) -> String {
    let profile = match base_angle_deg {
        None => "profile = \"round\"".to_string(),
        Some(angle) => format!("profile = \"triangle\"\nbase_angle_deg = {angle}"),
    };
    format!(
        r#"
seed = {seed}
[stock]
path = "stones"
draw = "with_replacement"
[structure]
kind = "arch"
{profile}
span = {SPAN}
base_thickness = {BASE}
crown_height = 0.08
depth = {DEPTH}
formwork = {formwork}
rest_on_centering = {rest_on_centering}
[planner]
voxel_size = 0.01
yaw_steps = 6
max_draws = 150
[physics]
local_check = true
global_check = false
[output]
mcap = false
"#
    )
}

fn read_json(path: &Path) -> Value {
    let text = std::fs::read_to_string(path).expect("reading json");
    serde_json::from_str(&text).expect("valid json")
}

/// Each placed stone of a layout as a solid in its mesh file's frame (scaled) and its pose
/// (world = R·(scale·p) + t).
fn placed_solids(layout: &Value) -> Vec<(Solid, Isometry3<f64>)> {
    let root = Path::new(layout["mesh_root"].as_str().expect("mesh_root"));
    let f = |v: &Value| v.as_f64().expect("number");
    layout["stones"]
        .as_array()
        .expect("stones")
        .iter()
        .map(|entry| {
            let mut mesh = read_mesh(&root.join(entry["mesh"].as_str().expect("mesh"))).unwrap();
            let scale = f(&entry["scale"]);
            for v in &mut mesh.vertices {
                *v = Point3::from(v.coords * scale);
            }
            let solid = Solid::new(&ClosedMesh::new(mesh).expect("a closed mesh"));
            let (p, o) = (&entry["position"], &entry["orientation"]);
            let rotation = UnitQuaternion::from_quaternion(Quaternion::new(
                f(&o["w"]),
                f(&o["x"]),
                f(&o["y"]),
                f(&o["z"]),
            ));
            (solid, Translation3::new(f(&p[0]), f(&p[1]), f(&p[2])) * rotation)
        })
        .collect()
}

/// Whether the stones join the ground under the left pier to the ground under the right one
/// through contacts within the tolerance: a breadth-first search over every pair.
fn joined(stones: &[(Solid, Isometry3<f64>)]) -> bool {
    let (half, outer) = (SPAN / 2.0, SPAN / 2.0 + BASE);
    let base = |x0: f64, x1: f64| Aabb {
        min: Point3::new(x0, 0.0, -1.0),
        max: Point3::new(x1, DEPTH, 0.0),
    };
    let (left, right) = (base(-outer, -half), base(half, outer));
    let on = |n: usize, b: &Aabb| {
        gap_to_box_within(&stones[n].0, &stones[n].1, b, CONTACT_TOLERANCE).is_some()
    };
    let mut reached: Vec<bool> = (0..stones.len()).map(|n| on(n, &left)).collect();
    let mut queue: VecDeque<usize> = (0..stones.len()).filter(|&n| reached[n]).collect();
    while let Some(n) = queue.pop_front() {
        for m in 0..stones.len() {
            if !reached[m]
                && gap_within(
                    &stones[n].0,
                    &stones[n].1,
                    &stones[m].0,
                    &stones[m].1,
                    CONTACT_TOLERANCE,
                )
                .is_some()
            {
                reached[m] = true;
                queue.push_back(m);
            }
        }
    }
    (0..stones.len()).any(|n| reached[n] && on(n, &right))
}

/// Plans a small arch and asserts that it closed, that a chain of real contacts joins its bases,
/// and that the last stone closed it.
fn assert_closes(dir: &TestDir, name: &str, config: String) {
    dir.write(&format!("{name}.toml"), config);
    let out_dir = format!("out-{name}");
    assert_success(&dir.cairn(&["plan", &format!("{name}.toml"), "--quiet", "--out", &out_dir]));
    let layout = read_json(&dir.path().join(&out_dir).join("layout.json"));
    let summary = &layout["summary"];
    assert_eq!(summary["closed"], Value::Bool(true), "{name}: {summary}");
    assert_eq!(summary["stop_reason"], "complete", "{name}: {summary}");
    let stones = placed_solids(&layout);
    assert!(joined(&stones), "{name}: no chain of real contacts joins the bases");
    // Closed by the last stone, not before.
    assert!(!joined(&stones[..stones.len() - 1]), "{name}: joined before the last stone");
}

/// Plans a small arch and asserts that it did not close within its 150 draws.
fn assert_stays_open(dir: &TestDir, name: &str, config: String) {
    dir.write(&format!("{name}.toml"), config);
    let out_dir = format!("out-{name}");
    let out = dir.cairn(&["plan", &format!("{name}.toml"), "--quiet", "--out", &out_dir]);
    assert!(!out.status.success(), "{name} closed");
    let layout = read_json(&dir.path().join(&out_dir).join("layout.json"));
    assert_eq!(layout["summary"]["closed"], Value::Bool(false), "{name}");
    assert_eq!(layout["summary"]["drawn"], 150, "{name}");
    assert!(!joined(&placed_solids(&layout)), "{name}");
}

#[test]
fn small_triangular_arches_close_on_their_centering() {
    let dir = TestDir::new();
    dir.small_stones(24, 3);
    // Measured after the exact push-out became a cutting-plane search (the layouts changed): the
    // 50° arch closes at seed 4 (18 draws), the 60° one at seed 4 (18 draws), the 70° one at
    // seed 3 (48 draws); the other seeds of 1–5 stay open within 150 draws (the piers' inner
    // faces go vertical under the crown, as in the full-size ArchTri50's runs that stay open).
    for (angle, seed) in [(50.0, 4), (60.0, 4), (70.0, 3)] {
        assert_closes(&dir, &format!("arch{angle}"), config(Some(angle), true, false, seed));
    }
}

#[test]
fn small_arches_close_resting_on_their_centering() {
    // With the centering in G a stone may be laid on it as a voussoir, and the ring closes along
    // the intrados: the round arch at seed 1 (12 stones of 19 draws; seed 5 closes too, in 18),
    // the 50° one at seed 1 (10 of 13; seeds 2, 3 and 5 in 22, 28 and 18).
    let dir = TestDir::new();
    dir.small_stones(24, 3);
    assert_closes(&dir, "round", config(None, true, true, 1));
    assert_closes(&dir, "arch50", config(Some(50.0), true, true, 1));
}

/// A small round arch resting on its centering, with the global check, in `stability`.
fn checked_round_arch(seed: u64, stability: &str) -> String {
    config(None, true, true, seed)
        .replace("global_check = false", "global_check = true")
        .replace("max_draws = 150", &format!("max_draws = 150\nstability = \"{stability}\""))
}

/// `cairn settle` on a planned layout (in its formwork for 5 s, then struck): its report.
fn settled(dir: &TestDir, out_dir: &str) -> Value {
    assert_success(&dir.cairn(&["settle", &format!("{out_dir}/layout.json"), "--quiet"]));
    read_json(&dir.path().join(out_dir).join("settle/settle.json"))
}

#[test]
fn in_the_assembly_mode_the_small_round_arch_stands_on_its_centering() {
    // Every placement must leave the arch standing with every stone free and the centering held
    // (it stays until the arch closes), so the closed arch stands on its centering; the stage
    // at closure strikes it. Judged independently by rapier on the blueprint as written
    // (`cairn settle`). Measured: seeds 1 and 5 close in 12 and 10 stones (19 and 18 draws),
    // within 0.06 and 0.07 mm in their formwork, each collapsing once struck. (Seed 3 closes in
    // 14 stones, but its last placement's check settled the earlier stones into contact, and the
    // blueprint took those poses, so they join the bases without the last stone; seed 2 stays
    // open in 150 draws.)
    // Planned the paper's way (`stability = "local"`), seeds 1 and 5 close too and also stand
    // in the formwork (9.4 and 3.3 mm): on these small stones the assembly mode's gain is not
    // on the centering but in what it refuses (every open prefix stands, checked below).
    let dir = TestDir::new();
    dir.small_stones(24, 3);
    for seed in [1, 5] {
        let name = format!("round{seed}");
        assert_closes(&dir, &name, checked_round_arch(seed, "assembly"));
        let out_dir = format!("out-{name}");
        let settle = settled(&dir, &out_dir);
        let in_formwork = &settle["with_formwork"];
        assert_eq!(in_formwork["stands"], Value::Bool(true), "{name}: {in_formwork}");
        // The one stage, at closure, is the struck check: `cairn settle`'s verdict exactly.
        let layout = read_json(&dir.path().join(&out_dir).join("layout.json"));
        let stages = layout["summary"]["stages"].as_array().expect("stages");
        assert_eq!(stages.len(), 1, "{name}: {stages:?}");
        assert_eq!(stages[0]["stands"], settle["stands"], "{name}");
        assert_eq!(stages[0]["max_displacement"], settle["max_displacement"], "{name}");
        // `cairn check --stages` judges every prefix as the planner did: each stone was accepted
        // standing on the held centering, so every open prefix stands; struck at closure, the
        // closed arch is the first stage to fall (it collapses, as `cairn settle` found).
        let check = dir.cairn(&["check", &format!("{out_dir}/layout.json"), "--stages"]);
        let report = String::from_utf8_lossy(&check.stdout);
        let placed = layout["summary"]["placed"].as_u64().expect("placed");
        assert_eq!(settle["stands"], Value::Bool(false), "{name}");
        assert!(
            report.contains(&format!(", global check {placed}\n")),
            "{name}: the first stage to fall should be the closure, {placed}:\n{report}"
        );
    }
}

#[test]
fn without_resting_on_its_centering_the_small_round_arch_does_not_close() {
    // The same round arch with the centering only in the physics checks: nothing in G lies under
    // the crown, so both piers rise to the top with vertical inner faces and no stone can be laid
    // into the slot between them (seeds 1–3: 15–16 stones placed of 150 draws, open).
    let dir = TestDir::new();
    dir.small_stones(24, 3);
    assert_stays_open(&dir, "round", config(None, true, false, 2));
}

#[test]
fn without_its_centering_the_small_arch_does_not_close() {
    // The same 60° arch with the stones free in their local check: those that lean out over the
    // opening roll off their pier, and the budget runs out with the arch open.
    let dir = TestDir::new();
    dir.small_stones(24, 3);
    // The seed at which it closes on its centering (above).
    assert_stays_open(&dir, "arch60", config(Some(60.0), false, false, 3));
}
