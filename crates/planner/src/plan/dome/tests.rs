use std::f64::consts::FRAC_PI_2;

use cairn_voxel::{BitGrid, GridSpec, rasterize_trimesh};
use nalgebra::{Isometry3, Point3};

use super::*;
use crate::observer::NoObserver;
use crate::pose::pose_rotations;
use crate::settle::Ground;
use crate::testutil::{dome_shell_grid, lumpy_stone, plan_config, small_dome_params};

fn small_stones() -> Vec<Stone> {
    let sizes = [
        [0.08, 0.06, 0.04],
        [0.06, 0.05, 0.04],
        [0.10, 0.06, 0.05],
        [0.07, 0.07, 0.04],
        [0.09, 0.05, 0.04],
    ];
    sizes.iter().enumerate().map(|(i, &s)| lumpy_stone(i as u32, s)).collect()
}

fn config(seed: u64) -> PlanConfig {
    plan_config(seed, DrawMode::WithoutReplacement, 3)
}

fn stone_voxels(spec: GridSpec, stone: &Stone, pose: &Isometry3<f64>) -> BitGrid {
    let mut grid = BitGrid::new(spec);
    rasterize_trimesh(&mut grid, stone.mesh.vertices(), stone.mesh.triangles(), pose).unwrap();
    grid
}

#[test]
#[allow(clippy::print_stderr)]
fn plans_a_small_quarter_dome_determinism_included() {
    let params = small_dome_params();
    let stones = small_stones();
    let run = |seed| plan_dome(&params, &stones, &config(seed), None, &mut NoObserver).unwrap();
    let dome = run(11);
    let placed = &dome.layout.placed;
    eprintln!(
        "small dome: {} placed of {} drawn, filling {:.3}, peak grid {} voxels",
        placed.len(),
        dome.layout.summary.n_drawn,
        dome.filling_ratio,
        dome.peak_grid_voxels
    );
    for s in &dome.segments {
        eprintln!("  {s:?}");
    }
    let s = &dome.layout.summary;
    eprintln!(
        "  rejected: no feasible {}, not stable {}, no exact position {}",
        s.n_no_feasible, s.n_not_stable, s.n_no_exact
    );
    assert!(placed.len() >= 8, "only {} stones placed", placed.len());
    assert_eq!(dome.rings, 2);
    assert_eq!(dome.layout.summary.n_placed, placed.len());
    assert_eq!(dome.segments.iter().map(|s| s.n_placed).sum::<usize>(), placed.len());
    assert_eq!(dome.segments.iter().map(|s| s.n_drawn).sum::<usize>(), dome.layout.summary.n_drawn);
    // Every ring plans its two converging segments (whether a stone still fits there after the
    // regular segments depends on the draws).
    for plane in [MirrorPlane::Phi0, MirrorPlane::Phi90] {
        let planned = dome.segments.iter().filter(|s| s.converging == Some(plane) && s.n_drawn > 0);
        assert_eq!(planned.count(), dome.rings, "{plane:?}");
    }
    assert!(dome.filling_ratio > 0.0 && dome.filling_ratio < 1.0, "{}", dome.filling_ratio);
    assert!((dome.layout.summary.density - dome.filling_ratio).abs() < 1e-15);
    assert!(
        (dome.envelope_volume - params.envelope_volume(2.0 * params.segment_height)).abs() < 1e-12
    );
    assert!(dome.peak_grid_voxels > 0);
    // Rings ordered from the ground up; regular segments clockwise (decreasing azimuth).
    for pair in dome.segments.windows(2) {
        assert!(pair[0].ring <= pair[1].ring);
        if pair[0].ring == pair[1].ring
            && pair[0].converging.is_none()
            && pair[1].converging.is_none()
        {
            assert!(pair[1].azimuth_deg[1] <= pair[0].azimuth_deg[0] + 1e-9);
        }
    }

    // Every real stone lies in the quarter shell (one voxel of tolerance), and no two overlap.
    let g = Geometry::new(&params);
    let tau = params.voxel_size;
    let spec = dome_shell_grid(&params);
    let mut union = BitGrid::new(spec);
    let mut total = 0usize;
    for record in placed {
        let stone = &stones[record.stone.0 as usize];
        let voxels = stone_voxels(spec, stone, &record.pose);
        assert!(voxels.count_ones() > 0);
        for v in voxels.iter_ones() {
            let c = spec.center(v);
            let (s, w) = g.shell_coords(c.x.hypot(c.y), c.z);
            assert!(c.z > -tau, "stone {:?} below the ground at {c}", record.stone);
            assert!(
                w.abs() <= g.half_t + tau,
                "stone {:?} outside the shell at {c} (w {w})",
                record.stone
            );
            assert!(
                c.x > -tau && c.y > -tau,
                "stone {:?} outside the quarter at {c}",
                record.stone
            );
            assert!(
                s <= 2.0 * params.segment_height + tau,
                "stone {:?} above the rings at {c}",
                record.stone
            );
        }
        total += voxels.count_ones();
        union.or_assign(&voxels);
    }
    assert!(total - union.count_ones() <= 1, "overlap of {} voxels", total - union.count_ones());

    // Fictitious stones: each real stone mirrored across both planes, exactly.
    assert_eq!(dome.mirrored.len(), 2 * placed.len());
    for m in &dome.mirrored {
        let record = &placed[m.source];
        let stone = &stones[record.stone.0 as usize];
        let world: Vec<Point3<f64>> = m.stone.mesh.vertices().iter().map(|v| m.pose * v).collect();
        for v in stone.mesh.vertices().iter().step_by(3) {
            let image = m.plane.reflect(&(record.pose * v));
            assert!(world.iter().any(|w| (w - image).norm() < 1e-9));
        }
        let (a, b) =
            (stone_voxels(spec, stone, &record.pose), stone_voxels(spec, &m.stone, &m.pose));
        assert!((a.count_ones() as i64 - b.count_ones() as i64).abs() <= 1);
    }

    // Deterministic for a seed; another seed gives another layout.
    let again = run(11);
    assert_eq!(again.layout.placed, dome.layout.placed.to_vec());
    assert_eq!(again.segments, dome.segments);
    for threads in [1, 3] {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        let in_pool = pool.install(|| run(11));
        assert_eq!(in_pool.layout.placed, dome.layout.placed, "{threads} threads");
    }
    let other = run(12);
    assert_ne!(other.layout.placed, dome.layout.placed);
    let _ = FRAC_PI_2;
}

#[test]
fn rejects_bad_parameters() {
    let stones = small_stones();
    for bad in [
        DomeParams { thickness: 0.0, ..small_dome_params() },
        DomeParams { transition_elevation_deg: 0.0, ..small_dome_params() },
        DomeParams { transition_elevation_deg: 95.0, ..small_dome_params() },
        DomeParams { voxel_size: 0.1, ..small_dome_params() },
        DomeParams { segment_patience: 0, ..small_dome_params() },
        DomeParams { max_rings: Some(0), ..small_dome_params() },
    ] {
        let err = plan_dome(&bad, &stones, &config(1), None, &mut NoObserver).unwrap_err();
        assert!(matches!(err, PlanError::InvalidParameter { .. }), "{err}");
    }
    let err = plan_dome(&small_dome_params(), &[], &config(1), None, &mut NoObserver).unwrap_err();
    assert!(matches!(err, PlanError::EmptyStock));
}

/// A real-size quarter dome from the limestone scans, minutes long: ignored by default, run with
/// `cargo test --release -p cairn-planner -- --ignored limestone_quarter_dome`.
/// `CAIRN_DOME_RINGS` (default 2), `CAIRN_DOME_VOXEL` (default 0.02 m) and
/// `CAIRN_DOME_PATIENCE` (default 10) bound it.
#[test]
#[ignore = "slow: run with cargo test --release -p cairn-planner -- --ignored limestone_quarter_dome"]
#[allow(clippy::print_stderr)]
fn limestone_quarter_dome() {
    let env = |name: &str, default: f64| {
        std::env::var(name).ok().and_then(|v| v.parse().ok()).unwrap_or(default)
    };
    let pattern = format!("{}/../../assets/stones/limestone-132", env!("CARGO_MANIFEST_DIR"));
    let stock = crate::load_stock(&crate::StockSource { pattern, scale: 0.01 }).unwrap();
    let params = DomeParams {
        voxel_size: env("CAIRN_DOME_VOXEL", 0.02),
        max_rings: Some(env("CAIRN_DOME_RINGS", 2.0) as usize),
        segment_patience: env("CAIRN_DOME_PATIENCE", 10.0) as usize,
        ..DomeParams::default()
    };
    let mut cfg = config(1);
    cfg.placement.rotations = pose_rotations(crate::DEFAULT_YAW_STEPS);
    let started = std::time::Instant::now();
    let dome = plan_dome(&params, &stock.stones, &cfg, None, &mut NoObserver).unwrap();
    let seconds = started.elapsed().as_secs_f64();
    let n = dome.layout.placed.len();
    eprintln!(
        "limestone quarter dome: {} stones, τ {} m, {} rings, {} segments: {n} placed of {} drawn, \
         filling ratio {:.3} (stone {:.4} m³ / envelope {:.4} m³), {:.1} s, {:.2} s per placed stone, \
         {:.2} s per draw, peak grid {} voxels",
        stock.stones.len(),
        params.voxel_size,
        dome.rings,
        dome.segments.len(),
        dome.layout.summary.n_drawn,
        dome.filling_ratio,
        dome.layout.summary.stone_volume,
        dome.envelope_volume,
        seconds,
        seconds / n.max(1) as f64,
        seconds / dome.layout.summary.n_drawn.max(1) as f64,
        dome.peak_grid_voxels
    );
    for s in &dome.segments {
        eprintln!(
            "  ring {} seg {} {:?}: φ {:.1}–{:.1}°, z {:.2}–{:.2} m, grid {:?}, {} placed / {} drawn",
            s.ring,
            s.index,
            s.converging,
            s.azimuth_deg[0],
            s.azimuth_deg[1],
            s.z_range[0],
            s.z_range[1],
            s.grid_dims,
            s.n_placed,
            s.n_drawn
        );
    }
    assert!(n > 0);
}

/// A settler that accepts every stone where it is and records what it was given.
#[derive(Default)]
struct Recorder {
    calls: std::sync::Mutex<Vec<(Option<f64>, usize, usize)>>,
    n_real: u32,
}

impl crate::settle::Settler for Recorder {
    fn settle_one(
        &self,
        ground: &Ground,
        fixed: &[PlacedStone<'_>],
        new: PlacedStone<'_>,
    ) -> Result<crate::settle::LocalVerdict, crate::settle::SettleError> {
        let fictitious = fixed.iter().filter(|p| p.stone.id.0 >= self.n_real).count();
        self.calls.lock().unwrap().push((ground.plane_z, fixed.len(), fictitious));
        Ok(crate::settle::LocalVerdict {
            stable: true,
            settled_pose: new.pose,
            final_speed: 0.0,
            rotation_deg: 0.0,
            displacement: 0.0,
            simulated_s: 0.0,
        })
    }
}

#[test]
fn the_local_check_holds_neighbours_and_mirrors_fixed() {
    let params = small_dome_params();
    let stones = small_stones();
    let settler = Recorder { n_real: stones.len() as u32, ..Recorder::default() };
    let dome = plan_dome(&params, &stones, &config(5), Some(&settler), &mut NoObserver).unwrap();
    let calls = settler.calls.lock().unwrap();
    assert_eq!(calls.len(), dome.layout.placed.len());
    assert!(dome.layout.summary.physics_checked);
    assert!(calls.iter().all(|c| c.0 == Some(0.0)));
    // Later stones rest among fixed neighbours; the converging segments see mirrored ones.
    assert!(calls.iter().any(|c| c.1 > 0));
    assert!(calls.iter().any(|c| c.2 > 0), "no fictitious neighbour was ever held fixed");
    assert!(dome.layout.placed.iter().all(|r| r.physics.is_some()));
}

/// An owned copy of one checkpoint.
#[derive(Clone, Debug)]
struct Saved {
    placed: Vec<PlacedRecord>,
    rejected: Vec<RejectedStep>,
    step_seconds: Vec<f64>,
    segment_steps: Vec<usize>,
    summary: PlanSummary,
}

impl Saved {
    fn progress(&self) -> Progress<'_> {
        Progress {
            placed: &self.placed,
            rejected: &self.rejected,
            step_seconds: &self.step_seconds,
            segment_steps: &self.segment_steps,
            stages: &[],
        }
    }
}

/// Counts the draws and asks to stop after `stop_after`; keeps every checkpoint and the steps
/// seen.
#[derive(Default)]
struct Stopper {
    stop_after: Option<usize>,
    steps: Vec<usize>,
    checkpoints: Vec<Saved>,
}

impl PlanObserver for Stopper {
    fn on_step(&mut self, event: &StepEvent) {
        self.steps.push(event.step);
    }
    fn on_checkpoint(&mut self, progress: &Progress<'_>, summary: &PlanSummary) {
        self.checkpoints.push(Saved {
            placed: progress.placed.to_vec(),
            rejected: progress.rejected.to_vec(),
            step_seconds: progress.step_seconds.to_vec(),
            segment_steps: progress.segment_steps.to_vec(),
            summary: summary.clone(),
        });
    }
    fn should_stop(&mut self) -> bool {
        self.stop_after.is_some_and(|n| self.steps.len() >= n)
    }
}

/// Everything of a dome run but the steps' wall-clock seconds (which vary run to run).
fn timeless(dome: &DomeLayout) -> impl PartialEq + std::fmt::Debug + use<> {
    let mut layout = dome.layout.clone();
    layout.summary.step_seconds.clear();
    let mirrored: Vec<_> =
        dome.mirrored.iter().map(|m| (m.source, m.plane, m.stone.id, m.pose)).collect();
    (
        layout,
        dome.segments.clone(),
        mirrored,
        (dome.rings, dome.envelope_top, dome.envelope_volume, dome.filling_ratio),
        dome.peak_grid_voxels,
    )
}

fn in_pool<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> T {
    rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap().install(f)
}

#[test]
fn a_dome_checkpoints_after_each_placement_and_segment_and_stops_when_asked() {
    let params = small_dome_params();
    let stones = small_stones();
    let mut whole = Stopper::default();
    let dome = plan_dome(&params, &stones, &config(11), None, &mut whole).unwrap();
    let placed = &dome.layout.placed;
    let n_drawn = dome.layout.summary.n_drawn;
    // The steps of each segment, from the segment reports; a checkpoint after each placement,
    // and one at the end of each segment whose last draw placed nothing.
    let mut expected = 0;
    let mut offset = 0;
    let mut ends = Vec::new();
    for segment in &dome.segments {
        let end = offset + segment.n_drawn;
        let last_placed = placed.iter().any(|r| r.step + 1 == end);
        expected += segment.n_placed + usize::from(segment.n_drawn > 0 && !last_placed);
        ends.push(end);
        offset = end;
    }
    assert_eq!(offset, n_drawn);
    assert_eq!(whole.checkpoints.len(), expected);
    assert!(whole.checkpoints.len() > placed.len(), "no segment ended on a failed draw");
    for saved in &whole.checkpoints {
        let steps = saved.step_seconds.len();
        // The quarter so far: the run's first stones and steps, every step once.
        let n = saved.placed.len();
        assert_eq!(saved.placed[..], placed[..n]);
        assert!(placed.get(n).is_none_or(|next| next.step >= steps));
        assert_eq!(saved.placed.len() + saved.rejected.len(), steps);
        assert_eq!((saved.summary.n_drawn, saved.summary.n_placed), (steps, n));
        assert_eq!(saved.summary.stop, StopReason::Interrupted);
        let rejected =
            saved.summary.n_no_feasible + saved.summary.n_not_stable + saved.summary.n_no_exact;
        assert_eq!(rejected, saved.rejected.len());
        // The segments so far: all but the last finished, as the reports count them.
        let k = saved.segment_steps.len();
        assert_eq!(saved.segment_steps.iter().sum::<usize>(), steps);
        for (recorded, segment) in saved.segment_steps[..k - 1].iter().zip(&dome.segments) {
            assert_eq!(*recorded, segment.n_drawn);
        }
        assert!(saved.segment_steps[k - 1] <= dome.segments[k - 1].n_drawn);
        assert!(ends.contains(&steps) || placed.iter().any(|r| r.step + 1 == steps));
    }
    // The last checkpoint holds every step.
    assert_eq!(whole.checkpoints.last().unwrap().step_seconds.len(), n_drawn);
    // Asked to stop after 5 draws: the stones of those draws, and a last checkpoint of them.
    let mut cut = Stopper { stop_after: Some(5), ..Stopper::default() };
    let stopped = plan_dome(&params, &stones, &config(11), None, &mut cut).unwrap();
    assert_eq!(stopped.layout.summary.stop, StopReason::Interrupted);
    assert_eq!(stopped.layout.summary.n_drawn, 5);
    let n = stopped.layout.placed.len();
    assert_eq!(stopped.layout.placed[..], placed[..n]);
    let last = cut.checkpoints.last().expect("a last checkpoint");
    assert_eq!((last.placed.len(), last.step_seconds.len()), (n, 5));
}

#[test]
fn determinism_a_resumed_dome_ends_as_the_uninterrupted_one_at_any_thread_count() {
    let params = small_dome_params();
    let stones = small_stones();
    let mut whole = Stopper::default();
    let full = in_pool(1, || plan_dome(&params, &stones, &config(11), None, &mut whole).unwrap());
    let want = timeless(&full);
    let saved = &whole.checkpoints;
    // From the first checkpoint, one within a segment, one at a segment's end, and the last.
    let within = saved
        .iter()
        .position(|c| {
            c.segment_steps.last() < Some(&full.segments[c.segment_steps.len() - 1].n_drawn)
        })
        .expect("a checkpoint within a segment");
    let at_end = saved
        .iter()
        .position(|c| {
            c.segment_steps.len() > 1
                && c.segment_steps.last() == Some(&full.segments[c.segment_steps.len() - 1].n_drawn)
        })
        .expect("a checkpoint at a segment's end");
    for (from, threads) in [(0, 2), (within, 3), (at_end, 1), (saved.len() - 1, 2)] {
        let mut observer = Stopper::default();
        let resumed = in_pool(threads, || {
            resume_dome(&params, &stones, &config(11), None, &mut observer, &saved[from].progress())
                .unwrap()
        });
        assert_eq!(timeless(&resumed), want, "from checkpoint {from}, {threads} threads");
        // Every step seen once; the replayed ones keep their seconds; the checkpoints after the
        // resumed one are the uninterrupted run's.
        assert_eq!(observer.steps, (0..full.layout.summary.n_drawn).collect::<Vec<_>>());
        let n = saved[from].step_seconds.len();
        assert_eq!(resumed.layout.summary.step_seconds[..n], saved[from].step_seconds);
        let steps_of = |c: &[Saved]| {
            c.iter()
                .map(|c| (c.placed.clone(), c.rejected.clone(), c.segment_steps.clone()))
                .collect::<Vec<_>>()
        };
        assert_eq!(steps_of(&observer.checkpoints), steps_of(&saved[from + 1..]), "from {from}");
    }
    // Stopped at a few draws along the run (the first, the last, and some between), resumed at
    // another thread count from the last checkpoint.
    let n_drawn = full.layout.summary.n_drawn;
    for (stop_after, threads) in [(1, 2), (n_drawn / 3, 1), (n_drawn / 2 + 1, 3), (n_drawn - 1, 2)]
    {
        let mut cut = Stopper { stop_after: Some(stop_after), ..Stopper::default() };
        let stopped = in_pool(3 - threads % 2, || {
            plan_dome(&params, &stones, &config(11), None, &mut cut).unwrap()
        });
        assert_eq!(stopped.layout.summary.n_drawn, stop_after);
        let last = cut.checkpoints.last().expect("checkpoint");
        assert_eq!(last.step_seconds.len(), stop_after);
        let resumed = in_pool(threads, || {
            resume_dome(&params, &stones, &config(11), None, &mut NoObserver, &last.progress())
                .unwrap()
        });
        assert_eq!(timeless(&resumed), want, "stopped after {stop_after} draws");
    }
}

#[test]
fn a_dome_resume_with_other_inputs_is_refused() {
    let params = small_dome_params();
    let stones = small_stones();
    let mut whole = Stopper::default();
    plan_dome(&params, &stones, &config(11), None, &mut whole).unwrap();
    let saved = whole.checkpoints.last().unwrap().clone();
    let refused = |progress: &Progress<'_>, config: &PlanConfig| match resume_dome(
        &params,
        &stones,
        config,
        None,
        &mut NoObserver,
        progress,
    ) {
        Err(PlanError::ResumeMismatch { reason, .. }) => reason,
        other => panic!("accepted: {:?}", other.map(|d| d.layout.summary)),
    };
    // Another seed draws other stones.
    let reason = refused(&saved.progress(), &config(12));
    assert!(reason.contains("where this run draws"), "{reason}");
    // A wall's progress (no segments), and a dome's given to the wall's resume.
    let mut no_segments = saved.clone();
    no_segments.segment_steps.clear();
    assert!(refused(&no_segments.progress(), &config(11)).contains("are not the"));
    let wall = crate::structure::wall(
        &crate::structure::WallParams {
            length: 0.24,
            width: 0.12,
            height: 0.1,
            layer_height: None,
        },
        0.02,
    )
    .unwrap();
    let err = crate::resume(&wall, &stones, &config(11), None, &mut NoObserver, &saved.progress())
        .expect_err("a dome's progress");
    assert!(err.to_string().contains("dome's segments"), "{err}");
    // A step moved from one segment to the next: the first ends elsewhere.
    let k = saved.segment_steps.iter().position(|&n| n > 1).unwrap();
    let mut moved = saved.clone();
    moved.segment_steps[k] -= 1;
    moved.segment_steps[k + 1] += 1;
    let reason = refused(&moved.progress(), &config(11));
    assert!(reason.contains("segment"), "{reason}");
    // More segments than the run plans.
    let mut longer = saved.clone();
    longer.segment_steps.extend([0; 40]);
    let reason = refused(&longer.progress(), &config(11));
    assert!(reason.contains("before the"), "{reason}");
}
