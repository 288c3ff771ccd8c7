//! Runs that lose nothing: the partial blueprint written as the run goes, `cairn plan --resume`
//! after a kill or a Ctrl-C, the output folder's lock, and no earlier outputs left beside a new
//! run's.

use std::path::Path;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

use crate::util::{TestDir, assert_clean_error, assert_success};

/// A wall that takes a few seconds: enough steps to stop it half-way.
const WALL: &str = r#"
seed = 7
[stock]
path = "stones"
[structure]
kind = "wall"
length = 0.4
width = 0.2
height = 0.16
layer_height = 0.08
[planner]
voxel_size = 0.01
yaw_steps = 6
max_consecutive_failures = 8
layer_patience = 3
[physics]
local_check = false
"#;

fn spawn(dir: &TestDir, args: &[&str]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_cairn"))
        .args(args)
        .current_dir(dir.path())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn cairn")
}

fn read_json(path: &Path) -> Option<Value> {
    serde_json::from_slice(&std::fs::read(path).ok()?).ok()
}

/// Waits until `path` holds a partial blueprint of at least `stones` stones; false when the run
/// ended first or a minute passed.
fn wait_for_partial(child: &mut Child, path: &Path, stones: usize) -> bool {
    let started = Instant::now();
    while started.elapsed() < Duration::from_secs(60) {
        if child.try_wait().expect("poll").is_some() {
            return false;
        }
        if let Some(layout) = read_json(path)
            && layout["complete"] == Value::Bool(false)
            && layout["stones"].as_array().is_some_and(|s| s.len() >= stones)
        {
            return true;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    false
}

/// Sends a signal with the system's `kill`.
fn signal(child: &Child, name: &str) {
    let status = Command::new("kill")
        .args([&format!("-{name}"), &child.id().to_string()])
        .status()
        .expect("running kill");
    assert!(status.success(), "kill -{name} failed");
}

fn wait(child: &mut Child) -> ExitStatus {
    let started = Instant::now();
    loop {
        if let Some(status) = child.try_wait().expect("poll") {
            return status;
        }
        assert!(started.elapsed() < Duration::from_secs(60), "the run did not stop");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// layout.json's bytes with its two timings (which vary run to run) blanked out.
fn timeless(path: &Path) -> String {
    let text = std::fs::read_to_string(path).expect("layout.json");
    text.lines()
        .map(|line| {
            let key = line.trim_start();
            if key.starts_with("\"total_s\":") || key.starts_with("\"median_step_s\":") {
                "<timing>"
            } else {
                line
            }
        })
        .collect::<Vec<_>>()
        .join("\n")
}

#[test]
fn determinism_killed_and_interrupted_runs_resume_to_the_uninterrupted_blueprint() {
    let dir = TestDir::new();
    dir.small_stones(40, 5);
    dir.write("wall.toml", WALL);
    let full = dir.cairn(&["plan", "wall.toml", "--quiet", "--threads", "1", "--out", "full"]);
    assert_success(&full);
    let want = timeless(&dir.path().join("full/layout.json"));
    let full_layout = read_json(&dir.path().join("full/layout.json")).expect("layout");
    assert_eq!(full_layout["complete"], Value::Bool(true));
    assert!(full_layout.get("resume").is_none(), "a complete blueprint keeps no resume state");
    let n_full = full_layout["stones"].as_array().expect("stones").len();
    assert!(n_full >= 8, "only {n_full} stones: the wall is too small to stop half-way");

    // Killed (SIGKILL: nothing runs after it) once a few stones are placed; the stone the kill
    // lands on depends on timing.
    let mut child = spawn(&dir, &["plan", "wall.toml", "--quiet", "--out", "killed"]);
    let partial = dir.path().join("killed/layout.json");
    assert!(wait_for_partial(&mut child, &partial, 3), "the run ended before it could be killed");
    signal(&child, "KILL");
    wait(&mut child);
    let kept = read_json(&partial).expect("the partial blueprint survives the kill");
    assert_eq!(kept["complete"], Value::Bool(false));
    let n_kept = kept["stones"].as_array().expect("stones").len();
    assert!((3..n_full).contains(&n_kept), "{n_kept} of {n_full} stones kept");
    assert_eq!(kept["summary"]["placed"].as_u64(), Some(n_kept as u64));
    assert!(kept["resume"]["placed"].as_array().is_some_and(|p| p.len() == n_kept));
    // The kept stones are the uninterrupted run's first ones, entry for entry (but for the falls
    // when let go, which the finished run's exact check measures).
    let without_falls = |stones: &[Value]| {
        let mut stones = stones.to_vec();
        for stone in &mut stones {
            stone.as_object_mut().expect("an object").remove("fall_m");
        }
        stones
    };
    let full_stones = full_layout["stones"].as_array().expect("stones");
    assert!(
        full_stones.iter().all(|s| s["fall_m"].is_f64()),
        "the finished run measures the falls"
    );
    assert!(kept["stones"].as_array().expect("stones").iter().all(|s| s.get("fall_m").is_none()));
    assert_eq!(
        without_falls(kept["stones"].as_array().expect("stones")),
        without_falls(&full_stones[..n_kept])
    );
    // A resume with another seed is refused, naming the file; the partial blueprint stays.
    let other = dir.cairn(&["plan", "wall.toml", "--resume", "killed", "--seed", "8", "--quiet"]);
    assert_clean_error(&other, &["killed/layout.json", "another config, seed"]);
    assert_eq!(read_json(&partial).expect("kept"), kept);
    // Resumed, with the run's own config and flags, at another thread count.
    let resumed = dir.cairn(&["plan", "--resume", "killed", "--quiet", "--threads", "2"]);
    assert_success(&resumed);
    assert_eq!(timeless(&partial), want, "the resumed blueprint differs");
    assert!(dir.path().join("killed/structure.ply").exists());
    // Nothing left to resume.
    let again = dir.cairn(&["plan", "--resume", "killed", "--quiet"]);
    assert_clean_error(&again, &["killed/layout.json", "complete"]);

    // Ctrl-C: the run stops cleanly, exit code 130, with its partial blueprint and a finished
    // recording (summary and index).
    let partial = dir.path().join("stopped/layout.json");
    let stderr = interrupt(&dir, "wall.toml", &partial, 2);
    assert!(stderr.contains("interrupted") && stderr.contains("--resume"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    let kept = read_json(&partial).expect("the partial blueprint");
    assert_eq!(kept["complete"], Value::Bool(false));
    assert_eq!(kept["summary"]["stop_reason"], "interrupted");
    let bytes = std::fs::read(dir.path().join("stopped/run.mcap")).expect("run.mcap");
    let summary = mcap::Summary::read(&bytes).expect("readable").expect("a summary");
    assert!(!summary.chunk_indexes.is_empty(), "no chunk index");
    assert!(bytes.ends_with(mcap::MAGIC), "run.mcap has no closing magic");
    assert!(!dir.path().join("stopped/structure.ply").exists());
    let resumed = dir.cairn(&["plan", "wall.toml", "--resume", "stopped", "--quiet"]);
    assert_success(&resumed);
    assert_eq!(timeless(&partial), want, "the blueprint resumed after Ctrl-C differs");
}

/// A small whole dome (two rings of its quarter, mirrored into four) that takes several seconds.
const DOME: &str = r#"
seed = 3
[stock]
path = "stones"
[structure]
kind = "dome"
inner_radius = 0.4
thickness = 0.12
segment_width = 0.15
segment_height = 0.12
extension = 0.06
max_rings = 2
quarters = 4
[planner]
voxel_size = 0.02
yaw_steps = 4
max_consecutive_failures = 4
[physics]
local_check = false
"#;

#[test]
fn determinism_a_killed_or_interrupted_dome_resumes_to_the_uninterrupted_blueprint() {
    let dir = TestDir::new();
    dir.small_stones(10, 4);
    dir.write("dome.toml", DOME);
    let full = dir.cairn(&["plan", "dome.toml", "--quiet", "--threads", "1", "--out", "full"]);
    assert_success(&full);
    let want = timeless(&dir.path().join("full/layout.json"));
    let full_layout = read_json(&dir.path().join("full/layout.json")).expect("layout");
    let n_quarter = full_layout["stones"]
        .as_array()
        .expect("stones")
        .iter()
        .filter(|s| s.get("image_of").is_none())
        .count();
    assert!(n_quarter >= 30, "only {n_quarter} stones in the quarter");

    // Killed once a number of the quarter's stones is placed that the clock picks.
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .expect("clock")
        .subsec_nanos() as usize;
    let at = 3 + nanos % (n_quarter - 10);
    let mut child = spawn(&dir, &["plan", "dome.toml", "--quiet", "--out", "killed"]);
    let partial = dir.path().join("killed/layout.json");
    assert!(wait_for_partial(&mut child, &partial, at), "the run ended before it was killed");
    signal(&child, "KILL");
    wait(&mut child);
    let kept = read_json(&partial).expect("the partial blueprint survives the kill");
    assert_eq!(kept["complete"], Value::Bool(false));
    let n_kept = kept["stones"].as_array().expect("stones").len();
    assert!(
        (at..n_quarter).contains(&n_kept),
        "{n_kept} of {n_quarter} stones kept (killed at {at})"
    );
    // The partial quarter keeps every step and the steps of each segment.
    let state = &kept["resume"];
    let steps = state["step_seconds"].as_array().expect("steps").len();
    let segments: Vec<u64> = state["segment_steps"]
        .as_array()
        .expect("a dome's segments")
        .iter()
        .map(|n| n.as_u64().expect("a count"))
        .collect();
    assert_eq!(segments.iter().sum::<u64>(), steps as u64);
    let n_rejected = state["rejected"].as_array().expect("rejected").len();
    assert_eq!(state["placed"].as_array().expect("placed").len() + n_rejected, steps);
    // Resumed with the run's own config and flags, at another thread count: the whole dome of
    // the uninterrupted run.
    let resumed = dir.cairn(&["plan", "--resume", "killed", "--quiet", "--threads", "2"]);
    assert_success(&resumed);
    assert_eq!(timeless(&partial), want, "the resumed blueprint differs (killed at {at} stones)");

    // Ctrl-C: exit code 130, a partial blueprint to continue.
    let partial = dir.path().join("stopped/layout.json");
    let stderr = interrupt(&dir, "dome.toml", &partial, 5);
    assert!(stderr.contains("interrupted") && stderr.contains("--resume stopped"), "{stderr}");
    let kept = read_json(&partial).expect("the partial blueprint");
    assert_eq!(kept["summary"]["stop_reason"], "interrupted");
    let resumed = dir.cairn(&["plan", "dome.toml", "--resume", "stopped", "--quiet"]);
    assert_success(&resumed);
    assert_eq!(timeless(&partial), want, "the dome resumed after Ctrl-C differs");
}

#[test]
fn a_second_run_into_a_busy_folder_fails_at_once_and_old_outputs_never_look_current() {
    let dir = TestDir::new();
    dir.small_stones(40, 5);
    dir.write("wall.toml", WALL);
    dir.write("small.toml", WALL.replace("length = 0.4", "length = 0.2"));
    // A finished run's outputs...
    assert_success(&dir.cairn(&["plan", "small.toml", "--quiet", "--out", "out"]));
    for name in ["layout.json", "structure.ply", "run.mcap"] {
        assert!(dir.path().join("out").join(name).exists(), "{name}");
    }
    std::fs::copy(dir.path().join("out/layout.json"), dir.path().join("small-layout.json"))
        .expect("a copy of the layout");
    // ...are gone as soon as the next run into the folder starts: killed early, it leaves its
    // own partial files only.
    let mut child = spawn(&dir, &["plan", "wall.toml", "--quiet", "--out", "out"]);
    let started = Instant::now();
    while !dir.path().join("out/run.mcap").exists() || dir.path().join("out/structure.ply").exists()
    {
        assert!(started.elapsed() < Duration::from_secs(60), "the new run did not start");
        std::thread::sleep(Duration::from_millis(5));
    }
    let layout = read_json(&dir.path().join("out/layout.json"));
    assert!(
        layout.as_ref().is_none_or(|l| l["complete"] == Value::Bool(false)),
        "the earlier run's complete layout.json is still there beside the new run.mcap"
    );
    // While it runs, a second run into the same folder fails at once, naming it.
    assert!(wait_for_partial(&mut child, &dir.path().join("out/layout.json"), 1));
    let second = dir.cairn(&["plan", "wall.toml", "--quiet", "--out", "out"]);
    assert_clean_error(&second, &["output folder", "out", "in use"]);
    let resume = dir.cairn(&["plan", "--resume", "out", "--quiet"]);
    assert_clean_error(&resume, &["output folder", "out", "in use"]);
    // `cairn settle` takes the same lock.
    let settle = dir.cairn(&["settle", "small-layout.json", "--quiet", "--out", "out"]);
    assert_clean_error(&settle, &["output folder", "out", "in use"]);
    // SIGTERM stops it like Ctrl-C.
    signal(&child, "TERM");
    assert_eq!(wait(&mut child).code(), Some(130));
    assert!(!dir.path().join("out/structure.ply").exists());
    let layout = read_json(&dir.path().join("out/layout.json")).expect("partial");
    assert_eq!(layout["complete"], Value::Bool(false));
    // Once it has stopped, the folder is free again.
    assert_success(&dir.cairn(&["plan", "small.toml", "--quiet", "--out", "out"]));
    let layout = read_json(&dir.path().join("out/layout.json")).expect("layout");
    assert_eq!(layout["complete"], Value::Bool(true));

    // A partial blueprint without resume state is refused with one line.
    let mut no_state = layout.clone();
    no_state["complete"] = Value::Bool(false);
    dir.write("nostate/layout.json", serde_json::to_vec(&no_state).expect("json"));
    let out = dir.cairn(&["plan", "--resume", "nostate", "--quiet"]);
    assert_clean_error(&out, &["nostate/layout.json", "cannot be resumed"]);
    let out = dir.cairn(&["plan", "--resume", "nowhere", "--quiet"]);
    assert_clean_error(&out, &["nowhere", "no layout.json"]);
}

/// Plans `config` into `stopped/`, sends Ctrl-C (SIGINT) once `partial` holds at least
/// `placed` stones, and checks the run exits with code 130; returns its stderr.
fn interrupt(dir: &TestDir, config: &str, partial: &Path, placed: usize) -> String {
    let mut child = spawn(dir, &["plan", config, "--quiet", "--out", "stopped"]);
    assert!(wait_for_partial(&mut child, partial, placed), "the run ended before Ctrl-C");
    signal(&child, "INT");
    let status = wait(&mut child);
    let mut stderr = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().expect("stderr"), &mut stderr)
        .expect("stderr");
    assert_eq!(status.code(), Some(130), "stderr: {stderr}");
    stderr
}
