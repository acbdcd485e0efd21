//! Grouping consecutive lidar returns into segments, one per object.
//!
//! Two returns belong together when the gap between them is below
//! `max(segment_gap, 2.5 · r · Δθ · (1 + missed))`: adjacent beams on one surface are
//! about r·Δθ apart (more at grazing incidence), and each dropped beam between them
//! widens the spacing. More than `max_missing_beams` consecutive misses end a segment.
//! A full-circle scan wraps: a segment crossing beam 0 is joined with the one before it.

use nalgebra::Vector2;

use super::{LidarScan, PerceptionParams};

/// Segments of returns as points in the sensor frame (m), each in beam order.
pub fn segments(scan: &LidarScan, params: &PerceptionParams) -> Vec<Vec<Vector2<f64>>> {
    let n = scan.ranges.len();
    let mut out: Vec<Vec<Vector2<f64>>> = Vec::new();
    let mut current: Vec<Vector2<f64>> = Vec::new();
    let mut missed = 0usize;
    let mut first_segment_starts_at_zero = false;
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
        } else if out.is_empty() && k <= params.max_missing_beams {
            first_segment_starts_at_zero = true;
        }
        current.push(p);
        missed = 0;
    }
    let last_reaches_end = !current.is_empty() && missed == 0;
    if !current.is_empty() {
        out.push(current);
    }
    // Wrap-around: the segment touching the last beam continues into the first one.
    if scan.is_full_circle() && out.len() >= 2 && first_segment_starts_at_zero && last_reaches_end {
        let (Some(tail_last), Some(head_first)) =
            (out.last().and_then(|s| s.last()), out[0].first())
        else {
            return out;
        };
        let threshold = gap_threshold(head_first.norm(), scan.angle_increment, 0, params);
        if (head_first - tail_last).norm() <= threshold {
            if let Some(mut tail) = out.pop() {
                tail.extend_from_slice(&out[0]);
                out[0] = tail;
            }
        }
    }
    out
}

fn gap_threshold(range: f64, increment: f64, missed: usize, params: &PerceptionParams) -> f64 {
    params
        .segment_gap
        .max(2.5 * range * increment.abs() * (1 + missed) as f64)
}
