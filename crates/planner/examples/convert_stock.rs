//! Converts a folder of stone meshes to cairn's compact binary PLY, unchanged in geometry.
//!
//! ```text
//! cargo run -p cairn-planner --example convert_stock -- SRC DST
//! ```
//!
//! Every `.ply` and `.obj` file directly in `SRC` (extension case-insensitive) is read with
//! [`read_mesh`] and written to `DST/<stem>.ply` with [`write_ply_binary_f32`]: the same vertices
//! in the same order (each coordinate rounded to the nearest `f32`, in the file's own units, not
//! moved to a canonical frame) and the same triangles (polygons fanned as [`read_mesh`] does). A
//! `LICENSE` file in `SRC` is copied verbatim. The program checks that each mesh is closed, prints
//! the largest change a coordinate underwent and the total volume in file units³, and fails
//! without writing anything when a mesh is invalid or two files share a stem.
//!
//! This made `assets/stones/limestone-132` from the original OBJ scans (see its SOURCE.md).

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use cairn_planner::{ClosedMesh, TriMesh, read_mesh, write_ply_binary_f32};

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(message) => {
            let _ = writeln!(std::io::stderr(), "error: {message}");
            ExitCode::FAILURE
        }
    }
}

fn run() -> Result<(), String> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [src, dst] = args.as_slice() else {
        return Err("usage: convert_stock SRC DST (folders)".to_string());
    };
    let (src, dst) = (Path::new(src), Path::new(dst));
    let meshes = read_all(src)?;
    if meshes.is_empty() {
        return Err(format!("{}: no .ply or .obj file", src.display()));
    }
    std::fs::create_dir_all(dst).map_err(|e| format!("creating {}: {e}", dst.display()))?;
    let mut max_change = 0.0f64;
    let mut volume = 0.0;
    for (stem, (path, mesh, stone_volume)) in &meshes {
        let out = dst.join(format!("{stem}.ply"));
        if out == *path {
            return Err(format!("{}: would overwrite its own source", out.display()));
        }
        write_ply_binary_f32(&out, mesh).map_err(|e| format!("writing {}: {e}", out.display()))?;
        for p in &mesh.vertices {
            for c in [p.x, p.y, p.z] {
                max_change = max_change.max((f64::from(c as f32) - c).abs());
            }
        }
        volume += stone_volume;
    }
    let license = src.join("LICENSE");
    if license.is_file() {
        std::fs::copy(&license, dst.join("LICENSE"))
            .map_err(|e| format!("copying {}: {e}", license.display()))?;
    }
    let mut stdout = std::io::stdout().lock();
    writeln!(
        stdout,
        "wrote {} stones to {}: largest coordinate change {max_change:.3e}, total volume \
         {volume:.1} (file units³)",
        meshes.len(),
        dst.display()
    )
    .map_err(|e| e.to_string())
}

/// Reads and validates every mesh file directly in `src`, keyed (and so sorted) by file stem.
fn read_all(src: &Path) -> Result<BTreeMap<String, (PathBuf, TriMesh, f64)>, String> {
    let entries = std::fs::read_dir(src).map_err(|e| format!("{}: {e}", src.display()))?;
    let mut meshes = BTreeMap::new();
    for entry in entries {
        let path = entry.map_err(|e| format!("{}: {e}", src.display()))?.path();
        let is_mesh = path.extension().is_some_and(|e| {
            let e = e.to_string_lossy().to_ascii_lowercase();
            e == "ply" || e == "obj"
        });
        if !path.is_file() || !is_mesh {
            continue;
        }
        let mesh = read_mesh(&path).map_err(|e| e.to_string())?;
        let volume =
            ClosedMesh::new(mesh.clone()).map_err(|e| format!("{}: {e}", path.display()))?.volume();
        let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        if let Some((first, ..)) = meshes.insert(stem.clone(), (path.clone(), mesh, volume)) {
            return Err(format!(
                "{} and {} share the stem {stem:?}",
                first.display(),
                path.display()
            ));
        }
    }
    Ok(meshes)
}
