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
    // The schedule: waves in order, rings from the ground up within the ring's waves, and
    // somewhere two segments of one ring planned in one wave.
    for pair in dome.segments.windows(2) {
        assert!(pair[0].wave <= pair[1].wave);
    }
    assert!(
        dome.segments.windows(2).any(|p| p[0].wave == p[1].wave && p[0].ring == p[1].ring),
        "no wave of two segments"
    );
    // Wave-mates are apart: every stone of one (and its mirror images) at least a voxel from
    // every stone of the other (vertices, exact poses).
    let mut offset = 0;
    let mut by_segment: Vec<Vec<&PlacedRecord>> = Vec::new();
    for segment in &dome.segments {
        let end = offset + segment.n_drawn;
        by_segment.push(placed.iter().filter(|r| r.step >= offset && r.step < end).collect());
        offset = end;
    }
    let world = |r: &PlacedRecord| -> Vec<Point3<f64>> {
        stones[r.stone.0 as usize].mesh.vertices().iter().map(|v| r.pose * v).collect()
    };
    let mut n_pairs = 0;
    for (a, sa) in dome.segments.iter().enumerate() {
        for (b, sb) in dome.segments.iter().enumerate() {
            if a == b || sa.wave != sb.wave {
                continue;
            }
            for ra in &by_segment[a] {
                for rb in &by_segment[b] {
                    n_pairs += 1;
                    let wb = world(rb);
                    for p in world(ra) {
                        for image in [p, Point3::new(p.x, -p.y, p.z), Point3::new(-p.x, p.y, p.z)] {
                            let d =
                                wb.iter().map(|q| (q - image).norm()).fold(f64::INFINITY, f64::min);
                            assert!(
                                d >= params.voxel_size,
                                "wave-mates {a} and {b}: stones {d} m apart"
                            );
                        }
                    }
                }
            }
        }
    }
    assert!(n_pairs > 0, "no wave-mates both placed stones");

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
    // The same layout, segments and mirrors on one thread (each wave in order) as on two and
    // three (a wave's segments at once).
    for threads in [1, 2, 3] {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        let in_pool = pool.install(|| run(11));
        assert_eq!(timeless(&in_pool), timeless(&dome), "{threads} threads");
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
/// seen; with `declines`, wants no checkpoint after a placement.
#[derive(Default)]
struct Stopper {
    stop_after: Option<usize>,
    steps: Vec<usize>,
    checkpoints: Vec<Saved>,
    declines: bool,
}

impl PlanObserver for Stopper {
    fn wants_checkpoint(&mut self) -> bool {
        !self.declines
    }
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
    // Asked to stop after 5 draws: on one thread the stones of those draws, and a last
    // checkpoint of them; on two, where the first wave's segments run at once, the stop comes
    // at the segment's next draw: as many draws or a few more, the first ones of the run.
    for threads in [1, 2] {
        let mut cut = Stopper { stop_after: Some(5), ..Stopper::default() };
        let stopped =
            in_pool(threads, || plan_dome(&params, &stones, &config(11), None, &mut cut).unwrap());
        assert_eq!(stopped.layout.summary.stop, StopReason::Interrupted);
        let n_drawn = stopped.layout.summary.n_drawn;
        if threads == 1 {
            assert_eq!(n_drawn, 5);
        } else {
            assert!((5..=dome.segments[0].n_drawn.max(5)).contains(&n_drawn), "{n_drawn} draws");
        }
        assert_eq!(cut.steps, (0..n_drawn).collect::<Vec<_>>());
        let n = stopped.layout.placed.len();
        assert_eq!(stopped.layout.placed[..], placed[..n]);
        let last = cut.checkpoints.last().expect("a last checkpoint");
        assert_eq!((last.placed.len(), last.step_seconds.len()), (n, n_drawn));
    }
    // An observer that wants no checkpoint after a placement gets the same dome, at 1 and 2
    // threads, and only the quarter at the end of each segment that drew; stopped, it still
    // gets the last one.
    for threads in [1, 2] {
        let mut declines = Stopper { declines: true, ..Stopper::default() };
        let same = in_pool(threads, || {
            plan_dome(&params, &stones, &config(11), None, &mut declines).unwrap()
        });
        assert_eq!(timeless(&same), timeless(&dome), "{threads} threads");
        let drew: Vec<usize> = ends
            .iter()
            .zip(&dome.segments)
            .filter(|(_, segment)| segment.n_drawn > 0)
            .map(|(end, _)| *end)
            .collect();
        let at: Vec<usize> = declines.checkpoints.iter().map(|c| c.step_seconds.len()).collect();
        assert_eq!(at, drew, "{threads} threads");
        let mut cut = Stopper { stop_after: Some(5), declines: true, ..Stopper::default() };
        let stopped =
            in_pool(threads, || plan_dome(&params, &stones, &config(11), None, &mut cut).unwrap());
        let last = cut.checkpoints.last().expect("a last checkpoint");
        let n_drawn = stopped.layout.summary.n_drawn;
        assert_eq!(
            (last.placed.len(), last.step_seconds.len()),
            (stopped.layout.placed.len(), n_drawn)
        );
    }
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
        // Stopped on one thread exactly there; on two or three (waves at once) there or at
        // the segment's next draw.
        let mut cut = Stopper { stop_after: Some(stop_after), ..Stopper::default() };
        let stop_threads = 3 - threads % 2 - usize::from(stop_after == n_drawn / 3) * 2;
        let stopped = in_pool(stop_threads, || {
            plan_dome(&params, &stones, &config(11), None, &mut cut).unwrap()
        });
        let n_stopped = stopped.layout.summary.n_drawn;
        assert_eq!(stopped.layout.summary.stop, StopReason::Interrupted);
        if stop_threads == 1 {
            assert_eq!(n_stopped, stop_after);
        } else {
            assert!(n_stopped >= stop_after && n_stopped < n_drawn, "{n_stopped} draws");
        }
        let last = cut.checkpoints.last().expect("checkpoint");
        assert_eq!(last.step_seconds.len(), n_stopped);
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

/// Points of a segment's extended region (the shell above the ground within its `s` range and
/// the azimuth range `phi`), on a lattice of about `h` in each shell coordinate.
fn region_points(geo: &Geometry, plan: &SegmentPlan, phi: [f64; 2], h: f64) -> Vec<Point3<f64>> {
    let s_lo = plan.ext_s[0].max(0.0);
    let s_hi = plan.ext_s[1].min(geo.s_max);
    let ns = ((s_hi - s_lo) / h).ceil() as usize + 1;
    let nw = (2.0 * geo.half_t / h).ceil() as usize + 1;
    let mut points = Vec::new();
    for a in 0..ns {
        let s = s_lo + (s_hi - s_lo) * a as f64 / (ns - 1).max(1) as f64;
        for b in 0..nw {
            let w = -geo.half_t + 2.0 * geo.half_t * b as f64 / (nw - 1) as f64;
            let (r, z) = geo.meridian_point(s, w);
            let nphi = ((phi[1] - phi[0]) * r / h).ceil() as usize + 1;
            for c in 0..nphi {
                let f = phi[0] + (phi[1] - phi[0]) * c as f64 / (nphi - 1).max(1) as f64;
                points.push(Point3::new(r * f.cos(), r * f.sin(), z));
            }
        }
    }
    points
}

/// The schedule against a brute force: for every two segments of a wave, the points of one's
/// extended region and their mirror images across both planes lie at least the schedule's
/// margin (less the sampling's slack) from every point of the other's grid range; on the small
/// test dome and on the paper's (at τ = 0.02 m), where some waves plan several segments.
#[test]
#[allow(clippy::print_stderr)]
fn wave_mates_lie_apart_brute_force() {
    let paper = DomeParams { voxel_size: 0.02, ..DomeParams::default() };
    for params in [small_dome_params(), paper] {
        let geo = Geometry::new(&params);
        let tau = params.voxel_size;
        let tolerance = crate::DEFAULT_TOLERANCE;
        let margin = SCHEDULE_MARGIN_VOXELS * tau + tolerance;
        let n_rings = params.max_rings.unwrap_or(usize::MAX).min(params.ring_count());
        let schedule = schedule(&geo, &params, n_rings, &|r| ring_range(&geo, &params, r), margin);
        let n_waves = schedule.last().unwrap().wave + 1;
        eprintln!("{} rings: {} segments in {n_waves} waves", n_rings, schedule.len());
        assert!(n_waves < schedule.len());
        assert_eq!(
            schedule.iter().map(|p| p.sequence).collect::<Vec<_>>(),
            (0..schedule.len() as u64).collect::<Vec<_>>()
        );
        let h = tau / 2.0;
        let slack = 3f64.sqrt() * h;
        for w in schedule.windows(2) {
            assert!(w[0].wave <= w[1].wave);
        }
        for p in &schedule {
            eprintln!(
                "  wave {:2}: ring {} segment {} {:?} φ {:.1}°–{:.1}°",
                p.wave,
                p.ring,
                p.index,
                p.converging,
                p.phi[0].to_degrees(),
                p.phi[1].to_degrees()
            );
        }
        for a in &schedule {
            for b in &schedule {
                if a.sequence == b.sequence || a.wave != b.wave {
                    continue;
                }
                // b's grid points in cells of the margin.
                let mut cells: std::collections::HashMap<[i64; 3], Vec<Point3<f64>>> =
                    std::collections::HashMap::new();
                let cell = |p: &Point3<f64>| [p.x, p.y, p.z].map(|x| (x / margin).floor() as i64);
                for q in region_points(&geo, b, b.grid_phi, h) {
                    cells.entry(cell(&q)).or_default().push(q);
                }
                let mut nearest = f64::INFINITY;
                for p in region_points(&geo, a, a.allowed_phi, h) {
                    for image in [p, Point3::new(p.x, -p.y, p.z), Point3::new(-p.x, p.y, p.z)] {
                        let c = cell(&image);
                        for d in 0..27 {
                            let k = [c[0] + d % 3 - 1, c[1] + d / 3 % 3 - 1, c[2] + d / 9 - 1];
                            for q in cells.get(&k).into_iter().flatten() {
                                nearest = nearest.min((q - image).norm());
                            }
                        }
                    }
                }
                assert!(
                    nearest >= margin - 2.0 * slack,
                    "ring {} segment {} and ring {} segment {} of wave {}: {nearest} m apart",
                    a.ring,
                    a.index,
                    b.ring,
                    b.index,
                    a.wave
                );
            }
        }
    }
}
