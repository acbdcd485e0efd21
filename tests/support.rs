//! Shared helpers for the integration tests: synthetic scans and ground-truth views.

use formation_core::{
    law::NeighbourView,
    nalgebra::{Rotation2, Vector2},
    perception::LidarScan,
};

/// Every other robot as robot `me` sees it, given world positions and `me`'s heading.
pub fn views(positions: &[Vector2<f64>], heading: f64, me: usize) -> Vec<NeighbourView> {
    let body_from_world = Rotation2::new(-heading);
    positions
        .iter()
        .enumerate()
        .filter(|&(j, _)| j != me)
        .map(|(id, p)| NeighbourView {
            id,
            position_in_body: body_from_world * (p - positions[me]),
        })
        .collect()
}

/// An axis-aligned-in-its-own-frame rectangle hull: centre, yaw, length, width.
#[derive(Debug, Clone, Copy)]
pub struct Hull {
    /// Centre in the sensor frame, m.
    pub centre: Vector2<f64>,
    /// Yaw of the length axis, rad.
    pub yaw: f64,
    /// Length, m.
    pub length: f64,
    /// Width, m.
    pub width: f64,
}

/// Exact ray/rectangle distance (slab method), or None.
pub fn ray_hits(hull: &Hull, angle: f64) -> Option<f64> {
    let dir = Rotation2::new(-hull.yaw) * Vector2::new(angle.cos(), angle.sin());
    let origin = Rotation2::new(-hull.yaw) * (-hull.centre);
    let half = [hull.length / 2.0, hull.width / 2.0];
    let (mut t0, mut t1) = (0.0_f64, f64::INFINITY);
    for axis in 0..2 {
        let (o, d) = (origin[axis], dir[axis]);
        if d.abs() < 1e-12 {
            if o.abs() > half[axis] {
                return None;
            }
        } else {
            let (a, b) = ((-half[axis] - o) / d, (half[axis] - o) / d);
            t0 = t0.max(a.min(b));
            t1 = t1.min(a.max(b));
        }
    }
    (t0 <= t1 && t0 > 0.0).then_some(t0)
}

/// A full-circle scan of `hulls` with `beams` beams; `noise(k)` is added to beam k.
pub fn synthetic_scan(
    hulls: &[Hull],
    beams: usize,
    range_max: f64,
    noise: impl Fn(usize) -> f64,
) -> LidarScan {
    let increment = std::f64::consts::TAU / beams as f64;
    let angle_min = -std::f64::consts::PI;
    let ranges = (0..beams)
        .map(|k| {
            let a = angle_min + k as f64 * increment;
            hulls
                .iter()
                .filter_map(|h| ray_hits(h, a))
                .fold(None, |m: Option<f64>, t| Some(m.map_or(t, |m| m.min(t))))
                .filter(|t| *t <= range_max)
                .map_or(f64::INFINITY, |t| t + noise(k))
        })
        .collect();
    LidarScan {
        angle_min,
        angle_increment: increment,
        range_max,
        ranges,
    }
}

/// The heading of a team over time: the best rotation (2-D Procrustes, labels kept) of a
/// reference shape onto each configuration, unwrapped across ±π.
#[derive(Debug, Clone, Default)]
pub struct HeadingTracker {
    /// The reference shape, centred.
    reference: Vec<Vector2<f64>>,
    /// Heading at each pushed configuration, rad.
    pub headings: Vec<f64>,
}

impl HeadingTracker {
    /// Track against `reference` (any placement; it is centred here). Empty: the first
    /// configuration pushed becomes the reference.
    pub fn new(reference: &[Vector2<f64>]) -> Self {
        let c = reference.iter().sum::<Vector2<f64>>() / reference.len().max(1) as f64;
        Self {
            reference: reference.iter().map(|q| q - c).collect(),
            headings: Vec::new(),
        }
    }

    /// Add one configuration; returns its centroid.
    pub fn push(&mut self, positions: &[Vector2<f64>]) -> Vector2<f64> {
        let c = positions.iter().sum::<Vector2<f64>>() / positions.len().max(1) as f64;
        if self.reference.is_empty() {
            self.reference = positions.iter().map(|p| p - c).collect();
        }
        let (dot, cross) =
            self.reference
                .iter()
                .zip(positions)
                .fold((0.0, 0.0), |(d, x), (q, p)| {
                    let v = p - c;
                    (d + q.dot(&v), x + q.perp(&v))
                });
        let angle = cross.atan2(dot);
        let unwrapped = match self.headings.last() {
            None => angle,
            Some(&last) => last + formation_sim::world::wrap_angle(angle - last),
        };
        self.headings.push(unwrapped);
        c
    }
}
