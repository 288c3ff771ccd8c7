//! `cairn settle LAYOUT.json`: the global check of a planned structure, and its report.

use std::path::{Path, PathBuf};

use anyhow::Context;
use std::collections::BTreeMap;

use cairn_physics::{GlobalReport, PhysicsConfig, StoneSettlement, settle_structure};
use cairn_planner::{
    Ground, LogLevel, PlacedStone, PlacementId, PlanObserver, Stone, StoneId, load_stone,
    mirror_image,
};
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
    /// Give the stones to the engine in reverse order (the report keeps the blueprint's order):
    /// a structure that stands only in one order stands by chance.
    #[arg(long)]
    pub reverse: bool,
}

/// `settle.json`. Its top level is the end of the check: with formwork, after it was struck;
/// `with_formwork` is then the first phase, inside the formwork.
#[derive(Clone, Debug, Serialize)]
struct SettleFile {
    schema: &'static str,
    version: u32,
    cairn_version: &'static str,
    stands: bool,
    /// Simulated time of the whole check, seconds (both phases with formwork).
    simulated_s: f64,
    limits: Limits,
    max_speed: f64,
    max_displacement: f64,
    stones: Vec<SettledEntry>,
    /// Whether the structure was checked in its formwork (then struck).
    formwork: bool,
    /// The phase inside the formwork, up to the moment it is struck.
    #[serde(skip_serializing_if = "Option::is_none")]
    with_formwork: Option<PhaseFile>,
}

/// One phase of the check in `settle.json`: the same fields as its top level.
#[derive(Clone, Debug, Serialize)]
struct PhaseFile {
    stands: bool,
    /// Simulated time at the end of the phase, seconds from the start.
    simulated_s: f64,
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
    /// Whether it is the stone's mirror image (layout.json's `mirrored`); written only when true.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    mirrored: bool,
    final_speed: f64,
    displacement: f64,
    rotation_deg: f64,
    stands: bool,
    /// Settled pose, same convention as layout.json: world = R·(scale·p) + t.
    settled: PoseEntry,
}

/// What layout.json says is placed at a placement: a stock stone, or its mirror image.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct StoneLabel {
    /// The stock stone's id (layout.json's `stone_id`).
    pub stone_id: u32,
    /// Its mirror image is placed (layout.json's `mirrored`).
    pub mirrored: bool,
}

impl StoneLabel {
    /// The label of the stone with id `id` in a list of `n_stock` stock stones followed by their
    /// mirror images (id `n_stock + k` is the mirror image of stock stone `k`).
    pub fn of(id: u32, n_stock: usize) -> StoneLabel {
        match (id as usize).checked_sub(n_stock) {
            Some(k) => StoneLabel { stone_id: k as u32, mirrored: true },
            None => StoneLabel { stone_id: id, mirrored: false },
        }
    }
}

/// A phase of the report as written to `settle.json`.
fn phase_file(
    stands: bool,
    simulated_s: f64,
    stones: &[StoneSettlement],
    placed: &[(&Stone, Isometry3<f64>)],
    labels: &[StoneLabel],
    physics: &PhysicsConfig,
) -> PhaseFile {
    let entries = stones
        .iter()
        .map(|s| {
            let stone = placed[s.placement.0].0;
            let label = labels[s.placement.0];
            SettledEntry {
                order: s.placement.0,
                stone_id: label.stone_id,
                mirrored: label.mirrored,
                final_speed: s.final_speed,
                displacement: s.displacement,
                rotation_deg: s.rotation_deg,
                stands: s.final_speed < physics.global_max_speed
                    && s.displacement < physics.global_max_displacement,
                settled: PoseEntry::from_isometry(&stone.file_pose(&s.settled_pose)),
            }
        })
        .collect::<Vec<_>>();
    PhaseFile {
        stands,
        simulated_s,
        max_speed: entries.iter().map(|e| e.final_speed).fold(0.0, f64::max),
        max_displacement: entries.iter().map(|e| e.displacement).fold(0.0, f64::max),
        stones: entries,
    }
}

/// One line of the verdict of a phase.
fn verdict_line(what: &str, phase: &PhaseFile, seconds: f64, physics: &PhysicsConfig) -> String {
    format!(
        "{what}: the structure {} (max speed {:.4} m/s, max displacement {:.4} m after {} s; \
         limits {} m/s, {} m)",
        if phase.stands { "stands" } else { "collapses" },
        phase.max_speed,
        phase.max_displacement,
        seconds,
        physics.global_max_speed,
        physics.global_max_displacement
    )
}

/// The most settle frames one global check hands the recording: its full rate (30 Hz) for up to
/// 30 s of simulated time, a lower rate beyond, so that `run.mcap` stays bounded however long the
/// simulation (`physics.duration` up to 10000 s, two phases with formwork).
pub const MAX_RECORDED_FRAMES: f64 = 900.0;

/// `physics` with its frame rate lowered so that the whole check (both phases with formwork)
/// yields at most [`MAX_RECORDED_FRAMES`] frames after the one at time 0 (plus one at the end of
/// each phase). The frame rate changes nothing but the frames.
fn recorded_rate(ground: &Ground, physics: &PhysicsConfig) -> PhysicsConfig {
    let phases = if ground.formwork.is_some() { 2.0 } else { 1.0 };
    let most = MAX_RECORDED_FRAMES / (physics.duration * phases);
    PhysicsConfig { frame_rate_hz: physics.frame_rate_hz.min(most), ..physics.clone() }
}

/// How many stones [`worst_line`] names.
const WORST_SHOWN: usize = 5;

/// One line naming the stones that moved most in a phase, largest displacement first (ties in
/// placement order): `worst stones: order 3 (stone_id 7) moved 0.0238 m at 0.0101 m/s; …`.
fn worst_line(phase: &PhaseFile) -> String {
    let mut worst: Vec<&SettledEntry> = phase.stones.iter().collect();
    worst.sort_by(|a, b| b.displacement.total_cmp(&a.displacement).then(a.order.cmp(&b.order)));
    let shown: Vec<String> = worst
        .iter()
        .take(WORST_SHOWN)
        .map(|e| {
            format!(
                "order {} (stone_id {}{}) moved {:.4} m at {:.4} m/s{}",
                e.order,
                e.stone_id,
                if e.mirrored { ", mirrored" } else { "" },
                e.displacement,
                e.final_speed,
                if e.stands { "" } else { ", over the limits" }
            )
        })
        .collect();
    if shown.is_empty() {
        "worst stones: none (no stones)".to_string()
    } else {
        format!("worst stones: {}", shown.join("; "))
    }
}

/// Runs the global check on placed stones (`labels`: what layout.json calls each), writes its
/// report to `out_file` (`settle.json`), records the animation into `recorder` and prints the
/// verdict. With formwork in `ground` the check has two phases (in the formwork, then struck),
/// each reported. With `reverse` the engine gets the stones in reverse order (the report keeps
/// theirs) and the verdict says so.
pub fn global_check(
    ground: &Ground,
    placed: &[(&Stone, Isometry3<f64>)],
    labels: &[StoneLabel],
    physics: &PhysicsConfig,
    out_file: &Path,
    reverse: bool,
    mut recorder: Option<&mut RunRecorder>,
) -> anyhow::Result<GlobalReport> {
    let mut stones: Vec<PlacedStone<'_>> =
        placed.iter().map(|(stone, pose)| PlacedStone { stone, pose: *pose }).collect();
    // The engine's index of each placement, and back.
    let n = stones.len();
    let placement = |k: PlacementId| if reverse { PlacementId(n - 1 - k.0) } else { k };
    if reverse {
        stones.reverse();
    }
    let mut on_frame = |frame: &cairn_physics::SettleFrame| {
        if let Some(recorder) = recorder.as_deref_mut() {
            let mut poses: Vec<(PlacementId, StoneId, Isometry3<f64>, f64)> = frame
                .stones
                .iter()
                .map(|s| (placement(s.placement), s.stone, s.pose, s.speed))
                .collect();
            poses.sort_by_key(|p| p.0);
            recorder.settle_frame(frame.time_s, frame.formwork, &poses);
        }
    };
    let mut report =
        settle_structure(ground, &stones, &recorded_rate(ground, physics), &mut on_frame)
            .context("running the global physical check")?;
    for phase in std::iter::once(&mut report.stones)
        .chain(report.with_formwork.as_mut().map(|p| &mut p.stones))
    {
        for s in phase.iter_mut() {
            s.placement = placement(s.placement);
        }
        phase.sort_by_key(|s| s.placement);
    }
    let with_formwork = report
        .with_formwork
        .as_ref()
        .map(|p| phase_file(p.stands, p.simulated_s, &p.stones, placed, labels, physics));
    let last =
        phase_file(report.stands, report.simulated_s, &report.stones, placed, labels, physics);
    let mut lines = Vec::new();
    let check = if reverse { "global check (stones in reverse order)" } else { "global check" };
    match &with_formwork {
        Some(first) => {
            lines.push(verdict_line(
                &format!("{check} in the formwork"),
                first,
                first.simulated_s,
                physics,
            ));
            lines.push(verdict_line(
                &format!("{check} after striking the formwork"),
                &last,
                last.simulated_s - first.simulated_s,
                physics,
            ));
        }
        None => lines.push(verdict_line(check, &last, last.simulated_s, physics)),
    }
    lines.push(worst_line(&last));
    let file = SettleFile {
        schema: "cairn.settle",
        version: 1,
        cairn_version: env!("CARGO_PKG_VERSION"),
        stands: last.stands,
        simulated_s: last.simulated_s,
        limits: Limits {
            max_speed: physics.global_max_speed,
            max_displacement: physics.global_max_displacement,
        },
        max_speed: last.max_speed,
        max_displacement: last.max_displacement,
        stones: last.stones,
        formwork: with_formwork.is_some(),
        with_formwork,
    };
    let json = serde_json::to_vec_pretty(&file).context("encoding settle.json")?;
    write_atomic(out_file, &json)?;
    for line in &lines {
        if let Some(recorder) = recorder.as_deref_mut() {
            recorder.on_message(LogLevel::Info, line);
        }
        #[allow(clippy::print_stdout, reason = "the verdict is the command's output")]
        {
            println!("{line}");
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
    /// The mirror image of each stock stone placed `mirrored` ([`cairn_planner::mirror_image`]),
    /// by stock id; their own ids follow the largest stock id of the layout.
    pub mirrors: BTreeMap<u32, Stone>,
}

impl LoadedLayout {
    /// Every placement: its stone (or mirror image) and its pose (world from canonical frame).
    pub fn placed(&self) -> Vec<(&Stone, Isometry3<f64>)> {
        self.layout
            .stones
            .iter()
            .map(|entry| {
                let stones = if entry.mirrored { &self.mirrors } else { &self.stones };
                let stone = &stones[&entry.stone_id];
                (stone, stone.canonical_pose(&entry.pose().to_isometry()))
            })
            .collect()
    }

    /// What each placement is, as layout.json says.
    pub fn labels(&self) -> Vec<StoneLabel> {
        self.layout
            .stones
            .iter()
            .map(|e| StoneLabel { stone_id: e.stone_id, mirrored: e.mirrored })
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
        let mesh_path = mesh_root.join(&entry.mesh);
        if let Some(stone) = stones.get(&entry.stone_id) {
            if stone.source != mesh_path || stone.scale != entry.scale {
                anyhow::bail!(
                    "{}: stone {} (order {}) has mesh {} at scale {}, but an earlier entry with \
                     the same stone_id has {} at scale {}",
                    path.display(),
                    entry.stone_id,
                    entry.order,
                    mesh_path.display(),
                    entry.scale,
                    stone.source.display(),
                    stone.scale
                );
            }
            continue;
        }
        // Loaded as the stock loads it (welded seams included), so it is the stone planned.
        let (stone, _) =
            load_stone(StoneId(entry.stone_id), entry.name.clone(), &mesh_path, entry.scale)
                .map_err(|err| {
                    anyhow::anyhow!(
                        "{}: stone {} (order {}): invalid stone mesh: {err}",
                        path.display(),
                        entry.stone_id,
                        entry.order
                    )
                })?;
        stones.insert(entry.stone_id, stone);
    }
    // Mirror images are made from the stone itself, as the planner makes them, so a mirrored
    // placement is the same solid here as in the plan.
    let first_mirror_id = stones.keys().next_back().map_or(0, |&id| id as usize + 1);
    let mut mirrors: BTreeMap<u32, Stone> = BTreeMap::new();
    for entry in layout.stones.iter().filter(|e| e.mirrored) {
        if mirrors.contains_key(&entry.stone_id) {
            continue;
        }
        let stone = &stones[&entry.stone_id];
        let id = StoneId((first_mirror_id + mirrors.len()) as u32);
        let mirror = mirror_image(stone, id)
            .with_context(|| format!("{}: mirroring {}", path.display(), stone.source.display()))?;
        mirrors.insert(entry.stone_id, mirror);
    }
    Ok(LoadedLayout { layout, settings, stones, mirrors })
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
    // One run per folder; an earlier settle's outputs go first, so none is left looking like this
    // one's (a plan's layout.json, structure.ply and structure.glb stay).
    let lock = crate::run_dir::lock_folder(&out_dir)?;
    crate::run_dir::remove_outputs(&lock, &out_dir, &["settle.json", "structure.png", "run.mcap"])?;
    let meta = RunMeta {
        version: env!("CARGO_PKG_VERSION").to_string(),
        seed: layout.seed,
        config_name: layout.config_path.clone(),
        config_text: toml::to_string(&settings.effective).unwrap_or_default(),
        expected_stones: placed.len(),
    };
    let mut recorder = RunRecorder::create(&out_dir.join("run.mcap"), &meta)?;
    for stone in stones.values().chain(loaded.mirrors.values()) {
        recorder.add_stone_mesh(stone.id, &stone.name, stone.mesh.mesh());
    }
    let ground = settings.target.ground();
    recorder.write_scene(&crate::run_log::ground_scene(&ground, &placed));
    let labels = loaded.labels();
    let report = global_check(
        &ground,
        &placed,
        &labels,
        &settings.physics,
        &out_dir.join("settle.json"),
        args.reverse,
        Some(&mut recorder),
    )?;
    // structure.png: the settled structure, each stone coloured by its final speed.
    let settled: Vec<(&Stone, Isometry3<f64>)> =
        placed.iter().zip(&report.stones).map(|((stone, _), s)| (*stone, s.settled_pose)).collect();
    let colours: Vec<[f64; 3]> =
        report.stones.iter().map(|s| crate::output::speed_rgb(s.final_speed)).collect();
    write_atomic(&out_dir.join("structure.png"), &crate::render::placed_png(&settled, &colours)?)?;
    let layout_bytes = std::fs::read(&args.layout)
        .with_context(|| format!("reading {}", args.layout.display()))?;
    recorder.attach("config.toml", "application/toml", meta.config_text.as_bytes());
    recorder.attach("layout.json", "application/json", &layout_bytes);
    recorder.finish().context("finishing run.mcap")?;
    drop(lock);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use cairn_planner::{Formwork, HalfSpace, TriMesh};
    use nalgebra::{Point3, Unit, Vector3};

    /// The frames the global check of a box resting on the ground hands the recording, with and
    /// without a formwork wall beside it, for `duration` seconds a phase at 50 steps a second.
    fn frames(formwork: bool, duration: f64) -> Vec<(f64, bool)> {
        let mesh = TriMesh::cuboid(Point3::origin(), Point3::new(0.1, 0.1, 0.1));
        let stone =
            Stone::from_mesh(StoneId(0), "box".into(), "box.obj".into(), 1.0, mesh).expect("box");
        let placed =
            [PlacedStone { stone: &stone, pose: stone.canonical_pose(&Isometry3::identity()) }];
        let wall = Formwork {
            walls: vec![HalfSpace {
                point: Point3::new(-0.01, 0.0, 0.0),
                normal: Unit::new_normalize(Vector3::x()),
            }],
            solids: Vec::new(),
            held: false,
        };
        let ground = Ground { formwork: formwork.then_some(wall), ..Ground::plane(0.0) };
        let physics = PhysicsConfig { duration, dt: 0.02, ..PhysicsConfig::default() };
        let mut seen = Vec::new();
        settle_structure(&ground, &placed, &recorded_rate(&ground, &physics), &mut |f| {
            seen.push((f.time_s, f.formwork));
        })
        .expect("the check");
        seen
    }

    #[test]
    fn the_recorded_frames_are_bounded_over_both_phases_together() {
        // 20 s a phase at the full 30 Hz would be 600 frames a phase, 1200 with formwork: over
        // the cap of 900 only once both phases count.
        assert!(20.0 * PhysicsConfig::default().frame_rate_hz * 2.0 > MAX_RECORDED_FRAMES);
        for formwork in [false, true] {
            let seen = frames(formwork, 20.0);
            let phases = if formwork { 2.0 } else { 1.0 };
            // The frame at time 0, at most MAX_RECORDED_FRAMES at the rate's multiples, and one
            // at the end of each phase.
            assert!(seen.len() as f64 <= 1.0 + MAX_RECORDED_FRAMES + phases, "{}", seen.len());
            // Spread over the whole check, to its end.
            let end = seen.last().expect("frames").0;
            assert!((end - 20.0 * phases).abs() < 1e-9, "{end}");
            if formwork {
                let held = seen.iter().filter(|(_, f)| *f).count();
                assert!(held > 400 && seen.len() - held > 400, "{held} of {}", seen.len());
            } else {
                // One phase of 20 s is within the cap: its full 30 Hz.
                assert_eq!(seen.len(), 1 + 600);
            }
        }
        // A short check keeps its full rate, both phases: 31 frames a second each.
        assert_eq!(frames(true, 1.0).len(), 1 + 30 + 30);
    }
}
