//! The run recorder: every `cairn plan` and `cairn settle` run writes `run.mcap`, a recording that
//! replays in Foxglove the construction stone by stone and the settlement.
//!
//! # Channels
//!
//! | topic                          | schema                              | content                                 |
//! |--------------------------------|-------------------------------------|-----------------------------------------|
//! | `/scene`                       | `foxglove.SceneUpdate` (protobuf)   | ground, boundary, guide, once at t = 0  |
//! | `/scene/stones/<level>/<slot>` | `foxglove.SceneUpdate` (protobuf)   | the placed stones, in blocks (below)    |
//! | `/scene/rejected`              | `foxglove.SceneUpdate` (protobuf)   | a rejected candidate, shown for 1 s     |
//! | `/tf`                          | `foxglove.FrameTransform` (protobuf)| settles only: `world` → `placement_<n>` |
//! | `/metrics`                     | `cairn.StepMetrics` (jsonschema)    | one message a planning step             |
//! | `/settle`                      | `cairn.SettleMetrics` (jsonschema)  | one message a recorded settle frame     |
//! | `/log`                         | `foxglove.Log` (protobuf)           | the run's messages                      |
//!
//! A placed stone's entity and frame are named after its placement (`placement_<n>`, n its
//! [`cairn_planner::PlacementId`], the order in layout.json), not its stock id: with replacement a
//! stock stone is placed many times, and each placement is its own entity. Metadata `stone_id`
//! names the stock stone. The JSON schemas give every property one type name (what Foxglove's and
//! Lichtblick's readers take); a value that can be missing is left out of the message.
//!
//! # Seeking
//!
//! A viewer that seeks (or opens the file at its end) delivers only the latest message of each
//! topic before the new time, then plays on; entities are replaced per topic. So every point of
//! the timeline must be shown by the latest message of each topic alone, and each scene topic's
//! every message is that topic's whole state: it starts with a deletion of all the topic's
//! entities. The ground, boundary and guide are the only message on `/scene`, so a seek anywhere
//! gets them. Rejected candidates have their own topic and a lifetime.
//!
//! The placed stones use a block scheme with base [`STONE_TOPIC_BASE`] = 16 over
//! [`STONE_TOPIC_LEVELS`] = 4 levels, one topic per level and slot, 15 slots a level
//! ([`STONE_TOPICS`] = 60 topics, listed in the layout): with `c` stones placed, write `c` in base
//! 16; each nonzero digit `d` at level `l` stands for `d` blocks of 16^l consecutive placements,
//! on the topics of slots `0..d` of level `l`. Placing stone `c + 1` changes the lowest nonzero
//! digit's level `l` only: the block of the last 16^l placements (the new stone and those of the
//! levels below) is sent whole on its topic, and each topic of a level below that holds stones gets
//! a message that empties it. The latest messages of the 60 topics thus hold every stone placed,
//! each once, and a stone's mesh is sent once per level it rises through: at most 3 times for
//! up to 4095 stones, twice for up to 255 (see the size figures below; no viewer reuses a mesh
//! across messages, so some repetition is the price of seeking). The scheme draws up to
//! [`MAX_RECORDED_PLACEMENTS`] placements.
//!
//! During a settle the stone topics hold the settling stones in 60 fixed groups (the k-th stone of
//! the first frame in group k mod 60), each frame-locked to its `placement_<n>` frame; a group is
//! re-sent whole when one of its stones changes colour. The motion is on `/tf`, which the layout
//! preloads (`enablePreloading`), so a seek finds every frame's pose. Plan-only runs write no `/tf`
//! (the stones are drawn in `world`), so the 3D panel draws no frame lines.
//!
//! A metadata record `cairn` holds the version, seed, config name and text, expected stone count
//! and the timeline; `foxglove-layout.json` (the layout of `assets/`) is always attached, and the
//! caller attaches more with [`RunRecorder::attach`] (the config file, `layout.json`).
//!
//! # Timeline
//!
//! Log times follow a synthetic clock that starts at 0 (1970-01-01T00:00:00Z in Foxglove), chosen
//! for watchable playback; wall-clock durations are in `/metrics` `times`:
//!
//! - `t = 0`: the scene (ground, boundary, guide);
//! - planning step `n` (zero-based) at `(n + 1) · 0.25 s` ([`STEP_PERIOD_S`]);
//! - log messages at the time of the latest recorded event;
//! - settle frames at `t_s + sim_time`, where `t_s` is 1 s ([`SETTLE_PAUSE_S`]) after the latest
//!   recorded event when the first frame arrives; frames are thinned to at most 30 Hz of simulated
//!   time ([`SETTLE_RATE_HZ`]) and the last frame given is always recorded.
//!
//! # Colours
//!
//! Placed stones go from blue (first) to red along a blue → violet → red ramp over the expected
//! number of stones ([`RunMeta::expected_stones`], or the number of registered meshes when that is
//! 0); stones beyond the expected count stay red. Rejected candidates flash orange for 1 s
//! ([`REJECTED_LIFETIME_S`]) with the reason in their metadata. The ground is grey, the boundary a
//! faint translucent blue-grey, the guiding surface translucent green. During a settle each stone is
//! coloured by its speed on the same ramp in seven bins with edges 0.002, 0.01, 0.03, 0.1, 0.3 and
//! 1 m/s (blue: under 2 mm/s, at rest; red: 1 m/s and more).
//!
//! # Size and robustness
//!
//! A stone's mesh is an indexed triangle list in its canonical frame, posed by the primitive pose
//! (coordinates rounded to 2⁻¹⁶ m ≈ 15 µm so that zstd compresses them to about half; poses are
//! exact), sent with its block as above. During a settle each group is re-sent when the speed bin
//! of one of its stones changes, at most every 0.2 s of simulated time a stone
//! ([`SETTLE_COLOUR_HOLD_S`]), and a group of more than 8 stones less often, in proportion to its
//! size ([`SETTLE_GROUP_STONES`]: the settle of a whole dome of 6596 stones collapsing for 5 s
//! records 101 MB, 2.5 GB before); the motion itself is one `FrameTransform` per stone and frame,
//! skipped for stones that did not move. Chunks are zstd-compressed and closed and flushed after
//! every step and every settle frame, so a run that stops or crashes leaves a file that streaming
//! readers (`mcap`'s `MessageStream`, Foxglove) read up to the last completed step; a run that ends
//! with [`RunRecorder::finish`] gets the summary section and indexes. A synthetic run of 150 stones
//! of 1000 triangles each takes about 1.8 MB (1.2 MB when each mesh was sent once, before the block
//! scheme); a 5 s collapse of all of them adds about 6.2 MB; 2400 such stones (a whole dome) take
//! about 38 MB after planning, whether 150 shapes repeat or all 2400 differ, and 40 MB (48 MB with
//! 2400 shapes) with the settle's first frame (tests `a_150_stone_run…`, `a_2400_stone_dome…`). The limestone wall (`cargo run -- plan assets/wall.toml`, 245 draws,
//! 119 placed) records 2.5 MB.

mod metrics;
mod scene;
pub(crate) mod style;
mod surface;
#[cfg(test)]
mod tests;

use std::borrow::Cow;
use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

use anyhow::{Context, anyhow};
use cairn_planner::{LogLevel, PlacementId, PlanObserver, StepEvent, Stone, StoneId, TriMesh};
use foxglove::Encode;
use foxglove::messages::{
    Color, Duration, FrameTransform, KeyValuePair, Log, Point3, Pose, Quaternion, SceneEntity,
    SceneEntityDeletion, SceneUpdate, Timestamp, TriangleListPrimitive, Vector3, log,
    scene_entity_deletion,
};
use mcap::records::{MessageHeader, Metadata};
use nalgebra::Isometry3;

pub use scene::{ground_scene, scene_of};
pub use surface::voxel_surface_mesh;

/// Synthetic time between two planning steps, seconds.
pub const STEP_PERIOD_S: f64 = 0.25;
/// Synthetic pause between the last recorded event and the first settle frame, seconds.
pub const SETTLE_PAUSE_S: f64 = 1.0;
/// Highest rate of recorded settle frames, per second of simulated time.
pub const SETTLE_RATE_HZ: f64 = 30.0;
/// How long a rejected candidate stays visible, seconds.
pub const REJECTED_LIFETIME_S: f64 = 1.0;
/// Shortest time a settling stone keeps a speed colour before it changes, seconds simulated.
pub const SETTLE_COLOUR_HOLD_S: f64 = 0.2;
/// A settle group of more stones than this is re-sent at most every [`SETTLE_COLOUR_HOLD_S`] ×
/// (its stones / this) of simulated time: however many stones a structure has, its recolouring
/// re-sends about as many meshes per simulated second as a structure of
/// `STONE_TOPICS × SETTLE_GROUP_STONES` stones would.
pub const SETTLE_GROUP_STONES: usize = 8;
/// The topic of the assembly test's margins ([`RunRecorder::write_margins`]).
pub const MARGINS_TOPIC: &str = "/scene/margins";
/// The topic of the stones' falls when let go ([`RunRecorder::write_falls`]).
pub const FALLS_TOPIC: &str = "/scene/falls";
/// The fixed frame of the recording: metres, z up.
pub const WORLD_FRAME: &str = "world";

/// A stone whose pose changed by less than this (metres, or radians) since its last recorded
/// transform gets no new one.
const POSE_EPSILON: f64 = 1e-5;
/// Bytes of the Foxglove layout shipped in `assets/`, attached to every recording.
const FOXGLOVE_LAYOUT: &str = include_str!("../../../assets/foxglove-layout.json");
const NS_PER_S: u64 = 1_000_000_000;

/// What a recording says about the run that made it.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct RunMeta {
    /// The cairn version.
    pub version: String,
    /// The seed of the run.
    pub seed: u64,
    /// The config file's name (or path), as shown in the metadata.
    pub config_name: String,
    /// The config file's text.
    pub config_text: String,
    /// How many stones the run is expected to place (the stock size or a configured count); the
    /// placement colours ramp from blue to red over this many. 0: the number of registered meshes.
    pub expected_stones: usize,
}

/// One placed stone's margin in the assembly test, for [`RunRecorder::write_margins`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MarginStone {
    /// The placement.
    pub placement: PlacementId,
    /// Its stock stone (whose mesh is registered).
    pub stone: StoneId,
    /// Its pose in the blueprint.
    pub pose: Isometry3<f64>,
    /// How far its centre of mass lies inside its upward contacts' polygon, metres; `None` with
    /// no upward contact.
    pub support_margin: Option<f64>,
    /// The help it needs to stand, as a fraction of its weight.
    pub residual: f64,
}

/// How far one placed stone would fall when let go, for [`RunRecorder::write_falls`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FallStone {
    /// The placement.
    pub placement: PlacementId,
    /// Its stock stone (whose mesh is registered).
    pub stone: StoneId,
    /// Its pose in the blueprint.
    pub pose: Isometry3<f64>,
    /// How far it would fall straight down onto what is under it, metres.
    pub fall: f64,
}

/// One stone of a coloured view of the blueprint ([`RunRecorder::write_margins`],
/// [`RunRecorder::write_falls`]).
struct Coloured {
    placement: PlacementId,
    stone: StoneId,
    pose: Isometry3<f64>,
    /// Shown after the order and the stock id.
    metadata: Vec<KeyValuePair>,
    colour: Color,
}

/// The static part of the scene, in world coordinates (metres, z up).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SceneGeometry {
    /// The ground.
    pub ground: Vec<TriMesh>,
    /// The boundary of the design space.
    pub boundary: Vec<TriMesh>,
    /// The guiding surface.
    pub guide: Vec<TriMesh>,
}

/// Base of the block scheme of the stone topics (see the module documentation).
pub const STONE_TOPIC_BASE: usize = 16;
/// Levels of the block scheme: blocks of 1, 16, 256 and 4096 placements.
pub const STONE_TOPIC_LEVELS: usize = 4;
/// Number of stone topics: `STONE_TOPIC_BASE - 1` slots on each level.
pub const STONE_TOPICS: usize = STONE_TOPIC_LEVELS * (STONE_TOPIC_BASE - 1);
/// Most placements the planning part of a recording draws (a block of every level full).
pub const MAX_RECORDED_PLACEMENTS: usize = STONE_TOPIC_BASE.pow(STONE_TOPIC_LEVELS as u32) - 1;

/// The channels of a recording.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Topic {
    /// The static scene (ground, boundary, guide), one message at the start.
    Scene,
    /// Rejected candidates, one message each, with a lifetime.
    Rejected,
    /// Stone topic `k` (`0..STONE_TOPICS`): level `k / 15`, slot `k % 15` of the block scheme;
    /// during a settle, the settling stones of group `k`.
    Stones(usize),
    /// Every placed stone coloured by its margin in the assembly test, one message after
    /// planning ([`RunRecorder::write_margins`]).
    Margins,
    /// Every placed stone coloured by how far it would fall when let go, one message after
    /// planning ([`RunRecorder::write_falls`]).
    Falls,
    Tf,
    Metrics,
    Settle,
    Log,
}

impl Topic {
    /// Every topic, in channel order.
    fn all() -> impl Iterator<Item = Topic> {
        [Topic::Scene, Topic::Rejected]
            .into_iter()
            .chain((0..STONE_TOPICS).map(Topic::Stones))
            .chain([
                Topic::Margins,
                Topic::Falls,
                Topic::Tf,
                Topic::Metrics,
                Topic::Settle,
                Topic::Log,
            ])
    }

    /// The position of the topic in [`Topic::all`].
    fn index(self) -> usize {
        match self {
            Topic::Scene => 0,
            Topic::Rejected => 1,
            Topic::Stones(k) => 2 + k,
            Topic::Margins => 2 + STONE_TOPICS,
            Topic::Falls => 3 + STONE_TOPICS,
            Topic::Tf => 4 + STONE_TOPICS,
            Topic::Metrics => 5 + STONE_TOPICS,
            Topic::Settle => 6 + STONE_TOPICS,
            Topic::Log => 7 + STONE_TOPICS,
        }
    }

    fn name(self) -> String {
        match self {
            Topic::Scene => "/scene".into(),
            Topic::Rejected => "/scene/rejected".into(),
            Topic::Stones(k) => stone_topic_name(k),
            Topic::Margins => MARGINS_TOPIC.into(),
            Topic::Falls => FALLS_TOPIC.into(),
            Topic::Tf => "/tf".into(),
            Topic::Metrics => "/metrics".into(),
            Topic::Settle => "/settle".into(),
            Topic::Log => "/log".into(),
        }
    }

    /// Schema name, schema encoding, schema data and message encoding.
    fn schema(self) -> (String, String, Vec<u8>, String) {
        fn of<M: Encode>() -> (String, String, Vec<u8>, String) {
            let s = M::get_schema().expect("Foxglove message types have schemas");
            (s.name, s.encoding, s.data.into_owned(), M::get_message_encoding())
        }
        let json = |name: &str, schema: &str| {
            (
                name.to_owned(),
                "jsonschema".to_owned(),
                schema.as_bytes().to_vec(),
                "json".to_owned(),
            )
        };
        match self {
            Topic::Scene | Topic::Rejected | Topic::Stones(_) | Topic::Margins | Topic::Falls => {
                of::<SceneUpdate>()
            }
            Topic::Tf => of::<FrameTransform>(),
            Topic::Log => of::<Log>(),
            Topic::Metrics => json(metrics::STEP_SCHEMA_NAME, metrics::STEP_SCHEMA),
            Topic::Settle => json(metrics::SETTLE_SCHEMA_NAME, metrics::SETTLE_SCHEMA),
        }
    }
}

/// The name of stone topic `k`: `/scene/stones/<level>/<slot>`.
pub fn stone_topic_name(k: usize) -> String {
    let per_level = STONE_TOPIC_BASE - 1;
    format!("/scene/stones/{}/{}", k / per_level, k % per_level)
}

/// Every topic of a recording that carries `foxglove.SceneUpdate` messages: what the 3D panel of
/// the layout must show.
#[cfg(test)]
pub fn scene_topics() -> Vec<String> {
    Topic::all().filter(|t| t.schema().0 == "foxglove.SceneUpdate").map(Topic::name).collect()
}

/// Where the `count`-th placement (1-based) goes in the block scheme: the stone topic of the
/// block that ends with it and the range of placements (0-based, in arrival order) the block
/// holds. Every stone topic of a lower level is empty from then on. `None` beyond
/// [`MAX_RECORDED_PLACEMENTS`].
fn block_of(count: usize) -> Option<(usize, std::ops::Range<usize>)> {
    if count == 0 || count > MAX_RECORDED_PLACEMENTS {
        return None;
    }
    let (mut level, mut size, mut rest) = (0, 1, count);
    while rest % STONE_TOPIC_BASE == 0 {
        rest /= STONE_TOPIC_BASE;
        size *= STONE_TOPIC_BASE;
        level += 1;
    }
    let digit = rest % STONE_TOPIC_BASE;
    Some((level * (STONE_TOPIC_BASE - 1) + digit - 1, count - size..count))
}

/// A stone's mesh as sent: points and triangle indices of its canonical-frame mesh.
struct StoneMesh {
    name: String,
    points: Vec<Point3>,
    indices: Vec<u32>,
}

/// What the settle recording remembers of one stone.
struct SettleStone {
    /// The stock stone (for its mesh).
    stone: StoneId,
    /// The stone topic of its group.
    group: usize,
    /// The speed bin the stone is shown in.
    shown_bin: u8,
    /// The simulated time at which `shown_bin` was sent.
    shown_since_s: f64,
    /// The speed bin of the latest frame.
    latest_bin: u8,
    /// The pose of the stone's latest recorded transform.
    tf_pose: Isometry3<f64>,
    /// The frame number of the stone's latest recorded transform.
    tf_frame: u64,
}

/// A settle frame as given to [`RunRecorder::settle_frame`]: simulated time, whether the
/// formwork stands, the stones.
type Frame = (f64, bool, Vec<SettlePose>);

/// One stone of a settle frame: its placement, its stock stone (for the mesh), its pose (world
/// from canonical) and its speed, m/s.
pub type SettlePose = (PlacementId, StoneId, Isometry3<f64>, f64);

/// The state of the settle part of a recording.
struct SettleState {
    /// Log time of simulated time 0.
    start_ns: u64,
    /// Number of frames recorded so far.
    frames: u64,
    /// Simulated time and log time of the latest recorded frame.
    last: Option<(f64, u64)>,
    /// The simulated time from which the next frame is recorded: the next multiple of 1/30 s.
    next_due_s: f64,
    /// The latest frame given but not recorded (thinned out), recorded by `finish`.
    pending: Option<Frame>,
    stones: HashMap<PlacementId, SettleStone>,
    /// The placements of each stone topic's group, in order of arrival.
    groups: Vec<Vec<PlacementId>>,
    /// The simulated time at which each group was last sent.
    group_sent_s: Vec<f64>,
}

/// The shortest simulated time between two sends of a settle group of `n` stones.
fn group_hold_s(n: usize) -> f64 {
    SETTLE_COLOUR_HOLD_S * (n as f64 / SETTLE_GROUP_STONES as f64).max(1.0)
}

/// Writes `run.mcap` as the run goes. See the [module documentation](self) for what it records.
///
/// Only [`RunRecorder::create`] and [`RunRecorder::finish`] return errors: an error of any other
/// method (I/O, mostly) is kept and returned by `finish`, and once one happened nothing more is
/// recorded.
pub struct RunRecorder {
    writer: mcap::Writer<BufWriter<File>>,
    /// Channel id and latest sequence number of each topic, by [`Topic::index`].
    channel_ids: Vec<u16>,
    sequences: Vec<u32>,
    meshes: HashMap<StoneId, StoneMesh>,
    /// The planning entity of every drawn placement, in arrival order.
    placed: Vec<SceneEntity>,
    /// Whether each stone topic's latest message holds entities.
    stone_topic_full: Vec<bool>,
    expected_stones: usize,
    /// Log time of the latest recorded event, ns.
    now_ns: u64,
    settle: Option<SettleState>,
    /// The first error of a method that keeps its errors for `finish`.
    error: Option<anyhow::Error>,
}

impl RunRecorder {
    /// Creates the recording at `path` (replacing any file there) and writes the metadata record
    /// (with the config text) and the Foxglove layout attachment `foxglove-layout.json`.
    pub fn create(path: &Path, meta: &RunMeta) -> anyhow::Result<RunRecorder> {
        let file = File::create(path)
            .with_context(|| format!("cannot create the recording {}", path.display()))?;
        let options = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            // Compress on the calling thread: chunks are small and the output stays deterministic.
            .compression_threads(0)
            .library(format!("cairn {}", meta.version));
        let mut writer = options.create(BufWriter::new(file))?;
        let mut channel_ids = Vec::new();
        let mut schemas = HashMap::new();
        for topic in Topic::all() {
            let (name, encoding, data, message_encoding) = topic.schema();
            let schema = match schemas.get(&name) {
                Some(&id) => id,
                None => {
                    let id = writer.add_schema(&name, &encoding, &data)?;
                    schemas.insert(name, id);
                    id
                }
            };
            let channel =
                writer.add_channel(schema, &topic.name(), &message_encoding, &BTreeMap::new())?;
            channel_ids.push(channel);
        }
        let mut recorder = RunRecorder {
            writer,
            sequences: vec![0; channel_ids.len()],
            channel_ids,
            meshes: HashMap::new(),
            placed: Vec::new(),
            stone_topic_full: vec![false; STONE_TOPICS],
            expected_stones: meta.expected_stones,
            now_ns: 0,
            settle: None,
            error: None,
        };
        let metadata = BTreeMap::from([
            ("version".to_owned(), meta.version.clone()),
            ("seed".to_owned(), meta.seed.to_string()),
            ("config_name".to_owned(), meta.config_name.clone()),
            ("config".to_owned(), meta.config_text.clone()),
            ("expected_stones".to_owned(), meta.expected_stones.to_string()),
            (
                "timeline".to_owned(),
                "synthetic clock from 0: scene at 0 s, planning step n at (n+1)*0.25 s, settle \
                 frames (<= 30 Hz) at 1 s after the last event + simulated time"
                    .to_owned(),
            ),
        ]);
        recorder.writer.write_metadata(&Metadata { name: "cairn".to_owned(), metadata })?;
        recorder.try_attach(
            "foxglove-layout.json",
            "application/json",
            FOXGLOVE_LAYOUT.as_bytes(),
        )?;
        Ok(recorder)
    }

    /// Registers the canonical-frame mesh of each stone so that steps can draw it.
    pub fn add_stone_meshes(&mut self, stones: &[Stone]) {
        for stone in stones {
            self.add_stone_mesh(stone.id, &stone.name, stone.mesh.mesh());
        }
    }

    /// Registers the mesh of one stone in its canonical frame (metres), replacing any earlier one.
    pub fn add_stone_mesh(&mut self, id: StoneId, name: &str, mesh: &TriMesh) {
        let mesh = StoneMesh {
            name: name.to_owned(),
            points: mesh.vertices.iter().map(|p| point(p.coords.map(quantize).into())).collect(),
            indices: mesh.triangles.iter().flatten().copied().collect(),
        };
        self.meshes.insert(id, mesh);
    }

    /// Writes the static scene on `/scene` at time 0 (or the current time if later): one entity
    /// each for the ground, the boundary and the guide that are not empty. An error is kept for
    /// [`RunRecorder::finish`].
    pub fn write_scene(&mut self, scene: &SceneGeometry) {
        if self.error.is_none()
            && let Err(e) = self.try_write_scene(scene)
        {
            self.error = Some(e.context("recording the scene"));
        }
    }

    fn try_write_scene(&mut self, scene: &SceneGeometry) -> anyhow::Result<()> {
        let t = self.now_ns;
        let entities = [
            ("ground", &scene.ground, style::GROUND, false),
            ("boundary", &scene.boundary, style::BOUNDARY, false),
            ("guide", &scene.guide, style::GUIDE, true),
        ]
        .into_iter()
        .filter(|(_, meshes, _, _)| !meshes.is_empty())
        .map(|(id, meshes, colour, smooth)| SceneEntity {
            timestamp: Some(timestamp(t)),
            frame_id: WORLD_FRAME.to_owned(),
            id: id.to_owned(),
            metadata: vec![kv("kind", id)],
            triangles: meshes.iter().map(|m| world_triangles(m, colour, smooth)).collect(),
            ..Default::default()
        })
        .collect();
        self.write(Topic::Scene, t, &SceneUpdate { deletions: vec![], entities })?;
        self.flush()
    }

    /// Records one frame of a settle simulation: each placement's stock stone, pose (world from
    /// canonical) and speed (m/s) at `sim_time_s` seconds of simulated time, and whether the
    /// structure's formwork stands then (`/settle`'s `formwork`). Frames closer than 1/30 s to the
    /// previous recorded one are thinned out (a frame is recorded at the first call at or after each
    /// multiple of 1/30 s), except that the last one given is recorded by
    /// [`RunRecorder::finish`]. Stones without a registered mesh only get transforms. An error is
    /// kept for [`RunRecorder::finish`].
    pub fn settle_frame(&mut self, sim_time_s: f64, formwork: bool, stones: &[SettlePose]) {
        if self.error.is_none()
            && let Err(e) = self.try_settle_frame(sim_time_s, formwork, stones)
        {
            self.error = Some(e.context(format!("recording the settle frame at {sim_time_s} s")));
        }
    }

    fn try_settle_frame(
        &mut self,
        sim_time_s: f64,
        formwork: bool,
        stones: &[SettlePose],
    ) -> anyhow::Result<()> {
        let now = self.now_ns;
        let state = self.settle.get_or_insert_with(|| SettleState {
            start_ns: now + secs_to_ns(SETTLE_PAUSE_S),
            frames: 0,
            last: None,
            next_due_s: 0.0,
            pending: None,
            stones: HashMap::new(),
            groups: vec![Vec::new(); STONE_TOPICS],
            group_sent_s: vec![f64::NEG_INFINITY; STONE_TOPICS],
        });
        if state.last.is_some() && sim_time_s < state.next_due_s - 1e-9 {
            state.pending = Some((sim_time_s, formwork, stones.to_vec()));
            return Ok(());
        }
        state.pending = None;
        self.write_settle_frame(sim_time_s, formwork, stones)
    }

    /// Adds an attachment (a file's bytes, e.g. the config file or `layout.json`) at the current
    /// time. An error is kept for [`RunRecorder::finish`].
    pub fn attach(&mut self, name: &str, media_type: &str, data: &[u8]) {
        if self.error.is_none()
            && let Err(e) = self.try_attach(name, media_type, data)
        {
            self.error = Some(e.context(format!("attaching {name}")));
        }
    }

    fn try_attach(&mut self, name: &str, media_type: &str, data: &[u8]) -> anyhow::Result<()> {
        self.writer.attach(&mcap::Attachment {
            log_time: self.now_ns,
            create_time: self.now_ns,
            name: name.to_owned(),
            media_type: media_type.to_owned(),
            data: Cow::Borrowed(data),
        })?;
        self.flush()
    }

    /// Draws every placed stone on [`MARGINS_TOPIC`], coloured by its margin in the assembly test
    /// of the finished structure (see [`style::margin_colour`]), with the margin and the residual
    /// in its metadata, at the time of the latest recorded event. Errors are kept for
    /// [`RunRecorder::finish`].
    pub fn write_margins(&mut self, stones: &[MarginStone]) {
        let coloured = stones.iter().map(|stone| {
            let margin_mm =
                stone.support_margin.map_or("none".to_owned(), |m| format!("{:.2}", m * 1e3));
            Coloured {
                placement: stone.placement,
                stone: stone.stone,
                pose: stone.pose,
                metadata: vec![
                    kv("support_margin_mm", &margin_mm),
                    kv("residual", &format!("{:.6}", stone.residual)),
                ],
                colour: style::margin_colour(stone.support_margin, stone.residual),
            }
        });
        let result = self.try_write_coloured(Topic::Margins, "margin", coloured.collect());
        self.keep_error(result, "recording the margins");
    }

    /// Draws every placed stone on [`FALLS_TOPIC`], coloured by how far it would fall when let go
    /// at its blueprint pose onto what is under it (see [`style::fall_colour`], against
    /// `tolerance`), with the fall in its metadata, at the time of the latest recorded event.
    /// Errors are kept for [`RunRecorder::finish`].
    pub fn write_falls(&mut self, stones: &[FallStone], tolerance: f64) {
        let coloured = stones.iter().map(|stone| Coloured {
            placement: stone.placement,
            stone: stone.stone,
            pose: stone.pose,
            metadata: vec![kv("fall_mm", &format!("{:.3}", stone.fall * 1e3))],
            colour: style::fall_colour(stone.fall, tolerance),
        });
        let result = self.try_write_coloured(Topic::Falls, "fall", coloured.collect());
        self.keep_error(result, "recording the falls");
    }

    /// Keeps the first error for [`RunRecorder::finish`].
    fn keep_error(&mut self, result: anyhow::Result<()>, what: &'static str) {
        if self.error.is_none()
            && let Err(e) = result
        {
            self.error = Some(e.context(what));
        }
    }

    /// One message on `topic` that replaces whatever it showed with `stones`, each its mesh at its
    /// pose in its colour, with its order and stock id before its own metadata (entity ids
    /// `<prefix>_<order>`), at the time of the latest recorded event. Nothing when an earlier
    /// call failed.
    fn try_write_coloured(
        &mut self,
        topic: Topic,
        prefix: &str,
        stones: Vec<Coloured>,
    ) -> anyhow::Result<()> {
        if self.error.is_some() {
            return Ok(());
        }
        let t = self.now_ns;
        let mut entities = Vec::with_capacity(stones.len());
        for stone in stones {
            let Some(mesh) = self.meshes.get(&stone.stone) else { continue };
            let mut metadata = vec![
                kv("order", &stone.placement.0.to_string()),
                kv("stone_id", &stone.stone.0.to_string()),
            ];
            metadata.extend(stone.metadata);
            entities.push(SceneEntity {
                timestamp: Some(timestamp(t)),
                frame_id: WORLD_FRAME.to_owned(),
                id: format!("{prefix}_{}", stone.placement.0),
                metadata,
                triangles: vec![stone_triangles(mesh, &stone.pose, stone.colour)],
                ..Default::default()
            });
        }
        let deletions = vec![SceneEntityDeletion {
            timestamp: Some(timestamp(t)),
            r#type: scene_entity_deletion::Type::All as i32,
            id: String::new(),
        }];
        self.write(topic, t, &SceneUpdate { deletions, entities })?;
        self.flush()
    }

    /// Records the pending settle frame and colours, writes the summary section and closes the
    /// file. Returns the first error of any earlier call (observer callbacks, `write_scene`,
    /// `settle_frame`, `attach`), if any.
    pub fn finish(mut self) -> anyhow::Result<()> {
        if let Some(error) = self.error.take() {
            return Err(error.context("recording run.mcap failed"));
        }
        if let Some((sim_time_s, formwork, stones)) =
            self.settle.as_mut().and_then(|s| s.pending.take())
        {
            self.write_settle_frame(sim_time_s, formwork, &stones)?;
        }
        self.write_final_colours()?;
        self.writer.finish()?;
        self.writer.into_inner().flush()?;
        Ok(())
    }

    fn record_step(&mut self, event: &StepEvent) -> anyhow::Result<()> {
        let t = secs_to_ns((event.step + 1) as f64 * STEP_PERIOD_S).max(self.now_ns);
        self.now_ns = t;
        let name = self.meshes.get(&event.stone).map_or("", |m| m.name.as_str());
        let metrics = serde_json::to_vec(&metrics::StepMetrics::new(event, name))?;
        self.write_raw(Topic::Metrics, t, &metrics)?;

        if let Some(pose) = &event.pose {
            let Some(mesh) = self.meshes.get(&event.stone) else {
                let text = format!("run.mcap: no mesh registered for stone {}", event.stone.0);
                self.write_log(LogLevel::Warning, &text)?;
                return self.flush();
            };
            let mut metadata = vec![
                kv("stone_id", &event.stone.0.to_string()),
                kv("name", &mesh.name),
                kv("step", &event.step.to_string()),
            ];
            if let Some(i) = event.pose_index {
                metadata.push(kv("pose_index", &i.to_string()));
            }
            if let Some(o) = event.objective {
                metadata.push(kv("objective", &o.to_string()));
            }
            match event.placement() {
                Some(placement) => {
                    let order = placement.0;
                    let expected = match self.expected_stones {
                        0 => self.meshes.len(),
                        n => n,
                    };
                    metadata.push(kv("order", &order.to_string()));
                    metadata.push(kv("layer", &event.layer.to_string()));
                    let entity = SceneEntity {
                        timestamp: Some(timestamp(t)),
                        frame_id: WORLD_FRAME.to_owned(),
                        id: placement_frame(placement),
                        metadata,
                        triangles: vec![stone_triangles(
                            mesh,
                            pose,
                            style::placement_colour(order, expected),
                        )],
                        ..Default::default()
                    };
                    self.place(t, entity)?;
                }
                None => {
                    let reason = event.rejected.map_or("unknown", |r| r.as_str());
                    metadata.push(kv("rejected", reason));
                    let entity = SceneEntity {
                        timestamp: Some(timestamp(t)),
                        frame_id: WORLD_FRAME.to_owned(),
                        id: format!("rejected_{}", event.step),
                        lifetime: Some(duration(secs_to_ns(REJECTED_LIFETIME_S))),
                        metadata,
                        triangles: vec![stone_triangles(mesh, pose, style::REJECTED)],
                        ..Default::default()
                    };
                    let update = SceneUpdate { deletions: vec![], entities: vec![entity] };
                    self.write(Topic::Rejected, t, &update)?;
                }
            }
        }
        self.flush()
    }

    /// Adds a placed stone's entity to the block scheme at time `t`: the block that ends with it
    /// goes to its stone topic whole, and the lower levels' topics are emptied.
    fn place(&mut self, t: u64, entity: SceneEntity) -> anyhow::Result<()> {
        self.placed.push(entity);
        let Some((topic, range)) = block_of(self.placed.len()) else {
            self.placed.pop();
            if self.placed.len() == MAX_RECORDED_PLACEMENTS {
                let text = format!(
                    "run.mcap: more than {MAX_RECORDED_PLACEMENTS} placements; the later ones \
                     are not drawn"
                );
                self.write_log(LogLevel::Warning, &text)?;
            }
            return Ok(());
        };
        let level_start = topic - topic % (STONE_TOPIC_BASE - 1);
        for k in 0..level_start {
            if self.stone_topic_full[k] {
                self.write_stone_topic(k, t, Vec::new())?;
            }
        }
        let entities = self.placed[range].to_vec();
        self.write_stone_topic(topic, t, entities)
    }

    /// Replaces everything on stone topic `k` by `entities` at time `t`: a deletion of all the
    /// topic's entities, then the entities, so the message alone is the topic's whole state.
    fn write_stone_topic(
        &mut self,
        k: usize,
        t: u64,
        entities: Vec<SceneEntity>,
    ) -> anyhow::Result<()> {
        self.stone_topic_full[k] = !entities.is_empty();
        let deletions = vec![SceneEntityDeletion {
            timestamp: Some(timestamp(t)),
            r#type: scene_entity_deletion::Type::All as i32,
            id: String::new(),
        }];
        self.write(Topic::Stones(k), t, &SceneUpdate { deletions, entities })
    }

    fn write_settle_frame(
        &mut self,
        sim_time_s: f64,
        formwork: bool,
        stones: &[SettlePose],
    ) -> anyhow::Result<()> {
        let mut state = self.settle.take().expect("settle state is set before a frame");
        let result = self.write_settle_frame_with(&mut state, sim_time_s, formwork, stones);
        self.settle = Some(state);
        result
    }

    fn write_settle_frame_with(
        &mut self,
        state: &mut SettleState,
        sim_time_s: f64,
        formwork: bool,
        stones: &[SettlePose],
    ) -> anyhow::Result<()> {
        let t = (state.start_ns + secs_to_ns(sim_time_s)).max(self.now_ns);
        let frame = state.frames;
        // Stones that stood still for more than a frame get their old pose again at the previous
        // frame, so that interpolation starts their motion at the right time.
        if let Some((_, last_ns)) = state.last {
            for (id, _, pose, _) in stones {
                if let Some(s) = state.stones.get(id)
                    && s.tf_frame + 1 < frame
                    && moved(&s.tf_pose, pose)
                {
                    let tf = frame_transform(last_ns, &placement_frame(*id), &s.tf_pose);
                    self.write(Topic::Tf, last_ns, &tf)?;
                }
            }
        }
        let mut dirty = std::collections::BTreeSet::new();
        for (id, stone, pose, speed) in stones {
            let bin = style::speed_bin(*speed);
            let (write_tf, recolour) = match state.stones.get_mut(id) {
                None => {
                    let group = state.stones.len() % STONE_TOPICS;
                    state.groups[group].push(*id);
                    state.stones.insert(
                        *id,
                        SettleStone {
                            stone: *stone,
                            group,
                            shown_bin: bin,
                            shown_since_s: sim_time_s,
                            latest_bin: bin,
                            tf_pose: *pose,
                            tf_frame: frame,
                        },
                    );
                    (true, true)
                }
                Some(s) => {
                    s.latest_bin = bin;
                    // The stone's own hold, and its group's: a large group is sent less often.
                    let group_ready = sim_time_s - state.group_sent_s[s.group]
                        >= group_hold_s(state.groups[s.group].len()) - 1e-9;
                    let recolour = group_ready
                        && bin != s.shown_bin
                        && sim_time_s - s.shown_since_s >= SETTLE_COLOUR_HOLD_S;
                    if recolour {
                        s.shown_bin = bin;
                        s.shown_since_s = sim_time_s;
                    }
                    let write_tf = moved(&s.tf_pose, pose);
                    if write_tf {
                        s.tf_pose = *pose;
                        s.tf_frame = frame;
                    }
                    (write_tf, recolour)
                }
            };
            if write_tf {
                self.write(Topic::Tf, t, &frame_transform(t, &placement_frame(*id), pose))?;
            }
            if recolour {
                dirty.insert(state.stones[id].group);
            }
        }
        if frame == 0 {
            // The settle's groups replace the planning blocks.
            for k in 0..STONE_TOPICS {
                if self.stone_topic_full[k] && !dirty.contains(&k) {
                    self.write_stone_topic(k, t, Vec::new())?;
                }
            }
        }
        self.write_settle_groups(state, t, &dirty)?;
        for &g in &dirty {
            state.group_sent_s[g] = sim_time_s;
        }
        let summary = metrics::SettleMetrics::new(sim_time_s, formwork, stones.iter().map(|s| s.3));
        self.write_raw(Topic::Settle, t, &serde_json::to_vec(&summary)?)?;
        state.frames += 1;
        state.last = Some((sim_time_s, t));
        state.next_due_s = ((sim_time_s * SETTLE_RATE_HZ + 1e-6).floor() + 1.0) / SETTLE_RATE_HZ;
        self.now_ns = t;
        self.flush()
    }

    /// Shows every settling stone in the colour of its latest speed, whatever the hold time.
    fn write_final_colours(&mut self) -> anyhow::Result<()> {
        let Some(state) = self.settle.as_mut() else {
            return Ok(());
        };
        let mut dirty = std::collections::BTreeSet::new();
        for s in state.stones.values_mut() {
            if s.latest_bin != s.shown_bin {
                s.shown_bin = s.latest_bin;
                dirty.insert(s.group);
            }
        }
        let state = self.settle.take().expect("checked above");
        let result = self.write_settle_groups(&state, self.now_ns, &dirty);
        self.settle = Some(state);
        result
    }

    /// Writes the stone topic of each group in `dirty`: all its stones in their shown colours.
    fn write_settle_groups(
        &mut self,
        state: &SettleState,
        t: u64,
        dirty: &std::collections::BTreeSet<usize>,
    ) -> anyhow::Result<()> {
        for &g in dirty {
            let entities = state.groups[g]
                .iter()
                .filter_map(|id| {
                    let s = &state.stones[id];
                    self.settle_entity(t, *id, s.stone, s.shown_bin)
                })
                .collect();
            self.write_stone_topic(g, t, entities)?;
        }
        Ok(())
    }

    /// The entity of a settling placement: its stock stone's mesh in the placement's own frame,
    /// following the frame, in the colour of speed bin `bin`.
    fn settle_entity(
        &self,
        t: u64,
        id: PlacementId,
        stone: StoneId,
        bin: u8,
    ) -> Option<SceneEntity> {
        let mesh = self.meshes.get(&stone)?;
        let colour = style::speed_colour(bin);
        let upper =
            style::SPEED_BIN_EDGES.get(usize::from(bin)).map_or("inf".into(), f64::to_string);
        Some(SceneEntity {
            timestamp: Some(timestamp(t)),
            frame_id: placement_frame(id),
            id: placement_frame(id),
            frame_locked: true,
            metadata: vec![
                kv("stone_id", &stone.0.to_string()),
                kv("order", &id.0.to_string()),
                kv("name", &mesh.name),
                kv("speed_bin", &bin.to_string()),
                kv("speed_below_mps", &upper),
            ],
            triangles: vec![stone_triangles(mesh, &Isometry3::identity(), colour)],
            ..Default::default()
        })
    }

    fn write_log(&mut self, level: LogLevel, text: &str) -> anyhow::Result<()> {
        let level = match level {
            LogLevel::Info => log::Level::Info,
            LogLevel::Warning => log::Level::Warning,
            LogLevel::Error => log::Level::Error,
        };
        let message = Log {
            timestamp: Some(timestamp(self.now_ns)),
            level: level as i32,
            message: text.to_owned(),
            name: "cairn".to_owned(),
            ..Default::default()
        };
        self.write(Topic::Log, self.now_ns, &message)
    }

    fn write<M: Encode>(&mut self, topic: Topic, log_time: u64, message: &M) -> anyhow::Result<()> {
        let mut data = Vec::with_capacity(message.encoded_len().unwrap_or(256));
        message.encode(&mut data).map_err(|e| anyhow!("cannot encode a {topic:?} message: {e}"))?;
        self.write_raw(topic, log_time, &data)
    }

    fn write_raw(&mut self, topic: Topic, log_time: u64, data: &[u8]) -> anyhow::Result<()> {
        let i = topic.index();
        self.sequences[i] += 1;
        let header = MessageHeader {
            channel_id: self.channel_ids[i],
            sequence: self.sequences[i],
            log_time,
            publish_time: log_time,
        };
        self.writer.write_to_known_channel(&header, data)?;
        Ok(())
    }

    /// Closes the current chunk and hands it to the OS, so a crash loses nothing written so far.
    fn flush(&mut self) -> anyhow::Result<()> {
        self.writer.flush()?;
        Ok(())
    }

    /// Stops without finishing: what a crash leaves behind.
    #[cfg(test)]
    fn abandon(self) {
        std::mem::forget(self);
    }
}

impl PlanObserver for RunRecorder {
    fn on_step(&mut self, event: &StepEvent) {
        if self.error.is_none()
            && let Err(e) = self.record_step(event)
        {
            self.error = Some(e.context(format!("recording step {}", event.step)));
        }
    }

    fn on_message(&mut self, level: LogLevel, text: &str) {
        if self.error.is_none()
            && let Err(e) = self.write_log(level, text).and_then(|()| self.flush())
        {
            self.error = Some(e.context("recording a log message"));
        }
    }
}

/// `placement_<n>`: the entity id and frame of a placed stone.
fn placement_frame(id: PlacementId) -> String {
    format!("placement_{}", id.0)
}

fn moved(a: &Isometry3<f64>, b: &Isometry3<f64>) -> bool {
    (a.translation.vector - b.translation.vector).norm() > POSE_EPSILON
        || a.rotation.angle_to(&b.rotation) > POSE_EPSILON
}

/// Rounds a mesh coordinate to a multiple of 2⁻¹⁶ m (15 µm): invisible, and the zeroed low
/// mantissa bits let zstd compress meshes to about half.
fn quantize(x: f64) -> f64 {
    const STEPS_PER_M: f64 = 65536.0;
    (x * STEPS_PER_M).round() / STEPS_PER_M
}

fn secs_to_ns(s: f64) -> u64 {
    if s.is_finite() { (s.max(0.0) * 1e9).round() as u64 } else { 0 }
}

fn timestamp(ns: u64) -> Timestamp {
    Timestamp::new(u32::try_from(ns / NS_PER_S).unwrap_or(u32::MAX), (ns % NS_PER_S) as u32)
}

fn duration(ns: u64) -> Duration {
    Duration::new(i32::try_from(ns / NS_PER_S).unwrap_or(i32::MAX), (ns % NS_PER_S) as u32)
}

fn kv(key: &str, value: &str) -> KeyValuePair {
    KeyValuePair { key: key.to_owned(), value: value.to_owned() }
}

fn point(p: [f64; 3]) -> Point3 {
    Point3 { x: p[0], y: p[1], z: p[2] }
}

fn pose(iso: &Isometry3<f64>) -> Pose {
    let t = iso.translation.vector;
    let q = iso.rotation.coords; // [i, j, k, w]
    Pose {
        position: Some(Vector3 { x: t.x, y: t.y, z: t.z }),
        orientation: Some(Quaternion { x: q[0], y: q[1], z: q[2], w: q[3] }),
    }
}

fn frame_transform(t: u64, child: &str, iso: &Isometry3<f64>) -> FrameTransform {
    let p = pose(iso);
    FrameTransform {
        timestamp: Some(timestamp(t)),
        parent_frame_id: WORLD_FRAME.to_owned(),
        child_frame_id: child.to_owned(),
        translation: p.position,
        rotation: p.orientation,
    }
}

/// A stone's mesh posed by `iso` (world from canonical).
fn stone_triangles(mesh: &StoneMesh, iso: &Isometry3<f64>, colour: Color) -> TriangleListPrimitive {
    TriangleListPrimitive {
        pose: Some(pose(iso)),
        points: mesh.points.clone(),
        color: Some(colour),
        colors: vec![],
        indices: mesh.indices.clone(),
    }
}

/// A world-coordinate mesh: indexed (Foxglove shades it smooth) or one point per corner (flat);
/// coordinates rounded like stone meshes.
fn world_triangles(mesh: &TriMesh, colour: Color, smooth: bool) -> TriangleListPrimitive {
    let (points, indices) = if smooth {
        let points = mesh.vertices.iter().map(|p| point(p.coords.map(quantize).into())).collect();
        (points, mesh.triangles.iter().flatten().copied().collect())
    } else {
        let points = mesh
            .triangles
            .iter()
            .flatten()
            .map(|&i| point(mesh.vertices[i as usize].coords.map(quantize).into()))
            .collect();
        (points, vec![])
    };
    TriangleListPrimitive {
        pose: Some(pose(&Isometry3::identity())),
        points,
        color: Some(colour),
        colors: vec![],
        indices,
    }
}
