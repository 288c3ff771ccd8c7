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
    let out = dir.cairn(&["plan", "w.toml"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("broken.obj"), "no warning naming the bad stone:\n{stderr}");
    assert!(stderr.contains("planning a wall from 3 stones"), "{stderr}");
    // `--quiet` hides the progress messages, not the warning.
    let out = dir.cairn(&["plan", "w.toml", "--quiet"]);
    crate::util::assert_success(&out);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.lines().any(|l| l.starts_with("warning: skipping ") && l.contains("broken.obj")),
        "--quiet hid the warning naming the bad stone:\n{stderr}"
    );
    assert!(!stderr.contains("planning a wall"), "--quiet showed progress:\n{stderr}");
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
fn resting_on_a_centering_that_is_not_there_is_refused() {
    // `rest_on_centering` puts the centering into G; without the formwork in the physics checks
    // nothing would hold the stones laid on it.
    refused_quickly(
        "[structure]\nkind = \"arch\"\nrest_on_centering = true\n",
        &[],
        &["w.toml:3", "`structure.rest_on_centering`", "needs `formwork = true`"],
    );
    refused_quickly(
        "[structure]\nkind = \"arch\"\nformwork = false\nrest_on_centering = true\n",
        &[],
        &["w.toml:4", "`structure.rest_on_centering`", "needs `formwork = true`"],
    );
    // Only arches have a centering.
    refused_quickly(
        "[structure]\nkind = \"wall\"\nformwork = true\nrest_on_centering = true\n",
        &[],
        &["w.toml:4", "unknown field `rest_on_centering`"],
    );
}

#[test]
fn bad_flags_are_blamed_on_the_flag() {
    refused_quickly("", &["--stones", "s", "--scale=-1"], &["--scale: must be between", "got -1"]);
    refused_quickly("", &["--threads", "0"], &["--threads: must be between 1 and 1024, got 0"]);
}

/// The shipped limestone scans (centimetres).
fn limestones() -> String {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../assets/stones/limestone-132")
        .to_string_lossy()
        .into_owned()
}

/// A wall of 0.7 × 0.4 × 0.7 m (the paper's) from a stock, without physics or recording.
fn paper_wall(stock: &str, scale: f64) -> String {
    format!(
        "seed = 1\n[stock]\npath = {stock:?}\nscale = {scale}\n[structure]\nkind = \"wall\"\n\
         length = 0.7\nwidth = 0.4\nheight = 0.7\n[physics]\nlocal_check = false\n\
         [output]\nmcap = false\n"
    )
}

#[test]
fn a_stock_in_centimetres_read_as_metres_fails_fast_with_the_scale_to_use() {
    // The README's example without `--scale 0.01`: 17 m stones in a 0.7 m wall. Refused at load,
    // in well under the 10 s the test allows (it took more than 4 GB within 22 s before).
    refused_quickly(
        &paper_wall("nowhere", 0.01),
        &["--stones", &limestones(), "--scale", "1"],
        &[
            "limestone-132: no stone fits the wall",
            "all 132 stones",
            "17.344 m across",
            "are the units centimetres (scale 0.01)? try --scale 0.01",
        ],
    );
    // The same stock named by the config: the hint names the key.
    refused_quickly(
        &paper_wall(&limestones(), 1.0),
        &[],
        &["no stone fits the wall", "try `scale = 0.01` in [stock]"],
    );
    // And as millimetres (scale 0.0001: 1.7 cm stones, under two voxels of 1 cm).
    refused_quickly(
        &paper_wall(&limestones(), 0.0001),
        &[],
        &["under 2 voxels of 0.01 m", "centimetres (scale 0.01)? try `scale = 0.01` in [stock]"],
    );
}

/// An OBJ box `size` metres, optionally with its six faces' vertices split (each face its own
/// four, as exporters that split along seams write them).
fn obj_box(size: [f64; 3], split: bool) -> String {
    let corner = |n: usize| [0, 1, 2].map(|a| if (n >> a) & 1 == 1 { size[a] } else { 0.0 });
    // Each face as four corners, counter-clockwise seen from outside.
    let faces: [[usize; 4]; 6] =
        [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]];
    let mut text = String::new();
    if split {
        for (f, face) in faces.iter().enumerate() {
            for &c in face {
                let [x, y, z] = corner(c);
                text += &format!("v {x} {y} {z}\n");
            }
            let b = 4 * f + 1;
            text += &format!("f {} {} {}\nf {} {} {}\n", b, b + 1, b + 2, b, b + 2, b + 3);
        }
    } else {
        for c in 0..8 {
            let [x, y, z] = corner(c);
            text += &format!("v {x} {y} {z}\n");
        }
        for face in faces {
            let [a, b, c, d] = face.map(|c| c + 1);
            text += &format!("f {a} {b} {c}\nf {a} {c} {d}\n");
        }
    }
    text
}

#[test]
fn stones_of_the_wrong_size_are_skipped_with_a_warning_that_names_them() {
    let dir = TestDir::new();
    dir.small_stones(3, 5);
    // 12 m long: a stone in centimetres among stones in metres; 5 mm: under two voxels.
    dir.write("stones/huge.obj", obj_box([12.0, 8.0, 6.0], false));
    dir.write("stones/tiny.obj", obj_box([0.005, 0.004, 0.003], false));
    dir.write("w.toml", SMALL_WALL);
    let out = dir.cairn(&["plan", "w.toml", "--quiet"]);
    crate::util::assert_success(&out);
    let stderr = String::from_utf8_lossy(&out.stderr);
    let line = |name: &str| {
        stderr
            .lines()
            .find(|l| l.contains(name))
            .unwrap_or_else(|| panic!("no warning naming {name}:\n{stderr}"))
            .to_string()
    };
    let huge = line("huge.obj");
    assert!(huge.starts_with("warning: skipping "), "{huge}");
    assert!(huge.contains("stone is 12.000 m across, too large for the wall"), "{huge}");
    assert!(huge.ends_with("try `scale = 0.01` in [stock]"), "{huge}");
    let tiny = line("tiny.obj");
    assert!(tiny.contains("under 2 voxels of 0.01 m"), "{tiny}");
    // With --strict the first of them fails the run.
    let out = dir.cairn(&["plan", "w.toml", "--strict"]);
    assert_clean_error(&out, &["(--strict)", "huge.obj", "try `scale = 0.01` in [stock]"]);
}

#[test]
fn a_stone_in_other_units_than_the_rest_is_named() {
    let dir = TestDir::new();
    // Four stones of 0.25–0.3 m and one 1.2 cm across (22× smaller than the median, but above
    // two voxels of 5 mm: it loads, and is named).
    for (k, s) in [0.25, 0.3, 0.28, 0.27].iter().enumerate() {
        dir.write(&format!("stones/s{k}.obj"), obj_box([*s, 0.6 * s, 0.5 * s], false));
    }
    dir.write("stones/odd.obj", obj_box([0.012, 0.008, 0.006], false));
    dir.write(
        "w.toml",
        "seed = 1\n[stock]\npath = \"stones\"\n[structure]\nkind = \"wall\"\nlength = 0.6\n\
         width = 0.3\nheight = 0.2\n[planner]\nvoxel_size = 0.005\nmax_stones = 1\n\
         [physics]\nlocal_check = false\n[output]\nmcap = false\n",
    );
    let out = dir.cairn(&["plan", "w.toml", "--quiet"]);
    crate::util::assert_success(&out);
    let stderr = String::from_utf8_lossy(&out.stderr);
    let odd: Vec<&str> = stderr.lines().filter(|l| l.contains("odd.obj")).collect();
    assert_eq!(odd.len(), 1, "{stderr}");
    assert!(
        odd[0].contains("0.0120 m across, 22× smaller than the stock's median stone (0.2700 m)"),
        "{}",
        odd[0]
    );
    assert!(!stderr.contains("s1.obj"), "{stderr}");
}

#[test]
fn a_run_that_places_nothing_fails_and_says_why() {
    let dir = TestDir::new();
    // 0.25 m long: it passes the size check (the 0.22 × 0.12 × 0.12 m grid's diagonal is 0.28 m)
    // but no pose of it fits the 0.2 m wall. Drawn until 30 draws in a row have failed.
    dir.write("stones/rod.obj", obj_box([0.25, 0.03, 0.03], false));
    dir.write("w.toml", SMALL_WALL);
    let out = dir.cairn(&["plan", "w.toml", "--quiet"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    let errors: Vec<&str> = stderr.lines().filter(|l| l.starts_with("error: ")).collect();
    assert_eq!(errors.len(), 1, "{stderr}");
    assert!(
        errors[0].contains(
            "w.toml: no stone was placed: 30 of 30 draws found no feasible position; the stones \
             are 0.250–0.250 m across, the voxel is 0.01 m, the wall 0.220 × 0.120 × 0.120 m"
        ),
        "{}",
        errors[0]
    );
}

#[test]
fn a_scan_split_along_its_seams_is_welded_with_a_warning() {
    let dir = TestDir::new();
    dir.write("stones/seams.obj", obj_box([0.08, 0.06, 0.04], true));
    dir.write("w.toml", SMALL_WALL);
    let out = dir.cairn(&["plan", "w.toml", "--quiet", "--strict", "--out", "out"]);
    crate::util::assert_success(&out);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.lines().any(|l| l.starts_with("warning: ")
            && l.contains("seams.obj: welded 16 seam vertices")),
        "{stderr}"
    );
    // The blueprint's stone is reloaded the same way: the exact check reads it back and passes.
    let layout = std::fs::read_to_string(dir.path().join("out/layout.json")).expect("layout");
    assert!(layout.contains("seams.obj"), "the welded stone was not placed");
    crate::util::assert_success(&dir.cairn(&["check", "out/layout.json"]));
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

#[test]
fn a_boundary_margin_on_a_dome_is_refused() {
    refused_quickly(
        "[structure]\nkind = \"dome\"\n[planner]\nboundary_margin = 0.002\n",
        &[],
        &["w.toml:4", "`planner.boundary_margin`", "only a wall's or an arch's boundary"],
    );
}
