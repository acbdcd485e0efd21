//! Lidar perception: a scan of ranges → segments of consecutive returns → detections of
//! peer hulls with their centre and extent in the body frame.
//!
//! The returns lie on the visible faces of a hull, so the centre is *behind* them: it is
//! estimated by fitting a rectangle of the known hull size to the returns ([`hull_fit`]),
//! not by taking the nearest point.
//!
//! [`detect`] takes every segment of a hull's count and extent for a hull; [`perceive`]
//! ([`classify`]) also tells hulls from the target and from obstacles by shape.

pub mod classify;
pub mod hull_fit;
pub mod segment;

pub use classify::{Perceived, TargetSighting, perceive};

use nalgebra::Vector2;

use crate::FormationError;

/// One lidar revolution, in the sensor frame (like ROS/Foxglove `LaserScan`).
#[derive(Debug, Clone, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct LidarScan {
    /// Angle of beam 0 in the sensor frame, rad (counter-clockwise from the sensor's x).
    pub angle_min: f64,
    /// Angle between consecutive beams, rad (> 0).
    pub angle_increment: f64,
    /// Largest range the sensor reports, m.
    pub range_max: f64,
    /// One range per beam, m; NaN or +∞ means "no return".
    pub ranges: Vec<f64>,
}

impl LidarScan {
    /// Angle of beam `k` in the sensor frame, rad.
    pub fn beam_angle(&self, k: usize) -> f64 {
        self.angle_min + k as f64 * self.angle_increment
    }

    /// The range of beam `k` if it returned (finite, positive, within `range_max`).
    pub fn range(&self, k: usize) -> Option<f64> {
        self.ranges
            .get(k)
            .copied()
            .filter(|r| r.is_finite() && *r > 0.0 && *r <= self.range_max)
    }

    /// Whether the beams cover a full circle, so that the last beam neighbours the first.
    pub fn is_full_circle(&self) -> bool {
        let span = self.angle_increment * self.ranges.len() as f64;
        (span - std::f64::consts::TAU).abs() < 0.5 * self.angle_increment
    }
}

/// Where the lidar sits on the hull.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Mount {
    /// Sensor origin in the body frame, m.
    pub x: f64,
    /// Sensor origin in the body frame, m.
    pub y: f64,
    /// Sensor x axis relative to the body x axis, rad.
    pub yaw: f64,
}

impl Mount {
    /// A point in the sensor frame, expressed in the body frame.
    pub fn body_from_sensor(&self, p_in_sensor: Vector2<f64>) -> Vector2<f64> {
        let (s, c) = self.yaw.sin_cos();
        Vector2::new(
            self.x + c * p_in_sensor.x - s * p_in_sensor.y,
            self.y + s * p_in_sensor.x + c * p_in_sensor.y,
        )
    }
}

/// Perception settings. SI units.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct PerceptionParams {
    /// Peer hull length (along its axis), m: all tanks are assumed to be the same model.
    pub hull_length: f64,
    /// Peer hull width, m.
    pub hull_width: f64,
    /// Smallest gap between consecutive returns that always splits a segment, m. The
    /// actual threshold grows with range and with dropped beams ([`segment`]).
    pub segment_gap: f64,
    /// Consecutive "no return" beams tolerated inside one segment (dropout).
    pub max_missing_beams: usize,
    /// Segments with fewer returns are rejected.
    pub min_returns: usize,
    /// Segments spanning more than this (end to end) are rejected as not a hull, m.
    pub max_extent: f64,
    /// Where the lidar sits on the observer's hull.
    pub mount: Mount,
    /// Radius of the target's circle, m; None: no target is expected, and [`perceive`]
    /// reports none.
    pub target_radius: Option<f64>,
    /// Largest RMS distance of a segment's returns to the hull rectangle or the target
    /// circle for [`perceive`] to take it for that shape, m (a few range-noise σ).
    pub fit_tolerance: f64,
    /// Whether the world may hold obstacles. A robot that expects neither obstacles nor a
    /// target takes every segment of hull size for a hull ([`detect`], with which every
    /// result in a world of tanks only was measured); otherwise it tells hulls, the
    /// target and obstacles apart ([`perceive`]).
    pub expect_obstacles: bool,
}

impl Default for PerceptionParams {
    fn default() -> Self {
        Self {
            hull_length: 2.4,
            hull_width: 1.4,
            segment_gap: 0.5,
            max_missing_beams: 2,
            min_returns: 2,
            max_extent: 3.3,
            mount: Mount::default(),
            target_radius: None,
            fit_tolerance: 0.1,
            expect_obstacles: false,
        }
    }
}

impl PerceptionParams {
    /// Check every field, naming the first bad one.
    pub fn validate(&self) -> Result<(), FormationError> {
        crate::law::positive("perception.hull_length", self.hull_length)?;
        crate::law::positive("perception.hull_width", self.hull_width)?;
        crate::law::positive("perception.segment_gap", self.segment_gap)?;
        crate::law::positive("perception.max_extent", self.max_extent)?;
        crate::law::positive("perception.fit_tolerance", self.fit_tolerance)?;
        if let Some(r) = self.target_radius {
            crate::law::positive("perception.target_radius", r)?;
        }
        if self.min_returns == 0 {
            return Err(FormationError::BadParameter {
                field: "perception.min_returns",
                value: 0.0,
                reason: "must be at least 1",
            });
        }
        Ok(())
    }
}

/// A hull seen in one scan.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Detection {
    /// Estimated hull centre in the observer's body frame, m.
    pub centre_in_body: Vector2<f64>,
    /// Estimated hull axis direction in the body frame, rad, modulo π.
    pub hull_yaw_in_body: f64,
    /// Distance between the first and last return of the segment, m.
    pub extent: f64,
    /// Shortest return of the segment, m.
    pub nearest_range: f64,
    /// Returns in the segment.
    pub returns: usize,
}

impl Detection {
    /// Distance from the observer's body origin to the estimated centre, m.
    pub fn range(&self) -> f64 {
        self.centre_in_body.norm()
    }

    /// Bearing of the estimated centre in the body frame, rad in (−π, π].
    pub fn bearing(&self) -> f64 {
        self.centre_in_body.y.atan2(self.centre_in_body.x)
    }
}

/// All hull detections in a scan, in beam order.
pub fn detect(scan: &LidarScan, params: &PerceptionParams) -> Vec<Detection> {
    segment::segments(scan, params)
        .into_iter()
        .filter_map(|points_in_sensor| {
            hull_detection(&points_in_sensor, scan.angle_increment, params).map(|(d, _)| d)
        })
        .collect()
}

/// The hull detection one segment makes (with the rectangle fitted in the sensor frame),
/// if it is one by count and extent.
pub(crate) fn hull_detection(
    points_in_sensor: &[Vector2<f64>],
    angle_increment: f64,
    params: &PerceptionParams,
) -> Option<(Detection, hull_fit::HullFit)> {
    if points_in_sensor.len() < params.min_returns {
        return None;
    }
    let (first, last) = (points_in_sensor.first()?, points_in_sensor.last()?);
    let extent = (last - first).norm();
    if extent > params.max_extent {
        return None;
    }
    let nearest_range = points_in_sensor
        .iter()
        .map(|p| p.norm())
        .fold(f64::INFINITY, f64::min);
    let mean_range =
        points_in_sensor.iter().map(|p| p.norm()).sum::<f64>() / points_in_sensor.len() as f64;
    let beam_spacing = mean_range * angle_increment.abs();
    let fit = hull_fit::fit(
        points_in_sensor,
        params.hull_length,
        params.hull_width,
        beam_spacing,
    );
    let detection = Detection {
        centre_in_body: params.mount.body_from_sensor(fit.centre),
        hull_yaw_in_body: (fit.yaw + params.mount.yaw).rem_euclid(std::f64::consts::PI),
        extent,
        nearest_range,
        returns: points_in_sensor.len(),
    };
    Some((detection, fit))
}
