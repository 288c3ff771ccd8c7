//! The TOML config file (`wall.toml` and friends) and its validation into library configs.
//!
//! Three layers, as in fd and ripgrep: [`ConfigFile`] is the serde image of the file, the CLI's
//! flags override some of it, and `cmd_plan::validate` turns both into the plain library configs. Every
//! problem names the key and, where it can be found, its line.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use serde::{Deserialize, Serialize};

/// The whole config file. Unknown keys are refused.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct ConfigFile {
    /// Seed of the stone draws.
    pub seed: u64,
    /// Where the stones come from.
    pub stock: StockFile,
    /// What is built.
    pub structure: StructureFile,
    /// The placement constants of METHOD.md.
    pub planner: PlannerFile,
    /// The physical checks.
    pub physics: PhysicsFile,
    /// What is written.
    pub output: OutputFile,
}

/// `[stock]`.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct StockFile {
    /// A folder of PLY/OBJ files or a glob, relative to the config file.
    pub path: String,
    /// Factor from file units to metres.
    pub scale: f64,
    /// `"without_replacement"` or `"with_replacement"`.
    pub draw: String,
    /// Any bad stone is an error instead of a warning.
    pub strict: bool,
}

/// `[structure]`: the kind and its parameters; parameters of other kinds are refused.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct StructureFile {
    /// `"wall"` (more kinds to come).
    pub kind: String,
    /// Wall length along x, metres.
    pub length: Option<f64>,
    /// Wall width along y, metres.
    pub width: Option<f64>,
    /// Wall height, metres.
    pub height: Option<f64>,
    /// Layer height, metres; 0 plans the whole height at once.
    pub layer_height: Option<f64>,
    /// Arch inner profile: `"round"` or `"triangle"`.
    pub profile: Option<String>,
    /// Triangular arch base angle, degrees.
    pub base_angle_deg: Option<f64>,
    /// Arch inner span, metres.
    pub span: Option<f64>,
    /// Arch thickness at each base, metres.
    pub base_thickness: Option<f64>,
    /// Height of the arch's exterior top above the inner apex, metres.
    pub crown_height: Option<f64>,
    /// Arch depth along y, metres.
    pub depth: Option<f64>,
    /// Custom: closed mesh of the region stones may occupy (relative to the config).
    pub region: Option<String>,
    /// Custom: closed mesh of the solid ground.
    pub ground: Option<String>,
    /// Custom: closed mesh whose surface is the guiding surface.
    pub guide: Option<String>,
    /// Custom: unit scale of the meshes (file units to metres).
    pub mesh_scale: Option<f64>,
    /// Dome: radius of the inner sphere, metres.
    pub inner_radius: Option<f64>,
    /// Dome: elevation where the inner sphere turns into the tangent cone, degrees.
    pub transition_elevation_deg: Option<f64>,
    /// Dome: shell thickness, metres.
    pub thickness: Option<f64>,
    /// Dome: segment width along the mid-surface, metres.
    pub segment_width: Option<f64>,
    /// Dome: ring height along the meridian, metres.
    pub segment_height: Option<f64>,
    /// Dome: extension of each segment's stacking region, metres.
    pub extension: Option<f64>,
    /// Dome: plan at most this many rings (0: up to the apex).
    pub max_rings: Option<usize>,
}

/// `[planner]`.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct PlannerFile {
    /// Voxel size τ, metres.
    pub voxel_size: f64,
    /// Yaw steps; the pose count is twice this (each with and without a flip).
    pub yaw_steps: usize,
    /// w1.
    pub weight_ground: f64,
    /// w2.
    pub weight_boundary: f64,
    /// w3.
    pub weight_guide: f64,
    /// δ of ST, metres.
    pub delta: f64,
    /// α of ST, metres.
    pub alpha: f64,
    /// Stop after this many consecutive failed draws.
    pub max_consecutive_failures: usize,
    /// Raise a layer after this many consecutive failed draws.
    pub layer_patience: usize,
    /// Stop after placing this many stones (0: no budget).
    pub max_stones: usize,
}

/// `[physics]`.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct PhysicsFile {
    /// Run the local check after every placement.
    pub local_check: bool,
    /// Run the global check of the finished structure.
    pub global_check: bool,
    /// Gravity, m/s², pointing to −z.
    pub gravity: f64,
    /// Coulomb friction coefficient.
    pub friction: f64,
    /// Stone density, kg/m³.
    pub density: f64,
    /// Time step, seconds.
    pub time_step: f64,
    /// Simulated time, seconds.
    pub duration: f64,
    /// `"convex_hull"` or `"convex_decomposition"`.
    pub collider: String,
    /// `"manifold"` (Coulomb's law per contact manifold, rapier's `Simplified`) or
    /// `"per_contact"` (rapier's `Coulomb`, which under-grips by about 13% in rapier 0.36).
    pub friction_model: String,
    /// Local check: largest final speed, m/s.
    pub local_max_speed: f64,
    /// Local check: largest rotation, degrees.
    pub local_max_rotation_deg: f64,
    /// Local check: largest displacement of a stone that came to rest, metres (cairn's addition
    /// to METHOD.md, which judges by speed and rotation only; `inf` turns it off).
    pub local_max_displacement: f64,
    /// Global check: largest final speed, m/s.
    pub global_max_speed: f64,
    /// Global check: largest displacement, metres.
    pub global_max_displacement: f64,
}

/// `[output]`.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct OutputFile {
    /// Output folder relative to the config file; empty: a folder named after the config.
    pub dir: String,
    /// Write `run.mcap`.
    pub mcap: bool,
}

impl Default for ConfigFile {
    fn default() -> Self {
        ConfigFile {
            seed: 1,
            stock: StockFile::default(),
            structure: StructureFile::default(),
            planner: PlannerFile::default(),
            physics: PhysicsFile::default(),
            output: OutputFile::default(),
        }
    }
}

impl Default for StockFile {
    fn default() -> Self {
        StockFile {
            path: "stones".into(),
            scale: 1.0,
            draw: "without_replacement".into(),
            strict: false,
        }
    }
}

impl Default for StructureFile {
    fn default() -> Self {
        StructureFile {
            kind: "wall".into(),
            length: None,
            width: None,
            height: None,
            layer_height: None,
            profile: None,
            base_angle_deg: None,
            span: None,
            base_thickness: None,
            crown_height: None,
            depth: None,
            region: None,
            ground: None,
            guide: None,
            mesh_scale: None,
            inner_radius: None,
            transition_elevation_deg: None,
            thickness: None,
            segment_width: None,
            segment_height: None,
            extension: None,
            max_rings: None,
        }
    }
}

impl Default for PlannerFile {
    fn default() -> Self {
        PlannerFile {
            voxel_size: 0.01,
            yaw_steps: 12,
            weight_ground: 1.0,
            weight_boundary: 1.0,
            weight_guide: 0.5,
            delta: 0.01,
            alpha: 0.005,
            max_consecutive_failures: 30,
            layer_patience: 8,
            max_stones: 0,
        }
    }
}

impl Default for PhysicsFile {
    fn default() -> Self {
        PhysicsFile {
            local_check: true,
            global_check: false,
            gravity: 1.62,
            friction: 0.6,
            density: 2700.0,
            time_step: 0.01,
            duration: 5.0,
            collider: "convex_hull".into(),
            friction_model: "manifold".into(),
            local_max_speed: 1.0,
            local_max_rotation_deg: 36.0,
            local_max_displacement: 0.03,
            global_max_speed: 0.05,
            global_max_displacement: 0.02,
        }
    }
}

impl Default for OutputFile {
    fn default() -> Self {
        OutputFile { dir: String::new(), mcap: true }
    }
}

/// A config file read from disk, with its text kept for error lines and MCAP attachments.
#[derive(Clone, Debug)]
pub struct LoadedConfig {
    /// The file as given.
    pub path: PathBuf,
    /// The folder relative paths in the file are resolved against.
    pub base_dir: PathBuf,
    /// The file's text.
    pub text: String,
    /// The parsed file.
    pub file: ConfigFile,
}

impl LoadedConfig {
    /// Reads and parses a config file; serde's message carries the key and line.
    pub fn read(path: &Path) -> anyhow::Result<LoadedConfig> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("reading config {}", path.display()))?;
        let file: ConfigFile = toml::from_str(&text).map_err(|err| {
            let line = err.span().map(|span| line_of(&text, span.start));
            let message = err.message().replace('\n', " ");
            match line {
                Some(line) => anyhow::anyhow!("{}:{line}: {message}", path.display()),
                None => anyhow::anyhow!("{}: {message}", path.display()),
            }
        })?;
        let base_dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
        let base_dir = if base_dir.as_os_str().is_empty() { PathBuf::from(".") } else { base_dir };
        Ok(LoadedConfig { path: path.to_path_buf(), base_dir, text, file })
    }

    /// An error about `table.key`, naming the file and the key's line when it is in the file.
    pub fn key_error(&self, table: &str, key: &str, message: &str) -> anyhow::Error {
        let dotted = if table.is_empty() { key.to_string() } else { format!("{table}.{key}") };
        match find_key_line(&self.text, table, key) {
            Some(line) => {
                anyhow::anyhow!("{}:{line}: `{dotted}`: {message}", self.path.display())
            }
            None => anyhow::anyhow!("{}: `{dotted}`: {message}", self.path.display()),
        }
    }

    /// Checks that `value` is finite and positive, else a key error.
    pub fn require_positive(&self, table: &str, key: &str, value: f64) -> anyhow::Result<()> {
        if value.is_finite() && value > 0.0 {
            return Ok(());
        }
        Err(self.key_error(table, key, &format!("must be a positive number, got {value}")))
    }

    /// Checks that `value` is finite and not negative, else a key error.
    pub fn require_non_negative(&self, table: &str, key: &str, value: f64) -> anyhow::Result<()> {
        if value.is_finite() && value >= 0.0 {
            return Ok(());
        }
        Err(self.key_error(table, key, &format!("must not be negative, got {value}")))
    }

    /// Resolves a path of the file against the config's folder.
    pub fn resolve(&self, relative: &str) -> PathBuf {
        let path = Path::new(relative);
        if path.is_absolute() { path.to_path_buf() } else { self.base_dir.join(path) }
    }
}

/// The 1-based line of byte offset `offset` in `text`.
fn line_of(text: &str, offset: usize) -> usize {
    text[..offset.min(text.len())].matches('\n').count() + 1
}

/// The line where `key` is set inside `[table]` (or at the top level for an empty table name).
fn find_key_line(text: &str, table: &str, key: &str) -> Option<usize> {
    let mut current = String::new();
    for (idx, raw) in text.lines().enumerate() {
        let line = raw.trim();
        if let Some(header) = line.strip_prefix('[') {
            current = header.trim_end_matches(']').trim().to_string();
            continue;
        }
        let Some((name, _)) = line.split_once('=') else {
            continue;
        };
        if current == table && name.trim().trim_matches('"') == key {
            return Some(idx + 1);
        }
    }
    None
}

/// Refuses `[structure]` keys that the kind does not take.
pub fn check_structure_keys(config: &LoadedConfig, allowed: &[&str]) -> anyhow::Result<()> {
    let s = &config.file.structure;
    let given = [
        ("length", s.length.is_some()),
        ("width", s.width.is_some()),
        ("height", s.height.is_some()),
        ("layer_height", s.layer_height.is_some()),
        ("profile", s.profile.is_some()),
        ("base_angle_deg", s.base_angle_deg.is_some()),
        ("span", s.span.is_some()),
        ("base_thickness", s.base_thickness.is_some()),
        ("crown_height", s.crown_height.is_some()),
        ("depth", s.depth.is_some()),
        ("region", s.region.is_some()),
        ("ground", s.ground.is_some()),
        ("guide", s.guide.is_some()),
        ("mesh_scale", s.mesh_scale.is_some()),
        ("inner_radius", s.inner_radius.is_some()),
        ("transition_elevation_deg", s.transition_elevation_deg.is_some()),
        ("thickness", s.thickness.is_some()),
        ("segment_width", s.segment_width.is_some()),
        ("segment_height", s.segment_height.is_some()),
        ("extension", s.extension.is_some()),
        ("max_rings", s.max_rings.is_some()),
    ];
    for (key, present) in given {
        if present && !allowed.contains(&key) {
            return Err(config.key_error(
                "structure",
                key,
                &format!("not a parameter of kind \"{}\"", s.kind),
            ));
        }
    }
    Ok(())
}

/// Parses `[stock].draw`.
pub fn parse_draw(config: &LoadedConfig) -> anyhow::Result<cairn_planner::DrawMode> {
    match config.file.stock.draw.as_str() {
        "without_replacement" => Ok(cairn_planner::DrawMode::WithoutReplacement),
        "with_replacement" => Ok(cairn_planner::DrawMode::WithReplacement),
        other => bail!(config.key_error(
            "stock",
            "draw",
            &format!("expected \"without_replacement\" or \"with_replacement\", got \"{other}\"")
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<ConfigFile, toml::de::Error> {
        toml::from_str(text)
    }

    #[test]
    fn defaults_match_method_md() {
        let file = parse("").expect("empty config parses");
        assert_eq!(file.planner.voxel_size, 0.01);
        assert_eq!(file.planner.yaw_steps * 2, 24);
        assert_eq!(
            (file.planner.weight_ground, file.planner.weight_boundary, file.planner.weight_guide),
            (1.0, 1.0, 0.5)
        );
        assert_eq!((file.planner.delta, file.planner.alpha), (0.01, 0.005));
        assert_eq!((file.physics.gravity, file.physics.friction), (1.62, 0.6));
        assert_eq!((file.physics.time_step, file.physics.duration), (0.01, 5.0));
        assert_eq!(
            (file.physics.local_max_speed, file.physics.local_max_rotation_deg),
            (1.0, 36.0)
        );
        assert_eq!(
            (file.physics.global_max_speed, file.physics.global_max_displacement),
            (0.05, 0.02)
        );
    }

    #[test]
    fn unknown_key_is_refused_with_its_line() {
        let text = "seed = 3\n[planner]\nvoxel_size = 0.02\nvoxle = 1\n";
        let err = parse(text).expect_err("typo must fail");
        assert!(err.message().contains("voxle"), "{}", err.message());
        let span = err.span().expect("span");
        assert_eq!(line_of(text, span.start), 4);
    }

    #[test]
    fn wrong_type_is_refused() {
        let err = parse("[planner]\nvoxel_size = \"big\"\n").expect_err("string for float");
        assert!(err.message().contains("invalid type"), "{}", err.message());
    }

    #[test]
    fn key_lines_are_found_per_table() {
        let text = "seed = 1\n[structure]\nlength = -1\n[planner]\nlength = 2\n";
        assert_eq!(find_key_line(text, "structure", "length"), Some(3));
        assert_eq!(find_key_line(text, "planner", "length"), Some(5));
        assert_eq!(find_key_line(text, "", "seed"), Some(1));
        assert_eq!(find_key_line(text, "stock", "path"), None);
    }
}
