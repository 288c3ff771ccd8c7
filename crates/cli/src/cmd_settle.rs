//! `cairn settle LAYOUT.json`: the global check of a planned structure, and its report.

use std::path::{Path, PathBuf};

use anyhow::Context;
use std::collections::BTreeMap;

use cairn_physics::{GlobalReport, PhysicsConfig, settle_structure};
use cairn_planner::{Ground, PlacedStone, PlacementId, Stone, StoneId, read_mesh};
use nalgebra::Isometry3;
use serde::Serialize;

use crate::config::validate::{Flags, validate};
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
    /// The placement: the entry's index in layout.json's `stones` (its `order`).
    order: usize,
    /// The stock stone placed there (layout.json's `stone_id`).
    stone_id: u32,
    final_speed: f64,
    displacement: f64,
    rotation_deg: f64,
    stands: bool,
    /// Settled pose, same convention as layout.json: world = R·(scale·p) + t.
    settled: PoseEntry,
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
            let poses: Vec<(PlacementId, StoneId, Isometry3<f64>, f64)> =
                frame.stones.iter().map(|s| (s.placement, s.stone, s.pose, s.speed)).collect();
            recorder.settle_frame(frame.time_s, &poses);
        }
    };
    let report = settle_structure(ground, &stones, physics, &mut on_frame)
        .context("running the global physical check")?;
    let entries = report
        .stones
        .iter()
        .map(|s| {
            let stone = placed[s.placement.0].0;
            SettledEntry {
                order: s.placement.0,
                stone_id: s.stone.0,
                final_speed: s.final_speed,
                displacement: s.displacement,
                rotation_deg: s.rotation_deg,
                stands: s.final_speed < physics.global_max_speed
                    && s.displacement < physics.global_max_displacement,
                settled: PoseEntry::from_isometry(&stone.file_pose(&s.settled_pose)),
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

/// A layout read back with its stones and the settings it was planned with.
pub struct LoadedLayout {
    /// The file.
    pub layout: LayoutFile,
    /// The embedded config, validated again.
    pub settings: crate::config::validate::Settings,
    /// One stone per stock id.
    pub stones: BTreeMap<u32, Stone>,
}

impl LoadedLayout {
    /// Every placement: its stone and its pose (world from canonical frame).
    pub fn placed(&self) -> Vec<(&Stone, Isometry3<f64>)> {
        self.layout
            .stones
            .iter()
            .map(|entry| {
                let stone = &self.stones[&entry.stone_id];
                (stone, stone.canonical_pose(&entry.pose().to_isometry()))
            })
            .collect()
    }
}

/// Reads `path`, rebuilds its structure from the embedded config and loads its stones.
pub fn load_layout(path: &Path) -> anyhow::Result<LoadedLayout> {
    let layout = LayoutFile::read(path)?;
    let file: ConfigFile = serde_json::from_value(layout.config.clone())
        .with_context(|| format!("{}: the embedded config is invalid", path.display()))?;
    let mesh_root = PathBuf::from(&layout.mesh_root);
    // The embedded config goes through the same validation as a config file: errors name the
    // layout and the key; the structure (for its ground) is rebuilt from it.
    let config = LoadedConfig {
        path: path.to_path_buf(),
        base_dir: mesh_root.clone(),
        text: String::new(),
        file,
    };
    let settings = validate(&config, &Flags::default())
        .with_context(|| format!("{}: rebuilding the structure", path.display()))?;
    // One stone per stock id: with replacement a stock stone appears in many entries.
    let mut stones: BTreeMap<u32, Stone> = BTreeMap::new();
    for entry in &layout.stones {
        let path = mesh_root.join(&entry.mesh);
        if let Some(stone) = stones.get(&entry.stone_id) {
            if stone.source != path || stone.scale != entry.scale {
                anyhow::bail!(
                    "{}: stone {} (order {}) has mesh {} at scale {}, but an earlier entry with \
                     the same stone_id has {} at scale {}",
                    path.display(),
                    entry.stone_id,
                    entry.order,
                    path.display(),
                    entry.scale,
                    stone.source.display(),
                    stone.scale
                );
            }
            continue;
        }
        let mesh = read_mesh(&path).map_err(|err| anyhow::anyhow!("{err}"))?;
        let stone = Stone::from_mesh(
            StoneId(entry.stone_id),
            entry.name.clone(),
            path.clone(),
            entry.scale,
            mesh,
        )
        .with_context(|| format!("{}: invalid stone mesh", path.display()))?;
        stones.insert(entry.stone_id, stone);
    }
    Ok(LoadedLayout { layout, settings, stones })
}

/// Runs `cairn settle`.
pub fn run(args: &SettleArgs) -> anyhow::Result<()> {
    let loaded = load_layout(&args.layout)?;
    let (layout, settings, stones) = (&loaded.layout, &loaded.settings, &loaded.stones);
    let placed = loaded.placed();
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
        config_text: toml::to_string(&settings.effective).unwrap_or_default(),
        expected_stones: placed.len(),
    };
    let mut recorder = RunRecorder::create(&out_dir.join("run.mcap"), &meta)?;
    for stone in stones.values() {
        recorder.add_stone_mesh(stone.id, &stone.name, stone.mesh.mesh());
    }
    let ground = settings.target.ground();
    recorder.write_scene(&crate::run_log::ground_scene(&ground, &placed));
    global_check(&ground, &placed, &settings.physics, &out_dir, Some(&mut recorder))?;
    let layout_bytes = std::fs::read(&args.layout)
        .with_context(|| format!("reading {}", args.layout.display()))?;
    recorder.attach("config.toml", "application/toml", meta.config_text.as_bytes());
    recorder.attach("layout.json", "application/json", &layout_bytes);
    recorder.finish().context("finishing run.mcap")?;
    Ok(())
}
