//! Writing output files atomically, and the coloured `structure.ply`.

use std::io::Write;
use std::path::Path;

use anyhow::Context;
use cairn_planner::TriMesh;

/// Writes `bytes` to `path` atomically: into a temporary file in the same folder, flushed and
/// synced, then renamed over `path`. A failed or killed run never leaves a truncated file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let tmp = dir.join(format!(".{name}.{}.tmp", std::process::id()));
    let result = (|| -> std::io::Result<()> {
        let mut file = std::fs::File::create(&tmp)?;
        file.write_all(bytes)?;
        file.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result.with_context(|| format!("writing {}", path.display()))
}

/// The colour of stone `order` out of `count`: blue first, red last, like the paper's figures and
/// the same ramp as the MCAP recording.
pub fn order_color(order: usize, count: usize) -> [u8; 3] {
    let c = crate::run_log::style::placement_colour(order, count);
    let to_u8 = |v: f64| (v.clamp(0.0, 1.0) * 255.0).round() as u8;
    [to_u8(c.r), to_u8(c.g), to_u8(c.b)]
}

/// Encodes world-space meshes, one colour each, as a binary little-endian PLY with per-vertex
/// colours (readable by MeshLab and Blender).
pub fn colored_ply(meshes: &[(TriMesh, [u8; 3])]) -> Vec<u8> {
    let n_vertices: usize = meshes.iter().map(|(m, _)| m.vertices.len()).sum();
    let n_faces: usize = meshes.iter().map(|(m, _)| m.triangles.len()).sum();
    let mut out = Vec::with_capacity(64 + n_vertices * 15 + n_faces * 13);
    let header = format!(
        "ply\nformat binary_little_endian 1.0\ncomment written by cairn {}\n\
         element vertex {n_vertices}\nproperty float x\nproperty float y\nproperty float z\n\
         property uchar red\nproperty uchar green\nproperty uchar blue\n\
         element face {n_faces}\nproperty list uchar int vertex_indices\nend_header\n",
        env!("CARGO_PKG_VERSION")
    );
    out.extend_from_slice(header.as_bytes());
    for (mesh, color) in meshes {
        for v in &mesh.vertices {
            for c in [v.x, v.y, v.z] {
                out.extend_from_slice(&(c as f32).to_le_bytes());
            }
            out.extend_from_slice(color);
        }
    }
    let mut offset = 0i32;
    for (mesh, _) in meshes {
        for tri in &mesh.triangles {
            out.push(3);
            for &idx in tri {
                out.extend_from_slice(&(idx as i32 + offset).to_le_bytes());
            }
        }
        offset += mesh.vertices.len() as i32;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ramp_runs_from_blue_to_red() {
        let [r0, _, b0] = order_color(0, 10);
        let [r9, _, b9] = order_color(9, 10);
        assert!(b0 > 200 && r0 < 50, "first is blue");
        assert!(r9 > 200 && b9 < 50, "last is red");
        let [r5, _, b5] = order_color(5, 11);
        assert!(r0 < r5 && r5 < r9 && b0 > b5 && b5 > b9, "monotone in between");
    }

    #[test]
    fn atomic_write_replaces_whole_file() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("a.json");
        write_atomic(&path, b"first version, long").expect("write");
        write_atomic(&path, b"second").expect("write");
        assert_eq!(std::fs::read(&path).expect("read"), b"second");
        let leftovers = std::fs::read_dir(dir.path()).expect("list").count();
        assert_eq!(leftovers, 1);
    }
}
