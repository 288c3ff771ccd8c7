//! `cairn check LAYOUT.json`: the exact validator of a blueprint, on the real meshes.

use std::path::PathBuf;

use cairn_planner::exact::{CheckReport, check_placements};
use cairn_planner::{PlacedStone, Stone};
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
    /// Rows of the table of worst stones.
    #[arg(long, default_value_t = 10)]
    pub rows: usize,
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
    let loaded = load_layout(&args.layout)?;
    let placed = loaded.placed();
    let report = check(&loaded.settings.target, &placed, args.tolerance);
    let names: Vec<&str> = placed.iter().map(|(stone, _)| stone.name.as_str()).collect();
    let text = render(&report, &names, args.rows);
    #[allow(clippy::print_stdout, reason = "the command's report")]
    {
        print!("{}: {}", args.layout.display(), text);
    }
    Ok(report.passes())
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
    let mut worst: Vec<_> = report.stones.iter().collect();
    worst.sort_by(|a, b| {
        let key = |s: &cairn_planner::exact::StoneCheck| s.overlap.max(s.ground).max(s.boundary);
        key(b).total_cmp(&key(a)).then(a.placement.cmp(&b.placement))
    });
    let shown: Vec<_> = worst
        .into_iter()
        .filter(|s| s.overlap.max(s.ground).max(s.boundary) > 0.0)
        .take(rows)
        .collect();
    if !shown.is_empty() {
        out.push_str("  order  stone           overlap mm  with   ground mm  boundary mm\n");
        for s in shown {
            out.push_str(&format!(
                "  {:>5}  {:<14}  {:>10.3}  {:>4}  {:>10.3}  {:>11.3}\n",
                s.placement.0,
                names.get(s.placement.0).copied().unwrap_or("?"),
                mm(s.overlap),
                s.overlap_with.map_or("-".to_string(), |p| p.0.to_string()),
                mm(s.ground),
                mm(s.boundary),
            ));
        }
    }
    out
}
