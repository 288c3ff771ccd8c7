//! `cairn plan CONFIG`: plan a structure and write its blueprint.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use cairn_planner::{
    ArchParams, ArchProfile, ClosedMesh, CustomParams, DomeParams, DrawMode, Ground, Layout,
    LogLevel, PlacementParams, PlanConfig, PlanObserver, StabilityParams, Stone, Structure,
    WallParams, arch, custom, energy_per_cubic_metre, plan, plan_dome, pose_rotations, read_mesh,
    wall,
};
use cairn_voxel::Weights;

use crate::config::{LoadedConfig, check_structure_keys, parse_draw};
use crate::layout_file::{
    LAYOUT_SCHEMA, LAYOUT_VERSION, LayoutFile, MetricsEntry, PhysicsEntry, PoseEntry,
    RejectedEntry, StabilityEntry, StoneEntry, SummaryEntry,
};
use crate::output::{colored_ply, order_color, write_atomic};
use crate::progress::CliObserver;
use crate::stock::load_stones;

/// Arguments of `cairn plan`.
#[derive(Clone, Debug, clap::Args)]
pub struct PlanArgs {
    /// The config file (TOML), e.g. assets/wall.toml.
    pub config: PathBuf,
    /// Output folder; default: a folder named after the config, next to it.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Seed of the stone draws (overrides the config's).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Stones to plan with instead of the config's stock: a folder or a glob.
    #[arg(long)]
    pub stones: Option<String>,
    /// Unit scale of `--stones` (file units to metres), e.g. 0.01 for centimetres.
    #[arg(long, requires = "stones")]
    pub scale: Option<f64>,
    /// Treat any bad stone as an error.
    #[arg(long)]
    pub strict: bool,
}

/// What is planned: one structure, or a dome planned segment by segment.
pub enum Target {
    /// A wall, an arch or a custom structure, planned in one design space.
    Structure(Box<Structure>),
    /// The quarter dome, planned in its own segment grids.
    Dome(DomeParams),
}

impl Target {
    /// The structure kind's name.
    pub fn kind(&self) -> &'static str {
        match self {
            Target::Structure(structure) => structure.kind,
            Target::Dome(_) => "dome",
        }
    }

    /// The fixed ground of the physics checks.
    pub fn ground(&self) -> Ground {
        match self {
            Target::Structure(structure) => structure.ground.clone(),
            Target::Dome(_) => Ground { plane_z: Some(0.0), meshes: Vec::new() },
        }
    }
}

/// Everything the planner needs, validated.
pub struct Validated {
    /// What to plan.
    pub target: Target,
    /// The design-loop config.
    pub plan: PlanConfig,
    /// The physics config, when the local check is on.
    pub local_physics: Option<cairn_physics::PhysicsConfig>,
    /// The physics config of the global check, when it is on.
    pub global_physics: Option<cairn_physics::PhysicsConfig>,
}

/// Validates the config file into library configs; every error names the key and its line.
pub fn validate(config: &LoadedConfig) -> anyhow::Result<Validated> {
    let file = &config.file;
    let p = &file.planner;
    config.require_positive("planner", "voxel_size", p.voxel_size)?;
    if p.yaw_steps == 0 {
        return Err(config.key_error("planner", "yaw_steps", "must be at least 1"));
    }
    for (key, value) in [
        ("weight_ground", p.weight_ground),
        ("weight_boundary", p.weight_boundary),
        ("weight_guide", p.weight_guide),
        ("delta", p.delta),
        ("alpha", p.alpha),
    ] {
        config.require_non_negative("planner", key, value)?;
    }
    config.require_positive("planner", "delta", p.delta)?;
    if p.max_consecutive_failures == 0 {
        return Err(config.key_error("planner", "max_consecutive_failures", "must be at least 1"));
    }
    let target = match file.structure.kind.as_str() {
        "wall" => {
            check_structure_keys(config, &["length", "width", "height", "layer_height"])?;
            let s = &file.structure;
            let params = WallParams {
                length: s.length.unwrap_or(0.7),
                width: s.width.unwrap_or(0.4),
                height: s.height.unwrap_or(0.7),
                layer_height: Some(s.layer_height.unwrap_or(0.12)).filter(|&h| h != 0.0),
            };
            config.require_positive("structure", "length", params.length)?;
            config.require_positive("structure", "width", params.width)?;
            config.require_positive("structure", "height", params.height)?;
            if let Some(h) = params.layer_height {
                config.require_positive("structure", "layer_height", h)?;
            }
            Target::Structure(Box::new(
                wall(&params, p.voxel_size).map_err(|err| planner_key_error(config, err))?,
            ))
        }
        "arch" => {
            check_structure_keys(
                config,
                &["profile", "base_angle_deg", "span", "base_thickness", "crown_height", "depth"],
            )?;
            let s = &file.structure;
            let profile = match s.profile.as_deref().unwrap_or("round") {
                "round" => {
                    if s.base_angle_deg.is_some() {
                        return Err(config.key_error(
                            "structure",
                            "base_angle_deg",
                            "only a \"triangle\" profile takes a base angle",
                        ));
                    }
                    ArchProfile::Round
                }
                "triangle" => {
                    ArchProfile::Triangle { base_angle_deg: s.base_angle_deg.unwrap_or(60.0) }
                }
                other => {
                    return Err(config.key_error(
                        "structure",
                        "profile",
                        &format!("expected \"round\" or \"triangle\", got \"{other}\""),
                    ));
                }
            };
            let params = ArchParams {
                profile,
                span: s.span.unwrap_or(0.8),
                base_thickness: s.base_thickness.unwrap_or(0.2),
                crown_height: s.crown_height.unwrap_or(0.2),
                depth: s.depth.unwrap_or(0.2),
                arc_segments: 96,
            };
            Target::Structure(Box::new(
                arch(&params, p.voxel_size).map_err(|err| planner_key_error(config, err))?,
            ))
        }
        "custom" => {
            check_structure_keys(
                config,
                &["region", "ground", "guide", "mesh_scale", "layer_height"],
            )?;
            let s = &file.structure;
            let scale = s.mesh_scale.unwrap_or(1.0);
            config.require_positive("structure", "mesh_scale", scale)?;
            let Some(region) = &s.region else {
                return Err(config.key_error(
                    "structure",
                    "region",
                    "a custom structure needs `region`, a closed mesh of where stones may go",
                ));
            };
            let read = |path: &str| read_closed_mesh(&config.resolve(path), scale);
            let params = CustomParams {
                region: read(region)?,
                ground: s.ground.as_deref().map(read).transpose()?,
                guide: s.guide.as_deref().map(read).transpose()?,
                layer_height: s.layer_height.filter(|h| *h != 0.0),
            };
            if let Some(h) = params.layer_height {
                config.require_positive("structure", "layer_height", h)?;
            }
            Target::Structure(Box::new(
                custom(&params, p.voxel_size).map_err(|err| planner_key_error(config, err))?,
            ))
        }
        "dome" => {
            check_structure_keys(
                config,
                &[
                    "inner_radius",
                    "transition_elevation_deg",
                    "thickness",
                    "segment_width",
                    "segment_height",
                    "extension",
                    "max_rings",
                ],
            )?;
            let s = &file.structure;
            let defaults = DomeParams::default();
            let params = DomeParams {
                inner_radius: s.inner_radius.unwrap_or(defaults.inner_radius),
                transition_elevation_deg: s
                    .transition_elevation_deg
                    .unwrap_or(defaults.transition_elevation_deg),
                thickness: s.thickness.unwrap_or(defaults.thickness),
                segment_width: s.segment_width.unwrap_or(defaults.segment_width),
                segment_height: s.segment_height.unwrap_or(defaults.segment_height),
                extension: s.extension.unwrap_or(defaults.extension),
                voxel_size: p.voxel_size,
                max_rings: s.max_rings.filter(|&n| n > 0),
                segment_patience: p.max_consecutive_failures,
            };
            for (key, value) in [
                ("inner_radius", params.inner_radius),
                ("thickness", params.thickness),
                ("segment_width", params.segment_width),
                ("segment_height", params.segment_height),
                ("transition_elevation_deg", params.transition_elevation_deg),
            ] {
                config.require_positive("structure", key, value)?;
            }
            config.require_non_negative("structure", "extension", params.extension)?;
            Target::Dome(params)
        }
        other => {
            return Err(config.key_error(
                "structure",
                "kind",
                &format!(
                    "unknown kind \"{other}\" (expected \"wall\", \"arch\", \"dome\" or \"custom\")"
                ),
            ));
        }
    };
    let plan = PlanConfig {
        placement: PlacementParams {
            weights: Weights {
                ground: p.weight_ground,
                boundary: p.weight_boundary,
                guide: p.weight_guide,
            },
            stability: StabilityParams { delta: p.delta, alpha: p.alpha },
            rotations: pose_rotations(p.yaw_steps),
        },
        seed: file.seed,
        draw: parse_draw(config)?,
        max_consecutive_failures: p.max_consecutive_failures,
        layer_patience: p.layer_patience.max(1),
        max_stones: (p.max_stones > 0).then_some(p.max_stones),
        max_settle_displacement: file.physics.local_max_displacement,
    };
    let physics = crate::cmd_settle::physics_config(config)?;
    Ok(Validated {
        target,
        plan,
        local_physics: file.physics.local_check.then(|| physics.clone()),
        global_physics: file.physics.global_check.then_some(physics),
    })
}

/// Reads a closed mesh in file units times `scale`, naming the file in any error.
fn read_closed_mesh(path: &Path, scale: f64) -> anyhow::Result<ClosedMesh> {
    let mut mesh = read_mesh(path).map_err(|err| anyhow::anyhow!("{err}"))?;
    for v in &mut mesh.vertices {
        *v = nalgebra::Point3::from(v.coords * scale);
    }
    ClosedMesh::new(mesh).map_err(|err| anyhow::anyhow!("{}: {err}", path.display()))
}

/// Maps a planner parameter error back to the config key it came from.
fn planner_key_error(config: &LoadedConfig, err: cairn_planner::PlanError) -> anyhow::Error {
    match &err {
        cairn_planner::PlanError::InvalidParameter { name, reason } => {
            let (table, key) = match name.split_once('.') {
                Some((table, key)) => (table, key),
                None => ("planner", *name),
            };
            config.key_error(table, key, reason)
        }
        _ => anyhow::anyhow!("{}: {err}", config.path.display()),
    }
}

/// Runs `cairn plan`.
pub fn run(args: &PlanArgs, quiet: bool) -> anyhow::Result<()> {
    let mut config = LoadedConfig::read(&args.config)?;
    if let Some(seed) = args.seed {
        config.file.seed = seed;
    }
    let validated = validate(&config)?;
    let (stock_pattern, scale) = match &args.stones {
        Some(pattern) => (PathBuf::from(pattern), args.scale.unwrap_or(1.0)),
        None => (config.resolve(&config.file.stock.path), config.file.stock.scale),
    };
    if !(scale.is_finite() && scale > 0.0) {
        return Err(config.key_error("stock", "scale", &format!("must be positive, got {scale}")));
    }
    let strict = args.strict || config.file.stock.strict;
    let stones = load_stones(&stock_pattern, scale, strict, quiet)?;
    let out_dir = output_dir(&config, args.out.as_deref());
    std::fs::create_dir_all(&out_dir)
        .with_context(|| format!("creating output folder {}", out_dir.display()))?;

    let mut recorder = if config.file.output.mcap {
        let meta = crate::run_log::RunMeta {
            version: env!("CARGO_PKG_VERSION").to_string(),
            seed: config.file.seed,
            config_name: config.path.display().to_string(),
            config_text: config.text.clone(),
            expected_stones: validated.plan.max_stones.unwrap_or(stones.len()).min(stones.len()),
        };
        let mut recorder = crate::run_log::RunRecorder::create(&out_dir.join("run.mcap"), &meta)?;
        let scene = match &validated.target {
            Target::Structure(structure) => crate::run_log::scene_of(structure),
            Target::Dome(_) => crate::run_log::ground_scene(&validated.target.ground(), &[]),
        };
        recorder.write_scene(&scene);
        recorder.add_stone_meshes(&stones);
        Some(recorder)
    } else {
        None
    };
    let settler = validated
        .local_physics
        .clone()
        .map(|physics| cairn_physics::RapierSettler { config: physics });
    let expected = match (validated.plan.max_stones, validated.plan.draw, &validated.target) {
        (Some(max), _, _) => Some(max as u64),
        (None, DrawMode::WithoutReplacement, Target::Structure(_)) => Some(stones.len() as u64),
        _ => None,
    };
    let started = Instant::now();
    let layout = {
        let next = recorder.as_mut().map(|r| r as &mut dyn PlanObserver);
        let mut observer = CliObserver::new(expected, quiet, next);
        if settler.is_none() {
            observer.on_message(
                LogLevel::Warning,
                "local physical check is off ([physics] local_check = false): placements are \
                 judged by the geometric test ST only",
            );
        }
        observer.on_message(
            LogLevel::Info,
            &format!(
                "planning a {} from {} stones, {} poses, voxel {} m",
                validated.target.kind(),
                stones.len(),
                validated.plan.placement.rotations.len(),
                config.file.planner.voxel_size
            ),
        );
        let settler = settler.as_ref().map(|s| s as &dyn cairn_planner::Settler);
        let result = match &validated.target {
            Target::Structure(structure) => {
                plan(structure, &stones, &validated.plan, settler, &mut observer)
            }
            Target::Dome(params) => {
                plan_dome(params, &stones, &validated.plan, settler, &mut observer).map(|dome| {
                    observer.on_message(
                        LogLevel::Info,
                        &format!(
                            "dome: {} rings in {} segments, filling ratio {:.3} (stone volume \
                             {:.4} m³ over the quarter shell's envelope {:.4} m³ up to the \
                             planned rings), largest segment grid {} voxels",
                            dome.rings,
                            dome.segments.len(),
                            dome.filling_ratio,
                            dome.layout.summary.stone_volume,
                            dome.envelope_volume,
                            dome.peak_grid_voxels
                        ),
                    );
                    dome.layout
                })
            }
        };
        observer.finish();
        result.with_context(|| format!("planning {}", config.path.display()))?
    };
    let total_s = started.elapsed().as_secs_f64();
    let layout_file = layout_file(&config, &validated, &stones, &layout, total_s)?;
    let json = serde_json::to_vec_pretty(&layout_file).context("encoding layout.json")?;
    write_atomic(&out_dir.join("layout.json"), &json)?;
    write_atomic(&out_dir.join("structure.ply"), &structure_ply(&stones, &layout))?;
    print_summary(&layout_file.structure, &layout_file.summary, &out_dir);

    if let Some(physics) = &validated.global_physics {
        let placed: Vec<(&Stone, nalgebra::Isometry3<f64>)> = layout
            .placed
            .iter()
            .map(|record| (&stones[record.stone.0 as usize], record.pose))
            .collect();
        crate::cmd_settle::global_check(
            &validated.target.ground(),
            &placed,
            physics,
            &out_dir,
            recorder.as_mut(),
        )?;
    }
    if let Some(mut recorder) = recorder {
        recorder.attach("config.toml", "application/toml", config.text.as_bytes());
        recorder.attach("layout.json", "application/json", &json);
        recorder.finish().context("finishing run.mcap")?;
    }
    Ok(())
}

/// The output folder: `--out`, else `[output].dir`, else a folder named after the config next to it.
fn output_dir(config: &LoadedConfig, out: Option<&Path>) -> PathBuf {
    if let Some(out) = out {
        return out.to_path_buf();
    }
    if !config.file.output.dir.is_empty() {
        return config.resolve(&config.file.output.dir);
    }
    let stem = config.path.file_stem().map(|s| s.to_string_lossy().into_owned());
    config.base_dir.join(stem.unwrap_or_else(|| "cairn-out".into()))
}

fn layout_file(
    config: &LoadedConfig,
    validated: &Validated,
    stones: &[Stone],
    layout: &Layout,
    total_s: f64,
) -> anyhow::Result<LayoutFile> {
    let mesh_root = std::path::absolute(&config.base_dir)
        .with_context(|| format!("resolving {}", config.base_dir.display()))?;
    let entries = layout
        .placed
        .iter()
        .enumerate()
        .map(|(order, record)| {
            let stone = &stones[record.stone.0 as usize];
            // The layout's pose maps file points: world = pose·canonical_from_file·(scale·p).
            let to_file = |pose: &nalgebra::Isometry3<f64>| pose * stone.canonical_from_file;
            let final_pose = PoseEntry::from_isometry(&to_file(&record.pose));
            let source = std::path::absolute(&stone.source).unwrap_or(stone.source.clone());
            let mesh = source.strip_prefix(&mesh_root).unwrap_or(&source);
            let placement = &record.placement;
            StoneEntry {
                order,
                stone_id: stone.id.0,
                name: stone.name.clone(),
                mesh: mesh.to_string_lossy().replace('\\', "/"),
                scale: stone.scale,
                position: final_pose.position,
                orientation: final_pose.orientation,
                planned: PoseEntry::from_isometry(&to_file(&placement.pose)),
                layer: record.layer,
                step: record.step,
                pose_index: placement.pose_index,
                voxel: placement.position,
                objective: placement.objective,
                metrics: MetricsEntry {
                    overlap_ground: placement.metrics.o_g,
                    overlap_boundary: placement.metrics.o_b,
                    proximity_ground: placement.metrics.p_g,
                    proximity_boundary: placement.metrics.p_b,
                    proximity_guide: placement.metrics.p_u,
                    contact: placement.metrics.contact,
                },
                stability: StabilityEntry {
                    stable: placement.stability.stable,
                    margin: placement
                        .stability
                        .margin
                        .is_finite()
                        .then_some(placement.stability.margin),
                    contacts: placement.stability.n_contacts,
                },
                physics: record.physics.map(|v| PhysicsEntry {
                    stable: v.stable,
                    final_speed: v.final_speed,
                    rotation_deg: v.rotation_deg,
                    displacement: v.displacement,
                }),
            }
        })
        .collect();
    let s = &layout.summary;
    let (dry, mortar) = energy_per_cubic_metre(s.density);
    let mut config_json = serde_json::to_value(&config.file).context("encoding the config")?;
    if let Some(obj) = config_json.as_object_mut() {
        obj.insert("seed".into(), serde_json::json!(config.file.seed));
    }
    Ok(LayoutFile {
        schema: LAYOUT_SCHEMA.into(),
        version: LAYOUT_VERSION,
        cairn_version: env!("CARGO_PKG_VERSION").into(),
        seed: config.file.seed,
        config_path: config.path.display().to_string(),
        mesh_root: mesh_root.display().to_string(),
        structure: validated.target.kind().into(),
        voxel_size: config.file.planner.voxel_size,
        config: config_json,
        stones: entries,
        summary: SummaryEntry {
            drawn: s.n_drawn,
            placed: s.n_placed,
            rejected: RejectedEntry {
                no_feasible_position: s.n_no_feasible,
                not_stable: s.n_not_stable,
                physics: s.n_physics_rejected,
            },
            physics_checked: s.physics_checked,
            stop_reason: s.stop.as_str().into(),
            height: s.top_z,
            stone_volume: s.stone_volume,
            structure_volume: s.structure_volume,
            packing_density: s.density,
            closed: s.closed,
            energy_dry_gj_per_m3: dry,
            energy_mortar_gj_per_m3: mortar,
            median_step_s: median(&s.step_seconds),
            total_s,
        },
    })
}

/// All placed stones as one coloured mesh, blue first, red last.
fn structure_ply(stones: &[Stone], layout: &Layout) -> Vec<u8> {
    let count = layout.placed.len();
    let meshes: Vec<_> = layout
        .placed
        .iter()
        .enumerate()
        .map(|(order, record)| {
            let stone = &stones[record.stone.0 as usize];
            let mut mesh = stone.mesh.mesh().clone();
            for v in &mut mesh.vertices {
                *v = record.pose * *v;
            }
            (mesh, order_color(order, count))
        })
        .collect();
    colored_ply(&meshes)
}

/// The median of a list of seconds (0 for none).
pub fn median(values: &[f64]) -> f64 {
    if values.is_empty() {
        return 0.0;
    }
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    let mid = sorted.len() / 2;
    if sorted.len() % 2 == 1 { sorted[mid] } else { 0.5 * (sorted[mid - 1] + sorted[mid]) }
}

#[allow(clippy::print_stdout, reason = "the summary is the command's output")]
fn print_summary(kind: &str, s: &SummaryEntry, out_dir: &Path) {
    println!("cairn plan: {}", s.stop_reason.replace('_', " "));
    println!("  stones drawn      {}", s.drawn);
    println!("  stones placed     {}", s.placed);
    println!(
        "  rejected          {} (no feasible position {}, not stable {}, physics {})",
        s.rejected.no_feasible_position + s.rejected.not_stable + s.rejected.physics,
        s.rejected.no_feasible_position,
        s.rejected.not_stable,
        s.rejected.physics
    );
    if !s.physics_checked {
        println!("  physics check     off (geometric stability test only)");
    }
    println!("  height reached    {:.3} m", s.height);
    if kind == "dome" {
        // The dome's figure is the paper's filling ratio: stone volume over the quarter shell's
        // envelope up to the planned rings.
        println!("  filling ratio     {:.3}", s.packing_density);
    } else {
        println!("  packing density   {:.3}", s.packing_density);
    }
    if let Some(closed) = s.closed {
        println!("  arch closed       {}", if closed { "yes" } else { "no" });
    }
    println!(
        "  energy            {:.4} GJ/m³ dry joints, {:.3} GJ/m³ mortar joints",
        s.energy_dry_gj_per_m3, s.energy_mortar_gj_per_m3
    );
    println!(
        "  planning time     median {:.3} s per stone, total {:.1} s",
        s.median_step_s, s.total_s
    );
    println!("  written to        {}", out_dir.display());
}
