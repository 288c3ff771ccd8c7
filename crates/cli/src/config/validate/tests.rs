//! The validation layer: defaults agree with the libraries and with assets/wall.toml, every bound
//! is enforced with the key and its line, flags are blamed as flags.

use std::path::PathBuf;

use cairn_physics::PhysicsConfig;
use cairn_planner::{DomeParams, PlanConfig};

use super::*;
use crate::config::ConfigFile;

fn loaded(text: &str) -> LoadedConfig {
    LoadedConfig {
        path: PathBuf::from("t.toml"),
        base_dir: PathBuf::from("."),
        text: text.to_string(),
        file: ConfigFile::from_toml(text).expect("parses"),
    }
}

fn settings(text: &str) -> anyhow::Result<Settings> {
    validate(&loaded(text), &Flags::default())
}

fn error(text: &str) -> String {
    match settings(text) {
        Ok(_) => panic!("expected an error for:\n{text}"),
        Err(err) => format!("{err:#}"),
    }
}

#[test]
fn defaults_are_the_libraries_defaults() {
    let s = settings("").expect("the empty config is valid");
    assert_eq!(s.physics, PhysicsConfig::default());
    assert_eq!(s.plan, PlanConfig::default());
    assert_eq!(s.voxel_size, cairn_planner::DEFAULT_VOXEL_SIZE);
    assert!(s.local_check && !s.global_check && s.mcap);
    assert_eq!(s.target.kind(), "wall");
    // docs/method.md's figures, independently of the libraries' Default impls.
    assert_eq!(s.plan.placement.rotations.len(), 24);
    assert_eq!((s.physics.gravity, s.physics.friction, s.physics.dt), (1.62, 0.6, 0.01));
    assert_eq!((s.plan.placement.stability.delta, s.plan.placement.stability.alpha), (0.01, 0.005));
}

#[test]
fn assets_wall_toml_lists_every_key_with_its_default() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../assets/wall.toml");
    let file = LoadedConfig::read(std::path::Path::new(path)).expect("assets/wall.toml parses");
    // Every key is set in the file, and set to the value an empty file gets, except the stock
    // (the bundled limestone scans, in centimetres) and the collider: the wall's stones collide
    // as convex decompositions, so that they rest on the scans' real surfaces (its comment gives
    // the default).
    let mut defaults = settings("").expect("valid").effective;
    assert_eq!(file.file.stock.path.as_deref(), Some("stones/limestone-132"));
    assert_eq!(file.file.stock.scale, Some(0.01));
    defaults.stock.path = file.file.stock.path.clone();
    defaults.stock.scale = file.file.stock.scale;
    assert_eq!(defaults.physics.collider, Some(crate::config::Collider::ConvexHull));
    assert_eq!(file.file.physics.collider, Some(crate::config::Collider::ConvexDecomposition));
    let text = std::fs::read_to_string(path).expect("assets/wall.toml");
    assert!(text.contains("collider = \"convex_decomposition\" # default \"convex_hull\""));
    defaults.physics.collider = file.file.physics.collider;
    assert_eq!(file.file, defaults, "assets/wall.toml differs from the defaults");
}

#[test]
fn every_value_used_is_written_back() {
    let s = settings("[structure]\nkind = \"dome\"\n").expect("valid");
    let StructureFile::Dome(d) = &s.effective.structure else { panic!("dome") };
    assert_eq!(d.inner_radius, Some(DomeParams::default().inner_radius));
    assert_eq!(d.max_rings, Some(0));
    assert_eq!(s.effective.physics.time_step, Some(PhysicsConfig::default().dt));
}

#[test]
fn the_dome_ground_is_the_planners() {
    let s = settings("[structure]\nkind = \"dome\"\n").expect("valid");
    let Target::Dome { params, whole: false } = &s.target else { panic!("a quarter dome") };
    let (a, b) = (s.target.ground(), params.ground());
    assert_eq!((a.plane_z, a.meshes.len()), (b.plane_z, b.meshes.len()));
}

#[test]
fn quarters_choose_the_quarter_or_the_whole_dome() {
    let quarter = settings("[structure]\nkind = \"dome\"\n").expect("valid");
    let StructureFile::Dome(d) = &quarter.effective.structure else { panic!("dome") };
    assert_eq!(d.quarters, Some(1));
    let whole = settings("[structure]\nkind = \"dome\"\nquarters = 4\n").expect("valid");
    assert!(matches!(whole.target, Target::Dome { whole: true, .. }));
    // A point on the far side of φ = 90° (x < 0) is inside the whole dome's shell, outside the
    // quarter's.
    let p = nalgebra::Point3::new(-0.5, 0.9, 0.3);
    assert!(whole.target.region().signed_distance(&p) < 0.0);
    assert!((quarter.target.region().signed_distance(&p) - 0.5).abs() < 1e-12);
    let message = error("[structure]\nkind = \"dome\"\nquarters = 2\n");
    assert_eq!(
        message,
        "t.toml:3: `structure.quarters`: must be 1 (the planned quarter) or 4 (the whole dome), got 2"
    );
    // A value of the wrong type is refused when the file is parsed.
    assert!(ConfigFile::from_toml("[structure]\nkind = \"dome\"\nquarters = \"all\"\n").is_err());
}

/// Each bad value is refused with `t.toml:LINE: `table.key``, LINE the value's line (always 3:
/// the table header on line 1 or 2, the key on 3).
#[test]
fn every_numeric_key_has_a_lower_and_an_upper_bound() {
    let cases: &[(&str, &str, &str, &[&str])] = &[
        ("planner", "", "voxel_size", &["0.0001", "0.5", "nan"]),
        ("planner", "", "yaw_steps", &["0", "1000000"]),
        ("planner", "", "weight_ground", &["-1", "1e9"]),
        ("planner", "", "weight_boundary", &["-0.1", "inf"]),
        ("planner", "", "weight_guide", &["-1", "1e4"]),
        ("planner", "", "delta", &["0", "2"]),
        ("planner", "", "alpha", &["-0.1", "1"]),
        ("planner", "", "max_consecutive_failures", &["0", "1000000000"]),
        ("planner", "", "layer_patience", &["0", "1000000000"]),
        ("planner", "", "max_stones", &["100000000000"]),
        ("planner", "", "tolerance", &["0", "0.1", "nan"]),
        ("planner", "", "contact_tolerance", &["0", "0.1", "-0.001", "inf"]),
        ("planner", "", "placement_attempts", &["0", "100"]),
        ("planner", "", "assembly_gap", &["0", "0.1", "nan"]),
        ("planner", "", "assembly_tilt_deg", &["-1", "45", "inf"]),
        ("structure", "kind = \"wall\"", "length", &["0", "-1", "1e308", "200"]),
        ("structure", "kind = \"wall\"", "width", &["0.001", "1e308"]),
        ("structure", "kind = \"wall\"", "height", &["-0.7", "1e20"]),
        ("structure", "kind = \"wall\"", "layer_height", &["1e-6", "-1", "1000", "0.005"]),
        ("structure", "kind = \"arch\"", "span", &["0", "1e9"]),
        ("structure", "kind = \"arch\"", "base_thickness", &["0", "1e9"]),
        ("structure", "kind = \"arch\"", "crown_height", &["-1", "1e9"]),
        ("structure", "kind = \"arch\"", "depth", &["0", "1e9"]),
        ("structure", "kind = \"arch\"", "layer_height", &["1e-6", "-1", "1000"]),
        ("structure", "kind = \"custom\"", "mesh_scale", &["0", "1e9"]),
        ("structure", "kind = \"custom\"", "layer_height", &["1e-6", "1e9"]),
        ("structure", "kind = \"dome\"", "inner_radius", &["0.01", "1e9"]),
        ("structure", "kind = \"dome\"", "transition_elevation_deg", &["0", "91"]),
        ("structure", "kind = \"dome\"", "thickness", &["0", "1e9"]),
        ("structure", "kind = \"dome\"", "segment_width", &["0", "1e9"]),
        ("structure", "kind = \"dome\"", "segment_height", &["0", "1e9"]),
        ("structure", "kind = \"dome\"", "extension", &["-0.1", "1e9"]),
        ("structure", "kind = \"dome\"", "max_rings", &["1000000"]),
        ("structure", "kind = \"dome\"", "quarters", &["0", "2", "3", "5"]),
        ("stock", "", "scale", &["0", "-1", "1e9"]),
        ("physics", "", "gravity", &["0", "1e6"]),
        ("physics", "", "friction", &["-0.1", "100"]),
        ("physics", "", "density", &["0", "1e9"]),
        ("physics", "", "time_step", &["0", "1e-9", "10"]),
        ("physics", "", "duration", &["0", "1e9"]),
        ("physics", "", "local_max_speed", &["0", "1e9"]),
        ("physics", "", "local_max_rotation_deg", &["0", "360"]),
        ("physics", "", "local_max_displacement", &["0", "1e9", "-inf", "nan"]),
        ("physics", "", "global_max_speed", &["0", "1e9"]),
        ("physics", "", "global_max_displacement", &["0", "1e9"]),
    ];
    for (table, extra, key, values) in cases {
        for value in *values {
            let text = if extra.is_empty() {
                format!("[{table}]\n\n{key} = {value}\n")
            } else {
                format!("[{table}]\n{extra}\n{key} = {value}\n")
            };
            let message = error(&text);
            assert!(
                message.starts_with(&format!("t.toml:3: `{table}.{key}`: must be")),
                "{table}.{key} = {value}: {message}"
            );
        }
    }
}

#[test]
fn the_bounds_accept_their_ends_and_stay_inside_the_libraries_validity() {
    // Every physics key at its lower end, then at its upper end (with a duration the step count
    // allows): cairn_physics::PhysicsConfig::validate accepts both, so the two never disagree.
    let low = "[physics]\ngravity = 0.01\nfriction = 0\ndensity = 1\ntime_step = 0.00001\n\
               duration = 0.001\nlocal_max_speed = 0.000001\nlocal_max_rotation_deg = 0.001\n\
               local_max_displacement = 0.00001\nglobal_max_speed = 0.000001\n\
               global_max_displacement = 0.00001\n";
    settings(low).expect("the lower ends are valid");
    let high = "[physics]\ngravity = 100\nfriction = 10\ndensity = 100000\ntime_step = 1\n\
                duration = 10000\nlocal_max_speed = 1000\nlocal_max_rotation_deg = 180\n\
                local_max_displacement = inf\nglobal_max_speed = 1000\n\
                global_max_displacement = 1000\n";
    let s = settings(high).expect("the upper ends are valid");
    assert_eq!(s.physics.local_max_displacement, f64::INFINITY);
    settings("[planner]\nyaw_steps = 72\nvoxel_size = 0.1\n[structure]\nlength = 1\nwidth = 1\nheight = 1\nlayer_height = 0.1\n")
        .expect("upper planner ends");
    let s = settings("[structure]\nlayer_height = 0\n").expect("0: no layers");
    let Target::Structure(wall) = &s.target else { panic!("wall") };
    assert!(wall.layers.is_empty());
}

#[test]
fn relational_checks_name_the_key_and_line() {
    // A layer thinner than the voxel.
    let m = error("[planner]\nvoxel_size = 0.02\n[structure]\nlayer_height = 0.01\n");
    assert!(m.starts_with("t.toml:4: `structure.layer_height`: must be 0 (no layers) or between one voxel (0.02 m)"), "{m}");
    // A voxel larger than half the wall (the planner's typed error, mapped to the key).
    let m = error("[structure]\nheight = 0.1\n[planner]\nvoxel_size = 0.06\n");
    assert!(m.starts_with("t.toml:4: `planner.voxel_size`:"), "{m}");
    assert!(m.contains("half the wall's smallest side"), "{m}");
    // A grid over the planner's memory cap, refused before it is allocated.
    let m = error(
        "[structure]\nlength = 100\nwidth = 100\nheight = 100\n[planner]\nvoxel_size = 0.01\n",
    );
    assert!(m.starts_with("t.toml:6: `planner.voxel_size`:") && m.contains("GiB"), "{m}");
    // 10^9 physics steps.
    let m = error("[physics]\ntime_step = 0.00001\nduration = 5000\n");
    assert!(m.starts_with("t.toml:3: `physics.duration`:") && m.contains("500000000 steps"), "{m}");
    let m = error("[physics]\ntime_step = 0.5\nduration = 0.1\n");
    assert!(m.starts_with("t.toml:2: `physics.time_step`:"), "{m}");
    // Dome segment grids over the cap.
    let m =
        error("[structure]\nkind = \"dome\"\nsegment_width = 5\n[planner]\nvoxel_size = 0.002\n");
    assert!(m.starts_with("t.toml:3: `structure.segment_width`:"), "{m}");
    // A dome thinner than two voxels: the planner's own check, mapped to the voxel size.
    let m = error("[structure]\nkind = \"dome\"\nthickness = 0.03\n[planner]\nvoxel_size = 0.02\n");
    assert!(m.starts_with("t.toml:5: `planner.voxel_size`:"), "{m}");
    // A triangular arch's angle on a round arch.
    let m = error("[structure]\nkind = \"arch\"\nbase_angle_deg = 50\n");
    assert!(m.starts_with("t.toml:3: `structure.base_angle_deg`:"), "{m}");
    let m = error("[structure]\nkind = \"arch\"\nprofile = \"triangle\"\nbase_angle_deg = 90\n");
    assert!(
        m.starts_with("t.toml:4: `structure.base_angle_deg`: must be between 1 and 89 degrees"),
        "{m}"
    );
    // A custom structure without its region.
    let m = error("[structure]\nkind = \"custom\"\n");
    assert!(m.contains("`structure.region`"), "{m}");
}

#[test]
fn flag_values_are_blamed_on_the_flag() {
    let config = loaded("[stock]\nscale = 1.0\n");
    for scale in [-1.0, 0.0, f64::NAN, 1e9] {
        let flags = Flags { stones: Some("s".into()), scale: Some(scale), ..Flags::default() };
        let Err(err) = validate(&config, &flags) else { panic!("--scale {scale} accepted") };
        let m = format!("{err:#}");
        assert!(m.starts_with("--scale: must be between 0.000001 and 1000, got"), "{m}");
    }
    let flags = Flags { seed: Some(99), stones: Some("s".into()), ..Flags::default() };
    let s = validate(&config, &flags).expect("valid");
    assert_eq!((s.seed, s.stock.scale, s.effective.seed), (99, 1.0, Some(99)));
    assert_eq!(s.stock.pattern, PathBuf::from("s"));
    assert!(
        threads(0).unwrap_err().to_string().starts_with("--threads: must be between 1 and 1024")
    );
    assert!(threads(100_000).is_err());
    assert_eq!(threads(4).expect("4 threads"), 4);
}

#[test]
fn an_embedded_config_without_text_names_the_layout() {
    let mut config = loaded("[physics]\ngravity = 0\n");
    config.path = PathBuf::from("out/layout.json");
    config.text.clear();
    let Err(err) = validate(&config, &Flags::default()) else { panic!("gravity 0 accepted") };
    assert!(
        format!("{err:#}").starts_with("out/layout.json: `physics.gravity`: must be"),
        "{err:#}"
    );
}

#[test]
fn every_shipped_config_validates() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../assets");
    let mut n = 0;
    for entry in std::fs::read_dir(dir).expect("assets") {
        let path = entry.expect("entry").path();
        if path.extension().is_some_and(|e| e == "toml") {
            let config = LoadedConfig::read(&path).expect("parses");
            validate(&config, &Flags::default())
                .unwrap_or_else(|err| panic!("{}: {err:#}", path.display()));
            n += 1;
        }
    }
    assert!(n >= 6, "only {n} configs in assets/");
}
