//! The geometric stability test ST of docs/method.md.
//!
//! The potential contact points are read off the voxel grid: a stone voxel at the bottom of one of
//! its vertical runs touches the support when a G voxel lies below it within δ (the gap between the
//! two voxels' faces is less than δ). The contact point is the support voxel column's centre in x-y.
//! Points are kept as integer column indices, so the 2D convex hull and the collinearity test are
//! exact; only the final distance is computed in metres.

use cairn_voxel::{BitGrid, GridSpec, Kernel};

use crate::design_space::DesignSpace;
use nalgebra::Point3;

/// The two constants of ST.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StabilityParams {
    /// δ: the largest vertical gap between stone and support that counts as contact, metres.
    pub delta: f64,
    /// α: the least distance of the projected centre of mass inside the contact hull, metres.
    pub alpha: f64,
}

impl Default for StabilityParams {
    /// docs/method.md's δ = 0.01 m and α = 0.005 m.
    fn default() -> Self {
        StabilityParams { delta: 0.01, alpha: 0.005 }
    }
}

/// The outcome of ST at one placement.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stability {
    /// ST = 1.
    pub stable: bool,
    /// d(c, s): distance of the projected centre of mass to the hull boundary, positive inside,
    /// metres; `f64::NEG_INFINITY` when the contact points span no area.
    pub margin: f64,
    /// Number of distinct contact columns.
    pub n_contacts: usize,
}

/// ST for a kernel with its minimum corner at grid voxel `position`, resting on `ground` (G).
///
/// `com` is the stone's centre of mass in world coordinates at that placement.
pub fn stability_of_kernel(
    ground: &BitGrid,
    kernel: &Kernel,
    position: [usize; 3],
    com: &Point3<f64>,
    params: &StabilityParams,
) -> Stability {
    let reach = reach_voxels(params.delta, ground.spec().voxel_size);
    let mut contacts = Vec::new();
    for_each_support(ground, kernel, position, reach, |[gi, gj, _]| {
        contacts.push([gi as i64, gj as i64]);
    });
    stability_from_contacts(ground.spec(), contacts, com, params)
}

/// ST for a stone already rasterized into its own grid `stone` (same grid as `ground`), e.g. to
/// re-check a recorded pose. `ground` must not contain the stone itself.
pub fn stability_of_voxels(
    ground: &BitGrid,
    stone: &BitGrid,
    com: &Point3<f64>,
    params: &StabilityParams,
) -> Stability {
    let [nx, ny, nz] = stone.spec().dims;
    let reach = reach_voxels(params.delta, ground.spec().voxel_size);
    let mut contacts = Vec::new();
    for i in 0..nx {
        for j in 0..ny {
            let mut below = false;
            for k in 0..nz {
                let here = stone.get([i, j, k]);
                if here && !below && touches(ground, [i, j, k], reach) {
                    contacts.push([i as i64, j as i64]);
                }
                below = here;
            }
        }
    }
    stability_from_contacts(ground.spec(), contacts, com, params)
}

/// How many voxels below a stone voxel can hold a support within δ: the gap between the faces of
/// the stone voxel and a support voxel m below is (m − 1)·τ, which must be less than δ.
/// The supports of a stone's kernel at a grid position ([`supports_of_kernel`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Supports {
    /// How many distinct supports carry the stone: placed stones, and the fixed G (ground and
    /// fixed supports) counted as one.
    pub n_supports: usize,
    /// Whether one of them is the fixed G.
    pub fixed: bool,
}

impl Supports {
    /// The stone rests on exactly one placed stone and nothing fixed: balanced on one, with no
    /// joint to cover (the bonding term's case).
    pub fn on_one_stone(&self) -> bool {
        self.n_supports == 1 && !self.fixed
    }
}

/// Which supports carry `kernel` at `position`: for each of ST's contact columns (a bottom voxel
/// of the stone with G within δ below it), the support holding the first G voxel below it
/// ([`DesignSpace::support_label`]). `None` when the space does not track supports.
pub fn supports_of_kernel(
    space: &DesignSpace,
    kernel: &Kernel,
    position: [usize; 3],
    delta: f64,
) -> Option<Supports> {
    let ground = space.ground();
    let reach = reach_voxels(delta, ground.spec().voxel_size);
    let mut labels: Vec<u32> = Vec::new();
    let mut tracked = true;
    for_each_support(ground, kernel, position, reach, |voxel| match space.support_label(voxel) {
        Some(label) if !labels.contains(&label) => labels.push(label),
        Some(_) => {}
        None => tracked = false,
    });
    if !tracked {
        return None;
    }
    Some(Supports { n_supports: labels.len(), fixed: labels.contains(&0) })
}

/// Calls `visit` with the G voxel under each of ST's contact columns of `kernel` at `position`:
/// for every bottom voxel of the stone (a kernel voxel with none below it in its column), the
/// first G voxel within `reach` voxels straight below it, if any.
fn for_each_support(
    ground: &BitGrid,
    kernel: &Kernel,
    position: [usize; 3],
    reach: usize,
    mut visit: impl FnMut([usize; 3]),
) {
    let [kx, ky, kz] = kernel.dims();
    for a in 0..kx {
        for b in 0..ky {
            let (gi, gj) = (position[0] + a, position[1] + b);
            let mut below = false;
            for c in 0..kz {
                let here = kernel.get([a, b, c]);
                if here && !below {
                    let k = position[2] + c;
                    if let Some(m) = (1..=reach.min(k)).find(|&m| ground.get([gi, gj, k - m])) {
                        visit([gi, gj, k - m]);
                    }
                }
                below = here;
            }
        }
    }
}

fn reach_voxels(delta: f64, voxel_size: f64) -> usize {
    let reach = (delta / voxel_size - 1e-9).ceil();
    if reach.is_finite() && reach >= 1.0 { reach as usize } else { 1 }
}

/// True iff some G voxel lies in the `reach` voxels directly below `voxel`.
fn touches(ground: &BitGrid, voxel: [usize; 3], reach: usize) -> bool {
    let [i, j, k] = voxel;
    (1..=reach.min(k)).any(|m| ground.get([i, j, k - m]))
}

fn stability_from_contacts(
    spec: &GridSpec,
    mut contacts: Vec<[i64; 2]>,
    com: &Point3<f64>,
    params: &StabilityParams,
) -> Stability {
    contacts.sort_unstable();
    contacts.dedup();
    let n_contacts = contacts.len();
    let hull = convex_hull(&contacts);
    if hull.len() < 3 {
        return Stability { stable: false, margin: f64::NEG_INFINITY, n_contacts };
    }
    let tau = spec.voxel_size;
    let to_world = |p: [i64; 2]| {
        [spec.origin.x + (p[0] as f64 + 0.5) * tau, spec.origin.y + (p[1] as f64 + 0.5) * tau]
    };
    let polygon: Vec<[f64; 2]> = hull.iter().map(|&p| to_world(p)).collect();
    let margin = signed_distance_to_polygon(&polygon, [com.x, com.y]);
    Stability { stable: margin >= params.alpha, margin, n_contacts }
}

/// Andrew's monotone chain on sorted, distinct integer points: the hull counter-clockwise, without
/// collinear points. Fewer than three points come back when the input spans no area.
pub(crate) fn convex_hull(points: &[[i64; 2]]) -> Vec<[i64; 2]> {
    if points.len() < 3 {
        return points.to_vec();
    }
    let cross = |o: [i64; 2], a: [i64; 2], b: [i64; 2]| {
        (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    };
    let mut hull: Vec<[i64; 2]> = Vec::with_capacity(points.len() * 2);
    for &p in points.iter() {
        while hull.len() >= 2 && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0 {
            hull.pop();
        }
        hull.push(p);
    }
    let lower_len = hull.len() + 1;
    for &p in points.iter().rev().skip(1) {
        while hull.len() >= lower_len && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0 {
            hull.pop();
        }
        hull.push(p);
    }
    hull.pop();
    hull
}

/// Distance from `c` to the boundary of a counter-clockwise convex polygon, positive inside.
pub(crate) fn signed_distance_to_polygon(polygon: &[[f64; 2]], c: [f64; 2]) -> f64 {
    let n = polygon.len();
    let mut inside = true;
    let mut min_line = f64::INFINITY;
    let mut min_segment = f64::INFINITY;
    for idx in 0..n {
        let a = polygon[idx];
        let b = polygon[(idx + 1) % n];
        let (ex, ey) = (b[0] - a[0], b[1] - a[1]);
        let (px, py) = (c[0] - a[0], c[1] - a[1]);
        let len = (ex * ex + ey * ey).sqrt();
        let side = (ex * py - ey * px) / len;
        if side < 0.0 {
            inside = false;
        }
        min_line = min_line.min(side.abs());
        let t = ((px * ex + py * ey) / (len * len)).clamp(0.0, 1.0);
        let (dx, dy) = (px - t * ex, py - t * ey);
        min_segment = min_segment.min((dx * dx + dy * dy).sqrt());
    }
    if inside { min_line } else { -min_segment }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hull_of_square_with_interior_and_collinear_points() {
        let mut points = vec![[0, 0], [2, 0], [1, 0], [2, 2], [0, 2], [1, 1], [0, 1]];
        points.sort_unstable();
        let hull = convex_hull(&points);
        assert_eq!(hull, vec![[0, 0], [2, 0], [2, 2], [0, 2]]);
    }

    #[test]
    fn collinear_points_span_no_hull() {
        let points = vec![[0, 0], [1, 1], [2, 2], [3, 3]];
        assert!(convex_hull(&points).len() < 3);
    }

    #[test]
    fn signed_distance_inside_and_outside_a_square() {
        let square = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]];
        assert!((signed_distance_to_polygon(&square, [0.5, 0.5]) - 0.5).abs() < 1e-12);
        assert!((signed_distance_to_polygon(&square, [0.9, 0.5]) - 0.1).abs() < 1e-12);
        // Outside past a corner the distance is to the corner, not to an edge's line.
        let d = signed_distance_to_polygon(&square, [2.0, 2.0]);
        assert!((d + 2f64.sqrt()).abs() < 1e-12, "{d}");
        assert!((signed_distance_to_polygon(&square, [1.5, 0.5]) + 0.5).abs() < 1e-12);
    }

    #[test]
    fn stability_from_a_hand_made_footprint() {
        let spec = GridSpec { origin: Point3::origin(), voxel_size: 0.01, dims: [10, 10, 10] };
        let params = StabilityParams { delta: 0.01, alpha: 0.005 };
        // Contact columns 0..=4 in x and y: centres span 0.005..0.045 m.
        let contacts: Vec<[i64; 2]> = (0..5).flat_map(|i| (0..5).map(move |j| [i, j])).collect();
        let centre = Point3::new(0.025, 0.025, 0.05);
        let st = stability_from_contacts(&spec, contacts.clone(), &centre, &params);
        assert!(st.stable);
        assert!((st.margin - 0.02).abs() < 1e-12);
        // 1 mm from the hull's edge: inside, but closer than α.
        let near_edge = Point3::new(0.044, 0.025, 0.05);
        let st = stability_from_contacts(&spec, contacts.clone(), &near_edge, &params);
        assert!(!st.stable && st.margin > 0.0);
        let outside = Point3::new(0.06, 0.025, 0.05);
        assert!(!stability_from_contacts(&spec, contacts, &outside, &params).stable);
    }
}
