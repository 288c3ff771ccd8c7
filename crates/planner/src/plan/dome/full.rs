//! The whole dome: the planned quarter (0° ≤ φ ≤ 90°) and its three images across the mirror
//! planes φ = 0° (the x-z plane, `y → −y`) and φ = 90° (the y-z plane, `x → −x`)
//! (docs/method.md, "The structures of the paper" → Dome → The whole dome).
//!
//! The converging segments are planned with their mirror plane as boundary and with the mirror
//! images of every earlier stone held fixed, so the three images of the quarter close the ring
//! around it: the whole dome is the quarter and its images, nothing is planned again.
//!
//! # Reflections are improper
//!
//! A reflection across one plane has determinant −1: the image of a stone is its **mirror-image
//! solid**, a different stone (of the opposite handedness), not the same stone turned. The images
//! across φ = 0° and across φ = 90° are therefore placements of [`mirror_image`]s; the image across
//! both planes is a rotation by 180° about the dome's axis (determinant +1), so it is the same
//! stock stone, turned.
//!
//! A mirror-image stone is the stock stone's mesh *file* reflected `x → −x` (`(p_x, p_y, p_z)` →
//! `(−p_x, p_y, p_z)` in the file's own coordinates, before the unit scale); its pose, like any
//! stone's, maps the (reflected) file points to the world by a rotation and a translation.
//! Inside the planner its canonical frame is the stock stone's canonical frame reflected along z
//! (`z → −z`), so the canonical axes keep their sign convention, and nothing is recomputed: the
//! mirror image of one stone is the same, bit for bit, whoever builds it.
use nalgebra::{Isometry3, Matrix3, Point3, Quaternion, Translation3, UnitQuaternion, Vector3};

use crate::error::{Parameter, PlanError};
use crate::mass::MassProperties;
use crate::mesh::{ClosedMesh, TriMesh};
use crate::plan::{Layout, PlacedRecord, PlacementId, PlanSummary};
use crate::settle::LocalVerdict;
use crate::stone::{Stone, StoneError, StoneId};
use crate::structure::MirrorPlane;

/// One of the four quarters of the whole dome, by the reflections that take the planned quarter
/// onto it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Quarter {
    /// The planned quarter, 0° ≤ φ ≤ 90°.
    Planned,
    /// Its mirror image across φ = 0° (`y → −y`): −90° ≤ φ ≤ 0°.
    MirrorPhi0,
    /// Its mirror image across φ = 90° (`x → −x`): 90° ≤ φ ≤ 180°.
    MirrorPhi90,
    /// Its image across both planes (`x → −x`, `y → −y`), a rotation by 180° about the axis:
    /// 180° ≤ φ ≤ 270°.
    Opposite,
}

impl Quarter {
    /// The four quarters in the order [`whole_dome`] lists each placement's images.
    pub const ALL: [Quarter; 4] =
        [Quarter::Planned, Quarter::MirrorPhi0, Quarter::MirrorPhi90, Quarter::Opposite];

    /// The mirror planes whose reflections, one after the other, take the planned quarter here.
    pub fn planes(self) -> &'static [MirrorPlane] {
        match self {
            Quarter::Planned => &[],
            Quarter::MirrorPhi0 => &[MirrorPlane::Phi0],
            Quarter::MirrorPhi90 => &[MirrorPlane::Phi90],
            Quarter::Opposite => &[MirrorPlane::Phi0, MirrorPlane::Phi90],
        }
    }

    /// Whether the map is improper (one reflection): its stones are [`mirror_image`]s.
    pub fn is_mirrored(self) -> bool {
        self.planes().len() == 1
    }

    /// The quarter's azimuth range, degrees.
    pub fn azimuth_deg(self) -> [f64; 2] {
        match self {
            Quarter::Planned => [0.0, 90.0],
            Quarter::MirrorPhi0 => [-90.0, 0.0],
            Quarter::MirrorPhi90 => [90.0, 180.0],
            Quarter::Opposite => [180.0, 270.0],
        }
    }

    /// The image of a world point of the planned quarter (metres), exact.
    pub fn map_point(self, p: &Point3<f64>) -> Point3<f64> {
        self.planes().iter().fold(*p, |p, plane| plane.reflect(&p))
    }

    /// The pose of the image of a stone placed at `pose` (world from the stock stone's canonical
    /// frame): for a mirrored quarter, world from the [`mirror_image`]'s canonical frame, else
    /// world from the stock stone's. For every canonical point `v` of the stone,
    /// `image_pose · v'` is `map_point(pose · v)`, where `v'` is `v` itself, or `v` reflected
    /// `z → −z` (the mirror image's canonical frame). Exact: only signs and components move.
    pub fn image_pose(self, pose: &Isometry3<f64>) -> Isometry3<f64> {
        let q = pose.rotation.into_inner();
        let t = self.map_point(&Point3::from(pose.translation.vector));
        let (w, i, j, k) = (q.w, q.i, q.j, q.k);
        let rotation = match self {
            Quarter::Planned => q,
            // S·R·M_c with S = diag(1, −1, 1), M_c = diag(1, 1, −1): (S·R·S)·Rx(π).
            Quarter::MirrorPhi0 => {
                Quaternion::new(w, -i, j, -k) * Quaternion::new(0.0, 1.0, 0.0, 0.0)
            }
            // S = diag(−1, 1, 1): (S·R·S)·Ry(π).
            Quarter::MirrorPhi90 => {
                Quaternion::new(w, i, -j, -k) * Quaternion::new(0.0, 0.0, 1.0, 0.0)
            }
            // Rz(π)·R.
            Quarter::Opposite => Quaternion::new(0.0, 0.0, 0.0, 1.0) * q,
        };
        Isometry3::from_parts(Translation3::from(t.coords), UnitQuaternion::new_unchecked(rotation))
    }
}

/// The mirror-image stone of a stock stone, with `id`: its mesh file reflected `x → −x` (see the
/// module documentation). Its canonical mesh is the stock stone's reflected `z → −z`, vertex for
/// vertex (the triangles' winding reversed so they stay outward), its mass properties are the
/// reflected ones, its `canonical_from_file` maps the reflected file points (scaled) onto it, and
/// its name is the stock stone's with `_mirrored` appended.
///
/// # Errors
/// [`StoneError::Mesh`] if the reflected mesh is not a valid closed mesh (it always is for a
/// stone).
pub fn mirror_image(stone: &Stone, id: StoneId) -> Result<Stone, StoneError> {
    let flip_z = |p: &Point3<f64>| Point3::new(p.x, p.y, -p.z);
    let vertices = stone.mesh.vertices().iter().map(flip_z).collect();
    let triangles = stone.mesh.triangles().iter().map(|&[a, b, c]| [a, c, b]).collect();
    let mesh = ClosedMesh::new(TriMesh { vertices, triangles })?;
    let m = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, -1.0));
    let mass = MassProperties {
        volume: stone.mass.volume,
        center_of_mass: flip_z(&stone.mass.center_of_mass),
        inertia: m * stone.mass.inertia * m,
    };
    // canonical_from_file' = M_c · canonical_from_file · M_f, M_c = diag(1, 1, −1),
    // M_f = diag(−1, 1, 1): the rotation (M_c·R·M_c)·Ry(π), the translation M_c·t.
    let c = &stone.canonical_from_file;
    let q = c.rotation.into_inner();
    let rotation = Quaternion::new(q.w, -q.i, -q.j, q.k) * Quaternion::new(0.0, 0.0, 1.0, 0.0);
    let t = flip_z(&Point3::from(c.translation.vector));
    Ok(Stone {
        id,
        name: format!("{}_mirrored", stone.name),
        source: stone.source.clone(),
        scale: stone.scale,
        mesh,
        mass,
        canonical_from_file: Isometry3::from_parts(
            Translation3::from(t.coords),
            UnitQuaternion::new_unchecked(rotation),
        ),
    })
}

/// Where a placement of the whole dome comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct QuarterImage {
    /// The placement of the planned quarter it is an image of (its id in the quarter's layout).
    pub source: PlacementId,
    /// The same planned placement's id in the whole dome's layout (this placement itself for
    /// [`Quarter::Planned`]).
    pub planned: PlacementId,
    /// The quarter it lies in.
    pub quarter: Quarter,
}

/// The result of [`whole_dome`].
#[derive(Clone, Debug)]
pub struct WholeDome {
    /// The stock followed by the mirror image of every stock stone: with `n` stock stones,
    /// `stones[n + k]` is [`mirror_image`] of stock stone `k`, with id `n + k`; `stones[i].id` is
    /// `StoneId(i)` throughout.
    pub stones: Vec<Stone>,
    /// Every placement of the whole dome: placement `4·i + q` is the image of the quarter's
    /// placement `i` in [`Quarter::ALL`]`[q]` (`q = 0` is the planned placement itself), so rings
    /// stay in order and every stone comes after the images of the stones planned before it. A
    /// record's stone is the stock stone or, in a mirrored quarter, its mirror image (id `n + k`);
    /// its poses (`pose`, `placement.pose`, `placement.voxel_pose`, `physics.settled_pose`) and
    /// centre of mass are the images of the planned ones; its planning figures (`step`, `layer`,
    /// `placement.pose_index`, `position`, `objective`, `metrics`, `stability`, the rest of
    /// `physics`) are those of the planned placement it is an image of.
    ///
    /// The summary's draws, rejections and step times are the quarter's planning run; its placed
    /// count, stone volume and structure volume (the envelope) are the whole dome's, four times
    /// the quarter's, and the density (the filling ratio) is theirs.
    pub layout: Layout,
    /// Per placement of `layout`, where it comes from.
    pub images: Vec<QuarterImage>,
}

/// The whole dome from its planned quarter (the `layout` of a [`crate::DomeLayout`]) and the stock
/// it was planned from (`stones[i].id` must be `StoneId(i)`): every placement and its three
/// images, in the order [`WholeDome::layout`] describes. Deterministic and exact: the images'
/// poses are the planned ones with signs and components moved, never recomputed.
///
/// # Errors
/// [`PlanError::InvalidParameter`] when a stone id is out of order or a placement names a stone
/// outside the stock.
pub fn whole_dome(quarter: &Layout, stones: &[Stone]) -> Result<WholeDome, PlanError> {
    let invalid =
        |reason: String| PlanError::InvalidParameter { parameter: Parameter::Stones, reason };
    if let Some((i, s)) = stones.iter().enumerate().find(|(i, s)| s.id != StoneId(*i as u32)) {
        return Err(invalid(format!(
            "stone {i} has id {}; ids must equal the stock order",
            s.id.0
        )));
    }
    let n = stones.len();
    if let Some(record) = quarter.placed.iter().find(|r| r.stone.0 as usize >= n) {
        return Err(invalid(format!(
            "a placement names stone {} of a stock of {n} stones",
            record.stone.0
        )));
    }
    let mut all = stones.to_vec();
    for stone in stones {
        let id = StoneId((n + stone.id.0 as usize) as u32);
        all.push(mirror_image(stone, id).map_err(|err| {
            invalid(format!("cannot mirror stone {} ({}): {err}", stone.id.0, stone.name))
        })?);
    }
    let mut placed = Vec::with_capacity(4 * quarter.placed.len());
    let mut images = Vec::with_capacity(4 * quarter.placed.len());
    for (source, record) in quarter.placements() {
        for q in Quarter::ALL {
            placed.push(image_record(record, q, n));
            images.push(QuarterImage { source, planned: PlacementId(4 * source.0), quarter: q });
        }
    }
    let stone_volume: f64 = placed.iter().map(|r| all[r.stone.0 as usize].volume()).sum();
    let structure_volume = 4.0 * quarter.summary.structure_volume;
    let summary = PlanSummary {
        n_placed: placed.len(),
        stone_volume,
        structure_volume,
        density: if structure_volume > 0.0 { stone_volume / structure_volume } else { 0.0 },
        ..quarter.summary.clone()
    };
    Ok(WholeDome { stones: all, layout: Layout { placed, summary }, images })
}

/// The image of one planned placement in quarter `q`; `n` is the stock's size.
fn image_record(record: &PlacedRecord, q: Quarter, n: usize) -> PlacedRecord {
    let mut image = record.clone();
    if q.is_mirrored() {
        image.stone = StoneId((n + record.stone.0 as usize) as u32);
    }
    image.pose = q.image_pose(&record.pose);
    image.placement.pose = q.image_pose(&record.placement.pose);
    image.placement.voxel_pose = q.image_pose(&record.placement.voxel_pose);
    image.placement.center_of_mass = q.map_point(&record.placement.center_of_mass);
    image.physics =
        record.physics.map(|v| LocalVerdict { settled_pose: q.image_pose(&v.settled_pose), ..v });
    image
}

#[cfg(test)]
mod tests;
