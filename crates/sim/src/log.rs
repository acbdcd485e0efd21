//! MCAP logging with Foxglove's well-known schemas, written off the control loop.
//!
//! [`McapLogger`] is an [`Observer`]: on the sim thread it copies what the log needs of
//! each tick and hands it over a bounded channel to a logger thread that encodes it into
//! protobuf/JSON messages, compresses and writes them, overlapping the control loop (with
//! `--live` the messages are encoded on the sim thread, which feeds the viewer). The logger
//! ends a chunk, and flushes the file, at the first tick boundary after
//! [`CHUNK_BYTES`] of messages or [`FLUSH_EVERY_TICKS`] ticks, so a killed process leaves
//! every completed chunk recoverable and every chunk holds whole ticks. [`McapLogger::finish`] writes the summary; dropping the logger
//! without calling it finishes the file too (on error paths), so what was logged is
//! never lost. Message log and publish times are simulated time; nothing in the file
//! depends on the wall clock, so the same seed gives a byte-identical file.
//!
//! Topics (frames: `world`, `formation`, `robot_{i}/base_link`, `robot_{i}/turret`):
//!
//! | topic | schema | what |
//! |---|---|---|
//! | `/tf` | `foxglove.FrameTransforms` | world → robot_i/base_link → robot_i/turret, and world → formation (the team's centroid), every tick |
//! | `/robot_{i}/scan` | `foxglove.LaserScan` | robot i's own scan, in its sensor pose on base_link, drawn 1.05 m up (above the hulls) |
//! | `/robot_{i}/detections` | `foxglove.SceneUpdate` | what robot i perceived: hull centres, named or not |
//! | `/robot_{i}/command` | JSON | its desired velocity, drive command, identities |
//! | `/scene` | `foxglove.SceneUpdate` | hulls, turrets, formation edges coloured by error |
//! | `/metrics` | JSON | V, max/RMS distance error, shape error, contacts, clearance |
//! | `/ground_truth` | JSON | poses of every robot and turret, the target's centre if any (what `formation inspect` recomputes from) |
//! | `/log` | `foxglove.Log` | events: converged, contact, robot failed, order sent, tank destroyed, a robot's survivor set changed |
//!
//! The file's metadata record `formation` holds the target distances, edges and scale.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::thread::JoinHandle;

use crossbeam_channel::{Sender, bounded};
use foxglove::Encode;
use foxglove::schemas::{
    Color, CubePrimitive, FrameTransform, FrameTransforms, LaserScan, LinePrimitive, Log, Point3,
    Pose, Quaternion, SceneEntity, SceneUpdate, SpherePrimitive, TextPrimitive, Timestamp, Vector3,
    line_primitive, log,
};
use serde_json::json;
use thiserror::Error;

use crate::Scenario;
use crate::live::{ChannelSpec, LiveError, LiveOptions, LiveServer};
use crate::run::{Event, Observer, TickRecord};

mod world_scene;

/// Messages the queue to the logger thread holds at most, counted as the messages its
/// ticks will be encoded into (about 240 ticks of a 4-robot run, a few MB). When the writer
/// falls behind, the simulation loop waits for it: a log never loses a message, and memory
/// stays bounded whatever the run's length.
pub const QUEUE_MESSAGES: usize = 4096;

/// Messages one tick of `robots` robots is logged as: `/tf`, `/scene`, `/metrics`,
/// `/ground_truth`, and each robot's scan, detections and command.
pub fn messages_per_tick(robots: usize) -> usize {
    3 * robots + 4
}

/// Message bytes after which the logger ends a chunk (at the next tick boundary):
/// about 880 ticks of a 4-tank run. Chunk indexes wait for the summary in a temporary
/// file, not in memory (`spill_chunk_indexes`), so the chunk count no longer costs
/// memory; 16 MiB was chosen when it did (README, *Viewing a run in Foxglove*).
pub const CHUNK_BYTES: u64 = 16 << 20;

/// Ticks after which the logger ends a chunk however small: the most a killed process
/// can lose (50 simulated s at dt = 0.05 s). Teams of 4 or more fill [`CHUNK_BYTES`] first.
pub const FLUSH_EVERY_TICKS: u64 = 1000;

/// How full the open chunk is, to end it at a tick boundary.
#[derive(Default)]
struct ChunkFill {
    bytes: u64,
    ticks: u64,
    /// Time of the tick being written, ns.
    tick_ns: Option<u64>,
}

impl ChunkFill {
    /// Before a message at `time_ns`: whether it starts a new tick and the chunk is full,
    /// so that the chunk should end first. Counts the tick and the message's bytes.
    fn full_before(&mut self, time_ns: u64, bytes: usize) -> bool {
        let new_tick = self.tick_ns.is_none_or(|t| time_ns > t);
        let full = new_tick
            && self.ticks > 0
            && (self.bytes >= CHUNK_BYTES || self.ticks >= FLUSH_EVERY_TICKS);
        if full {
            *self = Self::default();
        }
        if new_tick {
            self.ticks += 1;
            self.tick_ns = Some(time_ns);
        }
        self.bytes += bytes as u64;
        full
    }
}

/// Records (a tick, a message or a metadata record each) the queue to the logger thread holds for a
/// run of `robots` robots: [`QUEUE_MESSAGES`] worth of ticks, at least 2.
pub fn queue_capacity(robots: usize) -> usize {
    (QUEUE_MESSAGES / messages_per_tick(robots)).max(2)
}

/// Why logging failed.
#[derive(Debug, Error)]
pub enum LogError {
    /// The file could not be created or written.
    #[error("{path}: {source}")]
    Io {
        /// File.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// The MCAP writer failed.
    #[error("{path}: MCAP: {source}")]
    Mcap {
        /// File.
        path: PathBuf,
        /// Cause.
        source: mcap::McapError,
    },
    /// The logger thread ended unexpectedly.
    #[error("{0}: the logger thread stopped")]
    Thread(PathBuf),
}

/// Topic names, for users and for `inspect`.
pub mod topics {
    /// Frame transforms.
    pub const TF: &str = "/tf";
    /// Scene of hulls and edges.
    pub const SCENE: &str = "/scene";
    /// Metrics for plots.
    pub const METRICS: &str = "/metrics";
    /// Ground-truth poses.
    pub const GROUND_TRUTH: &str = "/ground_truth";
    /// Events.
    pub const LOG: &str = "/log";
    /// Robot i's scan.
    pub fn scan(i: usize) -> String {
        format!("/robot_{i}/scan")
    }
    /// Robot i's detections.
    pub fn detections(i: usize) -> String {
        format!("/robot_{i}/detections")
    }
    /// Robot i's command.
    pub fn command(i: usize) -> String {
        format!("/robot_{i}/command")
    }
}

enum Record {
    Message {
        channel: u16,
        time_ns: u64,
        data: Vec<u8>,
    },
    /// A tick to encode (on the logger thread) into its messages.
    Tick(Box<TickData>),
    Metadata(mcap::records::Metadata),
}

#[derive(Clone)]
struct Channels {
    tf: u16,
    scene: u16,
    metrics: u16,
    ground_truth: u16,
    log: u16,
    scan: Vec<u16>,
    detections: Vec<u16>,
    command: Vec<u16>,
}

/// What the logger thread spent its time on (for `formation bench`).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LogStats {
    /// Messages written.
    pub messages: u64,
    /// Message bytes before compression.
    pub message_bytes: u64,
    /// Time the logger thread was busy (not waiting for records): encoding ticks into
    /// messages, MCAP framing, compression and writing, s.
    pub busy_s: f64,
    /// Of `busy_s`, time in the file's write, seek and flush calls, s.
    pub write_s: f64,
}

/// A file that counts the time spent in its own calls.
struct TimedFile {
    file: File,
    spent: std::time::Duration,
}

impl TimedFile {
    fn timed<T>(&mut self, f: impl FnOnce(&mut File) -> T) -> T {
        let started = std::time::Instant::now();
        let out = f(&mut self.file);
        self.spent += started.elapsed();
        out
    }
}

impl std::io::Write for TimedFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.timed(|f| f.write(buf))
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.timed(|f| f.flush())
    }
}

impl std::io::Seek for TimedFile {
    fn seek(&mut self, pos: std::io::SeekFrom) -> std::io::Result<u64> {
        self.timed(|f| f.seek(pos))
    }
}

/// An observer that writes the run to an MCAP file.
pub struct McapLogger {
    path: PathBuf,
    tx: Option<Sender<Record>>,
    thread: Option<JoinHandle<Result<LogStats, LogError>>>,
    stats: LogStats,
    encoder: TickEncoder,
    specs: Vec<ChannelSpec>,
    live: Option<LiveServer>,
    /// The run's constant metadata (law, seed, dt, threshold), repeated with each
    /// formation record.
    run_metadata: BTreeMap<String, String>,
    dt_ns: u64,
    /// The reduced formation last recorded (name and members), once tanks are destroyed.
    reduced_recorded: Option<(String, Vec<usize>)>,
}

/// What encoding a tick needs besides the tick: channel ids and the drawn sizes.
#[derive(Clone)]
struct TickEncoder {
    channels: Channels,
    /// Hull length and width, m.
    hull: (f64, f64),
    /// Lidar mount on the hull, m.
    mount: (f64, f64),
    /// The obstacles' footprints (empty: none drawn).
    obstacles: Vec<crate::obstacles::Footprint>,
    /// The target's radius, m (0 without one).
    target_radius: f64,
}

/// What the log needs of a robot's output.
struct OutputData {
    detections: Vec<formation_core::perception::Detection>,
    identities: Vec<Option<formation_core::RobotId>>,
    command: formation_core::law::DriveCommand,
    velocity_in_body: [f64; 2],
}

/// A tick as the log needs it, owned, so that it can be encoded on the logger thread.
struct TickData {
    tick: u64,
    time_ns: u64,
    poses: Vec<crate::world::Pose2D>,
    turrets: Vec<f64>,
    scans: Vec<formation_core::perception::LidarScan>,
    outputs: Vec<Option<OutputData>>,
    /// The commanded formation's edges `(i, j, target distance)`, m.
    edges: Vec<(usize, usize, f64)>,
    /// Its scale S, m.
    scale: f64,
    errors: formation_core::metrics::DistanceErrors,
    shape_error: Option<f64>,
    contacts: u64,
    clearance: f64,
    /// Ground-truth target centre, m.
    target: Option<formation_core::nalgebra::Vector2<f64>>,
    /// The judged robots' centroid to the target's centre, m.
    target_distance: Option<f64>,
}

impl TickData {
    fn from_record(r: &TickRecord<'_>) -> Self {
        // Once tanks are destroyed, the survivors' reduced formation: its vertex k is
        // robot `members[k]`.
        let (f, members) = match r.reduced {
            Some(reduced) => (&reduced.formation, Some(&reduced.members)),
            None => (r.formation, None),
        };
        let robot = |k: usize| members.map_or(k, |m| m[k]);
        Self {
            tick: r.tick,
            time_ns: r.time_ns,
            poses: r.poses.to_vec(),
            turrets: r.turrets.to_vec(),
            scans: r.scans.to_vec(),
            outputs: r
                .outputs
                .iter()
                .map(|o| {
                    o.as_ref().map(|o| OutputData {
                        detections: o.detections.clone(),
                        identities: o.identities.clone(),
                        command: o.command,
                        velocity_in_body: o.velocity_in_body,
                    })
                })
                .collect(),
            edges: f
                .edges()
                .iter()
                .map(|&(i, j)| (robot(i), robot(j), f.target_distance(i, j)))
                .collect(),
            scale: f.scale(),
            errors: r.errors,
            shape_error: r.shape_error,
            contacts: r.contacts,
            clearance: r.clearance,
            target: r.target,
            target_distance: r.target_distance(),
        }
    }
}

/// Encode `message` and hand it to `emit`.
fn protobuf(
    emit: &mut dyn FnMut(u16, u64, Vec<u8>),
    channel: u16,
    time_ns: u64,
    message: &impl Encode,
) {
    let mut buf = Vec::with_capacity(message.encoded_len().unwrap_or(256));
    if message.encode(&mut buf).is_ok() {
        emit(channel, time_ns, buf);
    }
}

/// Serialize `value` and hand it to `emit`.
fn json_message(
    emit: &mut dyn FnMut(u16, u64, Vec<u8>),
    channel: u16,
    time_ns: u64,
    value: &serde_json::Value,
) {
    emit(channel, time_ns, value.to_string().into_bytes());
}

// JSON schemas, in the subset Foxglove and Lichtblick parse (their parser is the same
// code): one `type` string per field, an `items` schema for every array, and no array of
// arrays (a viewer drops a topic whose schema breaks these). `tests/` checks every channel
// against these rules and every message against its schema.
const JSON_COMMAND_SCHEMA: &str = r#"{"type":"object","properties":{
"forward":{"type":"number","description":"forward speed command, m/s"},
"lateral":{"type":"number","description":"lateral speed command, m/s (0 for tracked tanks)"},
"yaw_rate":{"type":"number","description":"yaw rate command, rad/s"},
"velocity_in_body":{"type":"object","description":"desired velocity in the robot's body frame, m/s","properties":{"x":{"type":"number"},"y":{"type":"number"}}},
"identities":{"type":"array","description":"for each detection of /robot_i/detections, in order: the robot id it was named as, or -1 when not named","items":{"type":"integer","minimum":-1}}}}"#;
const JSON_METRICS_SCHEMA: &str = r#"{"type":"object","properties":{
"time_s":{"type":"number","description":"simulated time, s"},
"lyapunov":{"type":"number","description":"V = 1/2 sum over edges of (d - d*)^2, m^2"},
"max_error":{"type":"number","description":"max over edges of |d - d*|, m"},
"max_error_rel":{"type":"number","description":"max_error / S"},
"rms_error":{"type":"number","description":"RMS over edges of d - d*, m"},
"shape_error":{"type":"number","description":"label-free shape error, m (absent on ticks it is not computed)"},
"contacts":{"type":"integer","minimum":0,"description":"hull contacts so far"},
"clearance":{"type":"number","description":"smallest hull-to-hull gap now, m"},
"target_distance":{"type":"number","description":"centroid of the judged robots to the target's centre, m (absent without a target)"}}}"#;
const JSON_TRUTH_SCHEMA: &str = r#"{"type":"object","properties":{
"tick":{"type":"integer","minimum":0},
"poses":{"type":"array","description":"ground-truth pose of every robot, in id order","items":{"type":"object","properties":{"x":{"type":"number","description":"m, world frame"},"y":{"type":"number","description":"m, world frame"},"heading":{"type":"number","description":"rad, world frame"}}}},
"turrets":{"type":"array","description":"turret angle of every robot relative to its hull, rad","items":{"type":"number"}},
"target":{"type":"object","description":"ground-truth centre of the target (absent without one)","properties":{"x":{"type":"number","description":"m, world frame"},"y":{"type":"number","description":"m, world frame"}}}}}"#;

/// Every JSON schema the logger writes, by schema name (for tests and tools).
pub const JSON_SCHEMAS: [(&str, &str); 3] = [
    ("formation.Command", JSON_COMMAND_SCHEMA),
    ("formation.Metrics", JSON_METRICS_SCHEMA),
    ("formation.GroundTruth", JSON_TRUTH_SCHEMA),
];

/// Heights of what the 3D view draws, m. Hull boxes stand on the ground; everything a
/// user must see from above (turret, scan, detections, labels) sits over their tops.
mod height {
    /// Hull box height.
    pub const HULL: f64 = 0.8;
    /// Turret frame above base_link (the turret bar is 0.2 m thick, centred on it).
    pub const TURRET: f64 = 0.9;
    /// Scan points (drawn in the sensor pose, lifted so that hull tops do not hide them).
    pub const SCAN: f64 = 1.05;
    /// Detection spheres (0.5 m across).
    pub const DETECTION: f64 = 1.3;
    /// Id labels of hulls and detections.
    pub const LABEL: f64 = 1.8;
    /// Formation edges.
    pub const EDGES: f64 = 0.1;
}

impl McapLogger {
    /// Create `path` (its parent directories too) and start the logger thread.
    pub fn create(path: impl AsRef<Path>, scenario: &Scenario) -> Result<Self, LogError> {
        let path = path.as_ref().to_path_buf();
        let io = |source| LogError::Io {
            path: path.clone(),
            source,
        };
        let mc = |source| LogError::Mcap {
            path: path.clone(),
            source,
        };
        if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(parent).map_err(io)?;
        }
        let file = File::create(&path).map_err(io)?;
        let mut writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            // zstd level 1 rather than the default 3: on a 4-tank log about twice as fast
            // (`zstd -b1` against `-b3` on the chunks of `run defensive --steps 4000`: 338
            // against 169 MB/s on the loaded VM); that run's file came out no larger.
            .compression_level(1)
            .profile("")
            // Chunks end where the logger thread says (see `ChunkFill`), never by size
            // in mid-tick.
            .chunk_size(None)
            // The one chunk index per chunk the summary needs waits in a temporary file,
            // not in memory, so a long run's memory stays flat (a patched option: see
            // vendor/mcap/PATCHED.md). The file written is the same.
            .spill_chunk_indexes(true)
            .create(BufWriter::new(TimedFile {
                file,
                spent: std::time::Duration::ZERO,
            }))
            .map_err(mc)?;
        let n = scenario.formation.len();
        let no_meta = BTreeMap::new();
        // Kept so that a live view can re-create the same channels.
        let mut specs = Vec::new();
        let mut protobuf_channel =
            |schema: Option<foxglove::Schema>, topic: &str| -> Result<u16, LogError> {
                let schema = schema.ok_or_else(|| LogError::Thread(path.clone()))?;
                let id = writer
                    .add_schema(&schema.name, &schema.encoding, &schema.data)
                    .map_err(mc)?;
                let channel = writer
                    .add_channel(id, topic, "protobuf", &no_meta)
                    .map_err(mc)?;
                specs.push(ChannelSpec {
                    mcap_id: channel,
                    topic: topic.to_owned(),
                    message_encoding: "protobuf".to_owned(),
                    schema_name: schema.name.clone(),
                    schema_encoding: schema.encoding.clone(),
                    schema_data: schema.data.to_vec(),
                });
                Ok(channel)
            };
        let tf = protobuf_channel(FrameTransforms::get_schema(), topics::TF)?;
        let scene = protobuf_channel(SceneUpdate::get_schema(), topics::SCENE)?;
        let log = protobuf_channel(Log::get_schema(), topics::LOG)?;
        let mut scan = Vec::with_capacity(n);
        let mut detections = Vec::with_capacity(n);
        for i in 0..n {
            scan.push(protobuf_channel(LaserScan::get_schema(), &topics::scan(i))?);
            detections.push(protobuf_channel(
                SceneUpdate::get_schema(),
                &topics::detections(i),
            )?);
        }
        let mut json_channel = |name: &str, schema: &str, topic: &str| -> Result<u16, LogError> {
            let id = writer
                .add_schema(name, "jsonschema", schema.as_bytes())
                .map_err(mc)?;
            let channel = writer
                .add_channel(id, topic, "json", &no_meta)
                .map_err(mc)?;
            specs.push(ChannelSpec {
                mcap_id: channel,
                topic: topic.to_owned(),
                message_encoding: "json".to_owned(),
                schema_name: name.to_owned(),
                schema_encoding: "jsonschema".to_owned(),
                schema_data: schema.as_bytes().to_vec(),
            });
            Ok(channel)
        };
        let metrics = json_channel("formation.Metrics", JSON_METRICS_SCHEMA, topics::METRICS)?;
        let ground_truth = json_channel(
            "formation.GroundTruth",
            JSON_TRUTH_SCHEMA,
            topics::GROUND_TRUTH,
        )?;
        let command = (0..n)
            .map(|i| {
                json_channel(
                    "formation.Command",
                    JSON_COMMAND_SCHEMA,
                    &topics::command(i),
                )
            })
            .collect::<Result<Vec<_>, _>>()?;
        let mut run_metadata = BTreeMap::new();
        run_metadata.insert("law".to_owned(), scenario.law.name().to_owned());
        run_metadata.insert("seed".to_owned(), scenario.seed.to_string());
        run_metadata.insert("dt".to_owned(), format!("{}", scenario.dt));
        run_metadata.insert(
            "max_error_rel_threshold".to_owned(),
            format!("{}", scenario.convergence.max_error_rel),
        );
        if scenario.convergence.labels == crate::scenario::Labels::Free {
            // Only when free, so that a log of labelled runs is what it always was.
            run_metadata.insert("labels".to_owned(), "free".to_owned());
        }
        let meta = formation_metadata(&scenario.formation, &run_metadata);
        writer
            .write_metadata(&mcap::records::Metadata {
                name: "formation".to_owned(),
                metadata: meta,
            })
            .map_err(mc)?;

        let encoder = TickEncoder {
            channels: Channels {
                tf,
                scene,
                metrics,
                ground_truth,
                log,
                scan,
                detections,
                command,
            },
            hull: (scenario.hull.length, scenario.hull.width),
            mount: (scenario.lidar.mount_x, scenario.lidar.mount_y),
            // A scenario whose field cannot be drawn does not run; its log draws none.
            obstacles: crate::obstacles::obstacles_of(scenario)
                .unwrap_or_default()
                .iter()
                .map(crate::obstacles::ObstacleSpec::footprint)
                .collect(),
            target_radius: scenario.target.as_ref().map_or(0.0, |t| t.radius),
        };
        let thread_encoder = encoder.clone();
        let (tx, rx) = bounded::<Record>(queue_capacity(n));
        let thread_path = path.clone();
        let thread = std::thread::Builder::new()
            .name("mcap-logger".to_owned())
            .spawn(move || -> Result<LogStats, LogError> {
                let mc = |source| LogError::Mcap {
                    path: thread_path.clone(),
                    source,
                };
                let mut sequence = 0u32;
                let mut fill = ChunkFill::default();
                let mut result = Ok(());
                let mut stats = LogStats::default();
                let mut busy = std::time::Duration::ZERO;
                for record in rx {
                    let started = std::time::Instant::now();
                    if let Record::Message { data, .. } = &record {
                        stats.messages += 1;
                        stats.message_bytes += data.len() as u64;
                    }
                    let mut write =
                        |writer: &mut mcap::Writer<_>, channel, time_ns, data: &[u8]| {
                            if fill.full_before(time_ns, data.len()) {
                                writer.flush()?;
                            }
                            sequence = sequence.wrapping_add(1);
                            let header = mcap::records::MessageHeader {
                                channel_id: channel,
                                sequence,
                                log_time: time_ns,
                                publish_time: time_ns,
                            };
                            writer.write_to_known_channel(&header, data)
                        };
                    let step = match record {
                        Record::Message {
                            channel,
                            time_ns,
                            data,
                        } => write(&mut writer, channel, time_ns, &data),
                        Record::Tick(tick) => {
                            let mut written = Ok(());
                            encode_tick(&thread_encoder, &tick, &mut |channel, time_ns, data| {
                                stats.messages += 1;
                                stats.message_bytes += data.len() as u64;
                                if written.is_ok() {
                                    written = write(&mut writer, channel, time_ns, &data);
                                }
                            });
                            written
                        }
                        Record::Metadata(m) => writer.write_metadata(&m),
                    };
                    busy += started.elapsed();
                    if let Err(e) = step {
                        result = Err(mc(e));
                        break;
                    }
                }
                // Finish even after an error: whatever chunks were complete stay readable.
                let started = std::time::Instant::now();
                let finished = writer.finish().map(|_| ()).map_err(mc);
                busy += started.elapsed();
                stats.busy_s = busy.as_secs_f64();
                stats.write_s = writer.into_inner().get_ref().spent.as_secs_f64();
                result.and(finished).map(|()| stats)
            })
            .map_err(io)?;
        Ok(Self {
            path,
            tx: Some(tx),
            thread: Some(thread),
            stats: LogStats::default(),
            encoder,
            specs,
            live: None,
            run_metadata,
            dt_ns: (scenario.dt * 1e9).round() as u64,
            reduced_recorded: None,
        })
    }

    /// The file being written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Also serve the run live over the Foxglove WebSocket protocol, with the file's
    /// topics and schemas; from then on every tick is paced to real time (see
    /// [`crate::live`]) while a client is connected.
    pub fn serve_live(&mut self, options: &LiveOptions) -> Result<&LiveServer, LiveError> {
        Ok(self.live.insert(LiveServer::start(options, &self.specs)?))
    }

    /// Write the summary section, close the file and join the logger thread.
    pub fn finish(self) -> Result<PathBuf, LogError> {
        self.finish_with_stats().map(|(path, _)| path)
    }

    /// [`McapLogger::finish`], also saying what the logger thread spent its time on.
    pub fn finish_with_stats(mut self) -> Result<(PathBuf, LogStats), LogError> {
        self.close()?;
        Ok((self.path.clone(), self.stats))
    }

    fn close(&mut self) -> Result<(), LogError> {
        if let Some(mut live) = self.live.take() {
            live.stop();
        }
        self.tx = None;
        if let Some(handle) = self.thread.take() {
            self.stats = handle
                .join()
                .map_err(|_| LogError::Thread(self.path.clone()))??;
        }
        Ok(())
    }

    fn send(&self, channel: u16, time_ns: u64, data: Vec<u8>) {
        if let Some(live) = &self.live {
            live.publish(channel, time_ns, &data);
        }
        if let Some(tx) = &self.tx {
            // A send fails only when the logger thread died; its error surfaces at finish.
            let _ = tx.send(Record::Message {
                channel,
                time_ns,
                data,
            });
        }
    }

    fn send_protobuf(&self, channel: u16, time_ns: u64, message: &impl Encode) {
        protobuf(
            &mut |c, t, data| self.send(c, t, data),
            channel,
            time_ns,
            message,
        );
    }
}

impl Drop for McapLogger {
    fn drop(&mut self) {
        let _ = self.close();
    }
}

fn timestamp(ns: u64) -> Option<Timestamp> {
    Some(Timestamp::new(
        (ns / 1_000_000_000) as u32,
        (ns % 1_000_000_000) as u32,
    ))
}

fn yaw_quaternion(yaw: f64) -> Option<Quaternion> {
    Some(Quaternion {
        x: 0.0,
        y: 0.0,
        z: (yaw / 2.0).sin(),
        w: (yaw / 2.0).cos(),
    })
}

/// A pose at `(x, y, z)` turned by `yaw` about z.
fn pose(x: f64, y: f64, z: f64, yaw: f64) -> Option<Pose> {
    Some(Pose {
        position: Some(Vector3 { x, y, z }),
        orientation: yaw_quaternion(yaw),
    })
}

/// Diameter of a detection sphere, m (about a third of a hull's width: visible from
/// the default camera distance without hiding the hull).
const DETECTION_SIZE: f64 = 0.9;
/// How far north of a hull its id label sits, and south of a detection its name, m.
const LABEL_OFFSET: f64 = 1.7;

/// The world-frame offset `(x, y)` in the body frame of a robot heading `heading`.
fn world_offset_in_body(heading: f64, x: f64, y: f64) -> (f64, f64) {
    let (sin, cos) = heading.sin_cos();
    (cos * x + sin * y, -sin * x + cos * y)
}

/// Name of the frame at the team's centroid (see [`McapLogger`]'s `/tf`).
pub const FORMATION_FRAME: &str = "formation";

fn centroid(poses: &[crate::world::Pose2D]) -> (f64, f64) {
    let n = poses.len().max(1) as f64;
    poses
        .iter()
        .fold((0.0, 0.0), |(x, y), p| (x + p.x / n, y + p.y / n))
}

fn rgba(r: f64, g: f64, b: f64, a: f64) -> Option<Color> {
    Some(Color { r, g, b, a })
}

/// Green at zero error, red at 10% of the scale or more.
fn error_colour(error_rel: f64) -> Color {
    let t = (error_rel.abs() / 0.1).clamp(0.0, 1.0);
    Color {
        r: t,
        g: 1.0 - t,
        b: 0.1,
        a: 1.0,
    }
}

/// Encode one tick's messages, in the file's order, handing each to `emit`.
fn encode_tick(enc: &TickEncoder, r: &TickData, emit: &mut dyn FnMut(u16, u64, Vec<u8>)) {
    let t = r.time_ns;
    let ch = &enc.channels;
    let n = r.poses.len();
    let mut transforms = Vec::with_capacity(2 * n + 1);
    // The `formation` frame sits at the team's centroid, axes along the world's, so a
    // viewer that follows it keeps a moving (patrolling, switching) formation in view.
    let (cx, cy) = centroid(&r.poses);
    transforms.push(FrameTransform {
        timestamp: timestamp(t),
        parent_frame_id: "world".to_owned(),
        child_frame_id: FORMATION_FRAME.to_owned(),
        translation: Some(Vector3 {
            x: cx,
            y: cy,
            z: 0.0,
        }),
        rotation: yaw_quaternion(0.0),
    });
    for (i, p) in r.poses.iter().enumerate() {
        transforms.push(FrameTransform {
            timestamp: timestamp(t),
            parent_frame_id: "world".to_owned(),
            child_frame_id: format!("robot_{i}/base_link"),
            translation: Some(Vector3 {
                x: p.x,
                y: p.y,
                z: 0.0,
            }),
            rotation: yaw_quaternion(p.heading),
        });
        transforms.push(FrameTransform {
            timestamp: timestamp(t),
            parent_frame_id: format!("robot_{i}/base_link"),
            child_frame_id: format!("robot_{i}/turret"),
            translation: Some(Vector3 {
                x: 0.0,
                y: 0.0,
                z: height::TURRET,
            }),
            rotation: yaw_quaternion(r.turrets.get(i).copied().unwrap_or(0.0)),
        });
    }
    protobuf(emit, ch.tf, t, &FrameTransforms { transforms });

    for (i, scan) in r.scans.iter().enumerate() {
        let last =
            scan.angle_min + scan.angle_increment * scan.ranges.len().saturating_sub(1) as f64;
        let msg = LaserScan {
            timestamp: timestamp(t),
            frame_id: format!("robot_{i}/base_link"),
            pose: pose(enc.mount.0, enc.mount.1, height::SCAN, 0.0),
            start_angle: scan.angle_min,
            end_angle: last,
            ranges: scan.ranges.clone(),
            intensities: Vec::new(),
        };
        protobuf(emit, ch.scan[i], t, &msg);
    }

    for (i, out) in r.outputs.iter().enumerate() {
        let Some(out) = out else { continue };
        let spheres = out
            .detections
            .iter()
            .zip(&out.identities)
            .map(|(d, id)| SpherePrimitive {
                pose: pose(
                    d.centre_in_body.x,
                    d.centre_in_body.y,
                    height::DETECTION,
                    0.0,
                ),
                size: Some(Vector3 {
                    x: DETECTION_SIZE,
                    y: DETECTION_SIZE,
                    z: DETECTION_SIZE,
                }),
                color: if id.is_some() {
                    rgba(0.2, 0.5, 1.0, 0.9)
                } else {
                    rgba(1.0, 0.6, 0.0, 0.9)
                },
            })
            .collect();
        // The label goes just south of the detection on a north-up view, the hull's
        // own id label just north, so neither hides the other or the sphere: a wrong
        // name reads as "saw 2" under hull 3.
        let heading = r.poses.get(i).map_or(0.0, |p| p.heading);
        let (dx, dy) = world_offset_in_body(heading, 0.0, -LABEL_OFFSET);
        let texts = out
            .detections
            .iter()
            .zip(&out.identities)
            .map(|(d, id)| TextPrimitive {
                pose: pose(
                    d.centre_in_body.x + dx,
                    d.centre_in_body.y + dy,
                    height::LABEL,
                    0.0,
                ),
                billboard: true,
                font_size: 13.0,
                scale_invariant: true,
                color: if id.is_some() {
                    rgba(0.55, 0.75, 1.0, 1.0)
                } else {
                    rgba(1.0, 0.7, 0.2, 1.0)
                },
                text: id.map_or_else(|| "saw ?".to_owned(), |id| format!("saw {id}")),
            })
            .collect();
        let entity = SceneEntity {
            timestamp: timestamp(t),
            frame_id: format!("robot_{i}/base_link"),
            id: format!("robot_{i}/detections"),
            spheres,
            texts,
            ..Default::default()
        };
        protobuf(
            emit,
            ch.detections[i],
            t,
            &SceneUpdate {
                deletions: vec![],
                entities: vec![entity],
            },
        );
        let cmd = json!({
            "forward": out.command.forward,
            "lateral": out.command.lateral,
            "yaw_rate": out.command.yaw_rate,
            "velocity_in_body": {
                "x": out.velocity_in_body[0],
                "y": out.velocity_in_body[1],
            },
            // -1 for "not named": the viewers' schema subset has no nullable integer.
            "identities": out
                .identities
                .iter()
                .map(|id| id.map_or(-1, |id| id as i64))
                .collect::<Vec<_>>(),
        });
        json_message(emit, ch.command[i], t, &cmd);
    }

    // Scene: hulls and turrets per robot, formation edges in the world frame.
    let mut entities = Vec::with_capacity(n + 1);
    for i in 0..n {
        let heading = r.poses.get(i).map_or(0.0, |p| p.heading);
        let (label_x, label_y) = world_offset_in_body(heading, 0.0, LABEL_OFFSET);
        entities.push(SceneEntity {
            timestamp: timestamp(t),
            frame_id: format!("robot_{i}/base_link"),
            id: format!("robot_{i}/hull"),
            cubes: vec![CubePrimitive {
                pose: pose(0.0, 0.0, height::HULL / 2.0, 0.0),
                size: Some(Vector3 {
                    x: enc.hull.0,
                    y: enc.hull.1,
                    z: height::HULL,
                }),
                // A wreck (a destroyed or failed robot) is drawn dark.
                color: if r.outputs.get(i).is_some_and(Option::is_none) {
                    rgba(0.15, 0.12, 0.1, 1.0)
                } else {
                    rgba(0.45, 0.5, 0.35, 1.0)
                },
            }],
            texts: vec![TextPrimitive {
                pose: pose(label_x, label_y, height::LABEL, 0.0),
                billboard: true,
                font_size: 16.0,
                scale_invariant: true,
                color: rgba(1.0, 1.0, 1.0, 1.0),
                text: format!("{i}"),
            }],
            ..Default::default()
        });
        entities.push(SceneEntity {
            timestamp: timestamp(t),
            frame_id: format!("robot_{i}/turret"),
            id: format!("robot_{i}/turret"),
            cubes: vec![CubePrimitive {
                pose: pose(0.6, 0.0, 0.0, 0.0),
                size: Some(Vector3 {
                    x: 1.6,
                    y: 0.2,
                    z: 0.2,
                }),
                color: rgba(0.2, 0.2, 0.2, 1.0),
            }],
            ..Default::default()
        });
    }
    let mut points = Vec::with_capacity(2 * r.edges.len());
    let mut colors = Vec::with_capacity(2 * r.edges.len());
    for &(i, j, target) in &r.edges {
        let (a, b) = (r.poses[i], r.poses[j]);
        let d = (a.position() - b.position()).norm();
        let c = error_colour((d - target) / r.scale);
        points.push(Point3 {
            x: a.x,
            y: a.y,
            z: height::EDGES,
        });
        points.push(Point3 {
            x: b.x,
            y: b.y,
            z: height::EDGES,
        });
        colors.push(c);
        colors.push(c);
    }
    entities.extend(world_scene::obstacles(t, &enc.obstacles));
    entities.extend(world_scene::target(t, r.target, enc.target_radius));
    entities.push(SceneEntity {
        timestamp: timestamp(t),
        frame_id: "world".to_owned(),
        id: "formation/edges".to_owned(),
        lines: vec![LinePrimitive {
            r#type: line_primitive::Type::LineList as i32,
            pose: pose(0.0, 0.0, 0.0, 0.0),
            thickness: 0.15,
            scale_invariant: false,
            points,
            color: rgba(1.0, 1.0, 1.0, 1.0),
            colors,
            indices: vec![],
        }],
        ..Default::default()
    });
    protobuf(
        emit,
        ch.scene,
        t,
        &SceneUpdate {
            deletions: vec![],
            entities,
        },
    );

    let mut metrics = json!({
        "time_s": t as f64 * 1e-9,
        "lyapunov": r.errors.lyapunov,
        "max_error": r.errors.max_error,
        "max_error_rel": r.errors.max_error_rel,
        "rms_error": r.errors.rms_error,
        "contacts": r.contacts,
        "clearance": r.clearance,
    });
    // Absent rather than null when not computed: the schema's number has no null.
    if let Some(shape) = r.shape_error {
        metrics["shape_error"] = json!(shape);
    }
    if let Some(d) = r.target_distance {
        metrics["target_distance"] = json!(d);
    }
    json_message(emit, ch.metrics, t, &metrics);
    let mut truth = json!({
        "tick": r.tick,
        "poses": r
            .poses
            .iter()
            .map(|p| json!({"x": p.x, "y": p.y, "heading": p.heading}))
            .collect::<Vec<_>>(),
        "turrets": r.turrets,
    });
    if let Some(target) = r.target {
        truth["target"] = json!({"x": target.x, "y": target.y});
    }
    json_message(emit, ch.ground_truth, t, &truth);
}

impl Observer for McapLogger {
    fn on_tick(&mut self, r: &TickRecord<'_>) {
        let t = r.time_ns;
        self.record_reduced(r.reduced);
        let data = TickData::from_record(r);
        if let Some(live) = &mut self.live {
            live.pace(t);
            live.set_time(t);
            // Live: encoded here, where the viewer is fed and paced.
            let mut messages = Vec::new();
            encode_tick(&self.encoder, &data, &mut |channel, time_ns, bytes| {
                messages.push((channel, time_ns, bytes));
            });
            for (channel, time_ns, bytes) in messages {
                self.send(channel, time_ns, bytes);
            }
        } else if let Some(tx) = &self.tx {
            // Encoded on the logger thread, off the control loop.
            let _ = tx.send(Record::Tick(Box::new(data)));
        }
    }

    fn on_event(&mut self, event: &Event) {
        let (tick, level, message) = match event {
            Event::Converged { tick, since_tick } => (
                *tick,
                log::Level::Info,
                format!("converged: criterion held since tick {since_tick}"),
            ),
            Event::Contact { tick, a, b } => (
                *tick,
                log::Level::Warning,
                format!("contact between robot {a} and robot {b}"),
            ),
            Event::OrderSent { tick, order } => {
                // Later `formation` records supersede earlier ones: `inspect` recomputes
                // the final errors against the formation commanded last.
                if let Some(tx) = &self.tx {
                    let _ = tx.send(Record::Metadata(mcap::records::Metadata {
                        name: "formation".to_owned(),
                        metadata: formation_metadata(&order.formation, &self.run_metadata),
                    }));
                }
                (
                    *tick,
                    log::Level::Info,
                    format!(
                        "order: hold {} (patrol {} rad/s, advance {} m/s, turrets {:?})",
                        order.formation.name(),
                        order.patrol_rate,
                        order.advance,
                        order.turret
                    ),
                )
            }
            Event::ThingContact { tick, robot, with } => (
                *tick,
                log::Level::Warning,
                format!("contact between robot {robot} and {with}"),
            ),
            Event::RobotFailed {
                tick,
                robot,
                reason,
            } => (
                *tick,
                log::Level::Error,
                format!("robot {robot} failed: {reason}"),
            ),
            Event::Destroyed {
                tick,
                robot,
                cause,
                thread_ended,
            } => (
                *tick,
                log::Level::Warning,
                format!(
                    "robot {robot} destroyed ({cause}): its hull is a wreck{}",
                    if *thread_ended {
                        ", its thread ended"
                    } else {
                        ""
                    }
                ),
            ),
            Event::SurvivorsChanged {
                tick,
                robot,
                survivors,
            } => (
                *tick,
                log::Level::Info,
                format!("robot {robot} holds alive: {survivors:?}"),
            ),
        };
        let time_ns = tick * self.dt_ns;
        let msg = Log {
            timestamp: timestamp(time_ns),
            level: level as i32,
            message,
            name: "formation".to_owned(),
            file: String::new(),
            line: 0,
        };
        self.send_protobuf(self.encoder.channels.log, time_ns, &msg);
    }
}

impl McapLogger {
    /// Once tanks are destroyed, a new `formation` record for the survivors' reduced
    /// formation, with `members` (the robot at each of its vertices), whenever it changes:
    /// `inspect` then judges the final poses of the survivors against it.
    fn record_reduced(&mut self, reduced: Option<&formation_core::survivors::Reduced>) {
        let Some(r) = reduced else { return };
        let key = (r.formation.name().to_owned(), r.members.clone());
        if self.reduced_recorded.as_ref() == Some(&key) {
            return;
        }
        if let Some(tx) = &self.tx {
            let mut metadata = formation_metadata(&r.formation, &self.run_metadata);
            metadata.insert("members".to_owned(), json!(r.members).to_string());
            let _ = tx.send(Record::Metadata(mcap::records::Metadata {
                name: "formation".to_owned(),
                metadata,
            }));
        }
        self.reduced_recorded = Some(key);
    }
}

/// The `formation` metadata record: target distances, edges and scale of `f`, plus the
/// run's constant entries.
fn formation_metadata(
    f: &formation_core::Formation,
    run: &BTreeMap<String, String>,
) -> BTreeMap<String, String> {
    let mut meta = run.clone();
    meta.insert("name".to_owned(), f.name().to_owned());
    meta.insert("robots".to_owned(), f.len().to_string());
    meta.insert("scale".to_owned(), format!("{}", f.scale()));
    meta.insert(
        "target_distances".to_owned(),
        json!(f.target_distances()).to_string(),
    );
    meta.insert("edges".to_owned(), json!(f.edges()).to_string());
    meta
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The queue to the logger thread is bounded: a writer that falls behind makes the
    /// simulation wait instead of growing memory.
    #[test]
    fn the_logger_queue_is_bounded() {
        let path =
            std::env::temp_dir().join(format!("formation-queue-{}.mcap", std::process::id()));
        let s = Scenario::new(formation_core::Formation::defensive(8.0).expect("the square"));
        let logger = McapLogger::create(&path, &s).expect("temp file");
        let capacity = logger.tx.as_ref().and_then(|tx| tx.capacity());
        assert_eq!(capacity, Some(queue_capacity(4)));
        assert!(queue_capacity(4) * messages_per_tick(4) <= QUEUE_MESSAGES);
        assert_eq!(queue_capacity(1024), 2);
        logger.finish().expect("finished");
        let _ = std::fs::remove_file(&path);
    }
}
