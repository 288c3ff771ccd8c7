//! The one validation step: the config file plus the command-line flags become the libraries'
//! typed configs ([`Settings`]).
//!
//! This module owns every default (taken from the libraries' own `Default`s where a library has
//! the value: [`PhysicsConfig`], [`PlanConfig`], [`WallParams`], [`ArchParams`], [`DomeParams`])
//! and every bound. Each numeric key has a lower and an upper bound, checked before anything is
//! allocated, and relational checks (layers of at least one voxel, grids under the planner's
//! [`MAX_DESIGN_VOXELS`], simulations of at most [`cairn_physics::MAX_STEPS`] steps) follow. An
//! error names the file, the key's line and the key, or the flag a value came from; the
//! libraries' typed parameter errors ([`Parameter`], [`PhysicsField`]) are mapped back to keys
//! here, so no library knows a key name.
//!
//! Bounds (units after the range):
//!
//! | key | range |
//! |---|---|
//! | `planner.voxel_size` | 0.001 – 0.1 m |
//! | `planner.yaw_steps` | 1 – 72 (5° steps) |
//! | `planner.weight_*` | 0 – 1000 |
//! | `planner.delta` | 0.0001 – 0.5 m |
//! | `planner.alpha` | 0 – 0.5 m |
//! | `planner.tolerance` | 0.00001 – 0.05 m |
//! | `planner.contact_tolerance` | 0.00001 – 0.05 m |
//! | `planner.stability` | `"local"` (default) or `"assembly"` |
//! | `planner.boundary_margin` | 0 – 0.05 m (walls and arches) |
//! | `planner.assembly_gap` | 0.00001 – 0.05 m |
//! | `planner.assembly_tilt_deg` | 0 – 30 degrees |
//! | `planner.placement_attempts` | 1 – 72 |
//! | `planner.max_consecutive_failures`, `layer_patience` | 1 – 100000 |
//! | `planner.max_stones` | 0 – 10000000 (0: no budget) |
//! | `planner.max_draws` | 0 – 10000000 (0: no budget; arches default to 2000) |
//! | wall `length`, `width`, `height` | 0.01 – 100 m |
//! | `layer_height` | 0 (no layers), or one voxel – 100 m |
//! | wall and arch `formwork` | `true` or `false` (default) |
//! | arch `rest_on_centering` | `true` (needs `formwork = true`) or `false` (default) |
//! | arch `span` | 0.01 – 100 m; `base_thickness`, `crown_height`, `depth` 0.01 – 100 m |
//! | arch `base_angle_deg` | 1 – 89 degrees |
//! | custom `mesh_scale`, `stock.scale`, `--scale` | 0.000001 – 1000 |
//! | dome `inner_radius` | 0.05 – 100 m; `thickness`, `segment_width`, `segment_height` 0.01 – 100 m |
//! | dome `transition_elevation_deg` | 1 – 90 degrees |
//! | dome `extension` | 0 – 10 m; `max_rings` 0 – 10000 (0: up to the apex) |
//! | dome `quarters` | 1 (the planned quarter) or 4 (the whole dome) |
//! | `physics.gravity` | 0.01 – 100 m/s² |
//! | `physics.friction` | 0 – 10 |
//! | `physics.density` | 1 – 100000 kg/m³ |
//! | `physics.time_step` | 0.00001 – 1 s, at most `duration` |
//! | `physics.duration` | 0.001 – 10000 s, at most 100000 steps |
//! | `physics.local_max_speed`, `global_max_speed` | 0.000001 – 1000 [m/s] |
//! | `physics.local_max_rotation_deg` | 0.001 – 180 degrees |
//! | `physics.local_max_displacement` | 0.00001 – 1000 m, or `inf` (off) |
//! | `physics.global_max_displacement` | 0.00001 – 1000 m |
//! | `--threads` | 1 – 1024 |

use std::path::{Path, PathBuf};

use anyhow::anyhow;
use cairn_physics::{ColliderMode, ConfigError, FrictionModel, PhysicsConfig, PhysicsField};
use cairn_planner::assembly::AssemblyParams;
use cairn_planner::{
    ArchParams, ArchProfile, ClosedMesh, CustomParams, DEFAULT_VOXEL_SIZE, DEFAULT_YAW_STEPS,
    DomeParams, DrawMode, Ground, MAX_DESIGN_VOXELS, Parameter, PlacementParams, PlanConfig,
    PlanError, StabilityMode, StabilityParams, Structure, WallParams, arch, custom, pose_rotations,
    read_mesh, wall,
};
use cairn_voxel::Weights;

use super::{
    ArchFile, Collider, ConfigFile, CustomFile, DomeFile, Draw, FrictionModelName, LoadedConfig,
    Profile, StabilityName, StructureFile, WallFile,
};

/// The command-line flags that override the file.
#[derive(Clone, Debug, Default)]
pub struct Flags {
    /// `--seed`.
    pub seed: Option<u64>,
    /// `--stones`: a folder or glob replacing `[stock].path`.
    pub stones: Option<String>,
    /// `--scale`: the unit scale of `--stones`.
    pub scale: Option<f64>,
    /// `--strict`.
    pub strict: bool,
    /// `--out`.
    pub out: Option<PathBuf>,
}

/// What is planned: one structure, or a dome planned segment by segment.
pub enum Target {
    /// A wall, an arch or a custom structure, planned in one design space.
    Structure(Box<Structure>),
    /// The dome, its quarter planned in its own segment grids.
    Dome {
        /// The dome's parameters.
        params: DomeParams,
        /// `quarters = 4`: the whole dome, the planned quarter and its three mirror images
        /// ([`cairn_planner::whole_dome`]); else the quarter alone.
        whole: bool,
    },
}

impl Target {
    /// The structure kind's name.
    pub fn kind(&self) -> &'static str {
        match self {
            Target::Structure(structure) => structure.kind,
            Target::Dome { .. } => "dome",
        }
    }

    /// The stacking region as exact geometry, for the exact validator.
    pub fn region(&self) -> cairn_planner::exact::Region {
        match self {
            Target::Structure(structure) => structure.region.clone(),
            // The whole shell for the whole dome, the quarter's side of the planes for a quarter.
            Target::Dome { params, whole: true } => params.region(),
            Target::Dome { params, whole: false } => params.quarter_region(),
        }
    }

    /// The fixed ground of the physics checks.
    pub fn ground(&self) -> Ground {
        match self {
            Target::Structure(structure) => structure.ground.clone(),
            Target::Dome { params, .. } => params.ground(),
        }
    }
}

/// Where the stones come from.
#[derive(Clone, Debug)]
pub struct StockSettings {
    /// A folder or a glob.
    pub pattern: PathBuf,
    /// File units to metres.
    pub scale: f64,
    /// Any bad stone is an error.
    pub strict: bool,
}

/// Everything a run needs, validated.
pub struct Settings {
    /// The seed of the stone draws.
    pub seed: u64,
    /// What to plan.
    pub target: Target,
    /// The voxel size τ, metres.
    pub voxel_size: f64,
    /// The design-loop config.
    pub plan: PlanConfig,
    /// The physics config (both checks use it).
    pub physics: PhysicsConfig,
    /// Whether the local check runs.
    pub local_check: bool,
    /// Whether the global check runs.
    pub global_check: bool,
    /// The stock.
    pub stock: StockSettings,
    /// The output folder.
    pub out_dir: PathBuf,
    /// Whether `run.mcap` is written.
    pub mcap: bool,
    /// The file with every key set to the value used (defaults and flags applied).
    pub effective: ConfigFile,
}

/// A numeric range with its unit, for messages like "must be between 0.001 and 0.1 m".
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bounds {
    /// Smallest allowed value.
    pub min: f64,
    /// Largest allowed value.
    pub max: f64,
    /// The unit, with a leading space (" m"), or empty.
    pub unit: &'static str,
}

const fn bounds(min: f64, max: f64, unit: &'static str) -> Bounds {
    Bounds { min, max, unit }
}

impl Bounds {
    fn contains(&self, value: f64) -> bool {
        value >= self.min && value <= self.max
    }

    fn message(&self, value: f64) -> String {
        format!("must be between {} and {}{}, got {}", self.min, self.max, self.unit, show(value))
    }
}

/// A value as a user would write it: `1e308` and `1e-9` rather than hundreds of digits.
fn show(value: f64) -> String {
    let magnitude = value.abs();
    if value.is_finite() && magnitude != 0.0 && !(1e-4..1e6).contains(&magnitude) {
        format!("{value:e}")
    } else {
        value.to_string()
    }
}

/// `planner.voxel_size`.
pub const VOXEL_SIZE: Bounds = bounds(0.001, 0.1, " m");
/// `planner.yaw_steps`.
pub const YAW_STEPS: (usize, usize) = (1, 72);
/// `planner.weight_*`.
pub const WEIGHT: Bounds = bounds(0.0, 1000.0, "");
/// `planner.delta`.
pub const DELTA: Bounds = bounds(0.0001, 0.5, " m");
/// `planner.alpha`.
pub const ALPHA: Bounds = bounds(0.0, 0.5, " m");
/// `planner.boundary_margin`.
pub const BOUNDARY_MARGIN: Bounds = bounds(0.0, 0.05, " m");
/// The draw budget of an arch when the config sets none.
pub const DEFAULT_ARCH_DRAWS: usize = 2000;
/// `planner.placement_attempts`.
pub const ATTEMPTS: (usize, usize) = (1, 72);
/// `planner.tolerance` and `planner.contact_tolerance`.
pub const TOLERANCE: Bounds = bounds(0.00001, 0.05, " m");
/// `planner.assembly_tilt_deg`.
pub const TILT: Bounds = bounds(0.0, 30.0, " degrees");
/// `planner.max_consecutive_failures` and `layer_patience`.
pub const PATIENCE: (usize, usize) = (1, 100_000);
/// `planner.max_stones` (0: no budget).
pub const MAX_STONES: (usize, usize) = (0, 10_000_000);
/// Sizes of walls, arches and domes.
pub const SIZE: Bounds = bounds(0.01, 100.0, " m");
/// Layer heights above 0 (0 turns layers off; the lower bound is also one voxel).
pub const LAYER_HEIGHT: Bounds = bounds(0.001, 100.0, " m");
/// An arch's triangular base angle.
pub const BASE_ANGLE: Bounds = bounds(1.0, 89.0, " degrees");
/// Unit scales of meshes and stones.
pub const UNIT_SCALE: Bounds = bounds(1e-6, 1000.0, "");
/// The dome's inner radius.
pub const INNER_RADIUS: Bounds = bounds(0.05, 100.0, " m");
/// The dome's transition elevation.
pub const ELEVATION: Bounds = bounds(1.0, 90.0, " degrees");
/// The dome's segment extension.
pub const EXTENSION: Bounds = bounds(0.0, 10.0, " m");
/// The dome's `max_rings` (0: up to the apex).
pub const MAX_RINGS: (usize, usize) = (0, 10_000);
/// `physics.gravity`.
pub const GRAVITY: Bounds = bounds(0.01, 100.0, " m/s²");
/// `physics.friction`.
pub const FRICTION: Bounds = bounds(0.0, 10.0, "");
/// `physics.density`.
pub const DENSITY: Bounds = bounds(1.0, 100_000.0, " kg/m³");
/// `physics.time_step`.
pub const TIME_STEP: Bounds = bounds(1e-5, 1.0, " s");
/// `physics.duration`.
pub const DURATION: Bounds = bounds(0.001, 10_000.0, " s");
/// Speed limits of the checks.
pub const SPEED: Bounds = bounds(1e-6, 1000.0, " m/s");
/// `physics.local_max_rotation_deg`.
pub const ROTATION: Bounds = bounds(0.001, 180.0, " degrees");
/// Displacement limits of the checks (`local_max_displacement` may also be `inf`).
pub const DISPLACEMENT: Bounds = bounds(1e-5, 1000.0, " m");
/// `--threads`.
pub const THREADS: (usize, usize) = (1, 1024);

/// Where a value came from, for its error.
#[derive(Clone, Copy, Debug)]
enum Source {
    /// `table.key` of the file (`""` for top-level keys).
    Key(&'static str, &'static str),
    /// A command-line flag.
    Flag(&'static str),
}

/// Checks `--threads`.
pub fn threads(n: usize) -> anyhow::Result<usize> {
    let (min, max) = THREADS;
    if (min..=max).contains(&n) {
        Ok(n)
    } else {
        Err(anyhow!("--threads: must be between {min} and {max}, got {n}"))
    }
}

struct Checker<'a> {
    config: &'a LoadedConfig,
}

impl Checker<'_> {
    fn fail(&self, from: Source, message: &str) -> anyhow::Error {
        match from {
            Source::Key(table, key) => self.config.key_error(table, key, message),
            Source::Flag(flag) => anyhow!("{flag}: {message}"),
        }
    }

    /// `slot` or `default`, within `bounds`; the value used is written back into `slot`.
    fn real(
        &self,
        from: Source,
        slot: &mut Option<f64>,
        default: f64,
        bounds: Bounds,
    ) -> anyhow::Result<f64> {
        let value = slot.unwrap_or(default);
        if !bounds.contains(value) {
            return Err(self.fail(from, &bounds.message(value)));
        }
        *slot = Some(value);
        Ok(value)
    }

    /// An integer `slot` or `default` in `min..=max`, written back into `slot`.
    fn count(
        &self,
        from: Source,
        slot: &mut Option<usize>,
        default: usize,
        (min, max): (usize, usize),
    ) -> anyhow::Result<usize> {
        let value = slot.unwrap_or(default);
        if !(min..=max).contains(&value) {
            return Err(self.fail(from, &format!("must be between {min} and {max}, got {value}")));
        }
        *slot = Some(value);
        Ok(value)
    }

    /// A layer height: 0 (or unset with a default of 0) means none; otherwise at least one voxel.
    fn layer_height(
        &self,
        slot: &mut Option<f64>,
        default: f64,
        voxel_size: f64,
    ) -> anyhow::Result<Option<f64>> {
        let value = slot.unwrap_or(default);
        *slot = Some(value);
        if value == 0.0 {
            return Ok(None);
        }
        let from = Source::Key("structure", "layer_height");
        let range = Bounds { min: voxel_size.max(LAYER_HEIGHT.min), ..LAYER_HEIGHT };
        if !range.contains(value) {
            return Err(self.fail(
                from,
                &format!(
                    "must be 0 (no layers) or between one voxel ({} m) and {} m, got {}",
                    range.min,
                    range.max,
                    show(value)
                ),
            ));
        }
        Ok(Some(value))
    }

    /// A planner error, blamed on the key its parameter came from.
    fn planner(&self, err: PlanError) -> anyhow::Error {
        match &err {
            PlanError::InvalidParameter { parameter, reason } => {
                let (table, key) = parameter_key(*parameter);
                self.fail(Source::Key(table, key), reason)
            }
            _ => anyhow!("{}: {err}", self.config.path.display()),
        }
    }

    /// A physics config error, blamed on its key.
    fn physics(&self, err: &ConfigError) -> anyhow::Error {
        match physics_key(err.field()) {
            Some(key) => self.fail(Source::Key("physics", key), &err.to_string()),
            None => anyhow!("{}: {err}", self.config.path.display()),
        }
    }
}

/// The config key of a planner parameter.
pub fn parameter_key(parameter: Parameter) -> (&'static str, &'static str) {
    match parameter {
        Parameter::VoxelSize => ("planner", "voxel_size"),
        Parameter::WallLength => ("structure", "length"),
        Parameter::WallWidth => ("structure", "width"),
        Parameter::WallHeight => ("structure", "height"),
        Parameter::LayerHeight => ("structure", "layer_height"),
        Parameter::ArchSpan => ("structure", "span"),
        Parameter::ArchBaseThickness => ("structure", "base_thickness"),
        Parameter::ArchCrownHeight => ("structure", "crown_height"),
        Parameter::ArchDepth => ("structure", "depth"),
        Parameter::ArchBaseAngle => ("structure", "base_angle_deg"),
        Parameter::CustomRegion => ("structure", "region"),
        Parameter::BoundaryMargin => ("planner", "boundary_margin"),
        Parameter::DomeInnerRadius => ("structure", "inner_radius"),
        Parameter::DomeTransitionElevation => ("structure", "transition_elevation_deg"),
        Parameter::DomeThickness => ("structure", "thickness"),
        Parameter::DomeSegmentWidth => ("structure", "segment_width"),
        Parameter::DomeSegmentHeight => ("structure", "segment_height"),
        Parameter::DomeExtension => ("structure", "extension"),
        Parameter::DomeMaxRings => ("structure", "max_rings"),
        Parameter::DomeSegmentPatience => ("planner", "max_consecutive_failures"),
        Parameter::Stones => ("stock", "path"),
        Parameter::Formwork => ("structure", "formwork"),
    }
}

/// The `[physics]` key of a physics field: its Rust name, except `dt`, which the file calls
/// `time_step`; `None` for the solver settings the file does not set.
pub fn physics_key(field: PhysicsField) -> Option<&'static str> {
    match field {
        PhysicsField::Dt => Some("time_step"),
        PhysicsField::Restitution
        | PhysicsField::SolverSubsteps
        | PhysicsField::PgsIterations
        | PhysicsField::NeighbourhoodMargin
        | PhysicsField::FrameRateHz => None,
        other => Some(other.rust_name()),
    }
}

/// Validates the file and the flags into [`Settings`]; every error names the key (and its line)
/// or the flag.
pub fn validate(config: &LoadedConfig, flags: &Flags) -> anyhow::Result<Settings> {
    let check = Checker { config };
    let mut file = config.file.clone();
    let plan_defaults = PlanConfig::default();

    let seed = flags.seed.or(file.seed).unwrap_or(plan_defaults.seed);
    file.seed = Some(seed);

    // [planner]
    let p = &mut file.planner;
    let key = |k| Source::Key("planner", k);
    let voxel_size =
        check.real(key("voxel_size"), &mut p.voxel_size, DEFAULT_VOXEL_SIZE, VOXEL_SIZE)?;
    let yaw_steps =
        check.count(key("yaw_steps"), &mut p.yaw_steps, DEFAULT_YAW_STEPS, YAW_STEPS)?;
    let placement_defaults = PlacementParams::default();
    let (w, s) = (placement_defaults.weights, placement_defaults.stability);
    let weights = Weights {
        ground: check.real(key("weight_ground"), &mut p.weight_ground, w.ground, WEIGHT)?,
        boundary: check.real(key("weight_boundary"), &mut p.weight_boundary, w.boundary, WEIGHT)?,
        guide: check.real(key("weight_guide"), &mut p.weight_guide, w.guide, WEIGHT)?,
    };
    let bond =
        check.real(key("weight_bond"), &mut p.weight_bond, placement_defaults.bond, WEIGHT)?;
    let stability = StabilityParams {
        delta: check.real(key("delta"), &mut p.delta, s.delta, DELTA)?,
        alpha: check.real(key("alpha"), &mut p.alpha, s.alpha, ALPHA)?,
    };
    let max_consecutive_failures = check.count(
        key("max_consecutive_failures"),
        &mut p.max_consecutive_failures,
        plan_defaults.max_consecutive_failures,
        PATIENCE,
    )?;
    let layer_patience = check.count(
        key("layer_patience"),
        &mut p.layer_patience,
        plan_defaults.layer_patience,
        PATIENCE,
    )?;
    let tolerance =
        check.real(key("tolerance"), &mut p.tolerance, plan_defaults.tolerance, TOLERANCE)?;
    let contact_tolerance = check.real(
        key("contact_tolerance"),
        &mut p.contact_tolerance,
        plan_defaults.contact_tolerance,
        TOLERANCE,
    )?;
    let stability_mode = match p.stability.get_or_insert(match plan_defaults.stability {
        StabilityMode::Local => StabilityName::Local,
        StabilityMode::Assembly => StabilityName::Assembly,
    }) {
        StabilityName::Local => StabilityMode::Local,
        StabilityName::Assembly => StabilityMode::Assembly,
    };
    let assembly_gap = check.real(
        key("assembly_gap"),
        &mut p.assembly_gap,
        plan_defaults.assembly.gap,
        TOLERANCE,
    )?;
    let assembly_tilt = check.real(
        key("assembly_tilt_deg"),
        &mut p.assembly_tilt_deg,
        plan_defaults.assembly.tilt_deg,
        TILT,
    )?;
    let equilibrium_gate = *p.assembly_equilibrium.get_or_insert(plan_defaults.equilibrium_gate);
    let boundary_margin = check.real(
        key("boundary_margin"),
        &mut p.boundary_margin,
        plan_defaults.boundary_margin,
        BOUNDARY_MARGIN,
    )?;
    let placement_attempts = check.count(
        key("placement_attempts"),
        &mut p.placement_attempts,
        plan_defaults.placement_attempts,
        ATTEMPTS,
    )?;
    let max_stones = check.count(
        key("max_stones"),
        &mut p.max_stones,
        plan_defaults.max_stones.unwrap_or(0),
        MAX_STONES,
    )?;
    // Arches are planned until they close, within a draw budget; elsewhere there is none.
    let is_arch = matches!(file.structure, StructureFile::Arch(_));
    let p = &mut file.planner;
    let max_draws = check.count(
        key("max_draws"),
        &mut p.max_draws,
        if is_arch { DEFAULT_ARCH_DRAWS } else { 0 },
        MAX_STONES,
    )?;

    // [stock]
    let draw = file.stock.draw.get_or_insert(Draw::WithoutReplacement);
    let draw = match draw {
        Draw::WithoutReplacement => DrawMode::WithoutReplacement,
        Draw::WithReplacement => DrawMode::WithReplacement,
    };
    let stock = match &flags.stones {
        Some(pattern) => {
            let mut scale = flags.scale;
            let scale = check.real(Source::Flag("--scale"), &mut scale, 1.0, UNIT_SCALE)?;
            let strict = flags.strict || file.stock.strict.unwrap_or(false);
            file.stock.path = Some(pattern.clone());
            file.stock.scale = Some(scale);
            file.stock.strict = Some(strict);
            StockSettings { pattern: PathBuf::from(pattern), scale, strict }
        }
        None => {
            let stock = &mut file.stock;
            let scale =
                check.real(Source::Key("stock", "scale"), &mut stock.scale, 1.0, UNIT_SCALE)?;
            let path = stock.path.get_or_insert_with(|| "stones".into()).clone();
            let strict = flags.strict || stock.strict.unwrap_or(false);
            stock.strict = Some(strict);
            StockSettings { pattern: config.resolve(&path), scale, strict }
        }
    };

    // [physics]
    let (physics, local_check, global_check) = physics(&check, &mut file.physics)?;
    let global_both_orders = *file.physics.global_both_orders.get_or_insert(false);

    // [structure]
    let target = match &mut file.structure {
        StructureFile::Wall(s) => wall_target(&check, s, voxel_size)?,
        StructureFile::Arch(s) => arch_target(&check, s, voxel_size)?,
        StructureFile::Custom(s) => custom_target(&check, s, voxel_size)?,
        StructureFile::Dome(s) => dome_target(&check, s, voxel_size, max_consecutive_failures)?,
    };
    // A margin inside the boundary needs a boundary given as a distance (walls and arches).
    if boundary_margin > 0.0 {
        let shaped = match &target {
            Target::Structure(structure) => structure.region.inset(boundary_margin).is_some(),
            Target::Dome { .. } => false,
        };
        if !shaped {
            return Err(check.fail(
                Source::Key("planner", "boundary_margin"),
                &format!(
                    "{boundary_margin} m: only a wall's or an arch's boundary can be kept a margin \
                     away (this structure's is a mesh or a dome's segments); use 0"
                ),
            ));
        }
    }
    // The global check with formwork simulates two phases of `duration` (in it, then struck):
    // the step cap bounds both together.
    if global_check && target.ground().formwork.is_some() {
        physics.validate_phases(2).map_err(|err| check.physics(&err))?;
    }

    // [output]
    let out = &mut file.output;
    let mcap = *out.mcap.get_or_insert(true);
    let dir = out.dir.get_or_insert_with(String::new).clone();
    let out_dir = match &flags.out {
        Some(out) => out.clone(),
        None if !dir.is_empty() => config.resolve(&dir),
        None => {
            let stem = config.path.file_stem().map(|s| s.to_string_lossy().into_owned());
            config.base_dir.join(stem.unwrap_or_else(|| "cairn-out".into()))
        }
    };

    let plan = PlanConfig {
        placement: PlacementParams {
            weights,
            stability,
            rotations: pose_rotations(yaw_steps),
            bond,
        },
        seed,
        draw,
        max_consecutive_failures,
        layer_patience,
        max_stones: (max_stones > 0).then_some(max_stones),
        max_draws: (max_draws > 0).then_some(max_draws),
        tolerance,
        placement_attempts,
        contact_tolerance,
        stability: stability_mode,
        // The assembly test uses the physics checks' friction.
        assembly: AssemblyParams {
            gap: assembly_gap,
            friction: physics.friction,
            tilt_deg: assembly_tilt,
            ..plan_defaults.assembly
        },
        equilibrium_gate,
        // The global check also judges every construction stage (each layer's end, an arch's
        // closure) when the local check gives the planner an engine.
        stage_checks: global_check,
        global_both_orders,
        boundary_margin,
        // `cairn plan --audit` turns it on.
        audit: false,
    };
    Ok(Settings {
        seed,
        target,
        voxel_size,
        plan,
        physics,
        local_check,
        global_check,
        stock,
        out_dir,
        mcap,
        effective: file,
    })
}

/// `[physics]` into a [`PhysicsConfig`] (defaults from [`PhysicsConfig::default`]) and the two
/// switches.
fn physics(
    check: &Checker<'_>,
    p: &mut super::PhysicsFile,
) -> anyhow::Result<(PhysicsConfig, bool, bool)> {
    let d = PhysicsConfig::default();
    let key = |k| Source::Key("physics", k);
    let local_check = *p.local_check.get_or_insert(true);
    let global_check = *p.global_check.get_or_insert(false);
    let gravity = check.real(key("gravity"), &mut p.gravity, d.gravity, GRAVITY)?;
    let friction = check.real(key("friction"), &mut p.friction, d.friction, FRICTION)?;
    let density = check.real(key("density"), &mut p.density, d.density, DENSITY)?;
    let dt = check.real(key("time_step"), &mut p.time_step, d.dt, TIME_STEP)?;
    let duration = check.real(key("duration"), &mut p.duration, d.duration, DURATION)?;
    if dt > duration {
        return Err(check.fail(
            key("time_step"),
            &format!("{dt} s is longer than the simulated duration ({duration} s)"),
        ));
    }
    let steps = (duration / dt).round();
    if steps > cairn_physics::MAX_STEPS as f64 {
        return Err(check.fail(
            key("duration"),
            &format!(
                "{duration} s at a time step of {dt} s is {steps:.0} steps per check, more than \
                 {}",
                cairn_physics::MAX_STEPS
            ),
        ));
    }
    let collider = match p.collider.get_or_insert(match d.collider {
        ColliderMode::ConvexHull => Collider::ConvexHull,
        ColliderMode::ConvexDecomposition => Collider::ConvexDecomposition,
    }) {
        Collider::ConvexHull => ColliderMode::ConvexHull,
        Collider::ConvexDecomposition => ColliderMode::ConvexDecomposition,
    };
    let friction_model = match p.friction_model.get_or_insert(match d.friction_model {
        FrictionModel::Manifold => FrictionModelName::Manifold,
        FrictionModel::PerContact => FrictionModelName::PerContact,
    }) {
        FrictionModelName::Manifold => FrictionModel::Manifold,
        FrictionModelName::PerContact => FrictionModel::PerContact,
    };
    let local_max_speed =
        check.real(key("local_max_speed"), &mut p.local_max_speed, d.local_max_speed, SPEED)?;
    let local_max_rotation_deg = check.real(
        key("local_max_rotation_deg"),
        &mut p.local_max_rotation_deg,
        d.local_max_rotation_deg,
        ROTATION,
    )?;
    let local_max_displacement = match p.local_max_displacement {
        Some(f64::INFINITY) => f64::INFINITY,
        _ => check
            .real(
                key("local_max_displacement"),
                &mut p.local_max_displacement,
                d.local_max_displacement,
                DISPLACEMENT,
            )
            .map_err(|err| anyhow!("{err} (or inf: off)"))?,
    };
    let global_max_speed =
        check.real(key("global_max_speed"), &mut p.global_max_speed, d.global_max_speed, SPEED)?;
    let global_max_displacement = check.real(
        key("global_max_displacement"),
        &mut p.global_max_displacement,
        d.global_max_displacement,
        DISPLACEMENT,
    )?;
    let config = PhysicsConfig {
        gravity,
        friction,
        density,
        dt,
        duration,
        collider,
        friction_model,
        local_max_speed,
        local_max_rotation_deg,
        local_max_displacement,
        global_max_speed,
        global_max_displacement,
        ..d
    };
    config.validate().map_err(|err| check.physics(&err))?;
    Ok((config, local_check, global_check))
}

fn wall_target(check: &Checker<'_>, s: &mut WallFile, voxel_size: f64) -> anyhow::Result<Target> {
    let d = WallParams::default();
    let key = |k| Source::Key("structure", k);
    let params = WallParams {
        length: check.real(key("length"), &mut s.length, d.length, SIZE)?,
        width: check.real(key("width"), &mut s.width, d.width, SIZE)?,
        height: check.real(key("height"), &mut s.height, d.height, SIZE)?,
        layer_height: check.layer_height(
            &mut s.layer_height,
            d.layer_height.unwrap_or(0.0),
            voxel_size,
        )?,
    };
    let mut structure = wall(&params, voxel_size).map_err(|err| check.planner(err))?;
    structure.set_formwork(*s.formwork.get_or_insert(false)).map_err(|err| check.planner(err))?;
    Ok(Target::Structure(Box::new(structure)))
}

fn arch_target(check: &Checker<'_>, s: &mut ArchFile, voxel_size: f64) -> anyhow::Result<Target> {
    let d = ArchParams::default();
    let key = |k| Source::Key("structure", k);
    let profile = match s.profile.get_or_insert(Profile::Round) {
        Profile::Round => {
            if s.base_angle_deg.is_some() {
                return Err(check.fail(
                    key("base_angle_deg"),
                    "only a \"triangle\" profile takes a base angle",
                ));
            }
            ArchProfile::Round
        }
        Profile::Triangle => ArchProfile::Triangle {
            base_angle_deg: check.real(
                key("base_angle_deg"),
                &mut s.base_angle_deg,
                ArchProfile::DEFAULT_BASE_ANGLE_DEG,
                BASE_ANGLE,
            )?,
        },
    };
    let params = ArchParams {
        profile,
        span: check.real(key("span"), &mut s.span, d.span, SIZE)?,
        base_thickness: check.real(
            key("base_thickness"),
            &mut s.base_thickness,
            d.base_thickness,
            SIZE,
        )?,
        crown_height: check.real(key("crown_height"), &mut s.crown_height, d.crown_height, SIZE)?,
        depth: check.real(key("depth"), &mut s.depth, d.depth, SIZE)?,
        arc_segments: d.arc_segments,
        layer_height: check.layer_height(
            &mut s.layer_height,
            d.layer_height.unwrap_or(0.0),
            voxel_size,
        )?,
        rest_on_centering: *s.rest_on_centering.get_or_insert(false),
    };
    let formwork = *s.formwork.get_or_insert(false);
    if params.rest_on_centering && !formwork {
        return Err(check.fail(
            key("rest_on_centering"),
            "needs `formwork = true`: without the centering in the physics checks nothing holds \
             a stone that rests on it",
        ));
    }
    let mut structure = arch(&params, voxel_size).map_err(|err| check.planner(err))?;
    structure.set_formwork(formwork).map_err(|err| check.planner(err))?;
    Ok(Target::Structure(Box::new(structure)))
}

fn custom_target(
    check: &Checker<'_>,
    s: &mut CustomFile,
    voxel_size: f64,
) -> anyhow::Result<Target> {
    let key = |k| Source::Key("structure", k);
    let scale = check.real(key("mesh_scale"), &mut s.mesh_scale, 1.0, UNIT_SCALE)?;
    let layer_height = check.layer_height(&mut s.layer_height, 0.0, voxel_size)?;
    let Some(region) = &s.region else {
        return Err(check.fail(
            key("region"),
            "a custom structure needs `region`, a closed mesh of where stones may go",
        ));
    };
    let read = |path: &str| read_closed_mesh(&check.config.resolve(path), scale);
    let params = CustomParams {
        region: read(region)?,
        ground: s.ground.as_deref().map(read).transpose()?,
        guide: s.guide.as_deref().map(read).transpose()?,
        layer_height,
    };
    let structure = custom(&params, voxel_size).map_err(|err| check.planner(err))?;
    Ok(Target::Structure(Box::new(structure)))
}

fn dome_target(
    check: &Checker<'_>,
    s: &mut DomeFile,
    voxel_size: f64,
    segment_patience: usize,
) -> anyhow::Result<Target> {
    let d = DomeParams::default();
    let key = |k| Source::Key("structure", k);
    let max_rings = check.count(key("max_rings"), &mut s.max_rings, 0, MAX_RINGS)?;
    let params = DomeParams {
        inner_radius: check.real(
            key("inner_radius"),
            &mut s.inner_radius,
            d.inner_radius,
            INNER_RADIUS,
        )?,
        transition_elevation_deg: check.real(
            key("transition_elevation_deg"),
            &mut s.transition_elevation_deg,
            d.transition_elevation_deg,
            ELEVATION,
        )?,
        thickness: check.real(key("thickness"), &mut s.thickness, d.thickness, SIZE)?,
        segment_width: check.real(
            key("segment_width"),
            &mut s.segment_width,
            d.segment_width,
            SIZE,
        )?,
        segment_height: check.real(
            key("segment_height"),
            &mut s.segment_height,
            d.segment_height,
            SIZE,
        )?,
        extension: check.real(key("extension"), &mut s.extension, d.extension, EXTENSION)?,
        voxel_size,
        max_rings: (max_rings > 0).then_some(max_rings),
        segment_patience,
    };
    params.validate().map_err(|err| check.planner(err))?;
    let quarters = s.quarters.unwrap_or(1);
    if quarters != 1 && quarters != 4 {
        return Err(check.fail(
            key("quarters"),
            &format!("must be 1 (the planned quarter) or 4 (the whole dome), got {quarters}"),
        ));
    }
    s.quarters = Some(quarters);
    // Every segment grid covers an extended segment: a patch of the shell at most
    // `segment_width + 2·extension` wide and `segment_height + 2·extension` high along the
    // mid-surface and `thickness` across, so its bounding box has no side longer than the sum.
    let side =
        params.segment_width + params.segment_height + 4.0 * params.extension + params.thickness;
    let cells = side / voxel_size + 2.0;
    if cells.powi(3) > MAX_DESIGN_VOXELS as f64 {
        return Err(check.fail(
            key("segment_width"),
            &format!(
                "a segment grid could reach {cells:.0}³ voxels (segment {} m × {} m, extension {} \
                 m, thickness {} m at a voxel of {voxel_size} m), more than the limit of {}; use \
                 smaller segments or a larger voxel",
                params.segment_width,
                params.segment_height,
                params.extension,
                params.thickness,
                MAX_DESIGN_VOXELS
            ),
        ));
    }
    Ok(Target::Dome { params, whole: quarters == 4 })
}

/// Reads a closed mesh in file units times `scale`, naming the file in any error.
fn read_closed_mesh(path: &Path, scale: f64) -> anyhow::Result<ClosedMesh> {
    let mesh = read_mesh(path).map_err(|err| anyhow!("{err}"))?;
    ClosedMesh::new(mesh.scaled(scale)).map_err(|err| anyhow!("{}: {err}", path.display()))
}

impl Settings {
    /// The physics config of the local check, when it runs.
    pub fn local_physics(&self) -> Option<&PhysicsConfig> {
        self.local_check.then_some(&self.physics)
    }

    /// The physics config of the global check, when it runs.
    pub fn global_physics(&self) -> Option<&PhysicsConfig> {
        self.global_check.then_some(&self.physics)
    }

    /// Maps an error of a planning run back to the key its parameter came from.
    pub fn planner_error(config: &LoadedConfig, err: PlanError) -> anyhow::Error {
        Checker { config }.planner(err)
    }
}

#[cfg(test)]
mod tests;
