//! Reading a run log back: topics, schemas, counts, time span, and the final formation
//! errors recomputed from the logged ground truth. The file is walked by [`mcap_walk`],
//! which trusts nothing in it: a truncated or corrupt file still reports whatever could be
//! read, plus what went wrong and what was lost. A sound MCAP file that is not a formation
//! log gets a note, not a problem.

use std::collections::{BTreeMap, HashMap};

use formation_core::nalgebra::Vector2;
use formation_core::{Formation, metrics};
use mcap::records;
use serde::Serialize;

use crate::log::topics;
use crate::mcap_walk::{self, Visitor};

/// One topic of a log.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct TopicInfo {
    /// Topic name.
    pub topic: String,
    /// Schema name (e.g. `foxglove.LaserScan`).
    pub schema: String,
    /// Message encoding (`protobuf`, `json`).
    pub encoding: String,
    /// Messages read.
    pub messages: u64,
}

/// Formation errors recomputed from the last ground-truth message.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct FinalErrors {
    /// Tick of that message.
    pub tick: u64,
    /// V, m².
    pub lyapunov: f64,
    /// Max distance error, m.
    pub max_error: f64,
    /// Max distance error / S.
    pub max_error_rel: f64,
    /// RMS distance error, m.
    pub rms_error: f64,
    /// Label-free shape error, m.
    pub shape_error: f64,
    /// Shape error / S.
    pub shape_error_rel: f64,
    /// Distance from the centroid of the judged robots to the target's centre, m (None:
    /// the log has no target).
    pub target_distance_m: Option<f64>,
}

/// What `formation inspect` reports. Stable, snake_case.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Inspection {
    /// Every problem met: damage, truncation, loss (empty for a sound file).
    pub problems: Vec<String>,
    /// Remarks that are not problems, e.g. "not a formation log" for a sound foreign file.
    pub notes: Vec<String>,
    /// Topics in first-seen order.
    pub topics: Vec<TopicInfo>,
    /// Messages read in all.
    pub messages: u64,
    /// Chunks read whole.
    pub chunks: u64,
    /// Chunks dropped (CRC failed, damaged, over a size limit).
    pub chunks_dropped: u64,
    /// Messages seen in the dropped chunks: at least this many are lost.
    pub messages_dropped: u64,
    /// The writer finished the file (footer and end magic present).
    pub finished: bool,
    /// Earliest log time, ns.
    pub start_ns: Option<u64>,
    /// Latest log time, ns.
    pub end_ns: Option<u64>,
    /// `(end − start)` in seconds.
    pub duration_s: f64,
    /// The `formation` metadata record.
    pub formation: BTreeMap<String, String>,
    /// Final errors from the logged ground truth (None if unavailable).
    pub final_errors: Option<FinalErrors>,
}

/// Collects what `inspect` reports while the file is walked.
#[derive(Default)]
struct Collector {
    problems: Vec<String>,
    /// Channel id → (topic, schema id, encoding).
    channels: HashMap<u16, (String, u16, String)>,
    /// Schema id → name.
    schemas: HashMap<u16, String>,
    topics: Vec<TopicInfo>,
    /// Channel id → index in `topics`.
    topic_of: HashMap<u16, usize>,
    orphans: u64,
    start: Option<u64>,
    end: Option<u64>,
    last_truth: Option<serde_json::Value>,
    formation: BTreeMap<String, String>,
}

impl Visitor for Collector {
    fn schema(&mut self, header: &records::SchemaHeader, _data: &[u8]) {
        self.schemas
            .entry(header.id)
            .or_insert_with(|| header.name.clone());
    }

    fn channel(&mut self, c: &records::Channel) {
        self.channels
            .entry(c.id)
            .or_insert_with(|| (c.topic.clone(), c.schema_id, c.message_encoding.clone()));
    }

    fn message(&mut self, header: &records::MessageHeader, data: &[u8]) {
        let t = header.log_time;
        self.start = Some(self.start.map_or(t, |s| s.min(t)));
        self.end = Some(self.end.map_or(t, |e| e.max(t)));
        let index = match self.topic_of.get(&header.channel_id) {
            Some(&i) => i,
            None => {
                let Some((topic, schema, encoding)) = self.channels.get(&header.channel_id) else {
                    self.orphans += 1;
                    return;
                };
                self.topics.push(TopicInfo {
                    topic: topic.clone(),
                    schema: self.schemas.get(schema).cloned().unwrap_or_default(),
                    encoding: encoding.clone(),
                    messages: 0,
                });
                self.topic_of
                    .insert(header.channel_id, self.topics.len() - 1);
                self.topics.len() - 1
            }
        };
        let info = &mut self.topics[index];
        info.messages += 1;
        if info.topic == topics::GROUND_TRUTH {
            match serde_json::from_slice(data) {
                Ok(v) => self.last_truth = Some(v),
                Err(e) => self
                    .problems
                    .push(format!("bad {} message: {e}", topics::GROUND_TRUTH)),
            }
        }
    }

    fn metadata(&mut self, m: &records::Metadata) {
        if m.name == "formation" {
            self.formation = m.metadata.clone();
        }
    }
}

/// Inspect an MCAP file's bytes: walk it trusting nothing ([`mcap_walk`]), then, if it
/// is a formation log, recompute the final errors from its last ground truth.
pub fn inspect(bytes: &[u8]) -> Inspection {
    let mut c = Collector::default();
    let walk = mcap_walk::walk(bytes, &mut c);
    let mut problems = walk.problems;
    problems.append(&mut c.problems);
    if c.orphans > 0 {
        problems.push(format!(
            "{} messages on channels never defined: not counted",
            c.orphans
        ));
    }
    let mut notes = Vec::new();
    let final_errors = if c.formation.is_empty() {
        notes.push(
            "not a formation log (no `formation` metadata record): final errors are not recomputed"
                .to_owned(),
        );
        None
    } else {
        final_errors(c.last_truth.as_ref(), &c.formation)
            .map_err(|e| problems.push(e))
            .ok()
    };
    let duration_s = match (c.start, c.end) {
        (Some(s), Some(e)) => e.saturating_sub(s) as f64 * 1e-9,
        _ => 0.0,
    };
    Inspection {
        problems,
        notes,
        messages: c.topics.iter().map(|t| t.messages).sum(),
        topics: c.topics,
        chunks: walk.chunks,
        chunks_dropped: walk.chunks_dropped,
        messages_dropped: walk.messages_dropped,
        finished: walk.finished,
        start_ns: c.start,
        end_ns: c.end,
        duration_s,
        formation: c.formation,
        final_errors,
    }
}

fn final_errors(
    truth: Option<&serde_json::Value>,
    meta: &BTreeMap<String, String>,
) -> Result<FinalErrors, String> {
    let truth = truth.ok_or_else(|| {
        format!(
            "no {} message: final errors cannot be recomputed",
            topics::GROUND_TRUTH
        )
    })?;
    let members: Option<Vec<usize>> = meta
        .get("members")
        .map(|m| serde_json::from_str(m).map_err(|e| format!("metadata members: {e}")))
        .transpose()?;
    let label_free = meta.get("labels").is_some_and(|l| l == "free");
    recompute(
        truth,
        &formation_from_metadata(meta)?,
        members.as_deref(),
        label_free,
    )
}

/// A log's formation may have at most this many robots (rebuilding it costs O(n³)).
pub const MAX_METADATA_ROBOTS: usize = 1024;

/// Rebuild the formation from the log's metadata record.
pub fn formation_from_metadata(meta: &BTreeMap<String, String>) -> Result<Formation, String> {
    let get = |k: &str| {
        meta.get(k)
            .ok_or_else(|| format!("metadata `formation` has no `{k}`"))
    };
    let scale: f64 = get("scale")?
        .parse()
        .map_err(|e| format!("metadata scale: {e}"))?;
    let distances: Vec<Vec<f64>> = serde_json::from_str(get("target_distances")?)
        .map_err(|e| format!("metadata target_distances: {e}"))?;
    let edges: Vec<(usize, usize)> =
        serde_json::from_str(get("edges")?).map_err(|e| format!("metadata edges: {e}"))?;
    if distances.len() > MAX_METADATA_ROBOTS {
        return Err(format!(
            "metadata target_distances has {} rows, over the limit of {MAX_METADATA_ROBOTS} robots",
            distances.len()
        ));
    }
    let unit: Vec<Vec<f64>> = distances
        .iter()
        .map(|r| r.iter().map(|d| d / scale).collect())
        .collect();
    let name = meta.get("name").cloned().unwrap_or_default();
    Formation::from_distances(name, &unit, scale)
        .and_then(|f| f.with_edges(&edges))
        .map_err(|e| format!("metadata formation: {e}"))
}

/// Final errors of `f` over the ground-truth poses; with `members` (a damaged run's
/// reduced formation), vertex k is the pose of robot `members[k]`; `label_free`: under
/// the labelling with the smallest max error (the run's `[convergence] labels = "free"`).
fn recompute(
    truth: &serde_json::Value,
    f: &Formation,
    members: Option<&[usize]>,
    label_free: bool,
) -> Result<FinalErrors, String> {
    let tick = truth["tick"].as_u64().ok_or("ground truth without tick")?;
    let poses = truth["poses"]
        .as_array()
        .ok_or("ground truth without poses")?;
    let positions: Vec<Vector2<f64>> = poses
        .iter()
        .map(|p| {
            // `{"x", "y", "heading"}` objects; logs written before the schema fix hold
            // `[x, y, heading]` arrays, still read.
            let coord = |key: &str, index: usize| {
                p.get(key)
                    .or_else(|| p.get(index))
                    .and_then(serde_json::Value::as_f64)
                    .unwrap_or(f64::NAN)
            };
            Vector2::new(coord("x", 0), coord("y", 1))
        })
        .collect();
    let positions = match members {
        Some(m) => m
            .iter()
            .map(|&k| {
                positions.get(k).copied().ok_or_else(|| {
                    format!(
                        "metadata members names robot {k}; the log has {} poses",
                        positions.len()
                    )
                })
            })
            .collect::<Result<Vec<_>, String>>()?,
        None => positions,
    };
    if positions.len() != f.len() {
        return Err(format!(
            "ground truth has {} poses for {} robots",
            positions.len(),
            f.len()
        ));
    }
    let e = if label_free {
        metrics::label_free_distance_errors(f, &positions)
    } else {
        metrics::distance_errors(f, &positions)
    };
    let shape = metrics::shape_error(f, &positions);
    Ok(FinalErrors {
        tick,
        lyapunov: e.lyapunov,
        max_error: e.max_error,
        max_error_rel: e.max_error_rel,
        rms_error: e.rms_error,
        shape_error: shape,
        shape_error_rel: shape / f.scale(),
        target_distance_m: truth["target"]["x"]
            .as_f64()
            .zip(truth["target"]["y"].as_f64())
            .map(|(x, y)| {
                let centre = positions.iter().sum::<Vector2<f64>>() / positions.len() as f64;
                (Vector2::new(x, y) - centre).norm()
            }),
    })
}
