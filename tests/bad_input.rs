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
    assert_clean_error(&out, &["w.toml:3", "structure.length", "positive"]);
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
        "[structure]\nkind = \"wall\"\nlength = 1000.0\nwidth = 1000.0\nheight = 100.0\n\
         [planner]\nvoxel_size = 0.001\n",
    );
    let out = dir.cairn(&["plan", "w.toml"]);
    assert_clean_error(&out, &["w.toml", "voxel"]);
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
