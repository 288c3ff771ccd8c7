//! Writing output files atomically, and the coloured `structure.ply`.

use std::path::Path;

use anyhow::Context;
use cairn_planner::{PlyCoordinates, TriMesh, encode_ply_binary};

/// Writes `bytes` to `path` atomically ([`cairn_planner::write_atomic`]): a failed or killed
/// run never leaves a truncated file. The error names the file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    cairn_planner::write_atomic(path, bytes).with_context(|| format!("writing {}", path.display()))
}

/// The colour of stone `order` out of `count`: blue first, red last, like the paper's figures and
/// the same ramp as the MCAP recording.
pub fn order_color(order: usize, count: usize) -> [u8; 3] {
    let c = crate::run_log::style::placement_colour(order, count);
    let to_u8 = |v: f64| (v.clamp(0.0, 1.0) * 255.0).round() as u8;
    [to_u8(c.r), to_u8(c.g), to_u8(c.b)]
}

/// [`order_color`] as linear RGB in \[0, 1\] (for `structure.glb` and `structure.png`).
pub fn order_rgb(order: usize, count: usize) -> [f64; 3] {
    let c = crate::run_log::style::placement_colour(order, count);
    [c.r, c.g, c.b]
}

/// The colour of a stone's final speed (m/s): the recording's speed-bin colour, blue at rest to
/// red from 1 m/s, as linear RGB in \[0, 1\].
pub fn speed_rgb(speed: f64) -> [f64; 3] {
    let c = crate::run_log::style::speed_colour(crate::run_log::style::speed_bin(speed));
    [c.r, c.g, c.b]
}

/// Encodes world-space meshes, one colour each, as a binary little-endian PLY with `float`
/// coordinates and per-vertex colours (readable by MeshLab and Blender), with
/// [`cairn_planner::encode_ply_binary`].
///
/// # Errors
/// When the meshes hold more than `i32::MAX` vertices together (a PLY `int` index) or a
/// coordinate is not finite as an `f32`.
pub fn colored_ply(meshes: &[(TriMesh, [u8; 3])]) -> anyhow::Result<Vec<u8>> {
    let (meshes, colours): (Vec<&TriMesh>, Vec<[u8; 3]>) =
        meshes.iter().map(|(mesh, colour)| (mesh, *colour)).unzip();
    encode_ply_binary(&meshes, Some(&colours), PlyCoordinates::F32).context("encoding the PLY")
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
