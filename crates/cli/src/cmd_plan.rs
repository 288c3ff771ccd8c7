//! `cairn plan CONFIG`: plan a structure and write its blueprint.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use cairn_planner::{
    AuditRecord, DrawMode, Layout, LogLevel, PlacedRecord, PlanObserver, PlanSummary, Progress,
    Quarter, QuarterImage, RejectedStep, SizeLimits, StabilityMode, StageReport, Stone, StopReason,
    energy_per_cubic_metre, plan, plan_dome, resume, resume_dome, whole_dome,
};

use crate::cmd_settle::StoneLabel;
use crate::config::LoadedConfig;
use crate::config::validate::{Flags, Settings, Target, validate};
use crate::glb::placed_glb;
use crate::layout_file::{
    AssemblyEntry, AuditEntry, ExactRecord, FlagsEntry, ImageEntry, LAYOUT_SCHEMA, LAYOUT_VERSION,
    LayoutFile, MetricsEntry, PhysicsEntry, PoseEntry, RejectedEntry, RejectedStepEntry,
    ResumeEntry, StabilityEntry, StageEntry, StoneEntry, SummaryEntry,
};
use crate::output::{colored_ply, order_color, order_rgb, write_atomic};
use crate::progress::CliObserver;
use crate::render::placed_png;
use crate::run_dir::{
    PartialLayout, RunObserver, fingerprint, lock_folder, read_partial, remove_old_outputs,
    stop_on_signals,
};
use crate::stock::{ScaleSource, load_stones};

/// Arguments of `cairn plan`.
#[derive(Clone, Debug, clap::Args)]
pub struct PlanArgs {
    /// The config file (TOML), e.g. assets/wall.toml; with --resume, by default the one the
    /// run was planned with.
    #[arg(required_unless_present = "resume")]
    pub config: Option<PathBuf>,
    /// Output folder; default: a folder named after the config, next to it.
    #[arg(long, conflicts_with = "resume")]
    pub out: Option<PathBuf>,
    /// Continue the interrupted or killed run whose partial layout.json is in this folder, to
    /// the result the uninterrupted run gives. Without CONFIG, the run's config and flags are
    /// used, from the folder the run was started in.
    #[arg(long, value_name = "DIR")]
    pub resume: Option<PathBuf>,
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
    /// Judge every placement that stands on fixed supports by all three assembly tests
    /// (equilibrium, release of its neighbours, the global check) and write each verdict to
    /// audit.jsonl, with their agreement in the summary. Needs `stability = "assembly"`, the
    /// local check, and a wall, arch or custom structure; the plan is the same as without it.
    #[arg(long, conflicts_with = "resume")]
    pub audit: bool,
}

/// A run stopped by SIGINT or SIGTERM: the partial blueprint is kept (exit code 130).
#[derive(Debug)]
pub struct Interrupted(pub String);

impl std::fmt::Display for Interrupted {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for Interrupted {}

/// A partial run read back for `--resume`.
struct Partial {
    layout: LayoutFile,
    state: ResumeEntry,
}

/// Runs `cairn plan`.
pub fn run(args: &PlanArgs, quiet: bool) -> anyhow::Result<()> {
    // A resumed run locks its folder before reading the partial blueprint in it.
    let mut lock = None;
    let mut partial = None;
    let mut flags = Flags {
        seed: args.seed,
        stones: args.stones.clone(),
        scale: args.scale,
        strict: args.strict,
        out: args.out.clone(),
    };
    let mut config_path = args.config.clone();
    if let Some(dir) = &args.resume {
        if !dir.join("layout.json").is_file() {
            anyhow::bail!("{}: no layout.json to resume in this folder", dir.display());
        }
        let dir =
            std::path::absolute(dir).with_context(|| format!("resolving {}", dir.display()))?;
        lock = Some(lock_folder(&dir)?);
        let (layout, state) = read_partial(&dir)?;
        if config_path.is_none() {
            // The run's own config and flags, from the folder it was started in.
            std::env::set_current_dir(&state.working_dir).with_context(|| {
                format!(
                    "{}: entering the folder the run was started in, {}",
                    dir.join("layout.json").display(),
                    state.working_dir
                )
            })?;
            config_path = Some(PathBuf::from(&layout.config_path));
            flags = Flags {
                seed: state.flags.seed,
                stones: state.flags.stones.clone(),
                scale: state.flags.scale,
                strict: state.flags.strict,
                out: None,
            };
        }
        flags.out = Some(dir);
        partial = Some(Partial { layout, state });
    }
    let config_path = config_path.context("no config file given")?;
    let config = LoadedConfig::read(&config_path)?;
    let mut settings = validate(&config, &flags)?;
    if args.audit {
        let dome = matches!(settings.target, Target::Dome { .. });
        if settings.plan.stability != StabilityMode::Assembly || !settings.local_check || dome {
            anyhow::bail!(
                "{}: --audit needs [planner] stability = \"assembly\" and [physics] local_check \
                 = true, on a wall, arch or custom structure (a dome's segments have no global \
                 check)",
                config.path.display()
            );
        }
        settings.plan.audit = true;
    }
    let settings = settings;
    let stock = &settings.stock;
    // Stones that cannot fit the structure, or are a couple of voxels across, are refused here
    // (with a hint at the unit scale), before any kernel is built.
    let limits = match &settings.target {
        Target::Structure(structure) => SizeLimits::of_structure(structure),
        Target::Dome { params, .. } => SizeLimits::of_dome(params),
    };
    let scale_source = if args.stones.is_some() { ScaleSource::Flag } else { ScaleSource::Config };
    let mut stones =
        load_stones(&stock.pattern, stock.scale, stock.strict, Some(&limits), scale_source)?;
    // Stones `n_stock..` (a whole dome's mirror images) are the mirror images of stones `0..n_stock`.
    let n_stock = stones.len();
    let out_dir = &settings.out_dir;
    let fingerprint = fingerprint(&settings.effective, settings.seed, &stones)?;
    if let Some(partial) = &partial
        && partial.state.fingerprint != fingerprint
    {
        anyhow::bail!(
            "{}: the run was planned with another config, seed, stock or cairn version \
             (fingerprint {}, now {fingerprint}); resume it with the same ones",
            out_dir.join("layout.json").display(),
            partial.state.fingerprint
        );
    }
    let lock = match lock {
        Some(lock) => lock,
        None => lock_folder(out_dir)?,
    };
    // Nothing of an earlier run stays beside this one's outputs; a resumed run keeps its partial
    // blueprint until the next placement replaces it.
    remove_old_outputs(&lock, out_dir, partial.as_ref().map(|_| "layout.json"))?;
    let stop = stop_on_signals()?;

    let mut recorder = if settings.mcap {
        let meta = crate::run_log::RunMeta {
            version: env!("CARGO_PKG_VERSION").to_string(),
            seed: settings.seed,
            config_name: config.path.display().to_string(),
            config_text: config.text.clone(),
            expected_stones: settings.plan.max_stones.unwrap_or(stones.len()).min(stones.len()),
        };
        let mut recorder = crate::run_log::RunRecorder::create(&out_dir.join("run.mcap"), &meta)?;
        let scene = match &settings.target {
            Target::Structure(structure) => crate::run_log::scene_of(structure),
            Target::Dome { .. } => crate::run_log::ground_scene(&settings.target.ground(), &[]),
        };
        recorder.write_scene(&scene);
        recorder.add_stone_meshes(&stones);
        Some(recorder)
    } else {
        None
    };
    let settler = settings
        .local_physics()
        .map(|physics| cairn_physics::RapierSettler { config: physics.clone() });
    // A run that draws every stone once builds their colliders on every thread at once, rather
    // than one by one as the checks meet them (a decomposition takes tens of milliseconds a
    // stone); one that draws with replacement (an arch meets a few dozen of the stock), or places
    // only a few, builds them as it goes.
    let every_stone = settings.plan.draw == DrawMode::WithoutReplacement
        && settings.plan.max_stones.is_none_or(|max| 2 * max >= stones.len());
    if let Some(physics) = settings.local_physics().filter(|_| every_stone) {
        cairn_physics::prepare_colliders(&stones, physics.collider);
    }
    let expected = match (settings.plan.max_stones, settings.plan.draw, &settings.target) {
        (Some(max), _, _) => Some(max as u64),
        (None, DrawMode::WithoutReplacement, Target::Structure(_)) => Some(stones.len() as u64),
        _ => None,
    };
    let started = Instant::now();
    // A resumed run's time goes on from the partial run's.
    let time_before = partial.as_ref().map_or(0.0, |p| p.layout.summary.total_s);
    // The blueprint names the config as the run was given it.
    let config_label = partial
        .as_ref()
        .map_or_else(|| config.path.display().to_string(), |p| p.layout.config_path.clone());
    let working_dir = std::env::current_dir().context("reading the working folder")?;
    let resume_flags = partial.as_ref().map_or_else(
        || FlagsEntry {
            seed: flags.seed,
            stones: flags.stones.clone(),
            scale: flags.scale,
            strict: flags.strict,
        },
        |p| p.state.flags.clone(),
    );
    let resume_dir = partial
        .as_ref()
        .map_or_else(|| working_dir.display().to_string(), |p| p.state.working_dir.clone());
    let mut whole_parts: Option<(Vec<Stone>, Vec<QuarterImage>)> = None;
    let last_partial: Option<Vec<u8>>;
    let audit: Vec<AuditRecord>;
    let layout = {
        let next = recorder.as_mut().map(|r| r as &mut dyn PlanObserver);
        let mut bar = CliObserver::new(expected, quiet, next);
        // A dome's partial blueprint is its planned quarter so far (a whole dome is made from
        // the finished quarter).
        let partial_layout: Box<PartialLayout<'_>> = {
            let (config, settings, stones) = (&config, &settings, &stones);
            let (fingerprint, config_label) = (fingerprint.clone(), config_label.clone());
            let (resume_flags, resume_dir) = (resume_flags.clone(), resume_dir.clone());
            Box::new(move |progress: &Progress<'_>, summary: &PlanSummary| {
                let mut file = layout_file(
                    config,
                    &config_label,
                    settings,
                    &Shapes { stones, n_stock, images: None },
                    progress.placed,
                    summary,
                    None,
                    time_before + started.elapsed().as_secs_f64(),
                )?;
                file.complete = false;
                file.resume = Some(ResumeEntry {
                    fingerprint: fingerprint.clone(),
                    working_dir: resume_dir.clone(),
                    flags: resume_flags.clone(),
                    step_seconds: progress.step_seconds.to_vec(),
                    rejected: progress.rejected.iter().map(RejectedStepEntry::of).collect(),
                    placed: progress.placed.iter().map(ExactRecord::of).collect(),
                    segment_steps: progress.segment_steps.to_vec(),
                });
                Ok(file)
            })
        };
        let mut observer = RunObserver {
            inner: &mut bar,
            stop: stop.clone(),
            partial: Some(partial_layout),
            layout_path: out_dir.join("layout.json"),
            last_json: None,
            error: None,
            last_write: None,
            stopping: false,
        };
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
                settings.target.kind(),
                stones.len(),
                settings.plan.placement.rotations.len(),
                settings.voxel_size
            ),
        );
        let settler = settler.as_ref().map(|s| s as &dyn cairn_planner::Settler);
        // The partial run's steps, exactly.
        let recorded = match &partial {
            Some(partial) => {
                let placed: Vec<PlacedRecord> =
                    partial.state.placed.iter().map(ExactRecord::record).collect();
                let rejected = partial
                    .state
                    .rejected
                    .iter()
                    .map(|entry| {
                        entry.step().with_context(|| {
                            format!(
                                "{}: step {}: unknown rejection `{}`",
                                out_dir.join("layout.json").display(),
                                entry.step,
                                entry.reason
                            )
                        })
                    })
                    .collect::<anyhow::Result<Vec<RejectedStep>>>()?;
                Some((placed, rejected))
            }
            None => None,
        };
        // The stages judged so far, as the partial blueprint recorded them.
        let stages: Vec<StageReport> = partial.as_ref().map_or_else(Vec::new, |partial| {
            partial
                .layout
                .summary
                .stages
                .iter()
                .map(|stage| StageReport {
                    layer: stage.layer.saturating_sub(1),
                    n_placed: stage.placed,
                    stands: stage.stands,
                    max_displacement: stage.max_displacement,
                    max_speed: stage.max_speed,
                    worst: stage.worst,
                })
                .collect()
        });
        let progress =
            partial.as_ref().zip(recorded.as_ref()).map(|(partial, (placed, rejected))| Progress {
                placed,
                rejected,
                step_seconds: &partial.state.step_seconds,
                segment_steps: &partial.state.segment_steps,
                stages: &stages,
            });
        let result = match (&settings.target, &progress) {
            (Target::Structure(structure), None) => {
                plan(structure, &stones, &settings.plan, settler, &mut observer)
            }
            (Target::Structure(structure), Some(progress)) => {
                resume(structure, &stones, &settings.plan, settler, &mut observer, progress)
            }
            (Target::Dome { params, whole }, progress) => {
                match progress {
                    None => plan_dome(params, &stones, &settings.plan, settler, &mut observer),
                    Some(progress) => resume_dome(
                        params,
                        &stones,
                        &settings.plan,
                        settler,
                        &mut observer,
                        progress,
                    ),
                }
                .and_then(|dome| {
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
                    // An interrupted dome keeps its planned quarter only.
                    if !*whole || dome.layout.summary.stop == StopReason::Interrupted {
                        return Ok(dome.layout);
                    }
                    let whole = whole_dome(&dome.layout, &stones)?;
                    observer.on_message(
                        LogLevel::Info,
                        &format!(
                            "whole dome: {} stones, the quarter's {} and their images across \
                             φ = 0° and φ = 90° (mirror-image stones) and across both (turned \
                             180°)",
                            whole.layout.placed.len(),
                            dome.layout.placed.len()
                        ),
                    );
                    whole_parts = Some((whole.stones, whole.images));
                    Ok(whole.layout)
                })
            }
        };
        let write_error = observer.error.take();
        last_partial = observer.last_json.take();
        drop(observer);
        bar.finish();
        audit = std::mem::take(&mut bar.audit);
        if let Some(err) = write_error {
            return Err(err.context("writing the partial blueprint"));
        }
        result
            .map_err(|err| Settings::planner_error(&config, err))
            .with_context(|| format!("planning {}", config.path.display()))?
    };
    let images: Option<Vec<QuarterImage>> = whole_parts.map(|(whole_stones, images)| {
        stones = whole_stones;
        images
    });
    if let Some(recorder) = recorder.as_mut() {
        recorder.add_stone_meshes(&stones[n_stock..]);
    }
    let layout_path = out_dir.join("layout.json");
    if layout.summary.stop == StopReason::Interrupted {
        // The partial blueprint is on disk: the planner's last checkpoint, made when it stopped.
        let json = last_partial.context("the interrupted run made no checkpoint")?;
        if let Some(mut recorder) = recorder {
            recorder.attach("config.toml", "application/toml", config.text.as_bytes());
            recorder.attach("layout.json", "application/json", &json);
            recorder.finish().context("finishing run.mcap")?;
        }
        return Err(Interrupted(format!(
            "interrupted after {} draws, {} stones placed; the partial blueprint is {} (continue \
             with `cairn plan --resume {}`)",
            layout.summary.n_drawn,
            layout.summary.n_placed,
            layout_path.display(),
            out_dir.display()
        ))
        .into());
    }
    let labels: Vec<StoneLabel> =
        layout.placed.iter().map(|r| StoneLabel::of(r.stone.0, n_stock)).collect();
    let placed: Vec<(&Stone, nalgebra::Isometry3<f64>)> = layout
        .placed
        .iter()
        .map(|record| (&stones[record.stone.0 as usize], record.pose))
        .collect();
    let exact = crate::cmd_check::check(&settings.target, &placed, settings.plan.tolerance);
    let total_s = time_before + started.elapsed().as_secs_f64();
    let layout_file = layout_file(
        &config,
        &config_label,
        &settings,
        &Shapes { stones: &stones, n_stock, images: images.as_deref() },
        &layout.placed,
        &layout.summary,
        Some(&exact),
        total_s,
    )?;
    let json = serde_json::to_vec_pretty(&layout_file).context("encoding layout.json")?;
    write_atomic(&layout_path, &json)?;
    let ply = structure_ply(&stones, &layout).context("structure.ply")?;
    write_atomic(&out_dir.join("structure.ply"), &ply)?;
    let colours: Vec<[f64; 3]> = (0..placed.len()).map(|k| order_rgb(k, placed.len())).collect();
    let stone_ids: Vec<u32> = labels.iter().map(|l| l.stone_id).collect();
    write_atomic(&out_dir.join("structure.glb"), &placed_glb(&placed, &stone_ids, &colours))?;
    write_atomic(&out_dir.join("structure.png"), &placed_png(&placed, &colours)?)?;
    let planned = layout_file.stones.iter().filter(|stone| stone.image_of.is_none()).count();
    print_summary(&layout_file.structure, &layout_file.summary, planned, out_dir);
    if settings.plan.audit {
        write_atomic(&out_dir.join("audit.jsonl"), &audit_jsonl(&audit, &stones, n_stock)?)?;
        #[allow(clippy::print_stdout, reason = "the CLI's report")]
        {
            println!("{}", audit_summary(&audit));
        }
    }

    if !exact.passes() {
        observer_warning(&format!(
            "the exact check finds stones beyond the {:.3} mm tolerance (`cairn check {}` lists \
             them)",
            settings.plan.tolerance * 1e3,
            layout_path.display()
        ));
    }
    // Which stones would fall when let go, in their own 3D panel of the layout.
    if let Some(recorder) = recorder.as_mut() {
        let falls: Vec<crate::run_log::FallStone> = layout
            .placements()
            .filter_map(|(id, record)| {
                let fall = exact.stones.get(id.0)?.drop?;
                Some(crate::run_log::FallStone {
                    placement: id,
                    stone: record.stone,
                    pose: record.pose,
                    fall,
                })
            })
            .collect();
        recorder.write_falls(&falls, settings.plan.tolerance);
    }
    // Where the finished structure is weakest, in its own 3D panel of the layout.
    if let (Some(recorder), Some(report)) = (recorder.as_mut(), layout.summary.assembly.as_ref()) {
        let margins: Vec<crate::run_log::MarginStone> = layout
            .placements()
            .map(|(id, record)| crate::run_log::MarginStone {
                placement: id,
                stone: record.stone,
                pose: record.pose,
                support_margin: Some(report.support_margin[id.0]).filter(|m| m.is_finite()),
                residual: report.residual[id.0],
            })
            .collect();
        recorder.write_margins(&margins);
    }
    // A run that placed nothing is a failure (below); its empty blueprint is still written.
    let nothing_placed = layout.placed.is_empty();
    if let Some(physics) = settings.global_physics().filter(|_| !nothing_placed) {
        let ground = settings.target.ground();
        let settle = out_dir.join("settle.json");
        crate::cmd_settle::global_check(
            &ground,
            &placed,
            &labels,
            physics,
            &settle,
            false,
            recorder.as_mut(),
        )?;
        // The planner judged every stage in both orders: so is the finished structure (its
        // report beside the first, not recorded).
        if settings.plan.global_both_orders {
            let reversed = out_dir.join("settle-reversed.json");
            crate::cmd_settle::global_check(
                &ground, &placed, &labels, physics, &reversed, true, None,
            )?;
        }
    }
    if let Some(mut recorder) = recorder {
        recorder.attach("config.toml", "application/toml", config.text.as_bytes());
        recorder.attach("layout.json", "application/json", &json);
        recorder.finish().context("finishing run.mcap")?;
    }
    if nothing_placed {
        anyhow::bail!(
            "{}: {}",
            config.path.display(),
            nothing_placed_reason(&layout.summary, &stones[..n_stock], &limits)
        );
    }
    drop(lock);
    if layout.summary.stop == cairn_planner::StopReason::DrawBudget {
        anyhow::bail!(
            "{}: the draw budget of {} draws (`planner.max_draws`) ran out before the {} was \
             complete{}; the partial plan is in {}",
            config.path.display(),
            layout.summary.n_drawn,
            settings.target.kind(),
            match layout.summary.closed {
                Some(false) => " (the arch did not close)",
                _ => "",
            },
            out_dir.display()
        );
    }
    Ok(())
}

/// The stones a layout's records name and where each placement comes from.
struct Shapes<'a> {
    /// The stock, then (a whole dome) the mirror images of its stones.
    stones: &'a [Stone],
    /// The stock's size.
    n_stock: usize,
    /// A whole dome: each placement's planned placement and quarter.
    images: Option<&'a [QuarterImage]>,
}

/// The blueprint of `placed` (a complete run's when `exact`, its validation, is given; the caller
/// marks a partial one).
#[allow(clippy::too_many_arguments, reason = "one call per kind of blueprint, all named")]
fn layout_file(
    config: &LoadedConfig,
    config_label: &str,
    settings: &Settings,
    shapes: &Shapes<'_>,
    placed: &[PlacedRecord],
    summary: &PlanSummary,
    exact: Option<&cairn_planner::exact::CheckReport>,
    total_s: f64,
) -> anyhow::Result<LayoutFile> {
    let mesh_root = std::path::absolute(&config.base_dir)
        .with_context(|| format!("resolving {}", config.base_dir.display()))?;
    let entries = placed
        .iter()
        .enumerate()
        .map(|(id, record)| {
            let id = cairn_planner::PlacementId(id);
            // The shape placed (the stock stone or its mirror image) gives the poses; the stock
            // stone its id, name, mesh and scale.
            let stone = &shapes.stones[record.stone.0 as usize];
            let label = StoneLabel::of(record.stone.0, shapes.n_stock);
            let stock = &shapes.stones[label.stone_id as usize];
            let image_of = shapes.images.and_then(|images| {
                let image = images[id.0];
                (image.quarter != Quarter::Planned).then(|| ImageEntry {
                    order: image.planned.0,
                    planes: image.quarter.planes().iter().map(|p| plane_name(*p).into()).collect(),
                })
            });
            let placement = &record.placement;
            // The layout's poses map file points: world = pose·(scale·p).
            let final_pose = PoseEntry::from_isometry(&stone.file_pose(&record.pose));
            let source = std::path::absolute(&stock.source).unwrap_or(stock.source.clone());
            let mesh = source.strip_prefix(&mesh_root).unwrap_or(&source);
            StoneEntry {
                order: id.0,
                stone_id: label.stone_id,
                name: stock.name.clone(),
                mesh: mesh.to_string_lossy().replace('\\', "/"),
                scale: stock.scale,
                mirrored: label.mirrored,
                image_of,
                position: final_pose.position,
                orientation: final_pose.orientation,
                planned: PoseEntry::from_isometry(&stone.file_pose(&placement.pose)),
                voxel_pose: Some(PoseEntry::from_isometry(&stone.file_pose(&placement.voxel_pose))),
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
                assembly: summary.assembly.as_ref().map(|report| AssemblyEntry {
                    residual: report.residual[id.0],
                    support_margin: Some(report.support_margin[id.0]).filter(|m| m.is_finite()),
                }),
                fall_m: exact.and_then(|e| e.stones.get(id.0)).and_then(|s| s.drop),
            }
        })
        .collect();
    let s = summary;
    let (dry, mortar) = energy_per_cubic_metre(s.density);
    let config_json = serde_json::to_value(&settings.effective).context("encoding the config")?;
    Ok(LayoutFile {
        schema: LAYOUT_SCHEMA.into(),
        version: LAYOUT_VERSION,
        complete: true,
        cairn_version: env!("CARGO_PKG_VERSION").into(),
        seed: settings.seed,
        config_path: config_label.to_string(),
        mesh_root: mesh_root.display().to_string(),
        structure: settings.target.kind().into(),
        voxel_size: settings.voxel_size,
        config: config_json,
        stones: entries,
        summary: SummaryEntry {
            drawn: s.n_drawn,
            placed: s.n_placed,
            rejected: RejectedEntry {
                no_feasible_position: s.n_no_feasible,
                not_stable: s.n_not_stable,
                physics: s.n_physics_rejected,
                no_exact_position: s.n_no_exact,
                settled_out_of_place: s.n_settled_out_of_place,
                assembly: s.n_assembly_rejected,
                check_failed: s.n_check_failed,
            },
            physics_checked: s.physics_checked,
            stop_reason: s.stop.as_str().into(),
            height: s.top_z,
            stone_volume: s.stone_volume,
            structure_volume: s.structure_volume,
            packing_density: s.density,
            closed: s.closed,
            assembly_stands: s.assembly.as_ref().map(|report| report.stands),
            stages: s
                .stages
                .iter()
                .map(|stage| StageEntry {
                    layer: stage.layer + 1,
                    placed: stage.n_placed,
                    stands: stage.stands,
                    max_displacement: stage.max_displacement,
                    max_speed: stage.max_speed,
                    worst: stage.worst,
                })
                .collect(),
            energy_dry_gj_per_m3: dry,
            energy_mortar_gj_per_m3: mortar,
            median_step_s: median(&s.step_seconds),
            total_s,
            max_overlap_m: exact.map(|e| e.max_overlap()),
            max_boundary_breach_m: exact.map(|e| e.max_boundary_breach()),
            max_ground_penetration_m: exact.map(|e| e.max_ground()),
            max_fall_m: exact.and_then(|e| e.max_drop()),
            falls_over_tolerance: exact.map(|e| e.falling_beyond(e.tolerance)),
        },
        resume: None,
    })
}

/// All placed stones as one coloured mesh, blue first, red last.
fn structure_ply(stones: &[Stone], layout: &Layout) -> anyhow::Result<Vec<u8>> {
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

/// The name of a mirror plane in layout.json.
fn plane_name(plane: cairn_planner::MirrorPlane) -> &'static str {
    match plane {
        cairn_planner::MirrorPlane::Phi0 => "phi0",
        cairn_planner::MirrorPlane::Phi90 => "phi90",
    }
}

/// audit.jsonl: one [`AuditEntry`] per line, in the order judged.
fn audit_jsonl(
    records: &[AuditRecord],
    stones: &[Stone],
    n_stock: usize,
) -> anyhow::Result<Vec<u8>> {
    let mut out = Vec::new();
    for r in records {
        let stone = &stones[r.stone.0 as usize];
        let entry = AuditEntry {
            step: r.step,
            stone_id: StoneLabel::of(r.stone.0, n_stock).stone_id,
            attempt: r.attempt,
            pose: PoseEntry::from_isometry(&stone.file_pose(&r.pose)),
            stones: r.n_stones,
            equilibrium: r.equilibrium_stands,
            residual: r.residual,
            support_margin_mm: Some(r.support_margin * 1e3).filter(|m| m.is_finite()),
            release: r.release_stands,
            global: r.global_stands,
            max_displacement: r.max_displacement,
            max_speed: r.max_speed,
            accepted: r.accepted,
        };
        serde_json::to_writer(&mut out, &entry).context("encoding audit.jsonl")?;
        out.push(b'\n');
    }
    Ok(out)
}

/// How often each assembly test, and the two together (as the planner runs them), gives the
/// global check's verdict on the audited placements: one line per test.
fn audit_summary(records: &[AuditRecord]) -> String {
    let accepted = records.iter().filter(|r| r.accepted).count();
    let mut text = format!(
        "  audit             {} placements judged by every test ({accepted} placed); against the \
         global check (stand/stand, fall/fall, stands/falls, falls/stands):",
        records.len()
    );
    type Test = fn(&AuditRecord) -> bool;
    let tests: [(&str, Test); 3] = [
        ("equilibrium", |r| r.equilibrium_stands),
        ("release", |r| r.release_stands),
        ("both", |r| r.equilibrium_stands && r.release_stands),
    ];
    for (name, test) in tests {
        let count = |t: bool, g: bool| {
            records.iter().filter(|r| test(r) == t && r.global_stands == g).count()
        };
        let (ss, ff, sf, fs) =
            (count(true, true), count(false, false), count(true, false), count(false, true));
        text.push_str(&format!(
            "\n    {name:<15} agrees on {} of {}: {ss}, {ff}, {sf}, {fs}",
            ss + ff,
            records.len()
        ));
    }
    text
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
/// The summary of a run; `planned` of the `s.placed` stones were planned (the others are a whole
/// dome's mirror images).
fn print_summary(kind: &str, s: &SummaryEntry, planned: usize, out_dir: &Path) {
    println!("cairn plan: {}", s.stop_reason.replace('_', " "));
    println!("  stones drawn      {}", s.drawn);
    if planned == s.placed {
        println!("  stones placed     {}", s.placed);
    } else {
        println!(
            "  stones placed     {planned} in the planned quarter, {} in the whole dome",
            s.placed
        );
    }
    println!(
        "  rejected          {} (no feasible position {}, not stable {}, no exact position {}, \
         physics {}, settled out of place {}, assembly {}{})",
        s.rejected.no_feasible_position
            + s.rejected.not_stable
            + s.rejected.no_exact_position
            + s.rejected.physics
            + s.rejected.settled_out_of_place
            + s.rejected.assembly
            + s.rejected.check_failed,
        s.rejected.no_feasible_position,
        s.rejected.not_stable,
        s.rejected.no_exact_position,
        s.rejected.physics,
        s.rejected.settled_out_of_place,
        s.rejected.assembly,
        if s.rejected.check_failed > 0 {
            format!(", check failed {}", s.rejected.check_failed)
        } else {
            String::new()
        }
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
    if let Some(stands) = s.assembly_stands {
        println!(
            "  assembly test     {}",
            if stands { "stands (every stone free)" } else { "does not stand" }
        );
    }
    if !s.stages.is_empty() {
        let standing = s.stages.iter().filter(|stage| stage.stands).count();
        let first_fall = s.stages.iter().find(|stage| !stage.stands);
        println!(
            "  stages            {standing} of {} stand with every stone free{}",
            s.stages.len(),
            first_fall.map_or(String::new(), |stage| format!(
                " (first to fall: {} stones, layer {})",
                stage.placed, stage.layer
            ))
        );
    }
    println!(
        "  exact check       deepest overlap {:.3} mm, farthest out of the boundary {:.3} mm, \
         deepest into the ground {:.3} mm",
        s.max_overlap_m.unwrap_or(0.0) * 1e3,
        s.max_boundary_breach_m.unwrap_or(0.0) * 1e3,
        s.max_ground_penetration_m.unwrap_or(0.0) * 1e3
    );
    if let (Some(fall), Some(over)) = (s.max_fall_m, s.falls_over_tolerance) {
        println!(
            "  let go            {over} stones would fall more than the tolerance onto what is \
             under them (farthest {:.3} mm)",
            fall * 1e3
        );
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

/// Why a run placed no stone, in one line: what became of the draws, and the sizes that decide
/// whether a stone can fit (the stones', the voxel's and the structure's).
fn nothing_placed_reason(summary: &PlanSummary, stones: &[Stone], limits: &SizeLimits) -> String {
    let reasons = [
        (summary.n_no_feasible, "found no feasible position"),
        (summary.n_not_stable, "were not stable by ST"),
        (summary.n_no_exact, "could not be cleared exactly"),
        (summary.n_physics_rejected, "failed the physical check"),
        (summary.n_settled_out_of_place, "settled out of place"),
        (summary.n_check_failed, "failed their check"),
    ];
    let what: Vec<String> = reasons
        .iter()
        .filter(|(n, _)| *n > 0)
        .map(|(n, why)| format!("{n} of {} draws {why}", summary.n_drawn))
        .collect();
    let sizes = stones.iter().map(Stone::largest_dimension);
    let (smallest, largest) =
        sizes.fold((f64::INFINITY, 0.0f64), |(lo, hi), d| (lo.min(d), hi.max(d)));
    let e = limits.extents;
    format!(
        "no stone was placed: {}; the stones are {smallest:.3}–{largest:.3} m across, the voxel is \
         {} m, the {} {:.3} × {:.3} × {:.3} m",
        if what.is_empty() { format!("{} draws", summary.n_drawn) } else { what.join(", ") },
        limits.voxel_size,
        limits.kind,
        e.x,
        e.y,
        e.z
    )
}

/// A warning on stderr (shown even with `--quiet`: it is about the result).
#[allow(clippy::print_stderr, reason = "warnings belong on stderr")]
fn observer_warning(message: &str) {
    eprintln!("warning: {message}");
}
