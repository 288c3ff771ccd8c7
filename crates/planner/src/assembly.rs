//! Rigid-block equilibrium of a whole assembly: does the structure stand with every stone free and
//! only the ground (and formwork, when there is any) fixed? (docs/method.md, "Assembly
//! stability").
//!
//! The paper judges each new stone on fixed supports only, so a placement can load a stone below
//! it until that one gives way. This module judges every stone at once, as masonry engineers do
//! (Livesley 1978; Whiting et al. 2009; the CRA/RBE methods of Kao et al. 2022): an assembly of
//! rigid blocks stands when there are contact forces that
//! - press (never pull) at the contacts,
//! - stay inside Coulomb's friction cone `‖f_t‖ ≤ μ f_n` at every contact point, and
//! - hold every free block in equilibrium under its weight (forces and moments).
//!
//! # Contact model
//! The verdict depends on the contacts more than on anything else, so they come from the exact
//! meshes ([`contact_patches`]): the surface of each block is sampled (triangle by triangle, at
//! [`AssemblyParams::spacing`]) wherever it comes within [`AssemblyParams::gap`] of the other
//! block, the ground plane or a formwork wall; the samples are grouped by contact normal, and each
//! group's convex polygon (projected on its mean plane, simplified to at most
//! [`MAX_PATCH_VERTICES`] vertices by dropping the ones that span the least area) is one contact
//! patch with forces at its vertices. A stone touching at one point gets one point, with no moment
//! capacity, as a rigid block does; a stone lying on a face gets its footprint.
//!
//! # The conic program
//! In the penalty form every free block gets a slack wrench `r` (6 components) in its equilibrium
//! rows, and the program minimises `Σ |r|` (the help the blocks need to stand), force rows divided
//! by the block's weight and moment rows by its weight times its radius, so the slack is a
//! dimensionless fraction. Contact forces live in second-order cones; the program is solved by
//! `clarabel` (interior point). A block's residual ([`AssemblyReport::residual`]) is the `L1` norm
//! of its slack; the assembly stands when every residual is below
//! [`AssemblyParams::residual_limit`]. The slack lands on the stones that need help, which is not
//! always the joint that fails, so the report names the stones, not the joints.

use std::sync::Arc;

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use nalgebra::{Isometry3, Point3, Unit, Vector3};

use crate::exact::Solid;
use crate::mass::MassProperties;
use crate::mesh::{Aabb, ClosedMesh, TriMesh};
use crate::settle::Ground;
use crate::stability::{convex_hull, signed_distance_to_polygon};

#[cfg(test)]
mod tests;

/// At most this many vertices per contact patch.
pub const MAX_PATCH_VERTICES: usize = 8;

/// A sampled surface is in contact only where it faces its support to within this angle
/// (degrees): its outward normal and the support's are within this of opposite.
const FACING_ANGLE_DEG: f64 = 45.0;

/// Samples whose contact normals differ by more than this angle (degrees) from a group's first
/// sample start a group (a patch) of their own.
const PATCH_ANGLE_DEG: f64 = 30.0;

/// The settings of the assembly test.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AssemblyParams {
    /// Coulomb friction coefficient of every contact (the physics checks' default, 0.6).
    pub friction: f64,
    /// Two surfaces are in contact where they come within this distance, metres (default 1 mm;
    /// a stone in a blueprint touches its support within [`crate::exact::CLEAR_DEPTH`]).
    pub gap: f64,
    /// Spacing of the surface samples, metres (default 4 mm).
    pub spacing: f64,
    /// The assembly stands when every block's residual is below this (default 10⁻³: a block
    /// whose weight acts 10⁻³ of its radius outside what its contacts can carry).
    pub residual_limit: f64,
    /// Contacts on the stones' convex hulls ([`hull_solid`], default), the shapes of the physics
    /// engine's colliders: a blueprint pose is where a stone came to rest on them, and there a
    /// hull bridges the real surface's hollows by a millimetre or more. `false`: on the real
    /// meshes.
    pub convex_hulls: bool,
    /// A safety margin, degrees: the assembly must also stand with gravity tilted this far
    /// towards +x, −x, +y and −y (a horizontal acceleration of `tan(tilt)·g`; the tilting-table
    /// test of masonry). 0: vertical gravity only.
    pub tilt_deg: f64,
}

impl Default for AssemblyParams {
    fn default() -> Self {
        AssemblyParams {
            friction: 0.6,
            gap: 1e-3,
            spacing: 4e-3,
            residual_limit: 1e-3,
            convex_hulls: true,
            tilt_deg: 0.0,
        }
    }
}

/// Why the assembly test could not give a verdict.
#[derive(Debug, thiserror::Error)]
pub enum AssemblyError {
    /// The conic solver did not converge.
    #[error("the equilibrium solver stopped without a solution ({0})")]
    Solver(String),
}

/// One rigid block of an assembly at its pose.
#[derive(Clone, Debug)]
pub struct Block {
    /// Its exact geometry (own frame).
    pub solid: Arc<Solid>,
    /// World from own frame.
    pub pose: Isometry3<f64>,
    /// Its weight, in any unit common to the assembly (the volume, for one stone density).
    pub weight: f64,
    /// Its centre of mass, world frame.
    pub center_of_mass: Point3<f64>,
    /// A fixed block supports others and needs no equilibrium of its own.
    pub fixed: bool,
    aabb: Aabb,
    radius: f64,
}

impl Block {
    /// A block of uniform density: its weight is its volume.
    pub fn new(
        solid: Arc<Solid>,
        pose: Isometry3<f64>,
        mass: &MassProperties,
        fixed: bool,
    ) -> Block {
        let aabb = solid.world_aabb(&pose);
        let radius = (aabb.extents().norm() / 2.0).max(1e-9);
        Block {
            center_of_mass: pose * mass.center_of_mass,
            weight: mass.volume,
            solid,
            pose,
            fixed,
            aabb,
            radius,
        }
    }

    /// Its world bounding box.
    pub fn aabb(&self) -> &Aabb {
        &self.aabb
    }
}

/// What a contact patch presses a block against.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Support {
    /// Another block of the assembly (its index).
    Block(usize),
    /// The ground plane, a formwork wall or another fixed solid that is not a block.
    Fixed,
}

/// One planar contact between a block and its support: forces act at the polygon's vertices.
#[derive(Clone, Debug, PartialEq)]
pub struct ContactPatch {
    /// The block the forces act on (positively).
    pub body: usize,
    /// What it rests against (which takes the opposite forces, when it is a free block).
    pub support: Support,
    /// The patch's normal, from the support into the body.
    pub normal: Unit<Vector3<f64>>,
    /// The polygon's vertices, world frame.
    pub points: Vec<Point3<f64>>,
}

/// The verdict of the assembly test.
#[derive(Clone, Debug, PartialEq)]
pub struct AssemblyReport {
    /// True iff every free block's residual is below [`AssemblyParams::residual_limit`].
    pub stands: bool,
    /// Per block (in the assembly's order; 0 for fixed blocks): the help it needs to stand, as a
    /// fraction of its weight (force) and of its weight times its radius (moment), `L1`.
    pub residual: Vec<f64>,
    /// Per block: how far its centre of mass lies inside the polygon of its upward-facing contacts
    /// (normals within 45° of vertical), seen from above, metres; negative outside (it leans on a
    /// neighbour or falls), `-inf` with no such contact. Fixed blocks get `inf`.
    pub support_margin: Vec<f64>,
    /// The block with the largest residual, when one is above the limit.
    pub worst: Option<usize>,
    /// Contact points (polygon vertices) in the program.
    pub n_points: usize,
}

/// A candidate block's contacts with an assembly ([`Assembly::contacts`]).
#[derive(Clone, Debug, PartialEq)]
pub struct CandidateContacts {
    /// Its contact patches with the blocks and the ground.
    pub patches: Vec<ContactPatch>,
    /// The free blocks within two contacts of it (its supports and side neighbours, and theirs),
    /// in index order.
    pub near: Vec<usize>,
}

/// A fixed planar support: every point with `(p − point) · normal < 0` is solid.
#[derive(Clone, Copy, Debug)]
struct Plane {
    point: Point3<f64>,
    normal: Unit<Vector3<f64>>,
}

/// A set of blocks with the fixed ground they stand on, and the contacts among them, kept up to
/// date as blocks are added (contacts are computed once per pair).
#[derive(Clone, Debug)]
pub struct Assembly {
    params: AssemblyParams,
    planes: Vec<Plane>,
    fixed_solids: Vec<Block>,
    blocks: Vec<Block>,
    patches: Vec<ContactPatch>,
}

impl Assembly {
    /// An empty assembly on `ground`: its plane and formwork walls are fixed planar supports, its
    /// meshes and formwork solids fixed solids.
    pub fn new(ground: &Ground, params: AssemblyParams) -> Assembly {
        let mut planes = Vec::new();
        if let Some(z) = ground.plane_z {
            planes.push(Plane { point: Point3::new(0.0, 0.0, z), normal: Vector3::z_axis() });
        }
        let mut fixed_solids = Vec::new();
        let mut fixed_mesh = |mesh: &crate::mesh::ClosedMesh| {
            let mass = MassProperties::of(mesh);
            fixed_solids.push(Block::new(
                Arc::new(Solid::new(mesh)),
                Isometry3::identity(),
                &mass,
                true,
            ));
        };
        for mesh in &ground.meshes {
            fixed_mesh(mesh);
        }
        if let Some(formwork) = &ground.formwork {
            for wall in &formwork.walls {
                planes.push(Plane { point: wall.point, normal: wall.normal });
            }
            for solid in &formwork.solids {
                fixed_mesh(solid);
            }
        }
        Assembly { params, planes, fixed_solids, blocks: Vec::new(), patches: Vec::new() }
    }

    /// The settings.
    pub fn params(&self) -> &AssemblyParams {
        &self.params
    }

    /// The blocks, in the order they were added.
    pub fn blocks(&self) -> &[Block] {
        &self.blocks
    }

    /// Every contact patch among the blocks and with the ground.
    pub fn patches(&self) -> &[ContactPatch] {
        &self.patches
    }

    /// Adds a block and its contacts with everything already there; returns its index.
    pub fn push(&mut self, block: Block) -> usize {
        let patches = self.patches_of(&block);
        self.patches.extend(patches);
        self.blocks.push(block);
        self.blocks.len() - 1
    }

    /// The contact patches a new block (index `self.blocks().len()`) would have. Only contacts
    /// that press on a free block enter the equilibrium, so a fixed block gets none with the
    /// ground or other fixed blocks.
    fn patches_of(&self, block: &Block) -> Vec<ContactPatch> {
        let index = self.blocks.len();
        let mut patches = Vec::new();
        if !block.fixed {
            for plane in &self.planes {
                patches.extend(plane_patches(index, block, plane, &self.params));
            }
            for fixed in &self.fixed_solids {
                patches.extend(contact_patches(index, block, Support::Fixed, fixed, &self.params));
            }
        }
        for (other_index, other) in self.blocks.iter().enumerate() {
            if block.fixed && other.fixed {
                continue;
            }
            let patches_here =
                contact_patches(index, block, Support::Block(other_index), other, &self.params);
            if block.fixed {
                // The forces act on the free one: turn the patches round.
                patches.extend(patches_here.into_iter().map(|p| ContactPatch {
                    body: other_index,
                    support: Support::Block(index),
                    normal: -p.normal,
                    points: p.points,
                }));
            } else {
                patches.extend(patches_here);
            }
        }
        patches
    }

    /// Judges the assembly as it is.
    ///
    /// # Errors
    /// [`AssemblyError::Solver`] when the conic solver does not converge.
    pub fn assess(&self) -> Result<AssemblyReport, AssemblyError> {
        solve(&self.blocks, &self.patches, &self.params)
    }

    /// Judges the assembly with `candidate` added, given its [`Assembly::contacts`], without
    /// adding it.
    ///
    /// # Errors
    /// As [`Assembly::assess`].
    pub fn assess_candidate(
        &self,
        candidate: &Block,
        contacts: &CandidateContacts,
    ) -> Result<AssemblyReport, AssemblyError> {
        let mut blocks = self.blocks.clone();
        let mut patches = self.patches.clone();
        patches.extend(contacts.patches.iter().cloned());
        blocks.push(candidate.clone());
        solve(&blocks, &patches, &self.params)
    }

    /// The contacts `candidate` would have with the assembly, for [`Assembly::assess_candidate`],
    /// with the free blocks within two contacts of it (its supports and side neighbours, and
    /// theirs): a caller can use the stones near the candidate (in other tests) before deciding
    /// whether to solve the equilibrium at all.
    pub fn contacts(&self, candidate: &Block) -> CandidateContacts {
        let own = self.patches_of(candidate);
        let mut touched: Vec<usize> = own
            .iter()
            .flat_map(|p| {
                [Some(p.body), if let Support::Block(b) = p.support { Some(b) } else { None }]
            })
            .flatten()
            .filter(|&b| b < self.blocks.len() && !self.blocks[b].fixed)
            .collect();
        // And the free blocks those touch: a load can topple a support by pushing it into its
        // own neighbours.
        let second: Vec<usize> = self
            .patches
            .iter()
            .filter_map(|p| match p.support {
                Support::Block(b) if touched.contains(&p.body) => Some(b),
                Support::Block(b) if touched.contains(&b) => Some(p.body),
                _ => None,
            })
            .filter(|&b| !self.blocks[b].fixed)
            .collect();
        touched.extend(second);
        touched.sort_unstable();
        touched.dedup();
        CandidateContacts { patches: own, near: touched }
    }
}

/// A stone's shape in the assembly test ([`AssemblyParams::convex_hulls`]): its convex hull, or
/// its mesh.
pub fn contact_shape(mesh: &ClosedMesh, params: &AssemblyParams) -> Solid {
    if params.convex_hulls { hull_solid(mesh) } else { Solid::new(mesh) }
}

/// The convex hull of a closed mesh as a solid (own frame), or the mesh itself when its hull
/// cannot be built (a degenerate mesh).
pub fn hull_solid(mesh: &ClosedMesh) -> Solid {
    let points: Vec<parry3d::math::Vector> = mesh
        .vertices()
        .iter()
        .map(|p| parry3d::math::Vector::new(p.x as f32, p.y as f32, p.z as f32))
        .collect();
    let hull = parry3d::transformation::try_convex_hull(&points).ok().and_then(|(v, t)| {
        let vertices =
            v.iter().map(|p| Point3::new(f64::from(p.x), f64::from(p.y), f64::from(p.z))).collect();
        ClosedMesh::new(TriMesh { vertices, triangles: t }).ok()
    });
    Solid::new(hull.as_ref().unwrap_or(mesh))
}

/// The contact patches between block `body` (index `index`) and `support` (which is `other`):
/// `body`'s surface sampled near `other` and `other`'s near `body`, normals from `other` into
/// `body`, grouped by normal into convex polygons.
pub fn contact_patches(
    index: usize,
    body: &Block,
    support: Support,
    other: &Block,
    params: &AssemblyParams,
) -> Vec<ContactPatch> {
    if !body.aabb.loosened(params.gap).intersects(&other.aabb) {
        return Vec::new();
    }
    let mut samples = Vec::new();
    // Body's surface near the other: the other's outward normal pushes the body.
    samples.extend(samples_near(body, other, params));
    // The other's surface near the body: the body's outward normal pushes the other, so the
    // force on the body is its opposite.
    samples.extend(samples_near(other, body, params).into_iter().map(|(p, n, d)| (p, -n, d)));
    if params.convex_hulls {
        // Two convex solids touch on one plane: the normal where they come closest. Grouping by
        // the local normals instead would give a gap-wide fan of planes round a point contact,
        // a wedge that rigid convex blocks cannot form.
        let Some(&(_, normal, _)) = samples.iter().max_by(|a, b| a.2.total_cmp(&b.2)) else {
            return Vec::new();
        };
        let Some(normal) = Unit::try_new(normal, 1e-12) else { return Vec::new() };
        let points: Vec<Point3<f64>> = samples.iter().map(|s| s.0).collect();
        return vec![ContactPatch {
            body: index,
            support,
            normal,
            points: polygon(&points, &normal),
        }];
    }
    patches_from_samples(index, support, samples.into_iter().map(|(p, n, _)| (p, n)).collect())
}

/// Slack on the bound of a sample's depth from its triangle's corners, metres: covers the `f32`
/// rounding of the depth searches.
const LIPSCHITZ_SLACK: f64 = 1e-5;

/// Points of `a`'s surface within the gap of `b`'s (or inside it), with `b`'s outward normal there
/// (world frame) and the signed depth (positive inside `b`).
fn samples_near(
    a: &Block,
    b: &Block,
    params: &AssemblyParams,
) -> Vec<(Point3<f64>, Vector3<f64>, f64)> {
    let reach = b.aabb.loosened(params.gap);
    let b_from_world = b.pose.inverse();
    let solid = &a.solid;
    let vertices: Vec<Point3<f64>> = solid.vertices().iter().map(|v| a.pose * v).collect();
    // Signed distances of the vertices first: a triangle none of whose vertices comes within the
    // gap plus its longest edge cannot come within the gap (distances are 1-Lipschitz).
    let mut vertex_depth: Vec<Option<f64>> = vec![None; vertices.len()];
    let mut out = Vec::new();
    for tri in solid.triangles() {
        let corners = tri.map(|i| vertices[i as usize]);
        let Some(tri_box) = Aabb::of_points(corners) else { continue };
        if !tri_box.intersects(&reach) {
            continue;
        }
        let longest =
            (0..3).map(|e| (corners[e] - corners[(e + 1) % 3]).norm()).fold(0.0, f64::max);
        let corner_depth = tri.map(|i| {
            *vertex_depth[i as usize].get_or_insert_with(|| {
                b.solid.signed_depth(&(b_from_world * vertices[i as usize])).0
            })
        });
        if corner_depth.iter().all(|&depth| depth < -(params.gap + longest)) {
            continue;
        }
        let Some(own_normal) =
            (corners[1] - corners[0]).cross(&(corners[2] - corners[0])).try_normalize(0.0)
        else {
            continue;
        };
        let n = (longest / params.spacing).ceil().max(1.0) as usize;
        for i in 0..=n {
            for j in 0..=(n - i) {
                let (u, v) = (i as f64 / n as f64, j as f64 / n as f64);
                let p = corners[0] + (corners[1] - corners[0]) * u + (corners[2] - corners[0]) * v;
                // The signed depth is 1-Lipschitz: from the corners' depths, a bound above on
                // the sample's (a sample surely beyond the gap needs no search; the slack covers
                // `f32` rounding) and on its distance to the surface (the search skips what lies
                // farther, and finds the same nearest point).
                let (mut above, mut within) = (f64::INFINITY, f64::INFINITY);
                for (corner, depth) in corners.iter().zip(corner_depth) {
                    let d = (p - corner).norm();
                    above = above.min(depth + d);
                    within = within.min(depth.abs() + d);
                }
                if above < -params.gap - LIPSCHITZ_SLACK {
                    continue;
                }
                let local = b_from_world * p;
                let (depth, nearest, normal) =
                    b.solid.signed_depth_and_normal_within(&local, within);
                if depth < -params.gap {
                    continue;
                }
                let offset = local - nearest;
                let outward = if offset.norm() > 1e-5 {
                    if depth < 0.0 { offset.normalize() } else { -offset.normalize() }
                } else {
                    normal
                };
                let outward = b.pose.rotation * outward;
                if facing(&own_normal, &outward) {
                    out.push((p, outward, depth));
                }
            }
        }
    }
    out
}

/// The patches of a block against a fixed plane: its surface within the gap of the plane.
fn plane_patches(
    index: usize,
    body: &Block,
    plane: &Plane,
    params: &AssemblyParams,
) -> Vec<ContactPatch> {
    let depth = |p: &Point3<f64>| -(p - plane.point).dot(&plane.normal);
    let solid = &body.solid;
    let vertices: Vec<Point3<f64>> = solid.vertices().iter().map(|v| body.pose * v).collect();
    let mut samples = Vec::new();
    for tri in solid.triangles() {
        let corners = tri.map(|i| vertices[i as usize]);
        // Depth is linear: a triangle is deepest at a vertex.
        if corners.iter().all(|c| depth(c) < -params.gap) {
            continue;
        }
        let facing_plane = (corners[1] - corners[0])
            .cross(&(corners[2] - corners[0]))
            .try_normalize(0.0)
            .is_some_and(|own| facing(&own, &plane.normal));
        if !facing_plane {
            continue;
        }
        let longest =
            (0..3).map(|e| (corners[e] - corners[(e + 1) % 3]).norm()).fold(0.0, f64::max);
        let n = (longest / params.spacing).ceil().max(1.0) as usize;
        for i in 0..=n {
            for j in 0..=(n - i) {
                let (u, v) = (i as f64 / n as f64, j as f64 / n as f64);
                let p = corners[0] + (corners[1] - corners[0]) * u + (corners[2] - corners[0]) * v;
                if depth(&p) >= -params.gap {
                    samples.push((p, plane.normal.into_inner()));
                }
            }
        }
    }
    patches_from_samples(index, Support::Fixed, samples)
}

/// Whether a surface with outward normal `own` faces a support whose outward normal there is
/// `support`: only surfaces that face each other (within [`FACING_ANGLE_DEG`]) are in contact.
/// Without this rule a face that ends at an edge would be "supported" up to a gap beyond the edge
/// (by the edge's side), and a side face a gap above the ground would widen the footprint.
fn facing(own: &Vector3<f64>, support: &Vector3<f64>) -> bool {
    own.dot(support) <= -FACING_ANGLE_DEG.to_radians().cos()
}

/// Groups samples by normal and turns each group into a simplified convex polygon.
fn patches_from_samples(
    index: usize,
    support: Support,
    samples: Vec<(Point3<f64>, Vector3<f64>)>,
) -> Vec<ContactPatch> {
    /// Samples whose normals are near the first one's.
    struct Group {
        seed: Vector3<f64>,
        sum: Vector3<f64>,
        points: Vec<Point3<f64>>,
    }
    let cos_limit = PATCH_ANGLE_DEG.to_radians().cos();
    let mut groups: Vec<Group> = Vec::new();
    for (p, n) in samples {
        match groups.iter_mut().find(|g| g.seed.dot(&n) >= cos_limit) {
            Some(group) => {
                group.sum += n;
                group.points.push(p);
            }
            None => groups.push(Group { seed: n, sum: n, points: vec![p] }),
        }
    }
    groups
        .into_iter()
        .filter_map(|group| {
            let normal = Unit::try_new(group.sum, 1e-12)?;
            let points = polygon(&group.points, &normal);
            Some(ContactPatch { body: index, support, normal, points })
        })
        .collect()
}

/// The convex polygon of `points` seen along `normal`, simplified to at most
/// [`MAX_PATCH_VERTICES`] vertices; the vertices are sample points.
fn polygon(points: &[Point3<f64>], normal: &Unit<Vector3<f64>>) -> Vec<Point3<f64>> {
    let (u, v) = plane_basis(normal);
    // Micrometre lattice: the hull is exact and deterministic on integers.
    let key = |p: &Point3<f64>| {
        [(p.coords.dot(&u) * 1e6).round() as i64, (p.coords.dot(&v) * 1e6).round() as i64]
    };
    let mut keyed: Vec<([i64; 2], usize)> =
        points.iter().enumerate().map(|(i, p)| (key(p), i)).collect();
    keyed.sort_unstable();
    keyed.dedup_by_key(|(k, _)| *k);
    let lattice: Vec<[i64; 2]> = keyed.iter().map(|(k, _)| *k).collect();
    let mut hull = convex_hull(&lattice);
    if hull.is_empty() {
        return Vec::new();
    }
    if hull.len() < 3 {
        // A segment or a point: keep its extremes.
        hull = vec![lattice[0], lattice[lattice.len() - 1]];
        hull.dedup();
    }
    // Visvalingam: drop the vertex spanning the least area with its neighbours.
    while hull.len() > MAX_PATCH_VERTICES {
        let n = hull.len();
        let area = |i: usize| {
            let (a, b, c) = (hull[(i + n - 1) % n], hull[i], hull[(i + 1) % n]);
            ((b[0] - a[0]) as i128 * (c[1] - a[1]) as i128
                - (b[1] - a[1]) as i128 * (c[0] - a[0]) as i128)
                .abs()
        };
        let drop = (0..n).min_by_key(|&i| (area(i), i)).unwrap_or(0);
        hull.remove(drop);
    }
    hull.iter()
        .filter_map(|k| keyed.binary_search_by(|(key, _)| key.cmp(k)).ok())
        .map(|at| points[keyed[at].1])
        .collect()
}

/// Two unit vectors spanning the plane normal to `n`.
fn plane_basis(n: &Unit<Vector3<f64>>) -> (Vector3<f64>, Vector3<f64>) {
    let helper = if n.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() };
    let u = n.cross(&helper).normalize();
    let v = n.cross(&u);
    (u, v)
}

/// The penalty form of rigid-block equilibrium, solved.
fn solve(
    blocks: &[Block],
    patches: &[ContactPatch],
    params: &AssemblyParams,
) -> Result<AssemblyReport, AssemblyError> {
    // Free blocks get six equilibrium rows each.
    let mut row_of: Vec<Option<usize>> = vec![None; blocks.len()];
    let mut n_free = 0;
    for (i, block) in blocks.iter().enumerate() {
        if !block.fixed {
            row_of[i] = Some(6 * n_free);
            n_free += 1;
        }
    }
    let support_margin = support_margins(blocks, patches);
    if n_free == 0 {
        return Ok(AssemblyReport {
            stands: true,
            residual: vec![0.0; blocks.len()],
            support_margin,
            worst: None,
            n_points: 0,
        });
    }
    let mean_weight = blocks.iter().map(|b| b.weight).sum::<f64>() / blocks.len() as f64;
    let n_points: usize = patches.iter().map(|p| p.points.len()).sum();
    let n_eq = 6 * n_free;
    let n_force = 3 * n_points;
    let n_vars = n_force + 12 * n_free;
    let n_rows = n_eq + 3 * n_points + 12 * n_free;
    let mut columns: Vec<Vec<(usize, f64)>> = vec![Vec::new(); n_vars];
    let mut q = vec![0.0; n_vars];
    let mut b = vec![0.0; n_rows];
    // Equilibrium rows of block `i`, scaled so that the slack is a fraction of its weight.
    let add_wrench =
        |column: &mut Vec<(usize, f64)>, i: usize, point: &Point3<f64>, force: &Vector3<f64>| {
            let Some(row) = row_of[i] else { return };
            let block = &blocks[i];
            let w = block.weight / mean_weight;
            let moment = (point - block.center_of_mass).cross(force);
            for c in 0..3 {
                column.push((row + c, force[c] / w));
                column.push((row + 3 + c, moment[c] / (w * block.radius)));
            }
        };
    let mut var = 0;
    let mut cone_row = n_eq;
    for patch in patches {
        let (t1, t2) = plane_basis(&patch.normal);
        let frame = [patch.normal.into_inner(), t1, t2];
        for point in &patch.points {
            for (axis, direction) in frame.iter().enumerate() {
                let column = &mut columns[var + axis];
                add_wrench(column, patch.body, point, direction);
                if let Support::Block(other) = patch.support {
                    add_wrench(column, other, point, &-direction);
                }
                // The cone (μ f_n, f_t1, f_t2): s = −A x.
                let coefficient = if axis == 0 { -params.friction } else { -1.0 };
                column.push((cone_row + axis, coefficient));
            }
            // A tiny cost on the normal force keeps the optimum bounded (self-stress is free
            // otherwise) without trading against the slack.
            q[var] = 1e-6;
            var += 3;
            cone_row += 3;
        }
    }
    for block in 0..n_free {
        for c in 0..6 {
            let plus = n_force + 12 * block + c;
            let minus = plus + 6;
            columns[plus].push((6 * block + c, 1.0));
            columns[minus].push((6 * block + c, -1.0));
            columns[plus].push((cone_row + 12 * block + c, -1.0));
            columns[minus].push((cone_row + 12 * block + 6 + c, -1.0));
            q[plus] = 1.0;
            q[minus] = 1.0;
        }
    }
    let mut colptr = Vec::with_capacity(n_vars + 1);
    let mut rowval = Vec::new();
    let mut nzval = Vec::new();
    colptr.push(0);
    for mut column in columns {
        column.sort_by_key(|&(row, _)| row);
        // Entries of one row (a block that is both body and support of a patch never happens,
        // but summing keeps the matrix valid whatever the input).
        let mut merged: Vec<(usize, f64)> = Vec::with_capacity(column.len());
        for (row, value) in column {
            match merged.last_mut() {
                Some((last, sum)) if *last == row => *sum += value,
                _ => merged.push((row, value)),
            }
        }
        for (row, value) in merged {
            rowval.push(row);
            nzval.push(value);
        }
        colptr.push(rowval.len());
    }
    let a = CscMatrix::new(n_rows, n_vars, colptr, rowval, nzval);
    let p = CscMatrix::zeros((n_vars, n_vars));
    let mut cones = vec![SupportedConeT::ZeroConeT(n_eq)];
    cones.extend((0..n_points).map(|_| SupportedConeT::SecondOrderConeT(3)));
    cones.push(SupportedConeT::NonnegativeConeT(12 * n_free));
    // Gravity (downward unit vector g): Σ F + r = −W g, scaled by W. Vertical gravity, then the
    // tilted cases; a block's residual is its largest over the cases.
    let mut loads = vec![Vector3::new(0.0, 0.0, -1.0)];
    if params.tilt_deg > 0.0 {
        let (s, c) = params.tilt_deg.to_radians().sin_cos();
        loads.extend([
            Vector3::new(s, 0.0, -c),
            Vector3::new(-s, 0.0, -c),
            Vector3::new(0.0, s, -c),
            Vector3::new(0.0, -s, -c),
        ]);
    }
    let mut residual = vec![0.0_f64; blocks.len()];
    for gravity in loads {
        for block in 0..n_free {
            for c in 0..3 {
                b[6 * block + c] = -gravity[c];
            }
        }
        let settings = DefaultSettingsBuilder::default()
            .verbose(false)
            .max_iter(200)
            .build()
            .map_err(|err| AssemblyError::Solver(format!("{err:?}")))?;
        let mut solver = DefaultSolver::new(&p, &q, &a, &b, &cones, settings)
            .map_err(|err| AssemblyError::Solver(format!("{err:?}")))?;
        solver.solve();
        let status = solver.solution.status;
        if !matches!(status, SolverStatus::Solved | SolverStatus::AlmostSolved) {
            return Err(AssemblyError::Solver(format!("{status:?}")));
        }
        let x = &solver.solution.x;
        for (i, row) in row_of.iter().enumerate() {
            if let Some(row) = row {
                let block = row / 6;
                let r: f64 = (0..12).map(|c| x[n_force + 12 * block + c].max(0.0)).sum();
                residual[i] = residual[i].max(r);
            }
        }
        // One failing case decides.
        if residual.iter().any(|r| *r > params.residual_limit) {
            break;
        }
    }
    let worst = residual
        .iter()
        .enumerate()
        .filter(|(_, r)| **r > params.residual_limit)
        .max_by(|a, b| a.1.total_cmp(b.1).then(b.0.cmp(&a.0)))
        .map(|(i, _)| i);
    Ok(AssemblyReport { stands: worst.is_none(), residual, support_margin, worst, n_points })
}

/// Each block's centre of mass against the polygon of its upward-facing contacts, from above.
fn support_margins(blocks: &[Block], patches: &[ContactPatch]) -> Vec<f64> {
    let cos_45 = std::f64::consts::FRAC_1_SQRT_2;
    let mut upward: Vec<Vec<[i64; 2]>> = vec![Vec::new(); blocks.len()];
    let key = |p: &Point3<f64>| [(p.x * 1e6).round() as i64, (p.y * 1e6).round() as i64];
    for patch in patches {
        if patch.normal.z >= cos_45 {
            upward[patch.body].extend(patch.points.iter().map(key));
        }
        if let Support::Block(other) = patch.support {
            // The support feels the opposite normal: upward-facing for it when the patch points down.
            if -patch.normal.z >= cos_45 {
                upward[other].extend(patch.points.iter().map(key));
            }
        }
    }
    blocks
        .iter()
        .zip(upward)
        .map(|(block, mut points)| {
            if block.fixed {
                return f64::INFINITY;
            }
            points.sort_unstable();
            points.dedup();
            let hull = convex_hull(&points);
            if hull.len() < 3 {
                return f64::NEG_INFINITY;
            }
            let polygon: Vec<[f64; 2]> =
                hull.iter().map(|p| [p[0] as f64 * 1e-6, p[1] as f64 * 1e-6]).collect();
            signed_distance_to_polygon(&polygon, [block.center_of_mass.x, block.center_of_mass.y])
        })
        .collect()
}
