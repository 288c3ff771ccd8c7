//! Reading and writing mesh files (PLY and Wavefront OBJ).

use std::fs;
use std::io::{self, Write};
use std::path::Path;

use nalgebra::Point3;
use ply_rs::parser::Parser;
use ply_rs::ply::{Property, PropertyAccess};

use super::error::{LoadProblem, StoneLoadError};
use crate::mesh::TriMesh;

/// Reads a triangle mesh from a `.ply` or `.obj` file (extension case-insensitive), in file units.
///
/// * **PLY**: ASCII, binary little endian or binary big endian. Vertices need `x`, `y`, `z`
///   properties of any numeric type; faces are the `vertex_indices` (or `vertex_index`) list of
///   any integer type. Other elements and properties are ignored.
/// * **OBJ**: `v x y z` and `f` lines; face corners may be `v`, `v/vt`, `v//vn` or `v/vt/vn`,
///   and negative indices count back from the last vertex. Every other line kind is ignored.
///
/// Polygons with more than three corners are split into a triangle fan around their first
/// corner. A file without faces gives a mesh without triangles (which
/// [`ClosedMesh::new`](crate::ClosedMesh::new) rejects); the mesh is not validated here.
///
/// # Errors
/// A [`StoneLoadError`] naming `path`: unreadable file, unsupported extension, or malformed
/// content (OBJ errors give the line number).
pub fn read_mesh(path: &Path) -> Result<TriMesh, StoneLoadError> {
    let fail = |problem| StoneLoadError { path: path.to_path_buf(), problem };
    let extension =
        path.extension().map(|e| e.to_string_lossy().to_ascii_lowercase()).unwrap_or_default();
    let parse = match extension.as_str() {
        "ply" => parse_ply,
        "obj" => parse_obj,
        _ => return Err(fail(LoadProblem::UnsupportedFormat { extension })),
    };
    let bytes = fs::read(path).map_err(|e| fail(LoadProblem::Io(e)))?;
    parse(&bytes).map_err(fail)
}

/// One PLY element as cairn reads it: either a vertex or a face (other properties are dropped).
#[derive(Default)]
struct PlyElement {
    xyz: [Option<f64>; 3],
    indices: Option<Result<Vec<i64>, String>>,
}

impl PropertyAccess for PlyElement {
    fn new() -> Self {
        PlyElement::default()
    }

    fn set_property(&mut self, name: String, property: Property) {
        let slot = match name.as_str() {
            "x" => 0,
            "y" => 1,
            "z" => 2,
            "vertex_indices" | "vertex_index" => {
                self.indices = Some(int_list(property));
                return;
            }
            _ => return,
        };
        self.xyz[slot] = scalar(&property);
    }
}

fn scalar(p: &Property) -> Option<f64> {
    Some(match *p {
        Property::Char(v) => f64::from(v),
        Property::UChar(v) => f64::from(v),
        Property::Short(v) => f64::from(v),
        Property::UShort(v) => f64::from(v),
        Property::Int(v) => f64::from(v),
        Property::UInt(v) => f64::from(v),
        Property::Float(v) => f64::from(v),
        Property::Double(v) => v,
        _ => return None,
    })
}

fn int_list(p: Property) -> Result<Vec<i64>, String> {
    Ok(match p {
        Property::ListChar(v) => v.into_iter().map(i64::from).collect(),
        Property::ListUChar(v) => v.into_iter().map(i64::from).collect(),
        Property::ListShort(v) => v.into_iter().map(i64::from).collect(),
        Property::ListUShort(v) => v.into_iter().map(i64::from).collect(),
        Property::ListInt(v) => v.into_iter().map(i64::from).collect(),
        Property::ListUInt(v) => v.into_iter().map(i64::from).collect(),
        Property::ListFloat(_) | Property::ListDouble(_) => {
            return Err("face indices are floating-point".to_string());
        }
        _ => return Err("face indices are not a list".to_string()),
    })
}

fn parse_ply(bytes: &[u8]) -> Result<TriMesh, LoadProblem> {
    let bad = |m: String| LoadProblem::Ply(m);
    check_ply_header(bytes).map_err(bad)?;
    let mut reader = bytes;
    let ply = Parser::<PlyElement>::new()
        .read_ply(&mut reader)
        .map_err(|e| bad(one_line(&e.to_string())))?;
    let vertex_elems =
        ply.payload.get("vertex").ok_or_else(|| bad("no `vertex` element".to_string()))?;
    let mut vertices = Vec::with_capacity(vertex_elems.len());
    for (i, v) in vertex_elems.iter().enumerate() {
        match v.xyz {
            [Some(x), Some(y), Some(z)] => vertices.push(Point3::new(x, y, z)),
            _ => return Err(bad(format!("vertex {i} lacks a numeric x, y or z"))),
        }
    }
    let mut triangles = Vec::new();
    if let Some(faces) = ply.payload.get("face") {
        triangles.reserve(faces.len());
        for (i, f) in faces.iter().enumerate() {
            let indices = match &f.indices {
                None => return Err(bad(format!("face {i} has no `vertex_indices` list"))),
                Some(Err(m)) => return Err(bad(format!("face {i}: {m}"))),
                Some(Ok(list)) => list,
            };
            let mut corners = Vec::with_capacity(indices.len());
            for &k in indices {
                let k = u32::try_from(k)
                    .map_err(|_| bad(format!("face {i} has an invalid vertex index {k}")))?;
                corners.push(k);
            }
            fan(&corners, &mut triangles)
                .map_err(|n| bad(format!("face {i} has only {n} corners")))?;
        }
    }
    Ok(TriMesh { vertices, triangles })
}

/// Checks what `ply_rs` would otherwise panic or over-allocate on: every number in the header
/// must fit in 64 bits (its grammar unwraps the parse), and an element may not declare more
/// entries than the file has bytes (each entry takes at least one byte, ASCII or binary).
fn check_ply_header(bytes: &[u8]) -> Result<(), String> {
    let end = bytes.windows(10).position(|w| w == b"end_header").unwrap_or(bytes.len());
    let header = String::from_utf8_lossy(&bytes[..end]);
    for line in header.lines() {
        let words: Vec<&str> = line.split_ascii_whitespace().collect();
        if matches!(words.first(), Some(&("comment" | "obj_info"))) {
            continue;
        }
        for run in line.split(|c: char| !c.is_ascii_digit()).filter(|r| !r.is_empty()) {
            if run.parse::<u64>().is_err() {
                return Err(format!("header number {run} is too large, in {:?}", line.trim()));
            }
        }
        if let ["element", name, count] = words[..]
            && let Ok(count) = count.parse::<u64>()
            && count > bytes.len() as u64
        {
            return Err(format!(
                "element `{name}` declares {count} entries, more than the file's {} bytes",
                bytes.len()
            ));
        }
    }
    Ok(())
}

/// Splits a polygon into a triangle fan; `Err(n)` for fewer than three corners.
fn fan(corners: &[u32], triangles: &mut Vec<[u32; 3]>) -> Result<(), usize> {
    if corners.len() < 3 {
        return Err(corners.len());
    }
    for k in 1..corners.len() - 1 {
        triangles.push([corners[0], corners[k], corners[k + 1]]);
    }
    Ok(())
}

/// Folds a multi-line message (ply-rs writes some) onto one line.
fn one_line(s: &str) -> String {
    s.lines().map(str::trim).filter(|l| !l.is_empty()).collect::<Vec<_>>().join("; ")
}

fn parse_obj(bytes: &[u8]) -> Result<TriMesh, LoadProblem> {
    let mut vertices: Vec<Point3<f64>> = Vec::new();
    let mut triangles = Vec::new();
    // The largest positive index used and its line: forward references are allowed by the
    // format, so positive indices are checked once all vertices are known.
    let mut max_index: Option<(u32, usize)> = None;
    let mut corners = Vec::new();
    for (n, raw) in bytes.split(|&b| b == b'\n').enumerate() {
        let line_no = n + 1;
        let err = |message: String| LoadProblem::Obj { line: line_no, message };
        let text = std::str::from_utf8(raw).map_err(|_| err("not UTF-8 text".to_string()))?;
        let text = text.split('#').next().unwrap_or("");
        let mut tokens = text.split_whitespace();
        match tokens.next() {
            Some("v") => {
                let mut xyz = [0.0; 3];
                for (k, c) in xyz.iter_mut().enumerate() {
                    let tok = tokens
                        .next()
                        .ok_or_else(|| err(format!("vertex has {k} coordinates, expected 3")))?;
                    *c = tok
                        .parse::<f64>()
                        .map_err(|_| err(format!("invalid vertex coordinate {tok:?}")))?;
                }
                vertices.push(Point3::new(xyz[0], xyz[1], xyz[2]));
            }
            Some("f") => {
                corners.clear();
                for tok in tokens {
                    let first = tok.split('/').next().unwrap_or("");
                    let index: i64 =
                        first.parse().map_err(|_| err(format!("invalid face corner {tok:?}")))?;
                    let resolved = match index {
                        0 => return Err(err("face index 0 (OBJ indices start at 1)".to_string())),
                        i if i > 0 => i - 1,
                        i => vertices.len() as i64 + i,
                    };
                    let resolved = u32::try_from(resolved).map_err(|_| {
                        err(format!(
                            "face index {index} refers before the first vertex ({} so far)",
                            vertices.len()
                        ))
                    })?;
                    if max_index.is_none_or(|(m, _)| resolved > m) {
                        max_index = Some((resolved, line_no));
                    }
                    corners.push(resolved);
                }
                fan(&corners, &mut triangles)
                    .map_err(|k| err(format!("face has only {k} corners")))?;
            }
            _ => {}
        }
    }
    if let Some((index, line)) = max_index
        && index as usize >= vertices.len()
    {
        return Err(LoadProblem::Obj {
            line,
            message: format!(
                "face index {} is beyond the last vertex ({} vertices)",
                u64::from(index) + 1,
                vertices.len()
            ),
        });
    }
    Ok(TriMesh { vertices, triangles })
}

/// The type of the vertex coordinates of a binary PLY.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlyCoordinates {
    /// `float`, 4 bytes: enough for viewing (about 0.1 µm at a metre).
    F32,
    /// `double`, 8 bytes: exact, for stones read back by cairn.
    F64,
}

/// Encodes meshes as one binary little-endian PLY: the vertices of every mesh in turn, as
/// `coordinates` x, y, z, followed by `uchar` red, green, blue when `colours` gives one colour per
/// mesh; then every triangle as a `vertex_indices` list (`uchar` count, `int` indices, offset by
/// the vertices of the meshes before it).
///
/// The payload is encoded here rather than by ply-rs, whose 0.1.3 binary writer writes the element
/// count instead of the list length before each list; the result is read back with ply-rs in the
/// tests.
///
/// # Errors
/// `InvalidInput` when `colours` does not have one entry per mesh, a vertex index does not fit
/// a PLY `int`, or (with `float` coordinates) a coordinate is not finite as an `f32`.
pub fn encode_ply_binary(
    meshes: &[&TriMesh],
    colours: Option<&[[u8; 3]]>,
    coordinates: PlyCoordinates,
) -> io::Result<Vec<u8>> {
    let invalid = |message: String| io::Error::new(io::ErrorKind::InvalidInput, message);
    if let Some(colours) = colours
        && colours.len() != meshes.len()
    {
        return Err(invalid(format!("{} colours for {} meshes", colours.len(), meshes.len())));
    }
    let n_vertices: usize = meshes.iter().map(|m| m.vertices.len()).sum();
    let n_faces: usize = meshes.iter().map(|m| m.triangles.len()).sum();
    let scalar = match coordinates {
        PlyCoordinates::F32 => "float",
        PlyCoordinates::F64 => "double",
    };
    let colour_properties = if colours.is_some() {
        "property uchar red\nproperty uchar green\nproperty uchar blue\n"
    } else {
        ""
    };
    let header = format!(
        "ply\nformat binary_little_endian 1.0\ncomment written by cairn {}\n\
         element vertex {n_vertices}\nproperty {scalar} x\nproperty {scalar} y\n\
         property {scalar} z\n{colour_properties}\
         element face {n_faces}\nproperty list uchar int vertex_indices\nend_header\n",
        env!("CARGO_PKG_VERSION")
    );
    let vertex_bytes = match coordinates {
        PlyCoordinates::F32 => 12,
        PlyCoordinates::F64 => 24,
    } + if colours.is_some() { 3 } else { 0 };
    let mut bytes = Vec::with_capacity(header.len() + vertex_bytes * n_vertices + 13 * n_faces);
    bytes.extend_from_slice(header.as_bytes());
    for (index, mesh) in meshes.iter().enumerate() {
        for p in &mesh.vertices {
            for c in [p.x, p.y, p.z] {
                match coordinates {
                    PlyCoordinates::F32 => {
                        let f = c as f32;
                        if !f.is_finite() {
                            return Err(invalid(format!(
                                "coordinate {c} is not a finite PLY float"
                            )));
                        }
                        bytes.extend_from_slice(&f.to_le_bytes());
                    }
                    PlyCoordinates::F64 => bytes.extend_from_slice(&c.to_le_bytes()),
                }
            }
            if let Some(colours) = colours {
                bytes.extend_from_slice(&colours[index]);
            }
        }
    }
    let mut offset = 0usize;
    for mesh in meshes {
        for t in &mesh.triangles {
            bytes.push(3);
            for &i in t {
                let index = i32::try_from(offset + i as usize).map_err(|_| {
                    invalid(format!("vertex index {} does not fit a PLY int", offset + i as usize))
                })?;
                bytes.extend_from_slice(&index.to_le_bytes());
            }
        }
        offset += mesh.vertices.len();
    }
    Ok(bytes)
}

/// Writes `mesh` as a binary little-endian PLY file ([`encode_ply_binary`] with `double`
/// coordinates and no colours), atomically ([`write_atomic`]), so readers never see a
/// half-written file.
///
/// # Errors
/// Any I/O error; `InvalidInput` when a vertex index does not fit a PLY `int`.
pub fn write_ply_binary(path: &Path, mesh: &TriMesh) -> io::Result<()> {
    write_atomic(path, &encode_ply_binary(&[mesh], None, PlyCoordinates::F64)?)
}

/// Writes `mesh` like [`write_ply_binary`], but with `float` (32-bit) vertex coordinates: each
/// coordinate is rounded to the nearest `f32`, and the file is about a third smaller.
///
/// For meshes whose coordinates carry no more than about seven significant digits (scans,
/// exported OBJ files); the bundled limestone stock is written with it.
///
/// # Errors
/// Any I/O error; `InvalidInput` when a vertex index does not fit a PLY `int` or a coordinate is
/// not finite as an `f32` (NaN, infinite, or beyond ±3.4·10³⁸).
pub fn write_ply_binary_f32(path: &Path, mesh: &TriMesh) -> io::Result<()> {
    write_atomic(path, &encode_ply_binary(&[mesh], None, PlyCoordinates::F32)?)
}

/// Writes `bytes` to `path` atomically: into a temporary sibling of `path`, flushed and synced,
/// then renamed onto `path`. A failed or killed run never leaves a truncated file, and a failed
/// write removes its temporary file.
///
/// # Errors
/// Any I/O error; `InvalidInput` when `path` does not name a file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> io::Result<()> {
    let file_name = path.file_name().ok_or_else(|| {
        io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("{} is not a file path", path.display()),
        )
    })?;
    let tmp =
        path.with_file_name(format!(".{}.tmp-{}", file_name.to_string_lossy(), std::process::id()));
    let result = (|| {
        let mut f = fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        drop(f);
        fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    result
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::fixtures::{box_mesh, uv_sphere};

    const ASCII_CUBE: &str = "ply
format ascii 1.0
comment a unit cube with quads
element vertex 8
property float x
property float y
property float z
property uchar red
element face 6
property list uchar int vertex_indices
end_header
0 0 0 1
1 0 0 1
0 1 0 1
1 1 0 1
0 0 1 1
1 0 1 1
0 1 1 1
1 1 1 1
4 0 2 3 1
4 4 5 7 6
4 0 1 5 4
4 2 6 7 3
4 0 4 6 2
4 1 3 7 5
";

    fn tmp() -> tempfile::TempDir {
        tempfile::tempdir().unwrap()
    }

    #[test]
    fn reads_ascii_ply_with_quads() {
        let dir = tmp();
        let path = dir.path().join("cube.PLY");
        fs::write(&path, ASCII_CUBE).unwrap();
        let mesh = read_mesh(&path).unwrap();
        // The file's corners are in the order of TriMesh::cuboid's, its quads fanned from their
        // first corner.
        assert_eq!(mesh.vertices, box_mesh([0.0; 3], [1.0; 3]).vertices);
        let quads =
            [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]];
        let fanned: Vec<[u32; 3]> =
            quads.iter().flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]]).collect();
        assert_eq!(mesh.triangles, fanned);
        // Windows line endings.
        fs::write(&path, ASCII_CUBE.replace('\n', "\r\n")).unwrap();
        assert_eq!(read_mesh(&path).unwrap(), mesh);
    }

    #[test]
    fn binary_round_trip_is_exact() {
        let dir = tmp();
        let path = dir.path().join("s.ply");
        let mut mesh = uv_sphere(0.1, 7, 9);
        mesh.vertices[3].x += 1e-13;
        write_ply_binary(&path, &mesh).unwrap();
        assert_eq!(read_mesh(&path).unwrap(), mesh);
        // No temporary file is left behind.
        assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 1);
        // Overwriting works.
        write_ply_binary(&path, &box_mesh([0.0; 3], [1.0; 3])).unwrap();
        assert_eq!(read_mesh(&path).unwrap().vertices.len(), 8);
    }

    #[test]
    fn coloured_float_ply_reads_back_with_ply_rs() {
        let a = crate::mesh::fixtures::tetrahedron(0.5);
        let b = TriMesh::cuboid(Point3::new(1.0, 2.0, 3.0), Point3::new(1.25, 2.5, 3.75));
        let colours = [[10, 20, 30], [200, 100, 0]];
        let bytes = encode_ply_binary(&[&a, &b], Some(&colours), PlyCoordinates::F32).unwrap();
        // The geometry: both meshes, the second one's indices shifted by the first's vertices
        // (the coordinates are exact in f32).
        let mesh = parse_ply(&bytes).unwrap();
        assert_eq!(mesh.vertices, [a.vertices.clone(), b.vertices.clone()].concat());
        let shifted = b.triangles.iter().map(|t| t.map(|i| i + a.vertices.len() as u32));
        assert_eq!(mesh.triangles, a.triangles.iter().copied().chain(shifted).collect::<Vec<_>>());
        // The colours, one per vertex, as ply-rs reads them.
        let ply = Parser::<ply_rs::ply::DefaultElement>::new().read_ply(&mut &bytes[..]).unwrap();
        let vertices = &ply.payload["vertex"];
        assert_eq!(vertices.len(), 12);
        for (n, vertex) in vertices.iter().enumerate() {
            let colour = colours[usize::from(n >= a.vertices.len())];
            for (name, value) in ["red", "green", "blue"].iter().zip(colour) {
                assert!(matches!(vertex[*name], Property::UChar(v) if v == value), "{n} {name}");
            }
            assert!(matches!(vertex["x"], Property::Float(_)));
        }
        // A colour list that does not match the meshes is refused.
        let err = encode_ply_binary(&[&a, &b], Some(&colours[..1]), PlyCoordinates::F32);
        assert_eq!(err.unwrap_err().kind(), io::ErrorKind::InvalidInput);
    }

    #[test]
    fn float_writer_rounds_each_coordinate_to_f32() {
        let dir = tmp();
        let path = dir.path().join("s.ply");
        let mut mesh = uv_sphere(12.5, 7, 9);
        mesh.vertices[3].x = 62.6453;
        write_ply_binary_f32(&path, &mesh).unwrap();
        let bytes = fs::read(&path).unwrap();
        let text = String::from_utf8_lossy(&bytes);
        assert!(text.starts_with("ply\nformat binary_little_endian 1.0\n"), "{text}");
        assert!(text.contains("property float x\nproperty float y\nproperty float z\n"));
        // Header, then 12 bytes per vertex and 13 per triangle.
        let header = text.find("end_header\n").unwrap() + "end_header\n".len();
        assert_eq!(bytes.len(), header + 12 * mesh.vertices.len() + 13 * mesh.triangles.len());
        let back = read_mesh(&path).unwrap();
        assert_eq!(back.triangles, mesh.triangles);
        for (p, q) in back.vertices.iter().zip(&mesh.vertices) {
            for (a, b) in [(p.x, q.x), (p.y, q.y), (p.z, q.z)] {
                assert_eq!(a, f64::from(b as f32));
                // Round to nearest: within half a unit in the last place of an f32.
                assert!((a - b).abs() <= b.abs() * f64::from(f32::EPSILON) / 2.0, "{a} vs {b}");
            }
        }
        // A coordinate beyond f32 is refused, and nothing is left behind.
        mesh.vertices[0].z = 1e39;
        let err = write_ply_binary_f32(&dir.path().join("big.ply"), &mesh).unwrap_err();
        assert_eq!(err.kind(), io::ErrorKind::InvalidInput);
        assert!(err.to_string().contains("1000000000000000000000000000000000000000"), "{err}");
        assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn reads_big_endian_float_ply_with_vertex_index() {
        let mut bytes = b"ply\nformat binary_big_endian 1.0\nelement vertex 4\nproperty float x\n\
property float y\nproperty float z\nelement face 4\nproperty list uchar uint vertex_index\n\
end_header\n"
            .to_vec();
        let t = crate::mesh::fixtures::tetrahedron(2.0);
        for p in &t.vertices {
            for c in [p.x, p.y, p.z] {
                bytes.extend_from_slice(&(c as f32).to_be_bytes());
            }
        }
        for f in &t.triangles {
            bytes.push(3);
            for &i in f {
                bytes.extend_from_slice(&i.to_be_bytes());
            }
        }
        let dir = tmp();
        let path = dir.path().join("t.ply");
        fs::write(&path, &bytes).unwrap();
        assert_eq!(read_mesh(&path).unwrap(), t);
        // Truncated: the last face is cut short.
        fs::write(&path, &bytes[..bytes.len() - 5]).unwrap();
        let err = read_mesh(&path).unwrap_err();
        assert!(matches!(err.problem, LoadProblem::Ply(_)), "{err}");
    }

    #[test]
    fn malformed_ply_files() {
        let dir = tmp();
        let path = dir.path().join("bad.ply");
        for (content, what) in [
            (&b"\x00\x01garbage\xff\xfe"[..], "garbage"),
            (b"", "empty"),
            (&ASCII_CUBE.as_bytes()[..ASCII_CUBE.len() - 30], "truncated"),
            (ASCII_CUBE.replace("1 1 1 1\n", "1 x 1 1\n").as_bytes(), "bad number"),
        ] {
            fs::write(&path, content).unwrap();
            let err = read_mesh(&path).unwrap_err();
            assert!(matches!(err.problem, LoadProblem::Ply(_)), "{what}: {err}");
            let msg = err.to_string();
            assert!(msg.starts_with(&path.display().to_string()), "{msg}");
            assert!(!msg.contains('\n'), "{what}: {msg:?}");
        }
        // No face element: reads as a mesh without triangles.
        let no_faces = ASCII_CUBE.split("element face").next().unwrap().to_string()
            + "end_header\n0 0 0 1\n1 0 0 1\n0 1 0 1\n1 1 0 1\n0 0 1 1\n1 0 1 1\n0 1 1 1\n1 1 1 1\n";
        fs::write(&path, no_faces).unwrap();
        let mesh = read_mesh(&path).unwrap();
        assert!(mesh.triangles.is_empty() && mesh.vertices.len() == 8);
        // Negative index.
        fs::write(&path, ASCII_CUBE.replace("4 1 3 7 5", "4 1 3 -7 5")).unwrap();
        let err = read_mesh(&path).unwrap_err().to_string();
        assert!(err.contains("face 5 has an invalid vertex index -7"), "{err}");
    }

    #[test]
    fn reads_obj_forms_and_negative_indices() {
        let obj = "# a tetrahedron\no t\nv 0 0 0\nv 1 0 0\r\nv 0 1 0\nv 0 0 1 1.0\nvn 0 0 1\n\
vt 0 0\ns off\nf 1/1 3/1 2/1\nf 1//1 2//1 4//1\nf -4/1/1 -1/1/1 -2/1/1\nf 2 3 4\n";
        let dir = tmp();
        let path = dir.path().join("t.obj");
        fs::write(&path, obj).unwrap();
        assert_eq!(read_mesh(&path).unwrap(), crate::mesh::fixtures::tetrahedron(1.0));
        // Quads are fanned.
        let quad = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n";
        fs::write(&path, quad).unwrap();
        assert_eq!(read_mesh(&path).unwrap().triangles, vec![[0, 1, 2], [0, 2, 3]]);
    }

    #[test]
    fn malformed_obj_lines_give_line_numbers() {
        let dir = tmp();
        let path = dir.path().join("bad.obj");
        for (content, line, needle) in [
            ("v 0 0 0\nv 1 zero 0\n", 2, "invalid vertex coordinate"),
            ("v 0 0 0\nv 1 0\n", 2, "vertex has 2 coordinates"),
            ("v 0 0 0\nv 1 0 0\nv 0 1 0\n\nf 1 2\n", 5, "only 2 corners"),
            ("v 0 0 0\nf 1 2 x\n", 2, "invalid face corner"),
            ("v 0 0 0\nf 1 0 1\n", 2, "index 0"),
            ("v 0 0 0\nf 1 -3 1\n", 2, "before the first vertex"),
            ("v 0 0 0\nf 1 2 3\nf 1 9 2\nv 1 1 1\n", 3, "beyond the last vertex"),
            ("v 0 0 0\n\u{0}\u{ff}\u{fe}\n", 2, "UTF-8"),
        ] {
            let mut bytes = content.as_bytes().to_vec();
            if needle == "UTF-8" {
                bytes = b"v 0 0 0\n\xff\xfe\n".to_vec();
            }
            fs::write(&path, bytes).unwrap();
            let err = read_mesh(&path).unwrap_err();
            match &err.problem {
                LoadProblem::Obj { line: l, message } => {
                    assert_eq!(*l, line, "{err}");
                    assert!(message.contains(needle), "{err}");
                }
                other => panic!("{other:?}"),
            }
        }
    }

    #[test]
    fn unsupported_and_missing_files() {
        let dir = tmp();
        let err = read_mesh(&dir.path().join("a.stl")).unwrap_err();
        assert!(matches!(err.problem, LoadProblem::UnsupportedFormat { .. }));
        let err = read_mesh(&dir.path().join("missing.obj")).unwrap_err();
        assert!(matches!(err.problem, LoadProblem::Io(_)));
        assert!(err.to_string().contains("missing.obj: cannot read"));
    }

    /// Found by the fuzzer: `ply_rs` unwraps the parse of header numbers, so a count past
    /// 2⁶⁴ − 1 panicked; a count larger than the file is refused before anything is allocated.
    #[test]
    fn header_counts_too_large_are_errors_not_panics() {
        let dir = tmp();
        let path = dir.path().join("huge.ply");
        for (count, needle) in [
            ("18446744073709551616", "header number 18446744073709551616 is too large"),
            ("1000000000000", "declares 1000000000000 entries"),
        ] {
            fs::write(
                &path,
                ASCII_CUBE.replace("element vertex 8", &format!("element vertex {count}")),
            )
            .unwrap();
            let err = read_mesh(&path).unwrap_err();
            assert!(matches!(err.problem, LoadProblem::Ply(_)), "{err}");
            let message = err.to_string();
            assert!(message.contains("huge.ply") && message.contains(needle), "{message}");
        }
        // Numbers in comments are the file's business.
        fs::write(&path, ASCII_CUBE.replace("a unit cube", "99999999999999999999999 cubes"))
            .unwrap();
        assert_eq!(read_mesh(&path).unwrap().vertices.len(), 8);
    }
}
