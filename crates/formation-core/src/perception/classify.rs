//! Telling apart, in one scan, the tank hulls, the target and everything else.
//!
//! Each segment of returns ([`segment`](super::segment)) is judged by its shape against
//! the two shapes a robot knows:
//!
//! - **target** (only when [`PerceptionParams::target_radius`] is set): at least 3
//!   returns, an extent of at most the target's diameter plus two beam spacings, and a
//!   circle of the known radius fitted to them ([`fit_circle`]) with an RMS residual of
//!   at most [`PerceptionParams::fit_tolerance`], the circle's centre behind the returns;
//! - **hull**: what [`detect`](super::detect) accepts (at least `min_returns` returns,
//!   an extent of at most `max_extent`) *and* whose returns lie on the boundary of the
//!   fitted hull rectangle with an RMS distance of at most `fit_tolerance`;
//! - **obstacle**: every other return, single returns included (a wall seen at a grazing
//!   angle breaks into sparse returns, and the safety barrier needs them all).
//!
//! A segment that passes both the target and the hull test goes to the shape it fits
//! better. A tank is a hull here exactly when `detect` finds it and its returns fit the
//! rectangle within the tolerance, which a whole or partly hidden hull does up to noise:
//! with no obstacle or target in view, [`perceive`]'s hulls are `detect`'s (two hulls
//! touching, seen as one segment, are the exception: `detect` reports one wrong hull,
//! `perceive` reports obstacle returns).
//!
//! What a scan cannot tell apart, this cannot either: a box the size of a hull *is* a
//! hull to a lidar, and a small face far away (fewer returns than it takes to see its
//! shape) fits anything. Scenarios keep obstacles clearly larger than a hull and off the
//! target's radius for that reason (see `formation-sim`'s `obstacles`).

use nalgebra::Vector2;

use super::{Detection, LidarScan, PerceptionParams, hull_detection, segment};

/// What one scan shows, in the observer's body frame.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Perceived {
    /// Tank hulls, in beam order (as [`detect`](super::detect) gives them).
    pub hulls: Vec<Detection>,
    /// The target, if a segment fits it (the best fit when several do).
    pub target: Option<TargetSighting>,
    /// Returns that are neither a hull nor the target, body frame, m, in beam order.
    pub obstacles: Vec<Vector2<f64>>,
}

/// The target seen in one scan.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TargetSighting {
    /// Estimated centre of the target's circle in the observer's body frame, m.
    pub centre_in_body: Vector2<f64>,
    /// Distance from the body origin to that centre, m.
    pub range: f64,
    /// Bearing of that centre in the body frame, rad in (−π, π].
    pub bearing: f64,
    /// RMS distance of the returns to the fitted circle, m.
    pub residual: f64,
    /// Returns on it.
    pub returns: usize,
}

/// Hulls, target and obstacle returns of one scan (see the module notes).
pub fn perceive(scan: &LidarScan, params: &PerceptionParams) -> Perceived {
    let mut out = Perceived::default();
    let mut best_target: Option<(f64, TargetSighting)> = None;
    for points_in_sensor in segment::segments(scan, params) {
        let spacing = beam_spacing(&points_in_sensor, scan.angle_increment);
        let hull = hull_detection(&points_in_sensor, scan.angle_increment, params)
            .map(|(d, fit)| {
                let rms = boundary_rms(&points_in_sensor, &fit, params);
                (d, rms)
            })
            .filter(|(_, rms)| *rms <= params.fit_tolerance);
        let target = params
            .target_radius
            .and_then(|r| target_fit(&points_in_sensor, r, spacing, params));
        match (hull, target) {
            (Some((_, hull_rms)), Some((c, rms))) if rms < hull_rms => {
                keep_best(&mut best_target, sighting(c, rms, &points_in_sensor, params));
            }
            (Some((d, _)), _) => out.hulls.push(d),
            (None, Some((c, rms))) => {
                keep_best(&mut best_target, sighting(c, rms, &points_in_sensor, params));
            }
            (None, None) => out.obstacles.extend(
                points_in_sensor
                    .iter()
                    .map(|p| params.mount.body_from_sensor(*p)),
            ),
        }
    }
    out.target = best_target.map(|(_, s)| s);
    out
}

fn keep_best(best: &mut Option<(f64, TargetSighting)>, s: TargetSighting) {
    if best.is_none_or(|(rms, _)| s.residual < rms) {
        *best = Some((s.residual, s));
    }
}

fn sighting(
    centre_in_sensor: Vector2<f64>,
    residual: f64,
    points: &[Vector2<f64>],
    params: &PerceptionParams,
) -> TargetSighting {
    let c = params.mount.body_from_sensor(centre_in_sensor);
    TargetSighting {
        centre_in_body: c,
        range: c.norm(),
        bearing: c.y.atan2(c.x),
        residual,
        returns: points.len(),
    }
}

/// Mean range × angle increment: the distance between neighbouring beams there, m.
fn beam_spacing(points: &[Vector2<f64>], increment: f64) -> f64 {
    let mean = points.iter().map(|p| p.norm()).sum::<f64>() / points.len().max(1) as f64;
    mean * increment.abs()
}

/// The circle of radius `radius` that the segment fits, and its RMS residual, if the
/// segment could be the target (see the module notes).
fn target_fit(
    points: &[Vector2<f64>],
    radius: f64,
    spacing: f64,
    params: &PerceptionParams,
) -> Option<(Vector2<f64>, f64)> {
    let (first, last) = (points.first()?, points.last()?);
    if points.len() < 3 || (last - first).norm() > 2.0 * radius + 2.0 * spacing {
        return None;
    }
    let (centre, rms) = fit_circle(points, radius)?;
    let nearest = points.iter().map(|p| p.norm()).fold(f64::INFINITY, f64::min);
    (rms <= params.fit_tolerance && centre.norm() > nearest).then_some((centre, rms))
}

/// Least-squares centre of a circle of known `radius` through `points` (sensor frame,
/// sensor at the origin, points on the side of the circle facing it), and the RMS of
/// `|p − c| − radius`. Gauss–Newton from the centroid pushed away from the sensor;
/// None when the points are degenerate (fewer than 2, or the step does not settle).
pub fn fit_circle(points: &[Vector2<f64>], radius: f64) -> Option<(Vector2<f64>, f64)> {
    if points.len() < 2 || !(radius > 0.0) {
        return None;
    }
    let m = points.iter().sum::<Vector2<f64>>() / points.len() as f64;
    let away = m / m.norm().max(1e-12);
    // The centroid of an arc of half-angle α sits R(1 − sin α / α) in front of the
    // circle's edge: at most R·(1 − 2/π) ≈ 0.36 R for a half circle; start halfway.
    let mut c = m + away * (radius * 0.75);
    for _ in 0..20 {
        let (mut jtj, mut jtr) = (nalgebra::Matrix2::<f64>::zeros(), Vector2::zeros());
        for p in points {
            let d = c - p;
            let n = d.norm();
            if n < 1e-9 {
                continue;
            }
            let j = d / n;
            let r = n - radius;
            jtj += j * j.transpose();
            jtr += j * r;
        }
        let step = jtj.try_inverse().map(|inv| inv * jtr)?;
        c -= step;
        if !c.x.is_finite() || !c.y.is_finite() {
            return None;
        }
        if step.norm() < 1e-7 {
            break;
        }
    }
    let ss: f64 = points
        .iter()
        .map(|p| {
            let r = (p - c).norm() - radius;
            r * r
        })
        .sum();
    Some((c, (ss / points.len() as f64).sqrt()))
}

/// RMS distance of the returns to the boundary of the fitted hull rectangle, m (the
/// free-space term of the fit's own cost left out: a partly hidden hull is still a hull).
fn boundary_rms(
    points: &[Vector2<f64>],
    fit: &super::hull_fit::HullFit,
    params: &PerceptionParams,
) -> f64 {
    let (s, c) = fit.yaw.sin_cos();
    let (e1, e2) = (Vector2::new(c, s), Vector2::new(-s, c));
    let (ha, hb) = (0.5 * params.hull_length, 0.5 * params.hull_width);
    let ss: f64 = points
        .iter()
        .map(|p| {
            let q = p - fit.centre;
            let dx = q.dot(&e1).abs() - ha;
            let dy = q.dot(&e2).abs() - hb;
            if dx > 0.0 || dy > 0.0 {
                let (ox, oy) = (dx.max(0.0), dy.max(0.0));
                ox * ox + oy * oy
            } else {
                let inside = dx.max(dy);
                inside * inside
            }
        })
        .sum();
    (ss / points.len().max(1) as f64).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fit_circle_recovers_the_centre_of_an_exact_arc() {
        let c = Vector2::new(10.0, 3.0);
        let towards_sensor = (-c).normalize();
        let base = towards_sensor.y.atan2(towards_sensor.x);
        let points: Vec<_> = (-5..=5)
            .map(|k| {
                let a = base + k as f64 * 0.15;
                c + Vector2::new(a.cos(), a.sin())
            })
            .collect();
        let (fit, rms) = fit_circle(&points, 1.0).expect("fits");
        assert!((fit - c).norm() < 1e-6, "{fit:?}");
        assert!(rms < 1e-9);
    }
}
