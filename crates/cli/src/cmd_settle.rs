//! `cairn settle LAYOUT.json`: the global check of a planned structure, and its report.

use std::path::{Path, PathBuf};

use anyhow::Context;
use cairn_physics::{ColliderMode, FrictionModel, GlobalReport, PhysicsConfig, settle_structure};
use cairn_planner::{Ground, PlacedStone, Stone, StoneId, read_mesh};
use nalgebra::Isometry3;
use serde::Serialize;

use crate::config::{ConfigFile, LoadedConfig};
use crate::layout_file::{LayoutFile, PoseEntry};
use crate::output::write_atomic;
use crate::run_log::{RunMeta, RunRecorder};

/// Arguments of `cairn settle`.
#[derive(Clone, Debug, clap::Args)]
pub struct SettleArgs {
    /// A layout written by `cairn plan`.
    pub layout: PathBuf,
    /// Output folder for settle.json and run.mcap; default: `settle/` beside the layout.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// `settle.json`.
#[derive(Clone, Debug, Serialize)]
struct SettleFile {
    schema: &'static str,
    version: u32,
    cairn_version: &'static str,
    stands: bool,
    simulated_s: f64,
    limits: Limits,
    max_speed: f64,
    max_displacement: f64,
    stones: Vec<SettledEntry>,
}

#[derive(Clone, Debug, Serialize)]
struct Limits {
    max_speed: f64,
    max_displacement: f64,
}

#[derive(Clone, Debug, Serialize)]
struct SettledEntry {
    order: usize,
    stone_id: u32,
    final_speed: f64,
    displacement: f64,
    rotation_deg: f64,
    stands: bool,
    /// Settled pose, same convention as layout.json: world = R·(scale·p) + t.
    settled: PoseEntry,
}

/// The physics config from `[physics]`, with every value checked.
pub fn physics_config(config: &LoadedConfig) -> anyhow::Result<PhysicsConfig> {
    physics_from_file(&config.file, |key, message| config.key_error("physics", key, message))
}

fn physics_from_file(
    file: &ConfigFile,
    key_error: impl Fn(&str, &str) -> anyhow::Error,
) -> anyhow::Result<PhysicsConfig> {
    let p = &file.physics;
    for (key, value) in [
        ("gravity", p.gravity),
        ("density", p.density),
        ("time_step", p.time_step),
        ("duration", p.duration),
        ("local_max_speed", p.local_max_speed),
        ("local_max_rotation_deg", p.local_max_rotation_deg),
        ("global_max_speed", p.global_max_speed),
        ("global_max_displacement", p.global_max_displacement),
    ] {
        if !(value.is_finite() && value > 0.0) {
            return Err(key_error(key, &format!("must be a positive number, got {value}")));
        }
    }
    if p.local_max_displacement.is_nan() || p.local_max_displacement <= 0.0 {
        return Err(key_error(
            "local_max_displacement",
            &format!("must be positive (or inf), got {}", p.local_max_displacement),
        ));
    }
    if !(p.friction.is_finite() && p.friction >= 0.0) {
        return Err(key_error("friction", &format!("must not be negative, got {}", p.friction)));
    }
    if p.time_step > p.duration {
        return Err(key_error("time_step", "is longer than the simulated duration"));
    }
    let collider = match p.collider.as_str() {
        "convex_hull" => ColliderMode::ConvexHull,
        "convex_decomposition" => ColliderMode::ConvexDecomposition,
        other => {
            return Err(key_error(
                "collider",
                &format!("expected \"convex_hull\" or \"convex_decomposition\", got \"{other}\""),
            ));
        }
    };
    let friction_model = match p.friction_model.as_str() {
        "manifold" => FrictionModel::Manifold,
        "per_contact" => FrictionModel::PerContact,
        other => {
            return Err(key_error(
                "friction_model",
                &format!("expected \"manifold\" or \"per_contact\", got \"{other}\""),
            ));
        }
    };
    Ok(PhysicsConfig {
        friction_model,
        gravity: p.gravity,
        friction: p.friction,
        density: p.density,
        dt: p.time_step,
        duration: p.duration,
        collider,
        local_max_speed: p.local_max_speed,
        local_max_rotation_deg: p.local_max_rotation_deg,
        global_max_speed: p.global_max_speed,
        global_max_displacement: p.global_max_displacement,
        ..PhysicsConfig::default()
    })
}

/// Runs the global check on placed stones, writes `settle.json` into `out_dir`, records the
/// animation into `recorder` and prints the verdict.
pub fn global_check(
    ground: &Ground,
    placed: &[(&Stone, Isometry3<f64>)],
    physics: &PhysicsConfig,
    out_dir: &Path,
    mut recorder: Option<&mut RunRecorder>,
) -> anyhow::Result<GlobalReport> {
    let stones: Vec<PlacedStone<'_>> =
        placed.iter().map(|(stone, pose)| PlacedStone { stone, pose: *pose }).collect();
    let mut on_frame = |frame: &cairn_physics::SettleFrame| {
        if let Some(recorder) = recorder.as_deref_mut() {
            let poses: Vec<(StoneId, Isometry3<f64>, f64)> =
                frame.stones.iter().map(|s| (s.id, s.pose, s.speed)).collect();
            recorder.settle_frame(frame.time_s, &poses);
        }
    };
    let report = settle_structure(ground, &stones, physics, &mut on_frame)
        .context("running the global physical check")?;
    let entries = report
        .stones
        .iter()
        .enumerate()
        .map(|(order, s)| {
            let stone = placed[order].0;
            SettledEntry {
                order,
                stone_id: stone.id.0,
                final_speed: s.final_speed,
                displacement: s.displacement,
                rotation_deg: s.rotation_deg,
                stands: s.final_speed < physics.global_max_speed
                    && s.displacement < physics.global_max_displacement,
                settled: PoseEntry::from_isometry(&(s.settled_pose * stone.canonical_from_file)),
            }
        })
        .collect::<Vec<_>>();
    let max_speed = entries.iter().map(|e| e.final_speed).fold(0.0, f64::max);
    let max_displacement = entries.iter().map(|e| e.displacement).fold(0.0, f64::max);
    let file = SettleFile {
        schema: "cairn.settle",
        version: 1,
        cairn_version: env!("CARGO_PKG_VERSION"),
        stands: report.stands,
        simulated_s: physics.duration,
        limits: Limits {
            max_speed: physics.global_max_speed,
            max_displacement: physics.global_max_displacement,
        },
        max_speed,
        max_displacement,
        stones: entries,
    };
    let json = serde_json::to_vec_pretty(&file).context("encoding settle.json")?;
    write_atomic(&out_dir.join("settle.json"), &json)?;
    {
        #[allow(clippy::print_stdout, reason = "the verdict is the command's output")]
        {
            println!(
                "global check: the structure {} (max speed {:.4} m/s, max displacement {:.4} m \
                 after {} s; limits {} m/s, {} m)",
                if report.stands { "stands" } else { "collapses" },
                max_speed,
                max_displacement,
                physics.duration,
                physics.global_max_speed,
                physics.global_max_displacement
            );
        }
    }
    Ok(report)
}

/// Runs `cairn settle`.
pub fn run(args: &SettleArgs) -> anyhow::Result<()> {
    let layout = LayoutFile::read(&args.layout)?;
    let config: ConfigFile = serde_json::from_value(layout.config.clone())
        .with_context(|| format!("{}: the embedded config is invalid", args.layout.display()))?;
    let physics = physics_from_file(&config, |key, message| {
        anyhow::anyhow!("{}: config `physics.{key}`: {message}", args.layout.display())
    })?;
    let mesh_root = PathBuf::from(&layout.mesh_root);
    let mut stones = Vec::with_capacity(layout.stones.len());
    for (idx, entry) in layout.stones.iter().enumerate() {
        let path = mesh_root.join(&entry.mesh);
        let mesh = read_mesh(&path).map_err(|err| anyhow::anyhow!("{err}"))?;
        let stone = Stone::from_mesh(
            StoneId(idx as u32),
            entry.name.clone(),
            path.clone(),
            entry.scale,
            mesh,
        )
        .with_context(|| format!("{}: invalid stone mesh", path.display()))?;
        stones.push(stone);
    }
    let placed: Vec<(&Stone, Isometry3<f64>)> = stones
        .iter()
        .zip(&layout.stones)
        .map(|(stone, entry)| {
            (stone, entry.pose().to_isometry() * stone.canonical_from_file.inverse())
        })
        .collect();
    // By default a folder `settle` beside the layout, so the planning run's own `run.mcap` stays.
    let out_dir = args.out.clone().unwrap_or_else(|| {
        args.layout.parent().map(Path::to_path_buf).unwrap_or_default().join("settle")
    });
    std::fs::create_dir_all(&out_dir)
        .with_context(|| format!("creating output folder {}", out_dir.display()))?;
    let meta = RunMeta {
        version: env!("CARGO_PKG_VERSION").to_string(),
        seed: layout.seed,
        config_name: layout.config_path.clone(),
        config_text: toml::to_string(&config).unwrap_or_default(),
        expected_stones: stones.len(),
    };
    let mut recorder = RunRecorder::create(&out_dir.join("run.mcap"), &meta)?;
    recorder.add_stone_meshes(&stones);
    // The ground is the structure's own: rebuild it from the config the layout embeds.
    let rebuilt = LoadedConfig {
        path: PathBuf::from(&layout.config_path),
        base_dir: mesh_root.clone(),
        text: String::new(),
        file: config.clone(),
    };
    let ground = crate::cmd_plan::validate(&rebuilt)
        .with_context(|| format!("{}: rebuilding the structure", args.layout.display()))?
        .target
        .ground();
    recorder.write_scene(&crate::run_log::ground_scene(&ground, &placed));
    global_check(&ground, &placed, &physics, &out_dir, Some(&mut recorder))?;
    let layout_bytes = std::fs::read(&args.layout)
        .with_context(|| format!("reading {}", args.layout.display()))?;
    recorder.attach("config.toml", "application/toml", meta.config_text.as_bytes());
    recorder.attach("layout.json", "application/json", &layout_bytes);
    recorder.finish().context("finishing run.mcap")?;
    Ok(())
}
