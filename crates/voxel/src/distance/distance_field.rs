//! Exact Euclidean distance transform.

use rayon::prelude::*;

use crate::{BitGrid, FieldGrid, GridSpec};

/// "No site" marker for squared distances (voxel units²).
const NONE: i64 = i64::MAX;

/// The exact Euclidean distance field of `bits`: `D(v) = τ · min over set voxels w of ‖v − w‖`
/// (metres, τ the voxel size), measured between voxel centres; 0 on set voxels and
/// `f32::INFINITY` everywhere when no voxel is set.
///
/// Separable Felzenszwalb–Huttenlocher lower-envelope passes along z, y and x on exact integer
/// squared distances; each value is rounded to `f32` once at the end. Parallel over lines with
/// rayon; the result does not depend on the thread count.
pub fn distance_field(bits: &BitGrid) -> FieldGrid {
    let spec = *bits.spec();
    let [nx, ny, nz] = spec.dims;
    if bits.is_empty() {
        return FieldGrid::new(spec, f32::INFINITY);
    }
    let plane = ny * nz;
    // Products in the envelope are at most ~ 3·m²·2m for m the longest axis.
    let m = nx.max(ny).max(nz) as u128;
    let wide = 6 * m * m * m >= 1 << 62;
    // Pass 1, along z: squared distance to the nearest set voxel in the column.
    let mut d2 = vec![NONE; nx * ny * nz];
    d2.par_chunks_mut(nz).enumerate().for_each(|(col, out)| {
        let words = bits.column(col / ny, col % ny);
        let on = |k: usize| (words[k / 64] >> (k % 64)) & 1 == 1;
        let mut last: Option<usize> = None;
        for (k, o) in out.iter_mut().enumerate() {
            if on(k) {
                last = Some(k);
            }
            if let Some(l) = last {
                let d = (k - l) as i64;
                *o = d * d;
            }
        }
        let mut next: Option<usize> = None;
        for (k, o) in out.iter_mut().enumerate().rev() {
            if on(k) {
                next = Some(k);
            }
            if let Some(n) = next {
                let d = (n - k) as i64;
                *o = (*o).min(d * d);
            }
        }
    });
    // Pass 2, along y: within each x-plane, lines over j for each k.
    d2.par_chunks_mut(plane).for_each_init(
        || Scratch::new(ny.max(nx), wide),
        |s, p| {
            for k in 0..nz {
                for j in 0..ny {
                    s.f[j] = p[j * nz + k];
                }
                s.envelope(ny);
                for j in 0..ny {
                    p[j * nz + k] = s.out[j];
                }
            }
        },
    );
    // Pass 3, along x: per y-slab, gather (i, k), transform, then scatter.
    let slabs: Vec<Vec<i64>> = (0..ny)
        .into_par_iter()
        .map_init(
            || Scratch::new(ny.max(nx), wide),
            |s, j| {
                let mut slab = vec![0i64; nx * nz];
                for i in 0..nx {
                    slab[i * nz..(i + 1) * nz].copy_from_slice(&d2[i * plane + j * nz..][..nz]);
                }
                for k in 0..nz {
                    for i in 0..nx {
                        s.f[i] = slab[i * nz + k];
                    }
                    s.envelope(nx);
                    for i in 0..nx {
                        slab[i * nz + k] = s.out[i];
                    }
                }
                slab
            },
        )
        .collect();
    let tau = spec.voxel_size;
    let mut values = vec![0f32; nx * ny * nz];
    values.par_chunks_mut(plane).enumerate().for_each(|(i, p)| {
        for (j, slab) in slabs.iter().enumerate() {
            for k in 0..nz {
                let q = slab[i * nz + k];
                p[j * nz + k] =
                    if q == NONE { f32::INFINITY } else { (tau * (q as f64).sqrt()) as f32 };
            }
        }
    });
    FieldGrid::from_values(spec, values)
}

/// Updates `field`, the distance field of a set G ([`distance_field`]), to that of G ∪ `added`,
/// exactly as recomputing it would (value for value), in a window around the added voxels.
///
/// The distance to a union is the smaller of the two distances, and `added`'s own distance
/// field is computed in a box around its voxels, grown until no voxel outside can be nearer to
/// `added` than to G: if a voxel v outside the box were, the segment from v to its nearest added
/// voxel would cross a face of the box at a point u nearer to `added` than to G as well (both
/// distances are 1-Lipschitz), and the face's nearest voxel centre w lies within `√2/2 τ` of u, so
/// `D_added(w) − D_G(w) < √2 τ`. The box is grown on every face (not on the grid's own faces,
/// which no such segment crosses) where some voxel has `D_added − D_G < 1.5 τ`, doubling its
/// margin each time, up to the whole grid.
///
/// Returns the window, `[start, end)` per axis, outside which no value changed (it holds every
/// voxel of `added`); `None` when `added` is empty (nothing changed).
///
/// # Panics
/// If `field` and `added` are on different grids.
pub fn update_distance_field(
    field: &mut FieldGrid,
    added: &BitGrid,
) -> Option<([usize; 3], [usize; 3])> {
    let spec = *added.spec();
    assert_eq!(field.spec(), &spec, "update_distance_field needs one grid");
    let dims = spec.dims;
    let (lo, hi) = bounds(added)?;
    let tau = spec.voxel_size;
    let need = 1.5 * tau;
    // The box [start, end) per axis, and its margin on each face.
    let mut margin = [[2usize; 2]; 3];
    loop {
        let start: [usize; 3] = std::array::from_fn(|a| lo[a].saturating_sub(margin[a][0]));
        let end: [usize; 3] = std::array::from_fn(|a| (hi[a] + 1 + margin[a][1]).min(dims[a]));
        let sub_dims: [usize; 3] = std::array::from_fn(|a| end[a] - start[a]);
        // A box of a valid grid is a valid grid.
        let sub_spec = GridSpec { origin: spec.min_corner(start), voxel_size: tau, dims: sub_dims };
        let mut sub = BitGrid::new(sub_spec);
        for [i, j, k] in added.iter_ones() {
            sub.set([i - start[0], j - start[1], k - start[2]], true);
        }
        let own = distance_field(&sub);
        // Whether some voxel of the box's face (axis `a`, low or high side) fails the test.
        let fails = |a: usize, side: usize| {
            let at_grid = if side == 0 { start[a] == 0 } else { end[a] == dims[a] };
            if at_grid {
                return false;
            }
            let layer = if side == 0 { 0 } else { sub_dims[a] - 1 };
            let (b, c) = ((a + 1) % 3, (a + 2) % 3);
            (0..sub_dims[b]).any(|u| {
                (0..sub_dims[c]).any(|v| {
                    let mut idx = [0usize; 3];
                    idx[a] = layer;
                    idx[b] = u;
                    idx[c] = v;
                    let near_added = f64::from(own.values()[sub_spec.linear(idx)]);
                    let global = [idx[0] + start[0], idx[1] + start[1], idx[2] + start[2]];
                    let near_g = f64::from(field.values()[spec.linear(global)]);
                    near_added - near_g < need
                })
            })
        };
        let mut grew = false;
        for (a, margins) in margin.iter_mut().enumerate() {
            for (side, m) in margins.iter_mut().enumerate() {
                if fails(a, side) {
                    *m *= 2;
                    grew = true;
                }
            }
        }
        if grew {
            continue;
        }
        let [_, sy, sz] = sub_dims;
        let [_, ny, nz] = dims;
        let values = field.values_mut();
        for i in 0..sub_dims[0] {
            for j in 0..sy {
                let from = &own.values()[(i * sy + j) * sz..][..sz];
                let to = &mut values[((i + start[0]) * ny + j + start[1]) * nz + start[2]..][..sz];
                for (t, &f) in to.iter_mut().zip(from) {
                    *t = t.min(f);
                }
            }
        }
        return Some((start, end));
    }
}

/// The smallest and largest index per axis of the set voxels, if any.
fn bounds(bits: &BitGrid) -> Option<([usize; 3], [usize; 3])> {
    let mut found: Option<([usize; 3], [usize; 3])> = None;
    for idx in bits.iter_ones() {
        let (lo, hi) = found.get_or_insert((idx, idx));
        for a in 0..3 {
            lo[a] = lo[a].min(idx[a]);
            hi[a] = hi[a].max(idx[a]);
        }
    }
    found
}

/// Buffers of one 1D lower-envelope transform.
struct Scratch {
    f: Vec<i64>,
    out: Vec<i64>,
    v: Vec<usize>,
    g: Vec<i64>,
    /// Whether the intersection products may overflow i64 (only for axes of ~2^19 voxels).
    wide: bool,
}

impl Scratch {
    fn new(n: usize, wide: bool) -> Self {
        Self { f: vec![0; n], out: vec![0; n], v: vec![0; n], g: vec![0; n], wide }
    }

    /// `out[q] = min_p (q − p)² + f[p]` over the first `n` entries (sites with `f = NONE` are
    /// skipped; `out = NONE` when there is none).
    fn envelope(&mut self, n: usize) {
        if self.wide { self.envelope_with::<true>(n) } else { self.envelope_with::<false>(n) }
    }

    fn envelope_with<const WIDE: bool>(&mut self, n: usize) {
        let f = &self.f[..n];
        if f.iter().all(|&x| x == 0) {
            // Every voxel of the line is a site (inside the set).
            self.out[..n].fill(0);
            return;
        }
        // g[q] = f[q] + q² for the sites: parabola p at q is q² − 2qp + g[p].
        for (q, (gq, &fq)) in self.g.iter_mut().zip(f).enumerate() {
            *gq = if fq == NONE { NONE } else { fq + (q * q) as i64 };
        }
        let g = &self.g[..n];
        let v = &mut self.v;
        // Parabola q hides the envelope's last parabola b (after a) iff their intersection
        // s(b, q) ≤ s(a, b), with s(p, q) = (g[q] − g[p]) / (2(q − p)); compared by
        // cross-multiplication, exactly.
        let hides = |a: usize, b: usize, q: usize| -> bool {
            let (nbq, nab) = (g[q] - g[b], g[b] - g[a]);
            if WIDE {
                i128::from(nbq) * (b - a) as i128 <= i128::from(nab) * (q - b) as i128
            } else {
                nbq * (b - a) as i64 <= nab * (q - b) as i64
            }
        };
        let mut m = 0usize;
        for (q, &gq) in g.iter().enumerate() {
            if gq == NONE {
                continue;
            }
            while m >= 2 && hides(v[m - 2], v[m - 1], q) {
                m -= 1;
            }
            v[m] = q;
            m += 1;
        }
        let out = &mut self.out[..n];
        if m == 0 {
            out.fill(NONE);
            return;
        }
        let mut c = 0usize;
        for (q, o) in out.iter_mut().enumerate() {
            // The minimising parabola moves right monotonically: b = v[c+1] is at least as low
            // as a = v[c] at q iff g[b] − g[a] ≤ 2q(b − a).
            while c + 1 < m {
                let (a, b) = (v[c], v[c + 1]);
                let lower = if WIDE {
                    i128::from(g[b] - g[a]) <= 2 * q as i128 * (b - a) as i128
                } else {
                    g[b] - g[a] <= 2 * (q * (b - a)) as i64
                };
                if !lower {
                    break;
                }
                c += 1;
            }
            let d = q as i64 - v[c] as i64;
            *o = d * d + f[v[c]];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::GridSpec;
    use nalgebra::Point3;
    use proptest::prelude::*;

    fn brute(bits: &BitGrid) -> Vec<f32> {
        let spec = bits.spec();
        let ones: Vec<_> = bits.iter_ones().collect();
        let [nx, ny, nz] = spec.dims;
        let mut out = Vec::new();
        for i in 0..nx {
            for j in 0..ny {
                for k in 0..nz {
                    let best = ones
                        .iter()
                        .map(|w| {
                            let d = |a: usize, b: usize| (a as i64 - b as i64).pow(2);
                            d(i, w[0]) + d(j, w[1]) + d(k, w[2])
                        })
                        .min();
                    out.push(match best {
                        Some(q) => (spec.voxel_size * (q as f64).sqrt()) as f32,
                        None => f32::INFINITY,
                    });
                }
            }
        }
        out
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        #[test]
        fn equals_brute_force(
            dims in (1usize..9, 1usize..9, 1usize..80),
            density in 0.0f64..0.2,
            seed in any::<u64>(),
        ) {
            let spec = GridSpec::new(Point3::new(0.1, 0.2, 0.3), 0.01, [dims.0, dims.1, dims.2]).unwrap();
            let mut g = BitGrid::new(spec);
            let mut x = seed | 1;
            for i in 0..dims.0 { for j in 0..dims.1 { for k in 0..dims.2 {
                x ^= x << 13; x ^= x >> 7; x ^= x << 17;
                if (x % 10_000) as f64 / 10_000.0 < density { g.set([i, j, k], true); }
            }}}
            let d = distance_field(&g);
            prop_assert_eq!(d.values(), &brute(&g)[..]);
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(96))]
        /// The windowed update equals the full transform of the union, value for value: random
        /// sets G (empty included) and random added blobs, some touching the grid's faces.
        #[test]
        fn an_update_equals_the_transform_of_the_union(
            dims in (1usize..24, 1usize..24, 1usize..70),
            density in prop_oneof![Just(0.0), 0.0f64..0.03],
            blob in (0usize..24, 0usize..24, 0usize..70, 1usize..6, 1usize..6, 1usize..9),
            seed in any::<u64>(),
        ) {
            let spec = GridSpec::new(Point3::new(0.1, -0.2, 0.3), 0.01, [dims.0, dims.1, dims.2]).unwrap();
            let mut g = BitGrid::new(spec);
            let mut x = seed | 1;
            for i in 0..dims.0 { for j in 0..dims.1 { for k in 0..dims.2 {
                x ^= x << 13; x ^= x >> 7; x ^= x << 17;
                if (x % 10_000) as f64 / 10_000.0 < density { g.set([i, j, k], true); }
            }}}
            let mut added = BitGrid::new(spec);
            let (bi, bj, bk) = (blob.0 % dims.0, blob.1 % dims.1, blob.2 % dims.2);
            for i in bi..(bi + blob.3).min(dims.0) { for j in bj..(bj + blob.4).min(dims.1) {
                for k in bk..(bk + blob.5).min(dims.2) {
                    x ^= x << 13; x ^= x >> 7; x ^= x << 17;
                    if x % 4 != 0 { added.set([i, j, k], true); }
                }
            }}
            let mut field = distance_field(&g);
            let before = field.clone();
            let window = update_distance_field(&mut field, &added);
            g.or_assign(&added);
            let full = distance_field(&g);
            prop_assert_eq!(field.values(), full.values());
            // The window holds every added voxel and every value that changed.
            let inside = |v: [usize; 3], (start, end): ([usize; 3], [usize; 3])| {
                (0..3).all(|a| start[a] <= v[a] && v[a] < end[a])
            };
            match window {
                None => prop_assert!(added.is_empty()),
                Some(w) => {
                    prop_assert!(added.iter_ones().all(|v| inside(v, w)));
                    for i in 0..dims.0 { for j in 0..dims.1 { for k in 0..dims.2 {
                        if field.get([i, j, k]) != before.get([i, j, k]) {
                            prop_assert!(inside([i, j, k], w), "{:?} changed outside {:?}", [i, j, k], w);
                        }
                    }}}
                }
            }
        }
    }

    /// A stone placed on a floor in a tall grid: the window reaches the top (every voxel above
    /// the stone is nearer to it than to the floor) and stops short of the far sides.
    #[test]
    fn an_update_over_a_floor_equals_the_full_transform() {
        let spec = GridSpec::new(Point3::origin(), 0.01, [60, 50, 40]).unwrap();
        let mut g = BitGrid::new(spec);
        for i in 0..60 {
            for j in 0..50 {
                g.set([i, j, 0], true);
            }
        }
        let mut added = BitGrid::new(spec);
        for i in 20..30 {
            for j in 10..18 {
                for k in 1..6 {
                    added.set([i, j, k], true);
                }
            }
        }
        let mut field = distance_field(&g);
        update_distance_field(&mut field, &added);
        g.or_assign(&added);
        assert_eq!(field.values(), distance_field(&g).values());
        assert_eq!(field.get([25, 14, 39]), (0.01 * 34.0f64) as f32);
    }

    #[test]
    fn empty_and_single() {
        let spec = GridSpec::new(Point3::origin(), 0.5, [3, 4, 5]).unwrap();
        let g = BitGrid::new(spec);
        assert!(distance_field(&g).values().iter().all(|v| v.is_infinite()));
        let mut g = BitGrid::new(spec);
        g.set([0, 0, 0], true);
        let d = distance_field(&g);
        assert_eq!(d.get([0, 0, 0]), 0.0);
        assert_eq!(d.get([2, 3, 4]), (0.5 * 29f64.sqrt()) as f32);
    }
}
