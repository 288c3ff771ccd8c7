//! `cairn check LAYOUT.json`: the exact validator of a blueprint, on the real meshes.

use std::path::PathBuf;

use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::Instant;

use cairn_planner::assembly::{Assembly, Block, contact_shape};
use cairn_planner::exact::{CheckReport, Solid, check_placements};
use cairn_planner::{PlacedStone, Stone, closure_stage, stage_ground};
use nalgebra::Isometry3;

use crate::cmd_settle::load_layout;
use crate::config::validate::Target;

/// Arguments of `cairn check`.
#[derive(Clone, Debug, clap::Args)]
pub struct CheckArgs {
    /// A layout written by `cairn plan`.
    pub layout: PathBuf,
    /// The largest interpenetration or breach that passes, metres.
    #[arg(long, default_value_t = cairn_planner::DEFAULT_TOLERANCE)]
    pub tolerance: f64,
    /// Also fail when a stone would fall farther than this, metres, if let go at its pose onto
    /// what is under it (the falls are always reported; without this flag they do not decide).
    #[arg(long)]
    pub max_fall: Option<f64>,
    /// Rows of the table of worst stones.
    #[arg(long, default_value_t = 10)]
    pub rows: usize,
    /// Also run the assembly test (rigid-block equilibrium, every stone free) on the layout.
    #[arg(long)]
    pub assembly: bool,
    /// Judge every construction stage (the first n stones, for every n) with the assembly test
    /// and with the rapier global check, and report where they agree. The global check judges the
    /// stages as the planner does: an arch stands on its held formwork until it closes.
    #[arg(long)]
    pub stages: bool,
}

/// The validator on placed stones of a target.
pub fn check(target: &Target, placed: &[(&Stone, Isometry3<f64>)], tolerance: f64) -> CheckReport {
    let stones: Vec<PlacedStone<'_>> =
        placed.iter().map(|(stone, pose)| PlacedStone { stone, pose: *pose }).collect();
    check_placements(&target.region(), &target.ground(), &stones, tolerance)
}

/// Runs `cairn check`; `Ok(false)` when something exceeds the tolerance.
pub fn run(args: &CheckArgs) -> anyhow::Result<bool> {
    if !(args.tolerance.is_finite() && args.tolerance >= 0.0) {
        anyhow::bail!(
            "--tolerance: must be a non-negative number of metres, got {}",
            args.tolerance
        );
    }
    if let Some(max) = args.max_fall
        && !(max.is_finite() && max >= 0.0)
    {
        anyhow::bail!("--max-fall: must be a non-negative number of metres, got {max}");
    }
    let loaded = load_layout(&args.layout)?;
    let placed = loaded.placed();
    let report = check(&loaded.settings.target, &placed, args.tolerance);
    let names: Vec<&str> = placed.iter().map(|(stone, _)| stone.name.as_str()).collect();
    let text = render(&report, &names, args.rows);
    #[allow(clippy::print_stdout, reason = "the command's report")]
    {
        print!("{}: {}", args.layout.display(), text);
    }
    let mut passes = report.passes();
    if let Some(max) = args.max_fall {
        let falling = report.falling_beyond(max);
        #[allow(clippy::print_stdout, reason = "the command's report")]
        {
            println!(
                "  falls beyond --max-fall {:.3} mm: {falling} stones: {}",
                max * 1e3,
                if falling == 0 { "pass" } else { "FAIL" }
            );
        }
        passes &= falling == 0;
    }
    if args.assembly || args.stages {
        passes &= assembly(&loaded, &placed, &names, args)?;
    }
    Ok(passes)
}

/// One construction stage's verdicts: the assembly test's, and the global check's (with `--stages`).
type Stage = (bool, Option<bool>);

/// The assembly test of the layout, and with `--stages` of every construction stage beside the
/// rapier global check.
#[allow(clippy::print_stdout, reason = "the command's report")]
fn assembly(
    loaded: &crate::cmd_settle::LoadedLayout,
    placed: &[(&Stone, Isometry3<f64>)],
    names: &[&str],
    args: &CheckArgs,
) -> anyhow::Result<bool> {
    let settings = &loaded.settings;
    let params = settings.plan.assembly;
    let ground = settings.target.ground();
    let mut assembly = Assembly::new(&ground, params);
    // One shape per stone (a stone placed many times, or its mirror image, by its own id).
    let mut shapes: BTreeMap<u32, Arc<Solid>> = BTreeMap::new();
    let mut stages: Vec<Stage> = Vec::new();
    // The planner's stages: an arch stands on its held formwork until it closes, struck after.
    let all: Vec<PlacedStone<'_>> =
        placed.iter().map(|(stone, pose)| PlacedStone { stone, pose: *pose }).collect();
    let structure = match &settings.target {
        Target::Structure(structure) => Some(structure.as_ref()),
        Target::Dome { .. } => None,
    };
    let closes_at = structure.and_then(|s| closure_stage(s, settings.plan.contact_tolerance, &all));
    let started = Instant::now();
    let mut assess_s = Vec::new();
    for (n, (stone, pose)) in placed.iter().enumerate() {
        let shape = shapes
            .entry(stone.id.0)
            .or_insert_with(|| Arc::new(contact_shape(&stone.mesh, &params)))
            .clone();
        assembly.push(Block::new(shape, *pose, &stone.mass, false));
        if args.stages || n + 1 == placed.len() {
            let t = Instant::now();
            let stands = assembly.assess()?.stands;
            assess_s.push(t.elapsed().as_secs_f64());
            let physics = if args.stages {
                let stage_ground = structure.map_or_else(
                    || ground.clone(),
                    |s| stage_ground(s, closes_at.is_some_and(|c| n + 1 >= c)),
                );
                let report = cairn_physics::settle_structure(
                    &stage_ground,
                    &all[..=n],
                    &settings.physics,
                    &mut |_| {},
                )?;
                Some(report.stands)
            } else {
                None
            };
            stages.push((stands, physics));
        }
    }
    let report = assembly.assess()?;
    let failing = report.residual.iter().filter(|r| **r > params.residual_limit).count();
    println!(
        "  assembly test (every stone free, μ {}, contact gap {:.2} mm, tilt {}°): {}, {} of {} \
         stones need help",
        params.friction,
        params.gap * 1e3,
        params.tilt_deg,
        if report.stands { "stands" } else { "does not stand" },
        failing,
        placed.len()
    );
    let mut worst: Vec<usize> = (0..placed.len()).collect();
    worst.sort_by(|&a, &b| report.residual[b].total_cmp(&report.residual[a]).then(a.cmp(&b)));
    let shown: Vec<usize> = worst
        .into_iter()
        .filter(|&i| report.residual[i] > params.residual_limit)
        .take(args.rows)
        .collect();
    if !shown.is_empty() {
        println!("  order  stone           residual  support margin mm");
        for i in shown {
            println!(
                "  {:>5}  {:<14}  {:>8.4}  {:>17.2}",
                i,
                names.get(i).copied().unwrap_or("?"),
                report.residual[i],
                report.support_margin[i] * 1e3
            );
        }
    }
    if args.stages {
        let count = |a: bool, p: bool| stages.iter().filter(|s| **s == (a, Some(p))).count();
        let first = |f: &dyn Fn(&Stage) -> bool| {
            stages.iter().position(f).map_or("none".to_string(), |n| (n + 1).to_string())
        };
        println!(
            "  stages: {} judged; both stand {}, both fall {}, only the assembly test stands {}, \
             only the global check stands {}",
            stages.len(),
            count(true, true),
            count(false, false),
            count(true, false),
            count(false, true)
        );
        println!(
            "  first stage that falls: assembly test {}, global check {}",
            first(&|s| !s.0),
            first(&|s| s.1 == Some(false))
        );
    }
    println!(
        "  assembly test: median {:.1} ms per stage, {:.1} s in all",
        crate::cmd_plan::median(&assess_s) * 1e3,
        started.elapsed().as_secs_f64()
    );
    Ok(report.stands)
}

/// The report as text: totals, then the worst stones.
pub fn render(report: &CheckReport, names: &[&str], rows: usize) -> String {
    let mm = |m: f64| m * 1000.0;
    let tol = report.tolerance;
    let pairs = report.overlapping_pairs();
    let over = |f: fn(&cairn_planner::exact::StoneCheck) -> f64| {
        report.stones.iter().filter(|s| f(s) > tol).count()
    };
    let mut out = format!(
        "{} stones, tolerance {:.3} mm: {}\n  \
         interpenetrating pairs over tolerance  {} (deepest {:.3} mm)\n  \
         stones out of the boundary             {} (farthest {:.3} mm)\n  \
         stones into the ground                 {} (deepest {:.3} mm)\n",
        report.stones.len(),
        mm(tol),
        if report.passes() { "pass" } else { "FAIL" },
        pairs.len(),
        mm(report.max_overlap()),
        over(|s| s.boundary),
        mm(report.max_boundary_breach()),
        over(|s| s.ground),
        mm(report.max_ground()),
    );
    if let Some(farthest) = report.max_drop() {
        out.push_str(&format!(
            "  stones that would fall when let go     {} over tolerance, {} over 2 mm (farthest {:.3} mm{})\n",
            report.falling_beyond(tol),
            report.falling_beyond(0.002),
            mm(farthest),
            if farthest >= cairn_planner::exact::DROP_LIMIT { ", or farther" } else { "" },
        ));
    }
    let mut worst: Vec<_> = report.stones.iter().collect();
    worst.sort_by(|a, b| {
        let key = |s: &cairn_planner::exact::StoneCheck| {
            s.overlap.max(s.ground).max(s.boundary).max(s.drop.unwrap_or(0.0))
        };
        key(b).total_cmp(&key(a)).then(a.placement.cmp(&b.placement))
    });
    let shown: Vec<_> = worst
        .into_iter()
        .filter(|s| s.overlap.max(s.ground).max(s.boundary).max(s.drop.unwrap_or(0.0)) > 0.0)
        .take(rows)
        .collect();
    if !shown.is_empty() {
        out.push_str(
            "  order  stone           overlap mm  with   ground mm  boundary mm  fall mm\n",
        );
        for s in shown {
            out.push_str(&format!(
                "  {:>5}  {:<14}  {:>10.3}  {:>4}  {:>10.3}  {:>11.3}  {:>7}\n",
                s.placement.0,
                names.get(s.placement.0).copied().unwrap_or("?"),
                mm(s.overlap),
                s.overlap_with.map_or("-".to_string(), |p| p.0.to_string()),
                mm(s.ground),
                mm(s.boundary),
                s.drop.map_or("-".to_string(), |d| format!("{:.3}", mm(d))),
            ));
        }
    }
    out
}
