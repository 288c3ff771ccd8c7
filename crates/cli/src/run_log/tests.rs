//! Writes synthetic runs and reads them back with the `mcap` crate.

use std::collections::HashMap;
use std::path::Path;

use cairn_planner::{ClosedMesh, MassProperties};
use cairn_planner::{PhaseTimes, RejectReason};
use foxglove::Decode;
use nalgebra::{Matrix3, Point3 as P3, Translation3, UnitQuaternion};
use serde_json::Value;

use super::*;

const CONFIG: &str = "[plan]\nseed = 7\n";

fn meta(expected_stones: usize) -> RunMeta {
    RunMeta {
        version: "0.1.0".into(),
        seed: 7,
        config_name: "wall.toml".into(),
        config_text: CONFIG.into(),
        expected_stones,
    }
}

/// [`TriMesh::cuboid`] centred at the origin, of half extents `half`.
fn cuboid(half: [f64; 3]) -> TriMesh {
    TriMesh::cuboid(P3::from(half.map(|h| -h)), P3::from(half))
}

/// A bumpy sphere with `2·rings·segments` triangles, deterministic "noise" on the radius.
fn pebble(radius: f64, rings: usize, segments: usize, seed: u64) -> TriMesh {
    let mut state = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    let mut noise = || {
        state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut vertices = vec![P3::new(0.0, 0.0, radius), P3::new(0.0, 0.0, -radius)];
    for r in 1..rings {
        let theta = std::f64::consts::PI * r as f64 / rings as f64;
        for s in 0..segments {
            let phi = std::f64::consts::TAU * s as f64 / segments as f64;
            let rho = radius * (0.85 + 0.3 * noise());
            vertices.push(P3::new(
                rho * theta.sin() * phi.cos(),
                rho * theta.sin() * phi.sin(),
                0.6 * rho * theta.cos(),
            ));
        }
    }
    let at = |r: usize, s: usize| (2 + (r - 1) * segments + s % segments) as u32;
    let mut triangles = Vec::new();
    for s in 0..segments {
        triangles.push([0, at(1, s), at(1, s + 1)]);
        triangles.push([1, at(rings - 1, s + 1), at(rings - 1, s)]);
        for r in 1..rings - 1 {
            triangles.push([at(r, s), at(r + 1, s), at(r + 1, s + 1)]);
            triangles.push([at(r, s), at(r + 1, s + 1), at(r, s + 1)]);
        }
    }
    TriMesh { vertices, triangles }
}

fn pose_of(x: f64, y: f64, z: f64, yaw: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(0.1 * yaw, 0.0, yaw),
    )
}

fn step(
    step: usize,
    stone: u32,
    pose: Option<Isometry3<f64>>,
    rejected: Option<RejectReason>,
    n_placed: usize,
) -> StepEvent {
    StepEvent {
        step,
        stone: StoneId(stone),
        pose_index: pose.map(|_| step % 4),
        pose,
        objective: pose.map(|_| -0.5 * step as f64),
        n_feasible: if rejected == Some(RejectReason::NoFeasiblePosition) { 0 } else { 40 + step },
        rejected,
        layer: step / 3,
        density: 0.1 * n_placed as f64,
        n_placed,
        times: PhaseTimes {
            kernels_s: 0.01,
            metrics_s: 0.2 + 0.01 * step as f64,
            stability_s: 0.03,
            exact_s: 0.005,
            physics_s: 0.04,
            assembly_s: 0.06,
            update_s: 0.05,
        },
    }
}

fn scene() -> SceneGeometry {
    let mut ground = cuboid([1.0, 1.0, 0.05]);
    ground.vertices.iter_mut().for_each(|p| p.z -= 0.05);
    SceneGeometry {
        ground: vec![ground],
        boundary: vec![cuboid([0.5, 0.2, 0.5])],
        guide: vec![cuboid([0.5, 0.001, 0.5])],
    }
}

/// Five stones; steps: 0 placed, 1 rejected (not stable), 2 placed, 3 rejected (no position),
/// 4 placed.
fn plan_steps() -> Vec<StepEvent> {
    vec![
        step(0, 0, Some(pose_of(0.0, 0.0, 0.05, 0.0)), None, 1),
        step(1, 1, Some(pose_of(0.2, 0.0, 0.3, 0.5)), Some(RejectReason::NotStable), 1),
        step(2, 2, Some(pose_of(0.2, 0.0, 0.05, 1.0)), None, 2),
        step(3, 3, None, Some(RejectReason::NoFeasiblePosition), 2),
        step(4, 4, Some(pose_of(0.1, 0.0, 0.15, -0.7)), None, 3),
    ]
}

pub(super) fn stone(i: u32) -> Stone {
    Stone {
        id: StoneId(i),
        name: format!("s{i}"),
        source: format!("stones/s{i}.ply").into(),
        scale: 1.0,
        mesh: ClosedMesh::new(cuboid([0.05, 0.04, 0.03])).unwrap(),
        mass: MassProperties {
            volume: 0.1 * 0.08 * 0.06,
            center_of_mass: P3::origin(),
            inertia: Matrix3::identity(),
        },
        canonical_from_file: Isometry3::identity(),
    }
}

fn recorder(path: &Path, expected: usize, n_stones: u32) -> RunRecorder {
    let mut rec = RunRecorder::create(path, &meta(expected)).unwrap();
    let stones: Vec<_> = (0..n_stones).map(stone).collect();
    rec.add_stone_meshes(&stones);
    rec.write_scene(&scene());
    rec
}

/// Every message of a (possibly cut-off) file that a streaming reader gets before any error.
fn stream(bytes: &[u8]) -> Vec<mcap::Message<'static>> {
    let options = mcap::read::Options::IgnoreEndMagic.into();
    match mcap::MessageStream::new_with_options(bytes, options) {
        Ok(s) => s.map_while(Result::ok).collect(),
        Err(_) => Vec::new(),
    }
}

fn on<'a>(msgs: &'a [mcap::Message<'static>], topic: &str) -> Vec<&'a mcap::Message<'static>> {
    msgs.iter().filter(|m| m.channel.topic == topic).collect()
}

/// Every `SceneUpdate` of every scene topic (`/scene` and `/scene/...`), in file order.
fn scene_updates(msgs: &[mcap::Message<'static>]) -> Vec<(u64, SceneUpdate)> {
    msgs.iter()
        .filter(|m| is_scene_topic(&m.channel.topic))
        .map(|m| (m.log_time, SceneUpdate::decode(&m.data[..]).unwrap()))
        .collect()
}

fn is_scene_topic(topic: &str) -> bool {
    topic == "/scene" || topic.starts_with("/scene/")
}

fn meta_value<'a>(e: &'a SceneEntity, key: &str) -> Option<&'a str> {
    e.metadata.iter().find(|kv| kv.key == key).map(|kv| kv.value.as_str())
}

fn assert_pose_eq(p: &Pose, iso: &Isometry3<f64>) {
    let want = pose(iso);
    let (a, b) = (p.position.unwrap(), want.position.unwrap());
    assert!((a.x - b.x).abs() + (a.y - b.y).abs() + (a.z - b.z).abs() < 1e-12, "{a:?} vs {b:?}");
    let (a, b) = (p.orientation.unwrap(), want.orientation.unwrap());
    let dot = a.x * b.x + a.y * b.y + a.z * b.z + a.w * b.w;
    assert!((dot.abs() - 1.0).abs() < 1e-12, "{a:?} vs {b:?}");
}

/// A small JSON-schema check: `type` (one or several), `properties`, `required`, `enum`, `minimum`.
fn validate(schema: &Value, value: &Value, at: &str) -> Result<(), String> {
    if let Some(ty) = schema.get("type") {
        let types: Vec<&str> = match ty {
            Value::String(s) => vec![s.as_str()],
            // Foxglove's and Lichtblick's readers take one type name only and drop the channel
            // otherwise, so a list of types is an error here too.
            Value::Array(_) => return Err(format!("{at}: a list of types ({ty}) in the schema")),
            _ => return Err(format!("{at}: bad type in schema")),
        };
        let ok = types.iter().any(|t| match *t {
            "object" => value.is_object(),
            "array" => value.is_array(),
            "string" => value.is_string(),
            "integer" => value.is_u64() || value.is_i64(),
            "number" => value.is_number(),
            "boolean" => value.is_boolean(),
            "null" => value.is_null(),
            _ => false,
        });
        if !ok {
            return Err(format!("{at}: {value} is not of type {types:?}"));
        }
    }
    if let Some(allowed) = schema.get("enum").and_then(Value::as_array)
        && !allowed.contains(value)
    {
        return Err(format!("{at}: {value} not in {allowed:?}"));
    }
    if let (Some(min), Some(x)) = (schema.get("minimum").and_then(Value::as_f64), value.as_f64())
        && x < min
    {
        return Err(format!("{at}: {x} < {min}"));
    }
    if let Some(required) = schema.get("required").and_then(Value::as_array) {
        for key in required.iter().filter_map(Value::as_str) {
            if value.get(key).is_none() {
                return Err(format!("{at}: missing {key}"));
            }
        }
    }
    if let (Some(props), Some(obj)) =
        (schema.get("properties").and_then(Value::as_object), value.as_object())
    {
        for (key, sub) in props {
            if let Some(v) = obj.get(key) {
                validate(sub, v, &format!("{at}.{key}"))?;
            }
        }
        for key in obj.keys() {
            if !props.contains_key(key) {
                return Err(format!("{at}: {key} not in the schema"));
            }
        }
    }
    Ok(())
}

#[test]
fn a_plan_run_reads_back_with_its_channels_stones_and_metrics() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    let mut rec = recorder(&path, 3, 5);
    rec.on_message(LogLevel::Info, "planning 5 stones");
    let steps = plan_steps();
    for e in &steps {
        rec.on_step(e);
    }
    rec.on_message(LogLevel::Warning, "2 stones rejected");
    rec.attach("wall.toml", "application/toml", CONFIG.as_bytes());
    rec.attach("layout.json", "application/json", b"{\"stones\": []}");
    rec.finish().unwrap();

    let bytes = std::fs::read(&path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().expect("a finished file has a summary");
    let mut channels: Vec<_> = summary
        .channels
        .values()
        .map(|c| {
            let s = c.schema.as_ref().unwrap();
            (c.topic.clone(), s.name.clone(), s.encoding.clone(), c.message_encoding.clone())
        })
        .collect();
    channels.sort();
    let stone_topics: Vec<String> = (0..4)
        .flat_map(|level| (0..15).map(move |slot| format!("/scene/stones/{level}/{slot}")))
        .collect();
    let mut want: Vec<(&str, &str, &str, &str)> = vec![
        ("/log", "foxglove.Log", "protobuf", "protobuf"),
        ("/metrics", "cairn.StepMetrics", "jsonschema", "json"),
        ("/scene", "foxglove.SceneUpdate", "protobuf", "protobuf"),
        ("/scene/falls", "foxglove.SceneUpdate", "protobuf", "protobuf"),
        ("/scene/margins", "foxglove.SceneUpdate", "protobuf", "protobuf"),
        ("/scene/rejected", "foxglove.SceneUpdate", "protobuf", "protobuf"),
        ("/settle", "cairn.SettleMetrics", "jsonschema", "json"),
        ("/tf", "foxglove.FrameTransform", "protobuf", "protobuf"),
    ];
    want.extend(
        stone_topics.iter().map(|t| (t.as_str(), "foxglove.SceneUpdate", "protobuf", "protobuf")),
    );
    let mut want: Vec<_> = want
        .iter()
        .map(|(a, b, c, d)| (a.to_string(), b.to_string(), c.to_string(), d.to_string()))
        .collect();
    want.sort();
    assert_eq!(channels, want);
    assert_eq!(summary.schemas.len(), 5, "one schema per message type");
    assert!(summary.chunk_indexes.len() > 3, "chunks are closed every step");
    assert!(summary.chunk_indexes.iter().all(|c| c.compression == "zstd"));

    // Metadata and attachments.
    assert_eq!(summary.metadata_indexes.len(), 1);
    let md = mcap::read::metadata(&bytes, &summary.metadata_indexes[0]).unwrap();
    assert_eq!(md.name, "cairn");
    assert_eq!(md.metadata["seed"], "7");
    assert_eq!(md.metadata["version"], "0.1.0");
    assert_eq!(md.metadata["config"], CONFIG);
    let attachments: HashMap<String, Vec<u8>> = summary
        .attachment_indexes
        .iter()
        .map(|i| {
            let a = mcap::read::attachment(&bytes, i).unwrap();
            (a.name.clone(), a.data.into_owned())
        })
        .collect();
    assert_eq!(attachments["wall.toml"], CONFIG.as_bytes());
    assert_eq!(attachments["layout.json"], b"{\"stones\": []}");
    let layout: Value = serde_json::from_slice(&attachments["foxglove-layout.json"]).unwrap();
    assert!(layout["configById"].is_object());
    // The keys the viewers read: a Plot panel's title is `foxglovePanelTitle` (a `title` is
    // ignored), and the 3D panel preloads transforms so a seek shows every frame.
    let panels = layout["configById"].as_object().unwrap();
    for (id, panel) in panels.iter().filter(|(id, _)| id.starts_with("Plot!")) {
        assert!(panel["foxglovePanelTitle"].is_string() && panel.get("title").is_none(), "{id}");
    }
    // The phase-times plot shows every phase the /metrics schema has.
    let step_schema: Value = serde_json::from_str(metrics::STEP_SCHEMA).unwrap();
    let mut phases: Vec<String> = step_schema["properties"]["times"]["properties"]
        .as_object()
        .unwrap()
        .keys()
        .filter(|k| *k != "total_s")
        .map(|k| format!("/metrics.times.{k}"))
        .collect();
    phases.sort();
    let mut plotted: Vec<String> = panels["Plot!cairntimes"]["paths"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["value"].as_str().unwrap().to_owned())
        .collect();
    plotted.sort();
    assert_eq!(plotted, phases);
    let view = &panels["3D!cairn3d"];
    assert_eq!(view["scene"]["transforms"]["enablePreloading"], true);
    assert_eq!(view["scene"]["transforms"]["showLabel"], false);
    // The 3D panel subscribes only to the topics its layout shows: every scene topic is there.
    let mut scene_channels: Vec<_> =
        channels.iter().filter(|c| c.1 == "foxglove.SceneUpdate").map(|c| c.0.clone()).collect();
    scene_channels.sort();
    let mut listed = scene_topics();
    listed.sort();
    assert_eq!(scene_channels, listed);
    for topic in &listed {
        // The margins and the falls have their own panels, beside the planning view.
        let shown = topic != MARGINS_TOPIC && topic != FALLS_TOPIC;
        assert_eq!(view["topics"][topic]["visible"], shown, "{topic} in the layout");
    }
    let margins = &panels["3D!cairnmargins"];
    assert_eq!(margins["topics"][MARGINS_TOPIC]["visible"], true);
    assert_eq!(margins["topics"]["/scene"]["visible"], true);
    assert_eq!(margins["topics"].as_object().unwrap().len(), 2);
    let falls = &panels["3D!cairnfalls"];
    assert_eq!(falls["topics"][FALLS_TOPIC]["visible"], true);
    assert_eq!(falls["topics"]["/scene"]["visible"], true);
    assert_eq!(falls["topics"].as_object().unwrap().len(), 2);

    let msgs = stream(&bytes);
    assert_eq!(msgs.len() as u64, summary.stats.as_ref().unwrap().message_count);

    // The scene: ground, boundary and guide at t = 0.
    let updates = scene_updates(&msgs);
    let (t0, first) = &updates[0];
    assert_eq!(*t0, 0);
    let ids: Vec<_> = first.entities.iter().map(|e| e.id.as_str()).collect();
    assert_eq!(ids, ["ground", "boundary", "guide"]);
    let boundary = &first.entities[1].triangles[0];
    assert!(boundary.color.unwrap().a < 0.5, "the boundary is translucent");
    assert_eq!(boundary.points.len(), 36, "flat: one point per triangle corner");
    assert_eq!(first.entities[2].triangles[0].indices.len(), 36, "the guide is indexed");

    // One entity per placed stone, posed as given, coloured blue first and red last.
    let stones: Vec<_> = updates
        .iter()
        .flat_map(|(t, u)| u.entities.iter().map(move |e| (*t, e)))
        .filter(|(_, e)| e.id.starts_with("placement_"))
        .collect();
    let placed: Vec<_> = steps.iter().filter(|e| e.rejected.is_none()).collect();
    assert_eq!(stones.len(), placed.len());
    for ((t, entity), event) in stones.iter().zip(&placed) {
        assert_eq!(entity.id, format!("placement_{}", event.n_placed - 1));
        assert_eq!(meta_value(entity, "stone_id"), Some(event.stone.0.to_string().as_str()));
        assert_eq!(entity.frame_id, "world");
        assert_eq!(*t, secs_to_ns((event.step + 1) as f64 * STEP_PERIOD_S));
        let tri = &entity.triangles[0];
        assert_pose_eq(tri.pose.as_ref().unwrap(), event.pose.as_ref().unwrap());
        assert_eq!(tri.points.len(), 8);
        assert_eq!(tri.indices.len(), 36);
        assert_eq!(meta_value(entity, "step"), Some(event.step.to_string().as_str()));
    }
    let colour = |i: usize| stones[i].1.triangles[0].color.unwrap();
    assert!(colour(0).b > 0.9 && colour(0).r < 0.2, "first stone blue: {:?}", colour(0));
    assert!(colour(2).r > 0.9 && colour(2).b < 0.2, "last stone red: {:?}", colour(2));

    // The rejected candidate with a pose flashes orange with its reason; the one without a pose
    // has no entity.
    let rejected: Vec<_> = updates
        .iter()
        .flat_map(|(_, u)| &u.entities)
        .filter(|e| e.id.starts_with("rejected_"))
        .collect();
    assert_eq!(rejected.len(), 1);
    assert_eq!(rejected[0].id, "rejected_1");
    assert_eq!(meta_value(rejected[0], "rejected"), Some("not_stable"));
    assert_eq!(rejected[0].lifetime, Some(Duration::new(1, 0)));
    assert_eq!(rejected[0].triangles[0].color, Some(style::REJECTED));
    assert_pose_eq(rejected[0].triangles[0].pose.as_ref().unwrap(), &steps[1].pose.unwrap());

    // No /tf in a plan-only run: the stones are drawn in `world`.
    assert!(on(&msgs, "/tf").is_empty());

    // /metrics: one message per step, valid against its schema.
    let schema: Value = serde_json::from_str(metrics::STEP_SCHEMA).unwrap();
    let metrics: Vec<Value> = on(&msgs, "/metrics")
        .into_iter()
        .map(|m| serde_json::from_slice(&m.data).unwrap())
        .collect();
    assert_eq!(metrics.len(), steps.len());
    for (m, e) in metrics.iter().zip(&steps) {
        validate(&schema, m, "metrics").unwrap();
        assert_eq!(m["step"], e.step);
        assert_eq!(m["stone_id"], e.stone.0);
        assert_eq!(m["n_placed"], e.n_placed);
        assert_eq!(m["n_feasible"], e.n_feasible);
        assert!((m["times"]["metrics_s"].as_f64().unwrap() - e.times.metrics_s).abs() < 1e-12);
        assert!((m["times"]["assembly_s"].as_f64().unwrap() - e.times.assembly_s).abs() < 1e-12);
        let t = &e.times;
        let sum = t.kernels_s
            + t.metrics_s
            + t.stability_s
            + t.exact_s
            + t.physics_s
            + t.assembly_s
            + t.update_s;
        assert!((m["times"]["total_s"].as_f64().unwrap() - sum).abs() < 1e-12);
        assert_eq!(m["verdict"], e.rejected.map_or("placed", |r| r.as_str()));
    }
    assert!(metrics[3].get("pose_index").is_none(), "{}", metrics[3]);
    // Every verdict a step can have is one the schema allows, and the schema allows no other.
    let verdicts = &schema["properties"]["verdict"]["enum"];
    let mut expected: Vec<&str> = RejectReason::ALL.iter().map(|r| r.as_str()).collect();
    expected.insert(0, "placed");
    assert_eq!(verdicts, &serde_json::json!(expected));
    for verdict in &expected {
        let mut m = metrics[0].clone();
        m["verdict"] = Value::from(*verdict);
        validate(&schema, &m, "metrics").unwrap();
    }
    assert_eq!(metrics[1]["stone_name"], "s1");

    // /log: both messages, with their levels, at the time of the latest event.
    let logs: Vec<_> = on(&msgs, "/log")
        .into_iter()
        .map(|m| (m.log_time, Log::decode(&m.data[..]).unwrap()))
        .collect();
    assert_eq!(logs.len(), 2);
    assert_eq!(logs[0].1.message, "planning 5 stones");
    assert_eq!(logs[0].1.level, log::Level::Info as i32);
    assert_eq!(logs[1].1.level, log::Level::Warning as i32);
    assert_eq!(logs[1].0, secs_to_ns(5.0 * STEP_PERIOD_S));

    // Log times never go back.
    assert!(msgs.windows(2).all(|w| w[0].log_time <= w[1].log_time));
}

#[test]
fn the_falls_are_one_message_of_every_placed_stone_in_its_fall_colour() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    let mut rec = recorder(&path, 3, 5);
    let steps = plan_steps();
    for e in &steps {
        rec.on_step(e);
    }
    let placed: Vec<(usize, &StepEvent)> =
        steps.iter().filter(|e| e.rejected.is_none()).enumerate().collect();
    // Resting, within twice the 1 mm tolerance, beyond it.
    let given = [0.0004, 0.0015, 0.0052];
    let falls: Vec<FallStone> = placed
        .iter()
        .zip(given)
        .map(|((n, e), fall)| FallStone {
            placement: PlacementId(*n),
            stone: e.stone,
            pose: e.pose.unwrap(),
            fall,
        })
        .collect();
    rec.write_falls(&falls, 0.001);
    rec.finish().unwrap();

    let bytes = std::fs::read(&path).unwrap();
    let msgs = stream(&bytes);
    let on_topic = on(&msgs, FALLS_TOPIC);
    assert_eq!(on_topic.len(), 1);
    assert_eq!(on_topic[0].log_time, 1_250_000_000);
    let update = SceneUpdate::decode(&on_topic[0].data[..]).unwrap();
    assert_eq!(update.deletions.len(), 1);
    assert_eq!(update.entities.len(), 3);
    let expected = [("0.400", 0.15, 0.85), ("1.500", 1.0, 0.45), ("5.200", 0.85, 0.05)];
    for (entity, ((n, e), (mm, r, g))) in update.entities.iter().zip(placed.iter().zip(expected)) {
        assert_eq!(meta_value(entity, "order"), Some(n.to_string().as_str()));
        assert_eq!(meta_value(entity, "fall_mm"), Some(mm));
        let tri = &entity.triangles[0];
        assert_pose_eq(tri.pose.as_ref().unwrap(), &e.pose.unwrap());
        let colour = tri.color.unwrap();
        assert!((colour.r - r).abs() < 1e-9 && (colour.g - g).abs() < 1e-9, "{colour:?}");
    }
}

#[test]
fn the_margins_are_one_message_of_every_placed_stone_in_its_margin_colour() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    let mut rec = recorder(&path, 3, 5);
    let steps = plan_steps();
    for e in &steps {
        rec.on_step(e);
    }
    // The three placements of `plan_steps`: stones 0, 2 and 4.
    let placed: Vec<(usize, &StepEvent)> =
        steps.iter().filter(|e| e.rejected.is_none()).enumerate().collect();
    let given = [(Some(0.03), 0.0), (Some(-0.002), 0.0), (None, 0.4)];
    let margins: Vec<MarginStone> = placed
        .iter()
        .zip(given)
        .map(|((n, e), (support_margin, residual))| MarginStone {
            placement: PlacementId(*n),
            stone: e.stone,
            pose: e.pose.unwrap(),
            support_margin,
            residual,
        })
        .collect();
    rec.write_margins(&margins);
    rec.finish().unwrap();

    let bytes = std::fs::read(&path).unwrap();
    let msgs = stream(&bytes);
    let on_topic = on(&msgs, MARGINS_TOPIC);
    assert_eq!(on_topic.len(), 1);
    // At the last step's time (step 4 at 5 × 0.25 s), replacing whatever the topic showed.
    assert_eq!(on_topic[0].log_time, 1_250_000_000);
    let update = SceneUpdate::decode(&on_topic[0].data[..]).unwrap();
    assert_eq!(update.deletions.len(), 1);
    assert_eq!(update.entities.len(), 3);
    let expected_colours = [(0.15, 0.85), (1.0, 0.45), (0.85, 0.05)]; // green, orange, red
    for (entity, (((n, e), (margin, _)), (r, g))) in
        update.entities.iter().zip(placed.iter().zip(given).zip(expected_colours))
    {
        assert_eq!(meta_value(entity, "order"), Some(n.to_string().as_str()));
        assert_eq!(meta_value(entity, "stone_id"), Some(e.stone.0.to_string().as_str()));
        let margin_mm = margin.map_or("none".to_owned(), |m| format!("{:.2}", m * 1e3));
        assert_eq!(meta_value(entity, "support_margin_mm"), Some(margin_mm.as_str()));
        let tri = &entity.triangles[0];
        assert_pose_eq(tri.pose.as_ref().unwrap(), &e.pose.unwrap());
        let colour = tri.color.unwrap();
        assert!((colour.r - r).abs() < 1e-9 && (colour.g - g).abs() < 1e-9, "{colour:?}");
    }
}

#[test]
fn a_stock_stone_placed_twice_is_two_entities_and_two_frames() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    let mut rec = recorder(&path, 3, 2);
    // Stock stone 1 placed, rejected once, placed again; then stone 0.
    rec.on_step(&step(0, 1, Some(pose_of(0.0, 0.0, 0.05, 0.0)), None, 1));
    rec.on_step(&step(1, 1, Some(pose_of(0.1, 0.0, 0.05, 0.0)), Some(RejectReason::Physics), 1));
    rec.on_step(&step(2, 1, Some(pose_of(0.2, 0.0, 0.05, 0.0)), None, 2));
    rec.on_step(&step(3, 0, Some(pose_of(0.4, 0.0, 0.05, 0.0)), None, 3));
    let frame: Vec<_> = [(0, 1), (1, 1), (2, 0)]
        .into_iter()
        .map(|(n, id)| (PlacementId(n), StoneId(id), pose_of(0.2 * n as f64, 0.0, 0.0, 0.0), 0.0))
        .collect();
    rec.settle_frame(0.0, false, &frame);
    let mut moved = frame.clone();
    moved.iter_mut().for_each(|s| s.2 = pose_of(0.2 * s.0.0 as f64, 0.0, -0.1, 0.0));
    rec.settle_frame(0.5, false, &moved);
    rec.finish().unwrap();
    let msgs = stream(&std::fs::read(&path).unwrap());
    let placed: std::collections::BTreeSet<String> = scene_updates(&msgs)
        .into_iter()
        .flat_map(|(_, u)| u.entities)
        .filter(|e| e.id.starts_with("placement_"))
        .map(|e| {
            let stock = meta_value(&e, "stone_id").unwrap().to_string();
            format!("{}:{stock}", e.id)
        })
        .collect();
    let want: std::collections::BTreeSet<String> =
        ["placement_0:1", "placement_1:1", "placement_2:0"].map(String::from).into();
    assert_eq!(placed, want);
    let frames: std::collections::BTreeSet<String> = on(&msgs, "/tf")
        .into_iter()
        .map(|m| FrameTransform::decode(&m.data[..]).unwrap().child_frame_id)
        .collect();
    assert_eq!(frames, ["placement_0", "placement_1", "placement_2"].map(String::from).into());
}

#[test]
fn a_settle_is_thinned_to_30_hz_and_animates_the_moving_stones() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    let mut rec = recorder(&path, 2, 2);
    rec.on_step(&step(0, 0, Some(pose_of(0.0, 0.0, 0.05, 0.0)), None, 1));
    rec.on_step(&step(1, 1, Some(pose_of(0.3, 0.0, 0.05, 0.0)), None, 2));
    // 1 s at 1 kHz: stone 0 falls and tumbles, stone 1 stands still.
    let mut last = Vec::new();
    for i in 0..=1000 {
        let t = i as f64 / 1000.0;
        let falling = pose_of(0.0, 0.5 * t * t, 0.05, 2.0 * t);
        last = vec![
            (PlacementId(0), StoneId(0), falling, 1.0 * t),
            (PlacementId(1), StoneId(1), pose_of(0.3, 0.0, 0.05, 0.0), 0.0),
        ];
        rec.settle_frame(t, false, &last);
    }
    // The last frame comes 0.5 ms after the one before: thinned, then recorded by finish.
    last[0].2 = pose_of(0.0, 0.6, 0.0, 3.0);
    last[0].3 = 1.5;
    rec.settle_frame(1.0005, false, &last);
    rec.finish().unwrap();

    let bytes = std::fs::read(&path).unwrap();
    let msgs = stream(&bytes);
    let settle = on(&msgs, "/settle");
    // Frames at the first calls at or after 0, 1/30, …, 30/30 s, plus the final one.
    assert_eq!(settle.len(), 32);
    let schema: Value = serde_json::from_str(metrics::SETTLE_SCHEMA).unwrap();
    for m in &settle {
        validate(&schema, &serde_json::from_slice(&m.data).unwrap(), "settle").unwrap();
    }
    let start = secs_to_ns(2.0 * STEP_PERIOD_S + SETTLE_PAUSE_S);
    assert_eq!(settle[0].log_time, start);
    assert_eq!(settle[30].log_time, start + secs_to_ns(1.0));
    assert_eq!(settle[31].log_time, start + secs_to_ns(1.0005));

    let tfs: Vec<_> = on(&msgs, "/tf")
        .into_iter()
        .map(|m| (m.log_time, FrameTransform::decode(&m.data[..]).unwrap()))
        .filter(|(t, _)| *t >= start)
        .collect();
    let of =
        |child: &str| tfs.iter().filter(|(_, t)| t.child_frame_id == child).collect::<Vec<_>>();
    assert_eq!(of("placement_1").len(), 1, "a still stone gets one transform");
    let falling = of("placement_0");
    assert_eq!(falling.len(), 32);
    let (_, final_tf) = falling.last().unwrap();
    let want = pose(&last[0].2);
    assert_eq!(final_tf.translation, want.position);
    assert_eq!(final_tf.rotation, want.orientation);

    // Entities switch to their own frames, then change colour with the speed bin, at most every
    // 0.2 s; the final colour is the final speed's.
    let settle_entities: Vec<_> = scene_updates(&msgs)
        .into_iter()
        .filter(|(t, _)| *t >= start)
        .flat_map(|(t, u)| u.entities.into_iter().map(move |e| (t, e)))
        .collect();
    let stone0: Vec<_> = settle_entities.iter().filter(|(_, e)| e.id == "placement_0").collect();
    let stone1: Vec<_> = settle_entities.iter().filter(|(_, e)| e.id == "placement_1").collect();
    assert_eq!(stone1.len(), 1);
    assert!(stone1[0].1.frame_locked && stone1[0].1.frame_id == "placement_1");
    assert_eq!(stone1[0].1.triangles[0].color, Some(style::speed_colour(0)));
    assert!(stone0.len() > 2 && stone0.len() <= 7, "{} recolours", stone0.len());
    for w in stone0.windows(2) {
        assert!(
            w[1].0 - w[0].0 >= secs_to_ns(SETTLE_COLOUR_HOLD_S) - 1
                || w[1].0 == start + secs_to_ns(1.0005)
        );
    }
    let final_colour = stone0.last().unwrap().1.triangles[0].color;
    assert_eq!(final_colour, Some(style::speed_colour(style::speed_bin(1.5))));
    assert_pose_eq(stone0[0].1.triangles[0].pose.as_ref().unwrap(), &Isometry3::identity());
}

#[test]
fn a_cut_off_recording_is_readable_up_to_its_last_complete_step() {
    let dir = tempfile::tempdir().unwrap();

    // A run that stops without `finish`, as a crash would leave it.
    let path = dir.path().join("crashed.mcap");
    let mut rec = recorder(&path, 5, 5);
    let steps = plan_steps();
    for e in &steps[..3] {
        rec.on_step(e);
    }
    rec.abandon();
    let bytes = std::fs::read(&path).unwrap();
    assert!(mcap::Summary::read(&bytes).is_err() || mcap::Summary::read(&bytes).unwrap().is_none());
    let msgs = stream(&bytes);
    assert_eq!(on(&msgs, "/metrics").len(), 3);
    assert_eq!(scene_updates(&msgs).len(), 1 + 3, "scene, 2 stones, 1 rejected candidate");

    // A finished file cut at every 97th byte: a streaming reader gets a prefix of its messages,
    // and every step whose chunk is complete.
    let path = dir.path().join("full.mcap");
    let mut rec = recorder(&path, 5, 5);
    for e in &steps {
        rec.on_step(e);
    }
    rec.finish().unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let full = stream(&bytes);
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let mut previous = 0;
    for cut in (0..bytes.len()).step_by(97).chain([bytes.len()]) {
        let got = stream(&bytes[..cut]);
        assert!(got.len() >= previous, "cut at {cut}");
        previous = got.len();
        for (a, b) in got.iter().zip(&full) {
            assert_eq!((a.log_time, &a.data), (b.log_time, &b.data), "cut at {cut}");
        }
        // Every chunk that ends before the cut is read whole (each holds one step).
        let complete_until = summary
            .chunk_indexes
            .iter()
            .filter(|c| !c.message_index_offsets.is_empty())
            .filter(|c| c.chunk_start_offset + c.chunk_length <= cut as u64)
            .map(|c| c.message_end_time)
            .max();
        if let Some(t) = complete_until {
            let want = full.iter().filter(|m| m.log_time <= t).count();
            assert!(got.len() >= want, "cut at {cut}: {} < {want}", got.len());
        }
    }
    assert_eq!(previous, full.len());
}

#[test]
#[allow(clippy::print_stderr)]
fn a_150_stone_run_with_a_collapse_stays_a_few_megabytes() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    let n = 150;
    let mut rec = RunRecorder::create(&path, &meta(n)).unwrap();
    for i in 0..n as u32 {
        let mesh = pebble(0.08, 21, 25, u64::from(i));
        assert_eq!(mesh.triangles.len(), 1000);
        rec.add_stone_mesh(StoneId(i), &format!("pebble_{i:03}"), &mesh);
    }
    rec.write_scene(&scene());
    let poses: Vec<_> = (0..n)
        .map(|i| pose_of(0.15 * (i % 10) as f64, 0.0, 0.06 + 0.1 * (i / 10) as f64, i as f64))
        .collect();
    for (i, p) in poses.iter().enumerate() {
        rec.on_step(&step(i, i as u32, Some(*p), None, i + 1));
    }
    let plan_size = std::fs::metadata(&path).unwrap().len();
    // A 5 s collapse recorded at 240 Hz: every stone slides and tumbles, faster and faster.
    for f in 0..=1200 {
        let t = f as f64 / 240.0;
        let frame: Vec<_> = poses
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let k = 0.2 + 0.01 * i as f64;
                let shift = Isometry3::from_parts(
                    Translation3::new(0.5 * k * t * t, 0.0, -0.2 * k * t * t),
                    UnitQuaternion::from_euler_angles(k * t, 0.0, 0.0),
                );
                (PlacementId(i), StoneId(i as u32), shift * p, k * t * 1.1)
            })
            .collect();
        rec.settle_frame(t, false, &frame);
    }
    rec.finish().unwrap();
    let size = std::fs::metadata(&path).unwrap().len();
    eprintln!(
        "150 stones × 1000 triangles: {:.2} MB after planning, {:.2} MB with a 5 s collapse",
        plan_size as f64 / 1e6,
        size as f64 / 1e6
    );
    assert!(plan_size < 6_000_000, "planning part {plan_size} bytes");
    assert!(size < 12_000_000, "whole file {size} bytes");
    let bytes = std::fs::read(&path).unwrap();
    let mut per_topic: std::collections::BTreeMap<String, (usize, usize)> = Default::default();
    for m in stream(&bytes) {
        let e = per_topic.entry(m.channel.topic.clone()).or_default();
        e.0 += 1;
        e.1 += m.data.len();
    }
    eprintln!("messages and uncompressed bytes per topic: {per_topic:?}");
    assert_eq!(
        stream(&bytes).len() as u64,
        mcap::Summary::read(&bytes).unwrap().unwrap().stats.unwrap().message_count
    );
}

/// The whole dome's size: 2400 placements of 1000-triangle stones (like the generated stock, 150
/// shapes placed again and again), then the first frame of its settle (`--nocapture` prints it).
#[test]
#[allow(clippy::print_stderr)]
fn a_2400_stone_dome_stays_well_under_100_megabytes() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    let n = 2400;
    let mut rec = RunRecorder::create(&path, &meta(n)).unwrap();
    for i in 0..150u32 {
        rec.add_stone_mesh(StoneId(i), &format!("pebble_{i:03}"), &pebble(0.08, 21, 25, i.into()));
    }
    rec.write_scene(&scene());
    let poses: Vec<_> = (0..n)
        .map(|i| {
            pose_of(
                0.15 * (i % 40) as f64,
                0.15 * (i / 40 % 10) as f64,
                0.1 * (i / 400) as f64,
                i as f64,
            )
        })
        .collect();
    for (i, p) in poses.iter().enumerate() {
        rec.on_step(&step(i, (i % 150) as u32, Some(*p), None, i + 1));
    }
    let plan_size = std::fs::metadata(&path).unwrap().len();
    let frame: Vec<_> = poses
        .iter()
        .enumerate()
        .map(|(i, p)| (PlacementId(i), StoneId((i % 150) as u32), *p, 0.0))
        .collect();
    rec.settle_frame(0.0, false, &frame);
    rec.finish().unwrap();
    let size = std::fs::metadata(&path).unwrap().len();
    eprintln!(
        "2400 stones × 1000 triangles: {:.1} MB after planning, {:.1} MB with a settle's first frame",
        plan_size as f64 / 1e6,
        size as f64 / 1e6
    );
    assert!(size < 60_000_000, "{size} bytes");
}

#[test]
fn a_voxel_boundary_is_drawn_flat_from_its_surface() {
    let spec = cairn_voxel::GridSpec::new(P3::new(-0.1, -0.1, 0.0), 0.05, [4, 4, 4]).unwrap();
    let mut grid = cairn_voxel::BitGrid::new(spec);
    for v in [[0, 0, 0], [1, 0, 0], [1, 1, 0], [3, 3, 3]] {
        grid.set(v, true);
    }
    let surface = voxel_surface_mesh(&grid);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    let mut rec = RunRecorder::create(&path, &meta(0)).unwrap();
    let scene = SceneGeometry { boundary: vec![surface.clone()], ..SceneGeometry::default() };
    rec.write_scene(&scene);
    rec.finish().unwrap();
    let msgs = stream(&std::fs::read(&path).unwrap());
    let updates = scene_updates(&msgs);
    assert_eq!(updates.len(), 1);
    let entities = &updates[0].1.entities;
    assert_eq!(entities.len(), 1, "empty ground and guide are left out");
    assert_eq!(entities[0].id, "boundary");
    assert_eq!(entities[0].triangles[0].points.len(), 3 * surface.triangles.len());
}

#[test]
#[allow(clippy::print_stderr)]
fn a_wall_scene_at_one_centimetre_stays_small() {
    let params =
        cairn_planner::WallParams { length: 1.5, width: 0.5, height: 1.0, layer_height: None };
    let structure = cairn_planner::wall(&params, 0.01).unwrap();
    let scene = scene_of(&structure);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    let rec = RunRecorder::create(&path, &meta(0)).unwrap();
    let empty = std::fs::metadata(&path).unwrap().len();
    let mut rec = rec;
    rec.write_scene(&scene);
    rec.finish().unwrap();
    let size = std::fs::metadata(&path).unwrap().len() - empty;
    let triangles: usize = scene.boundary.iter().map(|m| m.triangles.len()).sum();
    eprintln!(
        "1.5 × 0.5 × 1 m wall at 1 cm: boundary {triangles} triangles, scene {:.2} MB",
        size as f64 / 1e6
    );
    assert!(size < 3_000_000, "scene {size} bytes");
    let msgs = stream(&std::fs::read(&path).unwrap());
    let ids: Vec<_> = scene_updates(&msgs)[0].1.entities.iter().map(|e| e.id.clone()).collect();
    assert_eq!(ids, ["ground", "boundary"]);
}

/// Every `type` in a schema, at any depth, is one string naming a JSON-schema basic type (what
/// Foxglove-style viewers read).
fn single_types_only(schema: &Value, at: &str) -> Result<(), String> {
    const BASIC: [&str; 7] = ["object", "array", "string", "integer", "number", "boolean", "null"];
    match schema {
        Value::Object(map) => {
            if let Some(ty) = map.get("type")
                && !ty.as_str().is_some_and(|t| BASIC.contains(&t))
            {
                return Err(format!("{at}: type {ty} is not one basic type name"));
            }
            map.iter().try_for_each(|(k, v)| single_types_only(v, &format!("{at}.{k}")))
        }
        Value::Array(items) => items.iter().try_for_each(|v| single_types_only(v, at)),
        _ => Ok(()),
    }
}

#[test]
fn every_json_schema_the_recorder_writes_uses_single_type_names() {
    // A recording with every channel used: steps, a settle, a log line.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    let mut rec = recorder(&path, 5, 5);
    for e in &plan_steps() {
        rec.on_step(e);
    }
    rec.on_message(LogLevel::Info, "done");
    let frame = [(PlacementId(0), StoneId(0), pose_of(0.0, 0.0, 0.05, 0.0), 0.0)];
    rec.settle_frame(0.0, false, &frame);
    rec.finish().unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let mut names = Vec::new();
    for schema in summary.schemas.values().filter(|s| s.encoding == "jsonschema") {
        let value: Value = serde_json::from_slice(&schema.data).unwrap();
        single_types_only(&value, &schema.name).unwrap();
        names.push(schema.name.clone());
    }
    names.sort();
    assert_eq!(names, ["cairn.SettleMetrics", "cairn.StepMetrics"]);
    // The checker itself catches a list of types, and a name that is no type.
    let list = Value::Array(vec!["number".into(), "null".into()]);
    let bad: Value = serde_json::json!({ "properties": { "x": { "type": list } } });
    assert!(single_types_only(&bad, "bad").is_err());
    let bad: Value = serde_json::json!({ "items": [{ "type": "float" }] });
    assert!(single_types_only(&bad, "bad").is_err());
    let good: Value = serde_json::json!({ "type": "object", "items": [{ "type": "number" }] });
    assert!(single_types_only(&good, "good").is_ok());
}

/// The entities a viewer shows at `t` on each scene topic, keyed by topic and entity id, after
/// `messages` (those up to `t`): each message replaces or deletes entities of its own topic, and
/// an entity with a lifetime is gone once it has passed.
fn shown(messages: &[&mcap::Message<'static>], t: u64) -> BTreeMap<(String, String), SceneEntity> {
    let mut state: BTreeMap<(String, String), SceneEntity> = BTreeMap::new();
    for m in messages {
        let topic = &m.channel.topic;
        let update = SceneUpdate::decode(&m.data[..]).unwrap();
        for d in &update.deletions {
            let all = d.r#type == scene_entity_deletion::Type::All as i32;
            state.retain(|(tp, id), _| tp != topic || !(all || *id == d.id));
        }
        for e in update.entities {
            state.insert((topic.clone(), e.id.clone()), e);
        }
    }
    state.retain(|_, e| {
        let ns = |s: u64, n: u32| s * NS_PER_S + u64::from(n);
        match (e.lifetime, e.timestamp) {
            (Some(l), Some(ts)) if l != Duration::default() => {
                ns(ts.sec().into(), ts.nsec()) + ns(l.sec() as u64, l.nsec()) >= t
            }
            _ => true,
        }
    });
    state
}

/// What a viewer shows at `t` after a seek: the latest message of each scene topic at or before
/// `t`, alone.
fn seek(msgs: &[mcap::Message<'static>], t: u64) -> BTreeMap<(String, String), SceneEntity> {
    let mut latest: BTreeMap<&str, &mcap::Message<'static>> = BTreeMap::new();
    for m in msgs.iter().filter(|m| is_scene_topic(&m.channel.topic) && m.log_time <= t) {
        latest.insert(&m.channel.topic, m);
    }
    let mut messages: Vec<_> = latest.into_values().collect();
    messages.sort_by_key(|m| m.log_time);
    shown(&messages, t)
}

/// What a viewer shows at `t` after playing from 0.
fn play(msgs: &[mcap::Message<'static>], t: u64) -> BTreeMap<(String, String), SceneEntity> {
    let messages: Vec<_> =
        msgs.iter().filter(|m| is_scene_topic(&m.channel.topic) && m.log_time <= t).collect();
    shown(&messages, t)
}

#[test]
fn the_block_scheme_holds_every_placement_once() {
    // Brute force: the topics' latest ranges, placement after placement.
    let mut topics: BTreeMap<usize, std::ops::Range<usize>> = BTreeMap::new();
    for count in 1..=5000 {
        let (topic, range) = block_of(count).unwrap();
        assert!(topic < STONE_TOPICS);
        let level = topic / (STONE_TOPIC_BASE - 1);
        topics.retain(|&k, _| k / (STONE_TOPIC_BASE - 1) >= level);
        assert_eq!(range.end, count);
        topics.insert(topic, range);
        let mut covered: Vec<usize> = topics.values().flat_map(|r| r.clone()).collect();
        covered.sort_unstable();
        assert_eq!(covered, (0..count).collect::<Vec<_>>(), "count {count}");
    }
    assert_eq!(block_of(MAX_RECORDED_PLACEMENTS).map(|b| b.1.len()), Some(1));
    assert_eq!(block_of(4096), Some((45, 0..4096)));
    assert_eq!(block_of(MAX_RECORDED_PLACEMENTS + 1), None);
    assert_eq!(block_of(0), None);
}

#[test]
fn a_seek_anywhere_shows_the_structure_as_built_up_to_then() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    let n = 300;
    let mut rec = recorder(&path, n, n as u32);
    // 300 placements (blocks of 1, 16 and 256), every fifth draw rejected.
    let mut placed: Vec<(u64, Isometry3<f64>)> = Vec::new();
    let mut step_no = 0;
    while placed.len() < n {
        let p =
            pose_of(0.1 * (placed.len() % 20) as f64, 0.0, 0.1 * (placed.len() / 20) as f64, 0.3);
        let rejected = (step_no % 5 == 4).then_some(RejectReason::NotStable);
        let n_placed = placed.len() + usize::from(rejected.is_none());
        rec.on_step(&step(step_no, (step_no % n) as u32, Some(p), rejected, n_placed));
        if rejected.is_none() {
            placed.push((secs_to_ns((step_no + 1) as f64 * STEP_PERIOD_S), p));
        }
        step_no += 1;
    }
    // A settle: the stones sink at speeds that change bins now and then.
    let frames: Vec<Vec<SettlePose>> = (0..=60)
        .map(|f| {
            let t = f as f64 / 30.0;
            placed
                .iter()
                .enumerate()
                .map(|(i, (_, p))| {
                    let speed = 0.05 * t * (i % 7) as f64;
                    let sink = Translation3::new(0.0, 0.0, -0.01 * t * (i % 7) as f64);
                    (PlacementId(i), StoneId(i as u32), sink * p, speed)
                })
                .collect()
        })
        .collect();
    for (f, frame) in frames.iter().enumerate() {
        rec.settle_frame(f as f64 / 30.0, false, frame);
    }
    rec.finish().unwrap();
    let msgs = stream(&std::fs::read(&path).unwrap());
    let settle_start = on(&msgs, "/settle")[0].log_time;
    let end = msgs.last().unwrap().log_time;

    let mut times: Vec<u64> = placed.iter().map(|(t, _)| *t).collect();
    times.extend(placed.iter().map(|(t, _)| t + 1).chain(placed.iter().map(|(t, _)| t - 1)));
    times.extend([0, settle_start - 1, settle_start, settle_start + 5, end, end + 1]);
    times.extend(on(&msgs, "/settle").iter().map(|m| m.log_time + 3));
    times.sort_unstable();
    times.dedup();
    for (i, &t) in times.iter().enumerate() {
        let seen = seek(&msgs, t);
        // The static scene, always.
        let statics: Vec<_> =
            seen.keys().filter(|(topic, _)| topic == "/scene").map(|k| k.1.as_str()).collect();
        assert_eq!(statics, ["boundary", "ground", "guide"], "t = {t}");
        // Every stone placed by t, once, and nothing else.
        let stones: Vec<(&str, &SceneEntity)> = seen
            .iter()
            .filter(|((topic, _), _)| topic.starts_with("/scene/stones/"))
            .map(|((_, id), e)| (id.as_str(), e))
            .collect();
        let mut ids: Vec<&str> = stones.iter().map(|s| s.0).collect();
        ids.sort_unstable();
        let mut want: Vec<String> = placed
            .iter()
            .enumerate()
            .filter(|(_, (at, _))| *at <= t)
            .map(|(k, _)| format!("placement_{k}"))
            .collect();
        want.sort_unstable();
        assert_eq!(ids, want, "t = {t}");
        for (id, e) in &stones {
            let k: usize = id.strip_prefix("placement_").unwrap().parse().unwrap();
            if t < settle_start {
                assert_eq!(e.frame_id, "world");
                assert_pose_eq(e.triangles[0].pose.as_ref().unwrap(), &placed[k].1);
            } else {
                assert!(e.frame_locked && e.frame_id == *id, "t = {t}: {id} in {}", e.frame_id);
            }
        }
        // A rejected candidate only within its second.
        for ((topic, id), e) in &seen {
            if topic == "/scene/rejected" {
                let ts = e.timestamp.unwrap();
                let at = u64::from(ts.sec()) * NS_PER_S + u64::from(ts.nsec());
                assert!(at <= t && t <= at + secs_to_ns(REJECTED_LIFETIME_S), "{id} at {t}");
            }
        }
        // After a seek as after playing (the full replay is checked at every tenth time).
        if i % 10 == 0 || t >= settle_start {
            assert_eq!(seen, play(&msgs, t), "t = {t}");
        }
    }
    // At the end every stone shows the colour of its final speed.
    for ((_, id), e) in seek(&msgs, end).iter().filter(|k| k.0.0.starts_with("/scene/stones/")) {
        let k: usize = id.strip_prefix("placement_").unwrap().parse().unwrap();
        let speed = frames.last().unwrap()[k].3;
        assert_eq!(e.triangles[0].color, Some(style::speed_colour(style::speed_bin(speed))));
    }
}

#[test]
fn a_large_settle_resends_each_group_in_proportion_to_its_size() {
    // 1200 stones in 60 groups of 20: each group is re-sent at most every 0.2 s × 20 / 8 = 0.5 s
    // of simulated time, however often its stones change speed bin (here every stone sweeps the
    // seven bins twice a second), and every stone ends in the colour of its final speed.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    let n = 1200;
    let mut rec = RunRecorder::create(&path, &meta(n)).unwrap();
    for i in 0..20u32 {
        rec.add_stone_mesh(StoneId(i), &format!("pebble_{i:02}"), &pebble(0.05, 4, 6, i.into()));
    }
    rec.write_scene(&scene());
    let speed = |i: usize, t: f64| 10f64.powf(-3.0 + 3.5 * (2.0 * t + i as f64 / n as f64).fract());
    let frame = |t: f64| -> Vec<SettlePose> {
        (0..n)
            .map(|i| {
                let p = pose_of(0.1 * (i % 40) as f64, 0.1 * (i / 40) as f64, t * t, 0.0);
                (PlacementId(i), StoneId((i % 20) as u32), p, speed(i, t))
            })
            .collect()
    };
    for k in 0..=60 {
        rec.settle_frame(f64::from(k) / 30.0, false, &frame(f64::from(k) / 30.0));
    }
    rec.finish().unwrap();
    let msgs = stream(&std::fs::read(&path).unwrap());
    let start = on(&msgs, "/settle")[0].log_time;
    let hold = secs_to_ns(group_hold_s(n / STONE_TOPICS));
    assert_eq!(hold, secs_to_ns(0.5));
    let mut latest: HashMap<String, SceneEntity> = HashMap::new();
    for k in 0..STONE_TOPICS {
        let sends: Vec<u64> = on(&msgs, &stone_topic_name(k))
            .into_iter()
            .filter(|m| m.log_time >= start)
            .map(|m| {
                let update = SceneUpdate::decode(&m.data[..]).unwrap();
                for e in update.entities {
                    latest.insert(e.id.clone(), e);
                }
                m.log_time
            })
            .collect();
        // The first frame, a send at most every 0.5 s of the 2 s, and the final colours.
        assert!(sends.len() >= 3 && sends.len() <= 1 + 4 + 1, "group {k}: {sends:?}");
        let (last, rest) = sends.split_last().unwrap();
        for w in rest.windows(2) {
            assert!(w[1] - w[0] >= hold - 1, "group {k}: {sends:?}");
        }
        assert_eq!(*last, start + secs_to_ns(2.0), "group {k}: the final colours at the end");
    }
    assert_eq!(latest.len(), n);
    for i in 0..n {
        let e = &latest[&format!("placement_{i}")];
        let want = style::speed_colour(style::speed_bin(speed(i, 2.0)));
        assert_eq!(e.triangles[0].color, Some(want), "stone {i}");
    }
}
