//! Reading a run log back: topics, schemas, counts, time span, and the final formation
//! errors recomputed from the logged ground truth. CRCs are checked; a truncated or
//! corrupt file still reports whatever could be read, plus what went wrong.

use std::collections::BTreeMap;

use formation_core::nalgebra::Vector2;
use formation_core::{Formation, metrics};
use mcap::read::Options;
use serde::Serialize;

use crate::log::topics;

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
}

/// What `formation inspect` reports. Stable, snake_case.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Inspection {
    /// Every problem met (empty for a sound file).
    pub problems: Vec<String>,
    /// Topics in first-seen order.
    pub topics: Vec<TopicInfo>,
    /// Messages read in all.
    pub messages: u64,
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

/// Inspect an MCAP file's bytes.
pub fn inspect(bytes: &[u8]) -> Inspection {
    let mut problems = Vec::new();
    let mut topics_seen: Vec<TopicInfo> = Vec::new();
    let (mut start, mut end, mut count) = (None::<u64>, None::<u64>, 0u64);
    let mut last_truth: Option<serde_json::Value> = None;
    let mut formation = BTreeMap::new();

    if bytes.len() < 8 || &bytes[..8] != mcap::MAGIC {
        problems.push("not an MCAP file (bad magic at the start)".to_owned());
        return Inspection {
            problems,
            topics: vec![],
            messages: 0,
            start_ns: None,
            end_ns: None,
            duration_s: 0.0,
            formation,
            final_errors: None,
        };
    }
    if bytes.len() < 16 || &bytes[bytes.len() - 8..] != mcap::MAGIC {
        problems.push("file is truncated: no end magic (the writer did not finish; complete chunks are still read)".to_owned());
    }
    // Metadata records sit outside chunks.
    match mcap::read::LinearReader::new_with_options(bytes, Options::IgnoreEndMagic.into()) {
        Ok(reader) => {
            for record in reader {
                match record {
                    Ok(mcap::records::Record::Metadata(m)) if m.name == "formation" => {
                        formation = m.metadata
                    }
                    Ok(_) => {}
                    Err(e) => {
                        problems.push(format!("record scan stopped: {e}"));
                        break;
                    }
                }
            }
        }
        Err(e) => problems.push(format!("cannot read records: {e}")),
    }
    match mcap::MessageStream::new_with_options(
        bytes,
        Options::IgnoreEndMagic | Options::ValidateChunkCrcs,
    ) {
        Ok(stream) => {
            for message in stream {
                let message = match message {
                    Ok(m) => m,
                    Err(e) => {
                        problems.push(format!(
                            "message stream stopped after {count} messages: {e}"
                        ));
                        break;
                    }
                };
                count += 1;
                start = Some(start.map_or(message.log_time, |s| s.min(message.log_time)));
                end = Some(end.map_or(message.log_time, |e| e.max(message.log_time)));
                let topic = &message.channel.topic;
                match topics_seen.iter_mut().find(|t| &t.topic == topic) {
                    Some(t) => t.messages += 1,
                    None => topics_seen.push(TopicInfo {
                        topic: topic.clone(),
                        schema: message
                            .channel
                            .schema
                            .as_ref()
                            .map_or_else(String::new, |s| s.name.clone()),
                        encoding: message.channel.message_encoding.clone(),
                        messages: 1,
                    }),
                }
                if topic == topics::GROUND_TRUTH {
                    match serde_json::from_slice(&message.data) {
                        Ok(v) => last_truth = Some(v),
                        Err(e) => {
                            problems.push(format!("bad {} message: {e}", topics::GROUND_TRUTH))
                        }
                    }
                }
            }
        }
        Err(e) => problems.push(format!("cannot read messages: {e}")),
    }
    let final_errors = match (last_truth, formation_from_metadata(&formation)) {
        (Some(truth), Ok(f)) => recompute(&truth, &f).map_err(|e| problems.push(e)).ok(),
        (None, _) => {
            problems.push(format!(
                "no {} message: final errors cannot be recomputed",
                topics::GROUND_TRUTH
            ));
            None
        }
        (_, Err(e)) => {
            problems.push(e);
            None
        }
    };
    let duration_s = match (start, end) {
        (Some(s), Some(e)) => (e - s) as f64 * 1e-9,
        _ => 0.0,
    };
    Inspection {
        problems,
        topics: topics_seen,
        messages: count,
        start_ns: start,
        end_ns: end,
        duration_s,
        formation,
        final_errors,
    }
}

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
    let unit: Vec<Vec<f64>> = distances
        .iter()
        .map(|r| r.iter().map(|d| d / scale).collect())
        .collect();
    let name = meta.get("name").cloned().unwrap_or_default();
    Formation::from_distances(name, &unit, scale)
        .and_then(|f| f.with_edges(&edges))
        .map_err(|e| format!("metadata formation: {e}"))
}

fn recompute(truth: &serde_json::Value, f: &Formation) -> Result<FinalErrors, String> {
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
    if positions.len() != f.len() {
        return Err(format!(
            "ground truth has {} poses for {} robots",
            positions.len(),
            f.len()
        ));
    }
    let e = metrics::distance_errors(f, &positions);
    let shape = metrics::shape_error(f, &positions);
    Ok(FinalErrors {
        tick,
        lyapunov: e.lyapunov,
        max_error: e.max_error,
        max_error_rel: e.max_error_rel,
        rms_error: e.rms_error,
        shape_error: shape,
        shape_error_rel: shape / f.scale(),
    })
}
