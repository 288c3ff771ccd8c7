//! Stones of the wrong size: too large for the structure, too small for the voxel, or in other
//! units than the rest of their stock.
//!
//! A stock in centimetres loaded as metres is 100 times too large: its stones are metres across
//! and their kernels take gigabytes. [`LoadedStock::refuse_misfits`] refuses, when the stock
//! loads, every stone that cannot fit the structure in any orientation or that is only a couple
//! of voxels across, with the unit scale that would make it a sensible size;
//! [`LoadedStock::size_outliers`] names the stones whose size is far from the stock's median.

use std::path::PathBuf;

use nalgebra::Vector3;

use super::error::{LoadProblem, StoneLoadError};
use super::load::LoadedStock;
use crate::stone::{Stone, StoneId};
use crate::structure::{DomeParams, Structure};

/// A stone whose largest dimension is below this many voxels is refused: its kernel is a handful
/// of voxels, with no shape left for the placement to use.
pub const MIN_STONE_VOXELS: f64 = 2.0;

/// A stone whose largest dimension differs from the stock's median by more than this factor, up
/// or down, is named by [`LoadedStock::size_outliers`].
pub const SIZE_OUTLIER_FACTOR: f64 = 20.0;

/// What every stone of a stock must fit: the stacking region's bounding box and the voxel size.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SizeLimits {
    /// The structure's kind, for messages ("wall", "arch", "dome segment").
    pub kind: &'static str,
    /// Edge lengths of the box a stone must fit in, metres.
    pub extents: Vector3<f64>,
    /// The voxel size τ, metres.
    pub voxel_size: f64,
}

impl SizeLimits {
    /// The limits of a structure: its design grid's box (the stacking region with one voxel of
    /// margin) and its voxel size.
    #[must_use]
    pub fn of_structure(structure: &Structure) -> SizeLimits {
        let spec = structure.space.spec();
        let dims = spec.dims.map(|d| d as f64 * spec.voxel_size);
        SizeLimits {
            kind: structure.kind,
            extents: Vector3::new(dims[0], dims[1], dims[2]),
            voxel_size: spec.voxel_size,
        }
    }

    /// The limits of a dome: one segment's stacking region, `segment_width + 2·extension` by
    /// `segment_height + 2·extension` along the shell and `thickness` across it, where every
    /// stone is planned.
    #[must_use]
    pub fn of_dome(params: &DomeParams) -> SizeLimits {
        SizeLimits {
            kind: "dome segment",
            extents: Vector3::new(
                params.segment_width + 2.0 * params.extension,
                params.segment_height + 2.0 * params.extension,
                params.thickness,
            ),
            voxel_size: params.voxel_size,
        }
    }

    /// Why `stone` cannot be planned within these limits, if it cannot (file units at `scale`):
    ///
    /// * **too large** when its largest dimension (a lower bound of its diameter) exceeds the
    ///   box's diagonal, or when a lower bound of its smallest width, `2V/S` (volume over half the
    ///   surface area: a convex body of width w has a projection of area at most S/2 and
    ///   `V ≤ w·S/2`, and a stone's hull has no more area and no less volume than the stone),
    ///   exceeds the box's smallest edge: in no orientation does it fit in the box;
    /// * **too small** when its largest dimension is under [`MIN_STONE_VOXELS`] voxels.
    #[must_use]
    pub fn problem(&self, stone: &Stone) -> Option<SizeProblem> {
        let size = stone.largest_dimension();
        let min_width = 2.0 * stone.volume() / surface_area(stone);
        let e = self.extents;
        let suggested_scale = self.suggested_scale(stone.scale, size);
        if size > e.norm() || min_width > e.min() {
            return Some(SizeProblem::TooLarge {
                size,
                kind: self.kind,
                extents: e,
                suggested_scale,
            });
        }
        if size < MIN_STONE_VOXELS * self.voxel_size {
            return Some(SizeProblem::TooSmall {
                size,
                voxel_size: self.voxel_size,
                suggested_scale,
            });
        }
        None
    }

    /// The unit scale, `scale` times a power of ten, that brings a stone `size` metres across
    /// nearest (in ratio) to the geometric mean of four voxels and the box's smallest edge: the
    /// middle of the sizes this structure is built from. `None` when that is `scale` itself.
    #[must_use]
    pub fn suggested_scale(&self, scale: f64, size: f64) -> Option<f64> {
        let target = (4.0 * self.voxel_size * self.extents.min().max(4.0 * self.voxel_size)).sqrt();
        let power = (target / size).log10().round();
        if !power.is_finite() || power == 0.0 {
            return None;
        }
        // Rounded to six significant digits: 0.01, not 0.010000000000000002.
        format!("{:.5e}", scale * 10f64.powf(power)).parse().ok()
    }
}

/// The surface area of a stone's mesh, square metres.
fn surface_area(stone: &Stone) -> f64 {
    let v = stone.mesh.vertices();
    stone
        .mesh
        .triangles()
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| v[i as usize]);
            0.5 * (b - a).cross(&(c - a)).norm()
        })
        .sum()
}

/// The name of a unit scale that is a common length unit ("centimetres" for 0.01).
#[must_use]
pub fn unit_name(scale: f64) -> Option<&'static str> {
    [
        (1e-6, "micrometres"),
        (1e-3, "millimetres"),
        (1e-2, "centimetres"),
        (1e-1, "decimetres"),
        (1.0, "metres"),
        (1e3, "kilometres"),
        (0.0254, "inches"),
        (0.3048, "feet"),
    ]
    .iter()
    .find(|(s, _)| ((scale / s) - 1.0).abs() < 1e-9)
    .map(|&(_, name)| name)
}

/// Why a stone's size rules it out (see [`SizeLimits::problem`]). `Display` is one line.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SizeProblem {
    /// The stone fits the structure in no orientation.
    #[error(
        "stone is {size:.3} m across, too large for the {kind} ({:.3} × {:.3} × {:.3} m) in any \
         orientation{}",
        extents.x,
        extents.y,
        extents.z,
        units_hint(*suggested_scale)
    )]
    TooLarge {
        /// The stone's largest dimension, metres.
        size: f64,
        /// The structure's kind.
        kind: &'static str,
        /// The box it must fit in, metres.
        extents: Vector3<f64>,
        /// A unit scale that would make the stone a sensible size ([`SizeLimits::suggested_scale`]).
        suggested_scale: Option<f64>,
    },
    /// The stone is only a couple of voxels across.
    #[error(
        "stone is {size:.3e} m across, under {MIN_STONE_VOXELS} voxels of {voxel_size} m{}",
        units_hint(*suggested_scale)
    )]
    TooSmall {
        /// The stone's largest dimension, metres.
        size: f64,
        /// The voxel size, metres.
        voxel_size: f64,
        /// A unit scale that would make the stone a sensible size.
        suggested_scale: Option<f64>,
    },
}

impl SizeProblem {
    /// The unit scale that would make the stone a sensible size, if any.
    #[must_use]
    pub fn suggested_scale(&self) -> Option<f64> {
        match self {
            SizeProblem::TooLarge { suggested_scale, .. }
            | SizeProblem::TooSmall { suggested_scale, .. } => *suggested_scale,
        }
    }
}

/// ": are the units centimetres (scale 0.01)?" for a suggested scale.
fn units_hint(suggested: Option<f64>) -> String {
    match suggested {
        Some(scale) => match unit_name(scale) {
            Some(unit) => format!(": are the units {unit} (scale {scale})?"),
            None => format!(": is the unit scale off (scale {scale} would fit)?"),
        },
        None => String::new(),
    }
}

/// A stone much larger or smaller than the rest of its stock ([`LoadedStock::size_outliers`]).
/// `Display` is one line naming the file.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error(
    "{}: {size:.4} m across, {:.0}× {} than the stock's median stone ({median:.4} m): is it in \
     other units than the rest?",
    .path.display(),
    if size > median { size / median } else { median / size },
    if size > median { "larger" } else { "smaller" }
)]
pub struct SizeOutlier {
    /// The stone's file.
    pub path: PathBuf,
    /// Its id in the stock.
    pub stone: StoneId,
    /// Its largest dimension, metres.
    pub size: f64,
    /// The stock's median largest dimension, metres.
    pub median: f64,
}

impl LoadedStock {
    /// Moves every stone that `limits` rule out ([`SizeLimits::problem`]) to
    /// [`LoadedStock::rejected`] (kept in file path order) and renumbers the rest, so that
    /// `stones[k].id == StoneId(k)` still holds. Returns how many were refused.
    pub fn refuse_misfits(&mut self, limits: &SizeLimits) -> usize {
        let before = self.stones.len();
        let mut kept = Vec::with_capacity(before);
        for stone in std::mem::take(&mut self.stones) {
            match limits.problem(&stone) {
                Some(problem) => self.rejected.push(StoneLoadError {
                    path: stone.source.clone(),
                    problem: LoadProblem::Size(problem),
                }),
                None => kept.push(stone),
            }
        }
        for (k, stone) in kept.iter_mut().enumerate() {
            stone.id = StoneId(k as u32);
        }
        self.stones = kept;
        self.rejected.sort_by(|a, b| a.path.cmp(&b.path));
        before - self.stones.len()
    }

    /// The stones whose largest dimension differs from the stock's median by more than
    /// [`SIZE_OUTLIER_FACTOR`], up or down: a stock that mixes units (some scans in centimetres,
    /// some in metres) has them. In stone order.
    #[must_use]
    pub fn size_outliers(&self) -> Vec<SizeOutlier> {
        let mut sizes: Vec<f64> = self.stones.iter().map(Stone::largest_dimension).collect();
        if sizes.len() < 2 {
            return Vec::new();
        }
        sizes.sort_by(f64::total_cmp);
        let mid = sizes.len() / 2;
        let median =
            if sizes.len() % 2 == 1 { sizes[mid] } else { 0.5 * (sizes[mid - 1] + sizes[mid]) };
        self.stones
            .iter()
            .filter(|s| {
                let size = s.largest_dimension();
                size > median * SIZE_OUTLIER_FACTOR || size * SIZE_OUTLIER_FACTOR < median
            })
            .map(|s| SizeOutlier {
                path: s.source.clone(),
                stone: s.id,
                size: s.largest_dimension(),
                median,
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::fixtures::box_mesh;
    use crate::structure::{WallParams, wall};

    fn box_stone(k: u32, size: [f64; 3], scale: f64) -> Stone {
        Stone::from_mesh(
            StoneId(k),
            format!("b{k}"),
            format!("stones/b{k:02}.ply").into(),
            scale,
            box_mesh([0.0; 3], size),
        )
        .expect("a box")
    }

    /// The default wall, 1.2 × 0.3 × 1.0 m; its grid is one voxel larger on every side.
    fn wall_limits() -> SizeLimits {
        let params = WallParams { length: 1.2, width: 0.3, height: 1.0, layer_height: None };
        SizeLimits::of_structure(&wall(&params, 0.01).expect("a wall"))
    }

    #[test]
    fn limits_of_a_wall_are_its_grid() {
        let limits = wall_limits();
        assert_eq!(limits.kind, "wall");
        assert!((limits.extents - Vector3::new(1.22, 0.32, 1.02)).norm() < 1e-9, "{limits:?}");
        assert_eq!(limits.voxel_size, 0.01);
    }

    #[test]
    fn the_size_bounds_refuse_what_cannot_fit_and_keep_what_can() {
        let limits = wall_limits();
        // A 20 cm stone is fine.
        assert_eq!(limits.problem(&box_stone(0, [0.2, 0.1, 0.08], 1.0)), None);
        // A slab 1.2 m long but 5 cm thick lies in the wall's length: it fits.
        assert_eq!(limits.problem(&box_stone(0, [1.2, 0.25, 0.05], 1.0)), None);
        // 1.7 m long: longer than the grid's diagonal √(1.22² + 0.32² + 1.02²) = 1.622 m.
        let long = limits.problem(&box_stone(0, [1.7, 0.1, 0.05], 1.0));
        assert!(matches!(long, Some(SizeProblem::TooLarge { .. })), "{long:?}");
        // A 0.6 m cube: its smallest width, 0.6 m ≥ 2V/S = 0.2 m, is wider than the wall (0.32 m)
        // only by the exact width; the bound 2V/S = 0.2 keeps it (it fails later, in the search).
        assert_eq!(limits.problem(&box_stone(0, [0.6, 0.6, 0.6], 1.0)), None);
        // A 1.2 m cube: 2V/S = 0.4 m > 0.32 m.
        let cube = limits.problem(&box_stone(0, [1.2, 1.2, 1.2], 1.0));
        assert!(matches!(cube, Some(SizeProblem::TooLarge { .. })), "{cube:?}");
        // Under two voxels (2 cm) across.
        let tiny = limits.problem(&box_stone(0, [0.015, 0.01, 0.01], 1.0));
        assert!(matches!(tiny, Some(SizeProblem::TooSmall { .. })), "{tiny:?}");
        assert_eq!(limits.problem(&box_stone(0, [0.025, 0.01, 0.01], 1.0)), None);
    }

    #[test]
    fn one_outlier_vertex_makes_a_stone_too_large() {
        // A 0.2 × 0.1 × 0.08 m box scan with one corner thrown 10 m out (a stray scanner point
        // still stitched into the surface): the mesh is closed and valid, but 10 m across.
        let mut mesh = box_mesh([0.0; 3], [0.2, 0.1, 0.08]);
        mesh.vertices[7] = nalgebra::Point3::new(10.0, 10.0, 10.0);
        let stone = Stone::from_mesh(StoneId(0), "spike".into(), "spike.ply".into(), 1.0, mesh)
            .expect("a valid, if odd, stone");
        assert!(stone.largest_dimension() > 10.0, "{}", stone.largest_dimension());
        let problem = wall_limits().problem(&stone);
        assert!(matches!(problem, Some(SizeProblem::TooLarge { .. })), "{problem:?}");
    }

    #[test]
    fn the_hint_is_the_unit_that_makes_a_stone_sensible() {
        let limits = wall_limits();
        // A 17 cm stone read as metres: 17 m; the target is √(0.04 · 0.32) = 0.113 m.
        let problem = limits.problem(&box_stone(0, [17.0, 10.0, 8.0], 1.0)).expect("too large");
        assert_eq!(problem.suggested_scale(), Some(0.01));
        let text = problem.to_string();
        assert!(text.starts_with("stone is 17.000 m across, too large for the wall"), "{text}");
        assert!(text.ends_with("are the units centimetres (scale 0.01)?"), "{text}");
        // Millimetres read as metres: 170 m.
        let mm = limits.problem(&box_stone(0, [170.0, 100.0, 80.0], 1.0)).expect("too large");
        assert_eq!(mm.suggested_scale(), Some(0.001));
        // A stone given in metres but loaded at scale 0.001: 0.17 mm, too small.
        let small = limits.problem(&box_stone(0, [0.17, 0.1, 0.08], 0.001)).expect("too small");
        assert!(matches!(small, SizeProblem::TooSmall { .. }), "{small:?}");
        assert_eq!(small.suggested_scale(), Some(1.0));
        assert!(small.to_string().ends_with("are the units metres (scale 1)?"), "{small}");
        assert_eq!(unit_name(0.0254), Some("inches"));
        assert_eq!(unit_name(0.02), None);
    }

    #[test]
    fn misfits_are_refused_and_the_rest_renumbered() {
        let mut stock = LoadedStock {
            stones: vec![
                box_stone(0, [0.2, 0.1, 0.1], 1.0),
                box_stone(1, [20.0, 10.0, 10.0], 1.0),
                box_stone(2, [0.15, 0.1, 0.1], 1.0),
                box_stone(3, [0.01, 0.01, 0.01], 1.0),
            ],
            rejected: Vec::new(),
            repaired: Vec::new(),
        };
        assert_eq!(stock.refuse_misfits(&wall_limits()), 2);
        let names: Vec<&str> = stock.stones.iter().map(|s| s.name.as_str()).collect();
        assert_eq!(names, ["b0", "b2"]);
        assert_eq!(stock.stones[1].id, StoneId(1));
        let rejected: Vec<String> = stock.rejected.iter().map(ToString::to_string).collect();
        assert_eq!(rejected.len(), 2);
        assert!(
            rejected[0].starts_with("stones/b01.ply: stone is 20.000 m across"),
            "{rejected:?}"
        );
        assert!(
            rejected[1].starts_with("stones/b03.ply: stone is 1.000e-2 m across"),
            "{rejected:?}"
        );
    }

    #[test]
    fn a_stone_in_other_units_stands_out() {
        let sizes = [0.2, 0.15, 0.25, 0.18, 0.0021, 0.3, 3.9];
        let stock = LoadedStock {
            stones: sizes
                .iter()
                .enumerate()
                .map(|(k, &s)| box_stone(k as u32, [s, s * 0.6, s * 0.5], 1.0))
                .collect(),
            rejected: Vec::new(),
            repaired: Vec::new(),
        };
        // Median 0.2 m: 0.0021 m is 95× smaller, 3.9 m 19.5× larger (not beyond the factor 20).
        let outliers = stock.size_outliers();
        assert_eq!(outliers.len(), 1, "{outliers:?}");
        assert_eq!(outliers[0].stone, StoneId(4));
        assert_eq!(
            outliers[0].to_string(),
            "stones/b04.ply: 0.0021 m across, 95× smaller than the stock's median stone (0.2000 m): \
             is it in other units than the rest?"
        );
    }
}
