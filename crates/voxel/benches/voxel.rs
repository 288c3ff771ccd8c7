//! Benchmarks of the design-space preparation and the placement metrics on real limestone scans.
//!
//! Design space: the paper's wall, 0.7 m (x) × 0.4 m (y) × 0.7 m (z) at τ = 0.01 m, stored as a
//! 72 × 42 × 72 grid with origin (−0.01, −0.01, −0.01) m: B is the one-voxel shell outside the
//! 0.7 × 0.4 region plus the top layer, G is the layer below z = 0 plus stones from
//! `limestone-132` (canonical pose, seeded random yaw, lowest of 24 random spots) dropped onto the
//! current height field until no more stones fit below z = 0.35 m (mean surface ≈ 0.24 m).
//!
//! Profiling mode: `CAIRN_VOXEL_PROFILE=<prep|one|poses|dense>:<iterations>` runs a fixed amount
//! of one workload instead of criterion (for `perf stat` / `perf record`).

use std::hint::black_box;
use std::path::{Path, PathBuf};

use cairn_voxel::*;
use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{
    Isometry3, Matrix3, Point3, Rotation3, SymmetricEigen, Translation3, UnitQuaternion, Vector3,
};
use rayon::prelude::*;

type Mesh = (Vec<Point3<f64>>, Vec<[u32; 3]>);

/// Minimal reader of the binary PLY files cairn writes (`write_ply_binary` and
/// `write_ply_binary_f32` of cairn-planner, which this crate cannot depend on): little endian,
/// `float` or `double` x, y, z and a `uchar int` `vertex_indices` list of triangles; scaled.
/// Anything else gives `None`.
fn read_ply(path: &Path, scale: f64) -> Option<Mesh> {
    let bytes = std::fs::read(path).ok()?;
    let end = bytes.windows(11).position(|w| w == b"end_header\n")? + 11;
    let header = std::str::from_utf8(&bytes[..end]).ok()?;
    let mut lines = header.lines();
    if lines.next()? != "ply" || lines.next()? != "format binary_little_endian 1.0" {
        return None;
    }
    let (mut n_vertices, mut n_faces, mut size) = (0usize, 0usize, 0usize);
    for line in lines {
        let words: Vec<&str> = line.split_whitespace().collect();
        match words.as_slice() {
            ["element", "vertex", n] => n_vertices = n.parse().ok()?,
            ["element", "face", n] => n_faces = n.parse().ok()?,
            ["property", "float", "x" | "y" | "z"] => size = 4,
            ["property", "double", "x" | "y" | "z"] => size = 8,
            ["property", "list", "uchar", "int", "vertex_indices"] | ["comment", ..] => {}
            ["end_header"] => break,
            ["property", ..] | ["element", ..] => return None,
            _ => {}
        }
    }
    let body = &bytes[end..];
    if size == 0 || body.len() != n_vertices * 3 * size + n_faces * 13 {
        return None;
    }
    let coord = |at: usize| -> f64 {
        let b = &body[at..at + size];
        if size == 4 {
            f64::from(f32::from_le_bytes(b.try_into().unwrap()))
        } else {
            f64::from_le_bytes(b.try_into().unwrap())
        }
    };
    let v: Vec<Point3<f64>> = (0..n_vertices)
        .map(|n| {
            let at = n * 3 * size;
            Point3::new(coord(at), coord(at + size), coord(at + 2 * size)) * scale
        })
        .collect();
    let faces = &body[n_vertices * 3 * size..];
    let mut t = Vec::with_capacity(n_faces);
    for face in faces.chunks_exact(13) {
        if face[0] != 3 {
            return None;
        }
        let index = |k: usize| {
            u32::try_from(i32::from_le_bytes(face[1 + 4 * k..5 + 4 * k].try_into().unwrap()))
                .ok()
                .filter(|&i| (i as usize) < n_vertices)
        };
        t.push([index(0)?, index(1)?, index(2)?]);
    }
    Some((v, t))
}

fn volume((v, t): &Mesh) -> f64 {
    t.iter()
        .map(|[a, b, c]| {
            let (a, b, c) = (v[*a as usize].coords, v[*b as usize].coords, v[*c as usize].coords);
            a.dot(&b.cross(&c)) / 6.0
        })
        .sum::<f64>()
        .abs()
}

/// Rotation putting the principal axes (largest spread first) along x, y, z, about the centroid.
fn canonical((v, _): &Mesh) -> Isometry3<f64> {
    let c = v.iter().map(|p| p.coords).sum::<Vector3<f64>>() / v.len() as f64;
    let mut cov = Matrix3::zeros();
    for p in v {
        let d = p.coords - c;
        cov += d * d.transpose();
    }
    let e = SymmetricEigen::new(cov);
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| e.eigenvalues[b].total_cmp(&e.eigenvalues[a]));
    let mut r = Matrix3::from_columns(&order.map(|i| e.eigenvectors.column(i).into_owned()));
    if r.determinant() < 0.0 {
        r.set_column(2, &-r.column(2));
    }
    let rot =
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r.transpose()));
    Isometry3::from_parts(Translation3::from(-(rot * c)), rot)
}

/// The 24 poses: 12 yaw steps of 30° about z, each with and without a 180° flip about x.
fn poses(base: &Isometry3<f64>) -> Vec<Isometry3<f64>> {
    let mut out = Vec::new();
    for flip in [false, true] {
        for n in 0..12 {
            let yaw =
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), n as f64 * 30f64.to_radians());
            let f = if flip {
                UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
            } else {
                UnitQuaternion::identity()
            };
            out.push(Isometry3::from_parts(Translation3::identity(), yaw * f) * base);
        }
    }
    out
}

struct Wall {
    ground: BitGrid,
    boundary: BitGrid,
    guide: BitGrid,
}

fn build_wall(stones: &[Mesh]) -> Wall {
    let tau = 0.01;
    let spec = GridSpec::new(Point3::new(-0.01, -0.01, -0.01), tau, [72, 42, 72]).unwrap();
    let [nx, ny, nz] = spec.dims;
    let mut boundary = BitGrid::new(spec);
    let mut ground = BitGrid::new(spec);
    for i in 0..nx {
        for j in 0..ny {
            for k in 0..nz {
                if i == 0 || j == 0 || i == nx - 1 || j == ny - 1 || k == nz - 1 {
                    boundary.set([i, j, k], true);
                }
                if k == 0 {
                    ground.set([i, j, k], true);
                }
            }
        }
    }
    // Drop stones at seeded random (x, y) and yaw onto the height field.
    let mut seed = 0x9e37_79b9_7f4a_7c15u64;
    let mut rnd = move || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        (seed >> 11) as f64 / (1u64 << 53) as f64
    };
    let top = 36; // z < 0.35 m
    let mut height = vec![1usize; nx * ny];
    for _attempt in 0..6000 {
        let mean = height.iter().sum::<usize>() as f64 / height.len() as f64;
        if mean >= top as f64 - 4.0 {
            break;
        }
        let mesh = &stones[(rnd() * stones.len() as f64) as usize % stones.len()];
        let yaw =
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), rnd() * std::f64::consts::TAU);
        let pose = Isometry3::from_parts(Translation3::identity(), yaw) * canonical(mesh);
        let Ok(k) = Kernel::from_trimesh(&mesh.0, &mesh.1, &pose, tau) else {
            continue;
        };
        let [kx, ky, kz] = k.dims();
        if kx + 2 > nx || ky + 2 > ny {
            continue;
        }
        let mut bottom = vec![usize::MAX; kx * ky];
        for u in k.iter_ones() {
            let b = &mut bottom[u[0] * ky + u[1]];
            *b = (*b).min(u[2]);
        }
        // Try a few random spots and keep the lowest resting height.
        let mut best = (usize::MAX, 0, 0);
        for _try in 0..24 {
            let i0 = 1 + (rnd() * (nx - 1 - kx) as f64) as usize;
            let j0 = 1 + (rnd() * (ny - 1 - ky) as f64) as usize;
            let mut rest = 0usize;
            for a in 0..kx {
                for b in 0..ky {
                    if bottom[a * ky + b] != usize::MAX {
                        let h = height[(i0 + a) * ny + j0 + b];
                        rest = rest.max(h.saturating_sub(bottom[a * ky + b]));
                    }
                }
            }
            if rest < best.0 {
                best = (rest, i0, j0);
            }
        }
        let (rest, i0, j0) = best;
        if rest + kz > top {
            continue;
        }
        for u in k.iter_ones() {
            let v = [i0 + u[0], j0 + u[1], rest + u[2]];
            ground.set(v, true);
            let h = &mut height[v[0] * ny + v[1]];
            *h = (*h).max(v[2] + 1);
        }
    }
    let mut guide = BitGrid::new(spec);
    rasterize_surface(
        &mut guide,
        &HalfSpace { point: Point3::new(0.0, 0.0, 0.5), normal: Vector3::new(0.0, 0.3, 1.0) },
    );
    Wall { ground, boundary, guide }
}

fn stones_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/stones/limestone-132")
}

#[allow(clippy::print_stderr)]
fn benches(c: &mut Criterion) {
    let dir = stones_dir();
    let mut stones: Vec<Mesh> = (0..200)
        .filter_map(|n| read_ply(&dir.join(format!("stone_{n:03}.ply")), 0.01))
        .filter(|m| !m.0.is_empty())
        .collect();
    if stones.is_empty() {
        eprintln!("cairn-voxel bench: no stones found under {} — skipping", dir.display());
        return;
    }
    stones.sort_by(|a, b| volume(a).total_cmp(&volume(b)));
    let median = stones[stones.len() / 2].clone();
    let wall = build_wall(&stones);
    let prep = |w: &Wall| {
        (
            dilate_vertical(&w.ground),
            distance_field(&w.ground),
            distance_field(&w.boundary),
            distance_field(&w.guide),
        )
    };
    let (dil, dg, db, _du) = prep(&wall);
    let inputs = MetricInputs {
        ground: &wall.ground,
        boundary: &wall.boundary,
        ground_dilated: &dil,
        dist_ground: &dg,
        dist_boundary: &db,
        dist_guide: None,
    };
    let weights = Weights { ground: 1.0, boundary: 1.0, guide: 0.5 };
    let base = canonical(&median);
    let all_poses = poses(&base);
    let kernel = Kernel::from_trimesh(&median.0, &median.1, &base, 0.01).unwrap();
    let cands = feasible_candidates(&inputs, &kernel, &weights);
    let mean_top = (0..72 * 42)
        .map(|c| (0..72).rev().find(|&k| wall.ground.get([c / 42, c % 42, k])).map_or(0, |k| k + 1))
        .sum::<usize>() as f64
        / (72.0 * 42.0);
    eprintln!("wall: mean ground height {:.3} m", mean_top * 0.01 - 0.01);
    eprintln!(
        "wall: {} ground voxels; median stone volume {:.0} cm³, kernel {:?} ({} voxels), {} feasible positions",
        wall.ground.count_ones(),
        volume(&median) * 1e6,
        kernel.dims(),
        kernel.n_voxels(),
        cands.len()
    );
    let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();

    let run_poses = |prepared: bool| {
        let shared = PreparedInputs::new(&inputs, &weights);
        let best: Vec<Option<Candidate>> = all_poses
            .par_iter()
            .map(|pose| {
                let k = Kernel::from_trimesh(&median.0, &median.1, pose, 0.01).ok()?;
                if prepared {
                    shared.feasible_candidates(&k).first().copied()
                } else {
                    feasible_candidates(&inputs, &k, &weights).first().copied()
                }
            })
            .collect();
        best
    };
    // Profiling mode (fixed work, for `perf stat`): CAIRN_VOXEL_PROFILE=<workload>:<iterations>.
    let profile = std::env::var("CAIRN_VOXEL_PROFILE").ok();
    if let Some((work, n)) = profile.as_deref().and_then(|v| v.split_once(':')) {
        for _ in 0..n.parse::<usize>().unwrap_or(0) {
            pool.install(|| match work {
                "prep" => drop(black_box(prep(&wall))),
                "one" => drop(black_box(feasible_candidates(&inputs, &kernel, &weights))),
                "poses" => drop(black_box(run_poses(true))),
                "dense" => drop(black_box(metric_maps(&inputs, &kernel))),
                _ => {}
            });
        }
        return;
    }

    c.bench_function("prepare: dilation + 3 distance fields (72x42x72)", |b| {
        b.iter(|| pool.install(|| black_box(prep(black_box(&wall)))))
    });
    c.bench_function("feasible_candidates: one pose", |b| {
        b.iter(|| {
            pool.install(|| black_box(feasible_candidates(&inputs, black_box(&kernel), &weights)))
        })
    });
    c.bench_function("24 poses incl. kernel rasterization (2 threads)", |b| {
        b.iter(|| pool.install(|| black_box(run_poses(true))))
    });
    c.bench_function("24 poses, unprepared feasible_candidates per pose (2 threads)", |b| {
        b.iter(|| pool.install(|| black_box(run_poses(false))))
    });
    c.bench_function("metric_maps: one pose (dense)", |b| {
        b.iter(|| pool.install(|| black_box(metric_maps(&inputs, black_box(&kernel)))))
    });
    c.bench_function("kernel rasterization: one pose", |b| {
        b.iter(|| black_box(Kernel::from_trimesh(&median.0, &median.1, black_box(&base), 0.01)))
    });
}

criterion_group!(voxel, benches);
criterion_main!(voxel);
