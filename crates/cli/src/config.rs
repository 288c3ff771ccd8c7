//! The TOML config file (`wall.toml` and friends): its serde image, and where its keys are.
//!
//! Two layers, as in ripgrep's low-level and high-level arguments: [`ConfigFile`] is exactly what
//! the file says (every key an `Option`, `None` when absent; a key of another structure kind, an
//! unknown key or a value of the wrong type is refused by serde with its line), and
//! [`validate`] is the one place that owns every default and every bound and turns the file and
//! the command-line flags into the libraries' typed configs.

pub mod validate;

use std::ops::Range;
use std::path::{Path, PathBuf};

use anyhow::Context;
use serde::de::IgnoredAny;
use serde::{Deserialize, Serialize};

/// The whole config file, generic over the `[structure]` table so that the TOML reader can parse
/// the table of the file's kind directly (keeping serde's line numbers; see [`LoadedConfig::read`]).
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ConfigImage<S> {
    /// Seed of the stone draws.
    #[serde(default)]
    pub seed: Option<u64>,
    /// `[stock]`: where the stones come from.
    #[serde(default)]
    pub stock: StockFile,
    /// `[structure]`: what is built.
    #[serde(default)]
    pub structure: S,
    /// `[planner]`: the placement constants of docs/method.md.
    #[serde(default)]
    pub planner: PlannerFile,
    /// `[physics]`: the physical checks.
    #[serde(default)]
    pub physics: PhysicsFile,
    /// `[output]`: what is written.
    #[serde(default)]
    pub output: OutputFile,
}

/// The config file with its structure of any kind.
pub type ConfigFile = ConfigImage<StructureFile>;

impl<S> ConfigImage<S> {
    /// The same file with its structure table mapped by `f`.
    fn map_structure<T>(self, f: impl FnOnce(S) -> T) -> ConfigImage<T> {
        ConfigImage {
            seed: self.seed,
            stock: self.stock,
            structure: f(self.structure),
            planner: self.planner,
            physics: self.physics,
            output: self.output,
        }
    }
}

/// `[stock]`.
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct StockFile {
    /// A folder of PLY/OBJ files or a glob, relative to the config file.
    pub path: Option<String>,
    /// Factor from file units to metres.
    pub scale: Option<f64>,
    /// With or without replacement.
    pub draw: Option<Draw>,
    /// Any bad stone is an error instead of a warning.
    pub strict: Option<bool>,
}

/// `[stock].draw`.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum Draw {
    /// A placed stone leaves the stock.
    WithoutReplacement,
    /// Every stone can be drawn again.
    WithReplacement,
}

/// `[structure]`: one table per kind, each refusing the keys of the others.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum StructureFile {
    /// `kind = "wall"` (the default kind).
    Wall(WallFile),
    /// `kind = "arch"`.
    Arch(ArchFile),
    /// `kind = "custom"`.
    Custom(CustomFile),
    /// `kind = "dome"`.
    Dome(DomeFile),
}

impl Default for StructureFile {
    fn default() -> Self {
        StructureFile::Wall(WallFile::default())
    }
}

/// `[structure]` of a wall.
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct WallFile {
    /// The `kind` tag, already read.
    #[serde(default, rename = "kind", skip_serializing)]
    pub tag: Option<IgnoredAny>,
    /// Length along x, metres.
    pub length: Option<f64>,
    /// Width along y, metres.
    pub width: Option<f64>,
    /// Height, metres.
    pub height: Option<f64>,
    /// Layer height, metres; 0 plans the whole height at once.
    pub layer_height: Option<f64>,
    /// Built inside a formwork on the four vertical faces: fixed walls in the physics checks.
    pub formwork: Option<bool>,
}

/// `[structure]` of an arch.
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ArchFile {
    /// The `kind` tag, already read.
    #[serde(default, rename = "kind", skip_serializing)]
    pub tag: Option<IgnoredAny>,
    /// Inner profile.
    pub profile: Option<Profile>,
    /// Triangular profile's base angle, degrees.
    pub base_angle_deg: Option<f64>,
    /// Inner span, metres.
    pub span: Option<f64>,
    /// Thickness at each base, metres.
    pub base_thickness: Option<f64>,
    /// Height of the exterior top above the inner apex, metres.
    pub crown_height: Option<f64>,
    /// Depth along y, metres.
    pub depth: Option<f64>,
    /// Layer height, metres; 0 plans the whole arch at once.
    pub layer_height: Option<f64>,
    /// Built on formwork (front, back and outer faces, and a centering under the opening): fixed
    /// in the physics checks.
    pub formwork: Option<bool>,
    /// Stones may rest on the centering: the opening is support in the design tensors (G) instead
    /// of boundary (B); needs `formwork`.
    pub rest_on_centering: Option<bool>,
}

/// `[structure].profile` of an arch.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum Profile {
    /// A semicircle.
    Round,
    /// A triangle with `base_angle_deg`.
    Triangle,
}

/// `[structure]` of a custom structure.
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CustomFile {
    /// The `kind` tag, already read.
    #[serde(default, rename = "kind", skip_serializing)]
    pub tag: Option<IgnoredAny>,
    /// Closed mesh of the region stones may occupy (relative to the config).
    pub region: Option<String>,
    /// Closed mesh of the solid ground.
    pub ground: Option<String>,
    /// Closed mesh whose surface is the guiding surface.
    pub guide: Option<String>,
    /// Unit scale of the meshes (file units to metres).
    pub mesh_scale: Option<f64>,
    /// Layer height, metres; 0 plans the region at once.
    pub layer_height: Option<f64>,
}

/// `[structure]` of a dome.
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DomeFile {
    /// The `kind` tag, already read.
    #[serde(default, rename = "kind", skip_serializing)]
    pub tag: Option<IgnoredAny>,
    /// Radius of the inner sphere, metres.
    pub inner_radius: Option<f64>,
    /// Elevation where the inner sphere turns into the tangent cone, degrees.
    pub transition_elevation_deg: Option<f64>,
    /// Shell thickness, metres.
    pub thickness: Option<f64>,
    /// Segment width along the mid-surface, metres.
    pub segment_width: Option<f64>,
    /// Ring height along the meridian, metres.
    pub segment_height: Option<f64>,
    /// Extension of each segment's stacking region, metres.
    pub extension: Option<f64>,
    /// Plan at most this many rings (0: up to the apex).
    pub max_rings: Option<usize>,
    /// 1: the planned quarter alone; 4: the whole dome, the quarter and its three mirror images.
    pub quarters: Option<usize>,
}

/// `[planner]`.
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PlannerFile {
    /// Voxel size τ, metres.
    pub voxel_size: Option<f64>,
    /// Yaw steps; the pose count is twice this (each with and without a flip).
    pub yaw_steps: Option<usize>,
    /// w1.
    pub weight_ground: Option<f64>,
    /// w2.
    pub weight_boundary: Option<f64>,
    /// w3.
    pub weight_guide: Option<f64>,
    /// The bonding term: a placement balanced on one stone ranks at its objective times
    /// `1 + weight_bond`.
    pub weight_bond: Option<f64>,
    /// δ of ST, metres.
    pub delta: Option<f64>,
    /// α of ST, metres.
    pub alpha: Option<f64>,
    /// Stop after this many consecutive failed draws.
    pub max_consecutive_failures: Option<usize>,
    /// Raise a layer after this many consecutive failed draws.
    pub layer_patience: Option<usize>,
    /// Stop after placing this many stones (0: no budget).
    pub max_stones: Option<usize>,
    /// Stop after this many draws (0: no budget; arches: 2000 by default).
    pub max_draws: Option<usize>,
    /// How far a settled stone may reach into a neighbour or the ground, or out of the boundary,
    /// metres.
    pub tolerance: Option<f64>,
    /// Two stones (or a stone and an arch's base) closer than this on the real meshes are in
    /// contact, metres.
    pub contact_tolerance: Option<f64>,
    /// How many placements of one drawn stone the local physical check may judge.
    pub placement_attempts: Option<usize>,
    /// How a placement's stability is judged: `"local"` (the paper's method) or `"assembly"`.
    pub stability: Option<StabilityName>,
    /// The assembly test's contact gap on the real meshes, metres.
    pub assembly_gap: Option<f64>,
    /// The assembly test's safety margin: gravity tilted this far, degrees.
    pub assembly_tilt_deg: Option<f64>,
    /// With `stability = "assembly"`: a placement must pass rigid-block equilibrium before its
    /// rapier checks (`true`); `false`: the rapier checks decide alone.
    pub assembly_equilibrium: Option<bool>,
    /// Stones are planned at least this far inside the boundary, metres.
    pub boundary_margin: Option<f64>,
}

/// `[planner].stability`.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum StabilityName {
    /// ST and the local physical check on fixed supports, as in the paper.
    Local,
    /// The local checks, then the whole assembly free (rigid-block equilibrium).
    Assembly,
}

/// `[physics]`.
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PhysicsFile {
    /// Run the local check after every placement.
    pub local_check: Option<bool>,
    /// Run the global check of the finished structure.
    pub global_check: Option<bool>,
    /// The design loop's global checks judge each structure in both orders of the stones.
    pub global_both_orders: Option<bool>,
    /// Gravity, m/s², pointing to −z.
    pub gravity: Option<f64>,
    /// Coulomb friction coefficient.
    pub friction: Option<f64>,
    /// Stone density, kg/m³.
    pub density: Option<f64>,
    /// Time step, seconds.
    pub time_step: Option<f64>,
    /// Simulated time, seconds.
    pub duration: Option<f64>,
    /// How stone meshes become colliders.
    pub collider: Option<Collider>,
    /// How the solver enforces friction.
    pub friction_model: Option<FrictionModelName>,
    /// Local check: largest final speed, m/s.
    pub local_max_speed: Option<f64>,
    /// Local check: largest rotation, degrees.
    pub local_max_rotation_deg: Option<f64>,
    /// Local check: largest displacement of a stone that came to rest, metres (`inf`: off).
    /// JSON has no infinity, so layout.json writes `inf` as the string `"inf"`.
    #[serde(default, with = "number_or_inf")]
    pub local_max_displacement: Option<f64>,
    /// Global check: largest final speed, m/s.
    pub global_max_speed: Option<f64>,
    /// Global check: largest displacement, metres.
    pub global_max_displacement: Option<f64>,
}

/// `[physics].collider`.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum Collider {
    /// The convex hull of the mesh.
    ConvexHull,
    /// A convex decomposition (V-HACD).
    ConvexDecomposition,
}

/// `[physics].friction_model`.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum FrictionModelName {
    /// Coulomb's law per contact manifold (rapier's `Simplified`).
    Manifold,
    /// Rapier's per-contact `Coulomb` model (grips about 13% too little in rapier 0.36).
    PerContact,
}

/// `[output]`.
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct OutputFile {
    /// Output folder relative to the config file; empty: a folder named after the config.
    pub dir: Option<String>,
    /// Write `run.mcap`.
    pub mcap: Option<bool>,
}

/// The structure kinds, read first to pick the `[structure]` table's type.
#[derive(Clone, Copy, Debug, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
enum Kind {
    #[default]
    Wall,
    Arch,
    Custom,
    Dome,
}

/// What the first pass reads: only `[structure].kind`.
#[derive(Deserialize)]
struct KindProbe {
    #[serde(default)]
    structure: Option<KindOnly>,
}

#[derive(Deserialize)]
struct KindOnly {
    #[serde(default)]
    kind: Kind,
}

impl ConfigFile {
    /// Parses a config file's text.
    ///
    /// serde's internally tagged enums buffer the table and lose toml's spans, so the file is read
    /// in two passes: the first reads only `[structure].kind` (default `"wall"`), the second
    /// parses the whole file with that kind's table type, whose `deny_unknown_fields` refuses the
    /// keys of other kinds with their line.
    ///
    /// # Errors
    /// toml's error, with the span of the offending key or value.
    pub fn from_toml(text: &str) -> Result<ConfigFile, toml::de::Error> {
        let probe: KindProbe = toml::from_str(text)?;
        let kind = probe.structure.map(|s| s.kind).unwrap_or_default();
        // The tag was read by the first pass; the image holds the kind as the enum's variant.
        Ok(match kind {
            Kind::Wall => toml::from_str::<ConfigImage<WallFile>>(text)?
                .map_structure(|s| StructureFile::Wall(WallFile { tag: None, ..s })),
            Kind::Arch => toml::from_str::<ConfigImage<ArchFile>>(text)?
                .map_structure(|s| StructureFile::Arch(ArchFile { tag: None, ..s })),
            Kind::Custom => toml::from_str::<ConfigImage<CustomFile>>(text)?
                .map_structure(|s| StructureFile::Custom(CustomFile { tag: None, ..s })),
            Kind::Dome => toml::from_str::<ConfigImage<DomeFile>>(text)?
                .map_structure(|s| StructureFile::Dome(DomeFile { tag: None, ..s })),
        })
    }
}

/// A config file read from disk, with its text kept for error lines and MCAP attachments.
#[derive(Clone, Debug)]
pub struct LoadedConfig {
    /// The file as given (or the layout that embeds it).
    pub path: PathBuf,
    /// The folder relative paths in the file are resolved against.
    pub base_dir: PathBuf,
    /// The file's text; empty for a config embedded in a layout (errors then have no line).
    pub text: String,
    /// The parsed file.
    pub file: ConfigFile,
}

impl LoadedConfig {
    /// Reads and parses a config file; errors name the file, the line and the key.
    pub fn read(path: &Path) -> anyhow::Result<LoadedConfig> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("reading config {}", path.display()))?;
        let file = ConfigFile::from_toml(&text).map_err(|err| {
            let message = err.message().trim().replace('\n', " ");
            let Some(span) = err.span() else {
                return anyhow::anyhow!("{}: {message}", path.display());
            };
            let line = line_of(&text, span.start);
            match key_at(&text, span.start) {
                Some(key) if !message.contains(&format!("`{key}`")) => {
                    anyhow::anyhow!("{}:{line}: `{key}`: {message}", path.display())
                }
                _ => anyhow::anyhow!("{}:{line}: {message}", path.display()),
            }
        })?;
        let base_dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
        let base_dir = if base_dir.as_os_str().is_empty() { PathBuf::from(".") } else { base_dir };
        Ok(LoadedConfig { path: path.to_path_buf(), base_dir, text, file })
    }

    /// An error about `table.key` (`key` alone for an empty table name), naming the file and the
    /// key's line when it is in the file.
    pub fn key_error(&self, table: &str, key: &str, message: &str) -> anyhow::Error {
        let dotted = if table.is_empty() { key.to_string() } else { format!("{table}.{key}") };
        match key_line(&self.text, table, key) {
            Some(line) => {
                anyhow::anyhow!("{}:{line}: `{dotted}`: {message}", self.path.display())
            }
            None => anyhow::anyhow!("{}: `{dotted}`: {message}", self.path.display()),
        }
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

/// Every leaf key of the document with the span of the key and of its value, as dotted names
/// (`structure.length`); empty when the text does not parse.
fn key_spans(text: &str) -> Vec<(String, Range<usize>, Range<usize>)> {
    fn walk(
        prefix: &str,
        table: &toml::de::DeTable<'_>,
        out: &mut Vec<(String, Range<usize>, Range<usize>)>,
    ) {
        for (key, value) in table {
            let name = if prefix.is_empty() {
                key.get_ref().to_string()
            } else {
                format!("{prefix}.{}", key.get_ref())
            };
            match value.get_ref() {
                toml::de::DeValue::Table(inner) => walk(&name, inner, out),
                _ => out.push((name, key.span(), value.span())),
            }
        }
    }
    let mut out = Vec::new();
    if let Ok(document) = toml::de::DeTable::parse(text) {
        walk("", document.get_ref(), &mut out);
    }
    out
}

/// The line where `table.key` is set (any TOML syntax: a `[table]` section, a dotted key, an
/// inline table).
fn key_line(text: &str, table: &str, key: &str) -> Option<usize> {
    let dotted = if table.is_empty() { key.to_string() } else { format!("{table}.{key}") };
    key_spans(text)
        .into_iter()
        .find(|(name, _, _)| *name == dotted)
        .map(|(_, span, _)| line_of(text, span.start))
}

/// The dotted key whose key or value contains byte `offset`.
fn key_at(text: &str, offset: usize) -> Option<String> {
    key_spans(text)
        .into_iter()
        .find(|(_, key, value)| key.contains(&offset) || value.contains(&offset))
        .map(|(name, _, _)| name)
}

/// A number that may be `+inf`, in TOML (which has `inf`) and in JSON (which has not: it is written
/// as the string `"inf"` there, so layout.json keeps what the run used).
mod number_or_inf {
    use std::fmt;

    use serde::de::{self, Visitor};
    use serde::{Deserializer, Serializer};

    pub fn serialize<S: Serializer>(value: &Option<f64>, serializer: S) -> Result<S::Ok, S::Error> {
        match value {
            Some(v) if *v == f64::INFINITY => serializer.serialize_str("inf"),
            Some(v) => serializer.serialize_f64(*v),
            None => serializer.serialize_none(),
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(
        deserializer: D,
    ) -> Result<Option<f64>, D::Error> {
        deserializer.deserialize_option(OptionVisitor)
    }

    struct OptionVisitor;

    impl<'de> Visitor<'de> for OptionVisitor {
        type Value = Option<f64>;

        fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
            f.write_str("a number or inf")
        }

        fn visit_none<E: de::Error>(self) -> Result<Self::Value, E> {
            Ok(None)
        }

        fn visit_unit<E: de::Error>(self) -> Result<Self::Value, E> {
            Ok(None)
        }

        fn visit_some<D: Deserializer<'de>>(self, d: D) -> Result<Self::Value, D::Error> {
            d.deserialize_any(NumberVisitor).map(Some)
        }
    }

    struct NumberVisitor;

    impl Visitor<'_> for NumberVisitor {
        type Value = f64;

        fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
            f.write_str("a number or inf")
        }

        fn visit_f64<E: de::Error>(self, v: f64) -> Result<f64, E> {
            Ok(v)
        }

        fn visit_i64<E: de::Error>(self, v: i64) -> Result<f64, E> {
            Ok(v as f64)
        }

        fn visit_u64<E: de::Error>(self, v: u64) -> Result<f64, E> {
            Ok(v as f64)
        }

        fn visit_str<E: de::Error>(self, v: &str) -> Result<f64, E> {
            match v {
                "inf" => Ok(f64::INFINITY),
                _ => Err(E::invalid_value(de::Unexpected::Str(v), &self)),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_empty_file_is_a_default_wall() {
        let file = ConfigFile::from_toml("").expect("empty config parses");
        assert_eq!(file, ConfigFile::default());
        assert!(matches!(file.structure, StructureFile::Wall(_)));
    }

    #[test]
    fn unknown_key_is_refused_with_its_line() {
        let text = "seed = 3\n[planner]\nvoxel_size = 0.02\nvoxle = 1\n";
        let err = ConfigFile::from_toml(text).expect_err("typo must fail");
        assert!(err.message().contains("voxle"), "{}", err.message());
        assert_eq!(line_of(text, err.span().expect("span").start), 4);
    }

    #[test]
    fn a_key_of_another_kind_is_refused_with_its_line() {
        let text = "[structure]\nkind = \"wall\"\nlength = 1.0\nspan = 0.8\n";
        let err = ConfigFile::from_toml(text).expect_err("span is an arch key");
        assert!(err.message().contains("unknown field `span`"), "{}", err.message());
        assert_eq!(line_of(text, err.span().expect("span").start), 4);
        let text = "[structure]\nkind = \"dome\"\nthickness = 0.3\nlayer_height = 0.1\n";
        let err = ConfigFile::from_toml(text).expect_err("domes have no layers");
        assert_eq!(line_of(text, err.span().expect("span").start), 4);
        // Only walls and arches are built in formwork.
        for kind in ["dome", "custom"] {
            let text = format!("[structure]\nkind = \"{kind}\"\nformwork = true\n");
            let err = ConfigFile::from_toml(&text).expect_err("no formwork");
            assert!(err.message().contains("unknown field `formwork`"), "{}", err.message());
            assert_eq!(line_of(&text, err.span().expect("span").start), 3);
        }
        for kind in ["wall", "arch"] {
            let text = format!("[structure]\nkind = \"{kind}\"\nformwork = true\n");
            ConfigFile::from_toml(&text).expect("a formwork");
        }
    }

    #[test]
    fn every_kind_parses_its_own_keys() {
        let arch = "[structure]\nkind = \"arch\"\nprofile = \"triangle\"\nbase_angle_deg = 50\n";
        let file = ConfigFile::from_toml(arch).expect("arch");
        let StructureFile::Arch(a) = file.structure else { panic!("not an arch") };
        assert_eq!((a.profile, a.base_angle_deg), (Some(Profile::Triangle), Some(50.0)));
        let dome = "[structure]\nkind = \"dome\"\nmax_rings = 2\n";
        let file = ConfigFile::from_toml(dome).expect("dome");
        assert!(matches!(file.structure, StructureFile::Dome(DomeFile { max_rings: Some(2), .. })));
    }

    #[test]
    fn wrong_type_and_unknown_kind_are_refused_with_their_line() {
        let text = "[planner]\nvoxel_size = \"big\"\n";
        let err = ConfigFile::from_toml(text).expect_err("string for float");
        assert!(err.message().contains("invalid type"), "{}", err.message());
        assert_eq!(
            key_at(text, err.span().expect("span").start).as_deref(),
            Some("planner.voxel_size")
        );
        let text = "[structure]\nkind = \"pyramid\"\n";
        let err = ConfigFile::from_toml(text).expect_err("no pyramids");
        assert_eq!(line_of(text, err.span().expect("span").start), 2);
    }

    #[test]
    fn the_image_round_trips_through_json() {
        let text = "seed = 4\n[structure]\nkind = \"arch\"\nspan = 1.0\n[physics]\ncollider = \"convex_decomposition\"\n";
        let file = ConfigFile::from_toml(text).expect("parses");
        let json = serde_json::to_value(&file).expect("json");
        assert_eq!(json["structure"]["kind"], "arch");
        let back: ConfigFile = serde_json::from_value(json).expect("back");
        assert_eq!(back, file);
    }

    #[test]
    fn key_lines_are_found_in_any_syntax() {
        let text = "seed = 1\n[structure]\nlength = -1\n[planner]\nlength = 2\n[physics]\n\
                    gravity = 1\n";
        assert_eq!(key_line(text, "structure", "length"), Some(3));
        assert_eq!(key_line(text, "planner", "length"), Some(5));
        assert_eq!(key_line(text, "", "seed"), Some(1));
        assert_eq!(key_line(text, "stock", "path"), None);
        let inline = "planner = { voxel_size = 0.5 }\nphysics.gravity = 2\n";
        assert_eq!(key_line(inline, "planner", "voxel_size"), Some(1));
        assert_eq!(key_line(inline, "physics", "gravity"), Some(2));
    }

    #[test]
    fn infinite_displacement_limit_survives_json() {
        let file: ConfigFile = toml::from_str("[physics]\nlocal_max_displacement = inf\n").unwrap();
        assert_eq!(file.physics.local_max_displacement, Some(f64::INFINITY));
        let json = serde_json::to_value(&file).unwrap();
        assert_eq!(json["physics"]["local_max_displacement"], "inf");
        let back: ConfigFile = serde_json::from_value(json).unwrap();
        assert_eq!(back, file);
        // Finite values stay numbers, a missing key stays missing, and other strings are refused.
        let file: ConfigFile = toml::from_str("[physics]\nlocal_max_displacement = 2\n").unwrap();
        assert_eq!(file.physics.local_max_displacement, Some(2.0));
        let file: ConfigFile = toml::from_str("").unwrap();
        assert_eq!(file.physics.local_max_displacement, None);
        let err = toml::from_str::<ConfigFile>("[physics]\nlocal_max_displacement = \"off\"\n");
        assert!(err.unwrap_err().message().contains("a number or inf"));
    }
}
