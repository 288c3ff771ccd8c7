//! `structure.glb` and `structure.png` of real runs: the glTF file read back gives the layout's
//! poses and meshes and passes the Khronos validator (where Node and `.ci/gltf` are installed);
//! the pictures decode and show the structure.

use std::path::Path;
use std::process::Command;

use cairn_planner::{Stone, StoneId, read_mesh};
use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion};
use serde_json::Value;

use crate::util::{TestDir, assert_success};

const WALL: &str = r#"
seed = 3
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
duration = 0.3
[output]
mcap = false
"#;

/// A GLB file's JSON document and binary chunk.
fn unpack(glb: &[u8]) -> (Value, Vec<u8>) {
    let u32_at = |at: usize| u32::from_le_bytes(glb[at..at + 4].try_into().expect("4 bytes"));
    assert_eq!(&glb[0..4], b"glTF", "GLB magic");
    assert_eq!(u32_at(4), 2, "GLB version");
    assert_eq!(u32_at(8) as usize, glb.len(), "GLB length");
    let json_len = u32_at(12) as usize;
    assert_eq!(&glb[16..20], b"JSON");
    let doc: Value = serde_json::from_slice(&glb[20..20 + json_len]).expect("glTF JSON");
    let at = 20 + json_len;
    let bin_len = u32_at(at) as usize;
    assert_eq!(&glb[at + 4..at + 8], b"BIN\0");
    (doc, glb[at + 8..at + 8 + bin_len].to_vec())
}

fn numbers(v: &Value) -> Vec<f64> {
    v.as_array().expect("array").iter().map(|x| x.as_f64().expect("number")).collect()
}

/// The vertices of a VEC3 float accessor.
fn positions(doc: &Value, bin: &[u8], accessor: usize) -> Vec<Point3<f64>> {
    let a = &doc["accessors"][accessor];
    assert_eq!(a["componentType"], 5126);
    assert_eq!(a["type"], "VEC3");
    let view = &doc["bufferViews"][a["bufferView"].as_u64().expect("view") as usize];
    let start = view["byteOffset"].as_u64().unwrap_or(0) as usize;
    let count = a["count"].as_u64().expect("count") as usize;
    let f = |i: usize| {
        f64::from(f32::from_le_bytes(
            bin[start + 4 * i..start + 4 * i + 4].try_into().expect("f32"),
        ))
    };
    (0..count).map(|k| Point3::new(f(3 * k), f(3 * k + 1), f(3 * k + 2))).collect()
}

fn bounds(points: impl Iterator<Item = Point3<f64>>) -> [[f64; 3]; 2] {
    let mut b = [[f64::INFINITY; 3], [f64::NEG_INFINITY; 3]];
    for p in points {
        for axis in 0..3 {
            b[0][axis] = b[0][axis].min(p[axis]);
            b[1][axis] = b[1][axis].max(p[axis]);
        }
    }
    b
}

/// Runs the Khronos glTF validator on `file` when Node and `.ci/gltf/node_modules` are there
/// (`.ci/run` installs the validator); under CI, Node without the validator is an error.
fn validate_gltf(file: &Path) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let script = root.join(".ci/gltf/validate.js");
    let installed = root.join(".ci/gltf/node_modules/gltf-validator").is_dir();
    let node = Command::new("node").arg("--version").output().is_ok_and(|o| o.status.success());
    if !(installed && node) {
        assert!(
            !node || std::env::var_os("CI").is_none(),
            "CI with Node but without the glTF validator: `npm ci --prefix .ci/gltf` (in .ci/run)"
        );
        #[allow(clippy::print_stderr, reason = "says why a check was skipped")]
        {
            eprintln!("glTF validator not installed (npm ci --prefix .ci/gltf): not run");
        }
        return;
    }
    let out = Command::new("node").arg(&script).arg(file).output().expect("running node");
    let report = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "glTF validator: {report}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(report.contains(" 0 errors"), "{report}");
}

fn decode_png(path: &Path) -> (u32, u32, Vec<u8>) {
    let file = std::fs::File::open(path).expect("structure.png");
    let decoder = png::Decoder::new(std::io::BufReader::new(file));
    let mut reader = decoder.read_info().expect("a PNG");
    let mut buf = vec![0; reader.output_buffer_size().expect("size")];
    let info = reader.next_frame(&mut buf).expect("a frame");
    assert_eq!(info.color_type, png::ColorType::Rgb);
    buf.truncate(info.buffer_size());
    (info.width, info.height, buf)
}

#[test]
fn structure_glb_gives_the_layout_poses_and_meshes_and_passes_the_validator() {
    let dir = TestDir::new();
    dir.small_stones(12, 5);
    dir.write("wall.toml", WALL);
    assert_success(&dir.cairn(&["plan", "wall.toml", "--quiet"]));
    let layout: Value = serde_json::from_slice(
        &std::fs::read(dir.path().join("wall/layout.json")).expect("layout"),
    )
    .expect("json");
    let entries = layout["stones"].as_array().expect("stones");
    assert!(entries.len() >= 2, "{} stones placed", entries.len());
    let glb_path = dir.path().join("wall/structure.glb");
    let (doc, bin) = unpack(&std::fs::read(&glb_path).expect("structure.glb"));
    assert_eq!(doc["asset"]["version"], "2.0");

    // The root turns z up into y up; its children are the placements, in order.
    let root = &doc["nodes"][0];
    let h = std::f64::consts::FRAC_1_SQRT_2;
    let r = numbers(&root["rotation"]);
    assert!((r[0] + h).abs() < 1e-12 && r[1] == 0.0 && r[2] == 0.0 && (r[3] - h).abs() < 1e-12);
    let children: Vec<usize> = root["children"]
        .as_array()
        .expect("children")
        .iter()
        .map(|c| c.as_u64().unwrap() as usize)
        .collect();
    assert_eq!(children.len(), entries.len());

    let mesh_root = Path::new(layout["mesh_root"].as_str().expect("root"));
    for (entry, &node_index) in entries.iter().zip(&children) {
        let order = entry["order"].as_u64().expect("order");
        let node = &doc["nodes"][node_index];
        assert_eq!(node["name"], format!("placement_{order}"));
        assert_eq!(node["extras"]["stone_id"], entry["stone_id"]);
        // The node's pose is the layout's pose of the canonical mesh, to 1e-6 m.
        let id = entry["stone_id"].as_u64().expect("id") as u32;
        let scale = entry["scale"].as_f64().expect("scale");
        let file_mesh =
            read_mesh(&mesh_root.join(entry["mesh"].as_str().expect("mesh"))).expect("mesh");
        let stone =
            Stone::from_mesh(StoneId(id), String::new(), "x".into(), scale, file_mesh.clone())
                .expect("stone");
        let (p, o) = (&entry["position"], &entry["orientation"]);
        let f = |v: &Value| v.as_f64().expect("number");
        let layout_pose = Isometry3::from_parts(
            Translation3::new(f(&p[0]), f(&p[1]), f(&p[2])),
            UnitQuaternion::from_quaternion(Quaternion::new(
                f(&o["w"]),
                f(&o["x"]),
                f(&o["y"]),
                f(&o["z"]),
            )),
        );
        let want = stone.canonical_pose(&layout_pose);
        let t = numbers(&node["translation"]);
        let q = numbers(&node["rotation"]);
        assert!((want.translation.vector - nalgebra::Vector3::new(t[0], t[1], t[2])).norm() < 1e-6);
        let w = want.rotation.into_inner();
        let dot = q[0] * w.i + q[1] * w.j + q[2] * w.k + q[3] * w.w;
        assert!((dot.abs() - 1.0).abs() < 1e-9, "placement {order} orientation");
        let pose = Isometry3::from_parts(
            Translation3::new(t[0], t[1], t[2]),
            UnitQuaternion::from_quaternion(Quaternion::new(q[3], q[0], q[1], q[2])),
        );
        // The node's mesh, posed, is where the layout puts the mesh file's points.
        let mesh = &doc["meshes"][node["mesh"].as_u64().expect("mesh") as usize];
        let primitive = &mesh["primitives"][0];
        let accessor = primitive["attributes"]["POSITION"].as_u64().expect("POSITION") as usize;
        let got = bounds(positions(&doc, &bin, accessor).into_iter().map(|v| pose * v));
        let want = bounds(file_mesh.vertices.iter().map(|v| layout_pose * (v * scale)));
        for k in 0..2 {
            for axis in 0..3 {
                assert!(
                    (got[k][axis] - want[k][axis]).abs() < 1e-5,
                    "placement {order}: {got:?} vs {want:?}"
                );
            }
        }
        // Its material is its placement-order colour: blue first, red last.
        let material =
            &doc["materials"][primitive["material"].as_u64().expect("material") as usize];
        let colour = numbers(&material["pbrMetallicRoughness"]["baseColorFactor"]);
        if order == 0 {
            assert!(colour[2] > 0.8 && colour[0] < 0.3, "{colour:?}");
        }
        if order as usize == entries.len() - 1 {
            assert!(colour[0] > 0.8 && colour[2] < 0.3, "{colour:?}");
        }
    }
    validate_gltf(&glb_path);

    // structure.png: two views side by side, the structure in the middle of each on white.
    let (width, height, rgb) = decode_png(&dir.path().join("wall/structure.png"));
    assert_eq!((width, height), (960, 400));
    let at = |x: u32, y: u32| {
        let i = 3 * (y * width + x) as usize;
        [rgb[i], rgb[i + 1], rgb[i + 2]]
    };
    for (x, y) in [(0, 0), (959, 0), (0, 399), (959, 399), (480, 0)] {
        assert_eq!(at(x, y), [255, 255, 255], "({x}, {y})");
    }
    for view in 0..2 {
        let drawn =
            (0..480 * 400).filter(|k| at(view * 480 + k % 480, k / 480) != [255, 255, 255]).count();
        assert!(drawn > 480 * 400 / 20, "view {view}: {drawn} pixels drawn");
    }

    // `cairn settle` pictures the settled structure too.
    assert_success(&dir.cairn(&["settle", "wall/layout.json", "--out", "settled"]));
    let (width, height, rgb) = decode_png(&dir.path().join("settled/structure.png"));
    assert_eq!((width, height), (960, 400));
    assert!(rgb.chunks(3).any(|p| p != [255, 255, 255]));
}
