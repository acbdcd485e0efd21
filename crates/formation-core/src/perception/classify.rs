//! Telling apart, in one scan, the tank hulls, the target and everything else.
//!
//! Each segment of returns ([`segment`]) is judged by its shape against
//! the two shapes a robot knows:
//!
//! - **target** (only when [`PerceptionParams::target_radius`] is set): at least 3
//!   returns, an extent of at most the target's diameter plus two beam spacings, a
//!   circle of the known radius fitted to them ([`fit_circle`]) with an RMS residual of
//!   at most half [`PerceptionParams::fit_tolerance`], the circle's centre behind the
//!   returns, and (from 10 returns on) a free circle's radius within 0.25 m of the known;
//! - **hull**: what [`detect`](super::detect) accepts (at least `min_returns` returns,
//!   an extent of at most `max_extent`) *and* whose returns lie on one straight face no
//!   longer than a hull, or two perpendicular faces no longer than a hull's sides, with
//!   an RMS distance of at most `fit_tolerance`, *and* that no free circle that bulges
//!   clearly fits better ([`free_circle`]: a cylinder's arc),
//!   *and*, when nothing nearer hides either end, at least about a hull's width across
//!   the line of sight (free space: a thin wall seen end-on is not a hull);
//! - **obstacle**: every other return, single returns included (a wall seen at a grazing
//!   angle breaks into sparse returns, and the safety barrier needs them all).
//!
//! The target's circle is taken only for a segment of which enough is in view: at least
//! the target's radius across the line of sight, and, when nothing nearer hides either
//! end, the circle's whole silhouette (the chord between its tangent points, measured as
//! a hull's width is). A short piece of a larger cylinder seen past a nearer obstacle
//! fits any circle; it is an obstacle. (Allowing the radius two beam spacings, so that a
//! far target seen with three returns is not missed when one drops out, let such pieces
//! through at range: in `assault`, seeds 0, 13 and 67 then stopped short on them.)
//!
//! A segment that passes both the target and the hull test is the target unless the
//! hull faces fit it clearly better (the circle's residual over 1.5 × theirs): the
//! target's test is the stricter (a known radius, checked against the arc's own), and
//! a small arc fits two faces about as well as its circle. A tank is a hull here exactly when `detect` finds it and its returns fit the
//! faces within the tolerance, which a whole or partly hidden hull does up to noise:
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
    let segments = segment::segments(scan, params)
        .into_iter()
        .map(|s| {
            let ordered = in_bearing_order(&s);
            (s, ordered)
        })
        .collect();
    for (points_in_sensor, ordered) in join_sparse(segments, scan, params) {
        let spacing = beam_spacing(&points_in_sensor, scan.angle_increment);
        // The detection itself is made exactly as `detect` makes it (same points, same
        // order); the shape tests read the returns in bearing order.
        let hull = hull_detection(&points_in_sensor, scan.angle_increment, params)
            .and_then(|(d, _)| rectilinear_residual(&ordered, params).map(|rms| (d, rms)))
            .filter(|(_, rms)| *rms <= params.fit_tolerance)
            .filter(|(_, rms)| !curved(&ordered, *rms, params))
            .filter(|_| wide_enough(&ordered, scan, params, params.hull_width));
        // The target's circle, and whether enough of the segment is in view to be the
        // target rather than a piece of a larger cylinder.
        let target = params.target_radius.and_then(|r| {
            target_fit(&ordered, r, spacing, params).map(|(centre, rms)| {
                // The circle's silhouette: the chord between its tangent points.
                let d = centre.norm().max(r);
                let silhouette = 2.0 * r * (1.0 - (r / d).powi(2)).sqrt();
                let in_view =
                    span_across(&ordered) >= r && wide_enough(&ordered, scan, params, silhouette);
                (centre, rms, in_view)
            })
        });
        match (hull, target) {
            (Some((_, hull_rms)), Some((c, rms, in_view))) if rms < 1.5 * hull_rms => {
                if in_view {
                    keep_best(
                        &mut best_target,
                        sighting(c, rms, &points_in_sensor, params),
                    );
                } else {
                    out.obstacles.extend(
                        points_in_sensor
                            .iter()
                            .map(|p| params.mount.body_from_sensor(*p)),
                    );
                }
            }
            (Some((d, _)), _) => out.hulls.push(d),
            (None, Some((c, rms, true))) => {
                keep_best(
                    &mut best_target,
                    sighting(c, rms, &points_in_sensor, params),
                );
            }
            (None, _) => out.obstacles.extend(
                points_in_sensor
                    .iter()
                    .map(|p| params.mount.body_from_sensor(*p)),
            ),
        }
    }
    out.target = best_target.map(|(_, s)| s);
    out
}

/// Free space: a hull's silhouette is at least its width across the line of sight (the
/// target's, the chord between its tangent points), so a segment that nothing nearer hides at either end (the
/// beams just beyond its first and last returns, up to `max_missing_beams + 1` of them,
/// see nothing nearer than its nearest return) must span `width`, short by at most a
/// beam spacing at each end and `fit_tolerance`. A thin wall or a small face seen whole
/// is not a hull; a short arc seen whole is no target (a piece of a larger cylinder).
fn wide_enough(
    points: &[Vector2<f64>],
    scan: &LidarScan,
    params: &PerceptionParams,
    width: f64,
) -> bool {
    let (Some(first), Some(last)) = (points.first(), points.last()) else {
        return true;
    };
    let n = scan.ranges.len() as i64;
    let nearest = points
        .iter()
        .map(|p| p.norm())
        .fold(f64::INFINITY, f64::min);
    let beam_of = |p: &Vector2<f64>| {
        ((p.y.atan2(p.x) - scan.angle_min) / scan.angle_increment)
            .round()
            .rem_euclid(std::f64::consts::TAU / scan.angle_increment) as i64
    };
    let hidden_beyond = |k: i64, step: i64| {
        (1..=params.max_missing_beams as i64 + 1).any(|d| {
            let j = k + step * d;
            let j = if scan.is_full_circle() {
                j.rem_euclid(n)
            } else if j < 0 || j >= n {
                return true; // the edge of the field of view hides what is beyond
            } else {
                j
            };
            scan.range(j as usize).is_some_and(|r| r < nearest)
        })
    };
    if hidden_beyond(beam_of(first), -1) || hidden_beyond(beam_of(last), 1) {
        return true;
    }
    let span = span_across(points);
    let spacing =
        beam_spacing(points, scan.angle_increment) * (1 + params.max_missing_beams) as f64;
    span + 2.0 * spacing >= width - params.fit_tolerance
}

/// How far a segment's first and last returns (bearing order) lie apart across the line
/// of sight to its mean, m.
fn span_across(points: &[Vector2<f64>]) -> f64 {
    let (Some(first), Some(last)) = (points.first(), points.last()) else {
        return 0.0;
    };
    let m = points.iter().sum::<Vector2<f64>>();
    let across = Vector2::new(-m.y, m.x) / m.norm().max(1e-12);
    (last - first).dot(&across).abs()
}

/// A segment's returns sorted by bearing about the segment's own mean bearing (the
/// segmenter joins the pieces on either side of the scan's seam, or fragments, in list
/// order, which is not always the order along the surface).
fn in_bearing_order(points: &[Vector2<f64>]) -> Vec<Vector2<f64>> {
    let m = points.iter().sum::<Vector2<f64>>();
    let about = m.y.atan2(m.x);
    let mut keyed: Vec<(f64, Vector2<f64>)> = points
        .iter()
        .map(|p| {
            let a = p.y.atan2(p.x) - about;
            let a =
                (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
            (a, *p)
        })
        .collect();
    keyed.sort_by(|a, b| a.0.total_cmp(&b.0));
    keyed.into_iter().map(|(_, p)| p).collect()
}

/// A segment as the segmenter gave it, and its returns in bearing order.
type Piece = (Vec<Vector2<f64>>, Vec<Vector2<f64>>);

/// A sparse piece joined to the surface it continues, for the shape tests (a long face
/// seen at a grazing angle breaks where its returns grow further apart than the
/// segmenter allows, and a short piece of it can look like a hull's face): the piece is
/// *grazing* (its returns are more than 2.5 beam spacings apart somewhere), the gap to
/// its neighbour is at most 1.5 × that spacing (and a hull length), the neighbour is
/// longer than `max_extent` (no hull), and the piece continues the neighbour's end in a
/// straight line within `fit_tolerance` (the far face of a box round its corner). Two
/// pieces that are each short are never joined, so a hull is never joined to a hull; a
/// hull that close to the end of an obstacle and in line with it is judged with it.
/// A joined segment keeps every return; `detect`'s own segments are never altered.
fn join_sparse(segments: Vec<Piece>, scan: &LidarScan, params: &PerceptionParams) -> Vec<Piece> {
    let increment = scan.angle_increment;
    let sparse = |seg: &[Vector2<f64>]| -> Option<f64> {
        let widest = seg
            .windows(2)
            .map(|w| (w[1] - w[0]).norm())
            .fold(0.0, f64::max);
        (seg.len() >= 2 && widest > 2.5 * beam_spacing(seg, increment)).then_some(widest)
    };
    // Whether `b`, just after `a` in bearing, continues it.
    let continues = |a: &[Vector2<f64>], b: &[Vector2<f64>]| {
        let gap = match (a.last(), b.first()) {
            (Some(x), Some(y)) => (y - x).norm(),
            _ => return false,
        };
        let widest = sparse(a).into_iter().chain(sparse(b)).fold(0.0, f64::max);
        let extent = |f: &[Vector2<f64>]| match (f.first(), f.last()) {
            (Some(x), Some(y)) => (y - x).norm(),
            _ => 0.0,
        };
        // A sparse piece that continues, in a straight line, the end of a surface too
        // long for a hull: the rest of that surface round a corner.
        let turns_corner =
            |long: &[Vector2<f64>], end: Option<&Vector2<f64>>, piece: &[Vector2<f64>]| {
                extent(long) > params.max_extent
                    && sparse(piece).is_some()
                    && end.is_some_and(|e| {
                        let line: Vec<Vector2<f64>> =
                            std::iter::once(*e).chain(piece.iter().copied()).collect();
                        line_fit(&line).rms <= params.fit_tolerance
                    })
            };
        gap <= (1.5 * widest).min(params.hull_length)
            && (turns_corner(a, a.last(), b) || turns_corner(b, b.first(), a))
    };
    let mut out: Vec<Piece> = Vec::with_capacity(segments.len());
    for (raw, ordered) in segments {
        if let Some((prev_raw, prev)) = out.last_mut() {
            if continues(prev, &ordered) {
                prev_raw.extend_from_slice(&raw);
                prev.extend_from_slice(&ordered);
                continue;
            }
        }
        out.push((raw, ordered));
    }
    // Across the seam of a full circle, the last segment may continue into the first.
    // (A surface that crosses the seam densely but spans more than `max_extent` arrives
    // from the segmenter in two pieces, and is judged as two: a known limitation.)
    if scan.is_full_circle() && out.len() >= 2 {
        let joins = match (out.last(), out.first()) {
            (Some((_, tail)), Some((_, head))) => continues(tail, head),
            _ => false,
        };
        if joins {
            if let Some((mut raw, mut ordered)) = out.pop() {
                raw.extend_from_slice(&out[0].0);
                ordered.extend_from_slice(&out[0].1);
                out[0] = (raw, ordered);
            }
        }
    }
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
    let nearest = points
        .iter()
        .map(|p| p.norm())
        .fold(f64::INFINITY, f64::min);
    // With enough returns the arc's own radius is measured too: a cylinder of another
    // radius fits the known circle fairly well, but not its radius.
    let own_radius_agrees =
        points.len() < 10 || free_circle(points).is_none_or(|(_, r, _)| (r - radius).abs() <= 0.25);
    (rms <= 0.5 * params.fit_tolerance && centre.norm() > nearest && own_radius_agrees)
        .then_some((centre, rms))
}

/// Least-squares centre of a circle of known `radius` through `points` (sensor frame,
/// sensor at the origin, points on the side of the circle facing it), and the RMS of
/// `|p − c| − radius`. Gauss–Newton from the centroid pushed away from the sensor;
/// None when the points are degenerate (fewer than 2, or the step does not settle).
pub fn fit_circle(points: &[Vector2<f64>], radius: f64) -> Option<(Vector2<f64>, f64)> {
    if points.len() < 2 || radius.is_nan() || radius <= 0.0 {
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

/// How well the returns lie on one face or on two perpendicular faces of a hull: the
/// RMS distance to the best line, or to two lines (at 90° ± 25°) that split the returns
/// next to the one farthest from the chord, m; None when a face is longer than the
/// hull's by more than `fit_tolerance` (returns lie on a face, so they never span more
/// than it, up to noise).
fn rectilinear_residual(points: &[Vector2<f64>], params: &PerceptionParams) -> Option<f64> {
    faces_residual(points, params, true)
}

/// [`rectilinear_residual`], with the faces' lengths bounded by the hull's or not.
fn faces_residual(
    points: &[Vector2<f64>],
    params: &PerceptionParams,
    hull_sized: bool,
) -> Option<f64> {
    let margin = params.fit_tolerance;
    let (first, last) = (*points.first()?, *points.last()?);
    let single = (!hull_sized || (last - first).norm() <= params.hull_length + margin)
        .then(|| line_fit(points).rms);
    let chord = last - first;
    let corner = (1..points.len().saturating_sub(1)).max_by(|&a, &b| {
        let da = chord.perp(&(points[a] - first)).abs();
        let db = chord.perp(&(points[b] - first)).abs();
        da.total_cmp(&db)
    });
    // The corner return belongs to one face or the other: try it with each.
    let double = corner
        .into_iter()
        .flat_map(|k| [k, k + 1])
        .filter_map(|split| two_faces(points, split, params, hull_sized))
        .min_by(f64::total_cmp);
    match (single, double) {
        (Some(x), Some(y)) => Some(x.min(y)),
        (x, y) => x.or(y),
    }
}

/// RMS residual of `points[..split]` and `points[split..]` on two perpendicular faces no
/// longer than a hull's sides (a face of one return fits any line).
fn two_faces(
    points: &[Vector2<f64>],
    split: usize,
    params: &PerceptionParams,
    hull_sized: bool,
) -> Option<f64> {
    let margin = params.fit_tolerance;
    let (a, b) = (points.get(..split)?, points.get(split..)?);
    let extent = |f: &[Vector2<f64>]| match (f.first(), f.last()) {
        (Some(x), Some(y)) => (y - x).norm(),
        _ => 0.0,
    };
    if a.is_empty() || b.is_empty() {
        return None;
    }
    let (ea, eb) = (extent(a), extent(b));
    if hull_sized
        && (ea.max(eb) > params.hull_length + margin || ea.min(eb) > params.hull_width + margin)
    {
        return None;
    }
    let (la, lb) = (line_fit(a), line_fit(b));
    // A short face's direction is mostly noise: the angle is checked between faces of
    // at least 3 returns over 0.6 m.
    let measured = |f: &[Vector2<f64>], e: f64| f.len() >= 3 && e >= 0.6;
    if measured(a, ea)
        && measured(b, eb)
        && la.direction.dot(&lb.direction).abs() > 25f64.to_radians().sin()
    {
        return None;
    }
    let ss = la.rms * la.rms * a.len() as f64 + lb.rms * lb.rms * b.len() as f64;
    Some((ss / points.len() as f64).sqrt())
}

/// A total-least-squares line: unit direction and RMS distance of the points to it.
struct Line {
    direction: Vector2<f64>,
    rms: f64,
}

fn line_fit(points: &[Vector2<f64>]) -> Line {
    let n = points.len().max(1) as f64;
    let m = points.iter().sum::<Vector2<f64>>() / n;
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for p in points {
        let d = p - m;
        sxx += d.x * d.x;
        sxy += d.x * d.y;
        syy += d.y * d.y;
    }
    let (sxx, sxy, syy) = (sxx / n, sxy / n, syy / n);
    // Eigenvalues of [[sxx, sxy], [sxy, syy]]: the smaller is the mean squared distance.
    let half_trace = 0.5 * (sxx + syy);
    let root = (0.25 * (sxx - syy) * (sxx - syy) + sxy * sxy).sqrt();
    let small = (half_trace - root).max(0.0);
    let angle = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    Line {
        direction: Vector2::new(angle.cos(), angle.sin()),
        rms: small.sqrt(),
    }
}

/// Whether the returns are better explained by an arc than by hull faces: at least 5
/// returns, and a free circle fits them within half `fit_tolerance` (RMS) and better
/// than the faces (`rectilinear_rms`), bulging from their chord by more than
/// `2 · fit_tolerance` (a cylinder of radius r ≥ 0.5 m bulges by most of r). A hull's
/// corner fits no circle; a noisy flat face fits only a flat arc.
fn curved(points: &[Vector2<f64>], rectilinear_rms: f64, params: &PerceptionParams) -> bool {
    let (Some(first), Some(last)) = (points.first(), points.last()) else {
        return false;
    };
    if points.len() < 5 {
        return false;
    }
    let half_chord = 0.5 * (last - first).norm();
    free_circle(points).is_some_and(|(_, radius, rms)| {
        let sag = radius - (radius * radius - half_chord * half_chord).max(0.0).sqrt();
        sag > 2.0 * params.fit_tolerance
            && rms <= 0.5 * params.fit_tolerance
            && rms < rectilinear_rms
    })
}

/// Algebraic (Kåsa) circle fit: centre, radius and the RMS of the geometric residual
/// `|p − c| − r`; None when the points are collinear to rounding.
pub fn free_circle(points: &[Vector2<f64>]) -> Option<(Vector2<f64>, f64, f64)> {
    let n = points.len() as f64;
    let m = points.iter().sum::<Vector2<f64>>() / n.max(1.0);
    // Least squares of u² + v² + a·u + b·v + c = 0 in coordinates about the centroid.
    let mut ata = nalgebra::Matrix3::<f64>::zeros();
    let mut atb = nalgebra::Vector3::<f64>::zeros();
    for p in points {
        let q = p - m;
        let row = nalgebra::Vector3::new(q.x, q.y, 1.0);
        ata += row * row.transpose();
        atb += row * -(q.x * q.x + q.y * q.y);
    }
    let sol = ata.try_inverse()? * atb;
    let c = Vector2::new(-0.5 * sol.x, -0.5 * sol.y);
    let r2 = c.norm_squared() - sol.z;
    if !r2.is_finite() || r2 <= 0.0 {
        return None;
    }
    let r = r2.sqrt();
    let ss: f64 = points
        .iter()
        .map(|p| {
            let e = (p - m - c).norm() - r;
            e * e
        })
        .sum();
    Some((m + c, r, (ss / n).sqrt()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fit_circle_recovers_the_centre_of_an_exact_arc() {
        let c = Vector2::new(10.0_f64, 3.0);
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
