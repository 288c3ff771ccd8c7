//! Placement search on a half-built wall of real limestones.
//!
//! `cargo bench -p cairn-planner --bench planner`. The stones are the 132 limestone scans in
//! `assets/stones/limestone-132` (centimetres, scaled to metres).

#![allow(clippy::print_stderr, reason = "a bench says why it skips")]

use std::path::PathBuf;

use cairn_planner::{
    DrawMode, NoObserver, PlacementParams, PlanConfig, StabilityParams, StockSource, WallParams,
    find_placement, load_stock, plan, pose_rotations, wall,
};
use cairn_voxel::Weights;
use criterion::{Criterion, criterion_group, criterion_main};

fn limestone_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../assets/stones/limestone-132")
}

fn placement_params() -> PlacementParams {
    PlacementParams {
        weights: Weights { ground: 1.0, boundary: 1.0, guide: 0.5 },
        stability: StabilityParams { delta: 0.01, alpha: 0.005 },
        rotations: pose_rotations(12),
        bond: 0.0,
    }
}

fn bench_placement(c: &mut Criterion) {
    let dir = limestone_dir();
    let source = StockSource { pattern: dir.to_string_lossy().into_owned(), scale: 0.01 };
    let stones = match load_stock(&source) {
        Ok(loaded) => loaded.stones,
        Err(err) => {
            eprintln!("skipping: cannot load {}: {err}", dir.display());
            return;
        }
    };
    // Build the lower layers of the wall with the planner itself, then time one more search.
    let structure =
        wall(&WallParams { length: 0.7, width: 0.4, height: 0.7, layer_height: Some(0.12) }, 0.01)
            .expect("wall");
    let config = PlanConfig {
        placement: placement_params(),
        seed: 1,
        draw: DrawMode::WithoutReplacement,
        max_consecutive_failures: 20,
        layer_patience: 6,
        max_stones: Some(40),
        ..PlanConfig::default()
    };
    let layout = plan(&structure, &stones, &config, None, &mut NoObserver).expect("plan");
    let mut space = structure.space.clone();
    for record in &layout.placed {
        space.add_stone(&stones[record.stone.0 as usize].mesh, &record.pose).expect("rasterize");
    }
    space.set_extra_boundary(Some(&structure.layer_top(0.7)));
    let median_stone = {
        let mut by_volume: Vec<_> = stones.iter().collect();
        by_volume.sort_by(|a, b| a.mass.volume.total_cmp(&b.mass.volume));
        by_volume[by_volume.len() / 2]
    };
    let params = placement_params();
    let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().expect("pool");
    c.bench_function("find_placement_24_poses_2_threads", |b| {
        b.iter(|| pool.install(|| find_placement(&space, median_stone, &params, None)))
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20);
    targets = bench_placement
}
criterion_main!(benches);
