//! Steering the whole formation around obstacles on an order to advance on the target.
//!
//! Each robot turns the obstacle returns it sees into discs ([`discs`]: runs of
//! neighbouring returns, each its mean and the distance to its farthest return) and puts
//! them in the formation's frame through its own fit of the formation, as the target is
//! ([`crate::target`]); it radios those ahead of the formation, and adds the discs its
//! peers radioed to its own. Every robot then holds nearly the same discs in the same
//! frame, and [`steer`] picks the heading from them alone: the direction nearest the
//! target's bearing along which a corridor as wide as the formation (plus a hull and a
//! margin) stays clear of every disc for [`LOOK_AHEAD`] m; when none does, one whose
//! corridor as wide as the formation's inner half does (the outer tanks then meet the
//! obstacle, and the local layers of [`crate::law::obstacles`] slide them around it);
//! when neither, the target's bearing (the field is too dense to steer through as one
//! body, and the local layers do what they can). Robots with the same discs pick the
//! same heading, so the formation turns as one body; a tie between the two sides goes to
//! the side chosen last, so a robot does not swing from one side of an obstacle to the
//! other.

use nalgebra::Vector2;

use crate::{Formation, law::motion::FormationPose};

/// How far ahead of the formation's centre the corridor is checked, m.
pub const LOOK_AHEAD: f64 = 40.0;
/// Clearance added on each side of the corridor beyond the outermost hull, m.
pub const MARGIN: f64 = 2.0;
/// Headings tried on each side of the target's bearing, in steps of [`STEP`].
pub const STEPS: usize = 16;
/// Angle between the headings tried, rad (5°).
pub const STEP: f64 = 5.0 * std::f64::consts::PI / 180.0;
/// Discs a robot radios at most (the nearest to the formation's centre).
pub const MAX_REPORTED: usize = 16;

/// Returns closer than this (or than 3 beam spacings at their range) are one obstacle, m.
const SAME_OBSTACLE_GAP: f64 = 1.0;

/// An obstacle as a disc, m, in whatever frame its caller names.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Disc {
    /// Centre, m.
    pub centre: Vector2<f64>,
    /// Radius, m.
    pub radius: f64,
}

impl Disc {
    /// As radioed: `[x, y, radius]`.
    pub fn to_array(self) -> [f64; 3] {
        [self.centre.x, self.centre.y, self.radius]
    }

    /// From a radioed `[x, y, radius]`; None unless every value is finite and the radius
    /// is not negative.
    pub fn from_array(a: [f64; 3]) -> Option<Disc> {
        (a.iter().all(|x| x.is_finite()) && a[2] >= 0.0).then(|| Disc {
            centre: Vector2::new(a[0], a[1]),
            radius: a[2],
        })
    }
}

/// The obstacle returns of one scan (body frame, in beam order) as discs, body frame.
/// `angle_increment` is the scan's, rad: far returns are farther apart and still one
/// obstacle.
pub fn discs(returns_in_body: &[Vector2<f64>], angle_increment: f64) -> Vec<Disc> {
    let mut runs: Vec<Vec<Vector2<f64>>> = Vec::new();
    let mut previous: Option<Vector2<f64>> = None;
    for &p in returns_in_body {
        let gap = SAME_OBSTACLE_GAP.max(3.0 * p.norm() * angle_increment.abs());
        let same = previous.is_some_and(|q| (p - q).norm() < gap);
        match runs.last_mut() {
            Some(run) if same => run.push(p),
            _ => runs.push(vec![p]),
        }
        previous = Some(p);
    }
    runs.into_iter()
        .map(|run| {
            let centre = run.iter().sum::<Vector2<f64>>() / run.len() as f64;
            let radius = run.iter().map(|p| (p - centre).norm()).fold(0.0, f64::max);
            Disc { centre, radius }
        })
        .collect()
}

/// The discs worth radioing, in the formation's frame: those that reach within
/// [`LOOK_AHEAD`] of the corridor ahead of the centre (not wholly behind it) and whose
/// centre lies in none of the `keep_out` discs (formation frame: the formation's own
/// vertices and the target, whose returns perception may leave as obstacle returns when
/// two hulls touch or the target is half hidden), the nearest [`MAX_REPORTED`] to the
/// centre first.
pub fn report(own_in_body: &[Disc], pose: &FormationPose, keep_out: &[Disc]) -> Vec<[f64; 3]> {
    let mut ahead: Vec<Disc> = own_in_body
        .iter()
        .map(|d| Disc {
            centre: pose.to_formation(d.centre),
            radius: d.radius,
        })
        .filter(|d| d.centre.y + d.radius > 0.0 && d.centre.norm() - d.radius < 2.0 * LOOK_AHEAD)
        .filter(|d| {
            keep_out
                .iter()
                .all(|k| (d.centre - k.centre).norm() > k.radius)
        })
        .collect();
    ahead.sort_by(|a, b| a.centre.norm().total_cmp(&b.centre.norm()));
    ahead.truncate(MAX_REPORTED);
    ahead.into_iter().map(Disc::to_array).collect()
}

/// Half the widths of the corridors tried, m, widest first: the whole formation (its
/// outermost vertex across its forward axis) and its inner half (half that), each with a
/// hull's half diagonal and [`MARGIN`] added. An obstacle outside the inner corridor
/// meets only the outer tanks, which the local layers slide around it; one inside it
/// would split the team.
pub fn half_widths(formation: &Formation, hull_half_diagonal: f64) -> [f64; 2] {
    let outermost = formation
        .target_positions()
        .iter()
        .map(|v| v.x.abs())
        .fold(0.0, f64::max);
    [outermost, 0.5 * outermost].map(|w| w + hull_half_diagonal + MARGIN)
}

/// Which side of the target's bearing the last detour went, so that a tie keeps it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Side {
    /// Counter-clockwise of the target's bearing (the first choice of a robot that has
    /// made none).
    #[default]
    Left,
    /// Clockwise of it.
    Right,
}

/// The heading to take, as a bearing off the formation's forward axis (counter-clockwise
/// positive, rad): the one nearest the target's bearing `target_bearing` whose corridor
/// stays clear of every disc (formation frame) for `horizon` m, trying the corridors of
/// `half_widths` in turn (widest first), up to [`STEPS`] × [`STEP`] on either side;
/// `prefer` breaks ties between equal offsets on either side. With nothing in the way,
/// or no corridor clear on any heading (a field too dense to steer through as one
/// body), the target's bearing itself.
pub fn steer(
    target_bearing: f64,
    discs: &[Disc],
    half_widths: &[f64],
    horizon: f64,
    prefer: Side,
) -> f64 {
    let sign = |side: Side| if side == Side::Left { 1.0 } else { -1.0 };
    let other = if prefer == Side::Left {
        Side::Right
    } else {
        Side::Left
    };
    for &half_width in half_widths {
        let clear = |bearing: f64| clear_distance(discs, bearing, half_width, horizon) >= horizon;
        if clear(target_bearing) {
            return target_bearing;
        }
        for k in 1..=STEPS {
            for side in [prefer, other] {
                let bearing = target_bearing + sign(side) * k as f64 * STEP;
                if clear(bearing) {
                    return bearing;
                }
            }
        }
    }
    target_bearing
}

/// How far the centre can go along `bearing` before a corridor of `half_width` about its
/// path meets a disc, m, at most `horizon`. A disc wholly behind the centre is passed.
fn clear_distance(discs: &[Disc], bearing: f64, half_width: f64, horizon: f64) -> f64 {
    let u = Vector2::new(-bearing.sin(), bearing.cos());
    discs.iter().fold(horizon, |clear, d| {
        let reach = half_width + d.radius;
        let along = d.centre.dot(&u);
        let across = u.perp(&d.centre).abs();
        if across >= reach {
            return clear;
        }
        let depth = (reach * reach - across * across).sqrt();
        if along + depth <= 0.0 {
            return clear;
        }
        clear.min((along - depth).max(0.0))
    })
}

/// The side of the target's bearing `heading` lies on (the target's bearing itself keeps
/// `last`).
pub fn side_of(heading: f64, target_bearing: f64, last: Side) -> Side {
    let off = heading - target_bearing;
    if off > 0.0 {
        Side::Left
    } else if off < 0.0 {
        Side::Right
    } else {
        last
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn disc(x: f64, y: f64, r: f64) -> Disc {
        Disc {
            centre: Vector2::new(x, y),
            radius: r,
        }
    }

    const WIDTHS: [f64; 2] = [14.0, 8.0];

    #[test]
    fn with_nothing_in_the_way_the_heading_is_the_targets_bearing() {
        let behind = [disc(0.0, -20.0, 4.0), disc(30.0, 5.0, 3.0)];
        for discs in [&[][..], &behind[..]] {
            assert_eq!(steer(0.2, discs, &WIDTHS, LOOK_AHEAD, Side::Left), 0.2);
        }
    }

    #[test]
    fn an_obstacle_dead_ahead_is_passed_on_the_side_chosen_last_and_the_corridor_is_clear() {
        let ahead = [disc(0.0, 25.0, 4.0)];
        let left = steer(0.0, &ahead, &WIDTHS, LOOK_AHEAD, Side::Left);
        let right = steer(0.0, &ahead, &WIDTHS, LOOK_AHEAD, Side::Right);
        assert!(left > 0.0 && right < 0.0, "{left} {right}");
        assert_eq!(left, -right);
        for h in [left, right] {
            // The whole formation's corridor: the disc's centre lies at least the
            // widest half width plus its radius off the path.
            let u = Vector2::new(-h.sin(), h.cos());
            assert!(u.perp(&ahead[0].centre).abs() >= 18.0);
        }
    }

    #[test]
    fn an_obstacle_to_one_side_of_the_path_turns_the_formation_the_other_way() {
        // Half a width to the left of the path: the way right is the shorter.
        let h = steer(
            0.0,
            &[disc(-6.0, 25.0, 4.0)],
            &WIDTHS,
            LOOK_AHEAD,
            Side::Left,
        );
        assert!(h < 0.0, "{h}");
    }

    #[test]
    fn when_the_whole_formation_cannot_pass_the_inner_corridor_is_kept_clear() {
        // A corridor 2 × 100 m wide meets the disc on every heading tried; the inner one
        // (reach 8 + 3 m) clears it once 20 m × |sin β| ≥ 11 m, from 33.4°: at 35°.
        let ahead = [disc(0.0, 20.0, 3.0)];
        let widths = [100.0, 8.0];
        for (side, sign) in [(Side::Left, 1.0), (Side::Right, -1.0)] {
            let h = steer(0.0, &ahead, &widths, LOOK_AHEAD, side);
            assert!(
                (h - sign * 35f64.to_radians()).abs() < 1e-9,
                "{side:?}: {h}"
            );
            assert!(clear_distance(&ahead, h, widths[0], LOOK_AHEAD) < LOOK_AHEAD);
            assert_eq!(clear_distance(&ahead, h, widths[1], LOOK_AHEAD), LOOK_AHEAD);
        }
    }

    #[test]
    fn walled_in_it_keeps_the_targets_bearing() {
        // Discs every 5° on a half circle of 20 m ahead.
        let wall: Vec<Disc> = (-18..=18)
            .map(|k| {
                let a = (k as f64 * 5.0).to_radians();
                disc(20.0 * a.sin(), 20.0 * a.cos(), 2.0)
            })
            .collect();
        assert_eq!(steer(0.1, &wall, &WIDTHS, LOOK_AHEAD, Side::Left), 0.1);
    }

    #[test]
    fn discs_follow_runs_of_returns_and_far_returns_stay_one_obstacle() {
        // A 6 m face at 10 m (returns 0.2 m apart) and one at 150 m (1.3 m apart).
        let increment = 0.5f64.to_radians();
        let near: Vec<_> = (0..=30)
            .map(|k| Vector2::new(10.0, -3.0 + 0.2 * k as f64))
            .collect();
        let far: Vec<_> = (0..=4)
            .map(|k| Vector2::new(150.0, 20.0 + 1.3 * k as f64))
            .collect();
        let all: Vec<_> = near.iter().chain(&far).copied().collect();
        let d = discs(&all, increment);
        assert_eq!(d.len(), 2, "{d:?}");
        assert!((d[0].centre - Vector2::new(10.0, 0.0)).norm() < 1e-9);
        assert!((d[0].radius - 3.0).abs() < 1e-9);
        assert!((d[1].radius - 2.6).abs() < 1e-9);
    }

    #[test]
    fn a_radioed_disc_must_be_finite() {
        assert!(Disc::from_array([1.0, 2.0, 3.0]).is_some());
        assert!(Disc::from_array([f64::NAN, 2.0, 3.0]).is_none());
        assert!(Disc::from_array([1.0, 2.0, -1.0]).is_none());
        assert!(Disc::from_array([1.0, f64::INFINITY, 1.0]).is_none());
    }
}
