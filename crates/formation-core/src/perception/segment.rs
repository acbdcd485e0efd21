//! Grouping consecutive lidar returns into segments, one per object.
//!
//! Two returns belong together when the gap between them is below
//! `max(segment_gap, 4 · r · Δθ · (1 + missed))`: adjacent beams on one surface are
//! about r·Δθ apart, r·Δθ/cos(incidence) on a face seen at a grazing angle (4× covers 75°), and each dropped beam between them
//! widens the spacing. More than `max_missing_beams` consecutive misses end a segment.
//! A full-circle scan wraps: a segment crossing beam 0 is joined with the one before it.
//!
//! A face seen at a very grazing angle can still be sampled more sparsely than that, so
//! neighbouring segments are then merged when the gap between them is shorter than a hull
//! length and the merged segment still fits in `max_extent`: two distinct hulls that close
//! together would be touching.

use nalgebra::Vector2;

use super::{LidarScan, PerceptionParams};

/// Segments of returns as points in the sensor frame (m), each in beam order.
pub fn segments(scan: &LidarScan, params: &PerceptionParams) -> Vec<Vec<Vector2<f64>>> {
    let n = scan.ranges.len();
    let mut out: Vec<Vec<Vector2<f64>>> = Vec::new();
    let mut current: Vec<Vector2<f64>> = Vec::new();
    let mut missed = 0usize;
    for k in 0..n {
        let Some(r) = scan.range(k) else {
            missed += 1;
            if missed > params.max_missing_beams && !current.is_empty() {
                out.push(std::mem::take(&mut current));
            }
            continue;
        };
        let (s, c) = scan.beam_angle(k).sin_cos();
        let p = Vector2::new(r * c, r * s);
        if let Some(prev) = current.last() {
            let threshold = gap_threshold(r, scan.angle_increment, missed, params);
            if (p - prev).norm() > threshold {
                out.push(std::mem::take(&mut current));
            }
        }
        current.push(p);
        missed = 0;
    }
    if !current.is_empty() {
        out.push(current);
    }
    let mut out = merge_fragments(out, params);
    // Wrap-around: the segment before the seam continues into the first one.
    if scan.is_full_circle() && out.len() >= 2 {
        let joinable = match (out.last(), out.first()) {
            (Some(tail), Some(head)) => fragments_join(tail, head, params),
            _ => false,
        };
        if joinable {
            if let Some(mut tail) = out.pop() {
                tail.extend_from_slice(&out[0]);
                out[0] = tail;
            }
        }
    }
    out
}

/// Whether segment `b`, following `a`, is a sparsely sampled continuation of it.
fn fragments_join(a: &[Vector2<f64>], b: &[Vector2<f64>], params: &PerceptionParams) -> bool {
    match (a.first(), a.last(), b.first(), b.last()) {
        (Some(a_first), Some(a_last), Some(b_first), Some(b_last)) => {
            (b_first - a_last).norm() <= params.hull_length
                && (b_last - a_first).norm() <= params.max_extent
        }
        _ => false,
    }
}

fn merge_fragments(
    segments: Vec<Vec<Vector2<f64>>>,
    params: &PerceptionParams,
) -> Vec<Vec<Vector2<f64>>> {
    let mut merged: Vec<Vec<Vector2<f64>>> = Vec::with_capacity(segments.len());
    for seg in segments {
        if let Some(prev) = merged.last_mut() {
            if fragments_join(prev, &seg, params) {
                prev.extend_from_slice(&seg);
                continue;
            }
        }
        merged.push(seg);
    }
    merged
}

fn gap_threshold(range: f64, increment: f64, missed: usize, params: &PerceptionParams) -> f64 {
    params
        .segment_gap
        .max(4.0 * range * increment.abs() * (1 + missed) as f64)
}
