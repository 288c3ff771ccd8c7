//! Benchmarks of the local and global checks on a wall of the 132 real limestones.
//!
//! The wall is built once per run: the stones are laid in courses along a 0.8 m × 0.4 m
//! footprint, each dropped from just above the bounding boxes below it and settled with the
//! local check itself, so every stone rests on real contacts and none overlaps another (a stone
//! that tips into a gap but comes to rest is kept: the wall is plausible, not well built, and
//! does not stand the global check). The local-check benchmark releases the last stone of the
//! wall, already resting on top, onto all the others held fixed.
//! The stock is read from `assets/stones/limestone-132` (centimetres, scale 0.01).

// The bench reports what it measured (wall size, verdicts) on stderr, next to criterion's output.
#![allow(clippy::print_stderr)]

use std::hint::black_box;
use std::path::PathBuf;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion};

use cairn_physics::{PhysicsConfig, RapierSettler, settle_structure};
use cairn_planner::{Ground, PlacedStone, Settler, StockSource, Stone, load_stock};

/// Footprint of the wall, metres.
const WALL_LENGTH: f64 = 0.8;
const WALL_WIDTH: f64 = 0.4;
/// Gap left between neighbouring stones of a course, metres.
const GAP: f64 = 0.005;

fn stock_dir() -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../assets/stones/limestone-132");
    assert!(dir.is_dir(), "the limestone stock is missing: {}", dir.display());
    dir
}

fn load_stones() -> Vec<Stone> {
    let source = StockSource { pattern: stock_dir().display().to_string(), scale: 0.01 };
    load_stock(&source).expect("the limestone stock loads").stones
}

/// Lays the stones in courses and settles each on what is already there; returns the settled
/// poses of the stones that came to rest (those still moving are left out).
fn build_wall<'a>(
    stones: &'a [Stone],
    ground: &Ground,
    settler: &RapierSettler,
) -> Vec<PlacedStone<'a>> {
    let mut wall: Vec<PlacedStone<'a>> = Vec::new();
    let (mut x, mut y, mut row_depth) = (0.0, 0.0, 0.0f64);
    for stone in stones {
        let ext = stone.dimensions();
        if x + ext.x > WALL_LENGTH {
            x = 0.0;
            y += row_depth + GAP;
            row_depth = 0.0;
        }
        if y + ext.y > WALL_WIDTH {
            y = 0.0;
        }
        // Canonical frame: centre of mass at the origin, so centre the box on the slot.
        let own = stone.world_aabb(&Isometry3::identity());
        let (lo, hi) = (own.min, own.max);
        let slot_lo = Point3::new(x, y, 0.0);
        let slot_hi = Point3::new(x + (hi.x - lo.x), y + (hi.y - lo.y), 0.0);
        let floor = wall
            .iter()
            .map(|placed| placed.stone.world_aabb(&placed.pose))
            .filter(|b| {
                b.min.x < slot_hi.x
                    && slot_lo.x < b.max.x
                    && b.min.y < slot_hi.y
                    && slot_lo.y < b.max.y
            })
            .map(|b| b.max.z)
            .fold(0.0, f64::max);
        let pose = Isometry3::from_parts(
            Translation3::new(x - lo.x, y - lo.y, floor + 0.001 - lo.z),
            UnitQuaternion::identity(),
        );
        let verdict =
            settler.settle_one(ground, &wall, PlacedStone { stone, pose }).expect("a verdict");
        // A stone that tipped into a gap but came to rest is still part of a plausible wall;
        // only stones still moving after 5 s are left out.
        if verdict.final_speed < 0.05 {
            wall.push(PlacedStone { stone, pose: verdict.settled_pose });
        }
        x += ext.x + GAP;
        row_depth = row_depth.max(ext.y);
    }
    wall
}

fn benches(c: &mut Criterion) {
    let stones = load_stones();
    let ground = Ground::plane(0.0);
    let settler = RapierSettler { config: PhysicsConfig::default() };
    let wall = build_wall(&stones, &ground, &settler);
    let (fixed, top) = wall.split_at(wall.len() - 1);
    let top = top[0];
    let verdict = settler.settle_one(&ground, fixed, top).expect("a verdict");
    eprintln!(
        "wall: {} of {} stones; top stone on {} fixed: stable {}, displacement {:.2e} m",
        wall.len(),
        stones.len(),
        fixed.len(),
        verdict.stable,
        verdict.displacement
    );

    c.bench_function("local check: one limestone on a wall of limestones", |b| {
        b.iter(|| settler.settle_one(&ground, black_box(fixed), black_box(top)).expect("a verdict"))
    });

    // The same stone dropped from one stone-length above its resting place, turned 60° about
    // x: it tumbles, leaves its first neighbourhood and exercises the restarts.
    let lift = top.stone.largest_dimension();
    let tilted = PlacedStone {
        stone: top.stone,
        pose: Translation3::new(0.0, 0.0, lift)
            * top.pose
            * UnitQuaternion::from_axis_angle(&nalgebra::Vector3::x_axis(), 60f64.to_radians()),
    };
    let verdict = settler.settle_one(&ground, fixed, tilted).expect("a verdict");
    eprintln!(
        "tilted drop: stable {}, rotation {:.1} deg, displacement {:.3} m",
        verdict.stable, verdict.rotation_deg, verdict.displacement
    );
    c.bench_function("local check: one limestone dropped tilted onto the wall", |b| {
        b.iter(|| {
            settler.settle_one(&ground, black_box(fixed), black_box(tilted)).expect("a verdict")
        })
    });

    let report = settle_structure(&ground, &wall, &settler.config, &mut |_| {}).expect("a report");
    let moving =
        report.stones.iter().filter(|s| s.final_speed >= 0.05 || s.displacement >= 0.02).count();
    eprintln!(
        "global check: stands {}, {} of {} stones over the limits",
        report.stands,
        moving,
        wall.len()
    );
    let mut group = c.benchmark_group("global");
    group.sample_size(10).measurement_time(Duration::from_secs(20));
    group.bench_function("global check: limestone wall, 5 s simulated", |b| {
        b.iter(|| {
            settle_structure(&ground, black_box(&wall), &settler.config, &mut |_| {})
                .expect("a report")
        })
    });
    group.finish();
}

criterion_group!(physics, benches);
criterion_main!(physics);
