//! Bad configs and stones are refused with one line that names the file and the problem.

use crate::util::{TestDir, assert_clean_error};

const SMALL_WALL: &str = "seed = 1\n[stock]\npath = \"stones\"\n[structure]\nkind = \"wall\"\n\
    length = 0.2\nwidth = 0.1\nheight = 0.1\n[physics]\nlocal_check = false\n[output]\nmcap = false\n";

#[test]
fn missing_config_file() {
    let dir = TestDir::new();
    let out = dir.cairn(&["plan", "nope.toml"]);
    assert_clean_error(&out, &["nope.toml"]);
}

#[test]
fn unknown_key_names_key_and_line() {
    let dir = TestDir::new();
    dir.write("w.toml", "seed = 1\n[planner]\nvoxel_size = 0.01\nvoxle = 2\n");
    let out = dir.cairn(&["plan", "w.toml"]);
    assert_clean_error(&out, &["w.toml:4", "voxle"]);
}

#[test]
fn wrong_type_names_key_and_line() {
    let dir = TestDir::new();
    dir.write("w.toml", "[structure]\nkind = \"wall\"\nlength = \"long\"\n");
    let out = dir.cairn(&["plan", "w.toml"]);
    assert_clean_error(&out, &["w.toml:3", "invalid type"]);
}

#[test]
fn negative_size_names_key_and_line() {
    let dir = TestDir::new();
    dir.write("w.toml", "[structure]\nkind = \"wall\"\nlength = -0.7\n");
    let out = dir.cairn(&["plan", "w.toml"]);
    assert_clean_error(&out, &["w.toml:3", "`structure.length`", "must be between 0.01 and 100 m"]);
}

#[test]
fn voxel_larger_than_structure_is_refused() {
    let dir = TestDir::new();
    dir.write(
        "w.toml",
        "[structure]\nkind = \"wall\"\nheight = 0.1\n[planner]\nvoxel_size = 0.5\n",
    );
    let out = dir.cairn(&["plan", "w.toml"]);
    assert_clean_error(&out, &["w.toml:5", "voxel_size"]);
}

#[test]
fn grid_too_large_for_memory_is_refused() {
    let dir = TestDir::new();
    dir.write(
        "w.toml",
        "[structure]\nkind = \"wall\"\nlength = 100.0\nwidth = 100.0\nheight = 50.0\n\
         [planner]\nvoxel_size = 0.001\n",
    );
    let out = dir.cairn(&["plan", "w.toml"]);
    assert_clean_error(&out, &["w.toml:7", "`planner.voxel_size`", "GiB"]);
}

#[test]
fn unknown_structure_kind_is_refused() {
    let dir = TestDir::new();
    dir.write("w.toml", "[structure]\nkind = \"pyramid\"\n");
    let out = dir.cairn(&["plan", "w.toml"]);
    assert_clean_error(&out, &["w.toml:2", "pyramid"]);
}

#[test]
fn missing_stone_folder_names_it() {
    let dir = TestDir::new();
    dir.write("w.toml", SMALL_WALL);
    let out = dir.cairn(&["plan", "w.toml"]);
    assert_clean_error(&out, &["stones"]);
}

#[test]
fn bad_stone_is_skipped_with_a_warning_or_refused_with_strict() {
    let dir = TestDir::new();
    dir.small_stones(3, 5);
    dir.write("stones/broken.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n");
    dir.write("w.toml", SMALL_WALL);
    let out = dir.cairn(&["plan", "w.toml", "--strict"]);
    assert_clean_error(&out, &["broken.obj"]);
    let out = dir.cairn(&["plan", "w.toml", "--quiet"]);
    crate::util::assert_success(&out);
    let out = dir.cairn(&["plan", "w.toml"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("broken.obj"), "no warning naming the bad stone:\n{stderr}");
}

/// Runs `cairn ARGS` on a config and checks it fails quickly with one clean line holding every
/// needle: the run must be refused by validation, before stones are loaded or grids allocated.
fn refused_quickly(text: &str, args: &[&str], needles: &[&str]) {
    let dir = TestDir::new();
    dir.write("w.toml", text);
    let mut all = vec!["plan", "w.toml"];
    all.extend_from_slice(args);
    let started = std::time::Instant::now();
    let out = dir.cairn(&all);
    let seconds = started.elapsed().as_secs_f64();
    assert_clean_error(&out, needles);
    assert!(seconds < 10.0, "refusing took {seconds:.1} s");
}

#[test]
fn a_million_yaw_steps_are_refused() {
    refused_quickly(
        "[planner]\nyaw_steps = 1000000\n",
        &[],
        &["w.toml:2", "`planner.yaw_steps`", "between 1 and 72", "1000000"],
    );
}

#[test]
fn a_layer_far_below_the_voxel_is_refused() {
    refused_quickly(
        "[structure]\nkind = \"wall\"\nlayer_height = 1e-6\n",
        &[],
        &["w.toml:3", "`structure.layer_height`", "one voxel (0.01 m)", "got 1e-6"],
    );
}

#[test]
fn a_height_of_two_to_the_64_is_refused() {
    // TOML integers are i64: 2^64 does not even parse, and the error still names key and line.
    refused_quickly(
        "[structure]\nkind = \"wall\"\nheight = 18446744073709551616\n",
        &[],
        &["w.toml:3", "structure.height"],
    );
    refused_quickly(
        "[structure]\nkind = \"wall\"\nheight = 18446744073709551616.0\n",
        &[],
        &["w.toml:3", "`structure.height`", "between 0.01 and 100 m"],
    );
}

#[test]
fn a_width_of_1e308_is_refused() {
    refused_quickly(
        "[structure]\nkind = \"wall\"\nwidth = 1e308\n",
        &[],
        &["w.toml:3", "`structure.width`", "between 0.01 and 100 m", "got 1e308"],
    );
}

#[test]
fn a_billion_physics_steps_are_refused() {
    refused_quickly(
        "[physics]\ntime_step = 1e-9\nduration = 5\n",
        &[],
        &["w.toml:2", "`physics.time_step`", "between 0.00001 and 1 s"],
    );
    refused_quickly(
        "[physics]\ntime_step = 0.00001\nduration = 10000\n",
        &[],
        &["w.toml:3", "`physics.duration`", "1000000000 steps"],
    );
}

#[test]
fn a_key_of_another_structure_kind_is_refused_by_its_line() {
    refused_quickly(
        "[structure]\nkind = \"wall\"\nlength = 0.7\nspan = 0.8\n",
        &[],
        &["w.toml:4", "unknown field `span`"],
    );
    refused_quickly(
        "[structure]\nkind = \"arch\"\nprofile = \"oval\"\n",
        &[],
        &["w.toml:3", "`structure.profile`", "unknown variant `oval`"],
    );
}

#[test]
fn bad_flags_are_blamed_on_the_flag() {
    refused_quickly("", &["--stones", "s", "--scale=-1"], &["--scale: must be between", "got -1"]);
    refused_quickly("", &["--threads", "0"], &["--threads: must be between 1 and 1024, got 0"]);
}

/// A planned layout with one stone's pose or scale broken is refused by `cairn settle` and
/// `cairn check` with one line naming the layout, the stone and the field, before any physics.
#[test]
fn a_layout_with_a_broken_pose_names_the_stone_and_the_field() {
    let dir = TestDir::new();
    dir.small_stones(4, 5);
    dir.write("w.toml", SMALL_WALL);
    crate::util::assert_success(&dir.cairn(&["plan", "w.toml", "--quiet"]));
    let layout: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("w/layout.json")).expect("layout"))
            .expect("json");
    assert!(layout["stones"].as_array().expect("stones").len() >= 2, "too few stones placed");
    type Break = fn(&mut serde_json::Value);
    let cases: [(Break, &[&str]); 5] = [
        (
            |s| s["orientation"] = serde_json::json!({"w": 0.0, "x": 0.0, "y": 0.0, "z": 0.0}),
            &["`orientation`", "norm 0e0"],
        ),
        (|s| s["position"][0] = serde_json::json!(1e300), &["`position.x`", "1e9"]),
        (|s| s["orientation"]["w"] = serde_json::json!(1e300), &["`orientation`", "norm inf"]),
        (|s| s["planned"]["position"][2] = serde_json::json!(-2e9), &["`planned.position.z`"]),
        (|s| s["scale"] = serde_json::json!(1e300), &["`scale`", "between 0.000001 and 1000"]),
    ];
    for (k, (breaks, needles)) in cases.iter().enumerate() {
        let mut broken = layout.clone();
        breaks(&mut broken["stones"][1]);
        let name = format!("broken{k}.json");
        dir.write(&name, serde_json::to_vec(&broken).expect("json"));
        for command in ["settle", "check"] {
            let out = dir.cairn(&[command, &name]);
            let mut all = vec![name.as_str(), "stones[1] (order 1"];
            all.extend_from_slice(needles);
            assert_clean_error(&out, &all);
        }
    }
}

/// `cairn settle` judges a layout with the config embedded in it: a duration of 10⁹ s there is
/// refused at once with the key and its bound, not simulated.
#[test]
fn a_settle_of_a_billion_seconds_is_refused() {
    let dir = TestDir::new();
    dir.small_stones(3, 5);
    dir.write("w.toml", SMALL_WALL);
    crate::util::assert_success(&dir.cairn(&["plan", "w.toml", "--quiet"]));
    let mut layout: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("w/layout.json")).expect("layout"))
            .expect("json");
    for (key, value, needles) in [
        ("duration", 1e9, ["`physics.duration`", "between 0.001 and 10000 s", "got 1e9"]),
        ("time_step", 1e-5, ["`physics.duration`", "500000 steps", "more than 100000"]),
    ] {
        layout["config"]["physics"][key] = serde_json::json!(value);
        dir.write("long.json", serde_json::to_vec(&layout).expect("json"));
        let started = std::time::Instant::now();
        let out = dir.cairn(&["settle", "long.json"]);
        let mut all = vec!["long.json"];
        all.extend_from_slice(&needles);
        assert_clean_error(&out, &all);
        assert!(started.elapsed().as_secs_f64() < 10.0, "refusing took too long");
        assert!(!dir.path().join("settle/run.mcap").exists(), "a recording was started");
        layout["config"]["physics"][key] =
            serde_json::json!(if key == "duration" { 5.0 } else { 0.01 });
    }
}
