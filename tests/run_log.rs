//! `run.mcap` of real runs, read back with the `mcap` crate: channels, one stone entity per placed
//! stone at the layout's pose, and a killed run that still leaves a readable recording (and no
//! complete layout).

use std::path::Path;
use std::time::{Duration, Instant};

use cairn_planner::{Stone, StoneId, read_mesh};
use foxglove::Decode;
use foxglove::messages::SceneUpdate;
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use serde_json::Value;

use crate::util::{TestDir, assert_success};

const WALL: &str = r#"
seed = 2
[stock]
path = "stones"
[structure]
kind = "wall"
length = 0.3
width = 0.16
height = 0.12
layer_height = 0.06
[planner]
yaw_steps = 6
max_consecutive_failures = 6
layer_patience = 3
[physics]
local_check = false
"#;

fn messages(bytes: &[u8]) -> Vec<mcap::Message<'static>> {
    let options = mcap::read::Options::IgnoreEndMagic.into();
    match mcap::MessageStream::new_with_options(bytes, options) {
        Ok(stream) => stream.map_while(Result::ok).collect(),
        Err(_) => Vec::new(),
    }
}

fn iso(position: &Value, orientation: &Value) -> Isometry3<f64> {
    let f = |v: &Value| v.as_f64().expect("number");
    Isometry3::from_parts(
        Translation3::new(f(&position[0]), f(&position[1]), f(&position[2])),
        UnitQuaternion::from_quaternion(Quaternion::new(
            f(&orientation["w"]),
            f(&orientation["x"]),
            f(&orientation["y"]),
            f(&orientation["z"]),
        )),
    )
}

#[test]
fn recording_holds_one_entity_per_placed_stone_at_the_layout_pose() {
    let dir = TestDir::new();
    dir.small_stones(12, 8);
    dir.write("wall.toml", WALL);
    assert_success(&dir.cairn(&["plan", "wall.toml", "--quiet"]));
    let layout: Value = serde_json::from_slice(
        &std::fs::read(dir.path().join("wall/layout.json")).expect("layout"),
    )
    .expect("json");
    let bytes = std::fs::read(dir.path().join("wall/run.mcap")).expect("run.mcap");
    let summary =
        mcap::Summary::read(&bytes).expect("readable").expect("a finished file has a summary");
    let mut topics: Vec<(String, String)> = summary
        .channels
        .values()
        .map(|c| (c.topic.clone(), c.schema.as_ref().map(|s| s.name.clone()).unwrap_or_default()))
        .collect();
    topics.sort();
    for (topic, schema) in [
        ("/log", "foxglove.Log"),
        ("/metrics", "cairn.StepMetrics"),
        ("/scene", "foxglove.SceneUpdate"),
        ("/tf", "foxglove.FrameTransform"),
    ] {
        assert!(
            topics.iter().any(|(t, s)| t == topic && s == schema),
            "missing {topic} ({schema}) in {topics:?}"
        );
    }

    // Stone entities, first appearance of each.
    let mut poses = std::collections::BTreeMap::new();
    for message in messages(&bytes).iter().filter(|m| m.channel.topic.starts_with("/scene")) {
        let update = SceneUpdate::decode(&message.data[..]).expect("SceneUpdate");
        for entity in update.entities {
            if let Some(n) = entity.id.strip_prefix("placement_") {
                let pose = entity.triangles.first().and_then(|t| t.pose).expect("pose");
                poses.entry(n.parse::<u64>().expect("placement")).or_insert(pose);
            }
        }
    }
    let stones = layout["stones"].as_array().expect("stones");
    assert!(!stones.is_empty());
    assert_eq!(poses.len(), stones.len(), "one stone entity per placed stone");
    let root = Path::new(layout["mesh_root"].as_str().expect("root"));
    for entry in stones {
        let id = entry["stone_id"].as_u64().expect("id") as u32;
        let mesh = read_mesh(&root.join(entry["mesh"].as_str().expect("mesh"))).expect("mesh");
        let scale = entry["scale"].as_f64().expect("scale");
        let stone =
            Stone::from_mesh(StoneId(id), String::new(), "x".into(), scale, mesh).expect("stone");
        // The recording draws the canonical mesh; the layout poses the file's mesh.
        let want = stone.canonical_pose(&iso(&entry["position"], &entry["orientation"]));
        let got = &poses[&entry["order"].as_u64().expect("order")];
        let p = got.position.as_ref().expect("position");
        let q = got.orientation.as_ref().expect("orientation");
        let t = want.translation.vector;
        assert!((p.x - t.x).abs() + (p.y - t.y).abs() + (p.z - t.z).abs() < 1e-9, "stone {id}");
        let w = want.rotation.into_inner();
        let dot = q.w * w.w + q.x * w.i + q.y * w.j + q.z * w.k;
        assert!((dot.abs() - 1.0).abs() < 1e-9, "stone {id} orientation");
    }

    // Every metrics message is JSON with the documented keys.
    let metrics: Vec<Value> = messages(&bytes)
        .iter()
        .filter(|m| m.channel.topic == "/metrics")
        .map(|m| serde_json::from_slice(&m.data).expect("json metrics"))
        .collect();
    assert_eq!(metrics.len() as u64, layout["summary"]["drawn"].as_u64().expect("drawn"));
    for m in &metrics {
        for key in ["stone_id", "n_feasible", "verdict", "placed", "n_placed", "times"] {
            assert!(m.get(key).is_some(), "metrics without {key}: {m}");
        }
        // A placed stone has its pose, objective and the density after it; no key is ever null
        // (Foxglove-style viewers read one type per key).
        if m["placed"] == Value::Bool(true) {
            for key in ["pose_index", "objective", "density"] {
                assert!(m[key].is_number(), "placed stone without {key}: {m}");
            }
        }
        assert!(m.as_object().expect("object").values().all(|v| !v.is_null()), "{m}");
    }
}

/// A wall planned with replacement: every placement is its own entity and frame in both
/// recordings, and `cairn settle` reports each placement with its real stock id.
#[test]
fn with_replacement_every_placement_has_its_own_entity_frame_and_stock_id() {
    let dir = TestDir::new();
    dir.small_stones(3, 8);
    dir.write(
        "wall.toml",
        WALL.replace("path = \"stones\"", "path = \"stones\"\ndraw = \"with_replacement\"")
            .replace(
                "local_check = false",
                "local_check = false\nduration = 0.5\nglobal_check = true",
            ),
    );
    assert_success(&dir.cairn(&["plan", "wall.toml", "--quiet"]));
    let layout: Value = serde_json::from_slice(
        &std::fs::read(dir.path().join("wall/layout.json")).expect("layout"),
    )
    .expect("json");
    let entries = layout["stones"].as_array().expect("stones");
    let n = entries.len();
    let stock_ids: std::collections::BTreeSet<u64> =
        entries.iter().map(|e| e["stone_id"].as_u64().expect("id")).collect();
    assert!(
        n > stock_ids.len(),
        "{n} placements of {} stock stones: no stone placed twice",
        stock_ids.len()
    );
    for (k, e) in entries.iter().enumerate() {
        assert_eq!(e["order"].as_u64(), Some(k as u64));
    }

    let placement_names = |bytes: &[u8]| {
        let mut entities = std::collections::BTreeSet::new();
        let mut frames = std::collections::BTreeSet::new();
        for message in messages(bytes) {
            match message.channel.topic.as_str() {
                topic if topic.starts_with("/scene") => {
                    let update = SceneUpdate::decode(&message.data[..]).expect("SceneUpdate");
                    entities.extend(
                        update
                            .entities
                            .into_iter()
                            .map(|e| e.id)
                            .filter(|id| id.starts_with("placement_")),
                    );
                }
                "/tf" => {
                    let tf =
                        foxglove::messages::FrameTransform::decode(&message.data[..]).expect("tf");
                    if tf.child_frame_id.starts_with("placement_") {
                        frames.insert(tf.child_frame_id);
                    }
                }
                _ => {}
            }
        }
        (entities, frames)
    };
    let want: std::collections::BTreeSet<String> =
        (0..n).map(|k| format!("placement_{k}")).collect();
    let plan_mcap = std::fs::read(dir.path().join("wall/run.mcap")).expect("run.mcap");
    let (entities, frames) = placement_names(&plan_mcap);
    assert_eq!((&entities, &frames), (&want, &want), "the plan's recording");

    // The global check of the plan and `cairn settle` both report placements with stock ids.
    assert_success(&dir.cairn(&["settle", "wall/layout.json", "--out", "again"]));
    for settle in ["wall/settle.json", "again/settle.json"] {
        let report: Value =
            serde_json::from_slice(&std::fs::read(dir.path().join(settle)).expect(settle))
                .expect("json");
        let stones = report["stones"].as_array().expect("stones");
        assert_eq!(stones.len(), n, "{settle}");
        for (k, (s, e)) in stones.iter().zip(entries).enumerate() {
            assert_eq!(s["order"].as_u64(), Some(k as u64), "{settle}");
            assert_eq!(s["stone_id"], e["stone_id"], "{settle} entry {k}");
        }
    }
    let settle_mcap = std::fs::read(dir.path().join("again/run.mcap")).expect("run.mcap");
    let (entities, frames) = placement_names(&settle_mcap);
    assert_eq!((&entities, &frames), (&want, &want), "the settle's recording");
}

#[test]
fn a_killed_run_leaves_a_readable_recording_and_no_complete_layout() {
    let dir = TestDir::new();
    dir.small_stones(40, 9);
    // A wall big enough that the run takes a while; killed once it has recorded some steps.
    dir.write(
        "wall.toml",
        WALL.replace("length = 0.3", "length = 1.2")
            .replace("width = 0.16", "width = 0.5")
            .replace("height = 0.12", "height = 0.6"),
    );
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_cairn"))
        .args(["plan", "wall.toml", "--quiet"])
        .current_dir(dir.path())
        .spawn()
        .expect("spawn");
    let mcap_path = dir.path().join("wall/run.mcap");
    let started = Instant::now();
    let mut steps = 0;
    while started.elapsed() < Duration::from_secs(60) {
        std::thread::sleep(Duration::from_millis(50));
        if let Ok(bytes) = std::fs::read(&mcap_path) {
            steps = messages(&bytes).iter().filter(|m| m.channel.topic == "/metrics").count();
            if steps >= 3 {
                break;
            }
        }
        if child.try_wait().expect("poll").is_some() {
            break;
        }
    }
    let finished_early = child.try_wait().expect("poll").is_some();
    child.kill().ok();
    child.wait().expect("reap");
    assert!(!finished_early, "the run finished before it could be killed; make the wall bigger");
    assert!(steps >= 3, "no steps recorded before the kill");
    let bytes = std::fs::read(&mcap_path).expect("run.mcap survives");
    let after = messages(&bytes).iter().filter(|m| m.channel.topic == "/metrics").count();
    assert!(after >= steps, "the recording lost steps: {after} < {steps}");
    // Only its partial blueprint, marked as such (tests/resume.rs resumes one).
    if let Ok(text) = std::fs::read_to_string(dir.path().join("wall/layout.json")) {
        let layout: Value = serde_json::from_str(&text).expect("a whole file");
        assert_eq!(layout["complete"], Value::Bool(false), "a killed run left a complete layout");
    }
}

/// `cairn settle`'s recording has the verdict and the stones that moved most on `/log`, as
/// `settle.json` reports them.
#[test]
fn a_settle_recording_logs_the_verdict_and_the_worst_stones() {
    let dir = TestDir::new();
    dir.small_stones(8, 8);
    dir.write(
        "wall.toml",
        WALL.replace("local_check = false", "local_check = false\nduration = 1"),
    );
    assert_success(&dir.cairn(&["plan", "wall.toml", "--quiet"]));
    assert_success(&dir.cairn(&["settle", "wall/layout.json", "--out", "s"]));
    let report: Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("s/settle.json")).expect("settle"))
            .expect("json");
    let bytes = std::fs::read(dir.path().join("s/run.mcap")).expect("run.mcap");
    let logs: Vec<String> = messages(&bytes)
        .iter()
        .filter(|m| m.channel.topic == "/log")
        .map(|m| foxglove::messages::Log::decode(&m.data[..]).expect("Log").message)
        .collect();
    let verdict = if report["stands"] == Value::Bool(true) { "stands" } else { "collapses" };
    assert!(
        logs.iter().any(|l| l.starts_with(&format!("global check: the structure {verdict}"))),
        "no verdict in /log: {logs:?}"
    );
    // The expected worst stones, from settle.json: largest displacement first, at most five.
    let mut stones: Vec<(f64, u64, u64)> = report["stones"]
        .as_array()
        .expect("stones")
        .iter()
        .map(|s| {
            let f = |k: &str| s[k].as_f64().expect(k);
            (f("displacement"), s["order"].as_u64().expect("order"), f("stone_id") as u64)
        })
        .collect();
    assert!(stones.len() >= 2, "too few stones to rank");
    stones.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
    let line = logs.iter().find(|l| l.starts_with("worst stones: ")).expect("worst stones in /log");
    let named: Vec<&str> = line["worst stones: ".len()..].split("; ").collect();
    assert_eq!(named.len(), stones.len().min(5), "{line}");
    for (text, (displacement, order, id)) in named.iter().zip(&stones) {
        let text = text.trim_start_matches("order ");
        assert!(text.starts_with(&format!("{order} (stone_id {id})")), "{text} in {line}");
        assert!(text.contains(&format!("moved {displacement:.4} m")), "{text} in {line}");
    }
}

/// A long settle (100 s at 0.05 s: 2000 steps, one frame each at the default 30 Hz) records at
/// most 900 frames, spread over the whole simulation.
#[test]
fn a_long_settle_records_a_bounded_number_of_frames() {
    let dir = TestDir::new();
    dir.small_stones(4, 8);
    dir.write("wall.toml", WALL);
    assert_success(&dir.cairn(&["plan", "wall.toml", "--quiet"]));
    let mut layout: Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("wall/layout.json")).expect("json"))
            .expect("json");
    layout["config"]["physics"]["duration"] = serde_json::json!(100.0);
    layout["config"]["physics"]["time_step"] = serde_json::json!(0.05);
    dir.write("long.json", serde_json::to_vec(&layout).expect("json"));
    assert_success(&dir.cairn(&["settle", "long.json", "--out", "s"]));
    let bytes = std::fs::read(dir.path().join("s/run.mcap")).expect("run.mcap");
    let times: Vec<f64> = messages(&bytes)
        .iter()
        .filter(|m| m.channel.topic == "/settle")
        .map(|m| {
            let v: Value = serde_json::from_slice(&m.data).expect("json");
            v["sim_time_s"].as_f64().expect("sim_time_s")
        })
        .collect();
    assert!(times.len() <= 902, "{} frames recorded", times.len());
    assert!(times.len() >= 800, "only {} frames recorded", times.len());
    assert!((times.last().expect("frames") - 100.0).abs() < 1e-9, "last frame {:?}", times.last());
    // Evenly spread: no gap longer than two frame periods at 9 Hz.
    for pair in times.windows(2) {
        assert!(pair[1] - pair[0] < 2.0 / 9.0 + 1e-9, "gap {pair:?}");
    }
}
