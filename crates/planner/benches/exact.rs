//! The exact depth searches on real stone meshes: one stone set down on another, just touching
//! and a little too deep, as the push-out and its confirmation judge them.
//!
//! `cargo bench -p cairn-planner --bench exact`. The stones are the generated stock in
//! `assets/stones/generated` (metres), the dome's stones.

#![allow(clippy::print_stderr, reason = "a bench says why it skips")]

use std::path::PathBuf;

use cairn_planner::exact::{Solid, intersects, penetrates_beyond, penetration_beyond};
use cairn_planner::{StockSource, load_stock};
use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

/// The push-out's resolution and the depth up to which a pose counts as clear
/// (`exact::obstacles`), metres.
const PUSH_RESOLUTION: f64 = 2.5e-4;
const DEPTH_RESOLUTION: f64 = 5e-5;
const CLEAR_DEPTH: f64 = 1e-4;

/// Pairs of stones: the lower one at rest at the origin, the upper one above it at the height
/// where the two just touch, lowered by each of these depths, metres (the first within the clear
/// depth, the others beyond it).
const SINKS: [f64; 3] = [5e-5, 5e-4, 3e-3];

/// One case: the indices of the upper and the lower solid, with the upper one's pose.
type Case = (usize, usize, Isometry3<f64>);

fn cases(solids: &[Solid]) -> Vec<Case> {
    let mut cases = Vec::new();
    for k in 0..solids.len() / 2 {
        let (lower, upper) = (2 * k, 2 * k + 1);
        let turn = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.65 * k as f64);
        // A small lateral offset, so that the contacts are not all over the centres.
        let lateral = Vector3::new(0.01 * ((k % 3) as f64 - 1.0), 0.01 * ((k % 2) as f64), 0.0);
        let at =
            |z: f64| Isometry3::from_parts(Translation3::from(lateral + Vector3::z() * z), turn);
        let (a, b) = (&solids[lower], &solids[upper]);
        let touches = |z: f64| intersects(b, &at(z), a, &Isometry3::identity());
        // Bisect between a height clear of the lower stone's box and one deep in it.
        let (mut free, mut blocked) = (a.aabb().max.z - b.aabb().min.z + 0.01, 0.0);
        if touches(free) || !touches(blocked) {
            continue;
        }
        while free - blocked > 1e-7 {
            let mid = 0.5 * (free + blocked);
            if touches(mid) { blocked = mid } else { free = mid }
        }
        cases.extend(SINKS.iter().map(|sink| (upper, lower, at(free - sink))));
    }
    cases
}

fn bench_exact(c: &mut Criterion) {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../assets/stones/generated");
    let source = StockSource { pattern: dir.to_string_lossy().into_owned(), scale: 1.0 };
    let stones = match load_stock(&source) {
        Ok(loaded) => loaded.stones,
        Err(err) => {
            eprintln!("skipping: cannot load {}: {err}", dir.display());
            return;
        }
    };
    let solids: Vec<Solid> = stones.iter().take(24).map(|s| Solid::new(&s.mesh)).collect();
    let cases = cases(&solids);
    let id = Isometry3::identity();
    let n = cases.len();
    c.bench_function(&format!("push_out_depths_{n}_contacts"), |b| {
        b.iter(|| {
            cases
                .iter()
                .map(|&(upper, lower, pose)| {
                    let (a, o) = (&solids[upper], &solids[lower]);
                    penetration_beyond(a, &pose, o, &id, PUSH_RESOLUTION, CLEAR_DEPTH).depth
                })
                .sum::<f64>()
        })
    });
    c.bench_function(&format!("clear_confirmations_{n}_contacts"), |b| {
        b.iter(|| {
            cases
                .iter()
                .filter(|&&(upper, lower, pose)| {
                    let (a, o) = (&solids[upper], &solids[lower]);
                    penetrates_beyond(a, &pose, o, &id, DEPTH_RESOLUTION, CLEAR_DEPTH)
                })
                .count()
        })
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20);
    targets = bench_exact
}
criterion_main!(benches);
