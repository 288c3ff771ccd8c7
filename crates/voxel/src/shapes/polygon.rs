//! Signed distance to a closed simple 2D polygon.

use nalgebra::Point2;

/// Exact signed distance from `p` to the closed polygon `poly` (negative inside, even-odd rule).
/// A polygon with fewer than 3 vertices has no interior: the distance to its points is returned.
pub(crate) fn polygon_sdf(poly: &[Point2<f64>], p: Point2<f64>) -> f64 {
    let n = poly.len();
    if n == 0 {
        return f64::INFINITY;
    }
    let mut d2 = (p - poly[0]).norm_squared();
    let mut inside = false;
    let mut j = n - 1;
    for i in 0..n {
        visit_edge(poly[j], poly[i], p, &mut d2, &mut inside);
        j = i;
    }
    let d = d2.sqrt();
    if inside && n >= 3 { -d } else { d }
}

/// One edge `a`–`b` of a polygon seen from `p`: the squared distance to it lowers `d2`, and its
/// crossing of the ray from `p` towards +x flips `inside` (the even-odd rule). [`polygon_sdf`]
/// and [`PolygonIndex`] share it, so their distances agree bit for bit.
#[inline]
fn visit_edge(a: Point2<f64>, b: Point2<f64>, p: Point2<f64>, d2: &mut f64, inside: &mut bool) {
    let e = b - a;
    let w = p - a;
    let len2 = e.norm_squared();
    let t = if len2 > 0.0 { (w.dot(&e) / len2).clamp(0.0, 1.0) } else { 0.0 };
    *d2 = d2.min((w - e * t).norm_squared());
    if (a.y > p.y) != (b.y > p.y) {
        let x = a.x + (p.y - a.y) / (b.y - a.y) * (b.x - a.x);
        if p.x < x {
            *inside = !*inside;
        }
    }
}

/// A closed simple polygon with a bounding-box tree over its edges: the same signed distance as
/// [`polygon_sdf`], bit for bit (each edge's distance and crossing are computed as there, and the
/// tree only skips edges that cannot lower the distance or cross the ray), in about log n edge
/// tests instead of n: a round arch's profile has about a hundred edges and its region is queried
/// millions of times by the exact checks.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct PolygonIndex {
    polygon: Vec<Point2<f64>>,
    /// Tree nodes; node 0 is the root.
    nodes: Vec<EdgeNode>,
    /// Edge numbers (edge i runs from vertex i − 1 to vertex i), grouped by leaf.
    edges: Vec<usize>,
}

/// A node of [`PolygonIndex`]'s tree: the box of its edges and either two children or a run of
/// `edges`.
#[derive(Clone, Debug, PartialEq)]
struct EdgeNode {
    lo: Point2<f64>,
    hi: Point2<f64>,
    /// Children (left, right) of an inner node; for a leaf, `None` and `edges[first..end]`.
    children: Option<(usize, usize)>,
    first: usize,
    end: usize,
}

/// The squared distance from `p` to `node`'s box.
fn box_distance2(node: &EdgeNode, p: Point2<f64>) -> f64 {
    let gx = (node.lo.x - p.x).max(p.x - node.hi.x).max(0.0);
    let gy = (node.lo.y - p.y).max(p.y - node.hi.y).max(0.0);
    gx * gx + gy * gy
}

/// Whether the ray from `p` towards +x may cross one of `node`'s edges: an edge is crossed only if
/// its min y ≤ p.y < its max y and p.x lies left of the crossing, which lies within the edge's x
/// range (slackened by a relative 1e-9 against rounding).
fn crossable(node: &EdgeNode, p: Point2<f64>) -> bool {
    p.y >= node.lo.y && p.y < node.hi.y && p.x < node.hi.x + 1e-9 * (1.0 + node.hi.x.abs())
}

/// The most edges in a leaf.
const LEAF_EDGES: usize = 4;

impl PolygonIndex {
    /// Indexes `polygon` (vertices in order, closed implicitly).
    pub(crate) fn new(polygon: Vec<Point2<f64>>) -> PolygonIndex {
        let n = polygon.len();
        let mut index = PolygonIndex { polygon, nodes: Vec::new(), edges: (0..n).collect() };
        if n > 0 {
            index.build(0, n);
        }
        index
    }

    /// The polygon's vertices.
    pub(crate) fn polygon(&self) -> &[Point2<f64>] {
        &self.polygon
    }

    /// The ends (a, b) of edge `i`: from vertex i − 1 to vertex i, as [`polygon_sdf`] walks them.
    fn edge(&self, i: usize) -> (Point2<f64>, Point2<f64>) {
        let n = self.polygon.len();
        (self.polygon[(i + n - 1) % n], self.polygon[i])
    }

    /// Builds the node over `edges[first..end]` and returns its number.
    fn build(&mut self, first: usize, end: usize) -> usize {
        let (mut lo, mut hi) = (
            Point2::new(f64::INFINITY, f64::INFINITY),
            Point2::new(f64::NEG_INFINITY, f64::NEG_INFINITY),
        );
        for &i in &self.edges[first..end] {
            let (a, b) = self.edge(i);
            lo = lo.inf(&a).inf(&b);
            hi = hi.sup(&a).sup(&b);
        }
        let node = self.nodes.len();
        self.nodes.push(EdgeNode { lo, hi, children: None, first, end });
        if end - first > LEAF_EDGES {
            // Split at the median of the edges' midpoints along the box's longer side.
            let axis = usize::from(hi.y - lo.y > hi.x - lo.x);
            let mid = |i: usize| {
                let (a, b) = self.edge(i);
                a[axis] + b[axis]
            };
            let mut run: Vec<usize> = self.edges[first..end].to_vec();
            run.sort_by(|&i, &j| mid(i).total_cmp(&mid(j)).then(i.cmp(&j)));
            self.edges[first..end].copy_from_slice(&run);
            let half = first + (end - first) / 2;
            let left = self.build(first, half);
            let right = self.build(half, end);
            self.nodes[node].children = Some((left, right));
        }
        node
    }

    /// Whether `node`'s edges may come nearer to `p` than `d2` (squared): its box's squared
    /// distance, a lower bound of theirs, is not beyond it (slackened by a relative 1e-9 against
    /// rounding, so an edge is skipped only when it surely cannot win).
    fn near(&self, node: &EdgeNode, p: Point2<f64>, d2: f64) -> bool {
        box_distance2(node, p) * (1.0 - 1e-9) <= d2
    }

    /// Exact signed distance from `p` to the polygon, equal to `polygon_sdf(polygon, p)`.
    pub(crate) fn sdf(&self, p: Point2<f64>) -> f64 {
        let n = self.polygon.len();
        if n == 0 {
            return f64::INFINITY;
        }
        let mut d2 = (p - self.polygon[0]).norm_squared();
        let mut inside = false;
        // The tree is balanced, so its depth is about log2(n / LEAF_EDGES): 64 levels hold any
        // polygon that fits in memory.
        let mut stack = [0usize; 64];
        let mut top = 1;
        while top > 0 {
            top -= 1;
            let node = &self.nodes[stack[top]];
            if !self.near(node, p, d2) && !crossable(node, p) {
                continue;
            }
            match node.children {
                Some((left, right)) => {
                    // The nearer child first, so that the farther one is more often skipped.
                    let (first, second) = if box_distance2(&self.nodes[left], p)
                        <= box_distance2(&self.nodes[right], p)
                    {
                        (left, right)
                    } else {
                        (right, left)
                    };
                    stack[top] = second;
                    stack[top + 1] = first;
                    top += 2;
                }
                None => {
                    for &i in &self.edges[node.first..node.end] {
                        let (a, b) = self.edge(i);
                        visit_edge(a, b, p, &mut d2, &mut inside);
                    }
                }
            }
        }
        let d = d2.sqrt();
        if inside && n >= 3 { -d } else { d }
    }
}

/// Bounding box of a polygon: (min, max).
pub(crate) fn polygon_bounds(poly: &[Point2<f64>]) -> (Point2<f64>, Point2<f64>) {
    let mut lo = Point2::new(f64::INFINITY, f64::INFINITY);
    let mut hi = Point2::new(f64::NEG_INFINITY, f64::NEG_INFINITY);
    for p in poly {
        lo = lo.inf(p);
        hi = hi.sup(p);
    }
    (lo, hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unit_square() {
        let sq = [
            Point2::new(0.0, 0.0),
            Point2::new(1.0, 0.0),
            Point2::new(1.0, 1.0),
            Point2::new(0.0, 1.0),
        ];
        assert!((polygon_sdf(&sq, Point2::new(0.5, 0.5)) + 0.5).abs() < 1e-12);
        assert!((polygon_sdf(&sq, Point2::new(2.0, 0.5)) - 1.0).abs() < 1e-12);
        assert!((polygon_sdf(&sq, Point2::new(2.0, 2.0)) - 2f64.sqrt()).abs() < 1e-12);
        assert!((polygon_sdf(&sq, Point2::new(0.25, 0.9)) + 0.1).abs() < 1e-12);
    }

    /// A deterministic sequence in [0, 1) (splitmix64).
    fn uniform(state: &mut u64) -> f64 {
        *state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = *state;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        (z ^ (z >> 31)) as f64 / 2f64.powi(64)
    }

    #[test]
    fn the_index_gives_the_linear_distance_bit_for_bit() {
        // A round arch's opening (a 96-gon arc closed below the ground), a triangle, a square
        // and a star (not convex): at random points around each, on its vertices and on the
        // horizontal lines through them (where the crossing rule's half-open test decides), the
        // indexed distance equals the linear one exactly.
        let arc: Vec<Point2<f64>> = std::iter::once(Point2::new(0.4, -0.02))
            .chain((0..=96).map(|i| {
                let a = std::f64::consts::PI * f64::from(i) / 96.0;
                Point2::new(0.4 * a.cos(), 0.4 * a.sin())
            }))
            .chain(std::iter::once(Point2::new(-0.4, -0.02)))
            .collect();
        let triangle = vec![Point2::new(0.4, 0.0), Point2::new(0.0, 0.7), Point2::new(-0.4, 0.0)];
        let square = vec![
            Point2::new(0.0, 0.0),
            Point2::new(1.0, 0.0),
            Point2::new(1.0, 1.0),
            Point2::new(0.0, 1.0),
        ];
        let star: Vec<Point2<f64>> = (0..14)
            .map(|i| {
                let a = std::f64::consts::TAU * f64::from(i) / 14.0;
                let r = if i % 2 == 0 { 0.5 } else { 0.2 };
                Point2::new(r * a.cos(), r * a.sin())
            })
            .collect();
        let mut state = 7;
        for polygon in [arc, triangle, square, star] {
            let index = PolygonIndex::new(polygon.clone());
            let (lo, hi) = polygon_bounds(&polygon);
            let mut points: Vec<Point2<f64>> = (0..20_000)
                .map(|_| {
                    let u = uniform(&mut state) * 1.4 - 0.2;
                    let v = uniform(&mut state) * 1.4 - 0.2;
                    Point2::new(lo.x + u * (hi.x - lo.x), lo.y + v * (hi.y - lo.y))
                })
                .collect();
            for q in &polygon {
                points.push(*q);
                for u in [-0.3, 0.0, 0.1, 0.5, 1.2] {
                    points.push(Point2::new(lo.x + u * (hi.x - lo.x), q.y));
                }
            }
            let mut inside = 0;
            for p in points {
                let (want, got) = (polygon_sdf(&polygon, p), index.sdf(p));
                assert_eq!(want.to_bits(), got.to_bits(), "{p:?}: {want} vs {got}");
                inside += usize::from(want < 0.0);
            }
            assert!(inside > 1000, "{inside}");
        }
        assert_eq!(PolygonIndex::new(Vec::new()).sdf(Point2::new(0.0, 0.0)), f64::INFINITY);
    }
}
