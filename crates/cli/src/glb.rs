//! `structure.glb`: the blueprint as binary glTF 2.0, for robot-cell and web viewers, Blender and
//! Foxglove's `ModelPrimitive`.
//!
//! The file has one scene whose root node `world` turns cairn's z-up world into glTF's y-up (a
//! rotation of −90° about x); its children are one node per placed stone, named `placement_<n>`
//! like the entities of `run.mcap` (n the placement's `order` in layout.json), in placement order.
//! A stone node's `translation` and `rotation` (quaternion x, y, z, w) are the placement's pose,
//! world (z up, metres) from the stone's canonical frame, and its mesh holds the stone's canonical
//! mesh: a program reads the poses back from the nodes. Stones placed several times (with
//! replacement) share one vertex and index buffer (accessors), and a mirror-image stone has its own
//! reflected mesh, so every transform is a rotation. Each node has its own mesh object (one
//! primitive, no JSON cost to speak of) so that it can have its own material: the blue → red ramp of
//! placement order, as in `structure.ply`. Node `extras` hold `order` and `stone_id`.
//!
//! Layout of the binary chunk: for each distinct stone shape, its vertices (`f32` × 3) then its
//! triangle indices (`u32` × 3), each 4-byte aligned; positions carry their `min`/`max`. Without
//! normals, viewers shade the stones flat (glTF 2.0, 3.7.2.1).

use nalgebra::Isometry3;
use serde_json::{Value, json};

use cairn_planner::{Stone, TriMesh};

/// Name of the root node that turns z up into glTF's y up.
pub const ROOT_NODE: &str = "world";

/// One placed stone of a [`structure_glb`] file.
pub struct GlbNode<'a> {
    /// The node's name, `placement_<n>`.
    pub name: String,
    /// The placement's order (n).
    pub order: usize,
    /// The stock stone's id.
    pub stone_id: u32,
    /// The shape, in the stone's canonical frame: stones with the same `shape` key share it.
    pub shape: (u32, &'a TriMesh),
    /// World (z up, metres) from the canonical frame.
    pub pose: Isometry3<f64>,
    /// Linear RGB in \[0, 1\].
    pub colour: [f64; 3],
}

/// The `structure.glb` of placed stones (stone and pose, world from canonical), placement `n`
/// being the n-th: `stone_ids` are their stock ids (as in layout.json), `colours` their colours.
pub fn placed_glb(
    placed: &[(&Stone, Isometry3<f64>)],
    stone_ids: &[u32],
    colours: &[[f64; 3]],
) -> Vec<u8> {
    let nodes: Vec<GlbNode<'_>> = placed
        .iter()
        .zip(stone_ids.iter().zip(colours))
        .enumerate()
        .map(|(order, ((stone, pose), (&stone_id, &colour)))| GlbNode {
            name: format!("placement_{order}"),
            order,
            stone_id,
            shape: (stone.id.0, stone.mesh.mesh()),
            pose: *pose,
            colour,
        })
        .collect();
    structure_glb(&nodes, &format!("cairn {}", env!("CARGO_PKG_VERSION")))
}

/// The binary glTF 2.0 file of `nodes`; `generator` names the writer (`asset.generator`).
pub fn structure_glb(nodes: &[GlbNode<'_>], generator: &str) -> Vec<u8> {
    let mut bin: Vec<u8> = Vec::new();
    let mut buffer_views = Vec::new();
    let mut accessors = Vec::new();
    // Shape key → (POSITION accessor, indices accessor).
    let mut shapes: Vec<(u32, usize, usize)> = Vec::new();
    let mut meshes = Vec::new();
    let mut materials = Vec::new();
    let mut stone_nodes = Vec::new();
    let mut json_nodes = Vec::new();
    for node in nodes {
        let (key, mesh) = node.shape;
        let (position, indices) = match shapes.iter().find(|s| s.0 == key) {
            Some(&(_, p, i)) => (p, i),
            None => {
                let (p, i) = add_mesh(mesh, &mut bin, &mut buffer_views, &mut accessors);
                shapes.push((key, p, i));
                (p, i)
            }
        };
        let [r, g, b] = node.colour.map(|c| c.clamp(0.0, 1.0));
        materials.push(json!({
            "name": node.name,
            "pbrMetallicRoughness": {
                "baseColorFactor": [r, g, b, 1.0],
                "metallicFactor": 0.0,
                "roughnessFactor": 0.9
            }
        }));
        meshes.push(json!({
            "name": node.name,
            "primitives": [{
                "attributes": { "POSITION": position },
                "indices": indices,
                "material": materials.len() - 1,
                "mode": 4
            }]
        }));
        let t = node.pose.translation.vector;
        let q = node.pose.rotation.coords; // i, j, k, w
        stone_nodes.push(json_nodes.len() + 1);
        json_nodes.push(json!({
            "name": node.name,
            "mesh": meshes.len() - 1,
            "translation": [t.x, t.y, t.z],
            "rotation": [q[0], q[1], q[2], q[3]],
            "extras": { "order": node.order, "stone_id": node.stone_id }
        }));
    }
    let half = std::f64::consts::FRAC_1_SQRT_2;
    let mut root = json!({ "name": ROOT_NODE, "rotation": [-half, 0.0, 0.0, half] });
    if !stone_nodes.is_empty() {
        root["children"] = json!(stone_nodes);
    }
    json_nodes.insert(0, root);
    let mut doc = json!({
        "asset": { "version": "2.0", "generator": generator },
        "scene": 0,
        "scenes": [{ "name": "structure", "nodes": [0] }],
        "nodes": json_nodes,
    });
    if !meshes.is_empty() {
        doc["meshes"] = Value::Array(meshes);
        doc["materials"] = Value::Array(materials);
        doc["accessors"] = Value::Array(accessors);
        doc["bufferViews"] = Value::Array(buffer_views);
        doc["buffers"] = json!([{ "byteLength": bin.len() }]);
    }
    pack(&doc, &bin)
}

/// Appends a mesh's vertices and indices to `bin` with their buffer views and accessors; returns
/// the POSITION and indices accessors.
fn add_mesh(
    mesh: &TriMesh,
    bin: &mut Vec<u8>,
    views: &mut Vec<Value>,
    accessors: &mut Vec<Value>,
) -> (usize, usize) {
    let mut min = [f32::INFINITY; 3];
    let mut max = [f32::NEG_INFINITY; 3];
    let start = bin.len();
    for v in &mesh.vertices {
        for axis in 0..3 {
            let x = v[axis] as f32;
            min[axis] = min[axis].min(x);
            max[axis] = max[axis].max(x);
            bin.extend_from_slice(&x.to_le_bytes());
        }
    }
    views.push(json!({
        "buffer": 0, "byteOffset": start, "byteLength": bin.len() - start, "target": 34962
    }));
    accessors.push(json!({
        "bufferView": views.len() - 1,
        "componentType": 5126,
        "count": mesh.vertices.len(),
        "type": "VEC3",
        "min": min,
        "max": max
    }));
    let position = accessors.len() - 1;
    let start = bin.len();
    for i in mesh.triangles.iter().flatten() {
        bin.extend_from_slice(&i.to_le_bytes());
    }
    views.push(json!({
        "buffer": 0, "byteOffset": start, "byteLength": bin.len() - start, "target": 34963
    }));
    accessors.push(json!({
        "bufferView": views.len() - 1,
        "componentType": 5125,
        "count": 3 * mesh.triangles.len(),
        "type": "SCALAR"
    }));
    (position, accessors.len() - 1)
}

/// The GLB container: header, JSON chunk (padded with spaces), BIN chunk (padded with zeros).
fn pack(doc: &Value, bin: &[u8]) -> Vec<u8> {
    let mut json = serde_json::to_vec(doc).expect("a JSON value serializes");
    while !json.len().is_multiple_of(4) {
        json.push(b' ');
    }
    let mut bin = bin.to_vec();
    while !bin.len().is_multiple_of(4) {
        bin.push(0);
    }
    let bin_chunk = if bin.is_empty() { 0 } else { 8 + bin.len() };
    let total = 12 + 8 + json.len() + bin_chunk;
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(json.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&json);
    if !bin.is_empty() {
        out.extend_from_slice(&(bin.len() as u32).to_le_bytes());
        out.extend_from_slice(b"BIN\0");
        out.extend_from_slice(&bin);
    }
    out
}

#[cfg(test)]
mod tests {
    use nalgebra::{Point3, Translation3, UnitQuaternion, Vector3};

    use super::*;

    /// A GLB read back by hand: the JSON document and the binary chunk.
    pub(crate) fn unpack(glb: &[u8]) -> (Value, Vec<u8>) {
        let u32_at = |at: usize| u32::from_le_bytes(glb[at..at + 4].try_into().unwrap()) as usize;
        assert_eq!(&glb[0..4], b"glTF");
        assert_eq!(u32_at(4), 2);
        assert_eq!(u32_at(8), glb.len());
        let json_len = u32_at(12);
        assert_eq!(&glb[16..20], b"JSON");
        assert_eq!(json_len % 4, 0);
        let doc = serde_json::from_slice(&glb[20..20 + json_len]).unwrap();
        let at = 20 + json_len;
        if at == glb.len() {
            return (doc, Vec::new());
        }
        let bin_len = u32_at(at);
        assert_eq!(&glb[at + 4..at + 8], b"BIN\0");
        assert_eq!(at + 8 + bin_len, glb.len());
        (doc, glb[at + 8..].to_vec())
    }

    #[test]
    fn two_placements_of_one_stone_share_its_buffers_and_keep_their_poses() {
        let cube = TriMesh::cuboid(Point3::new(-0.1, -0.2, -0.3), Point3::new(0.1, 0.2, 0.3));
        let other = TriMesh::cuboid(Point3::new(0.0, 0.0, 0.0), Point3::new(0.05, 0.05, 0.05));
        let pose = |x: f64, yaw: f64| {
            Isometry3::from_parts(
                Translation3::new(x, 0.25, 1.0 / 3.0),
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
            )
        };
        let nodes = [
            GlbNode {
                name: "placement_0".into(),
                order: 0,
                stone_id: 7,
                shape: (7, &cube),
                pose: pose(0.1, 0.3),
                colour: [0.0, 0.0, 1.0],
            },
            GlbNode {
                name: "placement_1".into(),
                order: 1,
                stone_id: 2,
                shape: (2, &other),
                pose: pose(0.2, -1.0),
                colour: [0.5, 0.0, 0.5],
            },
            GlbNode {
                name: "placement_2".into(),
                order: 2,
                stone_id: 7,
                shape: (7, &cube),
                pose: pose(-0.4, 2.0),
                colour: [1.0, 0.0, 0.0],
            },
        ];
        let glb = structure_glb(&nodes, "test");
        let (doc, bin) = unpack(&glb);
        // Two shapes: 8 vertices and 36 indices each.
        assert_eq!(bin.len(), 2 * (8 * 12 + 36 * 4));
        assert_eq!(doc["accessors"].as_array().unwrap().len(), 4);
        let prim = |m: usize| &doc["meshes"][m]["primitives"][0];
        assert_eq!(prim(0)["attributes"]["POSITION"], prim(2)["attributes"]["POSITION"]);
        assert_ne!(prim(0)["attributes"]["POSITION"], prim(1)["attributes"]["POSITION"]);
        assert_eq!(doc["accessors"][0]["min"], json!([-0.1f32, -0.2f32, -0.3f32]));
        assert_eq!(doc["nodes"][0]["children"], json!([1, 2, 3]));
        for (k, node) in nodes.iter().enumerate() {
            let n = &doc["nodes"][k + 1];
            assert_eq!(n["name"], node.name.as_str());
            let t: Vec<f64> =
                n["translation"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
            assert_eq!(t, node.pose.translation.vector.as_slice());
            let material = &doc["materials"][prim(k)["material"].as_u64().unwrap() as usize];
            let colour = &material["pbrMetallicRoughness"]["baseColorFactor"];
            assert_eq!(colour[0].as_f64(), Some(node.colour[0]));
        }
        // The vertex bytes are the canonical mesh.
        let x0 = f32::from_le_bytes(bin[0..4].try_into().unwrap());
        assert_eq!(x0, cube.vertices[0].x as f32);
    }
}
