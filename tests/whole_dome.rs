//! `quarters = 4`: a small dome planned as a quarter and mirrored into the whole dome; its
//! layout.json read back independently (the mesh files, reflected by hand), `cairn check` and
//! `cairn settle` on it.

use cairn_planner::read_mesh;
use foxglove::Decode;
use foxglove::messages::{FrameTransform, SceneUpdate};
use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion};
use serde_json::Value;

use crate::util::{TestDir, assert_clean_error, assert_success};

const DOME: &str = r#"
seed = 3
[stock]
path = "stones"
[structure]
kind = "dome"
inner_radius = 0.4
thickness = 0.12
segment_width = 0.15
segment_height = 0.12
extension = 0.06
max_rings = 1
quarters = 4
[planner]
voxel_size = 0.02
yaw_steps = 4
max_consecutive_failures = 4
[physics]
local_check = false
global_check = true
duration = 0.2
"#;

fn pose(entry: &Value) -> Isometry3<f64> {
    let f = |v: &Value| v.as_f64().expect("number");
    let (p, o) = (&entry["position"], &entry["orientation"]);
    Isometry3::from_parts(
        Translation3::new(f(&p[0]), f(&p[1]), f(&p[2])),
        UnitQuaternion::from_quaternion(Quaternion::new(
            f(&o["w"]),
            f(&o["x"]),
            f(&o["y"]),
            f(&o["z"]),
        )),
    )
}

/// The world points of an entry's mesh file by layout.json's convention alone:
/// world = R·(scale·p') + t, p' = p or, when `mirrored`, (−p_x, p_y, p_z).
fn world(root: &std::path::Path, entry: &Value) -> Vec<Point3<f64>> {
    let mesh = read_mesh(&root.join(entry["mesh"].as_str().expect("mesh"))).expect("mesh file");
    let scale = entry["scale"].as_f64().expect("scale");
    let mirrored = entry["mirrored"].as_bool().unwrap_or(false);
    let pose = pose(entry);
    mesh.vertices
        .iter()
        .map(|p| {
            let p = if mirrored { Point3::new(-p.x, p.y, p.z) } else { *p };
            pose * (p * scale)
        })
        .collect()
}

#[test]
fn a_small_whole_dome_is_the_quarter_and_its_exact_images() {
    let dir = TestDir::new();
    dir.small_stones(10, 4);
    dir.write("dome.toml", DOME);
    let out = dir.cairn(&["plan", "dome.toml", "--quiet", "--out", "out"]);
    assert_success(&out);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("global check: the structure"), "{stdout}");
    let layout: Value = serde_json::from_slice(
        &std::fs::read(dir.path().join("out/layout.json")).expect("layout.json"),
    )
    .expect("json");
    assert_eq!(layout["version"], 3);
    assert_eq!(layout["complete"], true);
    assert_eq!(layout["config"]["structure"]["quarters"], 4);
    let stones = layout["stones"].as_array().expect("stones");
    let planned: Vec<&Value> = stones.iter().filter(|s| s.get("image_of").is_none()).collect();
    assert!(!planned.is_empty());
    assert_eq!(stones.len(), 4 * planned.len());
    assert_eq!(layout["summary"]["placed"].as_u64(), Some(stones.len() as u64));
    // The summary tells the planned stones from the images: every draw placed one or was refused.
    let line = format!(
        "stones placed     {} in the planned quarter, {} in the whole dome",
        planned.len(),
        stones.len()
    );
    assert!(stdout.contains(&line), "{line}\n{stdout}");
    let rejected = &layout["summary"]["rejected"];
    let refused: u64 = [
        "no_feasible_position",
        "not_stable",
        "no_exact_position",
        "physics",
        "settled_out_of_place",
        "assembly",
        "check_failed",
    ]
    .iter()
    .map(|k| rejected[*k].as_u64().unwrap_or(0))
    .sum();
    assert_eq!(layout["summary"]["drawn"].as_u64(), Some(planned.len() as u64 + refused));
    let root = std::path::PathBuf::from(layout["mesh_root"].as_str().expect("root"));
    let mut mirrored = 0;
    for (k, entry) in stones.iter().enumerate() {
        assert_eq!(entry["order"].as_u64(), Some(k as u64));
        let Some(image) = entry.get("image_of") else {
            assert!(entry.get("mirrored").is_none(), "a planned stone is never mirrored");
            continue;
        };
        let source = &stones[image["order"].as_u64().expect("order") as usize];
        assert_eq!(entry["stone_id"], source["stone_id"]);
        assert_eq!(entry["mesh"], source["mesh"]);
        let planes: Vec<&str> = image["planes"]
            .as_array()
            .expect("planes")
            .iter()
            .map(|p| p.as_str().unwrap())
            .collect();
        // One reflection is the mirror-image stone; two are the stone itself, turned.
        let is_mirrored = entry["mirrored"].as_bool().unwrap_or(false);
        assert_eq!(is_mirrored, planes.len() == 1, "{planes:?}");
        mirrored += usize::from(is_mirrored);
        // Vertex for vertex, the image is the planned stone reflected across its planes.
        let reflect = |p: Point3<f64>| {
            planes.iter().fold(p, |p, plane| match *plane {
                "phi0" => Point3::new(p.x, -p.y, p.z),
                "phi90" => Point3::new(-p.x, p.y, p.z),
                other => panic!("unknown plane {other}"),
            })
        };
        for (a, b) in world(&root, source).into_iter().zip(world(&root, entry)) {
            assert!((reflect(a) - b).norm() < 1e-9, "{planes:?}: {a} → {b}");
        }
    }
    assert_eq!(mirrored, 2 * planned.len());
    // The exact check of the whole dome, on the reflected meshes, passes.
    assert!(layout["summary"]["max_overlap_m"].as_f64().expect("overlap") < 0.001);
    assert_success(&dir.cairn(&["check", "out/layout.json", "--tolerance", "0.001"]));
    // settle.json names the stock stone and whether it is mirrored; so does a later `cairn settle`.
    for file in ["out/settle.json", "again/settle.json"] {
        if file.starts_with("again") {
            assert_success(&dir.cairn(&["settle", "out/layout.json", "--out", "again"]));
        }
        let settle: Value =
            serde_json::from_slice(&std::fs::read(dir.path().join(file)).expect(file))
                .expect("json");
        let entries = settle["stones"].as_array().expect("stones");
        assert_eq!(entries.len(), stones.len());
        for (e, s) in entries.iter().zip(stones) {
            assert_eq!(e["stone_id"], s["stone_id"], "{file}");
            assert_eq!(e.get("mirrored"), s.get("mirrored"), "{file}");
        }
    }
    // Both recordings animate every placement of the whole dome, each with its own mesh (a
    // placement whose mesh is not registered gets no entity).
    let want: std::collections::BTreeSet<String> =
        (0..stones.len()).map(|k| format!("placement_{k}")).collect();
    for mcap in ["out/run.mcap", "again/run.mcap"] {
        let bytes = std::fs::read(dir.path().join(mcap)).expect(mcap);
        let stream = mcap::MessageStream::new(&bytes).expect("a finished recording");
        let (mut entities, mut frames) =
            (std::collections::BTreeSet::new(), std::collections::BTreeSet::new());
        for message in stream.map(|m| m.expect("message")) {
            match message.channel.topic.as_str() {
                topic if topic.starts_with("/scene") => entities.extend(
                    SceneUpdate::decode(&message.data[..])
                        .expect("SceneUpdate")
                        .entities
                        .into_iter()
                        .filter(|e| e.id.starts_with("placement_") && !e.triangles.is_empty())
                        .map(|e| e.id),
                ),
                "/tf" => {
                    let tf = FrameTransform::decode(&message.data[..]).expect("tf");
                    if tf.child_frame_id.starts_with("placement_") {
                        frames.insert(tf.child_frame_id);
                    }
                }
                _ => {}
            }
        }
        assert_eq!((&entities, &frames), (&want, &want), "{mcap}");
    }
}

#[test]
fn quarters_other_than_one_or_four_are_refused() {
    let dir = TestDir::new();
    dir.small_stones(3, 4);
    dir.write("dome.toml", DOME.replace("quarters = 4", "quarters = 2"));
    let out = dir.cairn(&["plan", "dome.toml", "--quiet"]);
    assert_clean_error(&out, &["dome.toml:", "structure.quarters", "must be 1", "or 4", "got 2"]);
}
