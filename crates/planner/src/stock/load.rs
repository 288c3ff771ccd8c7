//! Loading a stock of stones from a folder or glob of mesh files.

use std::path::{Path, PathBuf};

use rayon::prelude::*;

use super::error::{LoadProblem, StockError, StoneLoadError};
use super::io::read_mesh;
use crate::mesh::{Aabb, MeshError, TriMesh};
use crate::stone::{Stone, StoneError, StoneId};

/// Where a stock's meshes are and what unit they are in.
#[derive(Clone, Debug, PartialEq)]
pub struct StockSource {
    /// A folder (every `.ply` and `.obj` file directly in it, extension case-insensitive), a glob
    /// pattern such as `stones/*.ply` (every file it matches), or the path of a single file.
    pub pattern: String,
    /// Multiplies the files' coordinates to give metres (0.01 for centimetres).
    pub scale: f64,
}

/// The result of [`load_stock`]: the stones that loaded and the files that did not.
#[derive(Debug)]
pub struct LoadedStock {
    /// Loaded stones, in file path order; `stones[k].id == StoneId(k)`.
    pub stones: Vec<Stone>,
    /// Files that could not be made into stones, in file path order.
    pub rejected: Vec<StoneLoadError>,
    /// Stones that loaded only after a repair (welded seams), in file path order.
    pub repaired: Vec<StoneRepair>,
}

/// A stone file whose mesh was repaired to load: its coincident vertices were welded (see
/// [`TriMesh::welded`](crate::TriMesh::welded)). `Display` is one line naming the file, e.g.
/// `stones/s_012.ply: welded 204 seam vertices (the mesh was split along seams; closed once they
/// are merged)`.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error(
    "{}: welded {welded} seam vertices (the mesh was split along seams; closed once they are \
     merged)",
    .path.display()
)]
pub struct StoneRepair {
    /// The file.
    pub path: PathBuf,
    /// How many vertices were merged into others.
    pub welded: usize,
}

/// Vertices closer than this fraction of a mesh's bounding-box diagonal are one vertex when a
/// split mesh is welded (0.3 µm on a 0.3 m stone: below any scanner's resolution, above the
/// rounding of `f32` coordinates).
pub const WELD_TOLERANCE: f64 = 1e-6;

impl LoadedStock {
    /// The stones, or an error if any file was rejected (the CLI's `--strict`).
    ///
    /// # Errors
    /// [`StockError::Rejected`] naming the first rejected file.
    pub fn into_strict(self) -> Result<Vec<Stone>, StockError> {
        let total = self.stones.len() + self.rejected.len();
        let count = self.rejected.len();
        match self.rejected.into_iter().next() {
            None => Ok(self.stones),
            Some(first) => Err(StockError::Rejected { count, total, first: Box::new(first) }),
        }
    }

    /// The summed volume of the loaded stones, cubic metres.
    #[must_use]
    pub fn total_volume(&self) -> f64 {
        self.stones.iter().map(Stone::volume).sum()
    }
}

/// Loads every mesh file of `source` as a [`Stone`] (scaled to metres, validated, in its
/// canonical frame; see [`Stone::from_mesh`]).
///
/// Files are sorted by path and loaded in parallel; the result does not depend on the thread
/// count. Loaded stones get ids `0, 1, …` in path order, skipping nothing: a rejected file takes
/// no id. A file that fails does not fail the stock: it is listed in
/// [`LoadedStock::rejected`]; use [`LoadedStock::into_strict`] to refuse any failure. The stem of
/// the file name becomes the stone's name.
///
/// # Errors
/// [`StockError::InvalidScale`], [`StockError::NotFound`], [`StockError::Io`] (folder not
/// listable), [`StockError::BadPattern`], [`StockError::NoMatch`] (no mesh file), and
/// [`StockError::Rejected`] when not a single file loads.
pub fn load_stock(source: &StockSource) -> Result<LoadedStock, StockError> {
    if !(source.scale.is_finite() && source.scale > 0.0) {
        return Err(StockError::InvalidScale { scale: source.scale });
    }
    let files = stock_files(&source.pattern)?;
    let results: Vec<Result<(Stone, usize), StoneLoadError>> =
        files.par_iter().map(|path| load_one(path, source.scale)).collect();
    let total = results.len();
    let mut stones = Vec::with_capacity(total);
    let mut rejected = Vec::new();
    let mut repaired = Vec::new();
    for r in results {
        match r {
            Ok((mut stone, welded)) => {
                if welded > 0 {
                    repaired.push(StoneRepair { path: stone.source.clone(), welded });
                }
                stone.id = StoneId(stones.len() as u32);
                stones.push(stone);
            }
            Err(e) => rejected.push(e),
        }
    }
    if stones.is_empty() {
        let count = rejected.len();
        let mut rejected = rejected.into_iter();
        if let Some(first) = rejected.next() {
            return Err(StockError::Rejected { count, total, first: Box::new(first) });
        }
        return Ok(LoadedStock { stones, rejected: Vec::new(), repaired });
    }
    Ok(LoadedStock { stones, rejected, repaired })
}

fn load_one(path: &Path, scale: f64) -> Result<(Stone, usize), StoneLoadError> {
    let name = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    load_stone(StoneId(0), name, path, scale)
}

/// Loads one stone file as [`load_stock`] loads each of its files (so a blueprint's stones are
/// rebuilt exactly as they were planned), returning the stone and how many vertices were welded
/// to load it: a mesh that is not closed is welded ([`WELD_TOLERANCE`] of its bounding-box
/// diagonal) and tried again; when that does not close it, the first error stands.
///
/// # Errors
/// [`StoneLoadError`] naming the file: unreadable, malformed, or not a valid stone.
pub fn load_stone(
    id: StoneId,
    name: String,
    path: &Path,
    scale: f64,
) -> Result<(Stone, usize), StoneLoadError> {
    let mesh = read_mesh(path)?;
    let fail = |e| StoneLoadError { path: path.to_path_buf(), problem: LoadProblem::Stone(e) };
    let welded = |mesh: &TriMesh| {
        let diagonal = Aabb::of_points(&mesh.vertices).map_or(0.0, |b| b.extents().norm());
        mesh.welded(WELD_TOLERANCE * diagonal)
    };
    match Stone::from_mesh(id, name.clone(), path.to_path_buf(), scale, mesh.clone()) {
        Err(first @ StoneError::Mesh(MeshError::NotClosed { .. })) => match welded(&mesh) {
            (repaired, count) if count > 0 => {
                Stone::from_mesh(id, name, path.to_path_buf(), scale, repaired)
                    .map(|stone| (stone, count))
                    .map_err(|_| fail(first))
            }
            _ => Err(fail(first)),
        },
        result => result.map(|stone| (stone, 0)).map_err(fail),
    }
}

fn is_mesh_file(path: &Path) -> bool {
    path.extension().is_some_and(|e| {
        let e = e.to_string_lossy().to_ascii_lowercase();
        e == "ply" || e == "obj"
    })
}

/// The files a stock pattern names, sorted by path.
fn stock_files(pattern: &str) -> Result<Vec<PathBuf>, StockError> {
    let path = Path::new(pattern);
    let mut files = if path.is_dir() {
        let entries = std::fs::read_dir(path)
            .map_err(|source| StockError::Io { path: path.to_path_buf(), source })?;
        let mut files = Vec::new();
        for entry in entries {
            let entry =
                entry.map_err(|source| StockError::Io { path: path.to_path_buf(), source })?;
            let p = entry.path();
            if p.is_file() && is_mesh_file(&p) {
                files.push(p);
            }
        }
        files
    } else if pattern.contains(['*', '?', '[']) {
        let paths = glob::glob(pattern).map_err(|e| StockError::BadPattern {
            pattern: pattern.to_string(),
            message: e.to_string(),
        })?;
        let mut files = Vec::new();
        for entry in paths {
            let p = entry
                .map_err(|e| StockError::Io { path: e.path().to_path_buf(), source: e.into() })?;
            if p.is_file() {
                files.push(p);
            }
        }
        files
    } else if path.is_file() {
        vec![path.to_path_buf()]
    } else {
        return Err(StockError::NotFound { path: path.to_path_buf() });
    };
    if files.is_empty() {
        return Err(StockError::NoMatch { pattern: pattern.to_string() });
    }
    files.sort();
    Ok(files)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::ClosedMesh;
    use crate::mesh::fixtures::box_mesh;
    use crate::stock::io::write_ply_binary;
    use nalgebra::Vector3;

    fn limestone_dir() -> PathBuf {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/stones/limestone-132");
        assert!(
            dir.is_dir(),
            "the limestone-132 stock is missing: expected it at {} (see its SOURCE.md there, and \
             docs/method.md, 'Stone stocks')",
            dir.display()
        );
        dir
    }

    #[test]
    fn loads_all_limestones() {
        let dir = limestone_dir();
        let stock =
            load_stock(&StockSource { pattern: dir.to_string_lossy().into_owned(), scale: 0.01 })
                .unwrap();
        // Every file loads, so every mesh is closed (watertight), manifold and non-degenerate.
        assert!(stock.rejected.is_empty(), "{:?}", stock.rejected);
        assert_eq!(stock.stones.len(), 132);
        // SOURCE.md: all 132 together 0.0917 m³.
        let volume = stock.total_volume();
        assert!((volume - 0.0917).abs() < 0.0005, "total volume {volume}");
        let mut largest = Vec::new();
        for (k, s) in stock.stones.iter().enumerate() {
            assert_eq!(s.id, StoneId(k as u32));
            // The files as shipped: stone_000 … stone_131, 1000 triangles each.
            assert_eq!(s.name, format!("stone_{k:03}"));
            assert_eq!(s.mesh.triangles().len(), 1000, "{}", s.name);
            let d = s.dimensions();
            assert!(d.x >= d.y && d.y >= d.z, "{}: {d}", s.name);
            assert!(s.mass.center_of_mass.coords.norm() < 1e-9);
            largest.push(d.x);
            if k > 0 {
                assert!(stock.stones[k - 1].source < s.source);
            }
        }
        largest.sort_by(f64::total_cmp);
        // SOURCE.md: largest dimension 9.8 to 34.7 cm, median 17.3 cm (measured along principal
        // axes here, so allow a little slack).
        assert!(largest[0] > 0.09 && largest[131] < 0.36, "{largest:?}");
        let median = 0.5 * (largest[65] + largest[66]);
        assert!((median - 0.173).abs() < 0.01, "median {median}");
        // The glob form finds the same files.
        let glob =
            load_stock(&StockSource { pattern: format!("{}/*.ply", dir.display()), scale: 0.01 })
                .unwrap();
        assert_eq!(glob.stones.len(), 132);
        assert_eq!(glob.stones[7].source, stock.stones[7].source);
        assert_eq!(glob.stones[7].mesh, stock.stones[7].mesh);
    }

    #[test]
    fn partial_failure_is_reported() {
        let dir = tempfile::tempdir().unwrap();
        write_ply_binary(&dir.path().join("b.ply"), &box_mesh([0.0; 3], [1.0, 2.0, 3.0])).unwrap();
        let mut open = box_mesh([0.0; 3], [1.0; 3]);
        open.triangles.pop();
        write_ply_binary(&dir.path().join("a.ply"), &open).unwrap();
        std::fs::write(dir.path().join("c.obj"), "v 0 0 0\nf 1 2\n").unwrap();
        std::fs::write(dir.path().join("notes.txt"), "ignored").unwrap();
        let source = StockSource { pattern: dir.path().to_string_lossy().into_owned(), scale: 0.5 };
        let stock = load_stock(&source).unwrap();
        assert_eq!(stock.stones.len(), 1);
        assert_eq!(stock.stones[0].id, StoneId(0));
        assert_eq!(stock.stones[0].name, "b");
        assert!((stock.stones[0].volume() - 0.75).abs() < 1e-12);
        let messages: Vec<String> = stock.rejected.iter().map(ToString::to_string).collect();
        assert_eq!(messages.len(), 2);
        assert_eq!(
            messages[0],
            format!("{}: not closed (3 open edges)", dir.path().join("a.ply").display())
        );
        assert!(messages[1].ends_with("c.obj: malformed OBJ, line 2: face has only 2 corners"));
        let err = stock.into_strict().unwrap_err();
        assert!(err.to_string().starts_with("2 of 3 stone files failed"), "{err}");
    }

    /// A 0.3 × 0.2 × 0.1 box exported with split seams: each of its six faces has its own four
    /// vertices (24 in all, where 8 are shared), so no edge is shared and every one is "open".
    /// One face's copies are off by 1e-8 m (within the weld tolerance, 1e-6 of the 0.37 m
    /// diagonal), the others exact.
    fn split_box() -> TriMesh {
        let cube = box_mesh([0.0; 3], [0.3, 0.2, 0.1]);
        let mut vertices = Vec::new();
        let mut triangles = Vec::new();
        // The box's triangles come in pairs, one pair per face.
        for (face, pair) in cube.triangles.chunks(2).enumerate() {
            let mut corners: Vec<u32> = pair.iter().flatten().copied().collect();
            corners.sort_unstable();
            corners.dedup();
            let base = vertices.len() as u32;
            for &c in &corners {
                let nudge = if face == 3 { 1e-8 } else { 0.0 };
                vertices.push(cube.vertices[c as usize] + Vector3::repeat(nudge));
            }
            for t in pair {
                let local = t.map(|c| base + corners.iter().position(|&k| k == c).unwrap() as u32);
                triangles.push(local);
            }
        }
        TriMesh { vertices, triangles }
    }

    #[test]
    fn a_box_split_along_its_seams_is_welded_and_loads() {
        let split = split_box();
        assert_eq!(split.vertices.len(), 24);
        // As it is, the mesh is open along every edge: 6 faces × 5 edges (4 sides, 1 diagonal
        // shared inside the face) leave the 24 sides open.
        assert_eq!(
            ClosedMesh::new(split.clone()).unwrap_err(),
            MeshError::NotClosed { open_edges: 24 }
        );
        // Identical positions alone merge 12 of the 16 copies; the nudged face needs the tolerance.
        assert_eq!(split.welded(0.0).1, 12);
        assert_eq!(split.welded(1e-6 * 0.374).1, 16);
        let dir = tempfile::tempdir().unwrap();
        write_ply_binary(&dir.path().join("split.ply"), &split).unwrap();
        write_ply_binary(&dir.path().join("whole.ply"), &box_mesh([0.0; 3], [0.3, 0.2, 0.1]))
            .unwrap();
        let source = StockSource { pattern: dir.path().to_string_lossy().into_owned(), scale: 1.0 };
        let stock = load_stock(&source).unwrap();
        assert!(stock.rejected.is_empty(), "{:?}", stock.rejected);
        assert_eq!(stock.stones.len(), 2);
        // 24 vertices welded into the box's 8.
        assert_eq!(
            stock.repaired,
            vec![StoneRepair { path: dir.path().join("split.ply"), welded: 16 }]
        );
        assert_eq!(
            stock.repaired[0].to_string(),
            format!(
                "{}: welded 16 seam vertices (the mesh was split along seams; closed once they \
                 are merged)",
                dir.path().join("split.ply").display()
            )
        );
        let (split, whole) = (&stock.stones[0], &stock.stones[1]);
        assert_eq!(split.mesh.vertices().len(), 8);
        assert!((split.volume() - 0.006).abs() < 1e-9, "{}", split.volume());
        assert!((split.dimensions() - whole.dimensions()).norm() < 1e-7);
        // A mesh that is really open is not welded shut.
        let mut open = box_mesh([0.0; 3], [1.0; 3]);
        open.triangles.pop();
        assert_eq!(open.welded(1e-6).1, 0);
    }

    #[test]
    fn generated_stones_load_unchanged() {
        let params =
            crate::stock::GeneratorParams { count: 3, ..crate::stock::GeneratorParams::default() };
        let meshes = crate::stock::generate_stones(&params).unwrap();
        let dir = tempfile::tempdir().unwrap();
        for (k, m) in meshes.iter().enumerate() {
            write_ply_binary(&dir.path().join(format!("stone_{k:03}.ply")), m).unwrap();
        }
        let stones = load_stock(&StockSource {
            pattern: format!("{}/stone_*.ply", dir.path().display()),
            scale: 1.0,
        })
        .unwrap()
        .into_strict()
        .unwrap();
        assert_eq!(stones.len(), 3);
        for (s, m) in stones.iter().zip(&meshes) {
            // Generated stones are already canonical: loading leaves them in place.
            for (p, q) in s.mesh.vertices().iter().zip(&m.vertices) {
                assert!((p - q).norm() < 1e-12, "{}: {p} vs {q}", s.name);
            }
        }
        assert_eq!(stones[2].name, "stone_002");
    }

    #[test]
    fn committed_stock_matches_the_generator() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/stones/generated");
        let stones =
            load_stock(&StockSource { pattern: dir.to_string_lossy().into_owned(), scale: 1.0 })
                .unwrap()
                .into_strict()
                .unwrap();
        let params = crate::stock::GeneratorParams::default();
        assert_eq!(stones.len(), params.count);
        // Regenerating gives the committed files (README.md there gives the command).
        let first =
            crate::stock::generate_stones(&crate::stock::GeneratorParams { count: 2, ..params })
                .unwrap();
        for (s, m) in stones.iter().zip(&first) {
            assert_eq!(s.mesh.triangles(), &m.triangles[..]);
            for (p, q) in s.mesh.vertices().iter().zip(&m.vertices) {
                assert!((p - q).norm() < 1e-9, "{}: {p} vs {q}", s.name);
            }
        }
    }

    #[test]
    fn stock_errors() {
        let dir = tempfile::tempdir().unwrap();
        let src = |pattern: String, scale| StockSource { pattern, scale };
        let d = dir.path().to_string_lossy().into_owned();
        assert!(matches!(load_stock(&src(d.clone(), 1.0)), Err(StockError::NoMatch { .. })));
        assert!(matches!(load_stock(&src(d.clone(), 0.0)), Err(StockError::InvalidScale { .. })));
        assert!(matches!(
            load_stock(&src(format!("{d}/missing"), 1.0)),
            Err(StockError::NotFound { .. })
        ));
        assert!(matches!(
            load_stock(&src(format!("{d}/*.ply"), 1.0)),
            Err(StockError::NoMatch { .. })
        ));
        assert!(matches!(
            load_stock(&src(format!("{d}/[*.ply"), 1.0)),
            Err(StockError::BadPattern { .. })
        ));
        std::fs::write(dir.path().join("x.obj"), "garbage\n").unwrap();
        let err = load_stock(&src(d, 1.0)).unwrap_err();
        assert!(matches!(err, StockError::Rejected { count: 1, total: 1, .. }), "{err}");
        assert!(err.to_string().contains("x.obj: mesh has no faces"), "{err}");
    }
}
