//! Plan small walls end to end, reload `layout.json` and check it independently: every stone is
//! re-read from its mesh file and re-rasterized at its recorded pose.

use std::path::Path;

use cairn_planner::{
    ClosedMesh, MassProperties, StabilityParams, TriMesh, WallParams, read_mesh,
    stability_of_voxels, wall,
};
use cairn_voxel::{BitGrid, rasterize_trimesh};
use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion};
use serde_json::Value;

use crate::util::{TestDir, assert_success};

const WALL: &str = r#"
seed = 4
[stock]
path = "stones"
[structure]
kind = "wall"
length = 0.3
width = 0.16
height = 0.14
layer_height = 0.07
[planner]
voxel_size = 0.01
yaw_steps = 6
max_consecutive_failures = 6
layer_patience = 3
[physics]
local_check = false
[output]
mcap = false
"#;

fn read_json(path: &Path) -> Value {
    let text = std::fs::read_to_string(path).expect("reading json");
    serde_json::from_str(&text).expect("valid json")
}

fn pose_of(entry: &Value) -> Isometry3<f64> {
    pose_in(&entry["position"], &entry["orientation"])
}

fn pose_in(p: &Value, o: &Value) -> Isometry3<f64> {
    let f = |v: &Value| v.as_f64().expect("number");
    let rotation = UnitQuaternion::from_quaternion(Quaternion::new(
        f(&o["w"]),
        f(&o["x"]),
        f(&o["y"]),
        f(&o["z"]),
    ));
    Isometry3::from_parts(Translation3::new(f(&p[0]), f(&p[1]), f(&p[2])), rotation)
}

/// The stone's mesh in metres, in its file's frame.
fn file_mesh(layout: &Value, entry: &Value) -> TriMesh {
    let root = Path::new(layout["mesh_root"].as_str().expect("mesh_root"));
    let mesh = read_mesh(&root.join(entry["mesh"].as_str().expect("mesh"))).expect("mesh file");
    mesh.scaled(entry["scale"].as_f64().expect("scale"))
}

#[test]
fn planned_wall_has_no_overlap_stays_inside_and_every_stone_passes_st() {
    let dir = TestDir::new();
    dir.small_stones(24, 11);
    dir.write("wall.toml", WALL);
    let out = dir.cairn(&["plan", "wall.toml", "--quiet"]);
    assert_success(&out);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("packing density"), "{stdout}");

    let layout = read_json(&dir.path().join("wall/layout.json"));
    assert_eq!(layout["schema"], "cairn.layout");
    let stones = layout["stones"].as_array().expect("stones");
    assert!(stones.len() >= 3, "only {} stones placed", stones.len());
    assert_eq!(layout["summary"]["placed"].as_u64(), Some(stones.len() as u64));

    let structure = wall(
        &WallParams { length: 0.3, width: 0.16, height: 0.14, layer_height: Some(0.07) },
        0.01,
    )
    .expect("wall");
    let spec = *structure.space.spec();
    let mut support = structure.space.ground().clone();
    let boundary = structure.space.base_boundary();
    let params = StabilityParams { delta: 0.01, alpha: 0.005 };
    for entry in stones {
        let mesh = file_mesh(&layout, entry);
        // The voxel rules hold at the grid position the search chose; the placed pose is the
        // push-out of it that clears the real mesh (checked by `cairn check` below).
        let voxel_pose = &entry["voxel_pose"];
        let pose = pose_in(&voxel_pose["position"], &voxel_pose["orientation"]);
        let shift = pose_of(entry).translation.vector - pose.translation.vector;
        assert!(shift.norm() <= 0.01 + 1e-9, "stone {}: {shift:?}", entry["order"]);
        let mut voxels = BitGrid::new(spec);
        rasterize_trimesh(&mut voxels, &mesh.vertices, &mesh.triangles, &pose).expect("rasterize");
        assert!(voxels.count_ones() > 0);
        let mut overlap = 0;
        for v in voxels.iter_ones() {
            assert!(!boundary.get(v), "stone {} leaves the boundary at {v:?}", entry["order"]);
            overlap += usize::from(support.get(v));
        }
        assert_eq!(overlap, 0, "stone {} overlaps ground or earlier stones", entry["order"]);
        let closed = ClosedMesh::new(mesh).expect("closed");
        let com = pose * MassProperties::of(&closed).center_of_mass;
        let st = stability_of_voxels(&support, &voxels, &com, &params);
        assert!(st.stable, "stone {} fails ST at its recorded pose: {st:?}", entry["order"]);
        support.or_assign(&voxels);
    }
    // The blueprint on the real meshes: nothing interpenetrates or leaves the wall by 1 mm.
    let check = dir.cairn(&["check", "wall/layout.json"]);
    assert_success(&check);
    assert!(String::from_utf8_lossy(&check.stdout).contains(": pass"));
    let summary = &layout["summary"];
    for key in ["max_overlap_m", "max_boundary_breach_m", "max_ground_penetration_m"] {
        let value = summary[key].as_f64().expect(key);
        assert!((0.0..=0.001).contains(&value), "{key} = {value}");
    }
    // Each stone's fall when let go, and the summary's figures of them.
    let falls: Vec<f64> = stones.iter().map(|s| s["fall_m"].as_f64().expect("fall_m")).collect();
    assert!(falls.iter().all(|f| (0.0..=0.05).contains(f)), "{falls:?}");
    let farthest = falls.iter().copied().fold(0.0, f64::max);
    assert_eq!(summary["max_fall_m"].as_f64(), Some(farthest));
    let over = falls.iter().filter(|f| **f > 0.001).count();
    assert_eq!(summary["falls_over_tolerance"].as_u64(), Some(over as u64));
    let ply = std::fs::read(dir.path().join("wall/structure.ply")).expect("structure.ply");
    assert!(ply.starts_with(b"ply\nformat binary_little_endian 1.0\n"));
}

#[test]
fn determinism_same_seed_same_layout_any_thread_count() {
    let dir = TestDir::new();
    dir.small_stones(16, 3);
    dir.write("wall.toml", WALL);
    let mut runs = Vec::new();
    for (threads, out) in [("1", "a"), ("2", "b"), ("2", "c")] {
        let output =
            dir.cairn(&["plan", "wall.toml", "--quiet", "--threads", threads, "--out", out]);
        assert_success(&output);
        let layout = read_json(&dir.path().join(out).join("layout.json"));
        runs.push(layout["stones"].clone());
    }
    assert!(!runs[0].as_array().expect("stones").is_empty());
    assert_eq!(runs[0], runs[1], "1 thread and 2 threads differ");
    assert_eq!(runs[1], runs[2], "two runs with the same seed differ");
    let output = dir.cairn(&["plan", "wall.toml", "--quiet", "--seed", "99", "--out", "d"]);
    assert_success(&output);
    let other = read_json(&dir.path().join("d/layout.json"));
    assert_ne!(other["stones"], runs[0], "a different seed should change the layout");
}

#[test]
fn config_paths_are_relative_to_the_config_file() {
    let dir = TestDir::new();
    dir.small_stones(6, 2);
    // The same config run from its own folder and from its parent gives the same layout.
    let sub = dir.path().join("site");
    std::fs::create_dir_all(&sub).expect("mkdir");
    std::fs::rename(dir.path().join("stones"), sub.join("stones")).expect("move stones");
    dir.write("site/wall.toml", WALL);
    let from_parent = dir.cairn(&["plan", "site/wall.toml", "--quiet"]);
    assert_success(&from_parent);
    let a = read_json(&sub.join("wall/layout.json"));
    let from_site = std::process::Command::new(env!("CARGO_BIN_EXE_cairn"))
        .args(["plan", "wall.toml", "--quiet", "--out", "again"])
        .current_dir(&sub)
        .output()
        .expect("run");
    assert_success(&from_site);
    let b = read_json(&sub.join("again/layout.json"));
    assert_eq!(a["stones"], b["stones"]);
}

#[test]
fn settle_judges_a_planned_layout_and_stones_override_the_stock() {
    let dir = TestDir::new();
    // The config's own stock folder does not exist: `--stones` replaces it.
    dir.small_stones(10, 6);
    std::fs::rename(dir.path().join("stones"), dir.path().join("mine")).expect("rename");
    dir.write("wall.toml", WALL);
    assert_success(&dir.cairn(&[
        "plan",
        "wall.toml",
        "--quiet",
        "--stones",
        "mine",
        "--scale",
        "1.0",
    ]));
    let layout = read_json(&dir.path().join("wall/layout.json"));
    let n = layout["stones"].as_array().expect("stones").len();
    assert!(n > 0);
    assert!(layout["stones"][0]["mesh"].as_str().expect("mesh").starts_with("mine/"));
    let out = dir.cairn(&["settle", "wall/layout.json"]);
    assert_success(&out);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("global check: the structure"), "{stdout}");
    let settle = read_json(&dir.path().join("wall/settle/settle.json"));
    let stones = settle["stones"].as_array().expect("stones");
    assert_eq!(stones.len(), n);
    // The verdict is the conjunction of the per-stone limits.
    let all_stand = stones.iter().all(|s| s["stands"].as_bool().expect("bool"));
    assert_eq!(settle["stands"].as_bool(), Some(all_stand));
    assert!(dir.path().join("wall/settle/run.mcap").exists());
}

/// An OBJ box from `min` to `max`, outward triangles.
fn box_obj(min: [f64; 3], max: [f64; 3]) -> String {
    let mesh = TriMesh::cuboid(Point3::from(min), Point3::from(max));
    let mut obj = String::new();
    for v in &mesh.vertices {
        obj.push_str(&format!("v {} {} {}\n", v.x, v.y, v.z));
    }
    for t in &mesh.triangles {
        obj.push_str(&format!("f {} {} {}\n", t[0] + 1, t[1] + 1, t[2] + 1));
    }
    obj
}

#[test]
fn custom_structure_from_the_users_meshes() {
    let dir = TestDir::new();
    dir.small_stones(12, 7);
    // A stacking region on a raised plinth, in centimetres: stones must stay inside the region.
    dir.write("geometry/region.obj", box_obj([0.0, 0.0, 5.0], [30.0, 16.0, 17.0]));
    dir.write("geometry/plinth.obj", box_obj([-10.0, -10.0, -5.0], [40.0, 26.0, 5.0]));
    dir.write(
        "custom.toml",
        "seed = 3\n[structure]\nkind = \"custom\"\nregion = \"geometry/region.obj\"\n\
         ground = \"geometry/plinth.obj\"\nmesh_scale = 0.01\n[planner]\nyaw_steps = 6\n\
         max_consecutive_failures = 6\n[physics]\nlocal_check = false\n[output]\nmcap = false\n",
    );
    assert_success(&dir.cairn(&["plan", "custom.toml", "--quiet"]));
    let layout = read_json(&dir.path().join("custom/layout.json"));
    let stones = layout["stones"].as_array().expect("stones");
    assert!(!stones.is_empty(), "nothing placed in the custom region");
    for entry in stones {
        let mesh = file_mesh(&layout, entry);
        let pose = pose_of(entry);
        for v in &mesh.vertices {
            let w = pose * v;
            // Inside the region (the placed pose clears the real meshes), within 1 mm.
            let tol = 0.001;
            assert!(w.x > -tol && w.x < 0.30 + tol && w.y > -tol && w.y < 0.16 + tol, "{w:?}");
            assert!(
                w.z > 0.05 - tol && w.z < 0.18,
                "stone below the plinth top or above the region: {w:?}"
            );
        }
    }
    assert_success(&dir.cairn(&["check", "custom/layout.json"]));
}

/// `cairn check` against a hand-made defect: stone 0 lowered until its lowest vertex is 4 mm
/// below the ground reads 4 mm into the ground and fails; the untouched layout passes.
#[test]
fn check_measures_a_stone_pushed_into_the_ground() {
    let dir = TestDir::new();
    dir.small_stones(24, 11);
    dir.write("wall.toml", WALL);
    assert_success(&dir.cairn(&["plan", "wall.toml", "--quiet"]));
    let path = dir.path().join("wall/layout.json");
    assert_success(&dir.cairn(&["check", "wall/layout.json"]));
    let mut layout = read_json(&path);
    let entry = layout["stones"][0].clone();
    let mesh = file_mesh(&layout, &entry);
    let pose = pose_of(&entry);
    let lowest = mesh.vertices.iter().map(|v| (pose * v).z).fold(f64::INFINITY, f64::min);
    let z = entry["position"][2].as_f64().expect("z");
    layout["stones"][0]["position"][2] = Value::from(z - lowest - 0.004);
    std::fs::write(dir.path().join("wall/moved.json"), layout.to_string()).expect("write");
    let out = dir.cairn(&["check", "wall/moved.json", "--tolerance", "0.001"]);
    assert_eq!(out.status.code(), Some(1), "{out:?}");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("FAIL"), "{stdout}");
    assert!(
        stdout.contains("stones into the ground                 1 (deepest 4.000 mm)"),
        "{stdout}"
    );
}

/// `cairn check` measures how far a stone would fall when let go: the first stone alone, raised
/// until its lowest vertex is 3 mm above the ground, falls 3 mm; that passes by default and fails
/// with `--max-fall` under 3 mm.
#[test]
fn check_measures_a_stone_that_would_fall() {
    let dir = TestDir::new();
    dir.small_stones(24, 11);
    dir.write("wall.toml", WALL);
    assert_success(&dir.cairn(&["plan", "wall.toml", "--quiet"]));
    let mut layout = read_json(&dir.path().join("wall/layout.json"));
    let entry = layout["stones"][0].clone();
    let mesh = file_mesh(&layout, &entry);
    let pose = pose_of(&entry);
    let lowest = mesh.vertices.iter().map(|v| (pose * v).z).fold(f64::INFINITY, f64::min);
    let z = entry["position"][2].as_f64().expect("z");
    layout["stones"] = Value::Array(vec![entry]);
    layout["stones"][0]["position"][2] = Value::from(z - lowest + 0.003);
    std::fs::write(dir.path().join("wall/raised.json"), layout.to_string()).expect("write");
    let out = dir.cairn(&["check", "wall/raised.json"]);
    assert_success(&out);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("stones that would fall when let go     1 over tolerance, 1 over 2 mm (farthest 3.000 mm)"),
        "{stdout}"
    );
    let out = dir.cairn(&["check", "wall/raised.json", "--max-fall", "0.0029"]);
    assert_eq!(out.status.code(), Some(1), "{out:?}");
    assert!(String::from_utf8_lossy(&out.stdout).contains("FAIL"), "{out:?}");
    assert_success(&dir.cairn(&["check", "wall/raised.json", "--max-fall", "0.0031"]));
    for bad in ["--max-fall=-1", "--max-fall=NaN"] {
        let out = dir.cairn(&["check", "wall/raised.json", bad]);
        crate::util::assert_clean_error(&out, &["--max-fall", "non-negative"]);
    }
}

/// An arch that does not close within its draw budget says so, keeps its partial plan and exits
/// non-zero.
#[test]
fn an_arch_that_runs_out_of_draws_fails_and_keeps_its_plan() {
    let dir = TestDir::new();
    dir.small_stones(8, 5);
    dir.write(
        "arch.toml",
        "seed = 2\n[stock]\npath = \"stones\"\ndraw = \"with_replacement\"\n[structure]\n\
         kind = \"arch\"\nprofile = \"round\"\nspan = 0.4\nbase_thickness = 0.1\n\
         crown_height = 0.1\ndepth = 0.1\n[planner]\nyaw_steps = 2\nmax_draws = 3\n\
         [physics]\nlocal_check = false\nglobal_check = false\n[output]\nmcap = false\n",
    );
    let out = dir.cairn(&["plan", "arch.toml", "--quiet"]);
    assert!(!out.status.success(), "{out:?}");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("the draw budget of 3 draws (`planner.max_draws`) ran out"),
        "{stderr}"
    );
    // One error line; `--quiet` keeps only warnings beside it (here: the local check is off).
    let lines: Vec<&str> = stderr.trim().lines().collect();
    assert_eq!(lines.iter().filter(|l| l.starts_with("error: ")).count(), 1, "{stderr}");
    assert!(
        lines.iter().all(|l| l.starts_with("error: ") || l.starts_with("warning: ")),
        "{stderr}"
    );
    let layout = read_json(&dir.path().join("arch/layout.json"));
    assert_eq!(layout["summary"]["drawn"].as_u64(), Some(3));
    assert_eq!(layout["summary"]["stop_reason"], "draw_budget");
}

/// `planner.stability = "assembly"`: every placement leaves an assembly that stands with every
/// stone free. The layout reports each stone's residual, and `cairn check --assembly`, which
/// rebuilds the contacts from the mesh files at the recorded poses, agrees; with
/// `stability = "local"` there is no assembly report.
#[test]
fn a_wall_planned_with_the_assembly_test_passes_it_in_cairn_check() {
    let dir = TestDir::new();
    dir.small_stones(14, 3);
    let config = WALL
        .replace("[planner]\n", "[planner]\nstability = \"assembly\"\n")
        .replace("local_check = false", "local_check = true");
    let config = config.replace("mcap = false", "mcap = true");
    dir.write("w.toml", &config);
    assert_success(&dir.cairn(&["plan", "w.toml", "--quiet"]));
    let layout = read_json(&dir.path().join("w/layout.json"));
    assert_eq!(layout["summary"]["assembly_stands"], Value::Bool(true), "{}", layout["summary"]);
    let stones = layout["stones"].as_array().expect("stones");
    assert!(stones.len() >= 3, "only {} stones placed", stones.len());
    for entry in stones {
        let residual = entry["assembly"]["residual"].as_f64().expect("a residual");
        assert!((0.0..=1e-3).contains(&residual), "{entry}");
    }
    // The recording draws every stone once more, by its margin, at its blueprint pose.
    let bytes = std::fs::read(dir.path().join("w/run.mcap")).expect("run.mcap");
    let options = mcap::read::Options::IgnoreEndMagic.into();
    let margins: Vec<_> = mcap::MessageStream::new_with_options(&bytes, options)
        .expect("a recording")
        .map(|m| m.expect("a message"))
        .filter(|m| m.channel.topic == "/scene/margins")
        .collect();
    assert_eq!(margins.len(), 1);
    let update =
        <foxglove::messages::SceneUpdate as foxglove::Decode>::decode(&margins[0].data[..])
            .expect("a scene update");
    assert_eq!(update.entities.len(), stones.len());
    for (entity, entry) in update.entities.iter().zip(stones) {
        let shown =
            |key: &str| entity.metadata.iter().find(|kv| kv.key == key).map(|kv| kv.value.clone());
        assert_eq!(shown("order"), Some(entry["order"].to_string()));
        let margin = entry["assembly"]["support_margin"].as_f64();
        assert_eq!(
            shown("support_margin_mm"),
            Some(margin.map_or("none".into(), |m| format!("{:.2}", m * 1e3)))
        );
        let p =
            entity.triangles[0].pose.as_ref().and_then(|p| p.position.as_ref()).expect("a pose");
        let want = pose_of(entry).translation.vector;
        assert!((p.x - want.x).abs() + (p.y - want.y).abs() + (p.z - want.z).abs() < 1e-9);
    }
    let out = dir.cairn(&["check", "w/layout.json", "--assembly"]);
    assert_success(&out);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("assembly test") && stdout.contains(": stands, 0 of"), "{stdout}");
    // Every stage was accepted only if it stood with every stone free, so the finished wall
    // stands in the global check.
    let out = dir.cairn(&["settle", "w/layout.json", "--quiet"]);
    assert_success(&out);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("the structure stands"), "{stdout}");

    dir.write("l.toml", WALL.replace("[planner]\n", "[planner]\nstability = \"local\"\n"));
    assert_success(&dir.cairn(&["plan", "l.toml", "--quiet"]));
    let layout = read_json(&dir.path().join("l/layout.json"));
    assert!(layout["summary"]["assembly_stands"].is_null());
    assert!(layout["stones"][0]["assembly"].is_null());
}

/// `[physics] global_check = true` judges every construction stage: the structure at the end of
/// each layer and at the end, every stone free. The last stage is the finished wall, so its
/// verdict and its worst displacement are exactly what `cairn settle` finds for the layout; the
/// stages' stone counts follow the placements' layers.
#[test]
fn the_global_check_judges_each_layers_end_and_the_last_stage_is_the_settle() {
    let dir = TestDir::new();
    dir.small_stones(14, 3);
    let config = WALL
        .replace("local_check = false", "local_check = true\nglobal_check = true")
        .replace("height = 0.14", "height = 0.21");
    dir.write("w.toml", &config);
    let out = dir.cairn(&["plan", "w.toml", "--quiet"]);
    assert_success(&out);
    let layout = read_json(&dir.path().join("w/layout.json"));
    let stages = layout["summary"]["stages"].as_array().expect("stages");
    let stones = layout["stones"].as_array().expect("stones");
    let layers: Vec<u64> = stones.iter().map(|s| s["layer"].as_u64().expect("a layer")).collect();
    let mut expected = Vec::new();
    for n in 0..layers.len() {
        if layers.get(n + 1) != Some(&layers[n]) {
            expected.push((layers[n] + 1, n as u64 + 1));
        }
    }
    assert!(expected.len() >= 2, "one layer tests nothing: {}", layout["summary"]);
    let got: Vec<(u64, u64)> = stages
        .iter()
        .map(|s| (s["layer"].as_u64().unwrap(), s["placed"].as_u64().unwrap()))
        .collect();
    assert_eq!(got, expected);
    let stdout = String::from_utf8_lossy(&out.stdout);
    let standing = stages.iter().filter(|s| s["stands"] == Value::Bool(true)).count();
    assert!(
        stdout.contains(&format!("stages            {standing} of {}", stages.len())),
        "{stdout}"
    );

    let settle = dir.cairn(&["settle", "w/layout.json", "--quiet", "--out", "s"]);
    assert_success(&settle);
    let report = read_json(&dir.path().join("s/settle.json"));
    let last = stages.last().expect("a stage");
    assert_eq!(last["stands"], report["stands"], "{last} / {}", report["stands"]);
    let worst = report["stones"]
        .as_array()
        .expect("stones")
        .iter()
        .map(|s| s["displacement"].as_f64().expect("a displacement"))
        .fold(0.0, f64::max);
    assert_eq!(last["max_displacement"].as_f64(), Some(worst));
}

/// `cairn plan --audit` judges every placement that stands on fixed supports by each assembly
/// test and by the global check, and changes nothing: the blueprint is the one planned without
/// it; the placed stones are exactly the audited placements that passed every test, one per
/// placement at its step, each judged with the stones placed before it; and an audited verdict is
/// the global check's: the first stone alone at an audited pose, settled by `cairn settle`, moves
/// exactly as far as the audit says. With the paper's method there is nothing to audit.
#[test]
fn an_audit_records_every_tests_verdict_and_changes_nothing() {
    let dir = TestDir::new();
    dir.small_stones(14, 3);
    let config = WALL
        .replace("[planner]\n", "[planner]\nstability = \"assembly\"\n")
        .replace("local_check = false", "local_check = true");
    dir.write("w.toml", &config);
    assert_success(&dir.cairn(&["plan", "w.toml", "--quiet", "--out", "plain"]));
    let out = dir.cairn(&["plan", "w.toml", "--quiet", "--out", "audited", "--audit"]);
    assert_success(&out);
    let plain = read_json(&dir.path().join("plain/layout.json"));
    let audited = read_json(&dir.path().join("audited/layout.json"));
    assert_eq!(plain["stones"], audited["stones"]);
    assert!(!dir.path().join("plain/audit.jsonl").exists());
    let text = std::fs::read_to_string(dir.path().join("audited/audit.jsonl")).expect("audit");
    let records: Vec<Value> =
        text.lines().map(|line| serde_json::from_str(line).expect("a JSON line")).collect();
    let stones = audited["stones"].as_array().expect("stones");
    assert!(stones.len() >= 3, "only {} stones placed", stones.len());
    let key = |v: &Value| (v["step"].as_u64().expect("step"), v["stone_id"].as_u64().expect("id"));
    let accepted: Vec<_> =
        records.iter().filter(|r| r["accepted"] == Value::Bool(true)).map(key).collect();
    assert_eq!(accepted, stones.iter().map(key).collect::<Vec<_>>());
    for r in &records {
        let passes =
            ["equilibrium", "release", "global"].iter().all(|t| r[*t] == Value::Bool(true));
        assert_eq!(r["accepted"], Value::Bool(passes), "{r}");
        let before = stones.iter().filter(|s| s["step"].as_u64() < r["step"].as_u64()).count();
        assert_eq!(r["stones"].as_u64(), Some(before as u64 + 1), "{r}");
    }
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains(&format!("{} placements judged by every test", records.len())),
        "{stdout}"
    );

    // The first stone alone, at the first audited pose, in `cairn settle`.
    let first = records.iter().find(|r| r["stones"] == 1).expect("a record of the first stone");
    let mut alone = audited.clone();
    let mut entry = stones[0].clone();
    assert_eq!(entry["stone_id"], first["stone_id"]);
    entry["position"] = first["pose"]["position"].clone();
    entry["orientation"] = first["pose"]["orientation"].clone();
    alone["stones"] = Value::Array(vec![entry]);
    dir.write("alone.json", serde_json::to_string(&alone).expect("json"));
    assert_success(&dir.cairn(&["settle", "alone.json", "--quiet", "--out", "alone"]));
    let report = read_json(&dir.path().join("alone/settle.json"));
    assert_eq!(report["stands"], first["global"]);
    let moved = report["stones"][0]["displacement"].as_f64().expect("displacement");
    assert_eq!(moved, first["max_displacement"].as_f64().expect("max_displacement"));

    // The paper's method has no assembly test to audit: one line, and no run.
    dir.write("l.toml", WALL.replace("local_check = false", "local_check = true"));
    let out = dir.cairn(&["plan", "l.toml", "--quiet", "--audit"]);
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
    assert!(stderr.contains("l.toml") && stderr.contains("--audit needs"), "{stderr}");
}

/// `cairn settle --reverse` gives the engine the stones in reverse order and reports them in the
/// blueprint's: exactly what settling a copy of the layout with its stones listed backwards
/// gives, stone for stone, and what `cairn plan` reports with `global_both_orders`.
#[test]
fn a_reversed_settle_is_the_settle_of_the_layout_listed_backwards() {
    let dir = TestDir::new();
    dir.small_stones(14, 3);
    // Planned with `global_both_orders`, the finished wall's global check is also run reversed
    // (settle-reversed.json), as `cairn settle --reverse` runs it.
    let config = WALL.replace(
        "local_check = false",
        "local_check = true\nglobal_check = true\nglobal_both_orders = true",
    );
    dir.write("w.toml", config);
    let plan = dir.cairn(&["plan", "w.toml", "--quiet"]);
    assert_success(&plan);
    let stdout = String::from_utf8_lossy(&plan.stdout);
    assert!(stdout.contains("\nglobal check: the structure"), "{stdout}");
    assert!(stdout.contains("global check (stones in reverse order): the structure"), "{stdout}");
    let layout = read_json(&dir.path().join("w/layout.json"));
    let stones = layout["stones"].as_array().expect("stones");
    assert!(stones.len() >= 3, "only {} stones placed", stones.len());
    let mut backwards = layout.clone();
    backwards["stones"] = Value::Array(stones.iter().rev().cloned().collect());
    dir.write("backwards.json", serde_json::to_string(&backwards).expect("json"));
    assert_success(&dir.cairn(&["settle", "w/layout.json", "--reverse", "--quiet", "--out", "r"]));
    assert_success(&dir.cairn(&["settle", "backwards.json", "--quiet", "--out", "b"]));
    let reversed = read_json(&dir.path().join("r/settle.json"));
    let listed = read_json(&dir.path().join("b/settle.json"));
    let (r, b) = (reversed["stones"].as_array().unwrap(), listed["stones"].as_array().unwrap());
    assert_eq!(r.len(), stones.len());
    for (k, entry) in r.iter().enumerate() {
        let other = &b[stones.len() - 1 - k];
        assert_eq!(entry["order"].as_u64(), Some(k as u64));
        assert_eq!(entry["stone_id"], stones[k]["stone_id"]);
        for key in ["stone_id", "displacement", "final_speed", "rotation_deg", "settled"] {
            assert_eq!(entry[key], other[key], "placement {k}: {key}");
        }
    }
    assert_eq!(reversed["stands"], listed["stands"]);
    let planned = read_json(&dir.path().join("w/settle-reversed.json"));
    assert_eq!(planned["stones"], reversed["stones"]);
    // And the order matters to the engine (else this tests nothing): in order it differs.
    assert_success(&dir.cairn(&["settle", "w/layout.json", "--quiet", "--out", "f"]));
    let forward = read_json(&dir.path().join("f/settle.json"));
    assert_ne!(forward["stones"], reversed["stones"]);
}

/// A small two-layer wall of the real limestone scans, seeds 2 and 3: settled on their
/// neighbours' convex hulls, which bridge the scans' hollows, some stones rest on nothing real and
/// would fall more than the 1 mm tolerance when let go; settled on convex decompositions, every
/// stone rests on the real meshes to within about a millimetre. The falls are `cairn check`'s, on
/// the real meshes.
#[test]
fn limestones_rest_on_the_real_meshes_when_they_collide_as_decompositions() {
    let stones = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/stones/limestone-132");
    let stones = stones.canonicalize().expect("the shipped limestones");
    let dir = TestDir::new();
    let mut over = std::collections::BTreeMap::new();
    for collider in ["convex_hull", "convex_decomposition"] {
        let config = format!(
            "[stock]\npath = {:?}\nscale = 0.01\n[structure]\nkind = \"wall\"\nlength = 0.4\n\
             width = 0.3\nheight = 0.2\nlayer_height = 0.1\n[planner]\nmax_stones = 14\n\
             [physics]\ncollider = \"{collider}\"\n[output]\nmcap = false\n",
            stones.display().to_string()
        );
        dir.write(&format!("{collider}.toml"), config);
        for seed in ["2", "3"] {
            let out = format!("{collider}-{seed}");
            let args = ["plan", &format!("{collider}.toml"), "--seed", seed, "--out", &out];
            assert_success(&dir.cairn(&[&args[..], &["--quiet"]].concat()));
            let layout = read_json(&dir.path().join(&out).join("layout.json"));
            let falls: Vec<f64> = layout["stones"]
                .as_array()
                .expect("stones")
                .iter()
                .map(|s| s["fall_m"].as_f64().expect("fall_m"))
                .collect();
            assert!(falls.len() >= 10, "{out}: {} stones", falls.len());
            if collider == "convex_decomposition" {
                let farthest = falls.iter().copied().fold(0.0, f64::max);
                assert!(farthest <= 0.0015, "{out}: a stone would fall {farthest} m");
            }
            *over.entry(collider).or_insert(0) += falls.iter().filter(|f| **f > 0.001).count();
        }
    }
    assert!(over["convex_hull"] >= 3, "{over:?}");
    assert_eq!(over["convex_decomposition"], 0, "{over:?}");
}
