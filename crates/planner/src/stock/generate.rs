//! A generator of realistic synthetic stones.
//!
//! Each stone is built in five steps:
//!
//! 1. **Proportions**: half-axes `a = 1 ≥ b ≥ c` of an ellipsoid, with the flatness `c/a` and the
//!    elongation `b/a` drawn uniformly from [`GeneratorParams`]' ranges.
//! 2. **An angular body**: the convex polytope cut out by the tangent planes of the ellipsoid at
//!    `facets` random points (each pushed out a little at random), plus `fractures` deeper
//!    planes that chop off whole caps like fracture faces. It contains the origin.
//! 3. **A closed surface**: a geodesic sphere (an icosahedron with every face split into
//!    `subdivision²` triangles; 7 gives 492 vertices and 980 triangles, like the scans) is
//!    stretched onto the ellipsoid for an even spread of vertices and then projected along rays
//!    from the origin onto the polytope's boundary. Every vertex moves along its own ray, so the
//!    surface stays a star-shaped radial graph over the sphere: closed, consistently oriented
//!    and of positive volume by construction.
//! 4. **Lumps and roughness**: each radius is multiplied by
//!    `1 + lumpiness·n₁(u) + roughness·n₂(u) + grain·ξ`, with `n₁` and `n₂` smooth random fields
//!    of low and high frequency (sums of random spherical waves, |n| ≤ 1) and `ξ` independent
//!    per vertex in [-1, 1]. The factor stays positive, so the surface stays star-shaped and
//!    valid; the lumps give dents and bulges, the roughness the texture, the jitter the fine
//!    grain of a scan.
//! 5. **Shape**: a smooth deformation tapers the thickness along the long axis (wedges) and
//!    bends the stone (curved stones). Its Jacobian determinant stays positive, so the surface
//!    stays embedded and outward-oriented.
//!
//! The stone is then turned into its canonical frame (see [`Stone::from_mesh`]) and scaled so
//! its largest dimension is drawn from a log-normal distribution truncated to
//! `[min_size, max_size]`. Stone `k` uses its own ChaCha8 stream (`seed`, stream `k`), so it does
//! not depend on `count` and stones are generated in parallel without changing the result.

use std::f64::consts::PI;

use nalgebra::{Point3, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::mesh::TriMesh;
use crate::stone::{Stone, StoneId};

/// Parameters of [`generate_stones`]. Lengths in metres.
#[derive(Clone, Debug, PartialEq)]
pub struct GeneratorParams {
    /// Number of stones.
    pub count: usize,
    /// Seed of the random generator.
    pub seed: u64,
    /// Smallest allowed largest dimension, metres.
    pub min_size: f64,
    /// Largest allowed largest dimension, metres.
    pub max_size: f64,
    /// Median of the largest dimension before truncation (clamped into the size range), metres.
    pub median_size: f64,
    /// Standard deviation of the natural logarithm of the largest dimension.
    pub size_log_sigma: f64,
    /// Range of the ellipsoid's shortest / longest half-axis ratio.
    pub flatness: (f64, f64),
    /// Range of the ellipsoid's middle / longest half-axis ratio (never below the flatness).
    pub elongation: (f64, f64),
    /// Range of the number of tangent planes that make the facets.
    pub facets: (usize, usize),
    /// Range of the number of deep fracture planes.
    pub fractures: (usize, usize),
    /// Relative amplitude of the low-frequency lumps and dents of the outline.
    pub lumpiness: f64,
    /// Relative amplitude of the fine surface roughness.
    pub roughness: f64,
    /// Relative amplitude of the independent random jitter of each vertex's radius (the grain
    /// of a scanned surface).
    pub grain: f64,
    /// Largest taper: the thickness changes by up to this fraction per half-length along x
    /// (wedge-shaped stones).
    pub taper: f64,
    /// Largest bend: the mid-surface sags by up to this fraction of the half-length at the ends
    /// (curved, banana- or bowl-like stones).
    pub bend: f64,
    /// Split of each icosahedron edge (7 gives 492 vertices, 980 triangles).
    pub subdivision: usize,
}

impl Default for GeneratorParams {
    /// 150 stones, seed 1, largest dimension 0.05–0.4 m (the paper's stock) with median 0.17 m
    /// (like limestone-132), flatness (shortest / longest half-axis) 0.2–0.52.
    fn default() -> Self {
        GeneratorParams {
            count: 150,
            seed: 1,
            min_size: 0.05,
            max_size: 0.4,
            median_size: 0.17,
            size_log_sigma: 0.4,
            flatness: (0.2, 0.52),
            elongation: (0.45, 0.9),
            facets: (14, 30),
            fractures: (1, 5),
            lumpiness: 0.1,
            roughness: 0.035,
            grain: 0.012,
            taper: 0.45,
            bend: 0.12,
            subdivision: 7,
        }
    }
}

/// Why [`generate_stones`] refused its parameters.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum GeneratorError {
    /// A parameter is out of its valid range.
    #[error("invalid generator parameter {name}: {message}")]
    InvalidParameter {
        /// The parameter's field name.
        name: &'static str,
        /// What is wrong with its value.
        message: String,
    },
    /// A generated stone failed validation (a bug in the generator).
    #[error("generated stone {index} is invalid: {message}")]
    InvalidStone {
        /// Index of the stone.
        index: usize,
        /// The validation error.
        message: String,
    },
}

impl GeneratorParams {
    /// Checks every parameter.
    ///
    /// # Errors
    /// [`GeneratorError::InvalidParameter`] for the first bad one.
    pub fn validate(&self) -> Result<(), GeneratorError> {
        let bad = |name, message: String| Err(GeneratorError::InvalidParameter { name, message });
        let positive = |x: f64| x.is_finite() && x > 0.0;
        if !positive(self.min_size) {
            return bad("min_size", format!("{} is not a positive length", self.min_size));
        }
        if !(positive(self.max_size) && self.max_size >= self.min_size) {
            return bad(
                "max_size",
                format!("{} must be ≥ min_size ({})", self.max_size, self.min_size),
            );
        }
        if !positive(self.median_size) {
            return bad("median_size", format!("{} is not a positive length", self.median_size));
        }
        if !(self.size_log_sigma.is_finite() && self.size_log_sigma >= 0.0) {
            return bad("size_log_sigma", format!("{} is negative", self.size_log_sigma));
        }
        let ratio_range = |(lo, hi): (f64, f64)| {
            lo.is_finite() && hi.is_finite() && 0.05 <= lo && lo <= hi && hi <= 1.0
        };
        if !ratio_range(self.flatness) {
            return bad("flatness", format!("{:?} is not a range within [0.05, 1]", self.flatness));
        }
        if !ratio_range(self.elongation) {
            return bad(
                "elongation",
                format!("{:?} is not a range within [0.05, 1]", self.elongation),
            );
        }
        if self.facets.0 > self.facets.1 || self.facets.1 > 10_000 {
            return bad("facets", format!("{:?} is not a range within [0, 10000]", self.facets));
        }
        if self.fractures.0 > self.fractures.1 || self.fractures.1 > 100 {
            return bad(
                "fractures",
                format!("{:?} is not a range within [0, 100]", self.fractures),
            );
        }
        if !(self.lumpiness.is_finite() && (0.0..=0.3).contains(&self.lumpiness)) {
            return bad("lumpiness", format!("{} is not within [0, 0.3]", self.lumpiness));
        }
        if !(self.roughness.is_finite() && (0.0..=0.2).contains(&self.roughness)) {
            return bad("roughness", format!("{} is not within [0, 0.2]", self.roughness));
        }
        if !(self.grain.is_finite() && (0.0..=0.1).contains(&self.grain)) {
            return bad("grain", format!("{} is not within [0, 0.1]", self.grain));
        }
        if !(self.taper.is_finite() && (0.0..=0.8).contains(&self.taper)) {
            return bad("taper", format!("{} is not within [0, 0.8]", self.taper));
        }
        if !(self.bend.is_finite() && (0.0..=0.5).contains(&self.bend)) {
            return bad("bend", format!("{} is not within [0, 0.5]", self.bend));
        }
        if !(1..=64).contains(&self.subdivision) {
            return bad("subdivision", format!("{} is not within [1, 64]", self.subdivision));
        }
        if self.count > 1_000_000 {
            return bad("count", format!("{} is more than 1000000", self.count));
        }
        Ok(())
    }
}

/// Generates `params.count` stones, each a closed mesh in metres in its canonical frame (centre of
/// mass at the origin, longest dimension along x, shortest along z). Deterministic for given
/// parameters, whatever the thread count; stone `k` is the same for any `count > k`.
///
/// # Errors
/// [`GeneratorError::InvalidParameter`] when [`GeneratorParams::validate`] fails;
/// [`GeneratorError::InvalidStone`] if a generated mesh fails validation (never expected: the
/// construction guarantees a valid mesh; the tests check it).
pub fn generate_stones(params: &GeneratorParams) -> Result<Vec<TriMesh>, GeneratorError> {
    params.validate()?;
    let sphere = geodesic_sphere(params.subdivision);
    (0..params.count).into_par_iter().map(|k| generate_one(params, &sphere, k)).collect()
}

fn generate_one(
    params: &GeneratorParams,
    sphere: &TriMesh,
    index: usize,
) -> Result<TriMesh, GeneratorError> {
    let mut rng = ChaCha8Rng::seed_from_u64(params.seed);
    rng.set_stream(index as u64);
    let largest = sample_size(params, &mut rng);
    let unit = raw_stone(params, sphere, &mut rng);
    let invalid = |message: String| GeneratorError::InvalidStone { index, message };
    let stone = Stone::from_mesh(StoneId(0), String::new(), Default::default(), 1.0, unit)
        .map_err(|e| invalid(e.to_string()))?;
    let factor = largest / stone.dimensions().x;
    Ok(stone.mesh.into_mesh().scaled(factor))
}

/// A standard normal sample (Box–Muller).
fn normal(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = 1.0 - rng.random::<f64>(); // (0, 1]
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (2.0 * PI * u2).cos()
}

/// The largest dimension: log-normal around the median, truncated to the size range by
/// rejection (clamped after 64 rejections, which only very narrow ranges reach).
fn sample_size(params: &GeneratorParams, rng: &mut ChaCha8Rng) -> f64 {
    let (lo, hi) = (params.min_size, params.max_size);
    let mu = params.median_size.clamp(lo, hi).ln();
    for _ in 0..64 {
        let s = (mu + params.size_log_sigma * normal(rng)).exp();
        if (lo..=hi).contains(&s) {
            return s;
        }
    }
    mu.exp()
}

/// A uniformly random unit vector.
fn unit_vector(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    let z: f64 = rng.random_range(-1.0..=1.0);
    let phi: f64 = rng.random_range(0.0..2.0 * PI);
    let r = (1.0 - z * z).max(0.0).sqrt();
    Vector3::new(r * phi.cos(), r * phi.sin(), z)
}

fn uniform(rng: &mut ChaCha8Rng, (lo, hi): (f64, f64)) -> f64 {
    if hi > lo { rng.random_range(lo..=hi) } else { lo }
}

fn uniform_count(rng: &mut ChaCha8Rng, (lo, hi): (usize, usize)) -> usize {
    if hi > lo { rng.random_range(lo..=hi) } else { lo }
}

/// The stone before canonicalisation and sizing (longest half-axis about 1).
fn raw_stone(params: &GeneratorParams, sphere: &TriMesh, rng: &mut ChaCha8Rng) -> TriMesh {
    let c = uniform(rng, params.flatness);
    let b = uniform(rng, params.elongation).max(c);
    let axes = Vector3::new(1.0, b, c);

    // Half-spaces n·x ≤ d (unit n, d > 0) whose intersection is the angular body.
    let mut planes: Vec<(Vector3<f64>, f64)> = Vec::new();
    // A loose box guarantees a bounded body whatever the random planes.
    for k in 0..3 {
        let mut n = Vector3::zeros();
        n[k] = 1.0;
        planes.push((n, 1.08 * axes[k]));
        planes.push((-n, 1.08 * axes[k]));
    }
    let support = |n: &Vector3<f64>| n.component_mul(&axes).norm();
    for _ in 0..uniform_count(rng, params.facets) {
        let u = unit_vector(rng);
        let p = u.component_mul(&axes); // a point on the ellipsoid
        let n = u.component_div(&axes).normalize(); // the normal there
        planes.push((n, n.dot(&p) * rng.random_range(1.0..1.06)));
    }
    for _ in 0..uniform_count(rng, params.fractures) {
        let n = unit_vector(rng);
        planes.push((n, support(&n) * rng.random_range(0.62..0.88)));
    }

    // The radial noise: lumps (low frequency) and roughness (high frequency), each a sum of
    // random spherical waves normalised to |n| ≤ 1 and scaled by its amplitude.
    let lumps = Waves::random(rng, 6, (1.5, 3.5), params.lumpiness);
    let rough = Waves::random(rng, 16, (5.0, 16.0), params.roughness);

    // A smooth orientation-preserving deformation: taper the thickness along x, bend the stone
    // in z and y. Its Jacobian determinant is 1 + taper·x > 0, so the surface stays embedded.
    let taper = rng.random_range(-1.0..=1.0) * params.taper;
    let bend_z = rng.random_range(-1.0..=1.0) * params.bend;
    let bend_y = rng.random_range(-1.0..=1.0) * params.bend * 0.5;
    let deform = |p: Vector3<f64>| {
        let x = p.x.clamp(-1.2, 1.2);
        Vector3::new(p.x, p.y + bend_y * x * x, p.z * (1.0 + taper * x / 1.2) + bend_z * x * x)
    };

    let vertices = sphere
        .vertices
        .iter()
        .map(|s| {
            let dir = s.coords.component_mul(&axes).normalize();
            let r = planes
                .iter()
                .filter_map(|(n, d)| {
                    let cos = n.dot(&dir);
                    (cos > 1e-12).then(|| d / cos)
                })
                .fold(f64::INFINITY, f64::min);
            let grain = if params.grain > 0.0 {
                rng.random_range(-params.grain..=params.grain)
            } else {
                0.0
            };
            let noise = lumps.at(&dir) + rough.at(&dir) + grain;
            Point3::from(deform(dir * (r * (1.0 + noise))))
        })
        .collect();
    TriMesh { vertices, triangles: sphere.triangles.clone() }
}

/// A smooth random field on the unit sphere: `amplitude · Σ aᵢ sin(fᵢ kᵢ·u + φᵢ) / Σ aᵢ`.
struct Waves {
    waves: Vec<(Vector3<f64>, f64, f64, f64)>,
    scale: f64,
}

impl Waves {
    fn random(rng: &mut ChaCha8Rng, n: usize, freq: (f64, f64), amplitude: f64) -> Waves {
        let waves: Vec<_> = (0..n)
            .map(|_| {
                let k = unit_vector(rng);
                let f = uniform(rng, freq);
                let phase = rng.random_range(0.0..2.0 * PI);
                let a = rng.random_range(0.5..1.0);
                (k, f, phase, a)
            })
            .collect();
        let sum: f64 = waves.iter().map(|w| w.3).sum();
        Waves { waves, scale: if sum > 0.0 { amplitude / sum } else { 0.0 } }
    }

    fn at(&self, u: &Vector3<f64>) -> f64 {
        self.scale
            * self
                .waves
                .iter()
                .map(|(k, f, phase, a)| a * (f * k.dot(u) + phase).sin())
                .sum::<f64>()
    }
}

/// A geodesic sphere of radius 1: the icosahedron with each face split into `f²` triangles,
/// `10f² + 2` vertices, `20f²` outward-wound triangles.
fn geodesic_sphere(f: usize) -> TriMesh {
    let t = (1.0 + 5f64.sqrt()) / 2.0;
    let ico: [[f64; 3]; 12] = [
        [-1.0, t, 0.0],
        [1.0, t, 0.0],
        [-1.0, -t, 0.0],
        [1.0, -t, 0.0],
        [0.0, -1.0, t],
        [0.0, 1.0, t],
        [0.0, -1.0, -t],
        [0.0, 1.0, -t],
        [t, 0.0, -1.0],
        [t, 0.0, 1.0],
        [-t, 0.0, -1.0],
        [-t, 0.0, 1.0],
    ];
    let faces: [[usize; 3]; 20] = [
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    let corner = |i: usize| Vector3::new(ico[i][0], ico[i][1], ico[i][2]);
    // A point is keyed by its integer barycentric weights on icosahedron vertices (sorted,
    // zero weights dropped), so points on shared edges are found from either face.
    let mut index: std::collections::HashMap<Vec<(usize, usize)>, u32> =
        std::collections::HashMap::new();
    let mut vertices: Vec<Point3<f64>> = Vec::new();
    let mut vertex = |weights: [(usize, usize); 3]| -> u32 {
        let mut key: Vec<(usize, usize)> = weights.into_iter().filter(|w| w.1 > 0).collect();
        key.sort_unstable();
        *index.entry(key).or_insert_with(|| {
            let p: Vector3<f64> = weights.iter().map(|&(v, w)| corner(v) * w as f64).sum();
            vertices.push(Point3::from(p.normalize()));
            (vertices.len() - 1) as u32
        })
    };
    let mut triangles = Vec::with_capacity(20 * f * f);
    for [a, b, c] in faces {
        // Grid point (i, j): weight i on b, j on c, the rest on a.
        let grid: Vec<Vec<u32>> = (0..=f)
            .map(|i| (0..=f - i).map(|j| vertex([(a, f - i - j), (b, i), (c, j)])).collect())
            .collect();
        for i in 0..f {
            for j in 0..f - i {
                triangles.push([grid[i][j], grid[i + 1][j], grid[i][j + 1]]);
                if i + j + 1 < f {
                    triangles.push([grid[i + 1][j], grid[i + 1][j + 1], grid[i][j + 1]]);
                }
            }
        }
    }
    TriMesh { vertices, triangles }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::ClosedMesh;

    fn small(count: usize) -> GeneratorParams {
        GeneratorParams { count, seed: 7, ..GeneratorParams::default() }
    }

    #[test]
    fn geodesic_sphere_is_closed_and_outward() {
        for f in [1, 2, 7] {
            let s = geodesic_sphere(f);
            assert_eq!(s.vertices.len(), 10 * f * f + 2);
            assert_eq!(s.triangles.len(), 20 * f * f);
            let closed = ClosedMesh::new(s.clone()).unwrap();
            assert_eq!(closed.mesh(), &s, "no flip needed");
        }
    }

    #[test]
    fn generated_stones_are_valid_and_sized() {
        let params = small(40);
        let stones = generate_stones(&params).unwrap();
        assert_eq!(stones.len(), 40);
        for (k, mesh) in stones.iter().enumerate() {
            assert_eq!(mesh.vertices.len(), 492);
            assert_eq!(mesh.triangles.len(), 980);
            let closed = ClosedMesh::new(mesh.clone()).unwrap();
            assert_eq!(closed.mesh(), mesh, "stone {k} needed fixing");
            let stone =
                Stone::from_mesh(StoneId(0), String::new(), Default::default(), 1.0, mesh.clone())
                    .unwrap();
            let d = stone.dimensions();
            assert!(
                d.x >= params.min_size - 1e-9 && d.x <= params.max_size + 1e-9,
                "stone {k}: {d}"
            );
            let flat = d.z / d.x;
            assert!((0.15..0.8).contains(&flat), "stone {k}: flatness {flat}");
            // Already canonical: the COM is at the origin.
            assert!(stone.mass.center_of_mass.coords.norm() < 1e-9 * d.x);
        }
    }

    #[test]
    fn determinism_same_seed_same_stones_and_prefix_stable() {
        let a = generate_stones(&small(5)).unwrap();
        let b = generate_stones(&small(5)).unwrap();
        assert_eq!(a, b);
        let c = generate_stones(&small(3)).unwrap();
        assert_eq!(&a[..3], &c[..]);
        let other = generate_stones(&GeneratorParams { seed: 8, ..small(1) }).unwrap();
        assert_ne!(a[0], other[0]);
    }

    #[test]
    fn size_range_is_respected_and_parameters_checked() {
        let params = GeneratorParams {
            count: 12,
            min_size: 0.1,
            max_size: 0.12,
            ..GeneratorParams::default()
        };
        for mesh in generate_stones(&params).unwrap() {
            let stone =
                Stone::from_mesh(StoneId(0), String::new(), Default::default(), 1.0, mesh).unwrap();
            let x = stone.dimensions().x;
            assert!((0.1 - 1e-9..=0.12 + 1e-9).contains(&x), "{x}");
        }
        let bad = GeneratorParams { min_size: 0.3, max_size: 0.2, ..GeneratorParams::default() };
        assert!(matches!(
            generate_stones(&bad),
            Err(GeneratorError::InvalidParameter { name: "max_size", .. })
        ));
        let bad = GeneratorParams { flatness: (0.7, 0.2), ..GeneratorParams::default() };
        assert!(generate_stones(&bad).is_err());
    }
}
