//! The paper's 0.7 × 0.4 m wall planned from the 132 real limestones, without replacement, at
//! τ = 0.01 m, geometric stability only (the physics crate's bench adds the local check).
//!
//! `cargo bench -p cairn-planner --bench wall_limestone` prints stones placed, height, packing
//! density and the median planning time per stone. One full run is the measurement; the median is
//! over the stones of that run.
#![allow(clippy::print_stdout, reason = "a bench reports on stdout")]

use std::path::PathBuf;
use std::time::Instant;

use cairn_planner::{
    DrawMode, NoObserver, PlacementParams, PlanConfig, StabilityParams, StockSource, WallParams,
    load_stock, plan, pose_rotations, wall,
};
use cairn_voxel::Weights;

fn main() {
    // `cargo bench` passes `--bench`; a filter argument that is not ours means "not me".
    if std::env::args().skip(1).any(|a| !a.starts_with("--")) {
        return;
    }
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../assets/stones/limestone-132");
    let source = StockSource { pattern: dir.to_string_lossy().into_owned(), scale: 0.01 };
    let stones = match load_stock(&source) {
        Ok(loaded) => loaded.stones,
        Err(err) => {
            println!("skipping: cannot load {}: {err}", dir.display());
            return;
        }
    };
    let structure =
        wall(&WallParams { length: 0.7, width: 0.4, height: 0.7, layer_height: Some(0.12) }, 0.01)
            .expect("wall");
    let config = PlanConfig {
        placement: PlacementParams {
            weights: Weights { ground: 1.0, boundary: 1.0, guide: 0.5 },
            stability: StabilityParams { delta: 0.01, alpha: 0.005 },
            rotations: pose_rotations(12),
            bond: 0.0,
        },
        seed: 1,
        draw: DrawMode::WithoutReplacement,
        max_consecutive_failures: 30,
        layer_patience: 8,
        max_stones: None,
        ..PlanConfig::default()
    };
    let threads = rayon::current_num_threads();
    let started = Instant::now();
    let layout = plan(&structure, &stones, &config, None, &mut NoObserver).expect("plan");
    let total = started.elapsed().as_secs_f64();
    let s = &layout.summary;
    let mut steps = s.step_seconds.clone();
    steps.sort_by(f64::total_cmp);
    let median = steps.get(steps.len() / 2).copied().unwrap_or(0.0);
    println!(
        "wall_limestone: 132 limestones, 0.7 x 0.4 x 0.7 m, tau 0.01 m, 24 poses, {threads} threads"
    );
    println!("  stop reason      {}", s.stop.as_str());
    println!("  stones drawn     {}", s.n_drawn);
    println!("  stones placed    {}", s.n_placed);
    println!(
        "  rejected         no feasible {}, not stable {}, no exact position {}",
        s.n_no_feasible, s.n_not_stable, s.n_no_exact
    );
    println!("  height reached   {:.3} m", s.top_z);
    println!("  packing density  {:.3}", s.density);
    println!("  median per stone {:.3} s", median);
    println!("  total            {:.1} s", total);
}
