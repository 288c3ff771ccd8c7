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

/// The colour of stone `order` out of `count`: blue first, red last, like the paper's figures.
pub fn order_color(order: usize, count: usize) -> [u8; 3] {
    let t = if count > 1 { order as f64 / (count - 1) as f64 } else { 0.0 };
    // Blue → cyan → green → yellow → red, the classic jet ramp.
    let ramp = |x: f64| (1.5 - (4.0 * t - x).abs()).clamp(0.0, 1.0);
    let to_u8 = |v: f64| (v * 255.0).round() as u8;
    [to_u8(ramp(3.0)), to_u8(ramp(2.0)), to_u8(ramp(1.0))]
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
        assert_eq!(order_color(0, 10), [0, 0, 255]);
        assert_eq!(order_color(9, 10), [255, 0, 0]);
        let mid = order_color(5, 11);
        assert!(mid[1] > 200, "{mid:?}");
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
